"""Evidence: the toolkit tests its own claims on the running controller (docs/evidence.md).

* :mod:`.properties` -- P1-P5 checked on one closed-loop run;
* :mod:`.signals`, :mod:`.strategies` -- admissible disturbances and hypothesis strategies;
* :mod:`.falsify` -- the falsifier (randomised search, counterexample files, replay, eta
  search);
* :mod:`.attach` -- the certificate's ``evidence`` section and the verdict rule.
"""

from __future__ import annotations

from .properties import PROPERTIES, RunEvidence, check_run
from .run import Example, run_example

__all__ = ["PROPERTIES", "Example", "RunEvidence", "attach", "check_run", "run_example"]


def attach(*args, **kwargs):  # noqa: ANN002,ANN003,ANN201
    """:func:`stmpc_verify.evidence.attach.attach` (imported lazily)."""
    from .attach import attach as _attach

    return _attach(*args, **kwargs)

"""Evidence: the toolkit tests its own claims on the running controller (docs/evidence.md).

* :mod:`.properties` -- P1-P5 checked on one closed-loop run;
* :mod:`.signals`, :mod:`.strategies` -- admissible disturbances and hypothesis strategies;
* :mod:`.falsify` -- the falsifier (randomised search, counterexample files, replay, eta
  search);
* :mod:`.attach` -- the certificate's ``evidence`` section and the verdict rule.
"""

from __future__ import annotations

from stmpc_verify.evidence.properties import PROPERTIES, RunEvidence, check_run
from stmpc_verify.evidence.run import Example, run_example

__all__ = ["PROPERTIES", "Example", "RunEvidence", "attach", "check_run", "run_example"]


def attach(cert, budget: int = 20, **options):  # noqa: ANN001,ANN003,ANN201
    """Attach the falsifier's evidence to a certificate (docs/evidence.md §4).

    Parameters
    ----------
    cert : Certificate
        A certificate (its scenario and ``quantities.design`` are used).
    budget : int
        Examples per property.
    **options
        ``seed``, ``jobs``, ``search_eta``, ``eta_hi``, ``out_dir``, ``duration`` of
        :func:`stmpc_verify.evidence.attach.attach`.

    Returns
    -------
    Certificate
        A copy with the ``evidence`` section and the re-decided verdict.
    """
    from stmpc_verify.evidence.attach import attach as _attach

    return _attach(cert, budget, **options)

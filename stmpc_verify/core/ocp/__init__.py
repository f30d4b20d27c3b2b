"""The STMPC optimal control problem, paper eqs. (6)-(10) (docs/math.md §4, §8).

Modules: :mod:`.transcription` (multiple shooting, layout, the two transcriptions),
:mod:`.backends` (``ipopt``, ``fatrop``, ``sqp``, ``fast`` and their options),
:mod:`.codegen` (C code of the stage functions, compiled once per machine),
:mod:`.solution` (solution record, warm-start shift, numpy re-check), :mod:`.core` (the
:class:`OCP` object and :func:`get_ocp`, built once per content key) and :mod:`.cache` (that key
and the cache).
"""

from stmpc_verify.core.ocp.backends import BACKENDS, FAST_DEFAULTS, RTI_LEVERS
from stmpc_verify.core.ocp.cache import design_key
from stmpc_verify.core.ocp.codegen import CFLAGS, cache_dir, compiled_functions
from stmpc_verify.core.ocp.core import OCP, get_ocp
from stmpc_verify.core.ocp.solution import FEAS_TOL, OCPSolution
from stmpc_verify.core.ocp.transcription import stage_error

__all__ = ["BACKENDS", "CFLAGS", "FAST_DEFAULTS", "FEAS_TOL", "OCP", "OCPSolution",
           "RTI_LEVERS", "cache_dir", "compiled_functions", "design_key", "get_ocp", "stage_error"]

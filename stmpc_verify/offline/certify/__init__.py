"""Certify a scenario: the pipeline (:mod:`.pipeline`) chains one module per stage.

=====================  ==========================================================
module                 stage
=====================  ==========================================================
``terminal_stage``     terminal ingredients; frame-dependent eigenvalue constants
``lipschitz_stage``    the trigger's ``L``; ``lipschitz.valid``, ``lipschitz.set``
``region_stage``       Assumption 2 on ``X_r``, the structural check, H4
``h5_stage``           initial feasibility of the OCP (H5)
``theorem1_stage``     the Theorem-1 left side from points just outside ``X_r``
``closed_forms``       every eta-dependent closed-form check; the certificate quantities
``eta_search``         ``eta_max`` (bisection) and the ``(r, eta)`` map
``outputs``            certificate JSON and report, written atomically
``levers``             the lever table (``stmpc-verify levers``)
=====================  ==========================================================
"""

from stmpc_verify.offline.certify.closed_forms import inputs_from_data
from stmpc_verify.offline.certify.eta_search import eta_max_closed_form, rmap
from stmpc_verify.offline.certify.levers import lever_rows, lever_table, used_levers
from stmpc_verify.offline.certify.outputs import write_outputs
from stmpc_verify.offline.certify.pipeline import FAIL_FAST_REASON, ProgressFn, certify

__all__ = ["FAIL_FAST_REASON", "ProgressFn", "certify", "eta_max_closed_form", "inputs_from_data",
           "lever_rows", "lever_table", "rmap", "used_levers", "write_outputs"]

# The shipped audit (certify + the falsifier's evidence) is :mod:`stmpc_verify.evidence.audit`.

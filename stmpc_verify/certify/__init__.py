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
``audit``              the shipped audit (``stmpc-verify certify-audit``)
``levers``             the lever table (``stmpc-verify levers``)
=====================  ==========================================================
"""

from .audit import AUDIT_CASES, at_half_eta, certifiable_variant, run_audit
from .closed_forms import inputs_from_data
from .eta_search import eta_max_closed_form, rmap
from .levers import lever_rows, lever_table, used_levers
from .outputs import write_outputs
from .pipeline import FAIL_FAST_REASON, ProgressFn, certify

__all__ = ["AUDIT_CASES", "FAIL_FAST_REASON", "ProgressFn", "at_half_eta", "certifiable_variant",
           "certify", "eta_max_closed_form", "inputs_from_data", "lever_rows", "lever_table",
           "rmap", "run_audit", "used_levers", "write_outputs"]

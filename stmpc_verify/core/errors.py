"""Exception types for user-facing errors.

Two kinds only (architecture, "Errors"):

* :class:`ScenarioError` -- bad input, with the dotted path of the offending field.
* :class:`SolverError` -- a numerical solver failed, with its status.

The CLI maps both to exit status 2 and a one-line message; anything else is a bug.
"""

from __future__ import annotations


class ScenarioError(ValueError):
    """Invalid user input (scenario file, model, path, CLI option).

    Parameters
    ----------
    field : str
        Dotted path of the offending field, e.g. ``"weights.Q"``.
    reason : str
        Why the value is rejected.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)

    def __reduce__(self) -> tuple:
        # pickled with its fields, so it survives a process pool (joblib, multiprocessing)
        return type(self), (self.field, self.reason)


class SolverError(RuntimeError):
    """A numerical solver did not return a usable answer.

    Parameters
    ----------
    solver : str
        Which solver (``"ipopt"``, ``"clarabel"``, ...).
    status : str
        The solver's own status string.
    detail : str, optional
        Extra context.
    """

    def __init__(self, solver: str, status: str, detail: str = "") -> None:
        self.solver = solver
        self.status = status
        self.detail = detail
        msg = f"{solver} failed with status {status!r}"
        super().__init__(f"{msg}: {detail}" if detail else msg)

    def __reduce__(self) -> tuple:
        return type(self), (self.solver, self.status, self.detail)

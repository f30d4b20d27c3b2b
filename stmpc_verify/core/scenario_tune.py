"""The scenario's ``[tune]`` table: the search space of ``stmpc-verify tune`` (docs/tune.md §2).

Every key is optional; a key left out takes the documented default. Ranges are ``[lo, hi]``
(``lo <= hi``; ``lo == hi`` fixes the value), choices are non-empty lists. The user's problem
(``x0``, the plant, the reference and the disturbance bound ``eta``) is never searched unless
the table *opens* it explicitly with ``eta`` or ``x0`` (the tune output then says so).

```toml
[tune]
R_scale = [0.1, 10.0]                 # log-uniform factor on R (default)
Q_scale = [0.5, 2.0]                  # factor on Q (default: Q is not tuned)
T_periods = [1, 7]                    # horizon in control periods (default: 1 .. scenario's N)
alpha = [0.5, 0.9999]                 # d = alpha r (default)
designs = ["lqr", "lqr-scheduled"]    # terminal methods (default: lqr, lqr-scheduled, sdp)
sdp_objectives = ["max-region"]       # SDP objective (default: the scenario's)
frames = ["reference"]                # error frame (default: the scenario's)
bounds = ["gronwall"]                 # trigger bound forms (default: every bounds.BOUND_FORMS)
sampling_periods = [0.01]             # sensor period delta_s (default: the scenario's)
lipschitz_box_scale = [1.0, 4.0]      # factor on the Lipschitz box (default: not tuned)
eta = [1e-4, 3e-3]                    # OPENS the disturbance bound (default: closed)
x0 = [[0.0, 0.5, 1.57, 1.1, 0, 0]]    # OPENS x0: candidate initial states (default: closed)
```
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

TERMINAL_DESIGNS = ("given", "lqr", "lqr-scheduled", "sdp")
SDP_OBJECTIVES = ("decay", "min-lambda-max", "max-region")
FRAMES = ("inertial", "reference")
DEFAULT_DESIGNS = ("lqr", "lqr-scheduled", "sdp")


def _range(name: str, v: list[float] | None, *, positive: bool = True,
           below_one: bool = False) -> None:
    if v is None:
        return
    if len(v) != 2:
        raise ValueError(f"{name} must be a range [lo, hi], got {len(v)} entries")
    lo, hi = v
    if lo > hi:
        raise ValueError(f"{name} = [{lo}, {hi}] is contradictory (lo > hi)")
    if positive and lo <= 0:
        raise ValueError(f"{name} must be > 0, got lo = {lo}")
    if below_one and hi >= 1:
        raise ValueError(f"{name} must lie in (0, 1), got hi = {hi}")


def _choices(name: str, v: list | None, allowed: tuple[str, ...] | None = None) -> None:
    if v is None:
        return
    if len(v) == 0:
        raise ValueError(f"{name} is an empty list: the search space is empty")
    if len(set(map(str, v))) != len(v):
        raise ValueError(f"{name} lists a value twice")
    if allowed is not None:
        bad = [c for c in v if c not in allowed]
        if bad:
            raise ValueError(f"{name}: unknown {bad[0]!r} (known: {', '.join(allowed)})")


class TuneSpec(BaseModel):
    """The ``[tune]`` table (module docstring; docs/tune.md §2)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    R_scale: list[float] = Field([0.1, 10.0], description="log-uniform factor on R")
    Q_scale: list[float] | None = Field(None, description="factor on Q (None: not tuned)")
    T_periods: list[int] | None = Field(None, description="horizon in control periods "
                                        "(None: 1 .. the scenario's N)")
    alpha: list[float] = Field([0.5, 0.9999], description="d = alpha r")
    designs: list[str] = Field(list(DEFAULT_DESIGNS), description="terminal methods")
    sdp_objectives: list[str] | None = Field(None, description="None: the scenario's")
    frames: list[str] | None = Field(None, description="None: the scenario's frame")
    bounds: list[str] | None = Field(None, description="None: every bounds.BOUND_FORMS")
    sampling_periods: list[float] | None = Field(None, description="None: the scenario's")
    lipschitz_box_scale: list[float] | None = Field(None, description="factor on the "
                                                    "Lipschitz box (None: not tuned)")
    eta: list[float] | None = Field(None, description="OPENS the disturbance bound")
    x0: list[list[float]] | None = Field(None, description="OPENS x0: candidate states")
    sampler: Literal["tpe", "nsga2"] = "tpe"

    @field_validator("R_scale", "Q_scale", "lipschitz_box_scale")
    @classmethod
    def _scales(cls, v: list[float] | None, info: ValidationInfo) -> list[float] | None:
        _range(info.field_name, v)
        return v

    @field_validator("alpha")
    @classmethod
    def _alpha(cls, v: list[float]) -> list[float]:
        _range("alpha", v, below_one=True)
        return v

    @field_validator("eta")
    @classmethod
    def _eta(cls, v: list[float] | None) -> list[float] | None:
        _range("eta", v, positive=False)
        if v is not None and v[0] < 0:
            raise ValueError("eta must be >= 0")
        return v

    @field_validator("T_periods")
    @classmethod
    def _periods(cls, v: list[int] | None) -> list[int] | None:
        if v is not None:
            _range("T_periods", [float(x) for x in v])
        return v

    @field_validator("designs", "sdp_objectives", "frames", "bounds", "sampling_periods", "x0")
    @classmethod
    def _lists(cls, v: list | None, info: ValidationInfo) -> list | None:
        from stmpc_verify.core.bounds import BOUND_FORMS

        allowed = {"designs": TERMINAL_DESIGNS, "sdp_objectives": SDP_OBJECTIVES,
                   "frames": FRAMES, "bounds": tuple(BOUND_FORMS)}.get(info.field_name)
        _choices(info.field_name, v, allowed)
        if info.field_name == "sampling_periods" and v is not None and min(v) <= 0:
            raise ValueError("sampling_periods must be > 0")
        return v

    @model_validator(mode="after")
    def _cross(self) -> TuneSpec:
        if self.sdp_objectives is not None and "sdp" not in self.designs:
            raise ValueError("sdp_objectives given but 'sdp' is not among designs "
                             "(contradictory search space)")
        return self

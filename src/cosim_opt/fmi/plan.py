"""What one simulation sends the FMU, step by step, prepared once for both loops (the Python
reference loop and the compiled one), so that they make the same calls with the same values."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim_opt.fmi.model import Grid

from typing import Any, Protocol

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
DISCARD = 2
TERMINATED = 100  # what master.c returns when an FMI 3 FMU asks to stop (no FMI status is this)
FMI2_LAST_SUCCESSFUL_TIME, FMI2_TERMINATED = 2, 3  # fmi2StatusKind
# the calls of a step by FMI version, by the index master.c reports in *which
CALLS = {1: ("fmiSetReal", "fmiSetRealInputDerivatives", "fmiDoStep", "fmiGetReal"),
         2: ("fmi2SetReal", "fmi2SetRealInputDerivatives", "fmi2DoStep", "fmi2GetReal"),
         3: ("fmi3SetFloat64", "fmi3SetRealInputDerivatives", "fmi3DoStep", "fmi3GetFloat64")}
SET_INPUTS, SET_DERIVATIVES, DO_STEP, GET_OUTPUTS = range(4)


def status_label(status: int) -> str:
    """'ERROR' for 3; '?' for a status no FMI standard defines."""
    return STATUS[status] if 0 <= status < len(STATUS) else "?"


@dataclass(frozen=True)
class StepPlan:
    """The value references and values of every call of one simulation.

    Inputs are set at t_k only where they changed since t_(k-1) (an FMU input keeps its
    value until set; row 0 is set at initialisation), or at every step where derivatives go
    with them; D holds one row of input derivatives per step (no columns: none are sent).
    """

    version: int  # the FMI major version: 1, 2 or 3
    grid: Grid
    in_vr: np.ndarray  # uint32
    U: np.ndarray  # (n_steps + 1, n_in) float64, C order
    changed: np.ndarray  # (n_steps + 1,) uint8: set the inputs before step k
    der_vr: np.ndarray  # uint32
    orders: np.ndarray  # int32, the derivative order of each der_vr
    D: np.ndarray  # (n_steps + 1, n_der) float64, C order
    out_vr: np.ndarray  # uint32
    second_order: bool  # D holds orders 1 and 2 (a refusal at the first step: go on with order 1)
    float32_in: np.ndarray  # bool per input: an FMI 3 Float32, set with fmi3SetFloat32
    float32_out: np.ndarray  # bool per output: an FMI 3 Float32, read with fmi3GetFloat32

    @property
    def fmi3(self) -> bool:
        return self.version == 3

    @property
    def times(self) -> np.ndarray:
        return np.ascontiguousarray(self.grid.times, dtype=float)


def plan_steps(*, version: int, grid: Grid, in_vr: list[int], U: np.ndarray, out_vr: list[int],
               rate_vr: list[int], rates: list[tuple[np.ndarray, ...]], second_order: bool,
               float32_in: list[bool] | None = None, float32_out: list[bool] | None = None) -> StepPlan:
    """rates: per input in rate_vr, (ramp slopes, initial slopes, curvatures) at each point;
    second_order: send the initial slope and the curvature, else the ramp's slope alone;
    float32_in / float32_out: which inputs / outputs are FMI 3 Float32 (default: none)."""
    n_points = grid.n_steps + 1
    U = np.ascontiguousarray(U, dtype=float).reshape(n_points, len(in_vr))
    changed = np.ones(n_points, dtype=np.uint8)
    if not rates:
        changed[0] = 0
        changed[1:] = np.any(U[1:] != U[:-1], axis=1) if in_vr else 0
    second = bool(rates) and second_order
    if second:  # orders 1 and 2 in one call: initial slopes, then curvatures
        der_vr, orders = rate_vr + rate_vr, [1] * len(rate_vr) + [2] * len(rate_vr)
        D = np.column_stack([r[1] for r in rates] + [r[2] for r in rates])
    elif rates:
        der_vr, orders = list(rate_vr), [1] * len(rate_vr)
        D = np.column_stack([r[0] for r in rates])
    else:
        der_vr, orders, D = [], [], np.zeros((n_points, 0))
    return StepPlan(version, grid, np.array(in_vr, dtype=np.uint32), U, changed, np.array(der_vr, dtype=np.uint32),
                    np.array(orders, dtype=np.int32), np.ascontiguousarray(D, dtype=float),
                    np.array(out_vr, dtype=np.uint32), second,
                    np.array(float32_in or [False] * len(in_vr), dtype=bool),
                    np.array(float32_out or [False] * len(out_vr), dtype=bool))


class CallSite(Protocol):
    """What a failed call needs to know of the plan it was made in: a StepPlan, or one
    component's part of a system's plan."""

    @property
    def version(self) -> int: ...
    @property
    def grid(self) -> Grid: ...
    @property
    def second_order(self) -> bool: ...


class CallFailed(Exception):
    """An FMI call of a step returned a status worse than warning."""

    def __init__(self, plan: CallSite, call: int, point: int, status: int) -> None:
        """call: SET_INPUTS..GET_OUTPUTS; point: the index of the communication point."""
        self.function, self.status = CALLS[plan.version][call], status
        self.time_s = float(plan.grid.times[point])
        # a refused second derivative at the very first step: the FMU cannot take them at all
        self.refuses_second_order = plan.second_order and call == SET_DERIVATIVES and point == 0
        super().__init__(f"{self.function} failed with status {status} ({status_label(status)}) "
                         f"at t = {self.time_s} s")


class StopRequested(Exception):
    """The FMU asked to stop the simulation (FMI 2 fmi2Terminated, FMI 3 terminateSimulation)."""

    def __init__(self, time_s: float, how: str) -> None:
        """how: what the FMU did to ask, e.g. 'fmi3DoStep set terminateSimulation'."""
        self.time_s = float(time_s)
        super().__init__(f"the FMU terminated at t = {self.time_s:.6g} s ({how})")


FMI2_ASKED = "fmi2DoStep returned DISCARD with fmi2Terminated true"
FMI3_ASKED = "fmi3DoStep set terminateSimulation"


def step_failure(fmu: Any, plan: CallSite, call: int, point: int, status: int) -> Exception:
    """What a call that returned `status` at communication point `point` means, the same for
    both loops: an FMI 2 step returning fmi2Discard with fmi2Terminated true is the FMU asking
    to stop (at fmi2LastSuccessfulTime where it says); anything else above warning a failure."""
    if plan.version == 2 and call == DO_STEP and status == DISCARD:
        try:
            stop = bool(fmu.getBooleanStatus(FMI2_TERMINATED))
        except Exception:  # an FMU that cannot say: a discarded step, which this master cannot redo
            stop = False
        if stop:
            try:
                return StopRequested(float(fmu.getRealStatus(FMI2_LAST_SUCCESSFUL_TIME)), FMI2_ASKED)
            except Exception:
                return StopRequested(float(plan.grid.times[point]), FMI2_ASKED)
    return CallFailed(plan, call, point, status)

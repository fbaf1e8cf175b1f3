"""What one simulation sends the FMU, step by step, prepared once for both loops (the Python
reference loop and the compiled one), so that they make the same calls with the same values."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim_opt.fmi.model import Grid

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
# the calls of a step, by the index master.c reports in *which
CALLS = {False: ("fmi2SetReal", "fmi2SetRealInputDerivatives", "fmi2DoStep", "fmi2GetReal"),
         True: ("fmi3SetFloat64", "fmi3SetRealInputDerivatives", "fmi3DoStep", "fmi3GetFloat64")}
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

    fmi3: bool
    grid: Grid
    in_vr: np.ndarray  # uint32
    U: np.ndarray  # (n_steps + 1, n_in) float64, C order
    changed: np.ndarray  # (n_steps + 1,) uint8: set the inputs before step k
    der_vr: np.ndarray  # uint32
    orders: np.ndarray  # int32, the derivative order of each der_vr
    D: np.ndarray  # (n_steps + 1, n_der) float64, C order
    out_vr: np.ndarray  # uint32
    second_order: bool  # D holds orders 1 and 2 (a refusal at the first step: go on with order 1)

    @property
    def times(self) -> np.ndarray:
        return np.ascontiguousarray(self.grid.times, dtype=float)


def plan_steps(*, fmi3: bool, grid: Grid, in_vr: list[int], U: np.ndarray, out_vr: list[int],
               rate_vr: list[int], rates: list[tuple[np.ndarray, ...]], second_order: bool) -> StepPlan:
    """rates: per input in rate_vr, (ramp slopes, initial slopes, curvatures) at each point;
    second_order: send the initial slope and the curvature, else the ramp's slope alone."""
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
    return StepPlan(fmi3, grid, np.array(in_vr, dtype=np.uint32), U, changed, np.array(der_vr, dtype=np.uint32),
                    np.array(orders, dtype=np.int32), np.ascontiguousarray(D, dtype=float),
                    np.array(out_vr, dtype=np.uint32), second)


class CallFailed(Exception):
    """An FMI call of a step returned a status worse than warning."""

    def __init__(self, plan: StepPlan, call: int, point: int, status: int) -> None:
        """call: SET_INPUTS..GET_OUTPUTS; point: the index of the communication point."""
        self.function, self.status = CALLS[plan.fmi3][call], status
        self.time_s = float(plan.grid.times[point])
        # a refused second derivative at the very first step: the FMU cannot take them at all
        self.refuses_second_order = plan.second_order and call == SET_DERIVATIVES and point == 0
        super().__init__(f"{self.function} failed with status {status} ({status_label(status)}) "
                         f"at t = {self.time_s} s")

"""What one simulation of a system sends its components, step by step (a SystemPlan, prepared
once for both loops), and the Python reference loop that steps it; the compiled loop
(master.c's run_system) makes the same calls with the same values.

Every signal of the simulation is a column of one table S (communication points x signals):
the inputs the study feeds (filled before the loop), and the outputs that connections carry
or the study reads (filled by the loop as each component steps). Before its step from t_k,
a component's input gets, by the kind of its source:

- EXTERNAL (the study feeds it): its value at t_k, and the signal's own derivatives;
- FRESH (a connection from a component stepped earlier in this step, Gauss-Seidel): the
  source's value at t_k, with the derivatives of the quadratic through its values at
  t_k-1, t_k and t_k+1 (the line through t_k and t_k+1 where only first derivatives go,
  or at the first step); a component that cannot interpolate inputs gets the value at t_k+1;
- PAST (a connection from a component stepped later, or any under Jacobi): the value at t_k,
  with the derivatives of the quadratic through t_k-2, t_k-1 and t_k (extrapolated; the line
  through t_k-1 and t_k at the second step, none at the first).

A connection between two units hands on gain * value + offset (system.Connection's
conversion), its derivatives times gain; an input the study feeds, or of one unit, as it is.

Derivatives go only to FMI 2 components that can interpolate inputs (order 2, or 1 where a
component refuses the second). Once its inputs at t_k are set, a component's outputs that
depend on them directly (direct feed-through) are read again into S's row k: the value a
consumer stepped after it gets at t_k is then the one of the inputs' true values at t_k, not
of the extrapolation that the previous step ended with (on the split half car this cuts the
coupling error at 10 ms threefold). After the last step, every component's inputs are set
to their values at the end and its feed-through outputs read once more.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.plan import (DO_STEP, FMI3_ASKED, GET_OUTPUTS, SET_DERIVATIVES, SET_INPUTS, CallFailed,
                                StopRequested, step_failure)

EXTERNAL, PAST, FRESH = 0, 1, 2


@dataclass(frozen=True)
class ComponentPlan:
    """One component's part of a step, in the stepping order."""

    name: str
    grid: Grid
    version: int  # 2 or 3
    interpolation: int  # input derivative orders it gets: 0, 1 or 2
    in_vr: np.ndarray  # uint32
    in_signal: np.ndarray  # int32: the column of S each input reads
    in_kind: np.ndarray  # int32: EXTERNAL, PAST or FRESH
    out_vr: np.ndarray  # uint32
    out_signal: np.ndarray  # int32: the column of S each output is written to
    refresh_vr: np.ndarray  # uint32: the outputs with direct feed-through, read again once inputs are set
    refresh_signal: np.ndarray  # int32
    in_gain: np.ndarray  # float64: each input gets in_gain * its signal + in_offset (units converted)
    in_offset: np.ndarray  # float64

    @property
    def second_order(self) -> bool:  # what plan.CallFailed asks of a call site
        return self.interpolation == 2


@dataclass(frozen=True)
class SystemPlan:
    grid: Grid
    components: tuple[ComponentPlan, ...]  # in stepping order
    signals: tuple[str, ...]  # the name of each column of S
    S: np.ndarray  # (n_steps + 1, n_signals): external columns filled, the others filled by the loop
    D1: np.ndarray  # same shape: first derivatives of the external signals (zero elsewhere)
    D2: np.ndarray  # second derivatives of the external signals (zero elsewhere)

    @property
    def times(self) -> np.ndarray:
        return np.ascontiguousarray(self.grid.times, dtype=float)


@dataclass(frozen=True)
class Wiring:
    """Per component (in stepping order): (name, version, interpolation, inputs as
    (value reference, signal name, kind), outputs as (value reference, signal name))."""

    name: str
    version: int
    interpolation: int
    inputs: tuple[tuple[int, str, int], ...]
    outputs: tuple[tuple[int, str], ...]
    refresh: tuple[tuple[int, str], ...] = ()  # those of the outputs with direct feed-through
    conversions: tuple[tuple[float, float], ...] = ()  # per input, (gain, offset); none: all as they are


def plan_system(grid: Grid, wiring: Sequence[Wiring], external: dict[str, np.ndarray],
                rates: dict[str, tuple[np.ndarray, ...]]) -> SystemPlan:
    """external: signal name -> its value at every communication point; rates: signal name ->
    (ramp slopes, initial slopes, curvatures) as signals.fmu_inputs gives them. An external
    signal feeds one input: its derivatives are those its component takes (the initial slope
    and curvature at interpolation 2, the ramp's slope at 1)."""
    names = list(external)
    for w in wiring:
        names += [s for _, s, _ in w.inputs if s not in names]
        names += [s for _, s in w.outputs if s not in names]
    column = {n: i for i, n in enumerate(names)}
    n_points = grid.n_steps + 1
    S = np.zeros((n_points, len(names)))
    D1, D2 = np.zeros_like(S), np.zeros_like(S)
    for name, values in external.items():
        S[:, column[name]] = values
    for w in wiring:
        for _, name, kind in w.inputs:
            if kind == EXTERNAL and name in rates:
                ramp, initial, curvature = rates[name]
                D1[:, column[name]] = initial if w.interpolation == 2 else ramp
                D2[:, column[name]] = curvature if w.interpolation == 2 else 0.0
    plans = tuple(ComponentPlan(
        w.name, grid, w.version, w.interpolation,
        np.array([vr for vr, _, _ in w.inputs], dtype=np.uint32),
        np.array([column[s] for _, s, _ in w.inputs], dtype=np.int32),
        np.array([kind for _, _, kind in w.inputs], dtype=np.int32),
        np.array([vr for vr, _ in w.outputs], dtype=np.uint32),
        np.array([column[s] for _, s in w.outputs], dtype=np.int32),
        np.array([vr for vr, _ in w.refresh], dtype=np.uint32),
        np.array([column[s] for _, s in w.refresh], dtype=np.int32),
        np.array([g for g, _ in w.conversions or [(1.0, 0.0)] * len(w.inputs)], dtype=np.float64),
        np.array([o for _, o in w.conversions or [(1.0, 0.0)] * len(w.inputs)], dtype=np.float64)) for w in wiring)
    return SystemPlan(grid, plans, tuple(names), S, D1, D2)


def input_values(plan: SystemPlan, c: ComponentPlan, k: int) -> tuple[list[float], list[float], list[float]]:
    """(values, first derivatives, second derivatives) of a component's inputs before step k."""
    S, h = plan.S, plan.grid.step_s
    values, d1, d2 = [], [], []
    for s, kind in zip(c.in_signal.tolist(), c.in_kind.tolist()):
        y0 = float(S[k, s])
        v, a, b = y0, 0.0, 0.0
        if kind == EXTERNAL:
            a, b = float(plan.D1[k, s]), float(plan.D2[k, s])
        elif kind == FRESH:
            yn = float(S[k + 1, s])
            if c.interpolation == 0:
                v = yn
            elif c.interpolation == 2 and k >= 1:
                yp = float(S[k - 1, s])
                a, b = (yn - yp) / (2.0 * h), (yn - 2.0 * y0 + yp) / (h * h)
            else:
                a = (yn - y0) / h
        elif c.interpolation == 2 and k >= 2:
            y1, y2 = float(S[k - 1, s]), float(S[k - 2, s])
            a, b = (3.0 * y0 - 4.0 * y1 + y2) / (2.0 * h), (y0 - 2.0 * y1 + y2) / (h * h)
        elif c.interpolation >= 1 and k >= 1:
            a = (y0 - float(S[k - 1, s])) / h
        values.append(v)
        d1.append(a)
        d2.append(b)
    for i, (gain, offset) in enumerate(zip(c.in_gain.tolist(), c.in_offset.tolist())):
        if gain != 1.0 or offset != 0.0:  # as master.c: an input of one unit keeps its value bit for bit
            values[i], d1[i], d2[i] = gain * values[i] + offset, d1[i] * gain, d2[i] * gain
    return values, d1, d2


def converted(c: ComponentPlan, values: list[float]) -> list[float]:
    """A component's inputs' values from their signals' (units converted), as input_values does."""
    return [v if gain == 1.0 and offset == 0.0 else gain * v + offset
            for v, gain, offset in zip(values, c.in_gain.tolist(), c.in_offset.tolist())]


class ComponentFailed(Exception):
    """A component's FMI call failed (or it asked to stop) during a system's simulation."""

    def __init__(self, component: str, error: Exception) -> None:
        self.component, self.error = component, error
        super().__init__(f"component {component}: {error}")


def run_python_system_loop(fmus: Sequence[Any], plan: SystemPlan) -> None:
    """Step initialised fmpy FMU2Slave / FMU3Slave instances (in the plan's order) through it."""
    from cosim_opt.fmi.python_loop import fmi3_step

    n, h, t = plan.grid.n_steps, plan.grid.step_s, plan.times.tolist()
    steps3 = [fmi3_step(f) if c.version == 3 else None for f, c in zip(fmus, plan.components)]
    for k in range(n + 1):
        for fmu, c, step3 in zip(fmus, plan.components, steps3):
            try:
                _step(fmu, c, plan, k, t[k], h, step3)
            except (CallFailed, StopRequested) as e:
                raise ComponentFailed(c.name, e) from None


def _call(fmu: Any, c: ComponentPlan, which: int, point: int, function: Any, *args: Any) -> Any:
    try:
        return function(*args)
    except Exception as e:  # fmpy raises FMICallException(function, status) above warning
        status = getattr(e, "status", 3)
        raise step_failure(fmu, c, which, point, status if isinstance(status, int) else 3) from None


def _step(fmu: Any, c: ComponentPlan, plan: SystemPlan, k: int, t: float, h: float, step3: Any) -> None:
    """Step k of one component; at k = n_steps only its inputs at the end and its feed-through."""
    last = k == plan.grid.n_steps
    if c.in_vr.size:
        values, d1, d2 = input_values(plan, c, k) if not last else (converted(c, plan.S[k, c.in_signal].tolist()),
                                                                    [], [])
        vr = c.in_vr.tolist()
        _call(fmu, c, SET_INPUTS, k, fmu.setFloat64 if c.version == 3 else fmu.setReal, vr, values)
        if c.refresh_vr.size:
            get = fmu.getFloat64 if c.version == 3 else fmu.getReal
            plan.S[k, c.refresh_signal] = _call(fmu, c, GET_OUTPUTS, k, get, c.refresh_vr.tolist())
        if last:
            return
        if c.interpolation:
            der_vr, orders, ders = (vr + vr, [1] * len(vr) + [2] * len(vr), d1 + d2) if c.interpolation == 2 \
                else (vr, [1] * len(vr), d1)
            _call(fmu, c, SET_DERIVATIVES, k, fmu.setRealInputDerivatives, der_vr, orders, ders)
    elif last:
        return
    if step3 is not None:
        status, terminate, stopped_at = step3(t, h)
        if terminate and status <= 2:
            raise StopRequested(stopped_at, FMI3_ASKED)
        if status > 1:
            raise CallFailed(c, DO_STEP, k, status)
    else:
        _call(fmu, c, DO_STEP, k, fmu.doStep, t, h)
    if c.out_vr.size:
        get = fmu.getFloat64 if c.version == 3 else fmu.getReal
        plan.S[k + 1, c.out_signal] = _call(fmu, c, GET_OUTPUTS, k + 1, get, c.out_vr.tolist())

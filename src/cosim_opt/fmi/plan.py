"""What one simulation sends its components, step by step (a StepPlan, prepared once for both
loops: the Python reference loop, fmi/python_loop.py, and the compiled one, master.c's
run_system, which make the same calls with the same values). A single FMU is a system of one
component whose inputs are all external.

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
component refuses the second), for its connected inputs and the external ones the study gives
rates of. A component fed by the study alone, without derivatives, gets its inputs set only
where they changed; one whose outputs feed no connection is read only at the output points.
A component fed by the study alone in one unit (a single FMU) is sent rows made once per
simulation (StepPlan.R: its inputs' values, then its derivatives in its call's order), read
as they are by both loops: nothing of its inputs is worked out step by step.

Once its inputs at t_k are set, a component's outputs that depend on them directly (direct feed-through) are read again into S's row k: the value a
consumer stepped after it gets at t_k is then the one of the inputs' true values at t_k, not
of the extrapolation that the previous step ended with (on the split half car this cuts the
coupling error at 10 ms threefold). After the last step, every component with
feed-through outputs gets its inputs' values at the end and its feed-through outputs are read
once more.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol, Sequence

import numpy as np

from cosim_opt.fmi.model import Grid

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
DISCARD = 2
TERMINATED = 100  # what master.c returns when an FMI 3 FMU asks to stop (no FMI status is this)
FMI2_LAST_SUCCESSFUL_TIME, FMI2_TERMINATED = 2, 3  # fmi2StatusKind
# the calls of a step by FMI version, by the index master.c reports in *which
CALLS = {1: ("fmiSetReal", "fmiSetRealInputDerivatives", "fmiDoStep", "fmiGetReal"),
         2: ("fmi2SetReal", "fmi2SetRealInputDerivatives", "fmi2DoStep", "fmi2GetReal"),
         3: ("fmi3SetFloat64", "fmi3SetRealInputDerivatives", "fmi3DoStep", "fmi3GetFloat64")}
SET_INPUTS, SET_DERIVATIVES, DO_STEP, GET_OUTPUTS = range(4)
EXTERNAL, PAST, FRESH = 0, 1, 2  # what feeds an input: the study, or a connection from a past or fresh step


def status_label(status: int) -> str:
    """'ERROR' for 3; '?' for a status no FMI standard defines."""
    return STATUS[status] if 0 <= status < len(STATUS) else "?"


@dataclass(frozen=True)
class ComponentPlan:
    """One component's part of a step, in the stepping order (a single FMU: the only one)."""

    name: str  # the component's name ('' for a single FMU)
    grid: Grid
    version: int  # the FMI major version: 1, 2 or 3
    interpolation: int  # input derivative orders it can get: 0, 1 or 2
    in_vr: np.ndarray  # uint32
    in_signal: np.ndarray  # int32: the column of S each input reads
    in_kind: np.ndarray  # int32: EXTERNAL, PAST or FRESH
    in_der: np.ndarray  # uint8 per input: it gets derivatives (interpolation > 0; fed ones where the study has rates)
    der_vr: np.ndarray  # uint32: the value references of fmi2SetRealInputDerivatives, order 1 then (if 2) order 2
    der_order: np.ndarray  # int32: the order of each
    row_start: int  # fed by the study alone, in one unit: its first column in StepPlan.R (-1: not so fed)
    connected: bool  # an input is fed by a connection
    only_fed: bool  # fed by the study alone, without derivatives or feed-through refreshed: see StepPlan.changed
    every: int  # outputs read after step k only where (k + 1) % every == 0: none of them feeds a connection
    out_vr: np.ndarray  # uint32
    out_signal: np.ndarray  # int32: the column of S each output is written to
    out_columns: Any  # the same as a slice where they follow each other (a fancy index's cost)
    refresh_vr: np.ndarray  # uint32: the outputs with direct feed-through, read again once inputs are set
    refresh_signal: np.ndarray  # int32
    in_gain: np.ndarray  # float64: each input gets in_gain * its signal + in_offset (units converted)
    in_offset: np.ndarray  # float64
    float32_in: np.ndarray  # bool per input: an FMI 3 Float32, set with fmi3SetFloat32
    float32_out: np.ndarray  # bool per output: an FMI 3 Float32, read with fmi3GetFloat32
    float32_refresh: np.ndarray  # bool per refreshed output

    @property
    def second_order(self) -> bool:  # what CallFailed asks of a call site
        return self.interpolation == 2 and bool(self.in_der.any())


@dataclass(frozen=True)
class StepPlan:
    """What one simulation sends its components: per component its calls, and the signal table."""

    grid: Grid
    components: tuple[ComponentPlan, ...]  # in stepping order
    signals: tuple[str, ...]  # the name of each column of S: the external ones first
    S: np.ndarray  # (n_steps + 1, n_signals): external columns filled, the others filled by the loop
    D1: np.ndarray  # (n_steps + 1, n_external): first derivatives of the external signals (but those in R)
    D2: np.ndarray  # second derivatives of the external signals
    R: np.ndarray  # (n_steps + 1, columns): per component fed by the study alone (row_start), its inputs'
    # values then the derivatives it is sent, in its call's order: read as they are, step after step
    changed: tuple[np.ndarray, ...]  # per component, uint8 per point: set the inputs before step k (row 0 is
    # set at initialisation); every step but where a component is only_fed: where its inputs' values changed
    layout: Layout  # what the plan is of the names alone

    @property
    def times(self) -> np.ndarray:
        return self.layout.times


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
    float32_in: tuple[bool, ...] = ()  # per input: an FMI 3 Float32 (none: no input is)
    float32_out: tuple[bool, ...] = ()  # per output


def plan_steps(grid: Grid, wiring: Sequence[Wiring], external: dict[str, np.ndarray],
               rates: dict[str, tuple[np.ndarray, ...]]) -> StepPlan:
    """external: signal name -> its value at every communication point; rates: signal name ->
    (ramp slopes, initial slopes, curvatures) as signals.fmu_inputs gives them. An external
    signal feeds one input: its derivatives are those its component takes (the initial slope
    and curvature at interpolation 2, the ramp's slope at 1); an external signal without rates
    gets none. A component whose inputs are all external, without derivatives or feed-through
    refreshed, gets them set only where they changed (an FMU input keeps its value until set)."""
    layout = _layout(grid, tuple(wiring), tuple(external), frozenset(rates))
    n_points = grid.n_steps + 1
    S = np.zeros((n_points, len(layout.signals)))
    D1, D2 = np.zeros((n_points, len(external))), np.zeros((n_points, len(external)))
    for i, values in enumerate(external.values()):  # the external signals are S's first columns
        S[:, i] = values
    for at, interpolation, name in layout.derivatives:
        ramp, initial, curvature = rates[name]
        D1[:, at] = initial if interpolation == 2 else ramp
        if interpolation == 2:
            D2[:, at] = curvature
    R = np.empty((n_points, layout.row_columns))
    for start, n, columns, rated, second in layout.rows:  # a component fed alone: its calls' values as they are
        R[:, start:start + n] = S[:, columns]
        for i, name in enumerate(rated):
            ramp, initial, curvature = rates[name]
            R[:, start + n + i] = initial if second else ramp
            if second:
                R[:, start + n + len(rated) + i] = curvature
    changed = []
    for c in layout.components:
        if c.only_fed:  # set where a value changed
            changed.append(np.zeros(n_points, dtype=np.uint8))
            values = R[:, c.row_start:c.row_start + c.in_vr.size]
            np.any(values[1:] != values[:-1], axis=1, out=changed[-1][1:].view(bool))
        else:
            changed.append(layout.every_step)
    return StepPlan(grid, layout.components, layout.signals, S, D1, D2, R, tuple(changed), layout)


@dataclass(frozen=True)
class Layout:
    """What a plan is of the names alone (the same design after design): the signals, each
    component's part, the external signals' derivatives to fill in D1 and D2 as (column,
    interpolation, name) for the components not fed alone (those get theirs in R); `compiled`:
    master.c's arguments of it, once made and checked (fmi/compiled.py)."""

    signals: tuple[str, ...]
    components: tuple[ComponentPlan, ...]
    derivatives: tuple[tuple[int, int, str], ...]
    row_columns: int  # StepPlan.R's
    rows: tuple[tuple[int, int, Any, tuple[str, ...], bool], ...]  # per component fed alone: (row_start, its
    # inputs, their columns of S, the signals with derivatives, second ones too): what StepPlan.R is filled with
    every_step: np.ndarray
    times: np.ndarray  # the grid's communication points
    compiled: dict[str, Any]


@lru_cache(maxsize=64)
def _layout(grid: Grid, wiring: tuple[Wiring, ...], external: tuple[str, ...], rated: frozenset[str]) -> Layout:
    names = list(external)
    for w in wiring:
        names += [s for _, s, _ in w.inputs if s not in names]
        names += [s for _, s in w.outputs if s not in names]
    column = {n: i for i, n in enumerate(names)}
    connected = {s for w in wiring for _, s, kind in w.inputs if kind != EXTERNAL}
    plans, derivatives, row_columns, rows = [], [], 0, []
    for w in wiring:
        der = [bool(w.interpolation) and (kind != EXTERNAL or name in rated) for _, name, kind in w.inputs]
        in_signal = np.array([column[s] for _, s, _ in w.inputs], dtype=np.int32)
        out_signal = np.array([column[s] for _, s in w.outputs], dtype=np.int32)
        only_fed = not any(der) and not w.refresh and all(kind == EXTERNAL for _, _, kind in w.inputs)
        every = 1 if any(s in connected for _, s in w.outputs) else grid.output_every
        unconverted = [(1.0, 0.0)] * len(w.inputs)
        der_vr = [vr for (vr, _, _), d in zip(w.inputs, der) if d]
        orders = [1] * len(der_vr) + ([2] * len(der_vr) if w.interpolation == 2 else [])
        fed = all(kind == EXTERNAL for _, _, kind in w.inputs) and all(
            conversion == (1.0, 0.0) for conversion in w.conversions)
        row_start = row_columns if fed and w.inputs else -1
        if row_start >= 0:
            rows.append((row_start, in_signal.size, _as_slice(in_signal),
                         tuple(name for (_, name, _), d in zip(w.inputs, der) if d), w.interpolation == 2))
            row_columns += len(w.inputs) + len(orders)
        else:
            derivatives += [(column[name], w.interpolation, name) for (_, name, kind), d in zip(w.inputs, der)
                            if d and kind == EXTERNAL]
        narrow = {vr for (vr, _), f in zip(w.outputs, w.float32_out) if f}
        plans.append(ComponentPlan(
            w.name, grid, w.version, w.interpolation,
            np.array([vr for vr, _, _ in w.inputs], dtype=np.uint32), in_signal,
            np.array([kind for _, _, kind in w.inputs], dtype=np.int32), np.array(der, dtype=np.uint8),
            np.array(der_vr * (len(orders) // max(len(der_vr), 1)), dtype=np.uint32), np.array(orders, dtype=np.int32),
            row_start, any(kind != EXTERNAL for _, _, kind in w.inputs), only_fed, every,
            np.array([vr for vr, _ in w.outputs], dtype=np.uint32),
            out_signal, _as_slice(out_signal),
            np.array([vr for vr, _ in w.refresh], dtype=np.uint32),
            np.array([column[s] for _, s in w.refresh], dtype=np.int32),
            np.array([g for g, _ in w.conversions or unconverted], dtype=np.float64),
            np.array([o for _, o in w.conversions or unconverted], dtype=np.float64),
            np.array(w.float32_in or [False] * len(w.inputs), dtype=bool),
            np.array(w.float32_out or [False] * len(w.outputs), dtype=bool),
            np.array([vr in narrow for vr, _ in w.refresh], dtype=bool)))
    every_step = np.ones(grid.n_steps + 1, dtype=np.uint8)
    return Layout(tuple(names), tuple(plans), tuple(derivatives), row_columns, tuple(rows), every_step,
                  np.ascontiguousarray(grid.times, dtype=float), {})


def _as_slice(columns: np.ndarray) -> Any:
    """Columns of S as a slice where they follow each other (a fancy index's cost), else as they are."""
    first = int(columns[0]) if columns.size else 0
    return slice(first, first + columns.size) if np.array_equal(columns, np.arange(first, first + columns.size)) \
        else columns


def input_values(plan: StepPlan, c: ComponentPlan, k: int) -> tuple[list[float], list[float], list[float]]:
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


class CallSite(Protocol):
    """What a failed call needs to know of the plan it was made in: a component's part of it."""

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


class ComponentFailed(Exception):
    """A component's call failed (an FMI call, CallFailed; its initialisation; or it asked to
    stop, StopRequested): `error` says what, `component` which."""

    def __init__(self, component: str, error: Exception) -> None:
        self.component, self.error = component, error
        super().__init__(f"component {component}: {error}")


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

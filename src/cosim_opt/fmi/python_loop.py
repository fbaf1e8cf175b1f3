"""The reference co-simulation loop, in Python through fmpy's methods: the compiled loop
(master.c's run_system) is tested against it, call for call, and it runs where no C compiler
is found, and for FMI 1.0 components and FMI 3 Float32 inputs or outputs (which the compiled
loop does not cover)."""
from __future__ import annotations

import ctypes
from typing import Any, Callable, Sequence

import numpy as np

from cosim_opt.fmi.plan import (DO_STEP, FMI3_ASKED, GET_OUTPUTS, SET_DERIVATIVES, SET_INPUTS, CallFailed,
                                ComponentFailed, ComponentPlan, StepPlan, StopRequested, converted, input_values,
                                step_failure)


def setter(fmu: Any, version: int, float32: np.ndarray) -> Callable[[list[int], list[float]], Any]:
    """Set inputs by value reference, FMI 3 Float32 ones (float32[i]) with fmi3SetFloat32."""
    if not float32.any():
        return fmu.setFloat64 if version == 3 else fmu.setReal
    wide, narrow = np.flatnonzero(~float32).tolist(), np.flatnonzero(float32).tolist()

    def set_split(vr: list[int], row: list[float]) -> None:
        if wide:
            fmu.setFloat64([vr[i] for i in wide], [row[i] for i in wide])
        fmu.setFloat32([vr[i] for i in narrow], [row[i] for i in narrow])
    return set_split


def getter(fmu: Any, version: int, float32: np.ndarray) -> Callable[[list[int]], Any]:
    """Read outputs by value reference, FMI 3 Float32 ones (float32[i]) with fmi3GetFloat32."""
    if not float32.any():
        return fmu.getFloat64 if version == 3 else fmu.getReal

    def get_split(vr: list[int]) -> np.ndarray:
        row, picked = np.empty(len(vr)), np.asarray(vr)
        row[~float32] = fmu.getFloat64(picked[~float32].tolist()) if (~float32).any() else []
        row[float32] = fmu.getFloat32(picked[float32].tolist())
        return row
    return get_split


def fmi3_step(fmu: Any) -> Callable[[float, float], tuple[int, bool, float]]:
    """fmi3DoStep called directly, so that terminateSimulation is seen whatever the status
    (fmpy's doStep raises on a discard before it returns the out-arguments)."""
    do_step = fmu.dll.fmi3DoStep  # fmpy has declared its argtypes and restype (int)
    event, terminate, early, last = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()

    def step(t: float, h: float) -> tuple[int, bool, float]:
        status = do_step(fmu.component, t, h, True, ctypes.byref(event), ctypes.byref(terminate),
                         ctypes.byref(early), ctypes.byref(last))
        if terminate.value and status <= 2:  # as master.c: a stop asked with OK, warning or discard
            raise StopRequested(float(last.value), FMI3_ASKED)
        return int(status), bool(terminate.value), float(last.value)
    return step


class _Component:
    """One initialised fmpy FMU1Slave / FMU2Slave / FMU3Slave and its part of the plan."""

    def __init__(self, fmu: Any, c: ComponentPlan, plan: StepPlan, changed: np.ndarray) -> None:
        self.fmu, self.c = fmu, c
        self.set_inputs = setter(fmu, c.version, c.float32_in)
        self.get_outputs = getter(fmu, c.version, c.float32_out)
        self.get_refreshed = getter(fmu, c.version, c.float32_refresh)
        self.step3 = fmi3_step(fmu) if c.version == 3 else None
        self.vr, self.out_vr, self.refresh_vr = c.in_vr.tolist(), c.out_vr.tolist(), c.refresh_vr.tolist()
        self.der = np.flatnonzero(c.in_der).tolist()
        self.der_vr, self.der_order = c.der_vr.tolist(), c.der_order.tolist()
        self.changed = changed.tolist()
        # fed by the study alone: its values and derivatives per step read as they are, as master.c does
        n, start = c.in_vr.size, c.row_start
        self.rows = plan.R[:, start:start + n].tolist() if start >= 0 else None
        self.sent = plan.R[:, start + n:start + n + c.der_vr.size].tolist() if start >= 0 else None
        out = c.out_signal.tolist()  # a contiguous run of S's columns: written as a slice (fancy indexing's cost)
        self.out_columns: Any = slice(out[0], out[-1] + 1) if out and out == list(range(out[0], out[-1] + 1)) \
            else c.out_signal

    def call(self, which: int, point: int, function: Callable[..., Any], *args: Any) -> Any:
        try:
            return function(*args)
        except Exception as e:  # fmpy raises FMICallException(function, status) above warning
            status = getattr(e, "status", 3)
            raise step_failure(self.fmu, self.c, which, point, status if isinstance(status, int) else 3) from None

    def step(self, plan: StepPlan, k: int, t: float, h: float) -> None:
        """Step k; at k = n_steps only the inputs at the end, where feed-through outputs are read again."""
        c, last = self.c, k == plan.grid.n_steps
        if self.vr and (self.refresh_vr if last else self.changed[k]):
            if self.rows is not None:
                values = self.rows[k]
            else:
                values, d1, d2 = (converted(c, plan.S[k, c.in_signal].tolist()), [], []) if last \
                    else input_values(plan, c, k)
            self.call(SET_INPUTS, k, self.set_inputs, self.vr, values)
            if self.refresh_vr:
                plan.S[k, c.refresh_signal] = self.call(GET_OUTPUTS, k, self.get_refreshed, self.refresh_vr)
            if self.der and not last:
                ders = self.sent[k] if self.sent is not None else [d1[i] for i in self.der] + (
                    [d2[i] for i in self.der] if c.interpolation == 2 else [])
                self.call(SET_DERIVATIVES, k, self.fmu.setRealInputDerivatives, self.der_vr, self.der_order, ders)
        if last:
            return
        if self.step3 is not None:
            status, _, _ = self.step3(t, h)
            if status > 1:
                raise CallFailed(c, DO_STEP, k, status)
        else:
            self.call(DO_STEP, k, self.fmu.doStep, t, h)
        if self.out_vr and (k + 1) % c.every == 0:
            plan.S[k + 1, self.out_columns] = self.call(GET_OUTPUTS, k + 1, self.get_outputs, self.out_vr)


def run_python_loop(fmus: Sequence[Any], plan: StepPlan) -> None:
    """Step initialised fmpy instances (in the plan's order) through it; outputs into plan.S."""
    n, h, t = plan.grid.n_steps, plan.grid.step_s, plan.times.tolist()
    components = [_Component(f, c, plan, changed) for f, c, changed in zip(fmus, plan.components, plan.changed)]
    for k in range(n + 1):
        for component in components:
            try:
                component.step(plan, k, t[k], h)
            except (CallFailed, StopRequested) as e:
                raise ComponentFailed(component.c.name, e) from None

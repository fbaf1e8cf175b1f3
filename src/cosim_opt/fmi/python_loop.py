"""The reference co-simulation loop, in Python through fmpy's methods: the compiled loop
(master.c) is tested against it, and it runs where no C compiler is found, for FMI 1.0, and
for FMI 3 Float32 inputs or outputs."""
from __future__ import annotations

import ctypes
from typing import Any, Callable

import numpy as np

from cosim_opt.fmi.plan import (DO_STEP, FMI3_ASKED, GET_OUTPUTS, SET_DERIVATIVES, SET_INPUTS, CallFailed, StepPlan,
                                StopRequested, step_failure)


def _setter(fmu: Any, plan: StepPlan) -> Callable[[list[float]], Any]:
    """Set all the inputs at once, Float32 ones with fmi3SetFloat32."""
    in_vr = plan.in_vr.tolist()
    if not plan.float32_in.any():
        set_real = fmu.setFloat64 if plan.fmi3 else fmu.setReal
        return lambda row: set_real(in_vr, row)
    wide, narrow = np.flatnonzero(~plan.float32_in).tolist(), np.flatnonzero(plan.float32_in).tolist()

    def set_split(row: list[float]) -> None:
        if wide:
            fmu.setFloat64([in_vr[i] for i in wide], [row[i] for i in wide])
        fmu.setFloat32([in_vr[i] for i in narrow], [row[i] for i in narrow])
    return set_split


def _getter(fmu: Any, plan: StepPlan) -> Callable[[], Any]:
    """Read all the outputs at once, Float32 ones with fmi3GetFloat32."""
    out_vr = plan.out_vr.tolist()
    if not plan.float32_out.any():
        get_real = fmu.getFloat64 if plan.fmi3 else fmu.getReal
        return lambda: get_real(out_vr)
    narrow = plan.float32_out
    wide_vr, narrow_vr = plan.out_vr[~narrow].tolist(), plan.out_vr[narrow].tolist()

    def get_split() -> np.ndarray:
        row = np.empty(len(out_vr))
        row[~narrow] = fmu.getFloat64(wide_vr) if wide_vr else []
        row[narrow] = fmu.getFloat32(narrow_vr)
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
        return int(status), bool(terminate.value), float(last.value)
    return step


def run_python_loop(fmu: Any, plan: StepPlan, Y: np.ndarray) -> None:
    """Step an initialised fmpy FMU1Slave / FMU2Slave / FMU3Slave through the plan, outputs into Y."""

    def call(which: int, point: int, function: Callable[..., Any], *args: Any) -> Any:
        try:
            return function(*args)
        except Exception as e:  # fmpy raises FMICallException(function, status) above warning
            status = getattr(e, "status", 3)
            raise step_failure(fmu, plan, which, point, status if isinstance(status, int) else 3) from None

    set_inputs, get_outputs = _setter(fmu, plan), _getter(fmu, plan)
    step3 = fmi3_step(fmu) if plan.fmi3 else None
    der_vr, orders = plan.der_vr.tolist(), plan.orders.tolist()
    rows, derivatives, changed = plan.U.tolist(), plan.D.tolist(), plan.changed.tolist()
    t, h, every = plan.times.tolist(), plan.grid.step_s, plan.grid.output_every
    Y[0] = call(GET_OUTPUTS, 0, get_outputs)
    for k in range(plan.grid.n_steps):
        if plan.in_vr.size and changed[k]:
            call(SET_INPUTS, k, set_inputs, rows[k])
        if der_vr:
            call(SET_DERIVATIVES, k, fmu.setRealInputDerivatives, der_vr, orders, derivatives[k])
        if step3 is not None:
            status, terminate, last = step3(t[k], h)
            if terminate and status <= 2:  # as master.c: a stop asked with OK, warning or discard
                raise StopRequested(last, FMI3_ASKED)
            if status > 1:
                raise CallFailed(plan, DO_STEP, k, status)
        else:
            call(DO_STEP, k, fmu.doStep, t[k], h)
        if (k + 1) % every == 0:
            Y[(k + 1) // every] = call(GET_OUTPUTS, k + 1, get_outputs)

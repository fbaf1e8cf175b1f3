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
    if True not in float32.tolist():  # (a list's test: a tenth of .any()'s time on a few values)
        whole: Callable[[list[int], list[float]], Any] = fmu.setFloat64 if version == 3 else fmu.setReal
        return whole
    wide, narrow = np.flatnonzero(~float32).tolist(), np.flatnonzero(float32).tolist()

    def set_split(vr: list[int], row: list[float]) -> None:
        if wide:
            fmu.setFloat64([vr[i] for i in wide], [row[i] for i in wide])
        fmu.setFloat32([vr[i] for i in narrow], [row[i] for i in narrow])
    return set_split


def getter(fmu: Any, version: int, float32: np.ndarray) -> Callable[[list[int]], Any]:
    """Read outputs by value reference, FMI 3 Float32 ones (float32[i]) with fmi3GetFloat32."""
    if True not in float32.tolist():  # (a list's test: a tenth of .any()'s time on a few values)
        read: Callable[[list[int]], Any] = fmu.getFloat64 if version == 3 else fmu.getReal
        return read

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


def _steps(fmu: Any, c: ComponentPlan, plan: StepPlan, changed: np.ndarray) -> tuple[Callable[[int], None],
                                                                                  Callable[[], None]]:
    """One initialised fmpy FMU1Slave / FMU2Slave / FMU3Slave's part of the plan: (its step k, for
    k < n_steps; its inputs at the end, where feed-through outputs are read again). Everything
    a step needs is made here once, for a step that only calls (closures' locals: the cheapest
    Python has)."""
    set_inputs, get_outputs = setter(fmu, c.version, c.float32_in), getter(fmu, c.version, c.float32_out)
    get_refreshed = getter(fmu, c.version, c.float32_refresh)
    step3 = fmi3_step(fmu) if c.version == 3 else None
    do_step = fmu.doStep
    set_derivatives: Any = getattr(fmu, "setRealInputDerivatives", None)  # none in FMI 3, which gets no derivatives
    vr, out_vr, refresh_vr = c.in_vr.tolist(), c.out_vr.tolist(), c.refresh_vr.tolist()
    der, der_vr, der_order = np.flatnonzero(c.in_der).tolist(), c.der_vr.tolist(), c.der_order.tolist()
    second, every, S, t, h = c.interpolation == 2, c.every, plan.S, plan.times.tolist(), plan.grid.step_s
    sets = changed.tolist()
    # fed by the study alone: its values and derivatives per step read as they are, as master.c does
    n, start = c.in_vr.size, c.row_start
    rows = plan.R[:, start:start + n].tolist() if start >= 0 else None
    sent = plan.R[:, start + n:start + n + c.der_vr.size].tolist() if start >= 0 else []
    out_columns = c.out_columns

    def failed(e: Exception, which: int, point: int) -> Exception:
        if isinstance(e, (CallFailed, StopRequested)):
            return e
        status = getattr(e, "status", 3)  # fmpy raises FMICallException(function, status) above warning
        return step_failure(fmu, c, which, point, status if isinstance(status, int) else 3)

    def step(k: int) -> None:
        which, point = SET_INPUTS, k
        try:
            if vr and sets[k]:
                if rows is not None:
                    values, ders = rows[k], sent[k]
                else:
                    values, d1, d2 = input_values(plan, c, k)
                    ders = [d1[i] for i in der] + ([d2[i] for i in der] if second else [])
                set_inputs(vr, values)
                if refresh_vr:
                    which = GET_OUTPUTS
                    S[k, c.refresh_signal] = get_refreshed(refresh_vr)
                if der_vr:
                    which = SET_DERIVATIVES
                    set_derivatives(der_vr, der_order, ders)
            which = DO_STEP
            if step3 is not None:
                status, _, _ = step3(t[k], h)
                if status > 1:
                    raise CallFailed(c, DO_STEP, k, status)
            else:
                do_step(t[k], h)
            if out_vr and (k + 1) % every == 0:
                which, point = GET_OUTPUTS, k + 1
                S[k + 1, out_columns] = get_outputs(out_vr)
        except Exception as e:
            raise failed(e, which, point) from None

    def end() -> None:
        k = plan.grid.n_steps
        if not (vr and refresh_vr):
            return
        which = SET_INPUTS
        try:
            set_inputs(vr, rows[k] if rows is not None else converted(c, S[k, c.in_signal].tolist()))
            which = GET_OUTPUTS
            S[k, c.refresh_signal] = get_refreshed(refresh_vr)
        except Exception as e:
            raise failed(e, which, k) from None
    return step, end


def run_python_loop(fmus: Sequence[Any], plan: StepPlan) -> None:
    """Step initialised fmpy instances (in the plan's order) through it; outputs into plan.S."""
    parts = [(c.name, *_steps(f, c, plan, changed)) for f, c, changed in zip(fmus, plan.components, plan.changed)]
    name = ""
    try:
        if len(parts) == 1:  # a single FMU: no loop over one component
            name, step, _ = parts[0]
            for k in range(plan.grid.n_steps):
                step(k)
        else:
            for k in range(plan.grid.n_steps):
                for name, step, _ in parts:
                    step(k)
        for name, _, end in parts:
            end()
    except (CallFailed, StopRequested) as e:
        raise ComponentFailed(name, e) from None

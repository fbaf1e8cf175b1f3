"""The reference co-simulation loop, in Python through fmpy's methods: the compiled loop
(master.c) is tested against it, and it runs where no C compiler is found."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from cosim_opt.fmi.plan import DO_STEP, GET_OUTPUTS, SET_DERIVATIVES, SET_INPUTS, CallFailed, StepPlan


def run_python_loop(fmu: Any, plan: StepPlan, Y: np.ndarray) -> None:
    """Step an initialised fmpy FMU2Slave / FMU3Slave through the plan, outputs into Y."""
    set_real, get_real = (fmu.setFloat64, fmu.getFloat64) if plan.fmi3 else (fmu.setReal, fmu.getReal)

    def call(which: int, point: int, function: Callable[..., Any], *args: Any) -> Any:
        try:
            return function(*args)
        except Exception as e:  # fmpy raises FMICallException(function, status) above warning
            status = getattr(e, "status", 3)
            raise CallFailed(plan, which, point, status if isinstance(status, int) else 3) from None

    in_vr, out_vr = plan.in_vr.tolist(), plan.out_vr.tolist()
    der_vr, orders = plan.der_vr.tolist(), plan.orders.tolist()
    rows, derivatives, changed = plan.U.tolist(), plan.D.tolist(), plan.changed.tolist()
    t, h, every = plan.times.tolist(), plan.grid.step_s, plan.grid.output_every
    Y[0] = call(GET_OUTPUTS, 0, get_real, out_vr)
    for k in range(plan.grid.n_steps):
        if in_vr and changed[k]:
            call(SET_INPUTS, k, set_real, in_vr, rows[k])
        if der_vr:
            call(SET_DERIVATIVES, k, fmu.setRealInputDerivatives, der_vr, orders, derivatives[k])
        call(DO_STEP, k, fmu.doStep, t[k], h)
        if (k + 1) % every == 0:
            Y[(k + 1) // every] = call(GET_OUTPUTS, k + 1, get_real, out_vr)

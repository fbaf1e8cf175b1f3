"""A model-exchange-only FMU simulated by FMPy's CVODE solver (state events handled by FMPy),
with the inputs and outputs of a co-simulation: the input samples at the communication
points (FMPy interpolates them linearly; a constant input is set once, as a start value), the
outputs on the output grid.

FMPy (0.3.x) sets the inputs at its output points and wherever CVODE evaluates the FMU's event
indicators, not in each evaluation of the derivatives: between those, the derivatives see the
input last set, so a fast-changing input is followed less closely than CVODE's tolerance says
(tests/test_fmi_kinds.py measures it). Denser output points do not help (CVODE steps past them
and interpolates back), so the outputs are asked for on the study's output grid alone."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.fmi.model import Grid, ModelDescription
from cosim_opt.fmi.plan import StopRequested

SOLVER = "CVode"
RELATIVE_TOLERANCE = 1e-6


def recorded_bytes_per_row(n_outputs: int) -> int:
    """What a simulation holds per output row besides the study's arrays: FMPy records each row
    as a tuple of Python floats in a list (time and the outputs), then an array of them, and the
    outputs are interpolated onto the grid (measured: 146 bytes a row for one output)."""
    return 64 + 40 * (1 + n_outputs) + 8 * n_outputs


def constant_inputs(model_description: ModelDescription, inputs: dict[str, np.ndarray]) -> dict[str, float]:
    """The inputs that keep one value all along, each as that value: FMPy sets them once, as start
    values, instead of interpolating a table of every step at each of its output points and
    events (which made a simulation twice as slow as FMPy alone). FMI 1.0 sets a start value
    only on a variable that declares one: there, an input without one keeps its table."""
    declared = {v.name: v.start is not None for v in model_description.modelVariables}
    fmi1 = model_description.fmiVersion == "1.0"
    return {name: float(values[0]) for name, values in inputs.items()
            if len(values) and np.all(values == values[0]) and (declared.get(name, False) or not fmi1)}


def simulate_model_exchange(unzipdir: Path, model_description: ModelDescription, *, grid: Grid,
                            start_values: dict[str, Any], inputs: dict[str, np.ndarray], outputs: list[str],
                            logger: Any, debug_logging: bool) -> np.ndarray:
    """The outputs at grid.output_times, shape (n, len(outputs)); StopRequested where the FMU asked
    to stop before the end; FMPy's exceptions propagate."""
    from fmpy import simulate_fmu
    constant = constant_inputs(model_description, inputs)
    varying = {name: values for name, values in inputs.items() if name not in constant}
    signal = None
    if varying:
        signal = np.zeros(grid.n_steps + 1, dtype=[("time", float)] + [(name, float) for name in varying])
        signal["time"] = grid.times
        for name, values in varying.items():
            signal[name] = values
    result = simulate_fmu(str(unzipdir), validate=False, start_time=0.0, stop_time=grid.stop_time_s,
                          solver=SOLVER, relative_tolerance=RELATIVE_TOLERANCE,
                          output_interval=grid.step_s * grid.output_every, record_events=True,
                          fmi_type="ModelExchange", start_values={**start_values, **constant}, input=signal,
                          output=outputs, model_description=model_description, logger=logger,
                          debug_logging=debug_logging)
    times = grid.output_times
    if result["time"][-1] < grid.stop_time_s - 1e-9 * max(1.0, grid.stop_time_s):  # FMPy stops where the FMU asks
        raise StopRequested(float(result["time"][-1]), "its model exchange interface set terminateSimulation")
    # the output points are among FMPy's rows (with the events', recorded to see where it stopped)
    return np.column_stack([np.interp(times, result["time"], result[name]) for name in outputs]) if outputs \
        else np.zeros((times.size, 0))

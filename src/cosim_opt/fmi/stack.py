"""The one co-simulation stack under both runners (a single FMU is a system of one component
whose inputs are all external): a plan's components initialised together, stepped by the
compiled loop (master.c) or the Python reference loop, and a failure as a SimulationError."""
from __future__ import annotations

from typing import Any, Protocol, Sequence

import numpy as np

from cosim_opt.errors import SimulationError
from cosim_opt.fmi.compiled import compiled_loop, covers, run_compiled_loop
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.plan import EXTERNAL, CallFailed, ComponentFailed, StepPlan, StopRequested, converted, status_label
from cosim_opt.fmi.python_loop import getter, run_python_loop, setter


class Handle(Protocol):
    """One component's FMU, opened once (fmi.runner.FmuRunner)."""

    def fresh_instance(self) -> Any: ...
    def set_start_values(self, fmu: Any, parameters: dict[str, float]) -> None: ...


def simulate_plan(handles: Sequence[Handle], plan: StepPlan, start_values: Sequence[dict[str, float]], *,
                  compiled: bool, sources: dict[int, tuple[int, int]] | None = None) -> str | None:
    """Reset, initialise and step the components (in the plan's order) through the plan, their
    outputs into plan.S; returns why the Python loop ran where the compiled one could not (None:
    it did not, or was not asked for). sources: a connected input's signal -> (the component in
    plan order, the value reference) of the output behind it. Any failure is a ComponentFailed."""
    fmus: list[Any] = []
    name = ""
    try:
        for handle, c in zip(handles, plan.components):
            name = c.name
            fmus.append(handle.fresh_instance())
        _initialise(handles, fmus, plan, start_values, sources or {})
    except ComponentFailed:
        raise
    except Exception as e:
        raise ComponentFailed(name, e) from None
    library, why_not = compiled_loop() if compiled else (None, None)
    reason = covers(plan) if library is not None else why_not
    if library is not None and reason is None:
        run_compiled_loop(library, fmus, plan)
    else:
        run_python_loop(fmus, plan)
    return reason


def _initialise(handles: Sequence[Handle], fmus: list[Any], plan: StepPlan, start_values: Sequence[dict[str, float]],
                sources: dict[int, tuple[int, int]]) -> None:
    """Start values set, every component through initialisation (FMI 1.0: fmiInitializeSlave once
    its inputs are set, having no initialisation mode), the values at t = 0 in S's first row
    (connections resolved in the stepping order)."""
    grid: Grid = plan.grid
    at = ""
    try:
        for handle, fmu, c, values in zip(handles, fmus, plan.components, start_values):
            at = c.name
            if c.version == 2:
                fmu.setupExperiment(startTime=0.0, stopTime=grid.stop_time_s)
            handle.set_start_values(fmu, values)
            if c.version == 3:
                fmu.enterInitializationMode(startTime=0.0, stopTime=grid.stop_time_s)
            elif c.version == 2:
                fmu.enterInitializationMode()
        for fmu, c in zip(fmus, plan.components):  # inputs at t = 0, sources read in initialisation mode
            at = c.name
            if c.connected:
                for s, kind in zip(c.in_signal.tolist(), c.in_kind.tolist()):
                    if kind != EXTERNAL:
                        component, vr = sources[s]
                        source = plan.components[component]
                        plan.S[0, s] = getter(fmus[component], source.version, np.zeros(1, dtype=bool))([vr])[0]
            if c.in_vr.size:
                first = plan.R[0, c.row_start:c.row_start + c.in_vr.size].tolist() if c.row_start >= 0 \
                    else converted(c, plan.S[0, c.in_signal].tolist())
                setter(fmu, c.version, c.float32_in)(c.in_vr.tolist(), first)
            if c.version == 1:
                fmu.initialize(tStart=0.0, stopTime=grid.stop_time_s)
        for fmu, c in zip(fmus, plan.components):
            at = c.name
            if c.version > 1:
                fmu.exitInitializationMode()
        connected = any(c.connected for c in plan.components)
        for _ in range(2 if connected else 1):  # outputs at t = 0; again, so that feed-through sees its inputs
            for fmu, c in zip(fmus, plan.components):
                at = c.name
                if c.connected:
                    setter(fmu, c.version, c.float32_in)(c.in_vr.tolist(),
                                                         converted(c, plan.S[0, c.in_signal].tolist()))
                if c.out_vr.size:
                    plan.S[0, c.out_columns] = getter(fmu, c.version, c.float32_out)(c.out_vr.tolist())
    except Exception as e:
        raise ComponentFailed(at, e) from None


def simulation_error(subject: str, where: str, error: Exception, log: list[str]) -> SimulationError:
    """A failed simulation of `subject` (an FMU's or a system's file name) as the SimulationError
    it is: the FMU asked to stop, or a call failed (with its function, status and time); where:
    the component, or '' for a single FMU."""
    place = f"{where}: " if where else ""
    if isinstance(error, StopRequested):
        return SimulationError(f"simulation of {subject} stopped early: {place}{error}", log, time_s=error.time_s)
    status = getattr(error, "status", None)
    return SimulationError(f"simulation of {subject} failed: {place}{error}", log,
                           function=getattr(error, "function", None),
                           time_s=error.time_s if isinstance(error, CallFailed) else None,
                           status=status_label(status) if isinstance(status, int) and 0 <= status < 6 else None)


def read_outputs(plan: StepPlan, read_as: Sequence[str], outputs: Sequence[str], subject: str,
                 log: Sequence[str], conversions: dict[str, tuple[float, float]] | None = None,
                 inputs: Sequence[str] = ()) -> np.ndarray:
    """The requested outputs at the output points (each read from its signal, a connected input
    the study reads in its own unit), checked finite."""
    columns = [plan.signals.index(s) for s in read_as]
    if columns and columns == list(range(columns[0], columns[0] + len(columns))):  # a slice: no fancy index
        Y = np.ascontiguousarray(plan.S[:: plan.grid.output_every, columns[0]:columns[0] + len(columns)])
    else:
        Y = np.ascontiguousarray(plan.S[:: plan.grid.output_every][:, columns])
    for j, name in enumerate(outputs if conversions else ()):
        if conversions and name not in inputs and name in conversions:
            gain, offset = conversions[name]
            Y[:, j] = gain * Y[:, j] + offset
    if not np.isfinite(Y).all():
        bad = [outputs[j] for j in range(len(outputs)) if not np.all(np.isfinite(Y[:, j]))]
        raise SimulationError(f"simulation of {subject} produced non-finite values in {', '.join(bad)}", log)
    return Y

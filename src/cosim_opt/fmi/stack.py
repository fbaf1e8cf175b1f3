"""The one co-simulation stack under both runners (a single FMU is a system of one component
whose inputs are all external): a plan's components initialised together, stepped by the
compiled loop (master.c) or the Python reference loop, and a failure as a SimulationError.
`Stack.simulate` is the whole of a simulation for both: FmuRunner.simulate is its call with one
component, SystemRunner.simulate its call with many."""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from cosim_opt.errors import SimulationError
from cosim_opt.fmi.compiled import compiled_loop, covers, run_compiled_loop
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.plan import (EXTERNAL, CallFailed, ComponentFailed, StepPlan, StopRequested, Wiring, converted,
                                plan_steps, status_label)
from cosim_opt.fmi.python_loop import getter, run_python_loop, setter


class Handle(Protocol):
    """One component's FMU, opened once (fmi.runner.FmuRunner)."""

    path: Path
    second_order_inputs: bool  # False once it has refused second input derivatives

    def fresh_instance(self) -> Any: ...
    def set_start_values(self, fmu: Any, parameters: dict[str, float]) -> None: ...
    def discard_instance(self) -> None: ...
    def problem_log(self) -> list[str]: ...


Wire = Callable[[list[str], list[str]], tuple[list[Wiring], list[str]]]


class Stack:
    """What a runner keeps of its simulations: each set of names wired once (reused design after
    design), and why the last plan needed the Python loop. Its components and wiring come with
    each call, so that no runner holds itself (one freed as soon as it is dropped)."""

    def __init__(self, subject: str) -> None:
        self.subject = subject  # the file name in failure reasons
        self.python_reason: str | None = None
        self._wirings: dict[tuple[Any, ...], tuple[list[Wiring], list[str]]] = {}

    def simulate(self, components: Sequence[tuple[str, Handle]], wire: Wire, grid: Grid,
                 start_values: Sequence[dict[str, float]], inputs: dict[str, np.ndarray], outputs: list[str],
                 input_rates: dict[str, tuple[np.ndarray, ...]] | None, *, compiled: bool,
                 conversions: dict[str, tuple[float, float]] | None = None) -> np.ndarray:
        """The outputs at grid.output_times (see FmuRunner.simulate) of a system of one component or
        many: components, each its name ('' for a single FMU) and its handle, in stepping order;
        start_values per component; wire(inputs, outputs), each component's Wiring and the signal
        each output is read from, as their second_order_inputs allow. Planned, initialised, stepped
        and read; again with first input derivatives where a component refuses second ones."""
        handles = [handle for _, handle in components]
        while True:
            key = (tuple(inputs), tuple(outputs), tuple(h.second_order_inputs for h in handles))
            if key not in self._wirings:  # the same names design after design: wired once
                self._wirings[key] = wire(list(inputs), outputs)
            wiring, read_as = self._wirings[key]
            rates = {k: v for k, v in (input_rates or {}).items() if k in inputs}
            plan = plan_steps(grid, wiring, {k: np.asarray(v, dtype=float) for k, v in inputs.items()}, rates)
            try:
                self.python_reason = simulate_plan(handles, plan, start_values, compiled=compiled,
                                                   sources=_sources(plan))
            except ComponentFailed as failed:
                if not self._refused_second_order(components, failed.component, failed.error):
                    raise self._failure(components, failed.component, failed.error) from None
            except Exception as e:
                raise self._failure(components, "", e) from None
            else:
                return read_outputs(plan, read_as, outputs, self.subject, lambda: log(components), conversions,
                                    list(inputs))

    def _refused_second_order(self, components: Sequence[tuple[str, Handle]], component: str,
                              error: Exception) -> bool:
        """Where the component refused second input derivatives at the first step: it gets first
        ones from now on (one warning), every instance made anew for the simulation again."""
        handle = dict(components).get(component)
        if handle is None or not (isinstance(error, CallFailed) and error.refuses_second_order
                                  and handle.second_order_inputs):
            return False
        for _, h in components:  # after a failed call an instance's state is undefined
            h.discard_instance()
        handle.second_order_inputs = False
        who = f"component {component} of {self.subject}" if component else self.subject
        gets = "its inputs as ramps" if component else "the road as a ramp"
        warnings.warn(f"{who} refuses second input derivatives: it gets {gets} across each step "
                      "(first derivatives only)", RuntimeWarning, stacklevel=4)
        return True

    def _failure(self, components: Sequence[tuple[str, Handle]], component: str, error: Exception) -> SimulationError:
        """The failure as a SimulationError naming the component (of a system), with the log as it
        stood; every instance discarded, its state undefined after a failed call."""
        problems = log(components)
        for _, h in components:
            h.discard_instance()
        handle = dict(components).get(component) if component else None
        where = f"component {component} ({handle.path.name})" if handle is not None else ""
        return simulation_error(self.subject, where, error, problems)


def log(components: Sequence[tuple[str, Handle]]) -> list[str]:
    """The components' problem logs (a system's, each message after its component's name)."""
    return [f"{name}: {m}" if name else m for name, h in components for m in h.problem_log()]


def _sources(plan: StepPlan) -> dict[int, tuple[int, int]]:
    """A connected input's signal -> (the component in plan order, the value reference) of the
    output behind it."""
    if not any(c.connected for c in plan.components):
        return {}
    behind = {s: (i, vr) for i, c in enumerate(plan.components)
              for s, vr in zip(c.out_signal.tolist(), c.out_vr.tolist())}
    return {s: behind[s] for c in plan.components for s, kind in zip(c.in_signal.tolist(), c.in_kind.tolist())
            if kind != EXTERNAL}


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
                 log: Sequence[str] | Callable[[], Sequence[str]],
                 conversions: dict[str, tuple[float, float]] | None = None, inputs: Sequence[str] = ()) -> np.ndarray:
    """The requested outputs at the output points (each read from its signal, a connected input
    the study reads in its own unit), checked finite; log: the messages for a failure, or what
    reads them (from C: only for a failure)."""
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
        raise SimulationError(f"simulation of {subject} produced non-finite values in {', '.join(bad)}",
                              log() if callable(log) else log)
    return Y

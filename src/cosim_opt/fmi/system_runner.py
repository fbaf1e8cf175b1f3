"""The system runner: a system of FMUs (fmi/system.py) opened once per process and simulated
for many designs, with the same `simulate()` as an FmuRunner, its variables addressed
`component.variable`.

Each component is an FmuRunner of its own (unpacked, checked in a child process, instantiated
once, reset per simulation). A simulation sets every component's bound and designed values,
initialises them all (connected inputs from their sources' values, in the stepping order),
then steps them together at the study's step: in the compiled loop (master.c's run_system),
or the Python reference loop (fmi/system_loop.py) where none can be built. Gauss-Seidel in
the order of System.order by default; Jacobi (every connection extrapolated from the past
step) with `master="jacobi"`. A connection between two units hands on its source's value
converted (System.conversions), to the component and to the study that reads the input.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import FmuError, SimulationError, SystemDescriptionError
from cosim_opt.fmi.compiled import compiled_loop, run_compiled_system_loop
from cosim_opt.fmi.model import Grid, Variable, step_problem
from cosim_opt.fmi.plan import CallFailed, StopRequested, status_label
from cosim_opt.fmi.loop_info import fmu_logging_requested, loop_info_for
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system import MASTERS, Component, System, read_system, split_name, system_problems
from cosim_opt.fmi.system_loop import (EXTERNAL, FRESH, PAST, ComponentFailed, SystemPlan, Wiring, converted,
                                       plan_system, run_python_system_loop)

class SystemRunner:
    """A system of FMUs, opened once per process and reset per simulation."""

    def __init__(self, path: str | Path, *, workdir: str | Path | None = None, debug_logging: bool | None = None,
                 master: str = "gauss-seidel") -> None:
        if master not in MASTERS:
            raise FmuError(f"master {master!r} is not one of {', '.join(MASTERS)}")
        self.path = Path(path)
        self.master = master
        self.runners: dict[str, FmuRunner] = {}
        self.system: System = read_system(self.path, workdir)
        try:
            problems = system_problems(self.system)
            if problems:
                raise SystemDescriptionError([p if p.startswith(f"{self.path.name}: ") else f"{self.path.name}: {p}"
                                              for p in problems])
            self.conversions: dict[str, tuple[float, float]] = self.system.conversions()
            self.debug_logging = fmu_logging_requested() if debug_logging is None else debug_logging
            self.order = self.system.order()
            for name in self.order:
                self.runners[name] = FmuRunner(self.system.components[name].fmu, workdir=workdir,
                                               debug_logging=self.debug_logging)
        except BaseException:
            self.close()
            raise
        self.variables: dict[str, Variable] = self.system.variables
        self.sources = self.system.sources()
        self.use_compiled_loop = True  # False: the Python reference loop (the tests compare with it)
        self.second_order = {name: True for name in self.order}  # until a component refuses them
        self._python_reason: str | None = None
        self._at = ""
        self._wirings: dict[tuple[Any, ...], tuple[list[Wiring], list[str]]] = {}

    # -- what it is ----------------------------------------------------------------
    @property
    def components(self) -> dict[str, Component]:
        return self.system.components

    @property
    def guid(self) -> str:
        return "+".join(f"{c.name}:{c.model_description.guid}" for c in self.components.values())

    @property
    def loop_info(self) -> dict[str, Any]:
        info = loop_info_for(self.system, self.master, compiled=self.use_compiled_loop,
                                second_order=self.second_order, fmu_logging=self.debug_logging)
        if self._python_reason is not None:
            info.update(loop="python", reason=self._python_reason)
        return info

    def step_problems(self, step_s: float) -> list[str]:
        """A step that is no whole multiple of a component's fixed step, per component."""
        return [p for c in self.components.values()
                if (p := step_problem(c.model_description, step_s, f"component {c.name} ({c.fmu.name})"))]

    def close(self) -> None:
        for runner in self.runners.values():
            runner.close()
        self.runners = {}
        self.system.close()

    def __enter__(self) -> "SystemRunner":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- simulation ----------------------------------------------------------------
    def wiring(self, inputs: list[str], outputs: list[str]) -> tuple[list[Wiring], list[str]]:
        """Per component in stepping order, what it reads and writes; and the signal each
        requested output is read from (an input the study feeds is its own signal, a
        connected input its source's)."""
        position = {name: i for i, name in enumerate(self.order)}
        read_as = [n if n in inputs else self.sources.get(n, n) for n in outputs]
        wiring = []
        for name in self.order:
            component, runner = self.components[name], self.runners[name]
            interpolation = (2 if self.second_order[name] else 1) if component.interpolates_inputs else 0
            ins: list[tuple[int, str, int]] = []
            conversions: list[tuple[float, float]] = []
            for var, v in component.variables.items():
                full = f"{name}.{var}"
                if v.causality != "input":
                    continue
                if full in inputs:
                    ins.append((v.value_reference, full, EXTERNAL))
                    conversions.append((1.0, 0.0))
                elif full in self.sources:
                    source = self.sources[full]
                    fresh = self.master == "gauss-seidel" and position[split_name(source)[0]] < position[name]
                    ins.append((v.value_reference, source, FRESH if fresh else PAST))
                    conversions.append(self.conversions.get(full, (1.0, 0.0)))
            wanted = [s for s in dict.fromkeys([*self.sources.values(), *read_as]) if split_name(s)[0] == name]
            outs = tuple((runner.variables[split_name(s)[1]].value_reference, s) for s in wanted if s not in inputs)
            feedthrough = component.feedthrough
            refresh = tuple((vr, s) for vr, s in outs if feedthrough.get(split_name(s)[1]))
            wiring.append(Wiring(name, component.version, interpolation, tuple(ins), outs, refresh,
                                 tuple(conversions)))
        return wiring, read_as

    def simulate(self, *, grid: Grid, parameters: dict[str, float], inputs: dict[str, np.ndarray],
                 outputs: list[str], input_rates: dict[str, tuple[np.ndarray, ...]] | None = None) -> np.ndarray:
        """As FmuRunner.simulate, every name `component.variable`."""
        key = (tuple(inputs), tuple(outputs), tuple(self.second_order.values()))
        if key not in self._wirings:  # the same names design after design: checked and wired once
            fed_twice = sorted(set(inputs) & set(self.sources))
            if fed_twice:
                raise FmuError(f"{', '.join(fed_twice)}: connected in {self.path.name} and fed by the study; "
                               "an input takes one source")
            self._wirings[key] = self.wiring(list(inputs), outputs)
        wiring, read_as = self._wirings[key]
        rates = {k: v for k, v in (input_rates or {}).items() if k in inputs}
        plan = plan_system(grid, wiring, {k: np.asarray(v, dtype=float) for k, v in inputs.items()}, rates)
        self._at = ""  # the component whose call is under way, for the failure's message
        try:
            fmus = []
            for name in self.order:
                self._at = name
                fmus.append(self.runners[name].fresh_instance())
            self._initialise(fmus, plan, grid, parameters)
            self._at = ""
            library, why_not = compiled_loop() if self.use_compiled_loop else (None, "asked for")
            self._python_reason = None if library is not None or not self.use_compiled_loop else why_not
            if library is not None:
                run_compiled_system_loop(library, fmus, plan)
            else:
                run_python_system_loop(fmus, plan)
        except ComponentFailed as e:
            return self._failed(e.component, e.error, grid=grid, parameters=parameters, inputs=inputs,
                                outputs=outputs, input_rates=input_rates)
        except Exception as e:
            return self._failed(self._at, e, grid=grid, parameters=parameters, inputs=inputs, outputs=outputs,
                                input_rates=input_rates)
        columns = [plan.signals.index(s) for s in read_as]
        Y = np.ascontiguousarray(plan.S[:: grid.output_every][:, columns])
        for j, name in enumerate(outputs):  # a connected input read by the study: its value in its own unit
            if name not in inputs and name in self.conversions:
                gain, offset = self.conversions[name]
                Y[:, j] = gain * Y[:, j] + offset
        if not np.all(np.isfinite(Y)):
            bad = [outputs[j] for j in range(len(outputs)) if not np.all(np.isfinite(Y[:, j]))]
            raise SimulationError(f"simulation of {self.path.name} produced non-finite values in {', '.join(bad)}",
                                  self._log())
        return Y

    def _initialise(self, fmus: list[Any], plan: SystemPlan, grid: Grid, parameters: dict[str, float]) -> None:
        """Bound and designed values set, every component through initialisation mode, the
        values at t = 0 in S's first row (connections resolved in the stepping order)."""
        by_component: dict[str, dict[str, float]] = {name: dict(self.components[name].bindings) for name in self.order}
        for full, value in parameters.items():
            component, variable = split_name(full)
            by_component[component][variable] = value
        for name, fmu, c in zip(self.order, fmus, plan.components):
            runner, self._at = self.runners[name], name
            if c.version == 3:
                runner.set_start_values(fmu, by_component[name])
                fmu.enterInitializationMode(startTime=0.0, stopTime=grid.stop_time_s)
            else:
                fmu.setupExperiment(startTime=0.0, stopTime=grid.stop_time_s)
                runner.set_start_values(fmu, by_component[name])
                fmu.enterInitializationMode()
        for fmu, c in zip(fmus, plan.components):  # inputs at t = 0, sources read in initialisation mode
            self._at = c.name
            for j, s in enumerate(c.in_signal.tolist()):
                if c.in_kind[j] != EXTERNAL:
                    source = self._index(plan, s)
                    plan.S[0, s] = _get(fmus[source[0]], plan.components[source[0]].version, [source[1]])[0]
            _set(fmu, c.version, c.in_vr.tolist(), converted(c, plan.S[0, c.in_signal].tolist()))
        for name, fmu in zip(self.order, fmus):
            self._at = name
            fmu.exitInitializationMode()
        for _ in range(2):  # outputs at t = 0; again, so that direct feed-through sees its inputs' values
            for fmu, c in zip(fmus, plan.components):
                self._at = c.name
                if c.in_vr.size:
                    _set(fmu, c.version, c.in_vr.tolist(), converted(c, plan.S[0, c.in_signal].tolist()))
                if c.out_vr.size:
                    plan.S[0, c.out_signal] = _get(fmu, c.version, c.out_vr.tolist())

    def _index(self, plan: SystemPlan, signal: int) -> tuple[int, int]:
        """(the component in plan order, the value reference) of the output behind a signal."""
        component, variable = split_name(plan.signals[signal])
        return self.order.index(component), self.components[component].variables[variable].value_reference

    def _log(self) -> list[str]:
        return [f"{name}: {m}" for name, r in self.runners.items() for m in r.problem_log()]

    def _failed(self, component: str, error: Exception, **again: Any) -> np.ndarray:
        """A failed simulation as a SimulationError naming the component; or, where a component
        refused second input derivatives at the first step, the simulation again with first ones."""
        log = self._log()
        for runner in self.runners.values():  # after a failed call an instance's state is undefined
            runner.discard_instance()
        if isinstance(error, CallFailed) and error.refuses_second_order and self.second_order.get(component):
            self.second_order[component] = False
            warnings.warn(f"component {component} of {self.path.name} refuses second input derivatives: it gets "
                          "its inputs as ramps across each step (first derivatives only)", RuntimeWarning,
                          stacklevel=3)
            return self.simulate(**again)
        where = f"component {component} ({self.components[component].fmu.name})" if component else self.path.name
        if isinstance(error, StopRequested):
            raise SimulationError(f"simulation of {self.path.name} stopped early: {where}: {error}", log,
                                  time_s=error.time_s) from None
        status = getattr(error, "status", None)
        raise SimulationError(
            f"simulation of {self.path.name} failed: {where}: {error}", log, function=getattr(error, "function", None),
            time_s=error.time_s if isinstance(error, CallFailed) else None,
            status=status_label(status) if isinstance(status, int) and 0 <= status < 6 else None) from None


def _set(fmu: Any, version: int, vr: list[int], values: list[float]) -> None:
    if vr:
        (fmu.setFloat64 if version == 3 else fmu.setReal)(vr, values)


def _get(fmu: Any, version: int, vr: list[int]) -> list[float]:
    return list((fmu.getFloat64 if version == 3 else fmu.getReal)(vr)) if vr else []

"""The system runner: a system of FMUs (fmi/system.py) opened once per process and simulated
for many designs, with the same `simulate()` as an FmuRunner, its variables addressed
`component.variable`.

Each component is an FmuRunner of its own (unpacked, checked in a child process, instantiated
once, reset per simulation). A simulation sets every component's bound and designed values,
initialises them all (connected inputs from their sources' values, in the stepping order),
then steps them together at the study's step through the one stack (fmi/stack.py): the
compiled loop (master.c's run_system), or the Python reference loop (fmi/python_loop.py)
where none can be built or a component needs it (FMI 1.0, Float32). Gauss-Seidel in
the order of System.order by default; Jacobi (every connection extrapolated from the past
step) with `master="jacobi"`. A connection between two units hands on its source's value
converted (System.conversions), to the component and to the study that reads the input.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import FmuError, SystemDescriptionError
from cosim_opt.fmi.loop_info import fmu_logging_requested, loop_info_for
from cosim_opt.fmi.model import Grid, Variable, step_problem
from cosim_opt.fmi.plan import EXTERNAL, FRESH, PAST, CallFailed, ComponentFailed, StepPlan, Wiring, plan_steps
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system import MASTERS, Component, System, read_system, split_name
from cosim_opt.fmi.system_checks import system_problems
from cosim_opt.fmi.stack import read_outputs, simulate_plan, simulation_error

__all__ = ["MASTERS", "SystemRunner"]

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
            narrow: list[bool] = []  # per input: an FMI 3 Float32
            for var, v in component.variables.items():
                full = f"{name}.{var}"
                if v.causality != "input" or (full not in inputs and full not in self.sources):
                    continue
                narrow.append(v.type == "Float32")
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
                                 tuple(conversions), tuple(narrow),
                                 tuple(runner.variables[split_name(s)[1]].type == "Float32" for _, s in outs)))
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
        plan = plan_steps(grid, wiring, {k: np.asarray(v, dtype=float) for k, v in inputs.items()}, rates)
        by_component: dict[str, dict[str, float]] = {name: dict(self.components[name].bindings) for name in self.order}
        for full, value in parameters.items():
            component, variable = split_name(full)
            by_component[component][variable] = value
        sources = {s: self._index(plan, s) for c in plan.components for s, kind in zip(c.in_signal.tolist(),
                                                                                       c.in_kind.tolist())
                   if kind != EXTERNAL}
        try:
            self._python_reason = simulate_plan([self.runners[name] for name in self.order], plan,
                                                [by_component[name] for name in self.order],
                                                compiled=self.use_compiled_loop, sources=sources)
        except ComponentFailed as e:
            return self._failed(e.component, e.error, grid=grid, parameters=parameters, inputs=inputs,
                                outputs=outputs, input_rates=input_rates)
        except Exception as e:
            return self._failed("", e, grid=grid, parameters=parameters, inputs=inputs, outputs=outputs,
                                input_rates=input_rates)
        return read_outputs(plan, read_as, outputs, self.path.name, self._log(), self.conversions, list(inputs))

    def _index(self, plan: StepPlan, signal: int) -> tuple[int, int]:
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
        where = f"component {component} ({self.components[component].fmu.name})" if component else ""
        raise simulation_error(self.path.name, where, error, log) from None

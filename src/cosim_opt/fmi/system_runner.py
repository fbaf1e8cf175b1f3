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

from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import FmuError, SystemDescriptionError
from cosim_opt.fmi.loop_info import fmu_logging_requested, loop_info_for
from cosim_opt.fmi.model import Grid, Variable, step_problem
from cosim_opt.fmi.plan import EXTERNAL, FRESH, PAST, Wiring
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system import MASTERS, Component, System, read_system, split_name
from cosim_opt.fmi.system_checks import system_problems
from cosim_opt.fmi.stack import Stack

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
        self._stack = Stack(self.path.name)  # its wirings, and why the last plan needed the Python loop

    # -- what it is ----------------------------------------------------------------
    @property
    def components(self) -> dict[str, Component]:
        return self.system.components

    @property
    def guid(self) -> str:
        return "+".join(f"{c.name}:{c.model_description.guid}" for c in self.components.values())

    @property
    def second_order(self) -> dict[str, bool]:
        """Per component: it gets second input derivatives (until it refuses them)."""
        return {name: self.runners[name].second_order_inputs for name in self.order}

    @property
    def loop_info(self) -> dict[str, Any]:
        info = loop_info_for(self.system, self.master, compiled=self.use_compiled_loop,
                                second_order=self.second_order, fmu_logging=self.debug_logging)
        if self._stack.python_reason is not None:
            info.update(loop="python", reason=self._stack.python_reason)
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
        fed_twice = sorted(set(inputs) & set(self.sources))
        if fed_twice:
            raise FmuError(f"{', '.join(fed_twice)}: connected in {self.path.name} and fed by the study; "
                           "an input takes one source")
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
        by_component: dict[str, dict[str, float]] = {name: dict(self.components[name].bindings) for name in self.order}
        for full, value in parameters.items():
            component, variable = split_name(full)
            by_component[component][variable] = value
        return self._stack.simulate([(name, self.runners[name]) for name in self.order], self.wiring, grid,
                                    [by_component[name] for name in self.order], inputs, outputs, input_rates,
                                    compiled=self.use_compiled_loop, conversions=self.conversions)

"""A system's master at its components' own speed: time per design of the split half car
(halfcar_split.ssp: body + front and rear corners, C FMUs) at the paper's settings (4.5 s at
10 ms, the double bump), side by side with

    (a) the sum of its components' own costs: each component FMU stepped alone by the same
        compiled loop (an FmuRunner each, its inputs the signals recorded from a system run of
        that design, as values with first and second derivatives, as the system gives them),
    (b) the system through the compiled master (master.c's run_system), the default,
    (c) the system through the Python reference loop (fmi/python_loop.py),
    (d) the evaluator over the system (what a study pays per design: (b) and the metrics).

Medians (min-max) of interleaved rounds; ratios paired per round.

    python benchmarks/bench_system.py [--rounds 10] [--designs 10]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import ROOT, interleaved_times, ratio_spread, spread

from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system import split_name
from cosim_opt.fmi.system_runner import SystemRunner
from cosim_opt.problem.evaluator import Evaluator, grid_of
from cosim_opt.problem.roads import secant_rates
from fmu_src.split.build import build_systems

sys.path.insert(0, str(ROOT / "tests"))
from split_study import split_study  # noqa: E402

Rates = dict[str, tuple[np.ndarray, ...]]


def designs(evaluator: Evaluator, n: int) -> np.ndarray:
    """n designs spread along the diagonal of the paper's design box (all stable)."""
    low, high = evaluator.study.bounds()
    return np.array([low + (high - low) * (0.1 + 0.8 * d / max(n - 1, 1)) for d in range(n)])


def recorded_rates(y: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """(ramp slopes, initial slopes, curvatures) of a recorded signal, for a component run alone."""
    return secant_rates(y, h), np.gradient(y, h), np.gradient(np.gradient(y, h), h)


class Component:
    """One component of the system, alone in its own FmuRunner, fed recorded signals."""

    def __init__(self, system: SystemRunner, name: str, inputs: list[str], outputs: list[str]) -> None:
        self.name = name
        self.runner = FmuRunner(system.components[name].fmu)
        self.bindings = dict(system.components[name].bindings)
        self.inputs = [split_name(n)[1] for n in inputs]  # the component's own names
        self.outputs = [split_name(n)[1] for n in outputs]
        self.sources = [system.sources.get(n, n) for n in inputs]  # the signal each input reads

    def case(self, design: dict[str, float], recorded: dict[str, np.ndarray], external: Rates,
             h: float) -> tuple[dict[str, float], dict[str, np.ndarray], Rates]:
        """(parameters, inputs, input rates) of this component's run alone for one design."""
        parameters = {**self.bindings, **{split_name(k)[1]: v for k, v in design.items()
                                          if split_name(k)[0] == self.name}}
        inputs = {n: recorded[s] for n, s in zip(self.inputs, self.sources)}
        rates = {n: external[s] if s in external else recorded_rates(recorded[s], h)
                 for n, s in zip(self.inputs, self.sources)}
        return parameters, inputs, rates

    def simulate(self, grid: Grid, case: tuple[dict[str, float], dict[str, np.ndarray], Rates]) -> np.ndarray:
        parameters, inputs, rates = case
        return self.runner.simulate(grid=grid, parameters=parameters, inputs=inputs, outputs=self.outputs,
                                    input_rates=rates)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--designs", type=int, default=10)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ssp = next(p for p in build_systems(Path(tmp)) if p.stem == "halfcar_split")
        with Evaluator.open(split_study(), ssp) as evaluator, SystemRunner(ssp) as python_system:
            python_system.use_compiled_loop = False
            system = evaluator.runner
            assert isinstance(system, SystemRunner)
            grid = grid_of(evaluator.cases[0])
            X = designs(evaluator, args.designs)
            params = [evaluator.parameters(x) for x in X]
            inputs, rates = evaluator.input_series(params[0])  # the wheelbase is no design variable
            outputs = evaluator.outputs_of()
            wiring, _ = system.wiring(list(inputs), outputs)
            components = [Component(system, w.name, _input_names(system, w.name, list(inputs)),
                                    [s for _, s in w.outputs]) for w in wiring]
            # every signal a component writes, recorded from a system run of each design
            recorded_names = [s for w in wiring for _, s in w.outputs]
            runs = [system.simulate(grid=grid, parameters=p, inputs=inputs, outputs=recorded_names,
                                    input_rates=rates) for p in params]
            cases = [[c.case(p, {**inputs, **dict(zip(recorded_names, y.T))}, rates, grid.step_s) for c in components]
                     for p, y in zip(params, runs)]
            # each component alone reproduces its part of the system run (not exactly: its connected
            # inputs come as finite-difference quadratics of the recorded signals)
            worst = 0.0
            for c, case in zip(components, cases[0]):
                alone = c.simulate(grid, case)
                for j, o in enumerate(c.outputs):
                    in_system = runs[0][:, recorded_names.index(f"{c.name}.{o}")]
                    worst = max(worst, float(np.abs(alone[:, j] - in_system).max() / np.abs(in_system).max()))
            loops = {c.name: c.runner.loop_info["loop"] for c in components}
            assert system.loop_info["loop"] == "compiled" and set(loops.values()) == {"compiled"}, loops
            per_component: dict[str, list[float]] = {c.name: [] for c in components}

            def components_round() -> None:
                for i, c in enumerate(components):
                    t0 = time.perf_counter()
                    for case in cases:
                        c.simulate(grid, case[i])
                    per_component[c.name].append(time.perf_counter() - t0)

            times = interleaved_times({
                "system": lambda: [system.simulate(grid=grid, parameters=p, inputs=inputs, outputs=outputs,
                                                   input_rates=rates) for p in params],
                "components": components_round,
                "python": lambda: [python_system.simulate(grid=grid, parameters=p, inputs=inputs, outputs=outputs,
                                                          input_rates=rates) for p in params],
                "evaluator": lambda: [evaluator.objectives(x) for x in X]}, args.rounds)
            for c in components:
                c.runner.close()
    n = args.designs
    per = {k: [t / n for t in v[-args.rounds:]] for k, v in times.items()}
    alone_each = {k: [t / n for t in v[-args.rounds:]] for k, v in per_component.items()}
    print(f"time per design, halfcar_split.ssp at the paper's settings ({grid.n_steps} steps of {grid.step_s} s), "
          f"{n} designs a round, median (min-max) of {args.rounds} rounds:")
    print(f"  (a) components alone, summed        {spread(per['components'])}")
    for name, values in alone_each.items():
        print(f"        {name:<30}{spread(values)}")
    print(f"  (b) system, compiled master          {spread(per['system'])}")
    print(f"  (c) system, Python reference loop    {spread(per['python'])}")
    print(f"  (d) evaluator over the system        {spread(per['evaluator'])}")
    print(f"  (b)/(a) = {ratio_spread(per['system'], per['components'])} (goal <= 1.3x)")
    print(f"  (c)/(b) = {ratio_spread(per['python'], per['system'])}")
    print(f"  (d)/(b) = {ratio_spread(per['evaluator'], per['system'])}")
    print(f"  components alone against the system run: worst output off by {worst:.1e} of its peak")


def _input_names(system: SystemRunner, name: str, fed: list[str]) -> list[str]:
    """A component's inputs that the system feeds (from the study or a connection), in declared order."""
    return [f"{name}.{v}" for v, var in system.components[name].variables.items()
            if var.causality == "input" and (f"{name}.{v}" in fed or f"{name}.{v}" in system.sources)]


if __name__ == "__main__":
    main()

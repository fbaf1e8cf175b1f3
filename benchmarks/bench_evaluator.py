"""Time per design at the paper's settings, side by side in one process:

    (a) plain fmpy.simulate_fmu("halfcar.fmu", ...) per design, as a new user would write it
    (b) cosim_opt's Evaluator (FMU opened once, instance reset per design)
    (c) the Evaluator over the do-nothing FMU of the same interface (the FMI-call floor)

each over the paper's double bump (inputs change on 70 of 450 steps, the best case of
"set inputs only when they change") and over an ISO 8608 class C road (they change on
every step). Medians with the range over the repeats; ratios are paired per round.

    python benchmarks/bench_evaluator.py [--repeats 40]
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from common import build_floor_fmu, build_fmu, interleaved_times, ratio_spread, spread

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import paper_study


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args()
    from fmpy import simulate_fmu

    study = paper_study()
    iso = dataclasses.replace(study, road=dataclasses.replace(study.road, kind="iso8608", iso_class="C", seed=3))
    design = np.array([12000.0, 8000.0, 1500.0, 700.0, 80000.0, 120000.0])
    with tempfile.TemporaryDirectory() as tmp:
        halfcar = build_fmu.build(Path(tmp) / "halfcar.fmu")
        floor = build_floor_fmu(Path(tmp) / "floor.fmu")
        with Evaluator.open(study, halfcar) as evaluator, Evaluator.open(study, floor) as nothing, \
                Evaluator.open(iso, halfcar) as evaluator_iso, Evaluator.open(iso, floor) as nothing_iso:
            inputs, _ = evaluator.input_series(evaluator.parameters(design))
            t = evaluator.grid.times
            signals = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in inputs])
            signals["time"] = t
            for name, values in inputs.items():
                signals[name] = values
            start = {d.parameter: v for d, v in zip(study.design_variables, design)}
            outputs = [o.output for o in study.objectives]

            def plain():
                r = simulate_fmu(str(halfcar), start_values=start, input=signals, stop_time=4.5,
                                 step_size=0.01, output_interval=0.01, output=outputs)
                return [np.linalg.norm(r[n]) for n in outputs]

            times = interleaved_times({"plain": plain,
                                       "evaluator": lambda: evaluator.objectives(design),
                                       "floor": lambda: nothing.objectives(design),
                                       "evaluator iso": lambda: evaluator_iso.objectives(design),
                                       "floor iso": lambda: nothing_iso.objectives(design)}, args.repeats)
    print(f"time per design, paper settings, median (min-max) of {args.repeats}:")
    print(f"  (a) plain simulate_fmu, double bump  {spread(times['plain'])}")
    print(f"  (b) evaluator, double bump           {spread(times['evaluator'])}")
    print(f"  (c) do-nothing floor, double bump    {spread(times['floor'])}")
    print(f"  (b') evaluator, ISO 8608 C           {spread(times['evaluator iso'])}")
    print(f"  (c') do-nothing floor, ISO 8608 C    {spread(times['floor iso'])}")
    print(f"  (a)/(b)   = {ratio_spread(times['plain'], times['evaluator'])} faster")
    print(f"  (b)/(c)   = {ratio_spread(times['evaluator'], times['floor'])} the floor, double bump")
    print(f"  (b')/(c') = {ratio_spread(times['evaluator iso'], times['floor iso'])} the floor, ISO 8608 C")
    print(f"  (b')/(b)  = {ratio_spread(times['evaluator iso'], times['evaluator'])} ISO road against the bump")


if __name__ == "__main__":
    main()

"""Time per design at the paper's settings, side by side in one process:

    (a) plain fmpy.simulate_fmu("halfcar.fmu", ...) per design, as a new user would write it
    (b) cosim_opt's Evaluator (FMU opened once, instance reset per design)
    (c) the Evaluator over the do-nothing FMU of the same interface (the FMI-call floor)

    python benchmarks/bench_evaluator.py [--repeats 15]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from common import build_floor_fmu, build_fmu, interleaved_medians

from cosim_opt.evaluate import Evaluator
from cosim_opt.study import paper_study


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    from fmpy import simulate_fmu

    study = paper_study()
    design = np.array([12000.0, 8000.0, 1500.0, 700.0, 80000.0, 120000.0])
    with tempfile.TemporaryDirectory() as tmp:
        halfcar = build_fmu.build(Path(tmp) / "halfcar.fmu")
        floor = build_floor_fmu(Path(tmp) / "floor.fmu")
        with Evaluator(study, halfcar) as evaluator, Evaluator(study, floor) as nothing:
            inputs, _ = evaluator.road_inputs(evaluator.parameters(design))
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

            medians = interleaved_medians({"plain simulate_fmu": plain,
                                           "evaluator": lambda: evaluator.objectives(design),
                                           "floor": lambda: nothing.objectives(design)}, args.repeats)
    a, b, c = medians["plain simulate_fmu"], medians["evaluator"], medians["floor"]
    print(f"time per design, paper settings, median of {args.repeats}:")
    print(f"  (a) plain simulate_fmu  {a * 1e3:8.2f} ms")
    print(f"  (b) evaluator           {b * 1e3:8.2f} ms")
    print(f"  (c) do-nothing floor    {c * 1e3:8.2f} ms")
    print(f"  (a)/(b) = {a / b:6.1f}x faster (goal >= 20x)")
    print(f"  (b)/(c) = {b / c:6.2f}x the floor (goal <= 1.5x)")


if __name__ == "__main__":
    main()

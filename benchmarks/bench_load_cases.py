"""Simulations per second with load cases against a single-case study, side by side:

    (a) the paper's study: one simulation per design
    (b) the same study with three load cases of the same length (the double bump at 30,
        25 and 20 m/s) and two constraints: three simulations per design

Each design of (b) runs its load cases in the same evaluator and FMU instance; the cost
per simulation should stay that of (a). Medians (min-max) of interleaved rounds.

    python benchmarks/bench_load_cases.py [--repeats 30] [--designs 20]
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from common import build_fmu, interleaved_times, ratio_spread, spread

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.objectives import Constraint
from cosim_opt.problem.study import LoadCase, paper_study


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--designs", type=int, default=20)
    args = parser.parse_args()
    paper = paper_study()
    cases = tuple(LoadCase(f"bump{v:g}", dataclasses.replace(paper.road, speed_m_s=v), paper.simulation)
                  for v in (30.0, 25.0, 20.0))
    three = dataclasses.replace(paper, load_cases=cases, constraints=(
        Constraint("rattle", "defl_front", "peak", upper=0.1), Constraint("travel", "defl_rear", "rms", upper=0.05)))
    low = np.array([d.low for d in paper.design_variables])
    high = np.array([d.high for d in paper.design_variables])
    X = low + np.random.default_rng(1).random((args.designs, len(low))) * (high - low)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_fmu.build(Path(tmp) / "halfcar.fmu")
        with Evaluator.open(paper, fmu) as one, Evaluator.open(three, fmu) as several:
            def every_design(evaluator):
                return lambda: [evaluator.evaluate(x) for x in X]

            times = interleaved_times({"one": every_design(one), "three": every_design(several)}, args.repeats)
    per_one = [t / args.designs for t in times["one"]]
    per_three = [t / (3 * args.designs) for t in times["three"]]
    print(f"time per simulation, {args.designs} designs a round, median (min-max) of {args.repeats} rounds:")
    print(f"  (a) one load case               {spread(per_one)}")
    print(f"  (b) three load cases + 2 limits {spread(per_three)}")
    print(f"  (b)/(a) = {ratio_spread(per_three, per_one)} (goal: within 10 %)")
    print(f"  simulations/s: (a) {1 / np.median(per_one):.0f}, (b) {1 / np.median(per_three):.0f}")


if __name__ == "__main__":
    main()

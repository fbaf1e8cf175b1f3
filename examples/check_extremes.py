"""How far are a run's extreme designs (A, B, ...) from direct single-objective minima?

    python examples/check_extremes.py RUN_DIR [--fmu halfcar.fmu]

For each objective, minimise it alone over the study's bounds with scipy's L-BFGS-B
(finite-difference gradients), started from the run's extreme design and from the
centre of the bounds; prints both and the relative gap. Needs scipy (pip install scipy).
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from cosim_opt.evaluate import Evaluator
from cosim_opt.study import load_study


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--fmu", help="default: the FMU recorded in the run's study.toml")
    args = parser.parse_args()
    study = load_study(args.run_dir / "study.toml")
    with open(args.run_dir / "pareto.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    params = [d.parameter for d in study.design_variables]
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    span = high - low
    print("| objective | NSGA-II extreme | direct minimum | gap | minimiser |")
    print("|---|---|---|---|---|")
    with Evaluator(study, args.fmu) as evaluator:
        for i, objective in enumerate(study.objectives):
            letter = chr(ord("A") + i)
            row = next(r for r in rows if letter in r["label"].split(";"))
            x_run = np.array([float(row[p]) for p in params])
            f_run = float(row[objective.name])

            def f(u):  # over the unit box, so the finite-difference steps suit every variable
                return evaluator.objectives(low + np.clip(u, 0, 1) * span)[i]

            best = None
            for start in ((x_run - low) / span, np.full(len(low), 0.5)):
                r = minimize(f, start, method="L-BFGS-B", bounds=[(0, 1)] * len(low),
                             options={"eps": 1e-6, "maxiter": 200})
                if best is None or r.fun < best.fun:
                    best = r
            x_best = low + best.x * span
            gap = (f_run - best.fun) / best.fun
            at_bounds = ", ".join(f"{p}={v:.6g}" for p, v in zip(params, x_best))
            print(f"| {objective.name} ({letter}) | {f_run:.5g} | {best.fun:.5g} | {gap:+.2%} | {at_bounds} |")


if __name__ == "__main__":
    main()

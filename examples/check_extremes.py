"""How far are a run's extreme designs (A, B, ...) from direct single-objective minima?

    python examples/check_extremes.py RUN_DIR [--fmu halfcar.fmu]

For each objective, minimise it alone over the study's bounds with a global search that
knows nothing of the run: every corner of the box (for up to 10 design variables), then
scipy's differential evolution seeded with the best corner, and L-BFGS-B from the four best
corners (a minimum may lie on an edge or a face of the box);
prints the run's extreme, the global minimum and the relative gap. Needs scipy.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
import itertools

from scipy.optimize import differential_evolution, minimize

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study_file import load_study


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
    print("| objective | NSGA-II extreme | global minimum | gap | minimiser |")
    print("|---|---|---|---|---|")
    with Evaluator.open(study, args.fmu) as evaluator:
        for i, objective in enumerate(study.objectives):
            letter = chr(ord("A") + i)
            row = next(r for r in rows if letter in r["label"].split(";"))
            f_run = float(row[objective.name])

            def f(u):  # over the unit box, so the finite-difference steps suit every variable
                return evaluator.objectives(low + np.clip(u, 0, 1) * span)[i]

            corners = [np.array(c, dtype=float) for c in itertools.product([0, 1], repeat=len(low))] \
                if len(low) <= 10 else [np.full(len(low), 0.5)]
            corners.sort(key=f)
            best = differential_evolution(f, [(0, 1)] * len(low), x0=corners[0], seed=1, popsize=8, maxiter=40,
                                          tol=1e-10, init="sobol", polish=True)
            for start in corners[:4]:  # a minimum may sit on an edge or face next to a good corner
                r = minimize(f, start, method="L-BFGS-B", bounds=[(0, 1)] * len(low),
                             options={"eps": 1e-6, "maxiter": 200})
                if r.fun < best.fun:
                    best = r
            x_best = low + best.x * span
            gap = (f_run - best.fun) / best.fun
            at_bounds = ", ".join(f"{p}={v:.6g}" for p, v in zip(params, x_best))
            print(f"| {objective.name} ({letter}) | {f_run:.5g} | {best.fun:.5g} | {gap:+.2%} | {at_bounds} |")


if __name__ == "__main__":
    main()

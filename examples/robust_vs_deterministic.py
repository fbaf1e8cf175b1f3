"""The robust front beside the deterministic one, both re-evaluated in worlds neither run saw
(RESULTS.md, "Robust design").

    python build_fmu.py
    python examples/robust_vs_deterministic.py runs/robust-vs-deterministic

1. The robust study (examples/robust.toml: the half car on an ISO 8608 class C road at 20 m/s,
   a fresh realisation in each of 32 worlds, the body mass +-12 %, the tyres +-5 %; mean and
   95 % quantile of J1..J4, front tyre lift-off in at most 5 % of the worlds) is optimised.
2. The deterministic study is the same car on one world: the road of seed 1, the nominal mass
   and tyres; J1..J4 themselves, the front tyre never lifting off. It is optimised with the
   same algorithm and the same budget of designs.
3. Both fronts are simulated again in 256 fresh worlds (another seed of the same [robust]
   settings): each design's mean and 95 % quantile of J1..J4 and its lift-off share there.

It prints, and writes as compare.json and compare.md in the output folder: how much the
deterministic designs lose off their one world (their J's there against their means in the
fresh worlds), whether the robust designs' fresh means fall within the intervals their 32 worlds
predicted, and both fronts' fresh statistics side by side.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from cosim_opt import Settings, load_study, start
from cosim_opt.campaigns.optimisation import front_rows
from cosim_opt.execution import make_runner
from cosim_opt.execution.robust import robust_runner
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

HERE = Path(__file__).resolve().parent
MEANS = ("J1", "J2", "J3", "J4")


def deterministic(robust: Study) -> Study:
    """The robust study on its one nominal world: no [robust], the plain J1..J4 and a plain lift-off limit."""
    objectives = tuple(dataclasses.replace(o, statistic=None) for o in robust.objectives if o.name in MEANS)
    constraints = tuple(dataclasses.replace(c, statistic=None, max_probability=None) for c in robust.constraints)
    return dataclasses.replace(robust, name="deterministic", robust=None, objectives=objectives,
                               constraints=constraints)


def fresh_worlds(robust: Study, samples: int, seed: int) -> Study:
    assert robust.robust is not None
    return dataclasses.replace(robust, robust=dataclasses.replace(robust.robust, samples=samples, seed=seed))


def evaluate(study: Study, fmu: Path, X: np.ndarray, workers: int) -> list[Evaluation]:
    """X's statistics over the study's worlds, simulated on `workers` local processes."""
    runner = robust_runner(make_runner(study, fmu, workers=workers), study)
    found: dict[int, Evaluation] = {}
    try:
        runner.evaluate(X, lambda i, e: found.__setitem__(i, e))
    finally:
        runner.close()
    return [found[i] for i in range(len(X))]


def front(run_dir: Path, study: Study) -> tuple[np.ndarray, list[dict[str, str | float]]]:
    rows = front_rows(run_dir)
    X = np.array([[float(row[d.parameter]) for d in study.design_variables] for row in rows])
    return X, rows


def summary(rows: list[dict[str, str | float]], fresh: list[Evaluation], study: Study) -> dict[str, object]:
    names = [o.name for o in study.objectives]
    ok = [e for e in fresh if e.ok]
    F = np.array([e.f for e in ok])
    lift = np.array([e.c[0] for e in ok])
    return {"designs": len(rows), "fresh_ok": len(ok),
            "fresh_median": {n: float(np.median(F[:, i])) for i, n in enumerate(names)},
            "fresh_best": {n: float(np.min(F[:, i])) for i, n in enumerate(names)},
            "lift_off_share_median": float(np.median(lift)),
            "designs_over_5_percent_lift_off": int(np.sum(lift > 0.05))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--fmu", type=Path, default=HERE.parent / "halfcar.fmu")
    parser.add_argument("--pop-size", type=int, default=40)
    parser.add_argument("--evaluations", type=int, default=800, help="designs each run evaluates")
    parser.add_argument("--fresh", type=int, default=256, help="fresh worlds to re-evaluate in")
    parser.add_argument("--fresh-seed", type=int, default=20261223)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    robust = load_study(HERE / "robust.toml")
    det = deterministic(robust)
    settings = Settings(pop_size=args.pop_size, max_evaluations=args.evaluations, seed=1)
    runs = {}
    for name, study in (("robust", robust), ("deterministic", det)):
        run_dir = args.out / name
        if not (run_dir / "pareto.csv").exists():
            start(study, args.fmu, settings, run_dir, workers=args.workers)
        runs[name] = front(run_dir, study)

    fresh_study = fresh_worlds(robust, args.fresh, args.fresh_seed)
    fresh = {name: evaluate(fresh_study, args.fmu, X, args.workers) for name, (X, _) in runs.items()}
    index = {o.name: i for i, o in enumerate(fresh_study.objectives)}

    # the deterministic designs off their one world: J there against the mean over the fresh worlds
    _, det_rows = runs["deterministic"]
    loss = {n: [100.0 * (e.f[index[n]] / float(row[n]) - 1.0) for row, e in zip(det_rows, fresh["deterministic"])
                if e.ok] for n in MEANS}
    # the robust designs: the fresh mean against the 95 % interval of the 32 worlds' mean
    _, rob_rows = runs["robust"]
    within = {n: [abs(e.f[index[n]] - float(row[n])) <= 1.96 * float(row[n + "_se"])
                  for row, e in zip(rob_rows, fresh["robust"]) if e.ok] for n in MEANS}
    q95_within = {n: [abs(e.f[index[n + "_q95"]] - float(row[n + "_q95"])) <= 1.96 * float(row[n + "_q95_se"])
                      for row, e in zip(rob_rows, fresh["robust"]) if e.ok] for n in MEANS}
    z = {n: [abs(e.f[index[n]] - float(row[n])) / float(row[n + "_se"])
             for row, e in zip(rob_rows, fresh["robust"]) if e.ok] for n in MEANS}
    # the two fronts in the fresh worlds' means of J1..J4: hypervolume on one normalisation, and
    # how many of each front's designs a design of the other dominates there
    means = {name: np.array([[e.f[index[n]] for n in MEANS] for e in fresh[name] if e.ok]) for name in runs}
    low = np.min(np.vstack(list(means.values())), axis=0)
    high = np.max(np.vstack(list(means.values())), axis=0)
    scaled = {name: (F - low) / (high - low) for name, F in means.items()}
    from pymoo.indicators.hv import HV
    hypervolume = {name: float(HV(ref_point=np.full(len(MEANS), 1.1))(F)) for name, F in scaled.items()}

    def dominated_by(F: np.ndarray, G: np.ndarray) -> int:
        return int(sum(np.any(np.all(G <= f, axis=1) & np.any(G < f, axis=1)) for f in F))

    result = {
        "settings": {"pop_size": args.pop_size, "evaluations": args.evaluations, "fresh_worlds": args.fresh,
                     "fresh_seed": args.fresh_seed, "robust_worlds": robust.robust.samples if robust.robust else 0},
        "deterministic_loss_percent_median": {n: float(np.median(v)) for n, v in loss.items()},
        "deterministic_loss_percent_range": {n: [float(np.min(v)), float(np.max(v))] for n, v in loss.items()},
        "robust_mean_within_95_interval": {n: f"{sum(v)} of {len(v)}" for n, v in within.items()},
        "robust_q95_within_95_interval": {n: f"{sum(v)} of {len(v)}" for n, v in q95_within.items()},
        "robust_mean_error_in_standard_errors_median": {n: float(np.median(v)) for n, v in z.items()},
        "robust_mean_error_in_standard_errors_max": {n: float(np.max(v)) for n, v in z.items()},
        "fresh_means_hypervolume": hypervolume,
        "fresh_means_dominated": {"robust designs dominated by a deterministic one":
                                  dominated_by(means["robust"], means["deterministic"]),
                                  "deterministic designs dominated by a robust one":
                                  dominated_by(means["deterministic"], means["robust"])},
        "fresh": {name: summary(runs[name][1], fresh[name], fresh_study) for name in runs},
    }
    (args.out / "compare.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

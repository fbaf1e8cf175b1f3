"""The asynchronous steady-state NSGA-II (`--algorithm nsga2-async`) against the generational
NSGA-II on the paper's study: the evaluations it needs to reach the generational run's
converged hypervolume (issue 32's goal: at most 1.1x, median of 5 seeds).

    python benchmarks/bench_async_ga.py [--seeds 1 2 3 4 5] [--workers 0] [--batch-size N]
        [--pop-size 120] [--cap 1.5] [--out bench-async-ga]

The model is the native C half car (tests/fmus/halfcar_native.c: the half car's equations, in
C, RK4 inside, the road through FMI input derivatives instead of halfcar.fmu's slope and
curvature inputs), ~2 ms a simulation instead of the PythonFMU's ~10: the paper's study with
the road's rate and curvature inputs left out. Every run goes through
cosim_opt.campaigns.optimisation.start (the product's path).

Per seed: the generational NSGA-II run to its convergence stop (the paper's settings: 120,
SBX 0.9 / 15, PM 0.1 / 20, the best hypervolume improving by less than 0.1 % over 20
generations); then nsga2-async with the same seed and settings, its stopping rule off, up to
`--cap` times the generational run's evaluations. Hypervolumes on the paper's normalisation,
bench_algorithms.py's: objectives normalised by the true single-objective minima (RESULTS.md)
and a common nadir (the worst values of the generational runs' final fronts over the seeds),
reference point 1.1. Two measures, both printed:

  population: the hypervolume of the front of the population at each generation record (the
      generational loop's per generation; the steady state's every 120 results), the quantity
      the convergence rule watches; the target is the generational run's last;
  result: the hypervolume of the run's result after n evaluations (the best 120, by
      hypervolume, of the non-dominated designs of the first n: what pareto.csv would hold);
      the target is the generational run's result.

The ratio: nsga2-async's evaluations at the first record reaching the target over the
generational run's evaluations to its convergence stop. Also: where nsga2-async's own
convergence rule (on its history) would have stopped it, and its hypervolume there.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT

sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

from native_fmus import build_native_fmu, halfcar_native_xml  # noqa: E402

from cosim_opt.campaigns.optimisation import start  # noqa: E402
from cosim_opt.optimisers import stopping  # noqa: E402
from cosim_opt.optimisers.pareto import hypervolume_subset, non_dominated  # noqa: E402
from cosim_opt.optimisers.settings import Settings  # noqa: E402
from cosim_opt.problem.records import Generation  # noqa: E402
from cosim_opt.problem.study import Study, paper_study  # noqa: E402

# the single-objective minima over the bounds (RESULTS.md, examples/check_extremes.py)
IDEAL = np.array([13.323, 15.124, 0.31342, 0.30703])


def native_paper_study() -> Study:
    """The paper's study for the native half car: its road derivatives go through FMI input
    derivatives (canInterpolateInputs), so the road's rate and curvature inputs are left out."""
    study = paper_study()
    road = dataclasses.replace(study.road, front_rate_input=None, rear_rate_input=None,
                               front_curvature_input=None, rear_curvature_input=None)
    return dataclasses.replace(study, road=road)


def run(study: Study, fmu: Path, settings: Settings, out: Path, workers: int, cache: Path) -> dict:
    """One run (or its cached record): every evaluation's objectives in the order they arrived,
    each generation record's evaluations so far and population, its history, its time."""
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    t0 = time.perf_counter()
    outcome = start(study, fmu, settings, out, workers=workers)
    seconds = time.perf_counter() - t0
    db = sqlite3.connect(out / "run.sqlite")
    rows = db.execute("SELECT x_key, f, status FROM evaluations ORDER BY id").fetchall()
    F_of = {key: json.loads(f) for key, f, status in rows if status == "ok"}
    populations = {}
    for generation, key in db.execute("SELECT generation, x_key FROM population ORDER BY generation, position"):
        populations.setdefault(generation, []).append(key)
    db.close()
    ok = [key for key, _, status in rows if status == "ok"]
    result = {"F": np.array([F_of[key] for key in ok]), "index": np.array([i for i, (_, _, s) in enumerate(rows)
                                                                           if s == "ok"]),
              "evaluations": len(rows), "failed": len(rows) - len(ok),
              "records": [(g.number, g.evaluations) for g in outcome.result.history],
              "populations": {g: np.array([F_of[k] for k in keys if k in F_of]) for g, keys in populations.items()},
              "history": outcome.result.history, "seconds": seconds, "converged": outcome.result.converged,
              # the optimiser's own time: proposing, telling, recording (the rest is waiting for simulations)
              "own_seconds": outcome.result.seconds - outcome.result.evaluation_seconds}
    cache.write_bytes(pickle.dumps(result))
    return result


def hv(F: np.ndarray, nadir: np.ndarray) -> float:
    from moocore import hypervolume
    if len(F) == 0:
        return 0.0
    return float(hypervolume((F - IDEAL) / (nadir - IDEAL), ref=np.full(len(IDEAL), 1.1)))


def front_hv(F: np.ndarray, nadir: np.ndarray) -> float:
    return hv(F[non_dominated(F)], nadir) if len(F) else 0.0


def result_hv(r: dict, n: int, nadir: np.ndarray, size: int) -> float:
    """The hypervolume of the run's result after its first n evaluations."""
    F = r["F"][r["index"] < n]
    front = F[non_dominated(F)]
    return hv(front[hypervolume_subset(front, size)], nadir)


def first_population_reaching(r: dict, target: float, nadir: np.ndarray) -> int | None:
    for number, n in r["records"]:
        if number in r["populations"] and front_hv(r["populations"][number], nadir) >= target:
            return n
    return None


def first_result_reaching(r: dict, target: float, nadir: np.ndarray, size: int) -> int | None:
    """The first record whose result reaches the target: a bisection (a result's hypervolume
    grows with the evaluations but for the greedy subset's jitter), then back while the record
    before it reaches the target too."""
    marks = [n for _, n in r["records"]]
    if result_hv(r, marks[-1], nadir, size) < target:
        return None
    lo, hi = 0, len(marks) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if result_hv(r, marks[mid], nadir, size) >= target:
            hi = mid
        else:
            lo = mid + 1
    while lo > 0 and result_hv(r, marks[lo - 1], nadir, size) >= target:
        lo -= 1
    return marks[lo]


def own_stop(history: list[Generation], settings: Settings) -> int | None:
    """The evaluations at which the run's own convergence rule would have stopped it."""
    rule = stopping.HypervolumeStalled(settings.hv_window, settings.hv_tolerance)
    for k in range(1, len(history) + 1):
        if rule.stalled(history[:k]):
            return history[k - 1].evaluations
    return None


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--workers", type=int, default=0)
    parser.add_argument("--batch-size", type=int, default=None,
                        help="nsga2-async's designs per batch when the runner does not stream (default: its own)")
    parser.add_argument("--pop-size", type=int, default=120, help="nsga2-async's population (NSGA-II keeps 120)")
    parser.add_argument("--cap", type=float, default=1.5, help="nsga2-async's budget, times NSGA-II's evaluations")
    parser.add_argument("--out", type=Path, default=Path("bench-async-ga"))
    args = parser.parse_args()
    args.out.mkdir(exist_ok=True)
    study = native_paper_study()
    label = f"async-w{args.workers}-b{args.batch_size or 'default'}-p{args.pop_size}"
    generational: dict[int, dict] = {}
    steady: dict[int, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_native_fmu(ROOT / "tests" / "fmus" / "halfcar_native.c", halfcar_native_xml(), "halfcar_native",
                               Path(tmp) / "halfcar_native.fmu")
        for seed in args.seeds:
            g = generational[seed] = run(study, fmu, Settings(seed=seed), Path(tmp) / f"nsga2-{seed}", args.workers,
                                         args.out / f"nsga2-w{args.workers}-{seed}.pickle")
            print(f"nsga2 seed {seed}: {g['evaluations']} evaluations ({g['failed']} failed), converged "
                  f"{g['converged']}, {g['seconds']:.0f} s", flush=True)
            settings = Settings(algorithm="nsga2-async", seed=seed, pop_size=args.pop_size, batch_size=args.batch_size,
                                max_evaluations=math.ceil(args.cap * g["evaluations"]),
                                hv_window=10 ** 6, max_generations=10 ** 6)
            a = steady[seed] = run(study, fmu, settings, Path(tmp) / f"async-{seed}", args.workers,
                                   args.out / f"{label}-{seed}.pickle")
            print(f"nsga2-async seed {seed}: {a['evaluations']} evaluations ({a['failed']} failed), "
                  f"{a['seconds']:.0f} s", flush=True)

    # the paper's normalisation (bench_algorithms.py): the minima, and the generational runs' worst front values
    nadir = np.max([p[non_dominated(p)].max(axis=0) for p in
                    (g["populations"][g["records"][-1][0]] for g in generational.values())], axis=0)
    rows = []
    for seed in args.seeds:
        g, a = generational[seed], steady[seed]
        n_g = g["evaluations"]
        target_population = front_hv(g["populations"][g["records"][-1][0]], nadir)
        target_result = result_hv(g, n_g, nadir, 120)
        n_pop = first_population_reaching(a, target_population, nadir)
        n_res = first_result_reaching(a, target_result, nadir, 120)
        stop = own_stop(a["history"], Settings())
        at_stop = first_record_at(a, stop)
        rows.append({"seed": seed, "nsga2_evaluations": n_g, "target_population": target_population,
                     "target_result": target_result, "async_to_population": n_pop, "async_to_result": n_res,
                     "ratio_population": n_pop / n_g if n_pop else None, "ratio_result": n_res / n_g if n_res else None,
                     "async_own_stop": stop,
                     "async_population_hv_at_own_stop": front_hv(a["populations"][at_stop], nadir) if at_stop else None,
                     "nsga2_seconds": g["seconds"], "async_seconds": a["seconds"],
                     "async_evaluations": a["evaluations"],
                     "nsga2_own_ms": 1e3 * g["own_seconds"] / n_g if "own_seconds" in g else None,
                     "async_own_ms": 1e3 * a["own_seconds"] / a["evaluations"] if "own_seconds" in a else None})

    print(f"\n{label}; hypervolume on the paper's normalisation (minima, common nadir {np.round(nadir, 4).tolist()}, "
          "ref 1.1)\n")
    print("| seed | NSGA-II evaluations to convergence | its population HV | nsga2-async to it | ratio | "
          "its result HV | nsga2-async to it | ratio | nsga2-async's own stop (population HV there) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        def ratio(x):
            return f"{x:.3f}" if x is not None else f"> {args.cap:g}"
        stop = f"{r['async_own_stop']} ({r['async_population_hv_at_own_stop']:.4f})" if r["async_own_stop"] else "-"
        print(f"| {r['seed']} | {r['nsga2_evaluations']} | {r['target_population']:.4f} | {r['async_to_population']} | "
              f"{ratio(r['ratio_population'])} | {r['target_result']:.4f} | {r['async_to_result']} | "
              f"{ratio(r['ratio_result'])} | {stop} |")
    for measure in ("population", "result"):
        ratios = [r[f"ratio_{measure}"] if r[f"ratio_{measure}"] is not None else math.inf for r in rows]
        print(f"median ratio ({measure}): {statistics.median(ratios):.3f} (goal <= 1.1)")
    print(f"seconds a run, median: nsga2 {statistics.median(r['nsga2_seconds'] for r in rows):.0f}, nsga2-async "
          f"{statistics.median(r['async_seconds'] for r in rows):.0f} (to {args.cap:g}x the evaluations)")
    own = [(r["nsga2_own_ms"], r["async_own_ms"]) for r in rows if r["nsga2_own_ms"] is not None]
    if own:
        print(f"the optimiser's own time per evaluation, median: nsga2 {statistics.median(g for g, _ in own):.2f} ms, "
              f"nsga2-async {statistics.median(a for _, a in own):.2f} ms")
    (args.out / f"{label}.json").write_text(json.dumps({"nadir": nadir.tolist(), "rows": rows}, indent=1))


def first_record_at(r: dict, evaluations: int | None) -> int | None:
    """The generation record number at `evaluations`."""
    return next((number for number, n in r["records"] if n == evaluations), None)


if __name__ == "__main__":
    main()

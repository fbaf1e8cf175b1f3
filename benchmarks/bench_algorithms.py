"""Hypervolume against the number of simulations, for every algorithm, on the paper's study.

    python benchmarks/bench_algorithms.py [--seeds 1 2 3] [--workers 2] [--out bench-algorithms]
        [--only nsga2 surrogate] [--long-batches]   (a short check: those rows only, no long runs;
                                                    NSGA-II is needed for the targets)

Every run goes through cosim_opt.campaigns.optimisation.start (the product's path) on local workers. Fronts are
normalised one way for all: by the true single-objective minima (RESULTS.md, from
examples/check_extremes.py) and a common nadir point (the worst values of NSGA-II's converged
final fronts over the seeds); the hypervolume's reference point is 1.1 in every objective.
Two targets, medians over the seeds: NSGA-II's converged final population, and the best
120 designs (hypervolume subset) of everything NSGA-II simulated. For each run: the
simulations needed to reach 99 % of each target, the optimiser's own time (the run's time
minus the time spent waiting for simulations), and the wall time each algorithm would take
to the first target for an FMU costing 0.1, 1 and 10 s a simulation on N workers
(own time + simulations x cost / N). Writes a figure of the curves and a JSON of the numbers;
each run's figures are cached in --out, so an interrupted benchmark continues where it stopped.
"""
from __future__ import annotations

import argparse
import json
import pickle
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, build_fmu  # noqa: F401

sys.path.insert(0, str(ROOT / "src"))

from cosim_opt.campaigns import optimisation as runs  # noqa: E402
from cosim_opt.optimisers.pareto import hypervolume_subset, non_dominated  # noqa: E402
from cosim_opt.optimisers.settings import Settings  # noqa: E402
from cosim_opt.problem.study import paper_study  # noqa: E402

# the single-objective minima over the bounds (RESULTS.md, examples/check_extremes.py)
IDEAL = np.array([13.323, 15.124, 0.31342, 0.30703])
COSTS_S = (0.1, 1.0, 10.0)


def hv(F: np.ndarray, ideal: np.ndarray, nadir: np.ndarray) -> float:
    from moocore import hypervolume
    return float(hypervolume((F - ideal) / (nadir - ideal), ref=np.full(len(ideal), 1.1))) if len(F) else 0.0


def best_subset(F: np.ndarray, size: int = 120) -> np.ndarray:
    """The run's result from these evaluations, as cosim-opt reports it."""
    front = F[non_dominated(F)]
    return front[hypervolume_subset(front, size)]


def run_one(study, fmu: Path, settings: Settings, out: Path, workers: int, cache: Path) -> dict:
    """One run (or its cached figures, from an earlier invocation); per generation: evaluations
    so far, own time so far."""
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    waited = [0.0]
    curve: list[tuple[int, float]] = []

    def on_start(run_dir, runner) -> None:
        evaluate = runner.evaluate

        def timed(X, on_result):
            t0 = time.perf_counter()
            try:
                return evaluate(X, on_result)
            finally:
                waited[0] += time.perf_counter() - t0
        runner.evaluate = timed

    def on_generation(g, _settings) -> None:
        curve.append((g.evaluations, g.seconds - waited[0]))

    runs.start(study, fmu, settings, out, workers=workers, on_start=on_start, on_generation=on_generation)
    db = sqlite3.connect(out / "run.sqlite")
    rows = db.execute("SELECT generation, f FROM evaluations WHERE status = 'ok' ORDER BY generation, id").fetchall()
    population = db.execute(
        "SELECT e.f FROM population p JOIN evaluations e ON e.x_key = p.x_key "
        "WHERE p.generation = (SELECT MAX(number) FROM generations) GROUP BY p.position").fetchall()
    db.close()
    result = {"generation_of": [g for g, _ in rows], "F": np.array([json.loads(f) for _, f in rows]),
              "population_F": np.array([json.loads(f) for (f,) in population]), "curve": curve}
    cache.write_bytes(pickle.dumps(result))
    return result


def curve_points(run: dict, ideal, nadir, checkpoints) -> list[tuple[int, float, float]]:
    """(simulations, hypervolume of the result, own seconds) at each generation's end in checkpoints."""
    F, generation_of = run["F"], np.array(run["generation_of"])
    points = []
    for number, (n, own) in enumerate(run["curve"], start=1):
        if n not in checkpoints:
            continue
        points.append((n, hv(best_subset(F[generation_of <= number]), ideal, nadir), own))
    return points


def first_reaching(points, target: float) -> tuple[int | None, float | None]:
    for n, value, own in points:
        if value >= target:
            return n, own
    return None, None


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--surrogate-budget", type=int, default=400)
    parser.add_argument("--long-budget", type=int, default=2600, help="surrogate runs this long (model time)")
    parser.add_argument("--only", nargs="+", help="run only these rows (labels; nsga2 is always run: the targets)")
    parser.add_argument("--long-batches", type=int, nargs="*", default=[0, 8],
                        help="batch sizes of the long runs (0: the default for --workers)")
    parser.add_argument("--batches", type=int, nargs="+", default=[8, 16], help="other surrogate batch sizes")
    parser.add_argument("--out", type=Path, default=Path("bench-algorithms"))
    args = parser.parse_args()
    args.out.mkdir(exist_ok=True)
    study = paper_study()
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_fmu.build(Path(tmp) / "halfcar.fmu")
        results: dict[str, dict[int, dict]] = {}
        plans = [("nsga2", Settings(algorithm="nsga2")), ("nsga3", Settings(algorithm="nsga3")),
                 ("smsemoa", Settings(algorithm="smsemoa")),
                 ("surrogate", Settings(algorithm="surrogate", max_evaluations=args.surrogate_budget))]
        plans += [(f"surrogate q={q}", Settings(algorithm="surrogate", max_evaluations=args.surrogate_budget,
                                                batch_size=q)) for q in args.batches]
        if args.only:
            plans = [(label, s) for label, s in plans if label in args.only or label == "nsga2"]
        for label, settings in plans:
            for seed in args.seeds:
                s = Settings(**{**settings.__dict__, "seed": seed})
                t0 = time.perf_counter()
                cached = (args.out / f"{label}-{seed}.pickle").exists()
                results.setdefault(label, {})[seed] = run_one(study, fmu, s, Path(tmp) / f"{label}-{seed}",
                                                              args.workers, args.out / f"{label}-{seed}.pickle")
                print(f"{label} seed {seed}: {results[label][seed]['curve'][-1][0]} simulations, "
                      + ("(cached)" if cached else f"{time.perf_counter() - t0:.0f} s"), flush=True)
        long_runs = {q: run_one(study, fmu, Settings(algorithm="surrogate", max_evaluations=args.long_budget,
                                                     seed=args.seeds[0], hv_window=10 ** 6, max_generations=10 ** 6,
                                                     batch_size=q or None),
                                Path(tmp) / f"surrogate-long-{q}", args.workers,
                                args.out / f"surrogate-long-q{q}.pickle") for q in args.long_batches}

    nadir = np.max([r["population_F"][non_dominated(r["population_F"])].max(axis=0)
                    for r in results["nsga2"].values()], axis=0)
    ideal = np.minimum(IDEAL, np.min([r["F"].min(axis=0) for rs in results.values() for r in rs.values()], axis=0))
    final_population = statistics.median(hv(r["population_F"][non_dominated(r["population_F"])], ideal, nadir)
                                         for r in results["nsga2"].values())
    best_120 = statistics.median(hv(best_subset(r["F"]), ideal, nadir) for r in results["nsga2"].values())
    print(f"\ntargets (normalised hypervolume, ref 1.1): NSGA-II final population {final_population:.5f}, "
          f"best 120 of all NSGA-II simulated {best_120:.5f}")

    table, curves = [], {}
    for label, by_seed in results.items():
        for seed, run in by_seed.items():
            total = run["curve"][-1][0]
            every = {n for n, _ in run["curve"]}
            if not label.startswith("surrogate"):  # ~25 points along a long run
                ns = sorted(every)
                every = set(ns[::max(1, len(ns) // 25)]) | {ns[-1]}
            points = curve_points(run, ideal, nadir, every)
            curves.setdefault(label, {})[seed] = points
            n_a, own_a = first_reaching(points, 0.99 * final_population)
            n_b, _ = first_reaching(points, 0.99 * best_120)
            own_total = run["curve"][-1][1]
            table.append({"algorithm": label, "seed": seed, "simulations": total, "final_hv": points[-1][1],
                          "to_99pct_final_population": n_a, "to_99pct_best_120": n_b,
                          "own_seconds": round(own_total, 1), "own_seconds_to_target": own_a})
    print()
    long_summary = {}
    for q, long_run in long_runs.items():
        n_long = np.array([n for n, _ in long_run["curve"]])
        own = np.array([o for _, o in long_run["curve"]])
        rounds = np.diff(own, prepend=0.0)
        label = f"q={q}" if q else f"default q ({args.workers} workers)"
        bands = [(0, 500), (500, 1000), (1000, 1500), (1500, 2000), (2000, 10 ** 9)]
        per_round = {f"{a}-{b if b < 10 ** 9 else ''}": round(float(np.median(rounds[(n_long > a) & (n_long <= b)])), 3)
                     for a, b in bands if np.any((n_long > a) & (n_long <= b))}
        long_summary[label] = {"simulations": int(n_long[-1]), "own_seconds": round(float(own[-1]), 1),
                               "own_seconds_at_400": round(float(own[np.searchsorted(n_long, 400)]), 1),
                               "median_round_seconds_by_evaluations": per_round}
        print(f"surrogate {label}, {n_long[-1]} simulations in {len(n_long)} rounds: own time {own[-1]:.1f} s "
              f"({long_summary[label]['own_seconds_at_400']} s at 400); median seconds a round by evaluations so far: "
              + ", ".join(f"{k}: {v}" for k, v in per_round.items()))
    long_points = curve_points(long_runs[args.long_batches[0]], ideal, nadir,
                               {n for n, _ in long_runs[args.long_batches[0]]["curve"]}) if long_runs else []

    print("\n| algorithm | seed | simulations | final HV | to 99 % of NSGA-II final pop. | to 99 % of NSGA-II best 120 "
          "| own time [s] |")
    print("|---|---|---|---|---|---|---|")
    for row in table:
        print(f"| {row['algorithm']} | {row['seed']} | {row['simulations']} | {row['final_hv']:.5f} | "
              f"{row['to_99pct_final_population'] or '-'} | {row['to_99pct_best_120'] or '-'} | {row['own_seconds']} |")

    print(f"\nwall time to 99 % of NSGA-II's final population (median over seeds; own time + simulations x cost "
          f"/ {args.workers} workers):")
    print("| algorithm | simulations | " + " | ".join(f"{c:g} s / simulation" for c in COSTS_S) + " |")
    print("|---|---|" + "---|" * len(COSTS_S))
    walls = {}
    for label in results:
        rows = [r for r in table if r["algorithm"] == label and r["to_99pct_final_population"]]
        if not rows:
            print(f"| {label} | not reached | " + " | ".join("-" for _ in COSTS_S) + " |")
            continue
        n = statistics.median(r["to_99pct_final_population"] for r in rows)
        own_t = statistics.median(r["own_seconds_to_target"] for r in rows)
        walls[label] = {c: own_t + n * c / args.workers for c in COSTS_S}
        print(f"| {label} | {n:g} | " + " | ".join(_hours(walls[label][c]) for c in COSTS_S) + " |")
    # NSGA-II as run: to convergence
    n = statistics.median(r["simulations"] for r in table if r["algorithm"] == "nsga2")
    own_t = statistics.median(r["own_seconds"] for r in table if r["algorithm"] == "nsga2")
    print(f"| nsga2 to convergence | {n:g} | " + " | ".join(_hours(own_t + n * c / args.workers) for c in COSTS_S) + " |")

    _figure(curves, long_points, final_population, best_120, args.out / "algorithms.png")
    (args.out / "bench_algorithms.json").write_text(json.dumps(
        {"ideal": ideal.tolist(), "nadir": nadir.tolist(), "targets": {"final_population": final_population,
                                                                       "best_120": best_120},
         "table": table, "long": long_summary}, indent=1))
    print(f"\nfigure: {args.out / 'algorithms.png'}")


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min" if seconds >= 60 \
        else f"{seconds:.0f} s"


def _figure(curves, long_points, final_population, best_120, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5))
    colours = dict(zip(curves, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for label, by_seed in curves.items():
        for i, points in enumerate(by_seed.values()):
            n, value, _ = zip(*points)
            ax.plot(n, np.array(value) / final_population, color=colours[label], lw=1.2, alpha=0.85,
                    label=label if i == 0 else None)
    if long_points:
        n, value, _ = zip(*long_points)
        ax.plot(n, np.array(value) / final_population, color="k", lw=0.8, ls=":", label="surrogate, long run")
    ax.axhline(0.99, color="grey", lw=0.8, ls="--")
    ax.axhline(0.99 * best_120 / final_population, color="grey", lw=0.8, ls="-.")
    ax.text(0.99, 0.99, "99 % of NSGA-II's final population", va="top", ha="right", fontsize=8,
            transform=ax.get_yaxis_transform())
    ax.text(0.99, 0.99 * best_120 / final_population, "99 % of NSGA-II's best 120", va="bottom", ha="right",
            fontsize=8, transform=ax.get_yaxis_transform())
    ax.set_xscale("log")
    ax.set_ylim(0.5, 1.12 * best_120 / final_population)
    ax.set_xlabel("simulations")
    ax.set_ylabel("hypervolume / NSGA-II final population's")
    ax.set_title("Paper study: the result's hypervolume against simulations (3 seeds each)")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    main()

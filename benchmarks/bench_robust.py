"""Robust design (issue 31): what a robust design costs next to its simulations, and a robust
paper-scale run on worker processes.

1. The peer's problem (GEMSEO + gemseo-fmu + gemseo-umdo on halfcar.fmu: 2.11 s a robust
   design, 32 simulations of 67 ms, the road a staircase): the paper's half car on its double
   bump, the road exact to second order (height, slope and curvature at each step), one
   objective E[J1] + 2 S[J1] (statistic "mean_plus_std", k = 2) over kf1 and bf, the body mass
   M uniform +-12 % (relative), 32 LHS samples, seed 1. Side by side in one process, a fresh
   design each round:
     (a) one robust design through cosim-opt's own path: a SerialRunner in a RobustRunner, its
         samples journalled in a run store's samples table and the design's statistics added to
         its evaluations, as a run does;
     (b) the same design's 32 parameter sets (the same M values) as 32 plain
         Evaluator.evaluate calls on the same evaluator, nothing stored.
   Goals: (a)/(b) <= 1.1x (the statistics and the journal cost nothing next to the
   simulations); (a) <= 0.211 s, a tenth of the peer's.
2. examples/robust.toml (ISO 8608 class C, a fresh road per world, mass +-12 %, tyres +-5 %,
   32 worlds, eight statistics and a chance constraint) run end to end on worker processes,
   NSGA-II (population 20, 5 generations: 100 designs) and the surrogate (40 designs), a budget
   that fits in a few minutes each on a loaded 2-core machine: wall
   time, simulations a second, and the share of the workers' time inside the simulations.

    python benchmarks/bench_robust.py [--repeats 20] [--runs 3] [--workers 2] [--pop 20]
                                      [--generations 5] [--surrogate 40] [--no-runs]
"""
from __future__ import annotations

import argparse
import cProfile
import json
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from common import ROOT, build_fmu, profile_by_layer, ratio_spread, spread

from cosim_opt.campaigns import optimisation
from cosim_opt.campaigns.store import RunStore
from cosim_opt.execution.local import SerialRunner
from cosim_opt.execution.robust import RobustRunner
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study
from cosim_opt.problem.study_file import load_study, study_from_dict

PEER_SECONDS = 2.11  # a robust design of the peer's, serial


def peer_study() -> Study:
    """The peer's problem on the paper's study file: its double bump (as a quadratic per step)."""
    data = tomllib.loads((ROOT / "examples" / "paper.toml").read_text())
    data["name"] = "robust_peer"
    data["design_variables"] = [d for d in data["design_variables"] if d["parameter"] in ("kf1", "bf")]
    j1 = next(o for o in data["objectives"] if o["name"] == "J1")
    data["objectives"] = [{**j1, "statistic": "mean_plus_std", "k": 2.0}]
    data["robust"] = {"samples": 32, "method": "lhs", "seed": 1,
                      "uncertain": [{"parameter": "M", "distribution": "uniform", "low": -0.12, "high": 0.12,
                                     "relative": True}]}
    return study_from_dict(data)


def robust_design(runner: RobustRunner, store: RunStore, x: np.ndarray) -> Evaluation:
    """One design through the runner, its statistics stored as a run stores a design's."""
    told: list[Evaluation] = []

    def on_result(_: int, e: Evaluation) -> None:
        store.add_evaluation(0, e)
        told.append(e)

    runner.evaluate(x[None, :], on_result)
    return told[0]


def per_design(fmu: Path, folder: Path, repeats: int) -> None:
    study = peer_study()
    rng = np.random.default_rng(7)
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    designs = iter(low + (high - low) * rng.random((10 * repeats + 20, len(low))))  # a fresh one each time
    with Evaluator.open(study, fmu) as evaluator:
        (folder / "per-design").mkdir()
        store = RunStore(folder / "per-design", create=True)
        runner = RobustRunner(SerialRunner(study, fmu, evaluator), study, store.samples)
        n = study.robust.samples  # type: ignore[union-attr]

        def worlds(x: np.ndarray) -> list[dict[str, float]]:
            return [evaluator.sample_parameters(x, s) for s in range(n)]

        def plain(x: np.ndarray, sets: list[dict[str, float]]) -> list[Evaluation]:
            return [evaluator.evaluate(x, "main", p) for p in sets]

        x = next(designs)  # the same numbers both ways
        robust = robust_design(runner, store, x)
        singles = plain(x, worlds(x))
        stored = runner.journal.known_samples(x[None, :], n)
        assert all(np.array_equal(stored[(0, s)].f, e.f) for s, e in enumerate(singles)), "not the same simulations"
        J1 = np.array([e.f[0] for e in singles])
        assert np.isclose(robust.f[0], J1.mean() + 2 * J1.std(ddof=1), rtol=1e-12, atol=0.0)
        print(f"one design (kf1 {x[0]:.0f}, bf {x[1]:.0f}): E[J1] + 2 S[J1] = {robust.f[0]:.4f} "
              f"+- {robust.f_se[0]:.4f} over {n} worlds, M {min(p['M'] for p in worlds(x)):.1f}-"
              f"{max(p['M'] for p in worlds(x)):.1f} kg; the same 32 J1 as the 32 single simulations", flush=True)

        in_memory = RobustRunner(SerialRunner(study, fmu, evaluator), study)  # samples journalled in memory
        times: dict[str, list[float]] = {"robust": [], "memory": [], "plain": []}
        cpu: dict[str, list[float]] = {k: [] for k in times}
        for round_ in range(repeats + 2):  # two rounds of warm-up
            x = next(designs)
            sets = worlds(x)
            for name, run in (("robust", lambda: robust_design(runner, store, x)),
                              ("memory", lambda: in_memory.evaluate(x[None, :], lambda i, e: None)),
                              ("plain", lambda: plain(x, sets))):
                t0, c0 = time.perf_counter(), time.process_time()
                run()
                if round_ >= 2:
                    times[name].append(time.perf_counter() - t0)
                    cpu[name].append(time.process_time() - c0)

        profile = cProfile.Profile()
        profile.enable()
        for _ in range(5):
            robust_design(runner, store, next(designs))
        profile.disable()
        store.close()
    by_layer, by_function = profile_by_layer(profile)
    print(f"\n1. a robust design of the peer's problem, serial, median (min-max) of {repeats} interleaved rounds:")
    print(f"  (a) RobustRunner + store, 32 samples   {spread(times['robust'], 1.0, 's')}   "
          f"(goal <= {PEER_SECONDS / 10:.3f} s: a tenth of the peer's {PEER_SECONDS} s)")
    print(f"  (a') RobustRunner, journal in memory    {spread(times['memory'], 1.0, 's')}")
    print(f"  (b) 32 plain Evaluator.evaluate         {spread(times['plain'], 1.0, 's')}")
    print(f"  (a)/(b) = {ratio_spread(times['robust'], times['plain'])} wall   (goal <= 1.1x)")
    print(f"  (a)/(b) = {ratio_spread(cpu['robust'], cpu['plain'])} CPU time of this process")
    print(f"  (a')/(b) = {ratio_spread(times['memory'], times['plain'])} wall; "
          f"{ratio_spread(cpu['memory'], cpu['plain'])} CPU")
    print(f"  CPU time per robust design (a) {spread(cpu['robust'], 1.0, 's')}, (b) {spread(cpu['plain'], 1.0, 's')}")
    print(f"  the peer's 2.11 s / (a) = {PEER_SECONDS / statistics.median(times['robust']):.1f}x")
    total = sum(by_layer.values())
    print("  cProfile of 5 robust designs, own time by layer:")
    for layer, t in sorted(by_layer.items(), key=lambda kv: -kv[1])[:8]:
        print(f"    {layer:45s} {t / 5 * 1e3:8.2f} ms/design {t / total:6.1%}")
    print("  costliest of cosim-opt's robust path (own time):")
    robust_path = ("robust.py", "samples.py", "statistics.py", "uncertainty.py", "store.py")
    for t, layer, where in sorted(by_function, reverse=True)[:40]:
        if where.startswith(robust_path) or layer == "sqlite3 itself":
            print(f"    {t / 5 * 1e3:8.3f} ms/design  {where}")


def one_run(study: Study, fmu: Path, out: Path, settings: Settings, workers: int) -> dict[str, float]:
    t0 = time.perf_counter()
    outcome = optimisation.start(study, fmu, settings, out, workers=workers)
    wall = time.perf_counter() - t0
    store = RunStore(outcome.run_dir)
    samples = store.samples.all_samples()
    designs = store.evaluation_count()
    store.close()
    simulating = sum(e.seconds for _, _, e in samples)
    optimising = outcome.result.seconds
    reporting = json.loads((outcome.run_dir / "provenance.json").read_text())["seconds_reporting"]
    return {"wall": wall, "optimising": optimising, "reporting": reporting, "designs": designs,
            "simulations": len(samples),
            "per_s": len(samples) / optimising, "inside": simulating / (workers * optimising), "inside_wall": simulating / (workers * wall),
            "front": len(outcome.result.front)}


def runs(fmu: Path, folder: Path, args: Any) -> None:
    study = load_study(ROOT / "examples" / "robust.toml")
    candidates = {
        f"NSGA-II, population {args.pop} x {args.generations} generations":
            Settings(pop_size=args.pop, generations=args.generations, seed=1),
        f"surrogate, {args.surrogate} designs": Settings(algorithm="surrogate", max_evaluations=args.surrogate, seed=1),
    }
    results: dict[str, list[dict[str, float]]] = {k: [] for k in candidates}
    for r in range(args.runs):  # interleaved: drift hits both alike
        for name, settings in candidates.items():
            out = folder / f"run-{len(results[name])}-{name.split(',')[0]}"
            results[name].append(one_run(study, fmu, out, settings, args.workers))
            print(f"  {name} (run {r + 1}): " + ", ".join(f"{k} {v:.3g}" for k, v in results[name][-1].items()),
                  flush=True)
    print(f"\n2. examples/robust.toml (32 worlds a design, ISO 8608 class C) on {args.workers} workers, "
          f"median of {args.runs} runs:")
    print("| run | designs (simulations) | wall of the run | optimisation | report | simulations/s "
          "| workers' time inside simulations: of the optimisation, of the wall |")
    print("|---|---|---|---|---|---|---|")
    for name, rs in results.items():
        def med(key: str) -> float:
            return statistics.median(r[key] for r in rs)
        print(f"| {name} | {med('designs'):.0f} ({med('simulations'):.0f}) | {med('wall'):.1f} s "
              f"({min(r['wall'] for r in rs):.1f}-{max(r['wall'] for r in rs):.1f}) | {med('optimising'):.1f} s | "
              f"{med('reporting'):.1f} s | {med('per_s'):.1f} | {med('inside'):.0%}, {med('inside_wall'):.0%} |")
    print("simulations/s: those of the optimisation (the reference design's 32 worlds included) over its time; "
          "inside: the simulations' own seconds over workers x the optimisation's time")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pop", type=int, default=20)
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--surrogate", type=int, default=40)
    parser.add_argument("--no-runs", action="store_true", help="part 1 only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmu = build_fmu.build(folder / "halfcar.fmu")
        per_design(fmu, folder, args.repeats)
        if not args.no_runs:
            runs(fmu, folder, args)


if __name__ == "__main__":
    sys.exit(main())

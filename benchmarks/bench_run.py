"""A paper-scale run: population 120, 200 generations (24,000 simulations), 2 worker processes,
and where its time goes.

    python benchmarks/bench_run.py [--workers 2] [--generations 200] [--profiled-generations 20]

Prints the wall time of the whole `cosim-opt run`, its optimisation time (goal: <= 40 s on a
quiet machine) and how that splits, then a profile of what is spent outside the FMU's own
calls:

- per design, in the workers: each evaluation's own time as the store holds it (the worker's
  Evaluator.evaluate), against the workers' share of the optimisation's wall time (the rest is
  workers waiting: for the main process between generations, for the last designs of a
  generation, for results to be passed); and a cProfile of 200 of the run's designs
  evaluated again in this process, by layer: the FMU's own calls (the compiled loop's ctypes
  call, master.c's steps included, and the PythonFMU slave's Python) against cosim-opt's;
- per generation, in the main process: a cProfile of a second, shorter run with the same
  settings, by layer (pymoo's ask and tell, the store, results arriving, waiting).

The floor: every simulation's FMU calls on the workers with nothing else, N x (FMU calls a
design) / workers.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import sqlite3
import statistics
import sys
import tempfile
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
from common import build_fmu, profile_by_layer

from cosim_opt.campaigns.optimisation import start
from cosim_opt.cli import main as cli
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import paper_study

OUR_LAYERS = ("fmi/ runner", "evaluator", "store", "runner /", "optimiser ask/tell (cosim_opt)")


def print_layers(by_layer: dict[str, float], per: float, unit: str, whole: float | None = None) -> None:
    """Each layer's seconds / per, and its share of `whole` (default: of them all)."""
    whole = whole or sum(by_layer.values())
    for layer, t in sorted(by_layer.items(), key=lambda kv: -kv[1]):
        print(f"      {layer:45s} {t / per * 1e3:8.3f} ms/{unit} {t / whole:6.1%}")


def fmu_calls(profile: cProfile.Profile) -> float:
    """Seconds inside calls into the FMU: the compiled loop's ctypes call (master.c's steps, and a
    PythonFMU slave's Python with everything it calls) and fmpy's calls (reset, set-up,
    initialisation), all cumulative."""
    import pstats
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    return sum(cumtime for (filename, _, name), (_, _, _, cumtime, _) in stats.items()
               if (filename.endswith("compiled.py") and name == "run_compiled_loop")
               or ("/fmpy/" in filename and name == "_call"))


def designs_profile(fmu: Path, X: np.ndarray) -> tuple[float, dict[str, float], list[tuple[float, str, str]], float]:
    """Of evaluating X in this process, per design: (seconds in the FMU's calls, cosim-opt's own
    seconds by layer, (own seconds, layer, function) of cosim-opt's functions, all profiled;
    wall seconds unprofiled)."""
    with Evaluator.open(paper_study(), fmu) as evaluator:
        for x in X[:20]:
            evaluator.evaluate(x)  # warm
        t0 = time.perf_counter()
        for x in X:
            evaluator.evaluate(x)
        wall = (time.perf_counter() - t0) / len(X)
        profile = cProfile.Profile()
        profile.enable()
        for x in X:
            evaluator.evaluate(x)
        profile.disable()
    by_layer, by_function = profile_by_layer(profile)
    total, in_fmu = sum(by_layer.values()), fmu_calls(profile)
    ours = [(t / len(X), layer, where) for t, layer, where in by_function if layer.startswith(OUR_LAYERS)]
    mine: dict[str, float] = {}
    for t, layer, _ in ours:
        mine[layer] = mine.get(layer, 0.0) + t
    mine["numpy and builtins called by cosim-opt"] = (total - in_fmu) / len(X) - sum(mine.values())
    return in_fmu / len(X), mine, ours, wall


def generations_profile(fmu: Path, out: Path, workers: int, generations: int
                        ) -> tuple[dict[str, float], list[tuple[float, str, str]]]:
    """The main process's own time by layer and by function over a run's optimisation (first ask
    to last commit)."""
    profile = cProfile.Profile()

    def on_generation(record: Any, s: Settings) -> None:
        if record.number == s.generations:
            profile.disable()

    settings = Settings(generations=generations, seed=1)
    start(paper_study(), fmu, settings, out, workers=workers, on_start=lambda *_: profile.enable(),
          on_generation=on_generation)
    return profile_by_layer(profile)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--profiled-generations", type=int, default=20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_fmu.build(Path(tmp) / "halfcar.fmu")
        out = Path(tmp) / "run"
        t0 = time.perf_counter()
        code = cli(["run", "--fmu", str(fmu), "--out", str(out), "--generations", str(args.generations),
                    "--workers", str(args.workers)])
        wall = time.perf_counter() - t0
        if code:
            sys.exit(code)
        prov = json.loads((out / "provenance.json").read_text())
        with closing(sqlite3.connect(f"file:{out / 'run.sqlite'}?mode=ro", uri=True)) as db:
            seconds = np.array([s for (s,) in db.execute("SELECT seconds FROM evaluations")], dtype=float)
            X = np.array([json.loads(x) for (x,) in db.execute("SELECT x FROM evaluations ORDER BY random() LIMIT 220")])
        in_fmu, by_design, design_functions, design_wall = designs_profile(fmu, X)
        by_generation, generation_functions = generations_profile(fmu, Path(tmp) / "profiled", args.workers, args.profiled_generations)

    n, gens = prov["evaluations"], prov.get("generations") or args.generations
    optimisation, waiting = prov["seconds_this_session"], prov["seconds_evaluating"]
    fmu_share = in_fmu / (in_fmu + sum(by_design.values()))
    floor = n * design_wall * fmu_share / args.workers
    print(f"\npaper-scale run: {n} simulations, {gens} generations, {args.workers} workers")
    print(f"  wall time of the command           {wall:7.1f} s")
    print(f"  optimisation (first ask to last commit) {optimisation:7.1f} s   (goal <= 40 s on a quiet machine)")
    print(f"    waiting for the workers          {waiting:7.1f} s")
    print(f"    the main process between them    {optimisation - waiting:7.1f} s   "
          f"({(optimisation - waiting) / gens * 1e3:.1f} ms a generation, the workers idle)")
    print(f"  reporting                          {prov['seconds_reporting']:7.1f} s")
    print(f"  the rest (start-up, checks, the reference and picks)  {wall - optimisation - prov['seconds_reporting']:7.1f} s")
    print(f"\nper design, in the workers: {statistics.median(seconds) * 1e3:.2f} ms median of the evaluations' "
          f"own time; their sum {seconds.sum():.1f} s is {seconds.sum() / (args.workers * waiting):.0%} of the "
          f"workers' share of the waiting ({args.workers} x {waiting:.1f} s; the rest the workers spend idle or "
          "passing results)")
    print(f"  {len(X)} of the run's designs again in this process: {design_wall * 1e3:.2f} ms a design unprofiled; "
          "profiled (cProfile, its overhead included):")
    print(f"    in the FMU's calls (the compiled loop's, fmpy's){in_fmu * 1e3:8.3f} ms/design {fmu_share:6.1%}")
    print("    the rest, cosim-opt's, by layer:")
    print_layers(by_design, 1.0, "design", in_fmu + sum(by_design.values()))
    print("    cosim-opt's most costly functions (own time):")
    for t, layer, where in sorted(design_functions, reverse=True)[:10]:
        print(f"      {t * 1e3:8.4f} ms/design  {where:50s} [{layer}]")
    print(f"  the floor, the FMU's calls alone: {n} x {design_wall * fmu_share * 1e3:.2f} ms / {args.workers} "
          f"workers = {floor:.1f} s")
    print(f"\nper generation, the main process of a {args.profiled_generations}-generation run (cProfile), by layer:")
    print_layers(by_generation, args.profiled_generations, "gen")
    print("    the most costly functions besides waiting (own time):")
    for t, layer, where in sorted(generation_functions, reverse=True)[:11]:
        if layer != "waiting for the workers":
            print(f"      {t / args.profiled_generations * 1e3:8.3f} ms/gen  {where:50s} [{layer}]")


if __name__ == "__main__":
    main()

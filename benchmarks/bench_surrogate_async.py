"""Does the surrogate keep every worker busy? Wall time of a 60-evaluation surrogate run against
a 60-sample DOE on the same costly FMU and workers, end to end through the campaigns API (what
`cosim-opt run --algorithm surrogate` and `cosim-opt doe` do, each with its report), side by side.

The costly FMU: the native C half car (tests/fmus/halfcar_native.c, built here with gcc) on the
paper's double bump with a 20 µs communication step (225,000 steps: about 0.5 s a simulation,
outputs kept every 10 ms). Goal: the surrogate within 1.25x the DOE. "rounds" is the surrogate's
synchronous rounds (the code before the asynchronous driver: optimisers.loop), for comparison.

    python benchmarks/bench_surrogate_async.py [--workers 2] [--evaluations 60] [--repeats 1] [--no-rounds]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from common import ROOT

sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests"))

from native_fmus import OUTPUTS, build_native_fmu, halfcar_native_xml  # noqa: E402

from cosim_opt.campaigns import optimisation, sensitivity  # noqa: E402
from cosim_opt.campaigns.meta import Plan  # noqa: E402
from cosim_opt.campaigns.store import RunStore  # noqa: E402
from cosim_opt.optimisers import asynchronous  # noqa: E402
from cosim_opt.optimisers.settings import Settings  # noqa: E402
from cosim_opt.problem.evaluator import Evaluator  # noqa: E402
from cosim_opt.problem.study import Study  # noqa: E402
from cosim_opt.problem.study_file import study_from_dict  # noqa: E402

STEP_S = 20e-6


def costly_study() -> Study:
    bounds = {"kf1": (5000, 15000), "kr1": (5000, 15000), "bf": (500, 2000), "br": (500, 2000),
              "kf2": (50000, 150000), "kr2": (50000, 150000)}  # the paper's
    return study_from_dict({
        "name": "costly_native_halfcar",
        "simulation": {"stop_time_s": 4.5, "step_s": STEP_S, "output_interval_s": 0.01},
        "road": {"kind": "double_bump", "amplitude_m": 0.08, "speed_m_s": 30.0, "wheelbase_m": 2.7,
                 "front_input": "z01", "rear_input": "z02"},
        "design_variables": [{"parameter": n, "low": lo, "high": hi} for n, (lo, hi) in bounds.items()],
        "objectives": [{"name": f"J{i + 1}", "output": o} for i, o in enumerate(OUTPUTS)]})


def seconds_a_simulation(study: Study, fmu: Path) -> float:
    with Evaluator.open(study, fmu) as evaluator:
        x = evaluator.reference_design
        evaluator.evaluate(x)
        t0 = time.perf_counter()
        evaluator.evaluate(x)
        return time.perf_counter() - t0


def timed(run: Callable[[], dict[str, float]]) -> dict[str, float]:
    t0 = time.perf_counter()
    parts = run()
    return {"wall": time.perf_counter() - t0, **parts}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--evaluations", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--no-rounds", action="store_true", help="leave out the synchronous rounds")
    args = parser.parse_args()
    study = costly_study()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmu = build_native_fmu(ROOT / "tests" / "fmus" / "halfcar_native.c", halfcar_native_xml(), "halfcar_native",
                               folder / "halfcar_native.fmu")
        cost = seconds_a_simulation(study, fmu)
        print(f"one simulation: {cost:.3f} s ({STEP_S * 1e6:g} µs steps); {args.evaluations} evaluations on "
              f"{args.workers} workers", flush=True)
        runs = [0]

        def out() -> Path:
            runs[0] += 1
            return folder / f"run{runs[0]}"

        def doe() -> dict[str, float]:
            outcome = sensitivity.start("doe", study, fmu, Plan("doe", "lhs", args.evaluations, 1), out(),
                                        workers=args.workers)
            assert outcome.simulated == args.evaluations and outcome.failed == 0
            return {}

        def surrogate(asynchronously: bool) -> Callable[[], dict[str, float]]:
            def run() -> dict[str, float]:
                applies = asynchronous.applies
                if not asynchronously:  # the code before: the synchronous rounds of optimisers.loop
                    asynchronous.applies = lambda settings, store: False  # type: ignore[assignment]
                try:
                    outcome = optimisation.start(study, fmu, Settings(algorithm="surrogate", seed=1,
                                                                      max_evaluations=args.evaluations),
                                                 out(), workers=args.workers)
                finally:
                    asynchronous.applies = applies  # type: ignore[assignment]
                provenance = json.loads((outcome.run_dir / "provenance.json").read_text())
                assert outcome.result.simulated == args.evaluations
                store = RunStore(outcome.run_dir)
                simulating = sum(e.seconds for e in store.evaluations())
                store.close()
                return {"optimising": outcome.result.seconds, "own": outcome.result.seconds -
                        outcome.result.evaluation_seconds, "reporting": provenance["seconds_reporting"],
                        "front": provenance["front_size"],
                        "busy": simulating / (args.workers * outcome.result.seconds)}
            return run

        candidates = {"doe": doe, "surrogate": surrogate(True)}
        if not args.no_rounds:
            candidates["rounds"] = surrogate(False)
        times: dict[str, list[dict[str, float]]] = {k: [] for k in candidates}
        for _ in range(args.repeats):  # interleaved: drift hits all alike
            for name, fn in candidates.items():
                times[name].append(timed(fn))
                print(f"  {name}: " + ", ".join(f"{k} {v:.1f}" for k, v in times[name][-1].items()), flush=True)

    def median(name: str, key: str = "wall") -> float:
        return statistics.median(t[key] for t in times[name])

    print(f"\n| | wall [s] | of which optimising | main process's own time* | workers busy** | reporting "
          "| ratio to the DOE |")
    print("|---|---|---|---|---|---|---|")
    print(f"| DOE, {args.evaluations} LHS samples | {median('doe'):.1f} | | | | | 1.00x |")
    for name, label in (("surrogate", "surrogate, asynchronous"), ("rounds", "surrogate, synchronous rounds (before)")):
        if name in times:
            ratios = [s["wall"] / d["wall"] for s, d in zip(times[name], times["doe"])]
            print(f"| {label} | {median(name):.1f} | {median(name, 'optimising'):.1f} | {median(name, 'own'):.1f} | "
                  f"{median(name, 'busy'):.0%} | {median(name, 'reporting'):.1f} (front of {median(name, 'front'):g}) | "
                  f"**{statistics.median(ratios):.2f}x** |")
    print("* proposing and recording: the optimising time less the time the main process waited for the workers\n"
          "** the simulations' own seconds over workers x optimising time (goal: the surrogate within 1.25x the DOE)")


if __name__ == "__main__":
    main()

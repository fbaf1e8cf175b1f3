"""Per-design overhead as a user meets it: a serial optimisation run (`--workers 0`) over the
native C half car (tests/fmus/halfcar_native.c), per design, against a master loop written in
C (benchmarks/c_master.c) doing the same FMI calls over the same FMU, side by side in one
process, interleaved rounds:

    (a) the C master loop, its own timing per design;
    (b) cosim_opt.campaigns.optimisation.start(..., workers=0): the Result's optimisation
        time (Result.seconds: optimise() from building the optimiser to the run's result chosen
        among its evaluations, the report writing excluded) divided by the designs it simulated.

Both as wall time and as CPU time (this process's from on_start, before the optimiser is
built, to the last generation's commit: the result's choice after it, by hypervolume, 25-40 ms
a run at population 120 in 4 objectives, is in the wall time only; the C master's from
getrusage of its process): on a shared, busy machine the CPU ratio is the one that holds still.

Then a cProfile of one run's optimisation, its time outside the FMU grouped by layer, per
design and per generation. The compiled loop's call (ctypes into master.c, which calls the
FMU) is the FMU's own time plus master.c's few per-step operations.

With --workers N (N > 0): also the head node's own CPU time per evaluation of a run on N local
worker processes over an FMU that costs nearly nothing (the same half car, 2 steps of 10 ms):
this process's CPU seconds from the first ask to the last commit over the designs simulated,
what caps how many evaluations a second any number of workers can deliver.

    python benchmarks/bench_overhead.py [--rounds 5] [--pop 20] [--generations 10] [--workers 2]
"""
from __future__ import annotations

import argparse
import dataclasses
import cProfile
import resource
import statistics
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_native import build, study as native_study
from common import profile_by_layer, ratio_spread, spread

from cosim_opt.campaigns.optimisation import start
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.study import Study

BOUNDS = {"kf1": (3e3, 1e4), "kr1": (3e3, 1e4), "bf": (300, 2000), "br": (300, 2000),
          "kf2": (5e4, 2e5), "kr2": (5e4, 2e5)}  # around bench_native's designs: every one is stable


def study() -> Study:
    """bench_native's study, its design box narrowed to the car's stable designs."""
    base = native_study()
    return dataclasses.replace(base, design_variables=tuple(
        dataclasses.replace(v, low=BOUNDS[v.parameter][0], high=BOUNDS[v.parameter][1])
        for v in base.design_variables))


def zero_cost_study() -> Study:
    """study(), simulated for two communication steps: the FMU costs next to nothing."""
    base = study()
    return dataclasses.replace(base, simulation=dataclasses.replace(base.simulation, stop_time_s=0.02))


def one_run(fmu: Path, out: Path, settings: Settings, profile: cProfile.Profile | None = None,
            workers: int = 0, of: Study | None = None) -> tuple[float, float, int]:
    """(wall seconds of optimisation (Result.seconds), CPU seconds of this process from the first
    ask to the last generation's commit, designs simulated) of one serial run into `out`."""
    cpu: list[float] = []

    def on_start(*_: Any) -> None:
        cpu.append(time.process_time())
        if profile is not None:
            profile.enable()

    def on_generation(record: Any, s: Settings) -> None:
        if record.number == s.generations:
            if profile is not None:
                profile.disable()
            cpu.append(time.process_time())

    outcome = start(of or study(), fmu, settings, out, workers=workers, on_start=on_start,
                    on_generation=on_generation)
    return outcome.result.seconds, cpu[-1] - cpu[0], outcome.result.simulated


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--pop", type=int, default=20)
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--workers", type=int, default=0, help="also the head node's CPU per evaluation on N workers")
    args = parser.parse_args()
    settings = Settings(pop_size=args.pop, generations=args.generations, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmu, library, master = build(folder)
        c_wall: list[float] = []
        c_cpu: list[float] = []
        run_wall: list[float] = []
        run_cpu: list[float] = []

        def c_round(designs: int, rounds: int = 3) -> None:
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            done = subprocess.run([str(master), str(library), str(designs), str(rounds)], capture_output=True,
                                  text=True, check=True)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            c_wall.append(float(done.stdout.split()[0]) * 1e-3)  # its own median of its rounds
            c_cpu.append((after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) / (designs * rounds))

        one_run(fmu, folder / "warm", settings)
        for r in range(args.rounds):
            wall, cpu, simulated = one_run(fmu, folder / f"run{r}", settings)
            run_wall.append(wall / simulated)
            run_cpu.append(cpu / simulated)
            c_round(simulated)
        head_cpu: list[float] = []
        for r in range(args.rounds if args.workers > 0 else 0):
            _, cpu, evaluations = one_run(fmu, folder / f"head{r}", settings, workers=args.workers,
                                          of=zero_cost_study())
            head_cpu.append(cpu / evaluations)
        profile = cProfile.Profile()
        _, _, simulated = one_run(fmu, folder / "profiled", settings, profile)
    print(f"per design, a serial run (workers=0) of {args.pop} x {args.generations} generations ({simulated} designs), "
          f"median (min-max) of {args.rounds} interleaved rounds:")
    print(f"  (a) C master loop, wall                   {spread(c_wall)}")
    print(f"  (b) serial optimisation, wall (Result.seconds) {spread(run_wall)}")
    print(f"  (b)/(a) wall = {ratio_spread(run_wall, c_wall)} (goal <= 1.2x)")
    print(f"  (a) C master loop, CPU (process start included) {spread(c_cpu)}")
    print(f"  (b) serial optimisation, CPU from first ask to last commit {spread(run_cpu)}")
    print(f"  (b)/(a) CPU  = {ratio_spread(run_cpu, c_cpu)} (the load-proof figure on a busy machine)")
    if head_cpu:
        print(f"  head node's CPU per evaluation on {args.workers} local workers, a zero-cost FMU: "
              f"{spread(head_cpu)} (goal <= 0.1 ms)")

    by_layer, by_function = profile_by_layer(profile)
    total = sum(by_layer.values())
    generations = args.generations
    print(f"\nprofile of one run's optimisation (cProfile, its own overhead included: {total:.2f} s), own time "
          "by layer, per design and per generation:")
    for layer, t in sorted(by_layer.items(), key=lambda kv: -kv[1]):
        print(f"  {layer:45s} {t / simulated * 1e3:8.3f} ms/design {t / generations * 1e3:8.2f} ms/gen "
              f"{100 * t / total:5.1f} %")
    print("\n  top functions outside the compiled loop call (own time):")
    for t, layer, where in sorted(by_function, reverse=True)[:25]:
        if layer.startswith("compiled loop"):
            continue
        print(f"  {t / simulated * 1e3:8.4f} ms/design  {where:60s} [{layer}]")


if __name__ == "__main__":
    main()

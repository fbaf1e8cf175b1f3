"""A native FMU at its own speed: time per design of cosim-opt's evaluator over a hand-written
C half car (tests/fmus/halfcar_native.c: FMI 2.0, canInterpolateInputs, RK4 inside, the
road through input derivatives of orders 1 and 2), side by side with

    (a) a master loop written in C (benchmarks/c_master.c) doing the same FMI calls, and
    (b) the evaluator's Python loop (fmpy's setReal / setRealInputDerivatives / doStep / getReal),
    (c) the evaluator's compiled loop (master.c), the default.

Both are built here with the machine's gcc. Medians (min-max) of interleaved rounds.

    python benchmarks/bench_native.py [--rounds 15] [--designs 20]
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import interleaved_times, ratio_spread, spread

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study_file import study_from_dict

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent / "tests"
sys.path.insert(0, str(TESTS))
from native_fmus import OUTPUTS, build_native_fmu, halfcar_native_xml  # noqa: E402


def build(folder: Path) -> tuple[Path, Path, Path]:
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    fmu = build_native_fmu(TESTS / "fmus" / "halfcar_native.c", halfcar_native_xml(), "halfcar_native",
                           folder / "halfcar_native.fmu")
    library = folder / "halfcar_native.so"
    master = folder / "c_master"
    subprocess.run(["gcc", "-O2", f"-I{headers}", str(HERE / "c_master.c"), "-o", str(master), "-ldl", "-lm"], check=True)
    return fmu, library, master


def study():
    return study_from_dict({
        "name": "native", "simulation": {"stop_time_s": 4.5, "step_s": 0.01, "output_interval_s": 0.01},
        "road": {"kind": "double_bump", "amplitude_m": 0.08, "speed_m_s": 30.0, "wheelbase_m": 2.7,
                 "front_input": "z01", "rear_input": "z02"},
        "design_variables": [{"parameter": n, "low": 1.0, "high": 1e6} for n in ("kf1", "kr1", "bf", "br", "kf2", "kr2")],
        "objectives": [{"name": f"J{i + 1}", "output": o} for i, o in enumerate(OUTPUTS)]})


def designs(n: int) -> np.ndarray:
    """The benchmarks' n designs of the native half car (springs, dampers, tyres), all stable."""
    return np.array([[5000 + 100 * d, 6000 + 50 * d, 600 + 10 * d, 700, 80000, 120000 - 100 * d]
                     for d in range(n)], dtype=float)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--designs", type=int, default=20)
    args = parser.parse_args()
    X = designs(args.designs)
    with tempfile.TemporaryDirectory() as tmp:
        fmu, library, master = build(Path(tmp))
        with Evaluator.open(study(), fmu) as compiled, Evaluator.open(study(), fmu) as python:
            python.runner.use_compiled_loop = False
            a, b = compiled.objectives(X[0]), python.objectives(X[0])
            assert np.array_equal(a, b), (a, b)
            j1_sum = sum(compiled.objectives(x)[0] for x in X)

            def c_master_round():
                done = subprocess.run([str(master), str(library), str(args.designs), "1"], capture_output=True,
                                      text=True, check=True)
                c_times.append(float(done.stdout.split()[0]) * 1e-3)
                c_check.append(float(done.stdout.split()[3]))

            c_times: list[float] = []
            c_check: list[float] = []
            times = interleaved_times({"compiled": lambda: [compiled.objectives(x) for x in X],
                                       "python": lambda: [python.objectives(x) for x in X],
                                       "c": c_master_round}, args.rounds)
    per = {k: [t / args.designs for t in v] for k, v in times.items() if k != "c"}
    c = c_times[-args.rounds:]  # the C master's own timing of its designs (without process start-up)
    print(f"time per design, paper settings, {args.designs} designs a round, median (min-max) of {args.rounds} rounds:")
    print(f"  (a) C master loop                 {spread(c)}")
    print(f"  (b) evaluator, Python loop        {spread(per['python'])}")
    print(f"  (c) evaluator, compiled loop      {spread(per['compiled'])}")
    print(f"  (c)/(a) = {ratio_spread(per['compiled'], c)} (goal <= 1.5x)")
    print(f"  (b)/(a) = {ratio_spread(per['python'], c)}")
    print(f"  (b)/(c) = {ratio_spread(per['python'], per['compiled'])} faster with the compiled loop")
    print(f"  J1 summed over the designs: evaluator {j1_sum:.9f}, C master {statistics.median(c_check):.9f}")


if __name__ == "__main__":
    sys.exit(main())

"""What FMU debug logging costs: time per design of the evaluator over the chatty C half car
(tests/fmus/halfcar_native.c logs every FMI call when instantiated with loggingOn: ~1,800
messages a simulation, each through fmpy's logger into a Python callback), with logging off
(the default) and on (--fmu-logging), side by side in interleaved rounds; and a check that
both give the same objectives bit for bit. Then the same half car built to log every call
whatever it is told (-DALWAYS_LOG, as many exported FMUs do): the evaluator, its messages into
the C logger (fmi/c_log.py), against a master loop written in C (benchmarks/c_master.c, whose
logger does nothing) over the same FMU; goal <= 1.2x.

    python benchmarks/bench_logging.py [--rounds 15] [--designs 20]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_native import HERE as BENCHMARKS, designs, study
from common import interleaved_times, ratio_spread, spread

from cosim_opt.fmi.runner import FMU_LOGGING
from cosim_opt.problem.evaluator import Evaluator

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from native_fmus import build_native_fmu, halfcar_native_xml  # noqa: E402


def main() -> None:
    import os
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--designs", type=int, default=20)
    args = parser.parse_args()
    X = designs(args.designs)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_native_fmu(HERE.parent / "tests" / "fmus" / "halfcar_native.c", halfcar_native_xml(),
                               "halfcar_native", Path(tmp) / "halfcar_native.fmu")
        os.environ[FMU_LOGGING] = "0"
        quiet = Evaluator.open(study(), fmu)
        os.environ[FMU_LOGGING] = "1"
        chatty = Evaluator.open(study(), fmu)
        del os.environ[FMU_LOGGING]
        with quiet, chatty:
            assert not quiet.runner.debug_logging and chatty.runner.debug_logging
            a = np.array([quiet.objectives(x) for x in X])
            b = np.array([chatty.objectives(x) for x in X])
            assert np.array_equal(a, b), "logging changed a number"
            times = interleaved_times({"off": lambda: [quiet.objectives(x) for x in X],
                                       "on": lambda: [chatty.objectives(x) for x in X]}, args.rounds)
            loop = quiet.runner.loop_info["loop"]
    per = {k: [t / args.designs for t in v] for k, v in times.items()}
    print(f"chatty C half car, {loop} loop, time per design, median (min-max) of {args.rounds} rounds "
          f"of {args.designs} designs:")
    print(f"  FMU debug logging off (default)   {spread(per['off'])}")
    print(f"  FMU debug logging on              {spread(per['on'])}")
    print(f"  on/off = {ratio_spread(per['on'], per['off'])}; objectives identical bit for bit: yes")
    always_logging(args.rounds, args.designs)


def always_logging(rounds: int, n_designs: int) -> None:
    """The half car that logs every call whatever it is told: the evaluator against a C master loop."""
    import fmpy
    from cosim_opt.fmi.runner import FmuRunner
    X = designs(n_designs)
    calls = [0]
    logger = FmuRunner._logger

    def counted(self: FmuRunner, *args: object) -> None:
        calls[0] += 1
        logger(self, *args)
    FmuRunner._logger = counted  # type: ignore[method-assign]
    with tempfile.TemporaryDirectory() as tmp:
        fmu = build_native_fmu(HERE.parent / "tests" / "fmus" / "halfcar_native.c", halfcar_native_xml(),
                               "halfcar_native", Path(tmp) / "halfcar_native.fmu", ("ALWAYS_LOG",))
        master = Path(tmp) / "c_master"
        subprocess.run(["gcc", "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(BENCHMARKS / "c_master.c"),
                        "-o", str(master), "-ldl", "-lm"], check=True)
        c_times: list[float] = []

        def c_master_round() -> None:
            done = subprocess.run([str(master), str(Path(tmp) / "halfcar_native.so"), str(n_designs), "1"],
                                  capture_output=True, text=True, check=True)
            c_times.append(float(done.stdout.split()[0]) * 1e-3)  # its own timing, without process start-up

        with Evaluator.open(study(), fmu) as evaluator:
            times = interleaved_times({"evaluator": lambda: [evaluator.objectives(x) for x in X],
                                       "c": c_master_round}, rounds)
            loop = evaluator.runner.loop_info["loop"]
            per_simulation = calls[0] / ((rounds + 1) * n_designs)
    FmuRunner._logger = logger  # type: ignore[method-assign]
    per = [t / n_designs for t in times["evaluator"]]
    c = c_times[-rounds:]
    print(f"C half car logging every call whatever it is told (-DALWAYS_LOG), {loop} loop, time per design:")
    print(f"  C master loop (no-op logger)      {spread(c)}")
    print(f"  evaluator, C logger (default)     {spread(per)}")
    print(f"  evaluator/C master = {ratio_spread(per, c)} (goal <= 1.2x); "
          f"Python logger calls per simulation: {per_simulation:g}")


if __name__ == "__main__":
    sys.exit(main())

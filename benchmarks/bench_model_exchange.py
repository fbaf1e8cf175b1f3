"""The model-exchange path at FMPy's own speed: one simulation of a model-exchange-only FMU
through cosim-opt's runner (FmuRunner.simulate, which hands the FMU to FMPy's CVODE), side by
side with the same simulation through `fmpy.simulate_fmu` called directly on the same unpacked
FMU, the same solver, tolerance, output interval and outputs, the constant input as a start value.

The FMU is the project's own model-exchange test FMU (tests/fmus/oscillator_me.c, built here
with the machine's gcc: FMPy ships none), with a constant input u. Rounds are interleaved
(runner, fmpy, runner, ...) so that drift hits both alike; the ratio is the median of the
per-round ratios.

    python benchmarks/bench_model_exchange.py [--rounds 15] [--stop-time 10] [--step 0.01]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import interleaved_times, ratio_spread, spread

from cosim_opt.fmi.model_exchange import RELATIVE_TOLERANCE, SOLVER
from cosim_opt.fmi.runner import FmuRunner, Grid

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))
from native_fmus import build_native_fmu, oscillator_xml  # noqa: E402

PARAMETERS = {"k": 40.0, "c": 1.0}
U = 0.5  # the constant input


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--step", type=float, default=0.01)
    args = parser.parse_args()
    from fmpy import simulate_fmu

    grid = Grid(args.stop_time, args.step)
    with tempfile.TemporaryDirectory() as folder:
        fmu = build_native_fmu(TESTS / "fmus" / "oscillator_me.c", oscillator_xml(co_simulation=False), "oscillator",
                               Path(folder) / "oscillator_me.fmu")
        with FmuRunner(fmu) as runner:
            unzipdir, md = str(runner._unzipdir), runner.model_description
            inputs = {"u": np.full(grid.n_steps + 1, U)}

            def through_runner() -> np.ndarray:
                return runner.simulate(grid=grid, parameters=PARAMETERS, inputs=inputs, outputs=["x"])

            def through_fmpy() -> np.ndarray:
                return simulate_fmu(unzipdir, validate=False, start_time=0.0, stop_time=grid.stop_time_s,
                                      solver=SOLVER, relative_tolerance=RELATIVE_TOLERANCE,
                                      output_interval=grid.step_s, fmi_type="ModelExchange",
                                      start_values={**PARAMETERS, "u": U}, output=["x"], model_description=md)

            direct = through_fmpy()  # its rows: the output points and the events between them
            x = np.interp(grid.output_times, direct["time"], direct["x"])
            difference = float(np.max(np.abs(through_runner()[:, 0] - x)))
            times = interleaved_times({"runner": through_runner, "fmpy": through_fmpy}, args.rounds)
    print(f"model exchange, {grid.n_steps} output steps of {grid.step_s:g} s, constant input, "
          f"{args.rounds} interleaved rounds")
    print(f"  cosim-opt runner      {spread(times['runner'])}")
    print(f"  fmpy.simulate_fmu     {spread(times['fmpy'])}")
    print(f"  runner / fmpy         {ratio_spread(times['runner'], times['fmpy'])}  "
          f"(median of the medians {statistics.median(times['runner']) / statistics.median(times['fmpy']):.2f}x)")
    print(f"  largest difference of x: {difference:.3g}")


if __name__ == "__main__":
    main()

"""halfcar.fmu against the do-nothing floor: one 4.5 s paper simulation, 0.01 s steps, via fmpy.

    python benchmarks/bench_fmu.py [--repeats 40]

Both FMUs run the same loop (cosim_opt's FmuRunner: instance reused, reset per run,
4 road inputs set and 4 outputs read every step), interleaved in one process.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from common import build_floor_fmu, build_fmu, interleaved_medians

from cosim_opt.evaluate import Evaluator
from cosim_opt.study import paper_study


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        halfcar = build_fmu.build(Path(tmp) / "halfcar.fmu")
        floor = build_floor_fmu(Path(tmp) / "floor.fmu")
        study = paper_study()
        with Evaluator(study, halfcar) as model, Evaluator(study, floor) as nothing:
            medians = interleaved_medians({"halfcar": lambda: model.objectives(None),
                                           "floor": lambda: nothing.objectives(None)}, args.repeats)
    ratio = medians["halfcar"] / medians["floor"]
    print(f"one paper simulation (450 steps of 0.01 s), median of {args.repeats}:")
    print(f"  halfcar.fmu      {medians['halfcar'] * 1e3:7.2f} ms")
    print(f"  do-nothing floor {medians['floor'] * 1e3:7.2f} ms")
    print(f"  ratio            {ratio:7.2f}x  (goal <= 1.5x)")


if __name__ == "__main__":
    main()

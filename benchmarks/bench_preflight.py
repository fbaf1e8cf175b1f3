"""What the pre-flight costs: opening an FMU (unpack, first load in a child process, instantiate
in this one) against the pre-flight alone, for the native C FMU and the PythonFMU half car
(whose first load imports numpy in the child). The pre-flight runs once per FMU file and
process: here on a fresh copy of the file each round.

    python benchmarks/bench_preflight.py [--rounds 7]
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from common import build_fmu, spread

from cosim_opt.fmi.model import describe_fmu
from cosim_opt.fmi.preflight import check_first_load
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.scratch import discard, unpack

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
from native_fmus import NATIVE_XML, build_native_fmu  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmus = {"native C FMU": build_native_fmu(HERE.parent / "tests" / "fmus" / "native_fmi2.c", NATIVE_XML,
                                                 "native", folder / "native.fmu"),
                "PythonFMU half car": build_fmu.build(folder / "halfcar.fmu")}
        print(f"median (min-max) of {args.rounds} rounds:")
        for label, fmu in fmus.items():
            opened, alone = [], []
            for k in range(args.rounds):
                fresh = shutil.copy(fmu, folder / f"{fmu.stem}-{k}a.fmu")
                t0 = time.perf_counter()
                FmuRunner(fresh).close()  # unpack + pre-flight + instantiate + free
                opened.append(time.perf_counter() - t0)
                fresh = Path(shutil.copy(fmu, folder / f"{fmu.stem}-{k}b.fmu"))
                unzipdir = unpack(fresh)
                description = describe_fmu(fresh)
                t0 = time.perf_counter()
                check_first_load(fresh, unzipdir, description)
                alone.append(time.perf_counter() - t0)
                discard(unzipdir)
            share = statistics.median(alone) / statistics.median(opened)
            print(f"  {label:20s} open (with pre-flight) {spread(opened)}; pre-flight alone {spread(alone)} "
                  f"({100 * share:.0f} % of the open)")


if __name__ == "__main__":
    sys.exit(main())

"""A paper-scale run: population 120, 200 generations (24,000 simulations), 2 worker processes.

    python benchmarks/bench_run.py [--workers 2] [--generations 200]

Prints the wall time of the whole `cosim-opt run` and how it splits into waiting for the
FMU simulations and everything else (pymoo, sorting, the reference and E simulations,
saving, plotting). Goal: at most 3 minutes wall, under 5 % outside the simulations.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from common import build_fmu

from cosim_opt.cli import main as cli


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--generations", type=int, default=200)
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
    outside = wall - prov["seconds_evaluating"]
    print(f"\npaper-scale run: {prov['evaluations']} simulations, {args.workers} workers")
    print(f"  wall time                      {wall:7.1f} s   (goal <= 180 s)")
    print(f"  waiting for simulations        {prov['seconds_evaluating']:7.1f} s")
    print(f"  everything else                {outside:7.1f} s   ({outside / wall:.1%} of the wall; goal < 5 %)")
    print(f"    of which reporting/plotting  {prov['seconds_reporting']:7.1f} s")
    print(f"  throughput                     {prov['evaluations'] / prov['seconds_evaluating']:7.1f} simulations/s")


if __name__ == "__main__":
    main()

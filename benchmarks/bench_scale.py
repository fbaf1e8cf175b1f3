"""Throughput (designs/s) at the paper's settings: 1 and 2 local workers, 2 Dask workers.

    python benchmarks/bench_scale.py [--designs 480] [--repeats 3]

Each runner is started once and warmed up; then the same generation-sized batches of
random designs are evaluated in turn by every runner (interleaved), medians reported.
The Dask cluster is a LocalCluster of 2 single-threaded worker processes on this machine.
A control measures, in the same loop, what 2 processes of plain Python arithmetic gain
over 1 here: the machine's own ceiling for the 1 -> 2 speed-up.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from common import build_fmu

from cosim_opt.execution.cluster import DaskRunner
from cosim_opt.execution.local import ProcessRunner
from cosim_opt.problem.study import paper_study


def _spin(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--designs", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from distributed import LocalCluster

    study = paper_study()
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    X = low + np.random.default_rng(0).random((args.designs, len(low))) * (high - low)
    with tempfile.TemporaryDirectory() as tmp, \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        fmu = build_fmu.build(Path(tmp) / "halfcar.fmu")
        runners = {"1 local worker": ProcessRunner(study, fmu, 1),
                   "2 local workers": ProcessRunner(study, fmu, 2),
                   "2 Dask workers": DaskRunner(study, fmu, cluster.scheduler_address)}
        rates: dict[str, list[float]] = {k: [] for k in runners}
        control: dict[int, list[float]] = {1: [], 2: []}
        import multiprocessing
        pools = {k: multiprocessing.get_context("spawn").Pool(k) for k in (1, 2)}
        try:
            for r in runners.values():
                r.evaluate(X[:24], lambda i, e: None)  # start-up and warm-up
            for _ in range(args.repeats):
                for k, pool in pools.items():
                    t0 = time.perf_counter()
                    pool.map(_spin, [1_000_000] * 8)
                    control[k].append(8 / (time.perf_counter() - t0))
                for name, r in runners.items():
                    t0 = time.perf_counter()
                    for start in range(0, len(X), 120):  # generation-sized batches, as in a run
                        r.evaluate(X[start:start + 120], lambda i, e: None)
                    rates[name].append(len(X) / (time.perf_counter() - t0))
        finally:
            for r in runners.values():
                r.close()
            for pool in pools.values():
                pool.close()
    m = {k: statistics.median(v) for k, v in rates.items()}
    print(f"throughput at the paper's settings, {args.designs} designs, median of {args.repeats}:")
    for name, rate in m.items():
        print(f"  {name:<16} {rate:7.1f} designs/s")
    local2 = m["2 local workers"]
    print(f"  speed-up 1 -> 2 local workers: {local2 / m['1 local worker']:.2f}x (goal >= 1.8x)")
    ceiling = statistics.median(control[2]) / statistics.median(control[1])
    print(f"  control, plain Python work 1 -> 2 processes: {ceiling:.2f}x (this machine's ceiling)")
    print(f"  Dask / local pool (2 workers): {m['2 Dask workers'] / local2:.2f} (goal within 15 %)")


if __name__ == "__main__":
    main()

"""A many-worker Dask cluster simulated on this machine: worker utilisation by algorithm and
cluster size, and the head node's own CPU time per evaluation.

    python benchmarks/bench_cluster.py [--workers 8,32,128] [--algorithms nsga2,surrogate,nsga2-async]
        [--evaluations N | --evaluations-per-worker 40] [--pop-size 120] [--median-ms-per-worker 8] [--head-workers 32]
        [--head-evaluations 24000] [--skip-utilisation] [--skip-head] [--full-housekeeping]

The FMU is tests/fmus/sleepy_fmi2.c: each design sleeps (wall time, almost no CPU) for its own
duration, lognormal with a 2x spread (sigma = ln 2) and drawn from a hash of its parameters, so
that 128 workers can sleep at once on 2 cores. Its median is `--median-ms-per-worker` times the
workers (8 ms: 64 ms on 8 workers, 1 s on 128): the cluster then asks the machine for the same
number of designs a second at every size, well within what its cores do, so what is measured is
the algorithm's waiting, not this machine's CPU.

The cluster is a LocalCluster (its scheduler and the workers' nannies in one process of its own,
started by this script with --serve; each worker a process of one thread, which simulates in a
child process of its own: execution/cluster.py). This process is the head node and runs
cosim-opt's real Dask runner (`--dask ADDRESS`): campaigns.optimisation.start, the run store,
the report. The clock starts once every worker has its simulating child (a warm-up) and stops at
the run's last generation record. The workers' own housekeeping (Dask's profiler, ticks and
monitors) is slowed down (HOUSEKEEPING; --full-housekeeping keeps Dask's rates): on 2 cores, 64
workers' housekeeping alone took most of the machine.

- utilisation = the designs' simulation wall time as the workers report it (Evaluation.seconds),
  summed, over workers x the run's wall time;
- the head node's CPU per evaluation: time.process_time of this process (every thread: the Dask
  client's too; not the scheduler, which on a real cluster is not the user's process either)
  over the evaluations, on the zero-cost build of the FMU (median 0: it returns at once); also
  from the first generation record on (the ceiling of a long run: no start-up, which imports
  pymoo and builds the optimiser once), and the same for the Dask runner alone (its evaluate over generation-sized batches, nothing stored).
"""
from __future__ import annotations

import argparse
import os
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import closing, contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from native_fmus import build_sleepy_fmu  # noqa: E402

DASK_CONFIG = {"distributed.comm.timeouts.connect": "180s", "distributed.comm.timeouts.tcp": "180s",
               "distributed.scheduler.worker-ttl": "10 minutes"}
# Each Dask worker keeps house on its own: a statistical profiler sampling its threads every 10 ms,
# an event-loop tick every 20 ms, a memory check every 100 ms, a system monitor every 500 ms. A
# real cluster gives each worker a core, where that is 1-2 % of it; 64 workers on this machine's 2
# cores made it 1.4 cores of the 2 while every design only slept (measured with top, 2026-12-24).
# Slowed down here, so that what is measured is the algorithms' waiting, not this housekeeping.
HOUSEKEEPING = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                "distributed.worker.memory.monitor-interval": "1s",
                "distributed.admin.system-monitor.interval": "5s",
                "distributed.admin.system-monitor.gil.enabled": False}


def serve(n_workers: int) -> None:
    """--serve: a LocalCluster of n single-threaded worker processes; prints its address, ends
    when its standard input closes."""
    import dask
    from distributed import LocalCluster
    dask.config.set({**DASK_CONFIG, **({} if os.environ.get("BENCH_CLUSTER_HOUSEKEEPING") else HOUSEKEEPING)})
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster:
        print(cluster.scheduler_address, flush=True)
        sys.stdin.read()


@contextmanager
def cluster(n_workers: int) -> Iterator[tuple[str, int]]:
    """The address of a LocalCluster served by a process of its own, and that process's pid."""
    process = subprocess.Popen([sys.executable, __file__, "--serve", str(n_workers)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        address = process.stdout.readline().strip()
        if not address:
            raise SystemExit(f"the cluster of {n_workers} workers did not start")
        from distributed import Client
        with Client(address, timeout="180s") as client:
            client.wait_for_workers(n_workers, timeout=600)
        yield address, process.pid
    finally:
        process.stdin.close()
        try:
            process.wait(120)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def memory(host_pid: int) -> dict[str, float]:
    """Median RSS and USS (MB) of the workers and of their simulating children, and the host's
    (scheduler and nannies), with the total USS of it all."""
    import psutil
    host = psutil.Process(host_pid)
    workers = host.children()
    children = [c for w in workers for c in w.children() if "resource_tracker" not in " ".join(c.cmdline())]

    def mb(processes: list[Any], kind: str) -> list[float]:
        values = []
        for p in processes:
            try:
                values.append(getattr(p.memory_full_info(), kind) / 2**20)
            except psutil.Error:
                pass
        return values

    total = sum(mb([host, *workers, *children], "uss"))
    return {"worker RSS": statistics.median(mb(workers, "rss")), "worker USS": statistics.median(mb(workers, "uss")),
            "child RSS": statistics.median(mb(children, "rss")) if children else float("nan"),
            "child USS": statistics.median(mb(children, "uss")) if children else float("nan"),
            "host RSS": mb([host], "rss")[0], "total USS": total, "children": len(children), "workers": len(workers)}


def warm_up(runner: Any, study: Any, n_workers: int) -> None:
    """Until every worker has its simulating child: designs in tasks of one, twice the workers."""
    from cosim_opt.execution import cluster as dask_cluster
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    rng = np.random.default_rng(12345)
    for _ in range(5):
        size, runner.batch_size = runner.batch_size, 1
        runner.evaluate(low + rng.random((2 * n_workers, len(low))) * (high - low), lambda i, e: None)
        runner.batch_size = size
        children = runner.client.run(lambda: len(dask_cluster._dask_runners))
        if all(children.values()):
            return
    print(f"  (warm-up: {sum(1 for v in children.values() if not v)} workers still without a child)")


def run_study(address: str, fmu: Path, algorithm: str, evaluations: int, pop_size: int, n_workers: int,
              out: Path, *, memory_of: int | None = None) -> dict[str, Any]:
    """One cosim-opt run on the cluster; its utilisation, head-node CPU, and (memory_of: the
    cluster host's pid) the cluster's memory once warm."""
    from cosim_opt import Settings, load_study, start
    study = load_study(fmu.with_suffix(".toml"))
    if algorithm not in ("nsga2-async", "surrogate"):  # a generational budget is whole generations: rounded up
        evaluations = -(-evaluations // pop_size) * pop_size
    settings = Settings(algorithm=algorithm, pop_size=pop_size, max_evaluations=evaluations, hv_tolerance=0.0,
                        max_generations=100_000, seed=3)
    marks: dict[str, Any] = {}

    def on_start(run_dir: Path, runner: Any) -> None:
        print(f"  {algorithm}: warming up ({time.strftime('%H:%M:%S')}, load {os.getloadavg()[0]:.1f})", flush=True)
        warm_up(runner, study, n_workers)
        print(f"  {algorithm}: running ({time.strftime('%H:%M:%S')}, load {os.getloadavg()[0]:.1f})", flush=True)
        if memory_of is not None:
            marks["memory"] = memory(memory_of)
        marks["start"] = (time.perf_counter(), time.process_time())

    def on_generation(record: Any, settings: Any) -> None:
        marks["end"] = (time.perf_counter(), time.process_time(), record.evaluations)
        marks.setdefault("first", marks["end"])  # the steady state: from the first generation record on

    start(study, fmu, settings, out, dask=address, on_start=on_start, on_generation=on_generation)
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        n, busy = db.execute("SELECT COUNT(*), SUM(seconds) FROM evaluations").fetchone()
    wall, cpu = (marks["end"][i] - marks["start"][i] for i in (0, 1))
    after_first = marks["end"][2] - marks["first"][2]
    steady = (marks["end"][1] - marks["first"][1]) / after_first if after_first else float("nan")
    return {"evaluations": n, "busy": busy, "wall": wall, "cpu": cpu, "utilisation": busy / (n_workers * wall),
            "memory": marks.get("memory"), "steady_cpu": steady}


def runner_alone(address: str, fmu: Path, batch: int, evaluations: int) -> tuple[float, float]:
    """The Dask runner's own CPU (ms) and wall time per evaluation: its evaluate over batches of
    `batch` random designs, nothing stored, no algorithm."""
    from cosim_opt import load_study
    from cosim_opt.execution.cluster import DaskRunner
    study = load_study(fmu.with_suffix(".toml"))
    runner = DaskRunner(study, fmu, address)
    try:
        X = np.random.default_rng(7).random((batch, 2))
        runner.evaluate(X, lambda i, e: None)  # warm
        rounds = max(1, evaluations // batch)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(rounds):
            runner.evaluate(X, lambda i, e: None)
        return ((time.process_time() - c0) / (rounds * batch) * 1e3, (time.perf_counter() - t0) / (rounds * batch) * 1e3)
    finally:
        runner.close()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--serve", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--workers", default="8,32,128", help="cluster sizes, comma-separated")
    parser.add_argument("--algorithms", default="nsga2,surrogate,nsga2-async",
                        help="comma-separated; those this cosim-opt does not know are skipped")
    parser.add_argument("--evaluations", type=int, default=None,
                        help="per utilisation run (default: --evaluations-per-worker times the workers)")
    parser.add_argument("--evaluations-per-worker", type=int, default=40,
                        help="so that the drain at a run's end (its last, slowest designs) weighs the same at every size")
    parser.add_argument("--surrogate-evaluations", type=int, default=400, help="the surrogate's (its fits grow with them)")
    parser.add_argument("--pop-size", type=int, default=120)
    parser.add_argument("--median-ms-per-worker", type=float, default=8.0)
    parser.add_argument("--head-workers", type=int, default=32)
    parser.add_argument("--head-evaluations", type=int, default=24000)
    parser.add_argument("--head-async-evaluations", type=int, default=4800, help="nsga2-async's (0: none)")
    parser.add_argument("--head-pop-sizes", default="120,1200", help="generational nsga2 on the zero-cost FMU")
    parser.add_argument("--skip-utilisation", action="store_true")
    parser.add_argument("--skip-head", action="store_true")
    parser.add_argument("--full-housekeeping", action="store_true",
                        help="Dask workers keep house at Dask's default rates (HOUSEKEEPING)")
    args = parser.parse_args()
    if args.serve:
        serve(args.serve)
        return
    if args.full_housekeeping:
        os.environ["BENCH_CLUSTER_HOUSEKEEPING"] = "full"  # read by the --serve process
    import dask
    dask.config.set(DASK_CONFIG)
    from cosim_opt.optimisers.algorithms import ALGORITHMS
    algorithms = [a for a in args.algorithms.split(",") if a]
    for a in [a for a in algorithms if a not in ALGORITHMS]:
        print(f"(skipping {a}: not in this cosim-opt)")
    algorithms = [a for a in algorithms if a in ALGORITHMS]
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        if not args.skip_utilisation:
            for n in [int(w) for w in args.workers.split(",")]:
                median_s = args.median_ms_per_worker * n / 1e3
                (tmp / f"sleepy{n}").mkdir()
                fmu = build_sleepy_fmu(tmp / f"sleepy{n}" / "sleepy.fmu", median_s)
                with cluster(n) as (address, host):
                    print(f"{n} workers, median {median_s * 1e3:.0f} ms per design:", flush=True)
                    for i, algorithm in enumerate(algorithms):
                        e = args.surrogate_evaluations if algorithm == "surrogate" else (
                            args.evaluations or args.evaluations_per_worker * n)
                        r = run_study(address, fmu, algorithm, e, args.pop_size, n, tmp / f"run-{n}-{algorithm}",
                                      memory_of=host if i == 0 else None)
                        if r["memory"]:
                            m = r["memory"]
                            print(f"  memory: worker RSS {m['worker RSS']:.0f} MB (USS {m['worker USS']:.0f}), "
                                  f"its simulating child RSS {m['child RSS']:.0f} MB (USS {m['child USS']:.0f}), "
                                  f"scheduler + nannies RSS {m['host RSS']:.0f} MB; all {m['workers']} workers and "
                                  f"{m['children']} children: USS {m['total USS'] / 1024:.1f} GB")
                        print(f"  {algorithm:12s} utilisation {r['utilisation']:6.1%}  ({r['evaluations']} evaluations "
                              f"in {r['wall']:.1f} s; head node {r['cpu'] / r['evaluations'] * 1e3:.2f} ms CPU each)",
                              flush=True)
        if not args.skip_head:
            folder = tmp / "zero"
            folder.mkdir()
            fmu = build_sleepy_fmu(folder / "zero.fmu", 0.0)
            with cluster(args.head_workers) as (address, host):
                print(f"head node on the zero-cost FMU, {args.head_workers} workers:", flush=True)
                for pop in [int(p) for p in args.head_pop_sizes.split(",")]:
                    cpu_ms, wall_ms = runner_alone(address, fmu, pop, args.head_evaluations)
                    print(f"  Dask runner alone, batches of {pop}: {cpu_ms:.3f} ms CPU per evaluation "
                          f"({1e3 / wall_ms:.0f} evaluations/s through this machine's cluster)", flush=True)
                    r = run_study(address, fmu, "nsga2", args.head_evaluations, pop, args.head_workers,
                                  tmp / f"head-{pop}")
                    print(f"  cosim-opt run, nsga2 pop {pop}: {r['cpu'] / r['evaluations'] * 1e3:.3f} ms CPU per "
                          f"evaluation ({r['evaluations']} evaluations, {r['evaluations'] / r['wall']:.0f}/s, "
                          f"utilisation {r['utilisation']:.1%}); after the first generation (no start-up: the "
                          f"optimiser built, pymoo imported) {r['steady_cpu'] * 1e3:.3f} ms", flush=True)
                if args.head_async_evaluations and "nsga2-async" in ALGORITHMS:
                    r = run_study(address, fmu, "nsga2-async", args.head_async_evaluations, args.pop_size,
                                  args.head_workers, tmp / "head-async")
                    print(f"  cosim-opt run, nsga2-async pop {args.pop_size}: {r['cpu'] / r['evaluations'] * 1e3:.3f} "
                          f"ms CPU per evaluation ({r['evaluations']} evaluations, {r['evaluations'] / r['wall']:.0f}/s)",
                          flush=True)


if __name__ == "__main__":
    main()

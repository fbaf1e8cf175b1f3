"""A design that hangs on a Dask cluster costs its timeout, not its worker: it is stopped after
the study's timeout_s and stored as a timeout (as on local workers), the designs around it are
kept, the worker goes on, and the run finishes, even when every worker hangs at once."""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from contextlib import closing
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from cosim_opt.problem.study_file import load_study
from processes import local_cluster

pytestmark = pytest.mark.slow

FMUS = Path(__file__).resolve().parent / "fmus"
HANGS = [0.5, 0.05]  # faulty_slave.py: p2 < 0.15 with p1 in [0.15, 0.85] sleeps for an hour
SIMULATES = [[0.5, 0.5], [0.4, 0.6], [0.6, 0.4], [0.3, 0.7]]
RESPAWN_S = 6.0  # new simulating processes: start Python, open the FMU (two at once, on a loaded 2-core machine)


@pytest.fixture
def cluster():
    """Two nanny-supervised worker processes of one thread each."""
    with local_cluster(2) as c:
        yield c


def worker_pids(address: str) -> dict[str, int]:
    from distributed import Client
    with Client(address) as client:
        return client.run(os.getpid)


def within(seconds: float, action: Callable[[], Any]) -> Any:
    """action()'s value, failing the test if it has not returned after `seconds` (a hang)."""
    outcome: dict[str, Any] = {}

    def run():
        try:
            outcome["value"] = action()
        except BaseException as e:  # handed to the test
            outcome["error"] = e

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still running after {seconds:g} s: the hanging design holds its worker"
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


def cosim_opt(*args: str) -> int:
    """The command line's exit code, failing the test if it has not exited after 4 minutes (a hang)."""
    try:
        return subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], stdout=subprocess.DEVNULL,
                              timeout=240).returncode
    except subprocess.TimeoutExpired:
        pytest.fail(f"cosim-opt {' '.join(args)} still running after 240 s: a hanging design holds its worker")


def evaluated(runner, X) -> dict[int, Any]:
    results: dict[int, Any] = {}
    runner.evaluate(np.asarray(X, dtype=float), results.__setitem__)
    return results


def dask_runner(faulty_fmu, address: str, **options):
    from cosim_opt.execution.cluster import DaskRunner
    return DaskRunner(load_study(FMUS / "faulty.toml"), faulty_fmu, address, **options)


def test_a_hanging_design_is_stopped_after_the_timeout_and_the_rest_of_its_batch_goes_on(faulty_fmu, cluster):
    before = worker_pids(cluster.scheduler_address)
    runner = dask_runner(faulty_fmu, cluster.scheduler_address, timeout_s=2.0, batch_size=4)
    try:
        # one batch, so one worker: a design done before the hang and two after it
        X = [SIMULATES[0], HANGS, SIMULATES[1], SIMULATES[2]]
        results = within(60, lambda: evaluated(runner, X))
        assert sorted(results) == [0, 1, 2, 3]
        hung = results[1]
        assert hung.status == "timeout" and hung.error == "no result after 2 s: the worker was killed"
        assert 2.0 <= hung.seconds < 3.0 and np.isnan(hung.f).all()
        assert [results[i].status for i in (0, 2, 3)] == ["ok", "ok", "ok"]
        # its worker simulates again, and the Dask workers are the processes they were
        again = within(60, lambda: evaluated(runner, SIMULATES))
        assert all(e.ok for e in again.values()) and len(again) == len(SIMULATES)
        assert worker_pids(cluster.scheduler_address) == before
    finally:
        runner.close()


def test_when_every_worker_hangs_at_once_each_costs_its_timeout_and_the_run_goes_on(faulty_fmu, cluster):
    timeout_s = 8.0
    runner = dask_runner(faulty_fmu, cluster.scheduler_address, timeout_s=timeout_s, batch_size=2)
    try:
        within(60, lambda: evaluated(runner, SIMULATES))  # each worker has opened the FMU
        # two batches, one per worker: each hangs first, then simulates a design
        X = [HANGS, SIMULATES[0], HANGS, SIMULATES[1]]
        start = time.monotonic()
        results = within(60, lambda: evaluated(runner, X))
        elapsed = time.monotonic() - start
        hung = [results[0], results[2]]
        assert all(e.status == "timeout" for e in hung)
        assert all(timeout_s <= e.seconds < timeout_s + 1.0 for e in hung)
        assert results[1].ok and results[3].ok
        # both hung at once (one after the other would take 2 timeouts), and a hang costs its
        # timeout and the start of a new simulating process, nothing more
        assert elapsed < timeout_s + RESPAWN_S < 2 * timeout_s, elapsed
        # and every worker goes on
        again = within(60, lambda: evaluated(runner, SIMULATES))
        assert len(again) == len(SIMULATES) and all(e.ok for e in again.values())
    finally:
        runner.close()


def test_a_run_on_dask_stores_its_hanging_designs_as_timeouts_and_finishes_as_on_local_workers(
        faulty_fmu, cluster, tmp_path):
    """[execution] timeout_s (1.5 s in faulty.toml) reaches the Dask workers; the run gives what
    local workers give, design for design. (Each run in a process of its own, which the test can
    end if it hangs and which loads the FMU: see PITFALLS, a PythonFMU may abort its process at exit.)"""
    args = ["--fmu", str(faulty_fmu), "--study", str(FMUS / "faulty.toml"), "--pop-size", "8",
            "--generations", "2", "--seed", "5"]
    on_dask = tmp_path / "dask"
    assert cosim_opt("run", *args, "--out", str(on_dask), "--dask", cluster.scheduler_address) == 0
    assert cosim_opt("run", *args, "--out", str(tmp_path / "local"), "--workers", "2") == 0

    def rows(run: Path) -> dict[str, tuple[str, str]]:
        with closing(sqlite3.connect(run / "run.sqlite")) as db, db:
            return {x: (status, error) for x, status, error in db.execute("SELECT x, status, error FROM evaluations")}

    stored = rows(on_dask)
    assert len(stored) == 16  # every design the run proposed
    timeouts = [json.loads(x) for x, (status, _) in stored.items() if status == "timeout"]
    assert timeouts and all(0.15 <= p1 <= 0.85 and p2 < 0.15 for p1, p2 in timeouts)
    assert {error for status, error in stored.values() if status == "timeout"} == \
        {"no result after 1.5 s: the worker was killed"}
    assert stored == rows(tmp_path / "local")
    assert (on_dask / "pareto.csv").read_bytes() == (tmp_path / "local" / "pareto.csv").read_bytes()


def test_a_dask_worker_killed_while_a_design_hangs_leaves_no_process_behind(faulty_fmu, cluster):
    import psutil
    address = cluster.scheduler_address
    runner = dask_runner(faulty_fmu, address, timeout_s=6.0, batch_size=1)
    try:
        within(60, lambda: evaluated(runner, SIMULATES))
        pids = worker_pids(address)
        results: dict[int, Any] = {}
        thread = threading.Thread(target=lambda: runner.evaluate(np.array([HANGS]), results.__setitem__))
        thread.start()
        time.sleep(2.0)  # the design is hanging in the child of one worker
        (busy,) = [worker for worker, tasks in runner.client.processing().items() if tasks]
        children = psutil.Process(pids[busy]).children()
        assert children
        os.kill(pids[busy], signal.SIGKILL)
        gone, alive = psutil.wait_procs(children, timeout=5)
        assert not alive, "the killed worker's child still simulates"
        thread.join(60)
        # the nanny's new worker took the design again, and its timeout ended it
        assert not thread.is_alive() and results[0].status == "timeout"
    finally:
        runner.close()


def test_a_design_that_crashes_on_dask_is_failed_and_costs_no_dask_worker(native_fmu, cluster):
    """The simulation runs in a child of the Dask worker: a crash kills the child, twice, and the
    design is failed as on local workers, while the Dask workers stay up."""
    from cosim_opt.execution.cluster import DaskRunner
    before = worker_pids(cluster.scheduler_address)
    runner = DaskRunner(load_study(FMUS / "native.toml"), native_fmu, cluster.scheduler_address, batch_size=3)
    try:
        results = within(120, lambda: evaluated(runner, [[0.9, 1.0], [0.7, 1.0], [0.95, 1.2]]))  # 0.7 crashes
    finally:
        runner.close()
    assert results[1].status == "failed" and "the worker died twice simulating it" in results[1].error
    assert results[0].ok and results[2].ok
    assert worker_pids(cluster.scheduler_address) == before

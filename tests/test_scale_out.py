"""The answer does not depend on the runner: serial, local processes, a Dask cluster; and
the Dask runner survives the death of any worker, whenever and however it joined."""
from __future__ import annotations

from contextlib import closing

import dataclasses
import os
import signal
import sqlite3
import threading
import time

import numpy as np
import pytest

from cosim_opt.cli import main
from processes import local_cluster

ARGS = ["--pop-size", "24", "--generations", "4", "--seed", "11"]


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as c:
        yield c


@pytest.fixture
def one_worker_cluster():
    """A cluster of one nanny-supervised worker process: the only worker, restarted when killed."""
    with local_cluster(1) as c:
        yield c


@pytest.fixture(scope="module")
def serial_front(halfcar_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *ARGS, "--workers", "0"]) == 0
    return (out / "pareto.csv").read_bytes()


def test_local_processes_give_the_serial_answer(halfcar_fmu, serial_front, tmp_path):
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "p"), *ARGS, "--workers", "2"]) == 0
    assert (tmp_path / "p" / "pareto.csv").read_bytes() == serial_front


def test_a_dask_cluster_gives_the_serial_answer(halfcar_fmu, serial_front, cluster, tmp_path, capsys):
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "d"), *ARGS,
                 "--dask", cluster.scheduler_address]) == 0
    assert (tmp_path / "d" / "pareto.csv").read_bytes() == serial_front
    assert "[dask, 2 live]" in capsys.readouterr().err


def test_a_surrogate_run_on_dask_streams_with_batches_for_the_cluster(halfcar_fmu, cluster, tmp_path):
    """The Dask runner streams (as local workers do): the surrogate proposes while designs are in
    flight, so its designs depend on when results arrive and no serial run gives them."""
    import json
    import sqlite3
    surrogate = ["--algorithm", "surrogate", "--max-evaluations", "44", "--seed", "2"]
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "d"), *surrogate,
                 "--dask", cluster.scheduler_address]) == 0
    with closing(sqlite3.connect(tmp_path / "d" / "run.sqlite")) as db, db:
        settings = json.loads(db.execute("SELECT value FROM meta WHERE key = 'settings'").fetchone()[0])
        pending = [json.loads(p) for (p,) in db.execute("SELECT pending FROM proposals")]
        evaluations = db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    assert settings["batch_size"] == 4  # two designs per cluster worker, at least 4
    assert evaluations == 44
    assert any(len(p) > 0 for p in pending), "no proposal was made while designs were in flight"


def worker_pids(address: str) -> dict[str, int]:
    from distributed import Client
    with Client(address) as client:
        return client.run(os.getpid)


def stored(store) -> int:
    if not store.exists():
        return 0
    try:
        with closing(sqlite3.connect(store)) as db, db:
            return db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def when_stored(store, count: int, action) -> threading.Thread:
    """Run action() in a thread once the store holds `count` evaluations."""
    def watch():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and stored(store) < count:
            time.sleep(0.01)
        action()
    thread = threading.Thread(target=watch)
    thread.start()
    return thread


def test_the_only_dask_worker_killed_mid_run_is_restarted_and_costs_nothing_but_time(
        halfcar_fmu, serial_front, one_worker_cluster, tmp_path):
    address = one_worker_cluster.scheduler_address
    (pid,) = worker_pids(address).values()
    killer = when_stored(tmp_path / "k" / "run.sqlite", 30, lambda: os.kill(pid, signal.SIGKILL))
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "k"), *ARGS, "--dask", address]) == 0
    killer.join()
    assert pid not in worker_pids(address).values()  # the nanny really started a new one
    assert (tmp_path / "k" / "pareto.csv").read_bytes() == serial_front
    with closing(sqlite3.connect(tmp_path / "k" / "run.sqlite")) as db, db:
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations").fetchone() == (96, 96)


def test_a_worker_that_joined_mid_run_takes_over_when_the_first_dies(
        halfcar_fmu, serial_front, one_worker_cluster, tmp_path):
    address = one_worker_cluster.scheduler_address
    (first,) = worker_pids(address).values()
    store = tmp_path / "j" / "run.sqlite"

    def add_a_worker_then_kill_the_first():
        one_worker_cluster.scale(2)
        one_worker_cluster.wait_for_workers(2, timeout=60)
        os.kill(first, signal.SIGKILL)

    helper = when_stored(store, 20, add_a_worker_then_kill_the_first)
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "j"), *ARGS, "--dask", address]) == 0
    helper.join()
    assert first not in worker_pids(address).values()
    assert (tmp_path / "j" / "pareto.csv").read_bytes() == serial_front


def test_two_studies_on_one_live_cluster_each_get_their_own_answer(halfcar_fmu, cluster):
    from cosim_opt.execution.cluster import DaskRunner
    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.problem.study import paper_study
    paper = paper_study()
    low = dataclasses.replace(paper, road=dataclasses.replace(paper.road, amplitude_m=0.02))
    x = np.array([[10000.0, 10000.0, 1000.0, 1000.0, 100000.0, 100000.0]])
    answers = []
    for study in (paper, low, paper):  # the same FMU each time, on workers that stay up
        runner = DaskRunner(study, halfcar_fmu, cluster.scheduler_address)
        got = {}
        try:
            runner.evaluate(x, lambda i, e: got.__setitem__(i, e))
        finally:
            runner.close()
        with Evaluator.open(study, halfcar_fmu) as evaluator:
            np.testing.assert_array_equal(got[0].f, evaluator.objectives(x[0]))
        answers.append(got[0].f)
    assert answers[1][0] < 0.3 * answers[0][0]  # a bump a quarter as high shakes far less


def with_timeouts(monkeypatch, **timeouts) -> None:
    from cosim_opt.execution import cluster as cluster_module
    real = cluster_module.DaskRunner.__init__
    monkeypatch.setattr(cluster_module.DaskRunner, "__init__",
                        lambda self, *a, **k: real(self, *a, **{**k, **timeouts}))


def test_a_cluster_left_without_workers_ends_the_run_with_a_message_and_it_resumes(
        halfcar_fmu, serial_front, one_worker_cluster, tmp_path, monkeypatch, capsys):
    with_timeouts(monkeypatch, no_worker_timeout_s=3.0)
    address = one_worker_cluster.scheduler_address
    killer = when_stored(tmp_path / "n" / "run.sqlite", 30, lambda: one_worker_cluster.scale(0))
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "n"), *ARGS, "--dask", address]) == 1
    killer.join()
    err = capsys.readouterr().err
    assert "has had no worker for 3 s" in err and "Traceback" not in err
    one_worker_cluster.scale(1)
    one_worker_cluster.wait_for_workers(1, timeout=60)
    assert main(["resume", str(tmp_path / "n"), "--dask", address]) == 0
    assert (tmp_path / "n" / "pareto.csv").read_bytes() == serial_front


def test_a_scheduler_without_workers_is_refused_before_anything_is_written(
        halfcar_fmu, tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")
    with_timeouts(monkeypatch, start_timeout_s=2.0)
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=":0") as empty:
        code = main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "e"), *ARGS,
                     "--dask", empty.scheduler_address])
    err = capsys.readouterr().err
    assert code == 1 and "has no worker" in err and "dask worker" in err and "Traceback" not in err
    assert not (tmp_path / "e").exists()


def test_an_unreachable_scheduler_is_one_clear_message(halfcar_fmu, tmp_path, capsys):
    pytest.importorskip("distributed")
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "x"), *ARGS,
                 "--dask", "tcp://127.0.0.1:1"]) == 1
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()

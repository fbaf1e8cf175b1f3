"""The answer does not depend on the runner: serial, local processes, a Dask cluster."""
from __future__ import annotations

import os
import signal
import threading

import pytest

from cosim_opt.cli import main

ARGS = ["--pop-size", "24", "--generations", "4", "--seed", "11"]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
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


def worker_pids(address: str) -> list[int]:
    from distributed import Client
    with Client(address) as client:
        return list(client.run(os.getpid).values())


def test_a_dask_worker_killed_mid_run_costs_nothing_but_time(halfcar_fmu, serial_front, cluster, tmp_path):
    pids = worker_pids(cluster.scheduler_address)
    store = tmp_path / "k" / "run.sqlite"
    killed = []

    def kill_when_busy():
        import sqlite3
        import time
        for _ in range(1500):
            if store.exists():
                try:
                    with sqlite3.connect(store) as db:
                        if db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] >= 30:
                            os.kill(pids[0], signal.SIGKILL)
                            killed.append(pids[0])
                            return
                except sqlite3.OperationalError:
                    pass
            time.sleep(0.02)

    killer = threading.Thread(target=kill_when_busy)
    killer.start()
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "k"), *ARGS,
                 "--dask", cluster.scheduler_address]) == 0
    killer.join()
    assert killed and pids[0] not in worker_pids(cluster.scheduler_address)  # really replaced
    assert (tmp_path / "k" / "pareto.csv").read_bytes() == serial_front


def test_an_unreachable_scheduler_is_one_clear_message(halfcar_fmu, tmp_path, capsys):
    pytest.importorskip("distributed")
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(tmp_path / "x"), *ARGS,
                 "--dask", "tcp://127.0.0.1:1"]) == 1
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err

"""cosim-opt in a process of its own, killed at a chosen moment: for the tests of resuming; and a
local Dask cluster of worker processes."""
from __future__ import annotations

import contextlib
from contextlib import closing

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator


def rows(run_dir: Path, sql: str) -> list:
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        return db.execute(sql).fetchall()


def kill_when(command: list[str], run_dir: Path, count_sql: str, at_least: int, timeout_s: float = 120.0) -> None:
    """Run `cosim-opt *command` and SIGKILL its whole process group once `count_sql` over the run's
    store counts at least `at_least` (or after timeout_s)."""
    process = subprocess.Popen([sys.executable, "-m", "cosim_opt.cli", *command], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if (run_dir / "run.sqlite").exists() and rows(run_dir, count_sql)[0][0] >= at_least:
                    break
            except sqlite3.OperationalError:
                pass  # the store is being created
            time.sleep(0.01)
        os.killpg(process.pid, signal.SIGKILL)
    finally:
        process.wait()


@contextlib.contextmanager
def local_cluster(n_workers: int) -> Iterator[Any]:
    """A Dask LocalCluster of nanny-supervised worker processes, one thread each (skips without distributed)."""
    import pytest
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster:
        yield cluster

"""The run store: every evaluation saved the moment it completes, in SQLite (WAL).

A run directory holds `run.sqlite` with
- meta: the resolved study (TOML), the FMU's sha256 and GUID, the seed, the optimiser
  settings, the state (running / finished) and the process that runs it;
- evaluations: design vector, objectives, constraint value, status (ok, failed, timeout),
  error, wall time, worker, generation — one row per FMU simulation;
- generations: the optimiser's pickled state at the end of each generation, with the
  convergence record (hypervolume, front size, best objectives).
pareto.csv and the figures are derived from it (`cosim-opt report`).
"""
from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
from pathlib import Path

import numpy as np

from .errors import CosimOptError

DATABASE = "run.sqlite"

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    id INTEGER PRIMARY KEY,
    generation INTEGER NOT NULL,
    x_key TEXT NOT NULL,
    x TEXT NOT NULL,
    f TEXT,
    g REAL NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed', 'timeout')),
    error TEXT,
    seconds REAL NOT NULL,
    worker TEXT,
    finished_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS evaluations_by_design ON evaluations (x_key);
CREATE TABLE IF NOT EXISTS generations (
    number INTEGER PRIMARY KEY,
    evaluations INTEGER NOT NULL,
    failed INTEGER NOT NULL,
    seconds REAL NOT NULL,
    n_front INTEGER NOT NULL,
    hypervolume REAL NOT NULL,
    best TEXT NOT NULL,
    algorithm BLOB NOT NULL,
    finished_at REAL NOT NULL
);
"""


def design_key(x: np.ndarray) -> str:
    """The exact identity of a design vector (its float64 bytes)."""
    return np.asarray(x, dtype="<f8").tobytes().hex()


def _floats(values) -> str:
    """JSON of a float vector; NaN and infinities (no JSON numbers) become null."""
    values = np.asarray(values, dtype=float)
    if np.all(np.isfinite(values)):
        return json.dumps(values.tolist())
    return json.dumps([float(v) if np.isfinite(v) else None for v in values])


def _array(text: str | None) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in json.loads(text)], dtype=float) if text else np.array([])


class RunStore:
    """One run's database. Writes commit at once: a killed process loses nothing finished."""

    def __init__(self, run_dir: str | Path, *, create: bool = False):
        self.run_dir = Path(run_dir)
        path = self.run_dir / DATABASE
        if not create and not path.is_file():
            raise CosimOptError(f"{self.run_dir} is not a cosim-opt run directory (no {DATABASE})")
        try:
            self.db = sqlite3.connect(path, isolation_level=None)  # autocommit: each write is durable
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")  # WAL: safe against a killed process
            self.db.executescript(SCHEMA)
        except sqlite3.DatabaseError as e:
            raise CosimOptError(f"{path} is not a readable run database: {e}") from None

    def close(self) -> None:
        self.db.close()

    # -- meta ------------------------------------------------------------------------
    def set_meta(self, **values) -> None:
        try:
            with self.db:
                self.db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)",
                                    [(k, json.dumps(v)) for k, v in values.items()])
        except sqlite3.Error as error:
            raise self._write_error(error) from None

    def meta(self) -> dict:
        return {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM meta")}

    def mark_running(self) -> None:
        self.set_meta(state="running", pid=os.getpid(), host=socket.gethostname(), heartbeat=time.time())

    def state(self) -> str:
        """running, interrupted (its process is gone) or finished."""
        meta = self.meta()
        state = meta.get("state", "interrupted")
        if state == "running" and not _alive(meta.get("pid"), meta.get("host")):
            return "interrupted"
        return state

    # -- evaluations -------------------------------------------------------------------
    def add_evaluation(self, generation: int, e) -> None:
        try:
            self.db.execute(
                "INSERT INTO evaluations (generation, x_key, x, f, g, status, error, seconds, worker, finished_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (generation, design_key(e.x), _floats(e.x), _floats(e.f), 0.0 if e.ok else 1.0, e.status,
                 e.error, e.seconds, e.worker, time.time()))
        except sqlite3.Error as error:
            raise self._write_error(error) from None

    def _write_error(self, error: Exception) -> CosimOptError:
        return CosimOptError(f"cannot write to the run store {self.run_dir / DATABASE}: {error} (is the disk "
                             f"full?); what was stored is kept: free space, then cosim-opt resume {self.run_dir}")

    def known(self, X: np.ndarray) -> dict[int, object]:
        """Row index -> stored Evaluation for the designs of X simulated before."""
        from .runners import Evaluation
        keys = {design_key(x): i for i, x in enumerate(X)}
        found = {}
        for start in range(0, len(keys), 500):
            chunk = list(keys)[start:start + 500]
            rows = self.db.execute(
                f"SELECT x_key, x, f, status, error, seconds, worker FROM evaluations "
                f"WHERE x_key IN ({','.join('?' * len(chunk))}) ORDER BY id", chunk)
            for key, x, f, status, error, seconds, worker in rows:
                found[keys[key]] = Evaluation(_array(x), _array(f), status, error, seconds, worker or "")
        return found

    def evaluation_count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]

    def failures(self) -> list[tuple[str, str, int]]:
        """(status, reason, count) of the failed designs, most frequent first."""
        rows = self.db.execute("SELECT status, error FROM evaluations WHERE status != 'ok'").fetchall()
        counts: dict[tuple[str, str], int] = {}
        for status, error in rows:
            reason = _reason(error or "")
            counts[(status, reason)] = counts.get((status, reason), 0) + 1
        return sorted(((s, r, n) for (s, r), n in counts.items()), key=lambda t: -t[2])

    # -- generations -------------------------------------------------------------------
    def save_generation(self, record, algorithm: bytes) -> None:
        try:
            with self.db:
                self.db.execute("INSERT OR REPLACE INTO generations VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                                (record.number, record.evaluations, record.failed, record.seconds,
                                 record.n_front, record.hypervolume, _floats(record.best), algorithm, time.time()))
                self.db.execute("INSERT OR REPLACE INTO meta VALUES ('heartbeat', ?)", (json.dumps(time.time()),))
        except sqlite3.Error as error:
            raise self._write_error(error) from None

    def last_algorithm(self) -> bytes | None:
        row = self.db.execute("SELECT algorithm FROM generations ORDER BY number DESC LIMIT 1").fetchone()
        return row[0] if row else None

    def history(self) -> list:
        from .optimize import Generation
        rows = self.db.execute("SELECT number, evaluations, failed, seconds, n_front, hypervolume, best "
                               "FROM generations ORDER BY number")
        return [Generation(n, e, f, s, nf, hv, _array(best)) for n, e, f, s, nf, hv, best in rows]


def _reason(error: str) -> str:
    """The gist of an error message, for grouping: its first FMU log line, else its start."""
    for part in error.split(" | "):
        if "[ERROR]" in part or "[FATAL]" in part:
            return part.split("; ")[0].strip()[:160]
    return error.split("; FMU log:")[0].strip()[:160]


def _alive(pid, host) -> bool:
    """Is the process that marked the run as running still there?"""
    if host is not None and host != socket.gethostname():
        return True  # another machine's process: it cannot be checked from here, assume it runs
    if pid is None:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

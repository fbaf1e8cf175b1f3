"""The run store: every evaluation saved the moment it completes, in SQLite (WAL).

A run directory holds `run.sqlite` with
- meta: the resolved study, the FMU's (and road file's) sha256, the FMU's GUID, the seed,
  the optimiser settings and the state (running / finished);
- evaluations: design vector, objectives, constraints (worst values and normalised
  violations), each load case's values, status (ok, failed, timeout), error, wall time,
  worker, generation — one row per design evaluated;
- generations: the convergence record (hypervolume, front size, best objectives) and the
  optimiser's pickled state, kept only for resuming;
- population: each generation's population as rows (design keys; none for the surrogate,
  which keeps no population). pareto.csv and the figures come from the evaluations' plain rows
  (`cosim-opt report`), never from a pickle.

One process owns a run directory at a time: `RunLock` holds an OS file lock on its
`.lock` file, which dies with the process (a SIGKILL leaves no stale lock).
"""
from __future__ import annotations

import fcntl
import json
import os
import socket
import sqlite3
import time
from pathlib import Path

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.problem.records import Evaluation, FmiFailure, Generation

DATABASE = "run.sqlite"
LOCK = ".lock"

SCHEMA_VERSION = 2
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    id INTEGER PRIMARY KEY,
    generation INTEGER NOT NULL,
    x_key TEXT NOT NULL,
    x TEXT NOT NULL,
    f TEXT,
    g TEXT,
    c TEXT,
    cases TEXT,
    fmi_function TEXT,
    fmi_status TEXT,
    fmi_time REAL,
    fmi_log TEXT,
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
    finished_at REAL NOT NULL,
    model_error REAL
);
CREATE TABLE IF NOT EXISTS population (
    generation INTEGER NOT NULL,
    position INTEGER NOT NULL,
    x_key TEXT NOT NULL,
    PRIMARY KEY (generation, position)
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
        self.path = path = self.run_dir / DATABASE
        if not create and not path.is_file():
            raise CosimOptError(f"{self.run_dir} is not a cosim-opt run directory (no {DATABASE})")
        try:
            self.db = sqlite3.connect(path, isolation_level=None)  # autocommit: each write is durable
        except sqlite3.Error as e:
            raise CosimOptError(f"cannot open the run store {path}: {e}") from None
        try:
            if create:
                self.db.execute("PRAGMA journal_mode=WAL")  # kept in the file from then on
                self.db.executescript(SCHEMA)
                self.db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            else:  # a store that is read must never be written into, even a damaged one
                tables = {name for (name,) in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
                if not {"meta", "evaluations", "generations"} <= tables:
                    raise sqlite3.DatabaseError("it holds no run (empty, or not written by cosim-opt)")
                row = self.db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
                if row is None or int(row[0]) != SCHEMA_VERSION:
                    self.db.close()
                    raise CosimOptError(f"{path} was written by another version of cosim-opt (store schema "
                                        f"{row[0] if row else 1}, this version reads {SCHEMA_VERSION}): "
                                        "report or resume it with that version")
            self.db.execute("PRAGMA synchronous=NORMAL")  # WAL: safe against a killed process
        except sqlite3.DatabaseError as e:
            self.db.close()
            raise CosimOptError(f"{path} is not a readable run store: {e}; "
                                "it cannot be resumed or reported (start a new run)") from None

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

    def _read(self, sql: str, args=()) -> list:
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.DatabaseError as e:
            raise CosimOptError(f"{self.path} is damaged: {e}; it cannot be resumed or reported") from None

    def meta(self) -> dict:
        try:
            return {k: json.loads(v) for k, v in self._read("SELECT key, value FROM meta")}
        except ValueError as e:
            raise CosimOptError(f"{self.path} is damaged: {e}") from None

    def hv_scale(self) -> np.ndarray | None:
        """The run's fixed hypervolume normalisation (the first front's worst values), once set."""
        scale = self.meta().get("hv_scale")
        return None if scale is None else np.array(scale, dtype=float)

    def set_hv_scale(self, scale: np.ndarray) -> None:
        self.set_meta(hv_scale=np.asarray(scale, dtype=float).tolist())

    def mark_running(self) -> None:
        self.set_meta(state="running", heartbeat=time.time())

    def state(self) -> str:
        """running (its directory is locked), interrupted (no process owns it) or finished."""
        state = self.meta().get("state", "interrupted")
        if state == "running" and lock_holder(self.run_dir) is None:
            return "interrupted"
        return state

    # -- evaluations -------------------------------------------------------------------
    def add_evaluation(self, generation: int, e: Evaluation) -> None:
        try:
            self.db.execute(
                "INSERT INTO evaluations (generation, x_key, x, f, g, c, cases, fmi_function, fmi_status, fmi_time, "
                "fmi_log, status, error, seconds, worker, finished_at) VALUES "
                "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (generation, design_key(e.x), _floats(e.x), _floats(e.f), _floats(e.g), _floats(e.c),
                 json.dumps(e.cases) if e.cases else None, *_fmi_columns(e.fmi), e.status, e.error,
                 e.seconds, e.worker, time.time()))
        except sqlite3.Error as error:
            raise self._write_error(error) from None

    def _write_error(self, error: Exception) -> CosimOptError:
        return CosimOptError(f"cannot write to the run store {self.run_dir / DATABASE}: {error} (is the disk "
                             f"full?); what was stored is kept: free space, then cosim-opt resume {self.run_dir}")

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        """Row index -> stored Evaluation for the designs of X simulated before."""
        keys: dict[str, list[int]] = {}
        for i, x in enumerate(X):
            keys.setdefault(design_key(x), []).append(i)
        found = {}
        for start in range(0, len(keys), 500):
            chunk = list(keys)[start:start + 500]
            rows = self._read(f"SELECT x_key, {_EVALUATION} FROM evaluations "
                              f"WHERE x_key IN ({','.join('?' * len(chunk))}) ORDER BY id", chunk)
            for key, *row in rows:
                for i in keys[key]:
                    found[i] = _evaluation(*row)
        return found

    def evaluations(self, before_generation: int | None = None) -> list[Evaluation]:
        """Every stored evaluation (of the generations before `before_generation`), in the order stored."""
        where = "" if before_generation is None else f" WHERE generation < {int(before_generation)}"
        return [_evaluation(*row) for row in self._read(f"SELECT {_EVALUATION} FROM evaluations{where} ORDER BY id")]

    def evaluation_count(self) -> int:
        return self._read("SELECT COUNT(*) FROM evaluations")[0][0]

    def failures(self) -> list[tuple[str, str, int]]:
        """(status, reason, count) of the failed designs, most frequent first."""
        rows = self._read("SELECT status, error, fmi_log FROM evaluations WHERE status != 'ok'")
        counts: dict[tuple[str, str], int] = {}
        for status, error, log in rows:
            reason = _reason(error or "", json.loads(log) if log else [])
            counts[(status, reason)] = counts.get((status, reason), 0) + 1
        return sorted(((s, r, n) for (s, r), n in counts.items()), key=lambda t: -t[2])

    # -- generations -------------------------------------------------------------------
    def save_generation(self, record: Generation, population: np.ndarray, algorithm: bytes) -> None:
        """The generation's record, its population (design vectors, as rows) and the optimiser, at once."""
        try:
            with self.db:
                if not self._has_model_error():  # a store of an earlier version, resumed
                    self.db.execute("ALTER TABLE generations ADD COLUMN model_error REAL")
                    self._model_error_column = True
                self.db.execute("INSERT OR REPLACE INTO generations (number, evaluations, failed, seconds, n_front, "
                                "hypervolume, best, algorithm, finished_at, model_error) "
                                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                                (record.number, record.evaluations, record.failed, record.seconds,
                                 record.n_front, record.hypervolume, _floats(record.best), algorithm, time.time(),
                                 record.model_error))
                self.db.execute("DELETE FROM population WHERE generation = ?", (record.number,))
                self.db.executemany("INSERT INTO population VALUES (?, ?, ?)",
                                    [(record.number, i, design_key(x)) for i, x in enumerate(population)])
                self.db.execute("INSERT OR REPLACE INTO meta VALUES ('heartbeat', ?)", (json.dumps(time.time()),))
        except sqlite3.Error as error:
            raise self._write_error(error) from None

    def last_algorithm(self) -> bytes | None:
        rows = self._read("SELECT algorithm FROM generations ORDER BY number DESC LIMIT 1")
        return rows[0][0] if rows else None

    def _has_model_error(self) -> bool:
        if getattr(self, "_model_error_column", None) is None:
            self._model_error_column = any(row[1] == "model_error"
                                           for row in self._read("PRAGMA table_info(generations)"))
        return self._model_error_column

    def history(self) -> list[Generation]:
        error = "model_error" if self._has_model_error() else "NULL"
        rows = self._read(f"SELECT number, evaluations, failed, seconds, n_front, hypervolume, best, {error} "
                          "FROM generations ORDER BY number")
        return [Generation(n, e, f, s, nf, hv, _array(best), me) for n, e, f, s, nf, hv, best, me in rows]


_EVALUATION = ("x, f, g, c, cases, status, error, seconds, worker, fmi_function, fmi_status, fmi_time, fmi_log")


def _evaluation(x, f, g, c, cases, status, error, seconds, worker, *fmi) -> Evaluation:
    return Evaluation(_array(x), _array(f), status, error, seconds, worker or "", _array(g), _array(c),
                      json.loads(cases) if cases else {}, _fmi_of(*fmi))


def _reason(error: str, log: list[str]) -> str:
    """The gist of a failure, for grouping: the FMU's first error message, else the error's start."""
    for line in log:
        if line.startswith(("[ERROR]", "[FATAL]")):
            return line.split("; ")[0].strip()[:160]
    return error.split("; FMU log: ")[0].strip()[:160]


def _fmi_columns(fmi: FmiFailure | None) -> tuple:
    if fmi is None:
        return None, None, None, None
    return fmi.function, fmi.status, fmi.time_s, json.dumps(list(fmi.log))


def _fmi_of(function, status, time_s, log) -> FmiFailure | None:
    if function is None and status is None and log is None:
        return None
    return FmiFailure(function, status, time_s, tuple(json.loads(log)) if log else ())


class RunLock:
    """An exclusive OS lock on a run directory, held until release() or the process ends."""

    def __init__(self, run_dir: str | Path, command: str):
        self.path = Path(run_dir) / LOCK
        try:
            self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise CosimOptError(f"cannot lock {run_dir}: {e.strerror}") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            holder = lock_holder(run_dir) or "another process"
            raise CosimOptError(f"{run_dir} is in use by {holder}: wait until it ends, or stop it") from None
        holder = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                             "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, holder.encode(), 0)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_holder(run_dir: str | Path) -> str | None:
    """Who holds the run directory's lock ('cosim-opt resume, pid 12 on host'), None if nobody."""
    path = Path(run_dir) / LOCK
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            return None
        except BlockingIOError:
            pass
        try:
            info = json.loads(os.read(fd, 4096) or b"{}")
        except ValueError:
            info = {}
        return f"cosim-opt {info.get('command', '?')}, pid {info.get('pid', '?')} on {info.get('host', '?')}"
    finally:
        os.close(fd)

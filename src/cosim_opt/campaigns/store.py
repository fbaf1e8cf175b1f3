"""The run store, in SQLite (WAL): every evaluation saved as it arrives, those that arrive together
in one transaction (execution.protocol.Arrivals); the RunMeta (campaigns.meta), each generation's
record, population and optimiser state (optimisers.loop), the report's time responses, the surrogate's
proposals (campaigns.proposals), a robust study's samples (campaigns.samples); tables: campaigns.schema.
A store opened to read (report, runs, export) is never written: an old version is read
through a migrated copy in memory; it is migrated in place when a run is resumed.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import sqlite3
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cosim_opt.campaigns.cells import design_key, floats_of, floats_text
from cosim_opt.campaigns.meta import RunMeta, decode_rows, encode
from cosim_opt.campaigns.proposals import Proposals, Statements
from cosim_opt.campaigns.responses import Responses
from cosim_opt.campaigns.samples import SampleRecords
from cosim_opt.campaigns.schema import SCHEMA_VERSION, create_tables, migrate
from cosim_opt.errors import CosimOptError
from cosim_opt.optimisers.protocol import Proposal
from cosim_opt.problem.records import Evaluation, FmiFailure, Generation

DATABASE = "run.sqlite"


class Damaged(CosimOptError):
    """A cell of the store is not what cosim-opt wrote."""


def _why_not_written() -> str:
    """SQLite says "disk I/O error" for a full disk and for a file-size limit alike: name both."""
    import resource
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY:
        return f"is the disk full, or the file-size limit of {soft:,} bytes reached (ulimit -f)?"
    return "is the disk full?"


class RunStore:
    """One run's database. Each write commits at once: a killed process loses nothing written.
    RunStore(run_dir) reads (never writing, a read-only directory too); write=True opens it for
    resuming (migrating an older schema); create=True makes a new one."""

    def __init__(self, run_dir: str | Path, *, create: bool = False, write: bool = False) -> None:
        self.run_dir = Path(run_dir)
        self.path = path = self.run_dir / DATABASE
        if not create and not path.is_file():
            raise CosimOptError(f"{self.run_dir} is not a cosim-opt run directory (no {DATABASE})")
        self.writable = create or write
        self.proposal_records = Proposals(self._read, self._write, path)
        self.response_records = Responses(self._read, self._write)
        self.samples = SampleRecords(self._read, self._write, path)
        try:
            self.db = self._connect()
        except sqlite3.Error as e:
            raise CosimOptError(f"cannot open the run store {path}: {e}") from None
        try:
            if create:
                self.db.execute("PRAGMA journal_mode=WAL")  # kept in the file from then on
                create_tables(self.db)
            else:
                version = self._version()
                if version < SCHEMA_VERSION:
                    if write:
                        migrate(self.db, version)
                        self.db.execute("VACUUM")  # give back the dropped pickles' space
                    else:  # read through a migrated copy: the file is not touched
                        copy = sqlite3.connect(":memory:", isolation_level=None)
                        self.db.backup(copy)
                        self.db.close()
                        self.db = copy
                        migrate(self.db, version)
            if self.writable:
                # WAL: a commit is safe against a killed process unsynced; only checkpoints sync. One
                # every 10,000 pages of journal (40 MB at most, removed on closing) rather than
                # SQLite's 1,000 makes a fast FMU's commit of each evaluation a third cheaper
                self.db.execute("PRAGMA synchronous=NORMAL")
                self.db.execute("PRAGMA wal_autocheckpoint=10000")
        except sqlite3.DatabaseError as e:
            self.db.close()
            raise CosimOptError(f"{path} is not a readable run store: {e}; "
                                "it cannot be resumed or reported (start a new run)") from None
        except CosimOptError:
            self.db.close()
            raise

    def _connect(self) -> sqlite3.Connection:
        if self.writable:
            return sqlite3.connect(self.path, isolation_level=None)  # autocommit: each write is durable
        uri = self.path.absolute().as_uri()
        if os.access(self.run_dir, os.W_OK):
            # query_only refuses every write; a read-write connection (unlike mode=ro) lets SQLite
            # remove the -wal and -shm files it makes when the last reader closes
            db = sqlite3.connect(self.path, isolation_level=None)
            db.execute("PRAGMA query_only = ON")
            return db
        if Path(f"{self.path}-wal").exists():
            # mode=ro: a live writer's journal is read too (SQLite needs its -shm beside it)
            return sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None)
        # a read-only directory without a journal: nothing can change the file while it is read
        return sqlite3.connect(f"{uri}?immutable=1", uri=True, isolation_level=None)

    def _version(self) -> int:
        tables = {name for (name,) in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"meta", "evaluations", "generations"} <= tables:
            raise sqlite3.DatabaseError("it holds no run (empty, or not written by cosim-opt)")
        row = self.db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone()
        try:
            version = int(row[0]) if row else 1
        except ValueError:
            raise Damaged(f"{self.path} is damaged: its schema version {row[0]!r} is no number") from None
        if version > SCHEMA_VERSION:
            raise CosimOptError(f"{self.path} was written by a newer cosim-opt (store schema {version}, "
                                f"this version reads up to {SCHEMA_VERSION}): report or resume it with "
                                "that version")
        return version

    def close(self) -> None:
        self.db.close()

    def _read(self, sql: str, args: Sequence[Any] = ()) -> list[Any]:
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.DatabaseError as e:
            raise Damaged(f"{self.path} is damaged: {e}; it cannot be resumed or reported") from None

    def _write(self, statements: Statements) -> None:
        """The statements in one transaction; a failure (a full disk) one message that keeps
        what was stored."""
        if not self.writable:  # a programming error, said plainly
            raise CosimOptError(f"{self.path} was opened to read only")
        try:
            with self.db:  # commits, or rolls back on an error
                rows = statements()
                if len(rows) > 1:  # autocommit would make each its own transaction
                    self.db.execute("BEGIN")
                for sql, group in itertools.groupby(rows, key=lambda row: row[0]):  # a generation's rows at once
                    self.db.executemany(sql, [args for _, args in group])
        except sqlite3.Error as error:
            raise CosimOptError(f"cannot write to the run store {self.path}: {error} "
                                f"({_why_not_written()}); what was stored is kept: free space, then "
                                f"cosim-opt resume {self.run_dir}") from None

    # -- meta ------------------------------------------------------------------------
    def set_meta(self, **values: Any) -> None:
        """Set fields of the run's RunMeta (keyword names are its fields)."""
        rows = encode(values)
        self._write(lambda: [("INSERT OR REPLACE INTO meta VALUES (?, ?)", row) for row in rows])

    def meta(self) -> RunMeta:
        return decode_rows(self._read("SELECT key, value FROM meta"), f"{self.path}")

    def hv_scale(self) -> np.ndarray | None:
        """The run's fixed hypervolume normalisation (the first front's worst values), once set."""
        scale = self.meta().hv_scale
        return None if scale is None else np.array(scale, dtype=float)

    def set_hv_scale(self, scale: np.ndarray) -> None:
        self.set_meta(hv_scale=np.asarray(scale, dtype=float).tolist())

    def stable_ties_from(self) -> int | None:
        return self.meta().stable_ties_from

    def set_stable_ties_from(self, generation: int) -> None:
        self.set_meta(stable_ties_from=generation)

    def mark_running(self) -> None:
        self.set_meta(state="running", heartbeat=time.time())

    # -- evaluations -------------------------------------------------------------------
    def add_evaluation(self, generation: int, e: Evaluation) -> None:
        self.add_evaluations(generation, [e])

    def add_evaluations(self, generation: int, evaluations: Sequence[Evaluation]) -> None:
        """The evaluations, in their order, in one transaction (a commit costs more than a row)."""
        def rows() -> list[tuple[str, Sequence[Any]]]:
            now = time.time()  # stored together: finished by then
            return [(_INSERT_EVALUATION, (
                generation, design_key(e.x), floats_text(e.x), floats_text(e.f), floats_text(e.g), floats_text(e.c),
                json.dumps(e.cases) if e.cases else None, *_fmi_columns(e.fmi), e.status, e.error,
                e.seconds, e.worker, now, floats_text(e.f_se), floats_text(e.c_se))) for e in evaluations]
        self._write(rows)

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
                    found[i] = self._evaluation(row)
        return found

    def evaluations(self, before_generation: int | None = None) -> list[Evaluation]:
        """Every stored evaluation (of the generations before `before_generation`), in the order stored."""
        where = "" if before_generation is None else f" WHERE generation < {int(before_generation)}"
        rows = self._read(f"SELECT {_EVALUATION} FROM evaluations{where} ORDER BY id")
        return [self._evaluation(row) for row in rows]

    def _evaluation(self, row: Sequence[Any]) -> Evaluation:
        row_id, x, f, g, c, cases, status, error, seconds, worker, f_se, c_se, *fmi = row
        try:
            values = {name: floats_of(text) for name, text in (("x", x), ("f", f), ("g", g), ("c", c))}
            if status == "ok" and (len(values["f"]) == 0 or np.isnan(values["f"]).any()):
                raise ValueError("a design that simulated has no objective values")
            return Evaluation(values["x"], values["f"], status, error, seconds, worker or "", values["g"],
                              values["c"], json.loads(cases) if cases else {}, _fmi_of(*fmi), f_se=floats_of(f_se),
                              c_se=floats_of(c_se))
        except (TypeError, ValueError) as e:
            delete = f'sqlite3 {self.path} "DELETE FROM evaluations WHERE id = {row_id}"'
            raise Damaged(f"{self.path} is damaged: evaluation {row_id} ({e}); the other evaluations are "
                          f"intact: delete that row ({delete}) and cosim-opt resume {self.run_dir} "
                          "simulates it again (a finished run, which simulates nothing more, is reported "
                          "without it)") from None

    def evaluation_count(self) -> int:
        return int(self._read("SELECT COUNT(*) FROM evaluations")[0][0])

    def evaluations_mark(self) -> str:
        """A digest of every evaluation's id, status, x, f and g: what a run's result depends on."""
        rows = self._read("SELECT id, status, x, f, g FROM evaluations ORDER BY id")
        return hashlib.sha256(repr(rows).encode()).hexdigest()

    def failures(self) -> list[tuple[str, str, int]]:
        """(status, reason, count) of the failed designs, most frequent first."""
        rows = self._read("SELECT status, error, fmi_log FROM evaluations WHERE status != 'ok'")
        counts: dict[tuple[str, str], int] = {}
        for status, error, log in rows:
            reason = _reason(str(error or ""), _log_lines(log))
            counts[(status, reason)] = counts.get((status, reason), 0) + 1
        return sorted(((s, r, n) for (s, r), n in counts.items()), key=lambda t: -t[2])

    # -- generations -------------------------------------------------------------------
    def save_generation(self, record: Generation, population: np.ndarray, algorithm: bytes | None) -> None:
        """The generation's record, its population (design vectors, as rows) and, unless None,
        the optimiser's state after it, in one transaction; the optimiser's earlier states are
        dropped (a resume needs the last one only)."""
        state = [("DELETE FROM optimiser", ()),
                 ("INSERT INTO optimiser VALUES (?, ?)", (record.number, algorithm))]
        heartbeat = encode({"heartbeat": time.time()})
        self._write(lambda: [
            ("INSERT OR REPLACE INTO generations (number, evaluations, failed, seconds, n_front, "
             "hypervolume, best, finished_at, model_error) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
             (record.number, record.evaluations, record.failed, record.seconds, record.n_front,
              record.hypervolume, floats_text(record.best), time.time(), record.model_error)),
            ("DELETE FROM population WHERE generation = ?", (record.number,)),
            *[("INSERT INTO population VALUES (?, ?, ?)", (record.number, i, design_key(x)))
              for i, x in enumerate(population)],
            *(state if algorithm is not None else []),
            *[("INSERT OR REPLACE INTO meta VALUES (?, ?)", row) for row in heartbeat]])

    def population_of(self, generation: int) -> np.ndarray:
        """The members kept after that generation (rows, in order; a run that keeps none: no rows)."""
        keys = [key for (key,) in self._read("SELECT x_key FROM population WHERE generation = ? ORDER BY position",
                                             (generation,))]
        return np.array([np.frombuffer(bytes.fromhex(key), dtype="<f8") for key in keys]).reshape(len(keys), -1)

    def last_algorithm(self) -> tuple[int, bytes] | None:
        """(generation, the optimiser's state after it) of the last state saved."""
        rows = self._read("SELECT generation, state FROM optimiser ORDER BY generation DESC LIMIT 1")
        return (int(rows[0][0]), rows[0][1]) if rows else None

    def history(self) -> list[Generation]:
        rows = self._read("SELECT number, evaluations, failed, seconds, n_front, hypervolume, best, "
                          "model_error FROM generations ORDER BY number")
        try:
            return [Generation(n, e, f, s, nf, hv, floats_of(best), me) for n, e, f, s, nf, hv, best, me in rows]
        except (TypeError, ValueError) as e:
            raise Damaged(f"{self.path} is damaged: a generation record ({e}); its evaluations are "
                          f'intact: delete the generations (sqlite3 {self.path} "DELETE FROM generations") '
                          f"and cosim-opt resume {self.run_dir} re-runs the optimiser over them without "
                          "simulating") from None

    def generation_count(self) -> int:
        return int(self._read("SELECT COUNT(*) FROM generations")[0][0])

    # -- time responses (campaigns.responses) ---------------------------------------------
    def add_responses(self, x: np.ndarray, responses: dict[str, np.ndarray],
                      outputs: dict[str, list[str]]) -> None:
        self.response_records.add(design_key(x), responses, outputs)

    def responses(self, X: np.ndarray, outputs: dict[str, list[str]]) -> dict[int, dict[str, np.ndarray]]:
        return self.response_records.of([design_key(x) for x in X], outputs)

    def keep_responses(self, X: np.ndarray) -> None:
        self.response_records.keep([design_key(x) for x in X])

    # -- the asynchronous surrogate's proposals ---------------------------------------------
    def add_proposal(self, proposal: Proposal, state: bytes | None) -> None:
        self.proposal_records.add(proposal, state)

    def proposals(self) -> list[Proposal]:
        return self.proposal_records.all()

    def last_proposal_state(self) -> tuple[int, bytes] | None:
        return self.proposal_records.last_state()


_EVALUATION = ("id, x, f, g, c, cases, status, error, seconds, worker, f_se, c_se, "
               "fmi_function, fmi_status, fmi_time, fmi_log")
_INSERT_EVALUATION = ("INSERT INTO evaluations (generation, x_key, x, f, g, c, cases, fmi_function, fmi_status, "
                      "fmi_time, fmi_log, status, error, seconds, worker, finished_at, f_se, c_se) "
                      f"VALUES ({', '.join('?' * 18)})")


def _reason(error: str, log: list[str]) -> str:
    """The gist of a failure, for grouping: the FMU's first error message, else the error's start."""
    for line in log:
        if line.startswith(("[ERROR]", "[FATAL]")):
            return line.split("; ")[0].strip()[:160]
    return error.split("; FMU log: ")[0].strip()[:160]


def _log_lines(text: str | None) -> list[str]:
    """A failure's FMU log; a damaged one counts as none (it only groups the reasons)."""
    try:
        lines = json.loads(text) if text else []
    except ValueError:
        return []
    return [str(line) for line in lines] if isinstance(lines, list) else []


def failure_lines(failures: list[tuple[str, str, int]], most: int = 8) -> str:
    """The failure summary: 'count x status: reason' lines, the most frequent first."""
    return "\n".join(f"  {n:>5} x {status}: {reason}" for status, reason, n in failures[:most])


def _fmi_columns(fmi: FmiFailure | None) -> tuple[str | None, str | None, float | None, str | None]:
    if fmi is None:
        return None, None, None, None
    return fmi.function, fmi.status, fmi.time_s, json.dumps(list(fmi.log))


def _fmi_of(function: str | None, status: str | None, time_s: float | None,
            log: str | None) -> FmiFailure | None:
    if function is None and status is None and log is None:
        return None
    return FmiFailure(function, status, time_s, tuple(json.loads(log)) if log else ())

"""The run store's schema: every table of `run.sqlite` defined once, the schema's version, and
the migrations that lead a store of an older version to it (campaigns.store reads and writes).

Tables:
- meta: one row per field of campaigns.meta.RunMeta (the resolved study, the FMU's and road
  file's sha256, the seed, the settings or plan, the state), and `schema`, the version;
- evaluations: design vector, objectives, constraints (worst values and normalised
  violations), each load case's values, the failed FMI call (function, status, simulated
  time, the FMU's log), status (ok, failed, timeout), error, wall time, worker, generation:
  one row per design evaluated;
- generations: the convergence record (hypervolume, front size, best objectives);
- population: each generation's population as rows (design keys; none for the surrogate);
- optimiser: the optimiser's pickled state after the last generation it was saved at, only
  for resuming (pareto.csv and the figures come from the evaluations' rows, never a pickle);
- responses: the report's time responses of the last front's designs and of the reference
  design, per load case: `outputs` the JSON list of the FMU variables, `samples` the zlib of
  their float64 samples ('<f8'), one row of the time grid per output, in that order;
- proposals: what each proposal of the asynchronous surrogate saw (campaigns.proposals);
- samples: a robust study's simulations, one per (design, sample) (campaigns.samples); a robust
  design's row in evaluations holds its statistics, with their standard errors (f_se, c_se).

Versions (SCHEMA_VERSION is the newest; MIGRATIONS[n] leads a store of version n to n + 1):
1. meta, evaluations (one constraint value g), generations with every generation's pickle;
2. + evaluations c, cases, fmi_*; + population; generations' model_error (added by an ALTER
   when a store was resumed, so a version-2 store may lack it, and an early one fmi_* too);
3. the pickle of the last generation only, in `optimiser` (older ones dropped): a run of
   200 generations of 120 carried 21.7 MB of them;
4. + responses;
5. + proposals;
6. + samples; + evaluations f_se, c_se (empty, or NULL in older rows: a study that is not robust).

A step creates a table, or rebuilds one whose columns changed, from its definition below: a
migrated store has a new store's tables and columns (tests/test_schema.py compares them). So
a table is created as it is defined today, and a step that changes it must find it changed
already (_conform does); a column added later needs a DEFAULT or NULLs for the old rows.
"""
from __future__ import annotations

import sqlite3
from typing import Callable

SCHEMA_VERSION = 6

TABLES = {
    "meta": "key TEXT PRIMARY KEY, value TEXT NOT NULL",
    "evaluations": """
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
        finished_at REAL NOT NULL,
        f_se TEXT,
        c_se TEXT""",
    "generations": """
        number INTEGER PRIMARY KEY,
        evaluations INTEGER NOT NULL,
        failed INTEGER NOT NULL,
        seconds REAL NOT NULL,
        n_front INTEGER NOT NULL,
        hypervolume REAL NOT NULL,
        best TEXT NOT NULL,
        finished_at REAL NOT NULL,
        model_error REAL""",
    "population": """
        generation INTEGER NOT NULL,
        position INTEGER NOT NULL,
        x_key TEXT NOT NULL,
        PRIMARY KEY (generation, position)""",
    "optimiser": "generation INTEGER PRIMARY KEY, state BLOB NOT NULL",
    "responses": """
        x_key TEXT NOT NULL,
        load_case TEXT NOT NULL,
        outputs TEXT NOT NULL,
        samples BLOB NOT NULL,
        PRIMARY KEY (x_key, load_case)""",
    "proposals": """
        number INTEGER PRIMARY KEY,
        told INTEGER NOT NULL,
        pending TEXT NOT NULL,
        designs TEXT NOT NULL,
        state BLOB""",
    "samples": """
        x_key TEXT NOT NULL,
        sample INTEGER NOT NULL,
        status TEXT NOT NULL CHECK (status IN ('ok', 'failed', 'timeout')),
        error TEXT,
        seconds REAL NOT NULL,
        worker TEXT,
        f TEXT,
        g TEXT,
        c TEXT,
        cases TEXT,
        finished_at REAL NOT NULL,
        PRIMARY KEY (x_key, sample)""",
}
# index -> (table, columns): a design is looked up by its exact bytes (campaigns.store.design_key)
INDEXES = {"evaluations_by_design": ("evaluations", "x_key")}


def create_tables(db: sqlite3.Connection) -> None:
    """A new store's tables and indexes, at SCHEMA_VERSION."""
    for table in TABLES:
        _create(db, table)
        _index(db, table)
    db.execute("INSERT OR IGNORE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))


def _create(db: sqlite3.Connection, table: str, name: str | None = None) -> None:
    """The table as defined (under another name if one is given)."""
    db.execute(f"CREATE TABLE IF NOT EXISTS {name or table} ({TABLES[table]})")


def _index(db: sqlite3.Connection, table: str) -> None:
    for index, (on, columns) in INDEXES.items():
        if on == table:
            db.execute(f"CREATE INDEX IF NOT EXISTS {index} ON {table} ({columns})")


def _columns(db: sqlite3.Connection, table: str) -> list[tuple[object, ...]]:
    """(position, name, type, not null, default, key) of each column."""
    return db.execute(f"PRAGMA table_info({table})").fetchall()


def _conform(db: sqlite3.Connection, table: str, **instead: str) -> None:
    """The table as defined, unless its columns are already: its rows copied over in the columns
    it had (an SQL expression of the old row in place of a column named in `instead`). SQLite
    changes a column's type or place, or drops one, only by copying."""
    _create(db, table, f"{table}_new")
    if _columns(db, table) == _columns(db, f"{table}_new"):
        db.execute(f"DROP TABLE {table}_new")
        return
    old = {str(column[1]) for column in _columns(db, table)}
    kept = [str(column[1]) for column in _columns(db, f"{table}_new") if column[1] in old]
    db.execute(f"INSERT INTO {table}_new ({', '.join(kept)}) "
               f"SELECT {', '.join(instead.get(column, column) for column in kept)} FROM {table}")
    db.execute(f"DROP TABLE {table}")  # and its indexes, made again:
    db.execute(f"ALTER TABLE {table}_new RENAME TO {table}")
    _index(db, table)


def _to_2(db: sqlite3.Connection) -> None:
    # version 1 kept one constraint value per design (g REAL NOT NULL); later versions a list
    _conform(db, "evaluations", g="CASE WHEN typeof(g) IN ('real', 'integer') THEN json_array(g) ELSE g END")
    _create(db, "population")


def _to_3(db: sqlite3.Connection) -> None:
    _conform(db, "evaluations")  # the first version-2 stores lack the fmi_* columns
    _create(db, "optimiser")
    db.execute("INSERT INTO optimiser SELECT number, algorithm FROM generations ORDER BY number DESC LIMIT 1")
    _conform(db, "generations")  # without the pickles; with model_error, NULL where it lacked one


def _to_4(db: sqlite3.Connection) -> None:
    _create(db, "responses")


def _to_5(db: sqlite3.Connection) -> None:
    _create(db, "proposals")


def _to_6(db: sqlite3.Connection) -> None:
    _conform(db, "evaluations")  # + f_se, c_se
    _create(db, "samples")


MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None]] = {1: _to_2, 2: _to_3, 3: _to_4, 4: _to_5, 5: _to_6}


def migrate(db: sqlite3.Connection, version: int) -> None:
    """Lead a store of `version` to SCHEMA_VERSION, in one transaction."""
    db.execute("BEGIN")
    try:
        for step in range(version, SCHEMA_VERSION):
            MIGRATIONS[step](db)
        db.execute("INSERT OR REPLACE INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
        db.execute("COMMIT")
    except BaseException:
        db.execute("ROLLBACK")
        raise

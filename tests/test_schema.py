"""The store's schema: a store migrated from any older version has exactly the tables, columns
and indexes of a new store (so a table defined in two places cannot drift apart), whether it is
migrated in place (resume) or read through a migrated copy (report), and its rows come along.

The older versions are written out here as the code of their time created them (the commits
named), not rebuilt from today's definitions: that is what makes the comparison a check."""
from __future__ import annotations

from contextlib import closing

import sqlite3
from pathlib import Path

import pytest

from cosim_opt.campaigns.store import SCHEMA_VERSION, RunStore

SOURCES = Path(__file__).resolve().parents[1] / "src" / "cosim_opt"

META = "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)"
INDEX = "CREATE INDEX evaluations_by_design ON evaluations (x_key)"
EVALUATIONS_1 = """CREATE TABLE evaluations (id INTEGER PRIMARY KEY, generation INTEGER NOT NULL,
    x_key TEXT NOT NULL, x TEXT NOT NULL, f TEXT, g REAL NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed', 'timeout')), error TEXT,
    seconds REAL NOT NULL, worker TEXT, finished_at REAL NOT NULL)"""
EVALUATIONS_2_BEFORE_FMI = EVALUATIONS_1.replace("g REAL NOT NULL", "g TEXT, c TEXT, cases TEXT")
EVALUATIONS_2 = EVALUATIONS_1.replace("g REAL NOT NULL", "g TEXT, c TEXT, cases TEXT, fmi_function TEXT, "
                                      "fmi_status TEXT, fmi_time REAL, fmi_log TEXT")
GENERATIONS_1 = """CREATE TABLE generations (number INTEGER PRIMARY KEY, evaluations INTEGER NOT NULL,
    failed INTEGER NOT NULL, seconds REAL NOT NULL, n_front INTEGER NOT NULL, hypervolume REAL NOT NULL,
    best TEXT NOT NULL, algorithm BLOB NOT NULL, finished_at REAL NOT NULL)"""
GENERATIONS_2 = GENERATIONS_1.replace("finished_at REAL NOT NULL", "finished_at REAL NOT NULL, model_error REAL")
GENERATIONS_3 = GENERATIONS_2.replace("algorithm BLOB NOT NULL, ", "")
POPULATION = """CREATE TABLE population (generation INTEGER NOT NULL, position INTEGER NOT NULL,
    x_key TEXT NOT NULL, PRIMARY KEY (generation, position))"""
OPTIMISER = "CREATE TABLE optimiser (generation INTEGER PRIMARY KEY, state BLOB NOT NULL)"
RESPONSES = """CREATE TABLE responses (x_key TEXT NOT NULL, load_case TEXT NOT NULL,
    outputs TEXT NOT NULL, samples BLOB NOT NULL, PRIMARY KEY (x_key, load_case))"""
PROPOSALS = """CREATE TABLE proposals (number INTEGER PRIMARY KEY, told INTEGER NOT NULL,
    pending TEXT NOT NULL, designs TEXT NOT NULL, state BLOB)"""

OLDER = {  # the version a store says, and what its code created
    "1 (80d28b0, no version written)": (None, [META, EVALUATIONS_1, INDEX, GENERATIONS_1]),
    "2 before the FMI columns (f553e20)": (2, [META, EVALUATIONS_2_BEFORE_FMI, INDEX, GENERATIONS_1, POPULATION]),
    "2 before model_error (fa219f9)": (2, [META, EVALUATIONS_2, INDEX, GENERATIONS_1, POPULATION]),
    "2 (6c752e2, the golden stores')": (2, [META, EVALUATIONS_2, INDEX, GENERATIONS_2, POPULATION]),
    "3 (af4ba3b)": (3, [META, EVALUATIONS_2, INDEX, GENERATIONS_3, POPULATION, OPTIMISER]),
    "4 (216b0ac)": (4, [META, EVALUATIONS_2, INDEX, GENERATIONS_3, POPULATION, OPTIMISER, RESPONSES]),
    "5 (e5c2bd3)": (5, [META, EVALUATIONS_2, INDEX, GENERATIONS_3, POPULATION, OPTIMISER, RESPONSES, PROPOSALS]),
}
assert len({v for v, _ in OLDER.values()}) == SCHEMA_VERSION - 1, "a store of each older version is tested"


def layout(db: sqlite3.Connection) -> dict[str, object]:
    """Every table's columns (position, name, type, not null, default, key) and its indexes' columns."""
    tables = [name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
    return {table: (db.execute(f"PRAGMA table_info({table})").fetchall(),
                    sorted((index, unique, db.execute(f"PRAGMA index_info({index})").fetchall())
                           for _, index, unique, *_ in db.execute(f"PRAGMA index_list({table})")))
            for table in tables}


def older_store(run_dir: Path, version: int | None, statements: list[str]) -> Path:
    """A store as the code of `version` wrote it, with one evaluation and one generation."""
    run_dir.mkdir()
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        for statement in statements:
            db.execute(statement)
        if version is not None:
            db.execute("INSERT INTO meta VALUES ('schema', ?)", (str(version),))
        g = -0.25 if version is None else "[-0.25]"  # version 1 kept one constraint value, not a list
        db.execute("INSERT INTO evaluations (id, generation, x_key, x, f, g, status, seconds, worker, finished_at) "
                   "VALUES (7, 1, 'k', '[0.5]', '[1.0, 2.0]', ?, 'ok', 0.1, 'w', 0)", (g,))
        generation = (1, 1, 0, 0.1, 1, 0.3, "[1.0, 2.0]", 0.0)
        if version is not None and version >= 3:  # the optimiser's state in a table of its own
            db.execute("INSERT INTO generations VALUES (?, ?, ?, ?, ?, ?, ?, ?, NULL)", generation)
            db.execute("INSERT INTO optimiser VALUES (1, x'0102')")
        else:
            db.execute("INSERT INTO generations (number, evaluations, failed, seconds, n_front, hypervolume, best, "
                       "finished_at, algorithm) VALUES (?, ?, ?, ?, ?, ?, ?, ?, x'0102')", generation)
    return run_dir


@pytest.fixture(scope="module")
def new_layout(tmp_path_factory) -> dict[str, object]:
    store = RunStore(tmp_path_factory.mktemp("new"), create=True)
    try:
        return layout(store.db)
    finally:
        store.close()


@pytest.mark.parametrize("name", OLDER)
def test_a_store_read_through_a_migrated_copy_has_the_tables_and_columns_of_a_new_one(tmp_path, name, new_layout):
    run_dir = older_store(tmp_path / "old", *OLDER[name])
    before = (run_dir / "run.sqlite").read_bytes()
    store = RunStore(run_dir)  # report, runs, export: the copy in memory is migrated
    try:
        assert layout(store.db) == new_layout
        (e,) = store.evaluations()
        assert e.f.tolist() == [1.0, 2.0] and e.g.tolist() == [-0.25] and e.c.size == 0 and e.fmi is None
        assert [g.hypervolume for g in store.history()] == [0.3] and store.last_algorithm() == (1, b"\x01\x02")
    finally:
        store.close()
    assert (run_dir / "run.sqlite").read_bytes() == before


@pytest.mark.parametrize("name", OLDER)
def test_a_store_migrated_in_place_has_the_tables_and_columns_of_a_new_one(tmp_path, name, new_layout):
    run_dir = older_store(tmp_path / "old", *OLDER[name])
    RunStore(run_dir, write=True).close()  # resume
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db:
        assert layout(db) == new_layout
        assert db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == (str(SCHEMA_VERSION),)
        assert db.execute("SELECT id, g FROM evaluations").fetchall() == [(7, "[-0.25]")]
    store = RunStore(run_dir)
    try:
        assert store.last_algorithm() == (1, b"\x01\x02") and len(store.evaluations()) == 1
    finally:
        store.close()


def test_only_the_schema_module_defines_or_alters_a_table():
    """Each table is written down once: the store and the migrations build on campaigns/schema.py."""
    writers = [str(path.relative_to(SOURCES)) for path in sorted(SOURCES.rglob("*.py"))
               if any(word in path.read_text() for word in ("CREATE TABLE", "ALTER TABLE"))]
    assert writers == ["campaigns/schema.py"]

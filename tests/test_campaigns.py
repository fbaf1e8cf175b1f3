"""The campaigns layer without an FMU: the typed metadata, the schema's migrations, what the
store keeps, damaged and read-only stores, the lock's race, stale partial files, plan sizes."""
from __future__ import annotations

from contextlib import closing

import fcntl
import json
import os
import shutil
import sqlite3
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.campaigns import meta as meta_module
from cosim_opt.campaigns import optimisation, rundir, sensitivity
from cosim_opt.campaigns.meta import Plan, RunMeta
from cosim_opt.campaigns.store import SCHEMA_VERSION, RunStore
from cosim_opt.cli import main
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.optimisers.loop import Settings, result_set
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.study import paper_study

GOLDEN = Path(__file__).resolve().parent / "golden" / "stores"


def tables(path: Path, sql: str) -> list:
    db = sqlite3.connect(path / "run.sqlite")
    try:
        return db.execute(sql).fetchall()
    finally:
        db.close()


def synthetic_run(run_dir: Path, evaluations: int = 6, generations: int = 2) -> Path:
    """A store as a run writes it, with made-up evaluations (no FMU simulated)."""
    run_dir.mkdir(parents=True)
    fmu = run_dir.parent / "model.fmu"
    fmu.write_bytes(b"not simulated in these tests")
    from cosim_opt.files import sha256_of
    store = RunStore(run_dir, create=True)
    store.set_meta(study=paper_study().to_dict(), fmu=str(fmu), fmu_sha256=sha256_of(fmu), seed=3,
                   settings=Settings(pop_size=3, generations=generations), state="finished")
    rng = np.random.default_rng(0)
    for i in range(evaluations):
        store.add_evaluation(1 + i * generations // evaluations,
                             Evaluation(rng.random(6), rng.random(4), "ok", None, 0.1, "w"))
    for n in range(1, generations + 1):
        store.save_generation(Generation(n, 3 * n, 0, float(n), 3, 0.5, np.ones(4), None), rng.random((3, 6)),
                              f"state of generation {n}".encode())
    store.close()
    return run_dir


# -- the typed metadata ------------------------------------------------------------------------
def test_metadata_tolerates_unknown_and_missing_fields_and_names_a_wrong_type():
    rows = [("settings", json.dumps({"pop_size": 40, "renamed_in_a_later_version": 1})),
            ("a_key_of_another_version", "3"), ("seed", "7"), ("schema", "3")]
    meta = meta_module.decode_rows(rows, "store")
    assert meta.settings == Settings(pop_size=40) and meta.seed == 7
    assert meta.state == "interrupted" and meta.plan is None and meta.kind == "run"  # the defaults
    with pytest.raises(CosimOptError, match="settings.*pop_size"):
        meta_module.decode_rows([("settings", json.dumps({"pop_size": "forty"}))], "store")
    with pytest.raises(CosimOptError, match="'seed' is no JSON"):
        meta_module.decode_rows([("seed", "{")], "store")
    with pytest.raises(TypeError):
        meta_module.encode({"no_such_field": 1})  # written in one place: a typo is caught where it is made


def test_metadata_written_is_metadata_read(tmp_path):
    store = RunStore(tmp_path, create=True)
    plan = Plan("doe", "lhs", 8, 3)
    store.set_meta(kind="doe", plan=plan, seed=3, versions={"numpy": "2"})
    store.close()
    meta = RunStore(tmp_path).meta()
    assert meta == RunMeta(kind="doe", plan=plan, seed=3, versions={"numpy": "2"})


# -- what the store keeps ----------------------------------------------------------------------
def test_only_the_last_optimiser_state_is_kept(tmp_path):
    synthetic_run(tmp_path / "r", generations=5)
    store = RunStore(tmp_path / "r")
    assert store.last_algorithm() == (5, b"state of generation 5")
    assert [g.number for g in store.history()] == [1, 2, 3, 4, 5]
    assert tables(tmp_path / "r", "SELECT COUNT(*) FROM optimiser") == [(1,)]


def test_a_generation_saved_without_a_state_keeps_the_earlier_state(tmp_path):
    store = RunStore(tmp_path, create=True)
    for n, state in ((1, b"first"), (2, None), (3, None)):
        store.save_generation(Generation(n, 3 * n, 0, float(n), 3, 0.5, np.ones(4), None), np.ones((3, 6)), state)
    assert store.last_algorithm() == (1, b"first") and store.generation_count() == 3


def test_a_finished_runs_result_is_read_back_while_the_store_is_unchanged(tmp_path, monkeypatch):
    study = paper_study()
    store = RunStore(synthetic_run(tmp_path / "r", evaluations=40), write=True)
    found = result_set(study, store, 5)
    store.set_meta(result={"evaluations": store.evaluations_mark(), "size": 5,
                           "designs": [e.x.tolist() for e in found]})

    def no_search(*args: object) -> None:
        raise AssertionError("searched every evaluation again")

    monkeypatch.setattr(optimisation, "result_set", no_search)
    read = optimisation.run_result(study, store, 5)
    assert [e.x.tolist() for e in read] == [e.x.tolist() for e in found]
    assert all(np.array_equal(a.f, b.f) for a, b in zip(read, found))
    monkeypatch.undo()
    assert len(optimisation.run_result(study, store, 4)) == 4  # another size: found anew
    # a member's objectives edited in place (by hand): the recorded result is stale
    with closing(sqlite3.connect(tmp_path / "r" / "run.sqlite")) as db, db:
        db.execute("UPDATE evaluations SET f = '[9.0, 9.0, 9.0, 9.0]' WHERE x = ?", (json.dumps(found[0].x.tolist()),))
    assert found[0].x.tolist() not in [e.x.tolist() for e in optimisation.run_result(study, store, 5)]
    # a design better in every objective arrives (a resume): the recorded result is stale
    store.add_evaluation(3, Evaluation(np.full(6, 0.5), np.zeros(4), "ok", None, 0.1, "w"))
    assert optimisation.run_result(study, store, 5)[0].f.tolist() == [0.0] * 4


def test_a_generation_is_saved_whole_or_not_at_all(tmp_path):
    store = RunStore(tmp_path, create=True)
    # the last of its statements fails (as on a full disk): its record and population go with it
    store.db.execute("CREATE TRIGGER full BEFORE INSERT ON optimiser BEGIN SELECT RAISE(ABORT, 'disk full'); END")
    with pytest.raises(CosimOptError, match="disk full.*what was stored is kept"):
        store.save_generation(Generation(1, 3, 0, 1.0, 3, 0.5, np.ones(4), None), np.ones((3, 6)), b"state")
    assert tables(tmp_path, "SELECT COUNT(*) FROM generations") == [(0,)]
    assert tables(tmp_path, "SELECT COUNT(*) FROM population") == [(0,)]


# -- migrations ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["finished", "killed"])
def test_a_store_of_the_old_code_is_read_without_being_written_and_migrated_on_resume(tmp_path, name):
    run_dir = tmp_path / name
    shutil.copytree(GOLDEN / name, run_dir)
    before = (run_dir / "run.sqlite").read_bytes()
    old_blobs = tables(run_dir, "SELECT number, algorithm FROM generations ORDER BY number")
    store = RunStore(run_dir)  # to read: report, runs, export
    read = ([e.f.tolist() for e in store.evaluations()], [g.hypervolume for g in store.history()],
            store.meta(), store.last_algorithm())
    store.close()
    assert (run_dir / "run.sqlite").read_bytes() == before
    assert read[2].settings.pop_size == 16 and read[2].seed == 5 and len(read[0]) > 0
    assert read[3] == old_blobs[-1]  # the last generation's state, not another
    migrated = RunStore(run_dir, write=True)  # to resume
    assert ([e.f.tolist() for e in migrated.evaluations()], [g.hypervolume for g in migrated.history()],
            migrated.meta(), migrated.last_algorithm()) == read
    migrated.close()
    assert tables(run_dir, "SELECT value FROM meta WHERE key = 'schema'") == [(str(SCHEMA_VERSION),)]
    assert tables(run_dir, "SELECT generation FROM optimiser") == [(old_blobs[-1][0],)]
    assert "algorithm" not in {row[1] for row in tables(run_dir, "PRAGMA table_info(generations)")}
    dropped = sum(len(blob) for _, blob in old_blobs[:-1])
    # the older states' space given back (the new tables' pages cost some of it: samples and its key too)
    assert (run_dir / "run.sqlite").stat().st_size <= len(before) - dropped + 5 * 4096


def test_a_version_1_store_reads_with_its_one_constraint_value_as_a_list(tmp_path):
    with closing(sqlite3.connect(tmp_path / "run.sqlite")) as db, db:  # the schema before versions were written
        db.executescript("""
            CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
            CREATE TABLE evaluations (id INTEGER PRIMARY KEY, generation INTEGER NOT NULL, x_key TEXT NOT NULL,
                x TEXT NOT NULL, f TEXT, g REAL NOT NULL, status TEXT NOT NULL, error TEXT, seconds REAL NOT NULL,
                worker TEXT, finished_at REAL NOT NULL);
            CREATE TABLE generations (number INTEGER PRIMARY KEY, evaluations INTEGER NOT NULL,
                failed INTEGER NOT NULL, seconds REAL NOT NULL, n_front INTEGER NOT NULL,
                hypervolume REAL NOT NULL, best TEXT NOT NULL, algorithm BLOB NOT NULL, finished_at REAL NOT NULL);
            INSERT INTO meta VALUES ('seed', '4');
            INSERT INTO evaluations VALUES (1, 1, 'k', '[1.0, 2.0]', '[3.0]', -0.5, 'ok', NULL, 0.1, 'w', 0);
            INSERT INTO generations VALUES (1, 1, 0, 0.1, 1, 0.2, '[3.0]', x'00', 0);""")
    store = RunStore(tmp_path)
    (e,) = store.evaluations()
    assert e.g.tolist() == [-0.5] and e.f.tolist() == [3.0] and e.c.size == 0
    assert store.history()[0].model_error is None and store.last_algorithm() == (1, b"\x00")


def test_a_store_of_a_newer_version_is_refused_by_name(tmp_path):
    RunStore(tmp_path, create=True).close()
    with closing(sqlite3.connect(tmp_path / "run.sqlite")) as db, db:
        db.execute("UPDATE meta SET value = '9' WHERE key = 'schema'")
    with pytest.raises(CosimOptError, match="newer cosim-opt.*schema 9"):
        RunStore(tmp_path)


# -- damaged stores ---------------------------------------------------------------------------
@pytest.mark.parametrize("cell", ["NULL", "'\"fast\"'", "'{\"J1\": 1}'"])
def test_a_damaged_objective_cell_names_its_row_and_the_way_out(tmp_path, cell):
    run_dir = synthetic_run(tmp_path / "r")
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        db.execute(f"UPDATE evaluations SET f = {cell} WHERE id = 4")
    with pytest.raises(CosimOptError) as error:
        RunStore(run_dir).evaluations()
    message = str(error.value)
    assert "damaged: evaluation 4" in message and "DELETE FROM evaluations WHERE id = 4" in message
    assert "cosim-opt resume" in message


def test_a_store_without_generations_says_what_it_holds_and_what_resume_does(tmp_path, capsys):
    run_dir = synthetic_run(tmp_path / "r", evaluations=240)
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        db.execute("DELETE FROM generations")
    assert main(["report", str(run_dir)]) == 1
    err = capsys.readouterr().err
    assert "holds 240 evaluations but no generation record" in err and "no finished generation" not in err
    assert f"cosim-opt resume {run_dir}" in err


def test_a_store_without_its_study_says_it_is_damaged_not_stillborn(tmp_path, capsys):
    run_dir = synthetic_run(tmp_path / "r", evaluations=240)
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        db.execute("DELETE FROM meta WHERE key = 'study'")
    for command in ("report", "resume", "export"):
        extra = ["--design", "A", "--out", str(tmp_path / "e.ssv")] if command == "export" else []
        assert main([command, str(run_dir), *extra]) == 1
        err = capsys.readouterr().err
        assert "damaged" in err and "240 evaluations" in err and "holds no evaluation" not in err, err
        assert "Traceback" not in err


# -- read-only run directories -----------------------------------------------------------------
@pytest.fixture
def read_only(monkeypatch):
    """Run directories on a read-only file system: os.access says so (root is let write anywhere
    else), and the store file is 0444."""
    denied: list[Path] = []
    real = os.access

    def access(path, mode, **kwargs):
        if mode & os.W_OK and any(Path(path).absolute() == d.absolute() for d in denied):
            return False
        return real(path, mode, **kwargs)

    monkeypatch.setattr(os, "access", access)
    yield denied
    for d in denied:
        (d / "run.sqlite").chmod(0o644)


def test_a_read_only_run_is_read_immutably_listed_and_refuses_an_in_place_report(tmp_path, read_only, capsys):
    run_dir = synthetic_run(tmp_path / "runs" / "r")
    (run_dir / "run.sqlite").chmod(0o444)
    read_only.append(run_dir)
    before = sorted(p.name for p in run_dir.iterdir()), (run_dir / "run.sqlite").read_bytes()
    store = RunStore(run_dir)
    assert store.db.execute("PRAGMA query_only").fetchone() == (0,)  # the URI makes it read-only, not a pragma
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        store.db.execute("DELETE FROM evaluations")  # sqlite itself refuses to write
    store.close()
    assert main(["runs", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert str(run_dir) in out and "unreadable" not in out and "finished" in out
    assert main(["report", str(run_dir)]) == 1
    err = capsys.readouterr().err
    assert "cannot be written" in err and "--out" in err and "not a readable run store" not in err
    assert (sorted(p.name for p in run_dir.iterdir()), (run_dir / "run.sqlite").read_bytes()) == before


# -- the lock ---------------------------------------------------------------------------------
def test_the_loser_of_a_simultaneous_start_names_the_winner(tmp_path):
    lock = tmp_path / ".lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # the winner has locked, and not yet written who it is

    def write_holder() -> None:
        time.sleep(0.2)
        os.write(fd, json.dumps({"pid": 4242, "host": "winner", "command": "resume"}).encode())

    threading.Thread(target=write_holder).start()
    try:
        with pytest.raises(CosimOptError, match="in use by cosim-opt resume, pid 4242 on winner"):
            rundir.RunLock(tmp_path, "resume")
    finally:
        os.close(fd)
    with rundir.RunLock(tmp_path, "report"):  # the lock died with its descriptor
        info = json.loads(lock.read_text())  # the new holder's, whole: no bytes of the last one's left
        assert info["command"] == "report" and info["pid"] == os.getpid()


# -- stale partial files ----------------------------------------------------------------------
def test_stale_partial_files_go_when_the_run_is_opened_for_writing_and_a_live_writers_stay(tmp_path):
    run_dir = synthetic_run(tmp_path / "r")
    dead = run_dir / ".report.html.999999999.partial"  # above any pid_max: no such process
    live = run_dir / f".pareto.csv.{os.getppid()}.partial"
    for p in (dead, live):
        p.write_text("half")
    with rundir.opened_run(run_dir, "report") as run:
        assert run.meta.seed == 3
    assert not dead.exists() and live.exists()


# -- the size of a plan -----------------------------------------------------------------------
@pytest.mark.slow  # SALib takes seconds to import
@pytest.mark.parametrize("kind, method, samples", [("sensitivity", "sobol", 8), ("sensitivity", "morris", 3),
                                                   ("doe", "lhs", 7), ("doe", "sobol", 5), ("doe", "factorial", 100),
                                                   ("doe", "factorial", 64)])
def test_the_size_of_a_plan_is_known_before_sampling(kind, method, samples):
    study = paper_study()
    plan = Plan(kind, method, samples, 1)
    assert sensitivity.simulations(plan, len(study.design_variables)) == len(sensitivity.sample(study, plan))


@pytest.mark.parametrize("argv, simulations", [
    (["sensitivity", "--method", "sobol", "--samples", "1099511627776"], "8,796,093,022,208"),
    (["sensitivity", "--method", "morris", "--samples", "3000000000"], "21,000,000,000"),
    (["doe", "--method", "lhs", "--samples", "4000000000"], "4,000,000,000"),
    (["doe", "--method", "factorial", "--samples", "1000000000"], "887,503,681")])
def test_a_plan_too_large_is_refused_before_anything_is_allocated(tmp_path, capsys, argv, simulations):
    t0 = time.perf_counter()
    assert main([*argv, "--fmu", str(tmp_path / "no.fmu"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{simulations} simulations" in err and "10,000,000" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 1 and not (tmp_path / "o").exists()
    with pytest.raises(StudyError):
        sensitivity.check_plan(Plan(argv[0], argv[2], int(argv[4]), 1), 6)


def test_a_store_that_cannot_be_written_names_the_disk_and_a_file_size_limit(tmp_path, monkeypatch):
    import resource
    store = RunStore(tmp_path, create=True)
    store.db.execute("PRAGMA query_only = ON")  # every write now fails, as on a full disk
    monkeypatch.setattr(resource, "getrlimit", lambda which: (1000, 1000))
    with pytest.raises(CosimOptError, match=r"the file-size limit of 1,000 bytes reached \(ulimit -f\).*resume"):
        store.set_meta(state="running")
    monkeypatch.setattr(resource, "getrlimit", lambda which: (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    with pytest.raises(CosimOptError, match=r"\(is the disk full\?\); what was stored is kept"):
        store.set_meta(state="running")
    store.close()

"""Nothing lost: the run store, resume after SIGKILL, refusals, the runs listing, report."""
from __future__ import annotations

from contextlib import closing

import os
import shutil
import sqlite3
import sys
from pathlib import Path

import pytest

from cosim_opt.cli import main
from cosim_opt.execution.protocol import Arrivals
from processes import kill_when, rows

ARGS = ["--pop-size", "30", "--generations", "6", "--seed", "5", "--workers", "2"]


def cli(*args: str) -> int:
    return main(list(args))


@pytest.fixture(scope="module")
def uninterrupted(halfcar_fmu, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("store") / "whole"
    assert cli("run", "--fmu", str(halfcar_fmu), "--out", str(out), *ARGS) == 0
    return out


def test_every_evaluation_and_generation_is_in_the_store(uninterrupted):
    assert rows(uninterrupted, "SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations") == [(180, 180)]
    assert rows(uninterrupted, "SELECT DISTINCT status FROM evaluations") == [("ok",)]
    assert rows(uninterrupted, "SELECT MIN(generation), MAX(generation) FROM evaluations") == [(1, 6)]
    assert [n for (n,) in rows(uninterrupted, "SELECT number FROM generations")] == list(range(1, 7))
    assert rows(uninterrupted, "PRAGMA journal_mode") == [("wal",)]
    meta = dict(rows(uninterrupted, "SELECT key, value FROM meta"))
    assert {"study", "fmu_sha256", "seed", "settings", "state"} <= set(meta)
    assert meta["state"] == '"finished"'


def test_a_run_killed_mid_generation_resumes_to_the_same_front_without_resimulating(
        halfcar_fmu, uninterrupted, tmp_path, monkeypatch):
    out = tmp_path / "killed"
    # wait until generation 3 is saved and generation 4 is partly simulated, then SIGKILL
    kill_when(["run", "--fmu", str(halfcar_fmu), "--out", str(out), *ARGS], out,
              "SELECT COUNT(*) FROM evaluations WHERE generation = 4", 5)
    before = rows(out, "SELECT COUNT(*) FROM evaluations")[0][0]
    generations_before = rows(out, "SELECT COUNT(*) FROM generations")[0][0]
    assert 3 <= generations_before < 6 and before < 180, "the kill came too late to test anything"
    assert not (out / "pareto.csv").exists()
    assert cli("runs", str(tmp_path)) == 0
    # count what the resuming process really hands to the FMU, not what it stores
    from cosim_opt.execution.local import SerialRunner
    simulated = []
    real = SerialRunner.evaluate
    monkeypatch.setattr(SerialRunner, "evaluate", lambda self, X, on_result, settle=None: (
        simulated.extend(X), real(self, X, on_result, settle)))
    assert cli("resume", str(out), "--workers", "0") == 0
    assert len(simulated) == 180 - before  # only what the killed run had not stored
    # every simulation ran exactly once over both sessions, as many as uninterrupted
    assert rows(out, "SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations") == [(180, 180)]
    assert (out / "pareto.csv").read_bytes() == (uninterrupted / "pareto.csv").read_bytes()


def test_runs_lists_state_generation_evaluations_and_best(uninterrupted, capsys):
    with closing(sqlite3.connect(uninterrupted / "run.sqlite")) as db, db:  # a run whose process is gone
        db.execute("""UPDATE meta SET value = '"running"' WHERE key = 'state'""")
        db.execute("UPDATE meta SET value = '999999999' WHERE key = 'pid'")
    assert cli("runs", str(uninterrupted.parent)) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if str(uninterrupted) in x)
    assert "interrupted" in line and " 6 " in line and "180" in line and "J1" in line
    with closing(sqlite3.connect(uninterrupted / "run.sqlite")) as db, db:
        db.execute("""UPDATE meta SET value = '"finished"' WHERE key = 'state'""")


def test_resume_refuses_another_fmu_or_another_study(halfcar_fmu, uninterrupted, tmp_path, capsys):
    other = tmp_path / "other.fmu"
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import build_fmu
    build_fmu.build(other)  # a new build: another GUID, another sha256
    assert cli("resume", str(uninterrupted), "--fmu", str(other)) == 1
    assert "is not the FMU this run used" in capsys.readouterr().err
    study = tmp_path / "study.toml"
    text = (Path(__file__).resolve().parents[1] / "examples" / "paper.toml").read_text()
    study.write_text(text.replace("amplitude_m = 0.08", "amplitude_m = 0.1"))
    assert cli("resume", str(uninterrupted), "--study", str(study)) == 2
    assert "the study differs" in capsys.readouterr().err


def test_report_rebuilds_the_outputs_from_the_store(uninterrupted, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(uninterrupted, copy)
    original = (copy / "pareto.csv").read_bytes()
    for f in copy.glob("*.png"):
        f.unlink()
    (copy / "pareto.csv").unlink()
    assert cli("report", str(copy)) == 0
    assert (copy / "pareto.csv").read_bytes() == original
    assert len(list(copy.glob("*.png"))) == 6


def test_a_run_on_a_read_only_file_system_is_listed_reported_elsewhere_and_exported(
        uninterrupted, tmp_path, monkeypatch, capsys):
    run_dir = tmp_path / "runs" / "read-only"
    # a finished run as a read-only medium holds it: its journal folded in, no -wal or -shm beside it
    with closing(sqlite3.connect(uninterrupted / "run.sqlite")) as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    shutil.copytree(uninterrupted, run_dir, ignore=shutil.ignore_patterns("*-wal", "*-shm"))
    (run_dir / "run.sqlite").chmod(0o444)
    before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
    real = os.access  # root may write anywhere: the read-only file system is what os.access says
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: False if mode & os.W_OK and Path(path) == run_dir
                        else real(path, mode, **kw))
    assert cli("runs", str(tmp_path / "runs")) == 0
    assert "finished" in capsys.readouterr().out
    assert cli("report", str(run_dir), "--out", str(tmp_path / "outputs")) == 0
    assert (tmp_path / "outputs" / "pareto.csv").read_bytes() == before["pareto.csv"]
    assert (tmp_path / "outputs" / "study.toml").read_bytes() == before["study.toml"]
    assert cli("export", str(run_dir), "--design", "E", "--out", str(tmp_path / "e.ssv")) == 0
    assert "ParameterSet" in (tmp_path / "e.ssv").read_text()
    assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before  # nothing written there
    (run_dir / "run.sqlite").chmod(0o644)


def test_a_directory_that_is_no_run_is_refused(tmp_path, capsys):
    assert cli("resume", str(tmp_path)) == 1
    assert "not a cosim-opt run directory" in capsys.readouterr().err


def test_a_store_that_cannot_be_written_stops_the_run_with_a_clear_message(halfcar_fmu, tmp_path, monkeypatch, capsys):
    from cosim_opt.campaigns import store as store_module
    real = store_module.floats_text
    calls = []

    def disk_full_after_ten_evaluations(values):  # six calls per stored evaluation (x, f, g, c, f_se, c_se)
        calls.append(1)
        if len(calls) > 60:
            raise sqlite3.OperationalError("database or disk is full")
        return real(values)

    monkeypatch.setattr(store_module, "floats_text", disk_full_after_ten_evaluations)
    # each evaluation committed as it arrives (a group of one): the failing write is the 11th's alone
    monkeypatch.setattr(Arrivals, "WITHIN_S", 0.0)
    out = tmp_path / "full"
    assert cli("run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "16", "--generations", "2",
               "--workers", "0") == 1
    err = capsys.readouterr().err
    assert "cannot write to the run store" in err and "disk is full" in err and "cosim-opt resume" in err
    assert "Traceback" not in err
    assert rows(out, "SELECT COUNT(*) FROM evaluations") == [(10,)]  # what was stored is kept


def test_resuming_a_finished_run_simulates_nothing_and_rebuilds_its_outputs(uninterrupted, tmp_path, capsys):
    copy = tmp_path / "done"
    shutil.copytree(uninterrupted, copy)
    (copy / "pareto.csv").unlink()
    assert cli("resume", str(copy)) == 0
    out = capsys.readouterr()
    assert "0 simulated in this session" in out.out and "live workers" not in out.err
    assert (copy / "pareto.csv").read_bytes() == (uninterrupted / "pareto.csv").read_bytes()


def test_a_stored_float_vector_is_the_json_that_json_dumps_writes():
    """The store writes its vectors by hand (cheaper, six a design): the text must stay what
    json.dumps gave (old stores, byte-identical outputs), NaN and infinities as null, and read
    back as the same floats."""
    import json

    import numpy as np

    from cosim_opt.campaigns.cells import floats_of, floats_text
    rng = np.random.default_rng(3)
    vectors = [np.array([]), np.array([0.0, -0.0, 1e-320, 5e-324, 1.7976931348623157e308, 1 / 3, 2.0, -7e22]),
               np.array([np.nan, np.inf, -np.inf, 1.5]), np.array([3, 4], dtype=np.int64)]
    vectors += [rng.standard_normal(6) * 10.0 ** rng.integers(-30, 30, 6) for _ in range(200)]
    for v in vectors:
        expected = json.dumps([float(x) if np.isfinite(x) else None for x in np.asarray(v, dtype=float)])
        assert floats_text(v) == expected
        assert floats_text(list(v)) == expected
        np.testing.assert_array_equal(floats_of(expected), np.where(np.isfinite(v), v, np.nan))

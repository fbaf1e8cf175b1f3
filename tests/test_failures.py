"""Failing designs never end a run; bad input is refused at the door."""
from __future__ import annotations

from contextlib import closing

import sqlite3
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.errors import FmuError
from cosim_opt.execution.local import ProcessRunner
from cosim_opt.problem.study_file import load_study

FMUS = Path(__file__).resolve().parent / "fmus"


def test_a_faulty_fmu_costs_only_its_failing_designs(faulty_fmu, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(faulty_fmu), "--study", str(FMUS / "faulty.toml"), "--out", str(out),
                 "--pop-size", "24", "--generations", "3", "--seed", "2", "--workers", "2"]) == 0
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        rows = db.execute("SELECT x, status, error, f FROM evaluations").fetchall()
    import json
    by_status = {}
    for x, status, error, f in rows:
        p1, p2 = json.loads(x)
        by_status.setdefault(status, []).append((p1, p2, error, f))
    # every region's fault was met, stored as what it is, with its reason
    failed = by_status["failed"]
    assert any(p1 > 0.85 and "discard" in e.lower() for p1, _, e, _ in failed)
    assert any(p1 < 0.15 and "fatal" in e.lower() for p1, _, e, _ in failed)
    assert any(p2 > 0.85 and "non-finite values in y1" in e for _, p2, e, _ in failed)
    assert all(0.15 <= p1 <= 0.85 and p2 < 0.15 for p1, p2, _, _ in by_status["timeout"])
    assert all(f == "[null, null]" for *_, f in failed + by_status["timeout"])  # no made-up objectives
    ok = by_status["ok"]
    assert all(0.15 <= p1 <= 0.85 and 0.15 <= p2 <= 0.85 for p1, p2, _, _ in ok)
    # the run finished, its front holds only designs that simulated, and the summary says why others failed
    front = np.genfromtxt(out / "pareto.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(front) > 0 and np.all((front["p1"] >= 0.15) & (front["p1"] <= 0.85))
    printed = capsys.readouterr().out
    assert "designs failed (infeasible for the optimiser)" in printed and "timeout" in printed


def test_a_hanging_worker_is_killed_and_replaced(faulty_fmu):
    study = load_study(FMUS / "faulty.toml")
    runner = ProcessRunner(study, faulty_fmu, 2, timeout_s=1.0)
    results = {}
    try:
        X = np.array([[0.5, 0.05], [0.5, 0.5], [0.4, 0.6], [0.6, 0.4]])
        runner.evaluate(X, lambda i, e: results.__setitem__(i, e))
        assert results[0].status == "timeout" and runner.replaced >= 1
        assert [results[i].status for i in (1, 2, 3)] == ["ok", "ok", "ok"]
        assert runner.live_workers == 2
    finally:
        runner.close()


def test_a_worker_that_dies_costs_only_its_designs_in_flight(halfcar_fmu):
    from cosim_opt.problem.study import paper_study
    study = paper_study()
    runner = ProcessRunner(study, halfcar_fmu, 2, batch_size=10)
    results = {}
    X = np.tile([10000.0, 10000.0, 1000.0, 1000.0, 100000.0, 100000.0], (40, 1))
    X[:, 0] += np.arange(40)
    killed = []

    def on_result(i, e):
        results[i] = e
        busy = [w for w in runner._workers if w.batch and w.process.is_alive()]
        if len(results) >= 3 and len(busy) == 2 and not killed:  # both mid-batch: kill one
            busy[0].process.kill()
            killed.append(busy[0].process.pid)

    try:
        runner.evaluate(X, on_result)
    finally:
        runner.close()
    assert killed and runner.replaced == 1
    assert len(results) == 40 and all(e.ok for e in results.values())


def _zip(path: Path, names: list[str]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        for n in names:
            z.writestr(n, "x")
    return path


@pytest.mark.parametrize("name", ["../evil.txt", "resources/../../evil.txt", "/tmp/evil.txt", "C:/evil.txt"])
def test_an_fmu_with_escaping_paths_is_refused_before_extraction(tmp_path, monkeypatch, name, capsys):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    fmu = _zip(tmp_path / "evil.fmu", ["binaries/linux64/x.so", name])
    assert main(["run", "--fmu", str(fmu), "--out", str(tmp_path / "out")]) == 1
    assert "escape its folder" in capsys.readouterr().err
    assert not (tmp_path / "evil.txt").exists() and not Path("/tmp/evil.txt").exists()
    assert list((tmp_path / "tmp").iterdir()) == [] and not (tmp_path / "out").exists()


def test_a_corrupt_fmu_gets_one_clear_message(tmp_path, capsys):
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["run", "--fmu", str(bad), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "is not a readable FMU" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
    with pytest.raises(FmuError, match="no modelDescription.xml"):
        from cosim_opt.fmi.runner import describe_fmu
        with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
            z.writestr("readme.txt", "x")
        describe_fmu(tmp_path / "empty.fmu")


def test_an_invalid_study_file_exits_2_and_writes_nothing(halfcar_fmu, tmp_path, capsys):
    study = tmp_path / "s.toml"
    study.write_text("name = 'x'\n[road\n")
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(tmp_path / "o")]) == 2
    assert "not valid TOML" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("guarded", [False, True])
def test_workers_that_cannot_start_because_the_script_runs_at_import_say_how_to_fix_it(tmp_path, monkeypatch,
                                                                                     guarded):
    import sys
    import types
    from cosim_opt.execution.local import _workers_cannot_start
    script = tmp_path / "study_script.py"
    call = 'main(["run", "--fmu", "car.fmu", "--workers", "2"])'
    script.write_text("from cosim_opt.cli import main\n" +
                      (f'if __name__ == "__main__":\n    {call}\n' if guarded else call + "\n"))
    main_module = types.ModuleType("__main__")
    main_module.__file__ = str(script)
    main_module.__spec__ = None  # python study_script.py
    monkeypatch.setitem(sys.modules, "__main__", main_module)
    message = _workers_cannot_start(None)
    if guarded:  # the script is not the cause: no false advice
        assert message == ("worker processes die as they start (it closed its connection); run the same "
                           "command in the foreground to see why")
    else:
        assert "each imports study_script.py" in message and 'if __name__ == "__main__":' in message
        assert str(script) in message

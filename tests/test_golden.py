"""Same seed, same answers: the outputs and the stores of the code before the package became
layers (tests/golden/, written by tests/golden/make_golden.py at commit 58a16ad) are what the
code gives today, and the stores it wrote still open, resume and report."""
from __future__ import annotations

from contextlib import closing

import csv
import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from cosim_opt import cli
from cosim_opt.files import sha256_of

GOLDEN = Path(__file__).resolve().parent / "golden"
RUN = ["--generations", "4", "--pop-size", "16", "--seed", "5", "--workers", "0"]

pytestmark = pytest.mark.slow


def rows(path: Path, drop: tuple[str, ...] = ()) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def old_store(name: str, tmp_path: Path, fmu: Path) -> Path:
    """A copy of a golden store, pointed at this session's build of the same FMU sources (a
    rebuild differs from the recorded one only in its archive's timestamps)."""
    run_dir = tmp_path / name
    shutil.copytree(GOLDEN / "stores" / name, run_dir)
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        db.executemany("UPDATE meta SET value = ? WHERE key = ?",
                       [(json.dumps(str(fmu)), "fmu"), (json.dumps(sha256_of(fmu)), "fmu_sha256")])
    return run_dir


def test_a_run_gives_the_golden_front_table_and_history(halfcar_fmu, tmp_path):
    assert cli.main(["run", "--fmu", str(halfcar_fmu), *RUN, "--out", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "pareto.csv").read_text() == (GOLDEN / "run" / "pareto.csv").read_text()
    assert (tmp_path / "run" / "table2.csv").read_text() == (GOLDEN / "run" / "table2.csv").read_text()
    assert rows(tmp_path / "run" / "history.csv", ("seconds",)) == rows(GOLDEN / "run" / "history.csv", ("seconds",))


def test_sensitivity_and_doe_give_the_golden_values(halfcar_fmu, tmp_path):
    assert cli.main(["sensitivity", "--fmu", str(halfcar_fmu), "--method", "morris", "--samples", "4", "--seed", "2",
                     "--workers", "0", "--out", str(tmp_path / "s")]) == 0
    assert rows(tmp_path / "s" / "sensitivity.csv") == rows(GOLDEN / "sensitivity" / "sensitivity.csv")
    assert cli.main(["doe", "--fmu", str(halfcar_fmu), "--method", "lhs", "--samples", "8", "--seed", "3",
                     "--workers", "0", "--out", str(tmp_path / "d")]) == 0
    assert rows(tmp_path / "d" / "doe.csv") == rows(GOLDEN / "doe" / "doe.csv")


def test_a_finished_run_of_the_old_code_reports(halfcar_fmu, tmp_path):
    run_dir = old_store("finished", tmp_path, halfcar_fmu)
    assert cli.main(["report", str(run_dir)]) == 0
    assert (run_dir / "pareto.csv").read_text() == (GOLDEN / "run" / "pareto.csv").read_text()
    assert cli.main(["runs", str(tmp_path)]) == 0


def test_a_killed_run_of_the_old_code_resumes_to_the_golden_front(halfcar_fmu, tmp_path):
    run_dir = old_store("killed", tmp_path, halfcar_fmu)
    assert cli.main(["resume", str(run_dir), "--workers", "0"]) == 0
    assert (run_dir / "pareto.csv").read_text() == (GOLDEN / "run" / "pareto.csv").read_text()
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        assert db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 64  # none simulated twice

"""Writes tests/golden/, which tests/test_golden.py holds the code to. Two parts:

- `old`: the outputs and stores of the code as it was before the package became layers,
  written at commit 58a16ad (on a CPU with AVX-512) and never again: stores/finished and
  stores/killed (with stores/finished/pareto.csv, the front that run gave, then in run/),
  sensitivity/ and doe/. Its runs ordered tied designs as pymoo does (numpy's quicksort).
- `today`: what today's code gives, rewritten only when a run's trajectory changes on purpose:
  run/ (the paper's run), and resumed/ (the killed old store resumed: its generations replayed
  with pymoo's order, the rest with the stable one). Last rewritten when the genetic algorithms'
  tie order became stable, the same on every CPU (src/cosim_opt/optimisers/ties.py).

    PYTHONPATH=src .venv/bin/python tests/golden/make_golden.py today   (old: only at 58a16ad)
"""
from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from cosim_opt.files import sha256_of  # noqa: E402
from processes import kill_when  # noqa: E402

RUN = ["--generations", "4", "--pop-size", "16", "--seed", "5", "--workers", "0"]
SENSITIVITY = ["--method", "morris", "--samples", "4", "--seed", "2", "--workers", "0"]
DOE = ["--method", "lhs", "--samples", "8", "--seed", "3", "--workers", "0"]


def cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], check=True, stdout=subprocess.DEVNULL)


def keep(run_dir: Path, dest: Path, *names: str) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    for name in names:
        shutil.copy2(run_dir / name, dest / name)


def today() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu = build_fmu.build(tmp / "halfcar.fmu")
        cli("run", "--fmu", str(fmu), *RUN, "--out", str(tmp / "run"))
        keep(tmp / "run", HERE / "run", "pareto.csv", "table2.csv", "history.csv")
        shutil.copytree(HERE / "stores" / "killed", tmp / "killed")
        with sqlite3.connect(tmp / "killed" / "run.sqlite") as db:  # pointed at this build, as the test does
            db.executemany("UPDATE meta SET value = ? WHERE key = ?",
                           [(json.dumps(str(fmu)), "fmu"), (json.dumps(sha256_of(fmu)), "fmu_sha256")])
        db.close()
        cli("resume", str(tmp / "killed"), "--workers", "0")
        keep(tmp / "killed", HERE / "resumed", "pareto.csv", "table2.csv", "history.csv")


def old() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu = build_fmu.build(tmp / "halfcar.fmu")
        cli("run", "--fmu", str(fmu), *RUN, "--out", str(tmp / "run"))
        keep(tmp / "run", HERE / "stores" / "finished", "pareto.csv", "run.sqlite", "study.toml")
        kill_when(["run", "--fmu", str(fmu), *RUN, "--out", str(tmp / "killed")], tmp / "killed",
                  "SELECT COUNT(*) FROM evaluations", 40)
        with sqlite3.connect(tmp / "killed" / "run.sqlite") as db:  # the WAL into the file, as it was
            db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        keep(tmp / "killed", HERE / "stores" / "killed", "run.sqlite", "study.toml")
        cli("sensitivity", "--fmu", str(fmu), *SENSITIVITY, "--out", str(tmp / "sensitivity"))
        keep(tmp / "sensitivity", HERE / "sensitivity", *[p.name for p in (tmp / "sensitivity").glob("*.csv")])
        cli("doe", "--fmu", str(fmu), *DOE, "--out", str(tmp / "doe"))
        keep(tmp / "doe", HERE / "doe", *[p.name for p in (tmp / "doe").glob("*.csv")])


if __name__ == "__main__":
    {"today": today, "old": old}[sys.argv[1] if len(sys.argv) > 1 else "today"]()

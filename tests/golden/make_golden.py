"""Writes tests/golden/: the outputs and stores of the code as it was before the package
became layers (commit 58a16ad), so that tests/test_golden.py can hold later code to them.

    .venv/bin/python tests/golden/make_golden.py   (only ever re-run on purpose)
"""
from __future__ import annotations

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


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu = build_fmu.build(tmp / "halfcar.fmu")
        cli("run", "--fmu", str(fmu), *RUN, "--out", str(tmp / "run"))
        keep(tmp / "run", HERE / "run", "pareto.csv", "table2.csv", "history.csv")
        keep(tmp / "run", HERE / "stores" / "finished", "run.sqlite", "study.toml")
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
    main()

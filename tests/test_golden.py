"""Same seed, same answers: the stores of the code before the package became layers
(tests/golden/stores, written by tests/golden/make_golden.py at commit 58a16ad, on a CPU with
AVX-512) still open, resume and report as they did, and a run gives today's golden outputs
(tests/golden/run and resumed, rewritten by that script when the genetic algorithms' tie order
became stable, optimisers/ties.py) on any x86-64 CPU. Across CPUs the last bits differ (numpy's and OpenBLAS's kernels), so the
tables are compared as tables.py says: every number within 1e-9 relative, the same designs in
the same order, the same picks. Byte identity is asserted where it holds, on one machine
(test_store.py: a resumed run against an uninterrupted one)."""
from __future__ import annotations

from contextlib import closing

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from cosim_opt import cli
from cosim_opt.files import sha256_of
from tables import table_differences

GOLDEN = Path(__file__).resolve().parent / "golden"
RUN = ["--generations", "4", "--pop-size", "16", "--seed", "5", "--workers", "0"]

pytestmark = pytest.mark.slow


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
    assert table_differences(tmp_path / "run" / "pareto.csv", GOLDEN / "run" / "pareto.csv") == []
    assert table_differences(tmp_path / "run" / "table2.csv", GOLDEN / "run" / "table2.csv") == []
    assert table_differences(tmp_path / "run" / "history.csv", GOLDEN / "run" / "history.csv", drop=("seconds",)) == []


def test_sensitivity_and_doe_give_the_golden_values(halfcar_fmu, tmp_path):
    assert cli.main(["sensitivity", "--fmu", str(halfcar_fmu), "--method", "morris", "--samples", "4", "--seed", "2",
                     "--workers", "0", "--out", str(tmp_path / "s")]) == 0
    assert table_differences(tmp_path / "s" / "sensitivity.csv", GOLDEN / "sensitivity" / "sensitivity.csv") == []
    assert cli.main(["doe", "--fmu", str(halfcar_fmu), "--method", "lhs", "--samples", "8", "--seed", "3",
                     "--workers", "0", "--out", str(tmp_path / "d")]) == 0
    assert table_differences(tmp_path / "d" / "doe.csv", GOLDEN / "doe" / "doe.csv") == []


def test_a_finished_run_of_the_old_code_reports(halfcar_fmu, tmp_path):
    run_dir = old_store("finished", tmp_path, halfcar_fmu)
    (run_dir / "pareto.csv").unlink()  # the old code's, kept beside its store: written again here
    assert cli.main(["report", str(run_dir)]) == 0
    assert table_differences(run_dir / "pareto.csv", GOLDEN / "stores" / "finished" / "pareto.csv") == []
    assert cli.main(["runs", str(tmp_path)]) == 0


def test_a_killed_run_of_the_old_code_resumes_to_the_golden_front(halfcar_fmu, tmp_path):
    run_dir = old_store("killed", tmp_path, halfcar_fmu)
    assert cli.main(["resume", str(run_dir), "--workers", "0"]) == 0
    # its two generations replayed with pymoo's tie order, the rest with the stable one
    assert table_differences(run_dir / "pareto.csv", GOLDEN / "resumed" / "pareto.csv") == []
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        assert db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 64  # none simulated twice


# another CPU's kernels on this one (PITFALLS): numpy's SIMD held back as on a CPU without AVX2
# (numpy 2.4's names: the old ones, AVX2 and the like, are ignored), so every ufunc and sort runs
# its baseline kernel, and OpenBLAS's for an older CPU, so every matrix product inside the FMU
# (its matrix exponential) rounds otherwise: the objectives move in their 13th to 16th digits,
# and pymoo's quicksort leaves tied crowding distances in another order (optimisers/ties.py).
OTHER_KERNELS = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
                 "OPENBLAS_CORETYPE": "Sandybridge"}


def on_other_kernels(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], check=True, stdout=subprocess.DEVNULL,
                   env={**os.environ, **OTHER_KERNELS})


def test_on_another_cpus_kernels_a_run_and_a_resume_of_the_old_code_give_the_golden_front(halfcar_fmu, tmp_path):
    on_other_kernels("run", "--fmu", str(halfcar_fmu), *RUN, "--out", str(tmp_path / "run"))
    assert table_differences(tmp_path / "run" / "pareto.csv", GOLDEN / "run" / "pareto.csv") == []
    assert table_differences(tmp_path / "run" / "table2.csv", GOLDEN / "run" / "table2.csv") == []
    run_dir = old_store("killed", tmp_path, halfcar_fmu)
    on_other_kernels("resume", str(run_dir), "--workers", "0")
    assert table_differences(run_dir / "pareto.csv", GOLDEN / "resumed" / "pareto.csv") == []
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db, db:
        assert db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0] == 64  # none simulated twice

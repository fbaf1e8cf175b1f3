"""Which parameters matter: Sobol' indices against the Ishigami function's closed form, the
half car's indices stable between seeds, Morris, designs of experiments, failures left out
with a warning, and an analysis that resumes after a kill."""
from __future__ import annotations

from contextlib import closing

import csv
import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from processes import kill_when

FMUS = Path(__file__).resolve().parent / "fmus"
ISHIGAMI = FMUS / "ishigami.toml"


def read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> tuple[list[float], list[float]]:
    """First-order and total Sobol' indices of sin x1 + a sin^2 x2 + b x3^4 sin x1 on [-pi, pi]^3."""
    v1 = 0.5 * (1 + b * math.pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * math.pi**8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    return [v1 / v, v2 / v, 0.0], [(v1 + v13) / v, v2 / v, v13 / v]


def test_the_ishigami_functions_indices_are_found_within_their_confidence_intervals(ishigami_fmu, tmp_path, capsys):
    out = tmp_path / "ishigami"
    assert main(["sensitivity", "--fmu", str(ishigami_fmu), "--study", str(ISHIGAMI), "--method", "sobol",
                 "--samples", "1024", "--seed", "1", "--workers", "0", "--out", str(out)]) == 0
    rows = read(out / "sensitivity.csv")
    assert list(rows[0]) == ["output", "variable", "S1", "S1_conf", "ST", "ST_conf"]
    first, total = ishigami_indices()
    assert (round(first[0], 3), round(first[1], 3), round(total[0], 3), round(total[2], 3)) == (0.314, 0.442, 0.558, 0.244)
    for row, s1, st in zip(rows, first, total):
        assert abs(float(row["S1"]) - s1) <= float(row["S1_conf"]), row
        assert abs(float(row["ST"]) - st) <= float(row["ST_conf"]), row
    assert {p.name for p in out.iterdir()} >= {"sensitivity.csv", "sensitivity_y.png", "main_effects.png",
                                               "report.html", "run.sqlite", "study.toml"}
    assert "Global sensitivity analysis" in (out / "report.html").read_text()
    err = capsys.readouterr().err
    assert "sensitivity sobol:   5120/5120 samples" in err and "ev/s" in err  # the progress line
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:  # every evaluation stored
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations").fetchone() == (5120, 5120)


def test_morris_sees_the_interaction_that_first_order_indices_miss(ishigami_fmu, tmp_path):
    out = tmp_path / "morris"
    assert main(["sensitivity", "--fmu", str(ishigami_fmu), "--study", str(ISHIGAMI), "--method", "morris",
                 "--samples", "100", "--workers", "0", "--out", str(out)]) == 0
    rows = {r["variable"]: r for r in read(out / "sensitivity.csv")}
    assert list(next(iter(rows.values()))) == ["output", "variable", "mu_star", "mu_star_conf", "sigma"]
    # x3 has no first-order effect (S1 = 0) but a strong one through x1: Morris's mu* and sigma show it
    assert float(rows["x3"]["mu_star"]) > 1.0 and float(rows["x3"]["sigma"]) > 1.0
    assert all(float(r["mu_star"]) > 0 for r in rows.values())


def test_the_half_cars_indices_are_stable_between_two_seeds(halfcar_fmu, tmp_path):
    tables = []
    for seed in ("1", "2"):
        out = tmp_path / f"seed{seed}"
        assert main(["sensitivity", "--fmu", str(halfcar_fmu), "--method", "sobol", "--samples", "512",
                     "--seed", seed, "--workers", "2", "--out", str(out)]) == 0
        tables.append({(r["output"], r["variable"]): r for r in read(out / "sensitivity.csv")})
    assert len(tables[0]) == 4 * 6
    for key, a in tables[0].items():
        b = tables[1][key]
        for index in ("S1", "ST"):
            assert abs(float(a[index]) - float(b[index])) <= float(a[f"{index}_conf"]) + float(b[f"{index}_conf"]), key
    # what the README says: the dampers drive the accelerations and the travel
    for output, damper in (("J1", "bf"), ("J2", "br"), ("J3", "bf"), ("J4", "br")):
        top = max((r for (o, _), r in tables[0].items() if o == output), key=lambda r: float(r["ST"]))
        assert top["variable"] == damper


def test_failed_samples_are_left_out_with_their_blocks_and_a_warning(faulty_fmu, tmp_path, capsys):
    # p1, p2 in [0.15, 0.85] simulate; p2 above 0.85 gives NaN outputs: some samples fail, none hang
    text = (FMUS / "faulty.toml").read_text()
    text = text.replace('"p1"\nlow = 0.0\nhigh = 1.0', '"p1"\nlow = 0.15\nhigh = 0.85')
    (tmp_path / "s.toml").write_text(text.replace('"p2"\nlow = 0.0\nhigh = 1.0', '"p2"\nlow = 0.15\nhigh = 0.95'))
    out = tmp_path / "f"
    assert main(["sensitivity", "--fmu", str(faulty_fmu), "--study", str(tmp_path / "s.toml"), "--method", "sobol",
                 "--samples", "64", "--workers", "0", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        failed = db.execute("SELECT COUNT(*) FROM evaluations WHERE status != 'ok'").fetchone()[0]
    assert failed > 0 and f"warning: {failed} samples failed;" in err and "left out of the analysis" in err
    assert len(read(out / "sensitivity.csv")) == 4  # f1, f2 x p1, p2: still analysed


def test_a_killed_analysis_resumes_to_the_same_indices_without_simulating_twice(halfcar_fmu, tmp_path):
    args = ["sensitivity", "--fmu", str(halfcar_fmu), "--method", "sobol", "--samples", "256", "--workers", "0"]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "killed"
    kill_when([*args, "--out", str(out)], out, "SELECT COUNT(*) FROM evaluations", 600)
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        before = db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]
    assert 600 <= before < 2048 and not (out / "sensitivity.csv").exists()
    assert main(["resume", str(out)]) == 0
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations").fetchone() == (2048, 2048)
    assert (out / "sensitivity.csv").read_bytes() == (tmp_path / "whole" / "sensitivity.csv").read_bytes()
    (out / "sensitivity.csv").unlink()
    assert main(["report", str(out)]) == 0  # rebuilt from the store alone
    assert (out / "sensitivity.csv").read_bytes() == (tmp_path / "whole" / "sensitivity.csv").read_bytes()


@pytest.mark.parametrize("method, samples, expected", [("lhs", 50, 50), ("sobol", 32, 32), ("factorial", 64, 64)])
def test_a_design_of_experiments_writes_every_design_with_its_values(halfcar_fmu, tmp_path, method, samples, expected):
    out = tmp_path / method
    assert main(["doe", "--fmu", str(halfcar_fmu), "--method", method, "--samples", str(samples), "--workers", "0",
                 "--out", str(out)]) == 0
    rows = read(out / "doe.csv")
    assert len(rows) == expected and list(rows[0])[:6] == ["kf1", "kr1", "bf", "br", "kf2", "kr2"]
    X = np.array([[float(r[k]) for k in ("kf1", "kr1", "bf", "br", "kf2", "kr2")] for r in rows])
    low, high = np.array([5000, 5000, 500, 500, 50000, 50000]), np.array([15000, 15000, 2000, 2000, 150000, 150000])
    assert np.all(X >= low) and np.all(X <= high) and all(r["status"] == "ok" for r in rows)
    if method == "factorial":  # 2 levels per variable: every corner once
        assert len({tuple(x) for x in X}) == 64 and set(np.unique(X[:, 0])) == {5000.0, 15000.0}
    if method == "lhs":  # one sample in each of the 50 strata of every variable
        strata = np.floor((X - low) / (high - low) * 50).astype(int)
        assert all(len(set(strata[:, j])) == 50 for j in range(6))
    assert (out / "main_effects.png").stat().st_size > 10_000


def test_analysis_mistakes_are_one_message(halfcar_fmu, tmp_path, capsys):
    assert main(["sensitivity", "--fmu", str(halfcar_fmu), "--method", "sobol", "--samples", "1000",
                 "--out", str(tmp_path / "x")]) == 2
    assert "needs a power of 2 (e.g. 512 or 1024)" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_runs_lists_an_analysis_with_its_kind(ishigami_fmu, tmp_path, capsys):
    assert main(["doe", "--fmu", str(ishigami_fmu), "--study", str(ISHIGAMI), "--method", "lhs", "--samples", "8",
                 "--workers", "0", "--out", str(tmp_path / "d")]) == 0
    capsys.readouterr()
    assert main(["runs", str(tmp_path)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if str(tmp_path / "d") in x)
    assert " doe " in line and " finished " in line and "    8" in line


def test_report_of_an_analysis_reads_its_store_without_writing_and_may_write_elsewhere(ishigami_fmu, tmp_path):
    out = tmp_path / "d"
    assert main(["doe", "--fmu", str(ishigami_fmu), "--study", str(ISHIGAMI), "--method", "sobol", "--samples", "8",
                 "--workers", "0", "--out", str(out)]) == 0
    store = (out / "run.sqlite").read_bytes()
    (out / "doe.csv").unlink()
    assert main(["report", str(out)]) == 0
    assert main(["report", str(out), "--out", str(tmp_path / "copy")]) == 0
    assert (out / "run.sqlite").read_bytes() == store  # nor into its journal (it used to set the state)
    assert not (out / "run.sqlite-wal").exists() or (out / "run.sqlite-wal").stat().st_size == 0
    assert (tmp_path / "copy" / "doe.csv").read_bytes() == (out / "doe.csv").read_bytes()
    assert len(read(out / "doe.csv")) == 8

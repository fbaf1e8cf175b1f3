"""examples/fullcar_iso8608.toml on fullcar.fmu: it runs, and what it feeds and measures is
what its comments say. Every call on fullcar.fmu runs in a cosim-opt process of its own:
this session may load halfcar.fmu, and two different PythonFMU FMUs cannot share a process
(PITFALLS)."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "examples" / "fullcar_iso8608.toml"
CORNERS = ("fl", "fr", "rl", "rr")
WHEELBASE_M = 1.2 + 1.4  # the FMU's a + b (SPEC section 10)


@pytest.fixture(scope="module")
def fullcar_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import build_fmu
    return build_fmu.build_fullcar(tmp_path_factory.mktemp("fullcar") / "fullcar.fmu")


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], capture_output=True, text=True,
                          timeout=900)


def test_the_example_optimises_the_full_car(fullcar_fmu: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = cli("run", "--fmu", str(fullcar_fmu), "--study", str(STUDY), "--generations", "3", "--pop-size", "8",
               "--out", str(out))
    assert done.returncode == 0, done.stderr
    with (out / "pareto.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows
    for row in rows:  # the travel objective is the worst corner's peak travel; the front is feasible
        assert float(row["travel"]) == max(float(row[f"rattle_{c}"]) for c in CORNERS)
        assert all(float(row[f"rattle_{c}"]) <= 0.075 and float(row[f"contact_{c}"]) >= 600.0 for c in CORNERS)
        assert 10000.0 <= float(row["k_front"]) <= 40000.0 and 500.0 <= float(row["c_rear"]) <= 4000.0


def test_each_wheel_sees_its_track_and_the_metrics_are_those_of_the_responses(fullcar_fmu: Path,
                                                                               tmp_path: Path) -> None:
    done = cli("simulate", "--fmu", str(fullcar_fmu), "--study", str(STUDY), "--json", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    values = json.loads(done.stdout)
    series = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", names=True)
    t = series["time_s"]
    speed = tomllib.loads(STUDY.read_text())["inputs"][0]["speed_m_s"]
    delay = int(round(WHEELBASE_M / speed / (t[1] - t[0])))  # 0.13 s: 13 samples
    for side in ("l", "r"):  # a rear wheel sees its front wheel's road, a wheelbase later
        front, rear = series[f"zr_f{side}"], series[f"zr_r{side}"]
        assert np.allclose(rear[delay:], front[:-delay], rtol=0.0, atol=1e-9)
        assert not np.allclose(rear[:delay], front[:delay], rtol=0.0, atol=1e-6)  # and no copy of it
    left, right = series["zr_fl"], series["zr_fr"]
    assert abs(np.corrcoef(left, right)[0, 1]) < 0.5  # two separate realisations
    assert 0.005 < np.std(left) < 0.03  # class C: about 15 mm RMS over this band, a few cm at most
    for name in ("dzr_fl", "ddzr_rr"):
        assert np.any(series[name] != 0.0)  # the slope and curvature inputs are fed too
    window = (t >= 1.0 - 1e-9) & (t <= 11.0 + 1e-9)  # the study's window_s, ends included
    assert values["roll"] == pytest.approx(np.sqrt(np.mean(series["roll"][window] ** 2)), rel=1e-8)
    peaks = [np.max(np.abs(series[f"travel_{c}"][window])) for c in CORNERS]
    assert [values["constraints"][f"rattle_{c}"] for c in CORNERS] == pytest.approx(peaks, rel=1e-8)
    assert values["travel"] == pytest.approx(max(peaks), rel=1e-8)

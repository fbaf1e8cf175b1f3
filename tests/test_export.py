"""A chosen design leaves as an SSP parameter set that FMPy reads back, and comes back in
through `simulate --parameters` with the objectives the run found."""
from __future__ import annotations

import csv
import json
import tomllib

import pytest

from cosim_opt.cli import main


@pytest.fixture(scope="module")
def small_run(halfcar_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "16", "--generations", "3",
                 "--seed", "8", "--workers", "0"]) == 0
    with open(out / "pareto.csv", newline="") as f:
        return out, list(csv.DictReader(f))


DESIGN = ("kf1", "kr1", "bf", "br", "kf2", "kr2")


def test_an_exported_design_is_a_valid_ssp_parameter_set_that_reproduces_its_objectives(
        small_run, halfcar_fmu, tmp_path, capsys):
    from fmpy.ssp.ssd import read_ssv
    run, rows = small_run
    assert main(["export", str(run), "--design", "E", "--out", str(tmp_path / "e.ssv")]) == 0
    parameter_set = read_ssv(str(tmp_path / "e.ssv"), validate=True)  # against the SSP schema fmpy ships
    row = next(r for r in rows if "E" in r["label"].split(";"))
    assert {p.name: float(p.value) for p in parameter_set.parameters} == {k: float(row[k]) for k in DESIGN}
    capsys.readouterr()
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--parameters", str(tmp_path / "e.ssv"), "--json",
                 "--out", str(tmp_path / "sim")]) == 0
    values = json.loads(capsys.readouterr().out)
    for name in ("J1", "J2", "J3", "J4"):
        assert values[name] == pytest.approx(float(row[name]), rel=1e-9)


def test_set_is_applied_over_a_parameter_set(small_run, halfcar_fmu, tmp_path, capsys):
    run, rows = small_run
    assert main(["export", str(run), "--design", "0", "--out", str(tmp_path / "first.ssv")]) == 0
    capsys.readouterr()
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--parameters", str(tmp_path / "first.ssv"),
                 "--set", "kf1=10000", "--set", "kr1=10000", "--set", "bf=1000", "--set", "br=1000",
                 "--set", "kf2=100000", "--set", "kr2=100000", "--json", "--out", str(tmp_path / "s")]) == 0
    assert json.loads(capsys.readouterr().out)["J1"] == pytest.approx(26.2486, rel=1e-4)  # the reference again


def test_a_design_as_a_studys_fixed_parameters(small_run, tmp_path):
    run, rows = small_run
    assert main(["export", str(run), "--design", "2", "--out", str(tmp_path / "d.toml")]) == 0
    values = tomllib.loads((tmp_path / "d.toml").read_text())["fixed_parameters"]
    assert values == {k: float(rows[2][k]) for k in DESIGN}


def test_export_mistakes_are_one_message(small_run, tmp_path, capsys):
    run, rows = small_run
    assert main(["export", str(run), "--design", "Q", "--out", str(tmp_path / "q.ssv")]) == 1
    assert "the run's picks are A, B, C, D, E" in capsys.readouterr().err
    assert main(["export", str(run), "--design", "999", "--out", str(tmp_path / "q.ssv")]) == 1
    assert f"pareto.csv has rows 0..{len(rows) - 1}" in capsys.readouterr().err
    assert main(["export", str(run), "--design", "E", "--out", str(tmp_path / "q.json")]) == 1
    assert "give a .ssv" in capsys.readouterr().err


def test_fmucontainer_builds_an_fmu_that_carries_the_design_as_its_start_values(small_run, halfcar_fmu, tmp_path):
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    run, rows = small_run
    shutil.copy(halfcar_fmu, tmp_path / "halfcar.fmu")
    assert main(["export", str(run), "--design", "E", "--out", str(tmp_path / "e.csv")]) == 0
    tool = Path(sys.executable).parent / "fmucontainer"  # fmu-manipulation-toolbox, a test dependency
    done = subprocess.run([str(tool), "-container", "e.csv:0.01", "-fmu-directory", str(tmp_path)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and (tmp_path / "e.fmu").is_file(), done.stdout + done.stderr
    # in a process of its own: a second copy of a PythonFMU library in this test process crashes it
    script = """
import json, sys
import fmpy, numpy as np
t = np.arange(451) * 0.01
bump = lambda tt: np.where(((tt >= 0.5) & (tt <= 0.75)) | ((tt >= 3) & (tt <= 3.25)), 0.04 * (1 - np.cos(8 * np.pi * tt)), 0.0)
road = np.zeros(451, dtype=[(n, float) for n in ("time", "z01", "z02", "dz01", "dz02", "ddz01", "ddz02")])
road["time"] = t
for name, shift in (("z01", 0.0), ("z02", 2.7 / 30)):  # a quadratic across each step, as cosim-opt drives it
    z0, zm = bump(t - shift), bump(t + 0.005 - shift)
    z1 = np.append(z0[1:], z0[-1])
    road[name], road["d" + name], road["dd" + name] = z0, (-3 * z0 + 4 * zm - z1) / 0.01, 4 * (z0 - 2 * zm + z1) / 1e-4
    road["d" + name][-1] = road["dd" + name][-1] = 0.0
r = fmpy.simulate_fmu(sys.argv[1], input=road, stop_time=4.5, step_size=0.01, output_interval=0.01,
                      output=["acc_front", "defl_rear"])
print(json.dumps([float(np.linalg.norm(r["acc_front"])), float(np.linalg.norm(r["defl_rear"]))]))
"""
    simulated = subprocess.run([sys.executable, "-c", script, str(tmp_path / "e.fmu")], capture_output=True,
                               text=True, timeout=300)
    assert simulated.returncode == 0, simulated.stderr
    j1, j4 = json.loads(simulated.stdout.strip().splitlines()[-1])
    row = next(r for r in rows if "E" in r["label"].split(";"))
    assert j1 == pytest.approx(float(row["J1"]), rel=1e-9) and j4 == pytest.approx(float(row["J4"]), rel=1e-9)
    assert j1 != pytest.approx(26.2486, rel=1e-3)  # not the FMU's own start values: the design took effect


def test_a_parameter_set_that_is_not_one_is_refused(halfcar_fmu, tmp_path, capsys):
    (tmp_path / "bad.ssv").write_text("<ssv:ParameterSet xmlns:ssv='nope'/>")
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--parameters", str(tmp_path / "bad.ssv"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not a valid SSP parameter set" in err and "Traceback" not in err

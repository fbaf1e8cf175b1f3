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


# -- hard edges, on a run directory made without simulating: a store holding the study, and
# the pareto.csv that the report writes for a synthetic front ------------------------------
def stored_run(folder, kind: str | None = None):
    """A run directory as `export` sees it: a store with the study, and its pareto.csv."""
    import numpy as np

    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.outputs import report
    from cosim_opt.problem.study import paper_study

    study = paper_study()
    folder.mkdir()
    store = RunStore(folder, create=True)
    store.set_meta(study=study.to_dict(), **({"kind": kind} if kind else {}))
    store.close()
    if kind is None:
        rng = np.random.default_rng(3)
        low, high = study.bounds()
        X = low + rng.random((12, len(low))) * (high - low)
        F = rng.random((12, 4))
        report.write_pareto_csv(folder / "pareto.csv", study, report.Front.of(X, F))
    return folder


def export_error(capsys, *args: str) -> str:
    assert main(["export", *args]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


def test_export_never_writes_inside_a_run_directory(tmp_path, capsys):
    run = stored_run(tmp_path / "run")
    before = (run / "pareto.csv").read_bytes()
    (run / "sub").mkdir()
    for out in (run / "pareto.csv", run / "e.ssv", run / "sub" / "e.toml"):
        err = export_error(capsys, str(run), "--design", "E", "--out", str(out))
        assert f"{run} is a run directory" in err
    assert (run / "pareto.csv").read_bytes() == before and sorted(p.name for p in run.iterdir()) == [
        "pareto.csv", "run.sqlite", "sub"]
    assert main(["export", str(run), "--design", "E", "--out", str(tmp_path / "e.ssv")]) == 0  # outside: fine


def test_the_store_name_export_guards_is_the_stores():
    from cosim_opt.campaigns.store import DATABASE
    from cosim_opt.outputs.export import RUN_STORE
    assert RUN_STORE == DATABASE


def test_an_empty_design_is_refused(tmp_path, capsys):
    run = stored_run(tmp_path / "run")
    for design in ("", "  "):
        err = export_error(capsys, str(run), "--design", design, "--out", str(tmp_path / "e.ssv"))
        assert "--design is empty" in err and "A, B, C, D, E" in err and "0..11" in err
    assert not (tmp_path / "e.ssv").exists()


@pytest.mark.parametrize("damage, says", [
    (lambda text: text.replace("kf1", "kf_1", 1), "has no column kf1"),
    (lambda text: text.replace(text.split("\r\n")[3].split(",")[1], "abc", 1), "row 2 (line 4), column kf1: 'abc'"),
    (lambda text: text[:len(text) // 2], "(truncated?)"),
    (lambda text: text.split("\r\n")[0] + "\r\n", "holds no design"),
    (lambda text: "", "has no column label"),
    (lambda text: text.encode("utf-16"), "not a CSV file"),
])
def test_a_damaged_pareto_csv_is_one_message_naming_the_file_and_the_damage(tmp_path, capsys, damage, says):
    run = stored_run(tmp_path / "run")
    path = run / "pareto.csv"
    damaged = damage(path.read_bytes().decode())
    path.write_bytes(damaged if isinstance(damaged, bytes) else damaged.encode())
    err = export_error(capsys, str(run), "--design", "E", "--out", str(tmp_path / "e.ssv"))
    assert f"{path} is damaged" in err and says in err and f"cosim-opt report {run}" in err


def test_a_missing_pareto_csv_says_how_to_rebuild_it(tmp_path, capsys):
    run = stored_run(tmp_path / "run")
    (run / "pareto.csv").unlink()
    err = export_error(capsys, str(run), "--design", "E", "--out", str(tmp_path / "e.ssv"))
    assert f"cannot read {run / 'pareto.csv'}" in err and f"cosim-opt report {run}" in err


@pytest.mark.parametrize("kind", ["sensitivity", "doe"])
def test_an_analysis_has_no_design_to_export(tmp_path, capsys, kind):
    run = stored_run(tmp_path / kind, kind)
    err = export_error(capsys, str(run), "--design", "E", "--out", str(tmp_path / "e.ssv"))
    assert "export takes a design of an optimisation run" in err and "cosim-opt report" not in err


def test_a_missing_output_folder_is_named_with_what_to_do(tmp_path, capsys):
    run = stored_run(tmp_path / "run")
    out = tmp_path / "no" / "such" / "e.ssv"
    err = export_error(capsys, str(run), "--design", "E", "--out", str(out))
    assert f"the folder {out.parent} does not exist" in err and "create it" in err
    assert ".tmp" not in err and "what was stored is kept" not in err

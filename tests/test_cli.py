"""The command line, run in-process."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_simulate_json_prints_one_object_and_writes_series_and_figure(halfcar_fmu, tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--set", "kf1=12000", "--set", "M=600",
                 "--json", "--out", str(out)]) == 0
    values = json.loads(capsys.readouterr().out)
    assert list(values) == ["J1", "J2", "J3", "J4", "constraints", "feasible", "load_cases"]
    assert values["constraints"] == {} and values["feasible"] is True
    assert values["load_cases"] == {"default": {k: values[k] for k in ("J1", "J2", "J3", "J4")}}
    series = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert len(series) == 451
    assert np.sqrt(np.sum(series["acc_front"] ** 2)) == pytest.approx(values["J1"], rel=1e-9)
    assert (out / "responses.png").stat().st_size > 10_000
    # the settings took effect: the reference design gives another J1
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--json", "--out", str(tmp_path / "ref")]) == 0
    assert json.loads(capsys.readouterr().out)["J1"] == pytest.approx(26.2486, rel=1e-4)


def test_simulate_refuses_unknown_parameters_with_a_suggestion(halfcar_fmu, tmp_path, capsys):
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--set", "kf=1", "--out", str(tmp_path)]) == 2
    assert "has no parameter 'kf' (did you mean" in capsys.readouterr().err


def test_a_study_that_does_not_fit_exits_2_listing_every_problem(halfcar_fmu, tmp_path, capsys):
    text = (ROOT / "examples" / "paper.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('output = "acc_front"', 'output = "acc_fr"').replace('"kr1"', '"kr"'))
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "'acc_fr'" in err and "'kr'" in err and "Traceback" not in err


def test_a_missing_fmu_exits_1_with_one_line(tmp_path, capsys):
    assert main(["run", "--fmu", str(tmp_path / "none.fmu")]) == 1
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_inspect_lists_the_interface(halfcar_fmu, capsys):
    assert main(["inspect", "--fmu", str(halfcar_fmu)]) == 0
    out = capsys.readouterr().out
    assert "FMI 2.0, co-simulation" in out
    assert "kf1" in out and "N/m" in out and "10000" in out and "acc_front" in out and "m/s2" in out


def test_an_iso8608_road_study_runs(halfcar_fmu, tmp_path, capsys):
    text = (ROOT / "examples" / "paper.toml").read_text()
    text = text.replace('kind = "double_bump"', 'kind = "iso8608"\niso_class = "C"\nseed = 7')
    path = tmp_path / "iso.toml"
    path.write_text(text)
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--study", str(path), "--json",
                 "--out", str(tmp_path / "o")]) == 0
    values = json.loads(capsys.readouterr().out)
    assert all(np.isfinite(values[k]) and values[k] > 0 for k in ("J1", "J2", "J3", "J4"))


@pytest.mark.parametrize("value", ["1e3", "2.5", "abc", "0"])
def test_a_count_that_is_not_a_whole_number_of_at_least_one_is_named(value, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--fmu", "car.fmu", "--max-evaluations", value])
    assert e.value.code == 2
    assert f"argument --max-evaluations: must be an integer >= 1, got {value}" in capsys.readouterr().err

"""`cosim-opt simulate` as a campaign (campaigns/simulation.py) under a thin command line, on a
fake FMU: what `--set` and `--parameters` may set (what [fixed_parameters] may), what it says it
wrote, and a stdout that holds the JSON alone whatever the user's code prints."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.fmi.model import Variable
from fakes import FakeModel

STUDY = """name = "fake"
fmu = "fake.fmu"

[simulation]
stop_time_s = 1.0
step_s = 0.1
output_interval_s = 0.1

[[design_variables]]
parameter = "v"
low = 1.0
high = 3.0

[fixed_parameters]
h = 5.0                      # a state's start value, as `export --out a.toml` writes it
"""
MEASURED = """
[[objectives]]
name = "top"
output = "y"
metric = "max"
"""
DERIVED = """
[[objectives]]
name = "twice"
expression = "2 * v"
"""


def variable(name: str, causality: str, start: str | None, *, initial: str | None = None,
             variability: str = "continuous") -> Variable:
    return Variable(name, 0, causality, variability, "Real", None, start, None, None, None, initial)


# y(t) = v + h t, h a state whose start value is settable (initial="exact"); y an output it
# computes; g an output it computes from the start
VARIABLES = {"v": variable("v", "parameter", "2.0", variability="tunable"),
             "h": variable("h", "local", "10.0", initial="exact"),
             "g": variable("g", "local", "0.0", initial="calculated"),
             "y": variable("y", "output", None, initial="calculated")}


def line(t: np.ndarray, values: dict[str, float], outputs: list[str]) -> np.ndarray:
    return np.column_stack([values["v"] + values["h"] * t for _ in outputs]) if outputs else np.empty((len(t), 0))


@pytest.fixture
def runners(monkeypatch) -> list[FakeModel]:
    """Every runner the evaluator opens is a FakeModel of VARIABLES, whatever the FMU's path."""
    opened: list[FakeModel] = []

    def open_runner(path: object, **_: object) -> FakeModel:
        opened.append(FakeModel(VARIABLES, line))
        return opened[-1]

    monkeypatch.setattr("cosim_opt.problem.evaluator.open_runner", open_runner)
    return opened


def study_file(tmp_path: Path, items: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(STUDY + items)
    return path


def simulated_json(capsys, *argv: str) -> dict:
    capsys.readouterr()
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_set_takes_a_states_start_value_as_fixed_parameters_do(runners, tmp_path, capsys):
    study = study_file(tmp_path, MEASURED)
    out = ["--study", str(study), "--out", str(tmp_path / "o")]
    assert simulated_json(capsys, *out)["top"] == pytest.approx(2.0 + 5.0)  # [fixed_parameters] h = 5
    assert simulated_json(capsys, *out, "--set", "h=3")["top"] == pytest.approx(2.0 + 3.0)
    assert runners[-1].simulated[0]["h"] == 3.0


def test_parameters_take_a_states_start_value_too(runners, tmp_path, capsys):
    (tmp_path / "a.ssv").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
        'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="a">'
        '<ssv:Parameters><ssv:Parameter name="h"><ssv:Real value="4"/></ssv:Parameter></ssv:Parameters>'
        '</ssv:ParameterSet>\n')
    study = study_file(tmp_path, MEASURED)
    result = simulated_json(capsys, "--study", str(study), "--parameters", str(tmp_path / "a.ssv"),
                            "--out", str(tmp_path / "o"))
    assert result["top"] == pytest.approx(2.0 + 4.0)


@pytest.mark.parametrize("name, why", [
    ("g", "--set g: 'g' is 'local' in fake.fmu (its initial is 'calculated'), not a parameter or a start value"),
    ("y", "--set y: 'y' is 'output' in fake.fmu (its initial is 'calculated'), not a parameter or a start value"),
    ("w", "--set/--parameters w: fake.fmu has no parameter 'w'")])
def test_set_refuses_what_fixed_parameters_refuse_naming_why(runners, tmp_path, capsys, name, why):
    study = study_file(tmp_path, MEASURED)
    assert main(["simulate", "--study", str(study), "--set", f"{name}=1", "--out", str(tmp_path / "o")]) == 2
    assert why in capsys.readouterr().err
    assert not runners[-1].simulated  # refused before anything runs


def test_a_study_of_derived_objectives_says_it_wrote_no_figure(runners, tmp_path, capsys):
    study = study_file(tmp_path, DERIVED)
    assert main(["simulate", "--study", str(study), "--set", "v=1.5", "--out", str(tmp_path / "o")]) == 0
    said = capsys.readouterr().out
    assert "twice = 3" in said
    assert "figure" not in said and f"time series in {tmp_path / 'o'}/" in said
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["timeseries.csv"]
    assert len(runners[-1].simulated) == 1  # nothing to draw: the reference design is not simulated


def test_a_study_of_measured_objectives_says_it_wrote_the_figure(runners, tmp_path, capsys):
    study = study_file(tmp_path, MEASURED)
    assert main(["simulate", "--study", str(study), "--set", "v=1.5", "--out", str(tmp_path / "o")]) == 0
    assert f"time series and figure in {tmp_path / 'o'}/" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["responses.png", "timeseries.csv"]
    series = np.genfromtxt(tmp_path / "o" / "timeseries.csv", delimiter=",", names=True)
    assert np.allclose(series["y"], 1.5 + 5.0 * series["time_s"])
    # the design once (its responses are those of its evaluation) and the reference design once
    assert [p["v"] for p in runners[-1].simulated] == [1.5, 2.0]


NOISY = '''
import ctypes, os, sys
print("importing noisy")


def total(design, metrics):
    print("computing total")
    sys.stdout.write("more\\n")
    os.write(1, b"straight to descriptor 1\\n")
    ctypes.CDLL(None).printf(b"from C's printf\\n")
    return 2 * design["v"]
'''


def test_json_stdout_holds_the_json_alone_whatever_a_users_function_prints(runners, tmp_path, capfd, monkeypatch):
    (tmp_path / "noisy_total.py").write_text(NOISY)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "noisy_total", raising=False)
    study = study_file(tmp_path, '\n[[objectives]]\nname = "total"\nfunction = "noisy_total:total"\n' + MEASURED)
    assert main(["simulate", "--study", str(study), "--json", "--out", str(tmp_path / "o")]) == 0
    captured = capfd.readouterr()
    assert json.loads(captured.out)["total"] == 4.0
    for noise in ("importing noisy", "computing total", "more", "straight to descriptor 1", "from C's printf"):
        assert noise in captured.err
    assert "noisy_total" in sys.modules  # imported in this test, under the redirection


def test_json_of_a_design_that_fails_is_alone_on_stdout_too(runners, tmp_path, capfd, monkeypatch):
    (tmp_path / "noisy_fail.py").write_text(NOISY.replace('return 2 * design["v"]', 'return "12.5"'))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "noisy_fail", raising=False)
    study = study_file(tmp_path, '\n[[objectives]]\nname = "total"\nfunction = "noisy_fail:total"\n')
    assert main(["simulate", "--study", str(study), "--json", "--out", str(tmp_path / "o")]) == 1
    captured = capfd.readouterr()
    printed = json.loads(captured.out)
    assert printed["total"] is None and printed["feasible"] is False and "12.5" in printed["error"]
    assert "computing total" in captured.err and "the design does not simulate" in captured.err


def test_the_campaign_returns_the_values_and_the_files_it_wrote(runners, tmp_path):
    from cosim_opt.campaigns.simulation import simulate
    from cosim_opt.problem.study_file import load_study
    study = load_study(study_file(tmp_path, MEASURED + DERIVED))
    outcome = simulate(study, "fake.fmu", assignments={"v": 1.5, "h": 2.0}, out=tmp_path / "o")
    assert outcome.objectives == {"top": pytest.approx(1.5 + 2.0), "twice": 3.0}
    assert outcome.feasible and outcome.constraints == {}
    assert outcome.label == "v=1.5, h=2"
    assert [p.name for p in outcome.written] == ["timeseries.csv", "responses.png"]
    assert all(p.parent == tmp_path / "o" and p.exists() for p in outcome.written)
    response = outcome.responses["default"]
    assert np.allclose(response.outputs["y"], 1.5 + 2.0 * response.times)
    assert outcome.as_json() == {"top": outcome.objectives["top"], "twice": 3.0, "constraints": {},
                                 "feasible": True, "load_cases": {"default": {"top": outcome.objectives["top"]}}}


@pytest.mark.slow
def test_set_takes_a_states_start_value_in_a_native_fmu(tmp_path, capsys):
    """The same on a compiled FMU: a drop height h (a state, initial="exact"), fixed in the study as
    `export --out a.toml` writes it, set again by --set; z is largest at t = 0: h / n."""
    from native_fmus import build_native_fmu
    from test_discrete import DISCRETE_XML, FMUS
    fmu = build_native_fmu(FMUS / "discrete_fmi2.c", DISCRETE_XML, "discrete", tmp_path / "discrete.fmu")
    study = tmp_path / "drop.toml"
    study.write_text('name = "drop"\n\n[simulation]\nstop_time_s = 0.1\nstep_s = 0.01\noutput_interval_s = 0.01\n\n'
                     '[[design_variables]]\nparameter = "n"\ntype = "integer"\nlow = 1\nhigh = 4\n\n'
                     '[fixed_parameters]\nh = 8.0\n\n[[objectives]]\nname = "J2"\noutput = "z"\nmetric = "max"\n')
    base = ["--fmu", str(fmu), "--study", str(study), "--out", str(tmp_path / "o")]
    assert simulated_json(capsys, *base)["J2"] == 8.0 / 2
    assert simulated_json(capsys, *base, "--set", "h=6")["J2"] == 6.0 / 2

"""`inspect --skeleton`: a study that runs unchanged on any FMU it can describe.

The fast tests give the skeleton a made-up model description with every awkward variable a
third-party FMU may have and check the study against the same FMU checks a run makes; the
slow ones write the skeleton of each test FMU (and the vehicles) and simulate it, each in a
process of its own (two different PythonFMU FMUs cannot share one: PITFALLS)."""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim_opt.errors import CosimOptError
from cosim_opt.fmi.runner import Variable, describe_fmu, read_variables
from cosim_opt.problem import signals
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.signal_checks import input_problems
from cosim_opt.problem.fmu_checks import SIGNAL_TYPES, fmu_problems
from cosim_opt.problem.names import is_file_name
from cosim_opt.problem.skeleton import study_skeleton
from cosim_opt.problem.study_file import study_from_dict

ROOT = Path(__file__).resolve().parents[1]


def var(name: str, causality: str, type: str = "Real", variability: str = "continuous", start: str | None = None,
        min: str | None = None, max: str | None = None, unit: str | None = None,
        description: str | None = None) -> Variable:
    return Variable(name, 0, causality, variability, type, unit, start, min, max, description)


AWKWARD = [
    var("k", "parameter", variability="tunable", start="1000", max="1200", unit="N/m"),  # max cuts +50 %
    var("offset", "parameter", variability="fixed", start="0", min="-0.5", max="0.5"),  # 0: the declared range
    var("x_0", "parameter", variability="fixed", start="0"),  # 0 and no range: nothing to vary it in
    var("gain", "parameter", type="Float32", variability="tunable", start="-2"),  # FMI 3; negative
    var("pi", "parameter", variability="constant", start="3.14159"),
    var("n_teeth", "parameter", type="Integer", variability="tunable", start="12"),
    var("size", "structuralParameter", type="UInt64", variability="fixed", start="3"),
    var("mass_total", "calculatedParameter", variability="fixed", start="80"),
    var("u", "input", start="2.5", description='force "u",\nin N'),
    var("on", "input", type="Boolean", start="true"),
    var("y", "output", unit="m"),
    var("der(y)", "output"),  # a Modelica name: quotes and brackets must survive TOML
    var("count", "output", type="Int32"),
    var("state", "local"),
]
FAKE = SimpleNamespace(modelName="My car (v2.1)", fmiVersion="3.0",
                       defaultExperiment=SimpleNamespace(startTime="0", stopTime="1.0", stepSize="0.3"),
                       coSimulation=SimpleNamespace(fixedInternalStepSize=None))


def skeleton(variables: list[Variable], md: SimpleNamespace = FAKE) -> tuple[str, dict[str, Variable]]:
    by_name = {v.name: v for v in variables}
    return study_skeleton("/models/my car.fmu", md, by_name), by_name


def test_the_skeleton_of_an_awkward_fmu_passes_the_checks_of_a_run() -> None:
    text, variables = skeleton(AWKWARD)
    study = study_from_dict(tomllib.loads(text), source="skeleton.toml", text=text)
    assert consistency_problems(study) == [] and fmu_problems(study, variables) == []
    assert is_file_name(study.name) and study.fmu == "/models/my car.fmu"
    # design variables: settable Real/Float parameters with a range, inside their declared limits
    bounds = {d.parameter: (d.low, d.high) for d in study.design_variables}
    assert bounds == {"k": (500.0, 1200.0), "offset": (-0.5, 0.5), "gain": (-3.0, -1.0)}
    assert "# x_0: start value 0 and no declared min and max" in text
    # objectives: the Real/Float outputs only, each by its own name
    assert [(o.name, o.output) for o in study.objectives] == [("y", "y"), ("der(y)", "der(y)")]
    # inputs: a constant at its start value for each Real/Float input; the Boolean one keeps its own
    assert [(i.input, i.signal, i.value) for i in study.inputs] == [("u", "constant", 2.5)]
    assert "# on (Boolean) keeps its start value" in text


def test_the_time_grid_is_a_whole_number_of_steps_that_fit_the_fmu() -> None:
    text, _ = skeleton(AWKWARD)
    sim = tomllib.loads(text)["simulation"]
    steps = sim["stop_time_s"] / sim["step_s"]
    assert sim["stop_time_s"] >= 1.0 and abs(steps - round(steps)) < 1e-9 and sim["output_interval_s"] == 0.3
    fixed = SimpleNamespace(**{**vars(FAKE), "coSimulation": SimpleNamespace(fixedInternalStepSize=0.007)})
    text, _ = skeleton(AWKWARD, fixed)  # 0.3 s is no whole multiple of the FMU's 7 ms internal step
    assert tomllib.loads(text)["simulation"]["step_s"] == 0.007
    fits = SimpleNamespace(**{**vars(FAKE), "coSimulation": SimpleNamespace(fixedInternalStepSize=0.004)})
    assert tomllib.loads(skeleton(AWKWARD, fits)[0])["simulation"]["step_s"] == 0.3  # 75 internal steps
    bare = SimpleNamespace(**{**vars(FAKE), "defaultExperiment": None})
    assert tomllib.loads(skeleton(AWKWARD, bare)[0])["simulation"] == {
        "stop_time_s": 10.0, "step_s": 0.01, "output_interval_s": 0.01}


def test_every_signal_hint_is_a_signal_that_loads() -> None:
    text, _ = skeleton(AWKWARD)
    hints = [tomllib.loads(f"hint = {line.lstrip('# ')}")["hint"] for line in text.splitlines()
             if line.startswith("#   {")]
    assert {h["signal"] for h in hints} == set(signals.SETTINGS) - {"constant"}
    for hint in hints:
        inp = signals.Input(**hint)
        assert input_problems(inp) == [], hint


def test_an_fmu_without_inputs_gets_none_and_one_without_outputs_is_measured_by_its_locals() -> None:
    no_inputs = [v for v in AWKWARD if v.causality != "input"]
    study = study_from_dict(tomllib.loads(skeleton(no_inputs)[0]))
    assert study.inputs == () and study.road is None
    locals_only = [v for v in AWKWARD if v.causality not in ("input", "output")]
    study = study_from_dict(tomllib.loads(skeleton(locals_only)[0]))
    assert [o.output for o in study.objectives] == ["state"]


def test_an_fmu_that_cannot_be_optimised_is_refused_saying_why() -> None:
    measured = [var("y", "output")]
    with pytest.raises(CosimOptError, match="no tunable or fixed Real parameter with a range"):
        skeleton([var("x_0", "parameter", variability="fixed", start="0"), *measured])
    with pytest.raises(CosimOptError, match="no Real/Float output or local"):
        skeleton([var("k", "parameter", variability="tunable", start="1"), var("n", "output", type="Int32")])


# -- every test FMU and both vehicles: the skeleton simulates ------------------------------
def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_opt.cli", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def oscillator_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from conftest import python_fmu
    return python_fmu(tmp_path_factory, "oscillator", "oscillator_slave.py", "fmu_xml.py")


@pytest.fixture(scope="module")
def fullcar_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import build_fmu
    return build_fmu.build_fullcar(tmp_path_factory.mktemp("fullcar") / "fullcar.fmu")


@pytest.mark.slow
@pytest.mark.parametrize("fixture", ["halfcar_fmu", "fullcar_fmu", "quartercar_fmu", "quartercar3_fmu",
                                     "oscillator_fmu"])
def test_the_skeleton_of_each_fmu_simulates_unchanged(fixture: str, request: pytest.FixtureRequest,
                                                      tmp_path: Path) -> None:
    fmu: Path = request.getfixturevalue(fixture)
    written = cli("inspect", "--fmu", str(fmu), "--skeleton")
    assert written.returncode == 0, written.stderr
    path = tmp_path / "skeleton.toml"
    path.write_text(written.stdout)
    simulated = cli("simulate", "--study", str(path), "--json", "--out", str(tmp_path / "out"))
    assert simulated.returncode == 0, simulated.stderr
    values = json.loads(simulated.stdout)
    variables = read_variables(describe_fmu(fmu))
    real_outputs = [n for n, v in variables.items() if v.causality == "output" and v.type in SIGNAL_TYPES]
    assert values["feasible"] and all(isinstance(values[n], float) for n in real_outputs)

"""Hard edges of values (issue 29): a number that its FMI type cannot hold, a seed numpy refuses,
a signal that is no finite number or too wide for a Float32 input, and what a signal loses on
the time grid, each said before anything runs and naming what is wrong."""
from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.errors import FmuError, StudyError
from cosim_opt.fmi.model import Variable
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.fmu_checks import fmu_problems
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.signals import Input, Road
from cosim_opt.problem.study import DesignVariable, Simulation, Study, paper_study
from cosim_opt.problem.study_file import study_from_dict
from fakes import FakeModel

FMUS = Path(__file__).parent / "fmus"


def variable(name: str, type: str = "Real", causality: str = "parameter", *, items: tuple[int, ...] = (),
             low: str | None = None, high: str | None = None) -> Variable:
    return Variable(name, 0, causality, "fixed" if causality == "parameter" else "continuous", type, None, "1",
                    low, high, None, "exact", items)


INTEGERS = ("Integer", "Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32", "UInt64")
VARIABLES = {**{t.lower(): variable(t.lower(), t) for t in INTEGERS},
             "f32": variable("f32", "Float32"), "mode": variable("mode", "Enumeration", items=(1, 2, 5)),
             "e": variable("e", low="0", high="1"), "y": variable("y", causality="output"),
             "u": variable("u", "Float32", "input"), "w": variable("w", "Float64", "input")}


def study_with(*dvs: DesignVariable, fixed: dict[str, float] | None = None, inputs: tuple[Input, ...] = (),
               simulation: Simulation | None = None) -> Study:
    return dataclasses.replace(paper_study(), road=None, inputs=inputs, fixed_parameters=fixed or {},
                               design_variables=dvs or (DesignVariable("e", 0.0, 1.0),),
                               objectives=(Objective("J", "y", "rms"),), simulation=simulation or Simulation())


def problems_of(study: Study) -> list[str]:
    return consistency_problems(study) + fmu_problems(study, VARIABLES, fmu_name="m.fmu")


# 1. integers do not wrap --------------------------------------------------------------------
@pytest.mark.parametrize("fmi_type, low, high", [
    ("Integer", -2**31, 2**31 - 1), ("Int8", -128, 127), ("Int16", -2**15, 2**15 - 1), ("Int32", -2**31, 2**31 - 1),
    ("Int64", -2**63, 2**63 - 1), ("UInt8", 0, 255), ("UInt16", 0, 2**16 - 1), ("UInt32", 0, 2**32 - 1),
    ("UInt64", 0, 2**64 - 1)])
def test_a_fixed_integer_beyond_its_fmi_type_is_refused_naming_the_range(fmi_type, low, high):
    name = fmi_type.lower()
    ends = [low, high] if high < 2**53 else [low]  # 2**63 - 1 is no float64: the nearest, 2.0**63, is beyond
    assert problems_of(study_with(fixed={name: float(low)})) == []
    assert all(problems_of(study_with(fixed={name: float(end)})) == [] for end in ends)
    below = float(low - 1) if float(low - 1) < low else 2.0 * low
    for value in (below, float(high + 1)):
        problems = problems_of(study_with(fixed={name: value}))
        assert len(problems) == 1 and problems[0].startswith(f"fixed parameter {name} = {value!r}: it is "), problems
        assert f"{low}..{high}" in problems[0], problems


def test_an_integer_design_variable_reaching_beyond_int32_is_refused_with_its_bound():
    problems = problems_of(study_with(DesignVariable("integer", 0, 1e12, type="integer")))
    assert problems == ["design variable integer: high = 1000000000000.0: it is Integer (32 bits) in m.fmu, "
                        "which holds -2147483648..2147483647"]
    assert problems_of(study_with(DesignVariable("uint8", -1, 3, type="integer"))) == [
        "design variable uint8: low = -1: it is UInt8 in m.fmu, which holds 0..255"]


def test_a_float32_parameter_takes_no_value_it_would_overflow_to_infinity():
    assert problems_of(study_with(fixed={"f32": 3e38})) == []
    assert problems_of(study_with(fixed={"f32": -1e39})) == [
        "fixed parameter f32 = -1e+39: it is Float32 in m.fmu, which holds ±3.40282e+38"]


def test_a_fixed_enumeration_value_must_be_one_of_its_items():
    assert problems_of(study_with(fixed={"mode": 5.0})) == []
    assert problems_of(study_with(fixed={"mode": 3.0})) == [
        "fixed parameter mode = 3.0: it is no item of its enumeration in m.fmu (its items: 1, 2, 5)"]


def test_the_setter_refuses_a_value_its_ctypes_array_would_wrap():
    from cosim_opt.fmi.runner import FmuRunner
    runner = object.__new__(FmuRunner)  # no FMU: only what setting start values reads
    runner.fmi3, runner.path = False, Path("m.fmu")
    runner.variables = {"n": Variable("n", 0, "parameter", "fixed", "Integer", None, None, None, None, None),
                        "mode": Variable("mode", 1, "parameter", "fixed", "Enumeration", None, None, None, None, None)}
    calls = []
    setter = lambda refs, values: calls.append(values)  # noqa: E731
    fmu = type("Instance", (), {"setInteger": staticmethod(setter)})()
    runner.set_start_values(fmu, {"n": 2**31 - 1, "mode": -2**31})
    assert calls == [[2**31 - 1, -2**31]]
    for value in (4294967299.0, -2**31 - 1.0):
        with pytest.raises(FmuError, match=rf"n = {value!r}: it is Integer \(32 bits\) in m.fmu, which holds "):
            runner.set_start_values(fmu, {"n": value})
    with pytest.raises(FmuError, match="mode = 4294967296.0: it is Integer"):  # an FMI 2 enumeration: a C int
        runner.set_start_values(fmu, {"mode": 2.0**32})
    assert len(calls) == 1


# 11. a seed numpy refuses ---------------------------------------------------------------------
ISO_INPUT = """
[[inputs]]
input = "w"
signal = "iso8608"
iso_class = "C"
speed_m_s = 20.0
seed = -1
"""


def study_text(extra: str) -> str:
    return 'name = "edges"\n' + extra + """
[[design_variables]]
parameter = "e"
low = 0.0
high = 1.0

[[objectives]]
name = "J"
output = "y"
"""


def test_a_negative_iso8608_seed_is_refused_at_load_naming_its_line():
    text = study_text(ISO_INPUT)
    with pytest.raises(StudyError) as e:
        study_from_dict(tomllib.loads(text), source="s.toml", text=text)
    assert e.value.problems == ["s.toml (line 4): [[inputs]]: input 'w' (iso8608): seed = -1 must be a whole number "
                                ">= 0 (numpy's random generator takes no negative seed)"]
    road = Road("w", kind="iso8608", seed=-1)
    assert "road.seed = -1 must be a whole number >= 0" in "\n".join(
        consistency_problems(dataclasses.replace(study_with(), road=road)))


# 12. a signal that is no finite number is named, not the FMU ---------------------------------
@pytest.mark.parametrize("speed, expected", [
    (1e12, "input 'w' (iso8608): at speed_m_s = 1e+12 the communication step (step_s = 0.01) resolves no wavelength "
           "shorter than 2e+10 m, longer than the ISO 8608 band's longest (90.9 m): lower speed_m_s or step_s"),
    (1e-9, "input 'w' (iso8608): the road is only 4.5e-09 m long (speed_m_s × stop_time_s = 1e-09 × 4.5), not longer "
           "than the shortest wavelength it can be drawn with (0.353 m, the ISO 8608 band and step_s): no harmonic "
           "fits on it; raise speed_m_s or give a longer length_m"),
])
def test_an_iso8608_road_with_no_harmonic_on_the_grid_is_refused_before_it_runs(speed, expected):
    road = Input("w", "iso8608", iso_class="C", speed_m_s=speed)
    assert consistency_problems(study_with(inputs=(road,))) == [expected]
    from cosim_opt.problem.signals import fmu_inputs
    t = np.arange(451) * 0.01
    with np.errstate(invalid="ignore"):  # what the check spares the FMU: NaN heights
        assert np.isnan(fmu_inputs([road], [0.0], 4.5, 0.01, t)[0]["w"]).all()


def test_a_crawl_over_a_road_of_given_length_has_heights_to_feed():
    from cosim_opt.problem.signals import fmu_inputs
    crawl = Input("w", "iso8608", iso_class="C", speed_m_s=1e-9, length_m=100.0)
    assert consistency_problems(study_with(inputs=(crawl,))) == []
    values, rates = fmu_inputs([crawl], [0.0], 4.5, 0.01, np.arange(451) * 0.01)
    assert np.isfinite(values["w"]).all() and all(np.isfinite(r).all() for r in rates["w"])


def test_a_sine_too_wide_for_a_float32_input_is_named_at_load():
    sine = Input("u", "sine", amplitude=1e39, frequency_hz=1.0)
    problems = problems_of(study_with(inputs=(sine,)))
    # 1e39 sin(2 pi t) first passes Float32's largest, 3.4e38, at the grid's t = 0.06 s
    assert problems == ["input 'u' (sine): its value for 'u' reaches 3.68125e+38 at t = 0.06 s, beyond the "
                        "±3.40282e+38 of that Float32 input"]
    assert problems_of(study_with(inputs=(dataclasses.replace(sine, input="w"),))) == []  # a Float64 input holds it


def test_a_sine_whose_derivatives_overflow_is_named_at_load():
    sine = Input("w", "sine", amplitude=1e306, frequency_hz=1e3)
    problems = problems_of(study_with(inputs=(sine,), simulation=Simulation(1.0, 1e-4, 1e-4)))
    assert problems == ["input 'w' (sine): its derivative (sent with its value) for 'w' is inf at t = 0 s, "
                        "no finite number: check its settings"]


def test_a_csv_signal_beyond_float32_fails_the_design_naming_the_signal_before_the_fmu_runs(tmp_path):
    (tmp_path / "u.csv").write_text("time,u\n0,0\n1,1e39\n")
    study = study_with(inputs=(Input("u", "csv", csv_path=str(tmp_path / "u.csv")),),
                       simulation=Simulation(1.0, 0.1, 0.1))
    evaluator = Evaluator(study, FakeModel(VARIABLES))  # never simulates: the inputs are computed before
    evaluation = evaluator.evaluate(np.array([0.5]))
    assert evaluation.status == "failed"  # the table ramps to 1e39 over 1 s: at 0.4 s it is 4e38, past 3.4e38
    assert evaluation.error == ("input 'u' (csv): its value for 'u' reaches 4e+38 at t = 0.4 s, beyond the "
                                "±3.40282e+38 of that Float32 input")


# warnings: what a signal loses on the time grid -----------------------------------------------
WARNED = """
[simulation]
stop_time_s = 4.5
step_s = 0.01
output_interval_s = 0.01

[[inputs]]
input = "u"
signal = "sine"
amplitude = 1.0
frequency_hz = 100.0

[[inputs]]
input = "v"
signal = "step"
before = 0.0
after = 1.0
time_s = 5.0

[[inputs]]
input = "w"
signal = "iso8608"
iso_class = "C"
speed_m_s = 20.0
length_m = 50.0

[[inputs]]
input = "x"
signal = "chirp"
amplitude = 1.0
f0_hz = 1.0
f1_hz = 60.0
"""


def test_a_signal_the_grid_aliases_or_cuts_off_is_warned_of_before_a_run(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(study_text(WARNED))
    assert main(["simulate", "--study", str(tmp_path / "s.toml"), "--fmu", str(tmp_path / "none.fmu")]) != 0
    err = capsys.readouterr().err.splitlines()
    warnings = [line for line in err if line.startswith("warning: ")]
    assert warnings == [
        "warning: input 'u' (sine): it reaches 100 Hz, at or above the Nyquist frequency of the communication step, "
        "1 / (2 step_s) = 50 Hz: the FMU sees it aliased to a lower frequency (at a multiple of 100 Hz, as a "
        "constant); shorten step_s below 0.005 s",
        "warning: input 'v' (step): time_s = 5 is after stop_time_s = 4.5: the FMU only ever sees before = 0",
        "warning: input 'w' (iso8608): length_m = 50 is shorter than the distance travelled, speed_m_s × "
        "stop_time_s = 90 m: the wheels run past the end of the road it describes; leave length_m out or give "
        "at least 90",
        "warning: input 'x' (chirp): it reaches 60 Hz, at or above the Nyquist frequency of the communication "
        "step, 1 / (2 step_s) = 50 Hz: the FMU sees it aliased to a lower frequency (at a multiple of 100 Hz, as "
        "a constant); shorten step_s below 0.00833333 s"]
    assert "none.fmu" in err[-1]  # then the study's own problem, as before


def test_the_same_signals_within_the_grid_are_not_warned_of(tmp_path, capsys):
    within = (WARNED.replace("100.0", "49.0").replace("time_s = 5.0", "time_s = 4.4")
              .replace("length_m = 50.0", "length_m = 90.0").replace("f1_hz = 60.0", "f1_hz = 60.0\nduration_s = 9.0"))
    (tmp_path / "s.toml").write_text(study_text(within))  # the chirp reaches 30.5 Hz by the stop time
    assert main(["simulate", "--study", str(tmp_path / "s.toml"), "--fmu", str(tmp_path / "none.fmu")]) != 0
    assert "warning" not in capsys.readouterr().err


# --set is checked as the study's fixed parameters are --------------------------------------------
@pytest.fixture(scope="module")
def bounded_fmu(tmp_path_factory) -> Path:
    """tests/test_discrete.py's dropped ball, its Integer n declared within 1..4, its drop height h below 20."""
    from native_fmus import build_native_fmu
    from test_discrete import DISCRETE_XML
    xml = DISCRETE_XML.replace('<Integer start="2"/>', '<Integer start="2" min="1" max="4"/>').replace(
        '<Real start="10"/>', '<Real start="10" max="20"/>')
    return build_native_fmu(FMUS / "discrete_fmi2.c", xml, "discrete", tmp_path_factory.mktemp("bounded") / "d.fmu")


@pytest.mark.slow
def test_simulate_set_refuses_what_the_fmu_cannot_take_instead_of_wrapping_it(bounded_fmu, tmp_path, capsys):
    from test_discrete import DISCRETE_STUDY
    (tmp_path / "drop.toml").write_text(DISCRETE_STUDY)
    base = ["simulate", "--fmu", str(bounded_fmu), "--study", str(tmp_path / "drop.toml"), "--out", str(tmp_path / "o")]
    capsys.readouterr()
    assert main([*base, "--json", "--set", "n=3"]) == 0
    assert json.loads(capsys.readouterr().out)["J1"] == 3.0  # y = n * 1 * 1, as the FMU received it
    assert main([*base, "--set", "n=4294967299", "--set", "h=25", "--set", "mode=4", "--set", "doubled=1"]) == 2
    err = capsys.readouterr().err
    assert "--set n = 4294967299.0: it is Integer (32 bits) in d.fmu, which holds -2147483648..2147483647" in err
    assert "--set n = 4294967299.0 is above its declared max 4" in err
    assert "--set h = 25.0 is above its declared max 20" in err
    assert "--set mode = 4.0: it is no item of its enumeration in d.fmu (its items: 1, 2, 3)" in err
    assert "doubled" not in err


@pytest.mark.slow
def test_a_float32_input_fed_beyond_its_range_is_refused_naming_the_signal_not_the_fmu(tmp_path):
    from native_fmus import build_native_fmu, stop3_xml
    fmu = build_native_fmu(FMUS / "stop_fmi3.c", stop3_xml(), "stop3", tmp_path / "stop3.fmu")
    study = study_from_dict({  # u_seen: the FMI 3 FMU's Float32 input u as it received it
        "name": "f32", "simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01},
        "inputs": [{"input": "u", "signal": "sine", "amplitude": 1e39, "frequency_hz": 1.0}],
        "design_variables": [{"parameter": "t_stop", "low": 2.0, "high": 3.0}],
        "objectives": [{"name": "f", "output": "u_seen", "metric": "peak"}]})
    with pytest.raises(StudyError) as e:
        Evaluator.open(study, fmu)
    assert e.value.problems == ["input 'u' (sine): its value for 'u' reaches 3.68125e+38 at t = 0.06 s, beyond the "
                                "±3.40282e+38 of that Float32 input"]
    within = dataclasses.replace(study, inputs=(dataclasses.replace(study.inputs[0], amplitude=3e38),))
    with Evaluator.open(within, fmu) as evaluator:
        assert evaluator.evaluate(np.array([2.0])).f[0] == pytest.approx(3e38, rel=1e-3)

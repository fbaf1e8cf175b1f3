"""Input signals ([[inputs]]): each signal's values and derivatives, [road] as the signals it
means, the study syntax and its errors, and FMUs fed (or not) by them."""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from cosim_opt.cli import main
from cosim_opt.errors import StudyError
from cosim_opt.problem import signals
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.roads import double_bump, iso8608_profile
from cosim_opt.problem.fmu_checks import file_problems
from cosim_opt.problem.signals import Input, Road, analytic, fmu_inputs, road_signals
from cosim_opt.problem.study_file import load_study, study_from_dict, write_study

ROOT = Path(__file__).resolve().parents[1]
QUARTER = (ROOT / "tests" / "fmus" / "quartercar.toml").read_text()
T = np.linspace(0.0, 4.0, 4001)


def numerical_derivatives(f, t: np.ndarray, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    return (f(t + h) - f(t - h)) / (2 * h), (f(t + h) - 2 * f(t) + f(t - h)) / h**2


@pytest.mark.parametrize("inp", [
    Input("u", "sine", amplitude=2.0, frequency_hz=0.5, offset=0.3, phase_rad=0.7),
    Input("u", "chirp", amplitude=1.5, f0_hz=0.5, f1_hz=3.0, duration_s=3.0),
    Input("u", "chirp", amplitude=1.0, f0_hz=4.0, f1_hz=1.0, phase_rad=1.0),
])
def test_analytic_derivatives_match_numerical_ones(inp):
    value = lambda t: analytic(inp, t, 4.0)[0]  # noqa: E731
    _, slope, curvature = analytic(inp, T, 4.0)
    inside = np.abs(T - (inp.duration_s or 4.0)) > 1e-3  # the chirp's sweep ends: a kink in the frequency
    d1, d2 = numerical_derivatives(value, T)
    scale = np.max(np.abs(slope))
    np.testing.assert_allclose(slope[inside], d1[inside], atol=1e-6 * scale)
    np.testing.assert_allclose(curvature[inside], d2[inside], atol=1e-3 * np.max(np.abs(curvature)))


def test_sine_and_chirp_follow_their_formulas():
    sine = analytic(Input("u", "sine", amplitude=2.0, frequency_hz=0.5, offset=0.3, phase_rad=0.7), T, 4.0)[0]
    np.testing.assert_allclose(sine, 0.3 + 2.0 * np.sin(np.pi * T + 0.7), atol=1e-14)
    # a linear sweep from 0.5 to 3 Hz over 3 s, then 3 Hz on: its zero crossings come ever closer
    chirp = analytic(Input("u", "chirp", amplitude=1.0, f0_hz=0.5, f1_hz=3.0, duration_s=3.0), T, 4.0)[0]
    during = T <= 3.0
    np.testing.assert_allclose(chirp[during], np.sin(2 * np.pi * (0.5 * T + (2.5 / 3.0) * T**2 / 2))[during],
                               atol=1e-12)
    after = T[~during]
    np.testing.assert_allclose(chirp[~during], np.sin(2 * np.pi * (0.5 * 3 + 2.5 * 3 / 2 + 3.0 * (after - 3))),
                               atol=1e-9)


def test_constant_and_step():
    value, slope, curvature = analytic(Input("u", "constant", value=4.2), T, 4.0)
    assert np.all(value == 4.2) and not slope.any() and not curvature.any()
    value, slope, _ = analytic(Input("u", "step", before=1.0, after=-2.0, time_s=1.5), T, 4.0)
    assert np.all(value[T < 1.5] == 1.0) and np.all(value[T >= 1.5] == -2.0) and not slope.any()


def test_a_signal_reaches_the_fmu_as_values_ramps_and_derivatives():
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)
    sine = Input("u", "sine", amplitude=2.0, frequency_hz=0.5)
    values, rates = fmu_inputs([sine, dataclasses.replace(sine, input="w", rate_input="dw", curvature_input="ddw"),
                                dataclasses.replace(sine, input="r", rate_input="dr")], [0.0] * 3, 2.0, 0.01, t)
    assert list(values) == ["u", "w", "dw", "ddw", "r", "dr"] and list(rates) == ["u"]
    ramp, slope, curvature = rates["u"]
    np.testing.assert_allclose(values["u"][:-1] + 0.01 * ramp[:-1], values["u"][1:], atol=1e-15)  # to the next
    np.testing.assert_allclose(slope, 2.0 * np.pi * np.cos(np.pi * t), atol=1e-12)
    np.testing.assert_allclose(curvature, -2.0 * np.pi**2 * np.sin(np.pi * t), atol=1e-12)
    np.testing.assert_array_equal(values["dw"], slope)
    np.testing.assert_array_equal(values["ddw"], curvature)
    np.testing.assert_array_equal(values["dr"], ramp)


def test_a_road_signal_is_the_double_bump_delayed_by_its_position():
    t = np.arange(0.0, 4.5 + 1e-9, 0.01)
    wheel = Input("z", "road", amplitude=0.08, speed_m_s=30.0, position_m=2.7)
    values, rates = fmu_inputs([wheel], [2.7], 4.5, 0.01, t)
    delayed = lambda tt: double_bump(tt - 0.09, 0.08)  # noqa: E731
    np.testing.assert_allclose(values["z"], delayed(t), atol=1e-16)
    # sampled: the quadratic through each step's start, middle and end
    mid, end = delayed(t + 0.005), np.append(delayed(t)[1:], delayed(t)[-1])
    np.testing.assert_allclose(rates["z"][1][:-1], ((-3 * delayed(t) + 4 * mid - end) / 0.01)[:-1], atol=1e-12)


def test_the_papers_road_means_the_same_signals_as_before(tmp_path):
    """Today's [road] (double bump, rear wheel a + b behind) and the road signals it expands into
    give the inputs the road always gave, written out here as the paper's formula."""
    study = load_study(ROOT / "examples" / "paper.toml")
    front, rear = road_signals(study.road)
    assert (front.input, front.rate_input, front.curvature_input) == ("z01", "dz01", "ddz01")
    assert (rear.input, rear.position_parameters) == ("z02", ("a", "b"))
    t = np.arange(451) * 0.01
    wheelbase = 1.2 + 1.5
    values, rates = fmu_inputs([front, rear], [0.0, wheelbase], 4.5, 0.01, t)
    assert rates == {}
    for name, delay in (("z01", 0.0), ("z02", wheelbase / 30.0)):
        z0, zm = double_bump(t - delay, 0.08), double_bump(t + 0.005 - delay, 0.08)
        z1 = np.append(z0[1:], z0[-1])
        np.testing.assert_array_equal(values[name], z0)
        np.testing.assert_allclose(values["d" + name][:-1], ((-3 * z0 + 4 * zm - z1) / 0.01)[:-1], atol=1e-12)
        np.testing.assert_allclose(values["dd" + name][:-1], (4 * (z0 - 2 * zm + z1) / 1e-4)[:-1], atol=1e-9)


def test_wheels_on_one_track_see_one_random_road_and_the_tracks_differ():
    t = np.arange(0.0, 1.5 + 1e-9, 0.01)
    left = Input("fl", "iso8608", iso_class="C", speed_m_s=20.0, seed=4, track="left")
    wheels = [left, dataclasses.replace(left, input="rl", position_m=2.0),
              dataclasses.replace(left, input="fr", track="right")]
    values, _ = fmu_inputs(wheels, [0.0, 2.0, 0.0], 1.5, 0.01, t)
    np.testing.assert_allclose(values["rl"][10:], values["fl"][:-10], atol=1e-12)  # 2 m at 20 m/s: 0.1 s later
    # one realisation per track, as documented: the left's phases from seed 4, the right's from [4, 1];
    # its harmonics span 1 / (the distance its rearmost wheel travels, plus its position) up to the grid's Nyquist
    for name, seed, length in (("fl", 4, 20.0 * 1.5 + 2.0), ("fr", [4, 1], 20.0 * 1.5)):
        road = iso8608_profile("C", length, seed, max_frequency=1.0 / (2 * 20.0 * 0.01))
        np.testing.assert_allclose(values[name], road(20.0 * t), atol=1e-15)
    assert np.max(np.abs(values["fl"] - values["fr"])) > np.std(values["fl"])


def iso8608_psd_ratio(heights: np.ndarray, step_s: float, speed_m_s: float) -> float:
    """Mean of Gd_est(n) / Gd(n) over 0.05-1 cycles/m: Welch's PSD of the heights along the road
    against ISO 8608's class C, Gd(n) = 256e-6 m^3 (n / 0.1)^-2."""
    n, gd = welch(heights, fs=1.0 / (speed_m_s * step_s), nperseg=1024)
    band = (n >= 0.05) & (n <= 1.0)
    return float(np.mean(gd[band] / (256e-6 * (n[band] / 0.1) ** -2)))


@pytest.mark.slow  # 10 000 points of 2 000 harmonics: seconds
def test_an_iso8608_class_c_road_has_the_standards_psd():
    t = np.arange(0.0, 100.0 + 1e-9, 0.01)
    values, _ = fmu_inputs([Input("z", "iso8608", iso_class="C", speed_m_s=20.0, seed=11)], [0.0], 100.0, 0.01, t)
    assert iso8608_psd_ratio(values["z"], 0.01, 20.0) == pytest.approx(1.0, abs=0.25)


ALL_SIGNALS = '''
[[inputs]]
input = "c"
signal = "constant"
value = 1.5

[[inputs]]
input = "s"
signal = "step"
before = 0.0
after = 2
time_s = 0.5

[[inputs]]
input = "u"
signal = "sine"
amplitude = 2.0
frequency_hz = 0.5

[[inputs]]
input = "ch"
signal = "chirp"
amplitude = 1.0
f0_hz = 0.5
f1_hz = 5.0

[[inputs]]
input = "file"
signal = "csv"
csv_path = "signal.csv"
column = "force_N"

[[inputs]]
input = "rear"
signal = "road"
amplitude = 0.05
speed_m_s = 20.0
position_parameters = ["a", "b"]

[[inputs]]
input = "fr"
signal = "iso8608"
iso_class = "C"
speed_m_s = 20.0
seed = 3
track = "right"
'''


def study_text(inputs: str, extra: str = "") -> str:
    head = QUARTER.split("[road]")[0]
    rest = QUARTER.split('front_input = "road_height"\n')[1]
    return head + inputs + rest + extra


def test_every_signal_loads_and_writes_back_equal(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(study_text(ALL_SIGNALS))
    study = load_study(path)
    assert study.road is None and [i.signal for i in study.inputs] == list(signals.SETTINGS)
    assert study.inputs[1].after == 2.0 and study.inputs[4].csv_path == str(tmp_path / "signal.csv")
    assert study.inputs[5].position_parameters == ("a", "b")
    assert consistency_problems(study) == []
    write_study(study, tmp_path / "again.toml")
    assert load_study(tmp_path / "again.toml") == study


def test_bad_inputs_are_all_named_with_their_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(study_text('''
[[inputs]]
input = "u"
signal = "sin"
amplitude = 1.0

[[inputs]]
input = "w"
signal = "sine"
amplitude = 1.0
frequency = 2.0

[[inputs]]
input = "v"
signal = "sine"
amplitude = 1.0
frequency_hz = -2.0

[[inputs]]
input = "q"
signal = "iso8608"
iso_class = "J"
speed_m_s = 20.0

[[inputs]]
input = "v"
signal = "constant"
value = 1.0
'''))
    with pytest.raises(StudyError) as e:
        load_study(path)
    text = "\n".join(e.value.problems)
    line = {name: path.read_text().splitlines().index(f'input = "{name}"') + 1 for name in "uwvq"}
    for phrase in (
        f"(line {line['u']}): [[inputs]]: input 'u': signal = 'sin' is not one of constant, step, sine, chirp, csv, road, "
        "iso8608 (did you mean 'sine'",
        f"(line {line['w']}): [[inputs]]: input 'w' (sine): 'frequency' is not a setting of sine, which takes amplitude, "
        "frequency_hz, offset, phase_rad, rate_input, curvature_input (did you mean 'frequency_hz'",
        f"(line {line['w']}): [[inputs]]: input 'w' (sine): missing setting 'frequency_hz'",
        f"(line {line['v']}): [[inputs]]: input 'v' (sine): frequency_hz = -2.0: a frequency cannot be negative",
        f"(line {line['q']}): [[inputs]]: input 'q' (iso8608): iso_class = 'J' must be one of the ISO 8608 classes",
        f"(line {line['v']}): [[inputs]]: input 'v' is named twice",
    ):
        assert phrase in text, f"missing: {phrase}\n--- got:\n{text}"
    assert len(e.value.problems) == 6


def test_a_bad_signal_stops_the_command_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(study_text('[[inputs]]\ninput = "u"\nsignal = "chirp"\namplitude = 1.0\nf0_hz = 1.0\n'))
    assert main(["simulate", "--fmu", str(tmp_path / "none.fmu"), "--study", str(path),
                 "--out", str(tmp_path / "out")]) == 2
    line = path.read_text().splitlines().index('input = "u"') + 1
    assert f"(line {line}): [[inputs]]: input 'u' (chirp): missing setting 'f1_hz'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_input_fed_twice_is_refused():
    data = {"simulation": {}, "road": {"front_input": "u", "wheelbase_m": 0.0},
            "inputs": [{"input": "u", "signal": "constant", "value": 1.0},
                       {"input": "w", "signal": "constant", "value": 1.0, "rate_input": "w"}]}
    with pytest.raises(StudyError) as e:  # at load, naming both feeders (tests/test_edges_round5.py: the line)
        study_from_dict(data)
    assert any("input 'u' is fed twice: by [road] front_input and by [[inputs]] 'u'" in p for p in e.value.problems)
    assert any("input 'w' is fed twice: by [[inputs]] 'w' and by the rate_input of [[inputs]] 'w'" in p
               for p in e.value.problems)


def test_a_load_case_changes_a_signals_settings_by_input_name(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(study_text(ALL_SIGNALS, '''
[[load_cases]]
name = "loud"
inputs = [{input = "u", amplitude = 3.0}, {input = "c", signal = "step", before = 0.0, after = 1.0, time_s = 1.0},
          {input = "extra", signal = "constant", value = 9.0}]

[[load_cases]]
name = "plain"
'''))
    study = load_study(path)
    loud, plain = study.load_cases
    assert plain.inputs == study.inputs
    by_name = {i.input: i for i in loud.inputs}
    assert (by_name["u"].amplitude, by_name["u"].frequency_hz) == (3.0, 0.5)
    assert by_name["c"] == Input("c", "step", before=0.0, after=1.0, time_s=1.0)  # another signal: its own settings
    assert by_name["extra"].value == 9.0 and by_name["s"] == study.inputs[1]
    write_study(study, tmp_path / "again.toml")
    assert load_study(tmp_path / "again.toml") == study
    path.write_text(study_text(ALL_SIGNALS, '[[load_cases]]\nname = "x"\ninputs = [{input = "u", amplitud = 3.0}]\n'))
    with pytest.raises(StudyError, match=r"load case 'x': inputs: input 'u' \(sine\): 'amplitud' is not a setting of sine"):
        load_study(path)


def test_a_road_without_the_fmu_input_or_of_a_wrong_type_is_refused():
    from cosim_opt.fmi.runner import Variable
    from cosim_opt.problem.fmu_checks import fmu_problems
    variables = {"u": Variable("u", 1, "input", "continuous", "Integer", None, "0", None, None, None),
                 "y": Variable("y", 2, "output", "continuous", "Real", None, None, None, None, None)}
    data = {"simulation": {}, "inputs": [{"input": "u", "signal": "constant", "value": 1.0},
                                         {"input": "y", "signal": "constant", "value": 1.0},
                                         {"input": "uu", "signal": "constant", "value": 1.0}]}
    problems = fmu_problems(study_from_dict(data), variables, fmu_name="m.fmu")
    assert "[[inputs]] 'u': 'u' is of type Integer in m.fmu; a signal feeds only Real, Float64, Float32 inputs" \
        in problems
    assert "[[inputs]] 'y': 'y' is 'output' in m.fmu, not an input" in problems
    assert any(p.startswith("[[inputs]] 'uu': m.fmu has no variable 'uu' (did you mean 'u'") for p in problems)


def test_a_csv_signal_interpolates_its_column(tmp_path):
    (tmp_path / "f.csv").write_text("time_s,force_N,other\n0,0,5\n1,10,5\n3,-10,5\n")
    inp = Input("f", "csv", csv_path=str(tmp_path / "f.csv"), column="force_N")
    assert file_problems(inp, 3.0) == []
    values, rates = fmu_inputs([inp], [0.0], 3.0, 0.5, np.arange(7) * 0.5)
    np.testing.assert_allclose(values["f"], [0, 5, 10, 5, 0, -5, -10])
    np.testing.assert_allclose(rates["f"][0][:-1], np.diff(values["f"]) / 0.5)
    assert "covers 0..3 s, the simulation needs 0..4 s" in file_problems(inp, 4.0)[0]
    wrong = dataclasses.replace(inp, column="force")
    assert "column = 'force' is not a column" in file_problems(wrong, 3.0)[0]


# -- FMUs ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def oscillator_fmu(tmp_path_factory) -> Path:
    from conftest import python_fmu
    return python_fmu(tmp_path_factory, "oscillator", "oscillator_slave.py", "fmu_xml.py")


OSCILLATOR = '''name = "oscillator"
[simulation]
stop_time_s = 2.0
step_s = 0.01
output_interval_s = 0.01

[[design_variables]]
parameter = "k"
low = 50.0
high = 200.0

[[objectives]]
name = "motion"
output = "x"
metric = "rms"
'''


@pytest.mark.slow
def test_an_fmu_without_inputs_is_studied_without_any(oscillator_fmu, tmp_path):
    path = tmp_path / "o.toml"
    path.write_text(OSCILLATOR)
    study = load_study(path)
    with Evaluator.open(study, oscillator_fmu) as evaluator:
        f = evaluator.objectives(np.array([100.0]))
    # m x'' + c x' + k x = 0 from x0 = 0.1 at rest, m = 1, c = 2, k = 100, in closed form
    t = np.arange(201) * 0.01
    wd = np.sqrt(100.0 - 1.0)
    x = 0.1 * np.exp(-t) * (np.cos(wd * t) + np.sin(wd * t) / wd)
    assert f[0] == pytest.approx(np.sqrt(np.mean(x**2)), rel=1e-6)


@pytest.mark.slow
def test_the_quarter_car_fed_by_a_road_signal_gives_its_roads_objectives(quartercar_fmu, tmp_path):
    by_road = tmp_path / "road.toml"
    by_road.write_text(QUARTER)
    by_signal = tmp_path / "signal.toml"
    by_signal.write_text(study_text('''
[[inputs]]
input = "road_height"
signal = "road"
amplitude = 0.05
speed_m_s = 20.0
'''))
    design = np.array([25000.0, 1500.0])
    with Evaluator.open(load_study(by_road), quartercar_fmu) as evaluator:
        expected = evaluator.objectives(design)
    with Evaluator.open(load_study(by_signal), quartercar_fmu) as evaluator:
        assert np.array_equal(evaluator.objectives(design), expected)


@pytest.mark.slow
def test_simulate_writes_the_iso8608_road_it_fed_with_the_standards_psd(quartercar_fmu, tmp_path, capsys):
    path = tmp_path / "iso.toml"
    path.write_text(study_text('''
[[inputs]]
input = "road_height"
signal = "iso8608"
iso_class = "C"
speed_m_s = 20.0
seed = 5
''').replace("stop_time_s = 2.0", "stop_time_s = 60.0").replace("step_s = 0.005", "step_s = 0.01"))
    assert main(["simulate", "--fmu", str(quartercar_fmu), "--study", str(path), "--json",
                 "--out", str(tmp_path / "out")]) == 0
    assert json.loads(capsys.readouterr().out)["feasible"]
    with open(tmp_path / "out" / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:2] == ["time_s", "road_height"]
    heights = np.array([float(r["road_height"]) for r in rows])
    assert iso8608_psd_ratio(heights, 0.01, 20.0) == pytest.approx(1.0, abs=0.25)


@pytest.mark.slow
def test_inputs_no_signal_feeds_are_named_once(quartercar_fmu, tmp_path, capsys):
    path = tmp_path / "none.toml"
    path.write_text(study_text(""))
    assert main(["simulate", "--fmu", str(quartercar_fmu), "--study", str(path), "--json",
                 "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert err.count("note: no signal feeds road_height of") == 1 and "keep their start values" in err


@pytest.mark.slow
def test_a_sine_reaches_the_quarter_car_as_an_independent_integration_sees_it(quartercar_fmu, tmp_path):
    from scipy.integrate import solve_ivp
    path = tmp_path / "sine.toml"
    path.write_text(study_text('''
[[inputs]]
input = "road_height"
signal = "sine"
amplitude = 0.01
frequency_hz = 2.0
''').replace("stop_time_s = 2.0", "stop_time_s = 1.0"))
    with Evaluator.open(load_study(path), quartercar_fmu) as evaluator:
        comfort, travel = evaluator.objectives(np.array([20000.0, 1500.0]))
    # the quarter car written out again (its start values), the input held over each 5 ms step
    ms, mu, ks, cs, kt = 300.0, 40.0, 20000.0, 1500.0, 180000.0
    t = np.arange(201) * 0.005
    road = 0.01 * np.sin(4 * np.pi * t)

    def rhs(_, x, z0):
        f = ks * (x[0] - x[1]) + cs * (x[2] - x[3])
        return [x[2], x[3], -f / ms, (f - kt * (x[1] - z0)) / mu]

    x, acc, deflection = np.zeros(4), [0.0], [0.0]
    for k in range(200):
        x = solve_ivp(rhs, (t[k], t[k + 1]), x, args=(road[k],), rtol=1e-10, atol=1e-13).y[:, -1]
        acc.append(rhs(0, x, road[k])[2])
        deflection.append(x[0] - x[1])
    assert comfort == pytest.approx(np.sqrt(np.mean(np.array(acc[::2]) ** 2)), rel=1e-4)
    assert travel == pytest.approx(np.max(np.abs(deflection[::2])), rel=1e-4)

"""The evaluator: any co-simulation FMU, mapped by a study file alone."""
from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim_opt.errors import FmuError, SimulationError, StudyError
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.roads import double_bump
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import load_study

FMUS = Path(__file__).resolve().parent / "fmus"
QUARTER = dict(sprung_mass=300.0, unsprung_mass=40.0, spring_rate=20000.0, damper_rate=1500.0,
               tyre_rate=180000.0)


def quarter_car_reference(p, step_s=0.005, stop_s=2.0, every=2, amplitude=0.05):
    """The quarter car written out again, road held over each step, solve_ivp rtol 1e-10."""
    t = np.arange(int(round(stop_s / step_s)) + 1) * step_s
    road = double_bump(t, amplitude)

    def rhs(_, x, z0):
        zs, zu, vs, vu = x
        f = p["spring_rate"] * (zs - zu) + p["damper_rate"] * (vs - vu)
        return [vs, vu, -f / p["sprung_mass"], (f - p["tyre_rate"] * (zu - z0)) / p["unsprung_mass"]]

    x = np.zeros(4)
    acc, travel = [rhs(0, x, road[0])[2]], [0.0]
    for k in range(len(t) - 1):
        x = solve_ivp(rhs, (t[k], t[k + 1]), x, args=(road[k],), rtol=1e-10, atol=1e-13).y[:, -1]
        acc.append(rhs(0, x, road[k])[2])
        travel.append(x[0] - x[1])
    acc, travel = np.array(acc)[::every], np.array(travel)[::every]
    return np.sqrt(np.mean(acc**2)), np.max(np.abs(travel))


@pytest.mark.parametrize("fmu_fixture", ["quartercar_fmu", "quartercar3_fmu"], ids=["FMI2", "FMI3"])
def test_a_foreign_fmu_is_evaluated_through_its_study_file_alone(request, fmu_fixture):
    fmu = request.getfixturevalue(fmu_fixture)
    study = load_study(FMUS / "quartercar.toml")
    design = np.array([30000.0, 3000.0])
    with Evaluator.open(study, fmu) as evaluator:
        got = evaluator.objectives(design)
    expected = quarter_car_reference({**QUARTER, "spring_rate": 30000.0, "damper_rate": 3000.0})
    np.testing.assert_allclose(got, expected, rtol=1e-4)


def test_evaluator_equals_plain_simulate_fmu(halfcar_fmu):
    from fmpy import simulate_fmu
    study = paper_study()
    design = np.array([12000.0, 8000.0, 1500.0, 700.0, 80000.0, 120000.0])
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        fast = evaluator.objectives(design)
        inputs, _ = evaluator.input_series(evaluator.parameters(design))
        t = evaluator.grid.times
    names = list(inputs)
    signals = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    signals["time"] = t
    for n in names:
        signals[n] = inputs[n]
    start = {d.parameter: v for d, v in zip(study.design_variables, design)}
    result = simulate_fmu(str(halfcar_fmu), start_values=start, input=signals, stop_time=4.5,
                          step_size=0.01, output_interval=0.01,
                          output=[o.output for o in study.objectives])
    plain = np.array([np.linalg.norm(result[o.output]) for o in study.objectives])
    assert len(result) == 451
    np.testing.assert_allclose(fast, plain, rtol=1e-9)


def test_two_thousand_evaluations_leak_nothing(halfcar_fmu, tmp_path, monkeypatch):
    import psutil
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # fmpy extracts under tempfile's dir
    process = psutil.Process()
    study = paper_study()
    rng = np.random.default_rng(0)
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    fixed = (low + high) / 2
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        assert len(os.listdir(tmp_path)) == 1  # extracted once
        first = evaluator.objectives(fixed)
        for i in range(1998):
            evaluator.objectives(low + rng.random(6) * (high - low))
            if i == 99:
                rss_after_warmup = process.memory_info().rss
        last = evaluator.objectives(fixed)
        growth_mb = (process.memory_info().rss - rss_after_warmup) / 2**20
    assert np.array_equal(first, last)  # bit for bit
    assert growth_mb < 20, f"resident memory grew by {growth_mb:.1f} MB"
    assert os.listdir(tmp_path) == []  # the extracted files are gone


def test_the_extracted_files_go_even_when_the_study_does_not_fit(halfcar_fmu, tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    bad = dataclasses.replace(paper_study(), fixed_parameters={"no_such_parameter": 1.0})
    with pytest.raises(StudyError):
        Evaluator.open(bad, halfcar_fmu)
    assert os.listdir(tmp_path) == []


def test_a_failing_simulation_raises_with_the_fmus_log_and_the_next_one_runs(halfcar_fmu):
    # 0 passes the declared min (0) that the study is checked against; the FMU refuses it
    study = dataclasses.replace(paper_study(), fixed_parameters={"M": 0.0})
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        with pytest.raises(SimulationError, match="parameter M = 0.0"):
            evaluator.objectives(evaluator.reference_design)
        evaluator.study = paper_study()
        np.testing.assert_allclose(evaluator.objectives(evaluator.reference_design),
                                   [26.249, 30.277, 0.4083, 0.4128], rtol=1e-3)


def test_the_wheelbase_comes_from_the_fmus_parameters(halfcar_fmu):
    study = paper_study()
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        inputs, rates = evaluator.input_series({})
        shorter, _ = evaluator.input_series({"a": 1.0})  # a + b = 1.0 + 1.45 m
    assert set(inputs) == {"z01", "z02", "dz01", "dz02", "ddz01", "ddz02"} and rates == {}
    t = np.arange(451) * 0.01
    np.testing.assert_allclose(inputs["z02"], double_bump(t - 2.7 / 30.0, 0.08))
    np.testing.assert_allclose(shorter["z02"], double_bump(t - 2.45 / 30.0, 0.08))


def test_missing_and_broken_fmus_are_reported(tmp_path):
    with pytest.raises(FmuError, match="not found"):
        Evaluator.open(paper_study(), tmp_path / "nothing.fmu")
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(FmuError, match="not a readable FMU"):
        Evaluator.open(paper_study(), junk)


def test_an_fmu_that_can_interpolate_inputs_gets_the_road_rate_as_input_derivatives(tmp_path):
    # PythonFMU can declare canInterpolateInputs but stubs the call (fmi2Error): the refusal
    # shows that the evaluator made the call, with the FMU's own message
    from pythonfmu import FmuBuilder
    fmu = FmuBuilder.build_FMU(FMUS / "quartercar_fmi2.py", dest=tmp_path / "interp.fmu",
                               project_files=[FMUS / "quartercar_model.py", FMUS / "fmu_xml.py"],
                               canInterpolateInputs=True)
    study = load_study(FMUS / "quartercar.toml")
    with Evaluator.open(study, fmu) as evaluator:
        assert evaluator.runner.can_interpolate_inputs
        # the second derivatives are refused first (one warning), then the first as well
        with pytest.warns(RuntimeWarning, match="refuses second input derivatives"):
            with pytest.raises(SimulationError, match="fmi2SetRealInputDerivatives"):
                evaluator.objectives(np.array([20000.0, 1500.0]))


def raised_cosine_bumps(t: np.ndarray, amplitude: float = 0.08) -> np.ndarray:
    """The paper's road written out again: (A/2)(1 - cos 8 pi t) on [0.5, 0.75] and [3, 3.25] s."""
    inside = ((t >= 0.5) & (t <= 0.75)) | ((t >= 3.0) & (t <= 3.25))
    return np.where(inside, amplitude / 2 * (1 - np.cos(8 * np.pi * t)), 0.0)


@pytest.mark.parametrize("a, b", [(1.0, 1.6), (1.5, 1.7)])  # neither sums to the start values' 2.7
def test_each_design_gets_the_rear_delay_of_its_own_wheelbase(halfcar_fmu, a, b):
    from cosim_opt.problem.study import DesignVariable
    from conftest import PlainFmpyDriver
    paper = paper_study()
    study = dataclasses.replace(paper, design_variables=paper.design_variables + (
        DesignVariable("a", 1.0, 1.5), DesignVariable("b", 1.2, 1.7)))
    x = np.array([9000.0, 11000.0, 900.0, 1200.0, 90000.0, 120000.0, a, b])
    t = np.arange(451) * 0.01
    delay = (a + b) / 30.0
    front, rear = raised_cosine_bumps(t), raised_cosine_bumps(t - delay)
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        inputs, _ = evaluator.input_series(evaluator.parameters(x))
        np.testing.assert_allclose(inputs["z01"], front, atol=1e-15)
        np.testing.assert_allclose(inputs["z02"], rear, atol=1e-15)
        got = evaluator.response(x, ["defl_front", "defl_rear", "acc_rear"])
    # the same design driven by hand with that road as a quadratic per step (through each
    # step's start, middle and end): the evaluator passed it all through
    driver = PlainFmpyDriver(halfcar_fmu)
    try:
        road = {}
        for name, shift in (("z01", 0.0), ("z02", delay)):
            z0, zm = raised_cosine_bumps(t - shift), raised_cosine_bumps(t + 0.005 - shift)
            z1 = np.append(z0[1:], z0[-1])
            road[name], road["d" + name], road["dd" + name] = z0, (-3 * z0 + 4 * zm - z1) / 0.01, \
                4 * (z0 - 2 * zm + z1) / 0.01**2
            road["d" + name][-1] = road["dd" + name][-1] = 0.0
        np.testing.assert_allclose(inputs["dz02"], road["dz02"], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(inputs["ddz02"], road["ddz02"], rtol=1e-12, atol=1e-9)
        parameters = dict(zip(["kf1", "kr1", "bf", "br", "kf2", "kr2", "a", "b"], x))
        by_hand = driver.run(0.01, 4.5, parameters, road, ("defl_front", "defl_rear", "acc_rear"))
    finally:
        driver.close()
    for j, name in enumerate(["defl_front", "defl_rear", "acc_rear"]):
        np.testing.assert_allclose(got.outputs[name], by_hand[:, j], rtol=1e-12, atol=1e-15)

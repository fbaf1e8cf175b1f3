"""A design whose objectives or constraints are not finite numbers (a simulation that
overflowed) is a failed design with the reason, never an `ok` row holding inf or NaN."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.errors import SimulationError
from cosim_opt.problem.evaluator import Evaluator, combine
from cosim_opt.problem.metrics import METRICS
from cosim_opt.problem.objectives import Constraint
from cosim_opt.problem.study import LoadCase, paper_study
from fakes import FakeModel, tunable

ROOT = Path(__file__).resolve().parents[1]
FINITE = {"J1": 26.0, "J2": 20.0, "J3": 0.1, "J4": 0.1}


def two_case_study():
    study = paper_study()
    cases = tuple(LoadCase(name, study.road, study.simulation) for name in ("bump", "rough"))
    return dataclasses.replace(study, load_cases=cases)


def test_an_infinite_metric_fails_naming_the_objective_and_the_load_case():
    study = two_case_study()
    f, _, _ = combine(study, {"bump": FINITE, "rough": FINITE})
    np.testing.assert_array_equal(f, [26.0, 20.0, 0.1, 0.1])
    with pytest.raises(SimulationError, match="objective J2 is inf on load case rough: the simulation overflowed"):
        combine(study, {"bump": FINITE, "rough": {**FINITE, "J2": float("inf")}})
    with pytest.raises(SimulationError, match="objective J3 is nan on load case bump"):
        combine(study, {"bump": {**FINITE, "J3": float("nan")}, "rough": FINITE})


def test_finite_samples_whose_metric_overflows_fail():
    samples = np.full(500, 1e200)  # every sample finite, their squares are not
    with np.errstate(over="ignore"):
        value = METRICS["two_norm"](samples, 0.01)
    assert value == float("inf")
    with pytest.raises(SimulationError, match="objective J1 is inf: the simulation overflowed"):
        combine(paper_study(), {"default": {**FINITE, "J1": value}})


def test_an_aggregate_or_a_violation_that_overflows_fails():
    study = dataclasses.replace(two_case_study(), objectives=tuple(
        dataclasses.replace(o, aggregate="sum") for o in paper_study().objectives))
    huge = {**FINITE, "J4": 1.5e308}
    with pytest.raises(SimulationError, match="objective J4 is inf over its load cases"):
        combine(study, {"bump": huge, "rough": huge})  # each finite, their sum is not
    limited = dataclasses.replace(paper_study(), constraints=(Constraint("gap", "defl_front", "peak", upper=1e-300),))
    with pytest.raises(SimulationError, match="violation of constraint gap is inf"):
        combine(limited, {"default": {**FINITE, "gap": 1e10}})  # (1e10 - 1e-300) / 1e-300


def scaled(t: np.ndarray, parameters: dict[str, float], outputs: list[str]) -> np.ndarray:
    """Every output is the parameter zc_0 at every sample."""
    return np.full((len(t), len(outputs)), parameters["zc_0"])


def test_an_evaluation_that_overflows_is_failed_with_its_reason():
    # the evaluator's own code over a model without an FMU
    evaluator = Evaluator(paper_study(), FakeModel(tunable(("a", "b", "zc_0"), "1.0", "m"), scaled))
    x = np.array([10000.0, 10000.0, 1000.0, 1000.0, 100000.0, 100000.0])
    ok = evaluator.evaluate(x, fixed={"zc_0": 2.0})
    assert ok.ok and ok.f == pytest.approx([2.0 * np.sqrt(451)] * 4)  # 451 samples of 2.0 over 4.5 s
    failed = evaluator.evaluate(x, fixed={"zc_0": 1e200})
    assert failed.status == "failed" and not failed.feasible
    assert failed.error == "objective J1 is inf: the simulation overflowed"
    assert np.all(np.isnan(failed.f)) and failed.fmi is not None and failed.fmi.function is None


@pytest.mark.slow
@pytest.mark.parametrize("how", ["fixed parameter", "road"])
def test_simulate_json_of_an_overflowing_design_is_null_with_the_reason(how, halfcar_fmu, tmp_path, capsys):
    arguments = ["--set", "zc_0=1e200"]  # within the FMU's declared range (min 0)
    if how == "road":  # a CSV road that reaches 1e300 m
        (tmp_path / "road.csv").write_text("0,0\n2,1e300\n10,0\n")
        study = (ROOT / "examples" / "paper.toml").read_text().replace(
            'kind = "double_bump"', 'kind = "csv"\ncsv_path = "road.csv"', 1)
        (tmp_path / "road.toml").write_text(study)
        arguments = ["--study", str(tmp_path / "road.toml")]
    assert main(["simulate", "--fmu", str(halfcar_fmu), *arguments, "--json", "--out", str(tmp_path / "o")]) == 1
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    json.dumps(printed, allow_nan=False)  # valid JSON: no Infinity, no NaN
    assert {printed[j] for j in ("J1", "J2", "J3", "J4")} == {None} and printed["feasible"] is False
    assert "overflowed" in printed["error"] or "non-finite" in printed["error"]
    assert "the design does not simulate" in captured.err and "Traceback" not in captured.err

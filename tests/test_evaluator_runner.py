"""The Evaluator is given its model runner: `Evaluator(study, runner)` simulates on the runner
it is handed and owns it; `Evaluator.open(study, fmu)` is the one place that opens an FMU or a
system for it, and checks the study against it first."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.errors import StudyError
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import paper_study
from fakes import FakeModel, tunable

PAPER_PARAMETERS = ("kf1", "kr1", "bf", "br", "kf2", "kr2", "a", "b")
OUTPUTS = ("acc_front", "acc_rear", "defl_front", "defl_rear")
INPUTS = ("z01", "z02", "dz01", "dz02", "ddz01", "ddz02")  # the road, its slope and curvature


def constant(t: np.ndarray, parameters: dict[str, float], outputs: list[str]) -> np.ndarray:
    return np.full((len(t), len(outputs)), parameters["kf1"] / 1000.0)


def model() -> FakeModel:
    """halfcar.fmu's interface, without the FMU: every output kf1 / 1000 at every sample."""
    def of(causality: str, names: tuple[str, ...]) -> dict:
        return {name: dataclasses.replace(v, causality=causality, variability="continuous", start=None)
                for name, v in tunable(names, "0.0").items()}
    return FakeModel({**tunable(PAPER_PARAMETERS, "1000.0"), **of("output", OUTPUTS), **of("input", INPUTS)},
                     constant)


def test_an_evaluator_simulates_on_the_runner_it_is_given_and_closes_it():
    runner = model()
    with Evaluator(paper_study(), runner) as evaluator:
        x = np.array([20000.0, 20000.0, 1000.0, 1000.0, 200000.0, 200000.0])
        evaluation = evaluator.evaluate(x)
        samples = len(evaluator.grid.output_times)
    assert evaluation.ok, evaluation.error
    assert runner.simulated and all(p["kf1"] == 20000.0 for p in runner.simulated)
    np.testing.assert_allclose(evaluation.f, 20.0 * np.sqrt(samples))  # each the 2-norm of samples of 20
    assert runner.closed


def test_opening_a_study_that_does_not_fit_closes_the_runner_it_opened(monkeypatch):
    opened: list[FakeModel] = []

    def open_runner(path: object, **_: object) -> FakeModel:
        opened.append(model())
        return opened[-1]

    monkeypatch.setattr("cosim_opt.problem.evaluator.open_runner", open_runner)
    misspelt = dataclasses.replace(paper_study(), objectives=(Objective("comfort", "acc_frnt", "rms"),))
    with pytest.raises(StudyError, match="car.fmu has no variable 'acc_frnt'"):
        Evaluator.open(misspelt, "car.fmu")
    assert len(opened) == 1 and opened[0].closed and not opened[0].simulated
    with Evaluator.open(paper_study(), "car.fmu") as evaluator:
        assert evaluator.runner is opened[1] and not opened[1].closed
    assert opened[1].closed


def test_no_test_builds_an_evaluator_around_its_constructor():
    tests = Path(__file__).resolve().parent
    around = [f"{path.name}:{number}" for path in sorted(tests.glob("*.py")) if path.name != Path(__file__).name
              for number, line in enumerate(path.read_text().splitlines(), 1)
              if re.search(r"(Evaluator\.__new__|object\.__new__\(Evaluator\))", line)]
    assert not around, around


def test_an_evaluator_built_around_a_path_says_to_open_it():
    with pytest.raises(TypeError, match=r"not the path 'car.fmu'.*Evaluator.open\(study, path\)"):
        Evaluator(paper_study(), "car.fmu")
    with pytest.raises(TypeError, match="Evaluator.open"):
        Evaluator(paper_study(), Path("car.fmu"))


def test_the_examples_open_their_evaluators_from_a_path():
    examples = Path(__file__).resolve().parent.parent / "examples"
    around = [f"{path.name}:{number}" for path in sorted(examples.glob("*.py"))
              for number, line in enumerate(path.read_text().splitlines(), 1)
              if re.search(r"\bEvaluator\((?!study, model)", line)]
    assert not around, around

"""Robust design through the campaigns, on a model without an FMU (every runner the evaluator
opens is a FakeModel): a run killed in the middle of a design's samples resumes without
simulating a finished sample twice and ends with the uninterrupted run's front, pareto.csv
carrying each statistic's standard error; `simulate` gives a design's statistics and writes
every sample's values; a DOE's designs are told as their statistics, over the same worlds."""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import sqlite3

import numpy as np
import pytest

from cosim_opt.campaigns import optimisation, sensitivity, simulation
from cosim_opt.campaigns.meta import Plan
from cosim_opt.cli import main
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, Simulation, Study
from cosim_opt.problem.uncertainty import Robustness, Uncertain
from fakes import FakeModel, tunable

OUTPUTS = ("y1", "y2")
VARIABLES = {**tunable(("a", "m", "u"), "0.5"),
             **{n: dataclasses.replace(v, causality="output", variability="continuous", start=None)
                for n, v in tunable(OUTPUTS, "0").items()}}
STUDY = Study("robust", Simulation(0.05, 0.01, 0.01), design_variables=(DesignVariable("a", 0.0, 1.0),),
              objectives=(Objective("J1", "y1", "mean"), Objective("J2", "y2", "mean", statistic="quantile", q=0.9)),
              robust=Robustness(8, "sobol", 3, uncertain=(Uncertain("m", "normal", mean=0.0, std=0.1),
                                                          Uncertain("u", "uniform", low=-0.1, high=0.1, relative=True))))


class Kill(BaseException):
    """The process killed mid-simulation (no Exception: nothing may catch it as a failed design)."""


class Model(FakeModel):
    guid = "{fake}"
    loop_info = {"loop": "fake"}


def two_objectives(t: np.ndarray, p: dict[str, float], outputs: list[str]) -> np.ndarray:
    y = {"y1": (p["a"] - 0.2) ** 2 + p["m"] + p["u"], "y2": (p["a"] - 0.8) ** 2 - p["m"] * p["a"]}
    return np.column_stack([np.full(len(t), y[o]) for o in outputs])


@pytest.fixture
def models(monkeypatch, tmp_path) -> dict:
    """Every runner the evaluator opens is a Model of VARIABLES; kill_at: the simulation that kills."""
    state = {"opened": [], "kill_at": None, "done": 0, "completed": []}

    def law(t, p, outputs):
        if state["done"] == state["kill_at"]:
            raise Kill
        state["done"] += 1
        state["completed"].append(tuple(sorted(p.items())))
        return two_objectives(t, p, outputs)

    def open_runner(path: object, **_: object) -> FakeModel:
        state["opened"].append(Model(VARIABLES, law))
        return state["opened"][-1]

    monkeypatch.setattr("cosim_opt.problem.evaluator.open_runner", open_runner)
    (tmp_path / "fake.fmu").write_bytes(b"not an FMU: every runner is a FakeModel")
    return state


SETTINGS = Settings(pop_size=8, generations=3, seed=4)


def test_a_killed_robust_run_resumes_without_simulating_a_finished_sample_twice_and_ends_on_the_same_front(
        models, tmp_path):
    fmu = tmp_path / "fake.fmu"
    optimisation.start(STUDY, fmu, SETTINGS, tmp_path / "whole", workers=0)
    whole = models["completed"]
    models.update(opened=[], done=0, kill_at=100, completed=[])  # 100 = 12 designs of 8 samples and 4 of the 13th
    with pytest.raises(Kill):
        optimisation.start(STUDY, fmu, SETTINGS, tmp_path / "killed", workers=0)
    with sqlite3.connect(tmp_path / "killed" / "run.sqlite") as db:  # each sample stored as it completed
        assert db.execute("SELECT COUNT(*) FROM samples").fetchone() == (100,)
        assert db.execute("SELECT COUNT(*) FROM evaluations").fetchone() == (12,)
    models["kill_at"] = None
    optimisation.resume(tmp_path / "killed", workers=0)
    both = models["completed"]
    assert len(both) == len(whole)  # the killed session's finished samples were not simulated again
    assert sorted(both) == sorted(whole)
    pareto = (tmp_path / "whole" / "pareto.csv").read_text()
    assert (tmp_path / "killed" / "pareto.csv").read_text() == pareto
    rows = list(csv.DictReader(io.StringIO(pareto)))
    assert {"J1_se", "J2_se"} <= set(rows[0]) and all(float(r["J1_se"]) > 0 for r in rows)
    assert "statistic over the same 8 samples" in (tmp_path / "whole" / "table2.md").read_text()


def test_simulate_gives_a_designs_statistics_and_writes_every_samples_values(models, tmp_path, capsys):
    fmu = tmp_path / "fake.fmu"
    outcome = simulation.simulate(STUDY, str(fmu), assignments={"a": 0.4}, out=tmp_path / "sim")
    with open(tmp_path / "sim" / "samples.csv") as f:
        samples = list(csv.DictReader(f))
    assert [int(s["sample"]) for s in samples] == list(range(1, 9))
    y1 = np.array([float(s["J1"]) for s in samples])
    np.testing.assert_allclose([(0.4 - 0.2) ** 2 + float(s["m"]) + float(s["u"]) for s in samples], y1)
    assert all(0.45 <= float(s["u"]) <= 0.55 for s in samples)  # relative to the FMU's start 0.5
    assert outcome.objectives["J1"] == pytest.approx(y1.mean())
    assert outcome.errors["J1"] == pytest.approx(y1.std(ddof=1) / np.sqrt(8))
    assert outcome.samples == 8 and outcome.as_json()["standard_errors"]["J1"] == outcome.errors["J1"]
    study_file = tmp_path / "s.toml"
    from cosim_opt.problem.study_file import write_study
    write_study(dataclasses.replace(STUDY, fmu=str(fmu)), study_file)
    assert main(["simulate", "--study", str(study_file), "--set", "a=0.4", "--out", str(tmp_path / "cli")]) == 0
    assert "(of 8 samples, standard error" in capsys.readouterr().out
    assert json.loads(json.dumps(outcome.as_json()))["samples"] == 8


def test_a_doe_tells_each_design_as_its_statistics_over_the_same_worlds(models, tmp_path):
    fmu = tmp_path / "fake.fmu"
    sensitivity.start("doe", STUDY, fmu, Plan("doe", "lhs", 5, 2), tmp_path / "doe", workers=0)
    with open(tmp_path / "doe" / "doe.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 and all(r["status"] == "ok" for r in rows)
    assert models["done"] == 5 * 8
    # J1 = (a - 0.2)^2 + mean(m) + a mean(1 + d): the same worlds make J1 - (a - 0.2)^2 linear in a
    drawn = STUDY.robust.drawn()
    for r in rows:
        a = float(r["a"])
        expected = (a - 0.2) ** 2 + drawn[:, 0].mean() + 0.5 * (1 + drawn[:, 1]).mean()
        assert float(r["J1"]) == pytest.approx(expected)

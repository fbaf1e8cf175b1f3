"""The failure paths the README promises, from a native FMU written in C: fmi2Error,
fmi2Fatal, infinite outputs, a crash that kills two workers; and input derivatives that
reach the FMU with the right values."""
from __future__ import annotations

from contextlib import closing

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.execution.local import ProcessRunner
from cosim_opt.problem.study_file import load_study

FMUS = Path(__file__).resolve().parent / "fmus"
STUDY = FMUS / "native.toml"


def test_each_kind_of_native_failure_is_a_failed_design_with_its_reason(native_fmu):
    runner = ProcessRunner(load_study(STUDY), native_fmu, 2, timeout_s=30.0, batch_size=1)
    results = {}
    X = np.array([[0.1, 1.0], [0.3, 1.0], [0.5, 1.0], [0.7, 1.0], [0.9, 1.0], [0.95, 1.2]])
    try:
        runner.evaluate(X, lambda i, e: results.__setitem__(i, e))
        replaced, live = runner.replaced, runner.live_workers
    finally:
        runner.close()
    status = {i: (e.status, e.error or "") for i, e in results.items()}
    assert status[0][0] == "failed" and "fmi2DoStep failed with status 3" in status[0][1]
    assert "at t = 0.05 s" in status[0][1] and "planted error: p < 0.2" in status[0][1]
    assert status[1][0] == "failed" and "status 4" in status[1][1] and "planted fatal" in status[1][1]
    assert status[2][0] == "failed" and "non-finite values in y" in status[2][1]
    assert status[3][0] == "failed" and "the worker died twice simulating it" in status[3][1]
    assert replaced == 2 and live == 2  # the crash cost two workers, both replaced
    assert status[4][0] == status[5][0] == "ok"
    np.testing.assert_allclose(results[5].f[0], 0.95 * 1.2 * 1.0)  # y = p q t at t = 1 s
    assert all(np.all(np.isnan(e.f)) for i, e in results.items() if i < 4)  # no made-up objectives


def test_infinite_outputs_are_failures_not_results(native_fmu):
    with Evaluator.open(load_study(STUDY), native_fmu) as evaluator:
        from cosim_opt.errors import SimulationError
        with pytest.raises(SimulationError, match="non-finite values in y"):
            evaluator.objectives(np.array([0.45, 1.0]))  # y = +inf, never NaN


def test_a_run_over_the_native_fmu_stores_every_failure_and_finishes(native_fmu, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(native_fmu), "--study", str(STUDY), "--out", str(out),
                 "--pop-size", "24", "--generations", "2", "--seed", "3", "--workers", "2"]) == 0
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:
        rows = db.execute("SELECT x, status, error FROM evaluations").fetchall()
    regions = {}
    for x, status, error in rows:
        p = json.loads(x)[0]
        regions.setdefault(min(int(p / 0.2), 4), set()).add((status, (error or "").split(";")[0][-40:]))
    assert {s for s, _ in regions[4]} == {"ok"}
    for region in range(4):
        assert {s for s, _ in regions.get(region, {("failed", "")})} == {"failed"}
    with closing(sqlite3.connect(out / "run.sqlite")) as db, db:  # the failure's facts in columns, not in its text
        fmi = db.execute("SELECT x, fmi_function, fmi_status, fmi_time, fmi_log FROM evaluations "
                         "WHERE status = 'failed'").fetchall()
    by_region = {min(int(json.loads(x)[0] / 0.2), 4): (f, st, t, json.loads(log or "[]")) for x, f, st, t, log in fmi}
    assert by_region[0][:3] == ("fmi2DoStep", "ERROR", 0.05) and "[ERROR] planted error: p < 0.2" in by_region[0][3]
    assert by_region[1][:3] == ("fmi2DoStep", "FATAL", 0.05)
    assert by_region[2][:3] == (None, None, None)  # infinite outputs: no FMI call failed
    assert by_region[3][:3] == (None, None, None)  # the worker died: nothing reported back
    front = np.genfromtxt(out / "pareto.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert np.all(np.atleast_1d(front["p"]) >= 0.8)
    assert "designs failed (infeasible for the optimiser)" in capsys.readouterr().out


def test_input_derivatives_reach_the_fmu_with_the_roads_slope(native_fmu, tmp_path):
    t = np.arange(101) * 0.01
    np.savetxt(tmp_path / "road.csv", np.column_stack([t, t**2]), delimiter=",")
    text = STUDY.read_text().replace('kind = "double_bump"', f'kind = "csv"\ncsv_path = "{tmp_path / "road.csv"}"')
    (tmp_path / "study.toml").write_text(text.replace('output = "y"', 'output = "last_du"'))
    study = load_study(tmp_path / "study.toml")
    with Evaluator.open(study, native_fmu) as evaluator:
        assert evaluator.runner.can_interpolate_inputs
        response = evaluator.response(np.array([0.9, 1.0]), ["area", "last_du", "u"])
    # the FMU integrates u exactly as a line across each step: the trapezoid rule of the samples
    trapezoid = np.concatenate([[0.0], np.cumsum(0.5 * (t[1:] ** 2 + t[:-1] ** 2) * 0.01)])
    np.testing.assert_allclose(response.outputs["area"], trapezoid, rtol=0, atol=1e-14)
    assert abs(trapezoid[-1] - (1 / 3 + 0.01**2 / 6)) < 1e-12  # not the rectangle rule's 0.32835
    # each step's derivative is the secant slope of the road over that step
    np.testing.assert_allclose(response.outputs["last_du"][1:], (t[1:] ** 2 - t[:-1] ** 2) / 0.01, rtol=1e-12)
    np.testing.assert_allclose(response.outputs["u"], t**2, atol=1e-14)


def bump_study(tmp_path, name: str = "u_mid"):
    (tmp_path / "study.toml").write_text(STUDY.read_text().replace('output = "y"', f'output = "{name}"'))
    return load_study(tmp_path / "study.toml")


def raised_cosine(t):
    return np.where(((t >= 0.5) & (t <= 0.75)) | ((t >= 3) & (t <= 3.25)), 0.04 * (1 - np.cos(8 * np.pi * t)), 0.0)


def test_the_road_reaches_an_interpolating_fmu_as_a_quadratic_across_each_step(native_fmu, tmp_path):
    with Evaluator.open(bump_study(tmp_path), native_fmu) as evaluator:
        response = evaluator.response(np.array([0.9, 1.0]), ["u_mid", "u"])
    t = np.arange(101) * 0.01
    # the middle of each step is where a ramp errs most: with the curvature the FMU is on the road there
    np.testing.assert_allclose(response.outputs["u_mid"][1:], raised_cosine(t[:-1] + 0.005), rtol=0, atol=1e-13)
    np.testing.assert_allclose(response.outputs["u"], raised_cosine(t), rtol=0, atol=1e-13)


def test_an_fmu_that_refuses_second_derivatives_gets_the_ramp_with_one_warning(first_order_fmu, tmp_path):
    t = np.arange(101) * 0.01
    with Evaluator.open(bump_study(tmp_path), first_order_fmu) as evaluator:
        with pytest.warns(RuntimeWarning, match="refuses second input derivatives"):
            first = evaluator.response(np.array([0.9, 1.0]), ["u_mid"]).outputs["u_mid"]
        again = evaluator.response(np.array([0.95, 1.0]), ["u_mid"]).outputs["u_mid"]  # no second warning
    ramp = (raised_cosine(t[:-1]) + raised_cosine(t[1:])) / 2
    np.testing.assert_allclose(first[1:], ramp, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(again, first)
    assert np.max(np.abs(ramp - raised_cosine(t[:-1] + 0.005))) > 1e-4  # the ramp really is off the road

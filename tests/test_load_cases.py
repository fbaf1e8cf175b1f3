"""Load cases, objectives aggregated over them, constraints: from one study file, for any FMU."""
from __future__ import annotations

from contextlib import closing

import csv
import dataclasses
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.errors import StudyError
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.metrics import iso2631_wk_rms
from cosim_opt.problem.study_file import load_study

ROOT = Path(__file__).resolve().parents[1]
RIDE = ROOT / "examples" / "ride_and_handling.toml"
DESIGN = np.array([7000.0, 12000.0, 1500.0, 800.0, 120000.0, 70000.0])


def test_each_load_case_replaces_only_its_own_keys():
    study = load_study(RIDE)
    cases = {c.name: c for c in study.cases()}
    assert list(cases) == ["bump30", "bump15", "isoC"]
    assert cases["bump30"].road == study.road and cases["bump30"].simulation == study.simulation
    assert (cases["bump15"].road.speed_m_s, cases["bump15"].road.amplitude_m) == (15.0, 0.08)
    assert (cases["bump15"].simulation.stop_time_s, cases["bump15"].simulation.step_s) == (5.0, 0.01)
    iso = cases["isoC"].road
    assert (iso.kind, iso.iso_class, iso.length_m, iso.seed, iso.speed_m_s) == ("iso8608", "C", 200.0, 3, 20.0)
    assert iso.front_input == "z01" and iso.wheelbase_parameters == ("a", "b")


def test_objectives_and_constraints_aggregate_each_cases_own_simulation(halfcar_fmu):
    study = load_study(RIDE)
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        e = evaluator.evaluate(DESIGN)
        assert e.ok and set(e.cases) == {"bump30", "bump15", "isoC"}
        signals = {case: evaluator.response(DESIGN, ["acc_front", "acc_rear", "defl_front", "defl_rear",
                                                     "tyre_load_front", "tyre_load_rear"], case=case).outputs
                   for case in e.cases}
    for case, s in signals.items():  # each case's values, from its own samples
        v = e.cases[case]
        assert v["comfort_front"] == pytest.approx(iso2631_wk_rms(s["acc_front"], 0.01), rel=1e-12)
        assert v["travel_rear"] == pytest.approx(np.sqrt(np.mean(s["defl_rear"] ** 2)), rel=1e-12)
        assert v["rattle_front"] == pytest.approx(np.max(np.abs(s["defl_front"])), rel=1e-12)
        assert v["contact_rear"] == pytest.approx(np.min(s["tyre_load_rear"]), rel=1e-12)
    per_case = lambda name: [e.cases[c][name] for c in e.cases]  # noqa: E731
    names = [o.name for o in study.objectives]
    assert e.f[names.index("comfort_front")] == max(per_case("comfort_front"))  # aggregate "max"
    assert e.f[names.index("travel_front")] == pytest.approx(np.mean(per_case("travel_front")))  # "mean"
    constraints = [c.name for c in study.constraints]
    assert e.c[constraints.index("rattle_front")] == max(per_case("rattle_front"))  # worst: the largest
    assert e.c[constraints.index("contact_front")] == min(per_case("contact_front"))  # worst: the smallest
    expected_g = (max(per_case("rattle_front")) - 0.075) / 0.075
    assert e.g[constraints.index("rattle_front")] == pytest.approx(expected_g)
    assert e.feasible == bool(np.all(e.g <= 0))
    # the three roads really differ: the slow bump and the random road give other values
    assert len({round(x, 9) for x in per_case("comfort_front")}) == 3


def test_an_objective_may_choose_its_load_cases_and_how_they_add_up(halfcar_fmu, tmp_path):
    text = RIDE.read_text().replace('aggregate = "mean"                      # the mean over the load cases',
                                    'aggregate = "sum"\nload_cases = ["bump30", "isoC"]')
    (tmp_path / "s.toml").write_text(text)
    study = load_study(tmp_path / "s.toml")
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        e = evaluator.evaluate(DESIGN)
    assert "travel_front" not in e.cases["bump15"]
    total = e.cases["bump30"]["travel_front"] + e.cases["isoC"]["travel_front"]
    assert e.f[2] == pytest.approx(total)


def test_load_case_mistakes_are_all_reported_at_once(halfcar_fmu, tmp_path):
    text = RIDE.read_text()
    text = text.replace('name = "bump15"', 'name = "bump30"')  # a duplicate name
    text = text.replace('aggregate = "mean"                      # the mean over the load cases',
                        'aggregate = "median"\nload_cases = ["bump60"]')
    text = text.replace("upper = 0.075\nunit = \"m\"\n\n[[constraints]]\nname = \"rattle_rear\"",
                        "unit = \"m\"\n\n[[constraints]]\nname = \"rattle_rear\"")
    text = text.replace("simulation = { stop_time_s = 9.0 }", "simulation = { stop_time_s = 9.0, step = 1 }")
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(StudyError) as structural:
        load_study(tmp_path / "s.toml")
    assert any("load case 'isoC': simulation: unknown key 'step'" in p for p in structural.value.problems)
    (tmp_path / "s.toml").write_text(text.replace(", step = 1", ""))
    with pytest.raises(StudyError) as e:
        Evaluator.open(load_study(tmp_path / "s.toml"), halfcar_fmu)
    text = "\n".join(e.value.problems)
    assert "load case 'bump30' appears more than once" in text
    assert "objective travel_front: no load case 'bump60'" in text
    assert "aggregate 'median' is not one of max, mean, sum" in text
    assert "constraint rattle_front: give upper and/or lower" in text


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ride_run(halfcar_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("ride") / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(RIDE), "--out", str(out),
                 "--pop-size", "24", "--generations", "4", "--seed", "2", "--workers", "0"]) == 0
    return out


def test_a_constrained_run_shows_feasible_designs_only_with_their_constraints(ride_run):
    rows = read_csv(ride_run / "pareto.csv")
    assert {"rattle_front", "rattle_rear", "contact_front", "contact_rear"} <= set(rows[0])
    for r in rows:
        assert float(r["rattle_front"]) <= 0.075 and float(r["rattle_rear"]) <= 0.075
        assert float(r["contact_front"]) >= 600.0 and float(r["contact_rear"]) >= 600.0
    with closing(sqlite3.connect(ride_run / "run.sqlite")) as db, db:
        stored = db.execute("SELECT x, c, g, cases FROM evaluations WHERE status = 'ok'").fetchall()
    infeasible = [1 for _, _, g, _ in stored if max(json.loads(g)) > 0]
    assert infeasible, "the constraints never bit: the test shows nothing"
    by_x = {tuple(json.loads(x)): (json.loads(c), json.loads(cases)) for x, c, _, cases in stored}
    for r in rows:  # pareto.csv's constraint columns are the worst over the load cases
        c, cases = by_x[tuple(float(r[p]) for p in ("kf1", "kr1", "bf", "br", "kf2", "kr2"))]
        assert float(r["rattle_front"]) == c[0] == max(cases[k]["rattle_front"] for k in cases)
    md = (ride_run / "table2.md").read_text()
    assert "rattle_front [m]" in md and "contact_rear [N]" in md
    page = (ride_run / "report.html").read_text()
    assert "Constraints on the front" in page and "rattle_front" in page
    for case in ("bump30", "bump15", "isoC"):
        assert (ride_run / f"responses_trade_off_vs_reference_{case}.png").stat().st_size > 10_000


def test_a_run_with_no_feasible_design_says_so_and_exits_non_zero(halfcar_fmu, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(RIDE.read_text().replace("upper = 0.075", "upper = 0.001"))
    out = tmp_path / "none"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(tmp_path / "s.toml"), "--out", str(out),
                 "--pop-size", "8", "--generations", "2", "--workers", "0"]) == 1
    err = capsys.readouterr().err
    assert "no design of the run meets every constraint" in err
    assert "the least violating" in err and "rattle_front = " in err and "(upper 0.001)" in err
    assert "Traceback" not in err


def test_a_failed_design_is_worse_for_nsga2_than_any_violation():
    from cosim_opt.optimisers.genetic import FAILED_VIOLATION, pymoo_values
    from cosim_opt.problem.records import Evaluation
    ok = Evaluation(np.zeros(2), np.ones(2), "ok", None, 0.0, g=np.array([1e6, -1.0]), c=np.zeros(2))
    failed = Evaluation.failure(np.zeros(2), 2, 2, "failed", "boom")
    F, G = pymoo_values([ok, failed], 2, 2)
    assert G.shape == (2, 2) and np.all(G[1] == FAILED_VIOLATION) and G[1].sum() > G[0].clip(0).sum()
    F, G = pymoo_values([ok, failed], 2, 0)  # no constraints: one column, failure only
    assert G.tolist() == [[0.0], [FAILED_VIOLATION]]


def test_simulate_reports_every_load_case_and_writes_their_series(halfcar_fmu, tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--study", str(RIDE), "--json", "--out", str(out)]) == 0
    values = json.loads(capsys.readouterr().out)
    assert set(values["load_cases"]) == {"bump30", "bump15", "isoC"}
    assert set(values["constraints"]) == {"rattle_front", "rattle_rear", "contact_front", "contact_rear"}
    assert values["constraints"]["rattle_front"] == max(v["rattle_front"] for v in values["load_cases"].values())
    assert values["feasible"] is True  # the reference design meets them all
    assert values["comfort_front"] == max(v["comfort_front"] for v in values["load_cases"].values())
    for case, steps in (("bump30", 451), ("bump15", 501), ("isoC", 901)):
        series = np.genfromtxt(out / f"timeseries_{case}.csv", delimiter=",", names=True)
        assert len(series) == steps and "tyre_load_front" in series.dtype.names
        assert np.min(series["tyre_load_front"]) == pytest.approx(values["load_cases"][case]["contact_front"])


def test_a_study_without_load_cases_is_one_named_default():
    from cosim_opt.problem.study import paper_study
    study = paper_study()
    (case,) = study.cases()
    assert case.name == "default" and case.road == study.road and case.simulation == study.simulation
    assert dataclasses.replace(study, load_cases=(case,)).cases() == (case,)

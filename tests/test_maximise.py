"""sense = "max": maximising K = -J finds what minimising J finds (the same designs, picks and
hypervolume), while K is stored, shown and exported as its own value. On ZDT1 through the
ask/tell loop with an in-memory store (no FMU); one end-to-end run on the half car."""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from moocore import hypervolume as moocore_hypervolume
from pymoo.problems import get_problem

from fakes import FakeRunner, Killed, killed_after
from fakes import FakeStore as Store

from cosim_opt.outputs.progress import Progress
from cosim_opt.optimisers import algorithms
from cosim_opt.optimisers.loop import optimise, result_set
from cosim_opt.optimisers.pareto import hypervolume, hypervolume_scale
from cosim_opt.optimisers.settings import Settings
from cosim_opt.outputs import report
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, Study, paper_study

ZDT1 = get_problem("zdt1", n_var=6)
SHIFT = 11.0  # ZDT1's f2 lies in [0, 10]: J = f2 - 11 is negative, K = -J = 11 - f2 positive


def study(sense: str) -> Study:
    """ZDT1's box; objective "f1" is J = f2 - 11 (sense "min") or K = 11 - f2 (sense "max")."""
    return dataclasses.replace(
        paper_study(), name=f"zdt1_{sense}",
        design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(ZDT1.n_var)),
        objectives=(Objective("f0", "y0"), Objective("f1", "y1", sense=sense)))


MINIMISED, MAXIMISED = study("min"), study("max")


def zdt1(X: np.ndarray) -> np.ndarray:
    return ZDT1.evaluate(np.atleast_2d(X), return_values_of=["F"])


def reported(sense: str) -> Callable[[np.ndarray], np.ndarray]:
    """ZDT1, its second objective reported as the study's own value: J = f2 - 11 or K = 11 - f2."""
    def objectives(X: np.ndarray) -> np.ndarray:
        f1, f2 = zdt1(X).T
        return np.column_stack([f1, SHIFT - f2 if sense == "max" else f2 - SHIFT])
    return objectives


def run(sense: str, settings: Settings, store: Store | None = None, kill_after: int | None = None) -> Store:
    store = Store() if store is None else store
    on_generation = None if kill_after is None else killed_after(kill_after)
    optimise(study(sense), FakeRunner(reported(sense)), settings, store, on_generation=on_generation)
    return store


def xs(evaluations: list[Evaluation]) -> list[list[float]]:
    return [e.x.tolist() for e in evaluations]


NSGA2 = Settings(pop_size=12, generations=6, seed=3)


@pytest.mark.parametrize("name", ["nsga2", "smsemoa", "moead"])
def test_maximising_minus_j_finds_the_designs_that_minimising_j_finds(name, monkeypatch):
    from pymoo.util.ref_dirs import get_reference_directions
    # MOEA/D's directions on a lattice, not Riesz energy's (seconds to compute): the loop takes either
    monkeypatch.setattr(algorithms, "reference_directions", lambda n_objectives, settings:
                        get_reference_directions("das-dennis", n_objectives, n_partitions=settings.pop_size - 1))
    settings = dataclasses.replace(NSGA2, algorithm=name)
    minimised, maximised = run("min", settings), run("max", settings)
    assert xs(maximised.evaluations()) == xs(minimised.evaluations())  # every design asked, in order
    # stored as its own value: K = 11 - f2 > 0, from ZDT1 itself
    stored = np.array([e.f for e in maximised.evaluations()])
    np.testing.assert_array_equal(stored[:, 1], SHIFT - zdt1(np.array(xs(maximised.evaluations())))[:, 1])
    assert np.all(stored[:, 1] > 0)
    front_min, front_max = result_set(MINIMISED, minimised, 12), result_set(MAXIMISED, maximised, 12)
    assert xs(front_max) == xs(front_min) and front_max
    np.testing.assert_array_equal([e.f for e in front_max], [e.f * [1, -1] for e in front_min])
    # the same hypervolume every generation, though the maximised values are positive
    assert [g.hypervolume for g in maximised.records] == [g.hypervolume for g in minimised.records]
    assert all(g.hypervolume > 0 for g in maximised.records)
    assert maximised.scale[1] < 0 < maximised.scale[0]  # from a front whose J = -K is all negative


def test_the_best_of_a_maximised_objective_is_its_largest_value_and_the_progress_line_shows_it():
    minimised, maximised = run("min", NSGA2), run("max", NSGA2)
    for g_min, g_max in zip(minimised.records, maximised.records):
        np.testing.assert_array_equal(g_max.best, g_min.best * [1, -1])
    # NSGA-II keeps each objective's extreme: the best so far is the largest K ever evaluated
    last = maximised.records[-1]
    assert last.best[1] == max(e.f[1] for e in maximised.evaluations()) > 0
    assert last.best[0] == min(e.f[0] for e in maximised.evaluations())
    line = io.StringIO()
    Progress(MAXIMISED, line)(last, NSGA2)
    assert f"best f0 {last.best[0]:.4g} f1 (max) {last.best[1]:.4g}  HV" in line.getvalue()


def test_a_maximising_run_resumes_and_replays_as_if_never_stopped():
    whole = run("max", NSGA2)
    resumed = Store()
    with pytest.raises(Killed):
        run("max", NSGA2, resumed, kill_after=3)
    run("max", NSGA2, resumed)  # from its saved state
    replayed = Store()
    with pytest.raises(Killed):
        run("max", NSGA2, replayed, kill_after=3)
    replayed.state = b"written by another pymoo"
    run("max", NSGA2, replayed)  # from its seed, told the stored (own) values in the minimisation view
    for store in (resumed, replayed):
        assert xs(store.evaluations()) == xs(whole.evaluations())
        np.testing.assert_array_equal(store.population, whole.population)
        assert [g.hypervolume for g in store.records] == [g.hypervolume for g in whole.records]


def test_the_hypervolume_of_a_maximised_objective_is_the_area_up_to_zero_normalised_by_the_first_front():
    # cost minimised, grip maximised; the first front: (2, 0.8) and (3, 0.9)
    own = np.array([[2.0, 0.8], [3.0, 0.9]])
    minimised = own * [1, -1]
    scale = hypervolume_scale(minimised)
    np.testing.assert_array_equal(scale, [3.0, -0.8])
    # by hand, in the own values: reference cost 2 x 3 = 6 and grip 0; the staircase of the two
    # designs' boxes, over the box of the first front's worst values (3 x 0.8)
    area = (6 - 2) * (0.8 - 0) + (6 - 3) * (0.9 - 0.8)
    assert hypervolume(minimised, scale) == pytest.approx(area / (3 * 0.8), rel=1e-12)
    # normalised: grip in other units (per mille) changes nothing
    thousand = minimised * [1, 1000]
    assert hypervolume(thousand, hypervolume_scale(thousand)) == pytest.approx(hypervolume(minimised, scale), rel=1e-12)


def test_a_positive_scale_keeps_the_arithmetic_of_the_runs_before_maximising():
    rng = np.random.default_rng(5)
    F = rng.uniform(0.5, 3.0, (20, 3))
    scale = hypervolume_scale(F[:5])
    assert np.all(scale > 0)
    assert hypervolume(F, scale) == float(moocore_hypervolume(F / scale, ref=np.full(3, 2.0)))  # exactly


def fronts() -> tuple[report.Front, report.Front]:
    minimised, maximised = run("min", NSGA2), run("max", NSGA2)
    members_min, members_max = result_set(MINIMISED, minimised, 12), result_set(MAXIMISED, maximised, 12)
    return (report.Front.of(np.array(xs(members_min)), np.array([e.f for e in members_min]),
                            minimisation_view=MINIMISED.minimisation_view),
            report.Front.of(np.array(xs(members_max)), np.array([e.f for e in members_max]),
                            minimisation_view=MAXIMISED.minimisation_view))


def test_the_level_diagrams_pick_the_same_designs_and_pareto_csv_holds_the_own_values(tmp_path):
    front_min, front_max = fronts()
    np.testing.assert_array_equal(front_max.X, front_min.X)  # the same order: best trade-off first
    assert front_max.picks.labels() == front_min.picks.labels()
    np.testing.assert_array_equal(front_max.picks.norm, front_min.picks.norm)
    np.testing.assert_array_equal(front_max.normalised(), front_min.normalised())
    # pick B is the design of the largest K; every normalised column is 0 at its best, 1 at its worst
    b = front_max.picks.labels()["B"]
    assert front_max.F[b, 1] == front_max.F[:, 1].max()
    Jbar = front_max.normalised()
    assert Jbar[np.argmax(front_max.F[:, 1]), 1] == 0.0 and Jbar[np.argmin(front_max.F[:, 1]), 1] == 1.0
    assert Jbar[np.argmin(front_max.F[:, 0]), 0] == 0.0
    rows_of = {}
    for sense, s, front in (("min", MINIMISED, front_min), ("max", MAXIMISED, front_max)):
        text = report.write_pareto_csv(tmp_path / f"{sense}.csv", s, front)
        rows_of[sense] = list(csv.DictReader(io.StringIO(text)))
    for row_min, row_max in zip(rows_of["min"], rows_of["max"], strict=True):
        assert float(row_max["f1"]) == -float(row_min["f1"]) > 0  # K itself, never negated
        assert [row_max[k] for k in ("label", "x0", "f0", "f0_norm", "f1_norm", report.NORM)] == \
               [row_min[k] for k in ("label", "x0", "f0", "f0_norm", "f1_norm", report.NORM)]


def test_table_2_and_the_explorer_show_the_own_values_and_rank_the_maximised_best_as_best(tmp_path):
    _, front = fronts()
    reference = Evaluation(front.X[0], front.F[0], "ok", None, 0.0)
    rows = report.summary_rows(MAXIMISED, front, front.X[0], reference)
    assert [r["meaning"] for r in rows] == ["min f0", "max f1", "trade-off", "the FMU's start values"]
    of_a_system = report.summary_rows(dataclasses.replace(MAXIMISED, fmu="car.ssp"), front, front.X[0], reference)
    assert of_a_system[-1]["meaning"] == "the system's bound values"  # an SSP system's reference design
    assert rows[1]["f1"] == front.F[:, 1].max()
    assert rows[-1][report.NORM] == pytest.approx(float(front.picks.norm[0]))  # the norm of a design, own values in
    pareto_text = report.write_pareto_csv(tmp_path / "pareto.csv", MAXIMISED, front)
    page = report.explorer_html(MAXIMISED, front, pareto_text, {"cases": {}}, {})
    data = json.loads(re.search(r'id="explorer-data">(.*?)</script>', page, re.S).group(1))
    assert [o["sense"] for o in data["objectives"]] == ["min", "max"]
    np.testing.assert_array_equal(data["F"], front.F)  # the own values, for the axes
    np.testing.assert_array_equal(data["Jbar"], front.normalised())  # what the norms and brushing use
    assert data["Jbar"][int(np.argmax(front.F[:, 1]))][1] == 0.0


@pytest.mark.slow  # fits Gaussian processes round after round
def test_the_surrogate_maximises_as_it_minimises():
    settings = Settings(algorithm="surrogate", max_evaluations=16, initial_designs=8, batch_size=4, seed=2)
    minimised, maximised = run("min", settings), run("max", settings)
    assert xs(maximised.evaluations()) == xs(minimised.evaluations())
    assert [g.hypervolume for g in maximised.records] == [g.hypervolume for g in minimised.records]
    assert [g.model_error for g in maximised.records] == [g.model_error for g in minimised.records]


def half_car_study(tmp_path: Path, sense: str) -> Path:
    """The paper's half car with two objectives: J1, and K over the rear body's two-norm J2
    (a constraint that never binds): J2 - 100 minimised, or 100 - J2 maximised."""
    head = (Path(__file__).resolve().parents[1] / "examples" / "paper.toml").read_text().split("[[objectives]]")[0]
    k = 'expression = "J2 - 100"' if sense == "min" else 'expression = "100 - J2"\nsense = "max"'
    path = tmp_path / f"{sense}.toml"
    path.write_text(head.replace('name = "paper"', f'name = "{sense}"') + f"""
[[objectives]]
name = "J1"
output = "acc_front"
metric = "two_norm"

[[objectives]]
name = "K"
{k}

[[constraints]]
name = "J2"
output = "acc_rear"
metric = "two_norm"
upper = 1000000.0
""")
    return path


@pytest.mark.slow  # two half-car runs
def test_a_maximising_run_through_the_command_line_reports_its_own_values(halfcar_fmu, tmp_path, capsys):
    from cosim_opt.cli import main
    out, lines = {}, {}
    for sense in ("min", "max"):
        out[sense] = tmp_path / f"run_{sense}"
        assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(half_car_study(tmp_path, sense)), "--out",
                     str(out[sense]), "--pop-size", "8", "--generations", "3", "--seed", "2", "--workers", "0"]) == 0
        lines[sense] = capsys.readouterr().err

    def table(sense: str, name: str) -> list[dict[str, str]]:
        return list(csv.DictReader(io.StringIO((out[sense] / name).read_text(encoding="utf-8"))))

    pareto_min, pareto_max = table("min", "pareto.csv"), table("max", "pareto.csv")
    assert len(pareto_min) == len(pareto_max) > 0
    for row_min, row_max in zip(pareto_min, pareto_max):
        assert float(row_max["K"]) == -float(row_min["K"]) > 0  # 100 - J2 itself
        assert float(row_max["K"]) == pytest.approx(100 - float(row_max["J2"]), rel=1e-12)
        same = ["label", "kf1", "kr1", "bf", "br", "kf2", "kr2", "J1", "J1_norm", "K_norm", report.NORM, "J2"]
        assert [row_max[c] for c in same] == [row_min[c] for c in same]
    history_min, history_max = table("min", "history.csv"), table("max", "history.csv")
    assert [h["hypervolume"] for h in history_max] == [h["hypervolume"] for h in history_min]
    best = float(history_max[-1]["best_K"])
    assert best == -float(history_min[-1]["best_K"]) > 0
    last_line = next(line for line in lines["max"].splitlines() if line.startswith("gen    3/3"))
    assert f"K (max) {best:.4g}  HV" in last_line
    summary = {r["design"]: r for r in table("max", "table2.csv")}
    assert summary["B"]["meaning"] == "max K"
    assert float(summary["B"]["K"]) == max(float(r["K"]) for r in pareto_max)
    for sense in ("min", "max"):  # the same design leaves: pick B, the largest K
        assert main(["export", str(out[sense]), "--design", "B", "--out", str(tmp_path / f"b_{sense}.toml")]) == 0
    exported = [(tmp_path / f"b_{sense}.toml").read_text().splitlines()[1:] for sense in ("min", "max")]
    assert exported[0] == exported[1] and exported[0]  # after the line naming the study


@pytest.mark.slow  # starts a browser
def test_the_explorer_puts_a_maximised_objectives_largest_value_at_the_bottom_of_its_level_diagram(tmp_path):
    import shutil
    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine")
    _, front = fronts()
    explorer = report.explorer_html(MAXIMISED, front, report.write_pareto_csv(tmp_path / "pareto.csv", MAXIMISED,
                                                                              front), {"cases": {}}, {})
    report.write_html(tmp_path, MAXIMISED, report.format_summary(MAXIMISED, []), {}, [], [], "", explorer)
    # the 1-norm by hand from the own values: f0 from its smallest, K from its largest
    F = front.F
    expected = (F[:, 0] - F[:, 0].min()) / np.ptp(F[:, 0]) + (F[:, 1].max() - F[:, 1]) / np.ptp(F[:, 1])
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"], headless=True)
        page = browser.new_page()
        page.goto((tmp_path / "report.html").as_uri())
        page.wait_for_selector("body[data-explorer='ready']")
        page.select_option("#norm", "1")
        svg = page.locator("svg[data-panel='f1']")
        title = svg.locator("text.axis-title").first.text_content()
        y0, y1 = map(float, svg.get_attribute("data-y-domain").split(","))
        box = svg.locator("rect.plot-area")
        top, height = float(box.get_attribute("y")), float(box.get_attribute("height"))
        cy = page.eval_on_selector_all("svg[data-panel='f1'] circle.mark",
                                       "els => els.map(e => [+e.getAttribute('data-design'), +e.getAttribute('cy')])")
        browser.close()
    shown = np.zeros(len(cy))
    for i, y in cy:
        shown[int(i)] = y0 + (top + height - y) / height * (y1 - y0)
    np.testing.assert_allclose(shown, expected, atol=1e-9 * y1)
    assert title == "f1 (max)"

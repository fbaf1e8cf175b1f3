"""A robust run's report and explorer show each design's time responses as a band over its
samples (the median and the 5-95 % percentiles at every output and time), its statistics with
their standard errors, and Level Diagrams of the statistics that say which statistic they are.

Fast tests reduce known samples against numpy, drive RobustRunner.responses on a fake runner,
and run small campaigns on a model without an FMU (every runner the evaluator opens is a
FakeModel, as tests/test_robust_campaigns.py does); the slow ones run the native C FMU and
drive the explorer in Debian's chromium."""
from __future__ import annotations

import dataclasses
import json
import re
import shutil
import sqlite3

import numpy as np
import pytest

from cosim_opt.campaigns import optimisation
from cosim_opt.execution import robust
from cosim_opt.execution.robust import RobustRunner, band_names
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.statistics import response_band
from cosim_opt.problem.study import DesignVariable, Simulation, Study
from cosim_opt.problem.uncertainty import Robustness, Uncertain
from fakes import FakeModel, tunable

OUTPUTS = ("y1", "y2")
VARIABLES = {**tunable(("a", "m", "u"), "0.5"),
             **{n: dataclasses.replace(v, causality="output", variability="continuous", start=None)
                for n, v in tunable(OUTPUTS, "0").items()}}
SAMPLES = 8
STUDY = Study("robust", Simulation(0.5, 0.05, 0.05), design_variables=(DesignVariable("a", 0.0, 1.0),),
              objectives=(Objective("J1", "y1", "mean"), Objective("J2", "y2", "mean", statistic="quantile", q=0.9)),
              robust=Robustness(SAMPLES, "sobol", 3, uncertain=(Uncertain("m", "normal", mean=0.0, std=0.1),
                                                                Uncertain("u", "uniform", low=-0.1, high=0.1,
                                                                          relative=True))))
PLAIN = dataclasses.replace(STUDY, robust=None, objectives=(Objective("J1", "y1", "mean"), Objective("J2", "y2", "mean")))
SETTINGS = Settings(pop_size=6, generations=2, seed=4)


def law(t: np.ndarray, p: dict[str, float], outputs: list[str]) -> np.ndarray:
    """Outputs that grow in time and scatter with the sample's m and u: a band of some width."""
    y = {"y1": ((p["a"] - 0.2) ** 2 + p["m"] + p["u"]) * (1 + t),
         "y2": ((p["a"] - 0.8) ** 2 - p["m"] * p["a"]) * (1 + t * t)}
    return np.column_stack([y[o] for o in outputs])


class Model(FakeModel):
    guid = "{fake}"
    loop_info = {"loop": "fake"}


@pytest.fixture
def models(monkeypatch, tmp_path) -> dict:
    """Every runner the evaluator opens is a Model; `simulated` counts its simulations."""
    state = {"simulated": 0}

    def counted(t, p, outputs):
        state["simulated"] += 1
        return law(t, p, outputs)

    monkeypatch.setattr("cosim_opt.problem.evaluator.open_runner", lambda path, **_: Model(VARIABLES, counted))
    (tmp_path / "fake.fmu").write_bytes(b"not an FMU: every runner is a FakeModel")
    return state


def explorer_data(run_dir) -> dict:
    text = (run_dir / "report.html").read_text()
    found = re.search(r'<script type="application/json" id="explorer-data">(.*?)</script>', text, re.S)
    assert found is not None
    return json.loads(found.group(1).replace("<\\/", "</"))


# -- the reduction ------------------------------------------------------------------------------

def test_the_band_is_numpys_median_and_5_and_95_percentiles_at_every_output_and_time():
    rng = np.random.default_rng(3)
    samples = rng.normal(size=(32, 4, 451)) * np.linspace(0.1, 2.0, 451)
    band = response_band(samples)
    assert band.shape == (3, 4, 451)
    for row, percentile in enumerate((50, 5, 95)):
        for output in range(4):
            for time in (0, 200, 450):
                assert band[row, output, time] == pytest.approx(np.percentile(samples[:, output, time], percentile))


def test_on_101_evenly_spread_samples_the_band_is_their_5th_50th_and_95th_value():
    values = np.arange(101.0)[:, None, None] + np.array([[0.0, 10.0], [-3.0, 7.5]])[None]  # shifts by output and time
    band = response_band(values)
    np.testing.assert_allclose(band[0], 50.0 + values[0])
    np.testing.assert_allclose(band[1], 5.0 + values[0])
    np.testing.assert_allclose(band[2], 95.0 + values[0])


def test_a_band_contains_its_median():
    samples = np.random.default_rng(5).lognormal(size=(16, 3, 200))
    median, low, high = response_band(samples)
    assert np.all(low <= median) and np.all(median <= high) and np.all(low < high)


class SampleResponses:
    """An inner runner whose responses of a row [a, s] are a (s + 1) t, a row per output; sample 3 of a
    design with a > 1 fails. It records how many rows each call was given."""

    name = "fake"
    live_workers = 1

    def __init__(self) -> None:
        self.calls: list[int] = []

    def responses(self, X, on_result):
        self.calls.append(len(X))
        t = np.linspace(0.0, 1.0, 11)
        for j in reversed(range(len(X))):  # out of order, as workers finish
            a, s = X[j]
            on_result(j, None if a > 1 and s == 3 else {"default": np.vstack([a * (s + 1) * t, -a * t])})


def test_a_robust_runner_gives_each_design_the_band_of_its_samples_responses_holding_a_few_designs_at_once(
        monkeypatch):
    monkeypatch.setattr(robust, "BAND_ROWS_AT_ONCE", 2 * SAMPLES)
    inner = SampleResponses()
    runner = RobustRunner(inner, STUDY)
    got = {}
    runner.responses(np.array([[0.5], [2.0], [0.25], [1.0], [0.75]]), lambda i, r: got.__setitem__(i, r))
    assert inner.calls == [2 * SAMPLES, 2 * SAMPLES, SAMPLES]  # two designs' samples at a time
    assert got[1] is None  # a sample failed: no band (the report simulates it in-process and says why)
    t = np.linspace(0.0, 1.0, 11)
    for i, a in ((0, 0.5), (2, 0.25), (3, 1.0), (4, 0.75)):
        samples = np.array([np.vstack([a * (s + 1) * t, -a * t]) for s in range(SAMPLES)])
        np.testing.assert_allclose(got[i]["default"], np.quantile(samples, [0.5, 0.05, 0.95], axis=0).reshape(6, -1))


def test_a_bands_rows_are_named_medians_first():
    assert band_names(["y1", "y2"]) == ["y1 (median)", "y2 (median)", "y1 (q05)", "y2 (q05)", "y1 (q95)",
                                        "y2 (q95)"]


# -- a robust run's report --------------------------------------------------------------------

@pytest.fixture
def plots(monkeypatch) -> list:
    """The figures a report asks for, not drawn (an empty file each: the fast layer imports no
    matplotlib; test_the_trade_off_figure_shades_the_band draws one)."""
    asked: list = []

    def recorded(folder, wanted, *args, **kwargs):
        asked.extend(wanted)
        for plot in wanted:
            (folder / plot.file).write_bytes(b"")
        return [plot.file for plot in wanted]

    monkeypatch.setattr("cosim_opt.outputs.report.draw_all", recorded)
    return asked


def test_a_robust_runs_report_holds_each_front_designs_band_and_its_standard_errors(models, plots, tmp_path):
    out = tmp_path / "run"
    optimisation.start(STUDY, tmp_path / "fake.fmu", SETTINGS, out, workers=0)
    data = explorer_data(out)
    r = data["robust"]
    assert r["samples"] == SAMPLES and r["statistics"] == ["mean", "q90"]
    assert len(r["errors"]) == len(data["F"]) and all(e > 0 for row in r["errors"] for e in row)
    t = np.array(data["responses"]["times"]["default"])
    drawn = STUDY.robust.drawn()
    for i, (a,) in enumerate(data["X"]):
        m, u = drawn[:, 0], 0.5 * (1 + drawn[:, 1])
        y1 = ((a - 0.2) ** 2 + m + u)[:, None] * (1 + t)  # every sample's y1 over time
        low, high = r["bands"][i]["default"]["y1"]
        np.testing.assert_allclose(low, np.quantile(y1, 0.05, axis=0), rtol=1e-5)
        np.testing.assert_allclose(high, np.quantile(y1, 0.95, axis=0), rtol=1e-5)
        np.testing.assert_allclose(data["responses"]["designs"][i]["default"]["y1"], np.median(y1, axis=0), rtol=1e-5)
    # the Level Diagrams say which statistic each objective is; the trade-off design's figure has its band
    levels = next(p for p in plots if p.file == "level_diagrams_objectives.png")
    assert [label for label, _ in levels.args[0]] == ["J1 (mean)", "J2 (q90)"]
    figure = next(p for p in plots if p.file == "responses_trade_off_vs_reference.png")
    (label, band), = figure.args[5].values()
    assert f"5-95 % of {SAMPLES} samples" in label and set(band) == set(OUTPUTS)
    assert "over 8 samples" in figure.args[3]


def test_cosim_opt_report_of_a_robust_run_reads_the_bands_from_the_store_and_simulates_nothing(models, plots, tmp_path):
    out = tmp_path / "run"
    optimisation.start(STUDY, tmp_path / "fake.fmu", SETTINGS, out, workers=0)
    first = explorer_data(out)
    with sqlite3.connect(out / "run.sqlite") as db:
        names = {json.loads(n)[0] for n, in db.execute("SELECT outputs FROM responses")}
        (designs,), = db.execute("SELECT COUNT(DISTINCT x_key) FROM responses").fetchall()
    assert names == {"y1 (median)"} and designs == len(first["F"]) + 1  # the front's bands and the reference's
    before = models["simulated"]
    optimisation.rebuild(out, out=tmp_path / "again")
    # the reference design's statistics come from the samples table; only its nominal run is simulated
    assert models["simulated"] - before <= 1
    assert explorer_data(tmp_path / "again")["robust"] == first["robust"]


def test_a_plain_runs_report_has_no_band_and_its_level_diagrams_name_no_statistic(models, plots, tmp_path):
    out = tmp_path / "run"
    optimisation.start(PLAIN, tmp_path / "fake.fmu", SETTINGS, out, workers=0)
    data = explorer_data(out)
    assert "robust" not in data and set(data["responses"]["designs"][0]["default"]) == set(OUTPUTS)
    levels = next(p for p in plots if p.file == "level_diagrams_objectives.png")
    assert [label for label, _ in levels.args[0]] == ["J1", "J2"]
    figure = next(p for p in plots if p.file == "responses_trade_off_vs_reference.png")
    assert len(figure.args) == 5  # no bands


def test_the_trade_off_figure_shades_the_band_under_its_median():
    from matplotlib.collections import PolyCollection
    from cosim_opt.outputs import figures
    t = np.linspace(0.0, 1.0, 11)
    median = {"y1": t, "y2": -t}
    band = ("design E, 5-95 % of 8 samples", {"y1": (t - 0.1, t + 0.2), "y2": (-t - 0.3, -t + 0.1)})
    fig = figures.time_responses(t, {"design E (trade-off), median": median, "reference design, median": median},
                                 {}, "title", None, {"design E (trade-off), median": band})
    for ax, name in zip(fig.axes, ("y1", "y2")):
        shaded, = [c for c in ax.collections if isinstance(c, PolyCollection)]
        ys = shaded.get_paths()[0].vertices[:, 1]
        assert ys.min() == pytest.approx(band[1][name][0].min()) and ys.max() == pytest.approx(band[1][name][1].max())
        assert band[0] in [text.get_text() for text in ax.get_legend().get_texts()]


# -- through the real stack: the native C FMU (y = p q t), worker processes, the explorer in chromium --

NATIVE_STUDY = """name = "robust_band"
[simulation]
stop_time_s = 1.0
step_s = 0.01
output_interval_s = 0.01
[[inputs]]
input = "u"
signal = "constant"
value = 0.0
[[design_variables]]
parameter = "p"
low = 0.9
high = 1.0
[[objectives]]
name = "J"
output = "y"
metric = "final"
[[objectives]]
name = "Jq"
output = "y"
metric = "final"
statistic = "quantile"
q = 0.9
[robust]
samples = 8
[[robust.uncertain]]
parameter = "q"
distribution = "normal"
mean = 1.0
std = 0.2
"""


@pytest.fixture(scope="module")
def native_run(native_fmu, tmp_path_factory):
    """A robust run of the native FMU on two worker processes (its bands simulated on them)."""
    from cosim_opt.cli import main
    folder = tmp_path_factory.mktemp("robust_band")
    (folder / "study.toml").write_text(NATIVE_STUDY)
    assert main(["run", "--fmu", str(native_fmu), "--study", str(folder / "study.toml"), "--out", str(folder / "run"),
                 "--pop-size", "4", "--generations", "2", "--workers", "2"]) == 0
    return folder / "run"


@pytest.mark.slow
def test_a_robust_runs_report_html_holds_each_designs_band_over_the_samples_it_stored(native_run):
    from cosim_opt.campaigns.cells import design_key
    data = explorer_data(native_run)
    assert data["robust"]["samples"] == 8 and data["robust"]["statistics"] == ["mean", "q90"]
    with sqlite3.connect(native_run / "run.sqlite") as db:
        stored = {(key, s): json.loads(f)[0] for key, s, f in db.execute("SELECT x_key, sample, f FROM samples")}
    t = np.array(data["responses"]["times"]["default"])
    for i, x in enumerate(data["X"]):
        finals = np.array([stored[(design_key(np.array(x)), s)] for s in range(8)])  # y(1 s) = p q of each sample
        low, high = data["robust"]["bands"][i]["default"]["y"]
        median = data["responses"]["designs"][i]["default"]["y"]
        assert t[-1] == pytest.approx(1.0)
        assert [low[-1], median[-1], high[-1]] == pytest.approx(list(np.quantile(finals, [0.05, 0.5, 0.95])), rel=1e-5)
        assert np.all(np.array(low) <= np.array(median)) and np.all(np.array(median) <= np.array(high))
    html = (native_run / "report.html").read_text()
    assert "over 8 samples" in html  # the trade-off figure's title, and the explorer's note


@pytest.fixture
def page(native_run):
    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine (.ci/run installs Debian's chromium)")
    with sync_api.sync_playwright() as p:  # Debian's chromium: nothing downloads a browser
        browser = p.chromium.launch(executable_path=chromium, headless=True,
                                    args=["--no-sandbox", "--disable-gpu", "--no-first-run",
                                          "--disable-background-networking", "--disable-component-update"])
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        page = context.new_page()
        page.problems = []
        page.on("console", lambda m: page.problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: page.problems.append(str(e)))
        page.goto((native_run / "report.html").as_uri())
        page.wait_for_selector("body[data-explorer='ready']")
        yield page
        assert page.problems == [], page.problems
        context.close()
        browser.close()


@pytest.mark.slow
def test_clicking_a_design_of_a_robust_run_draws_its_band_and_lists_its_statistics_with_their_errors(
        page, native_run):
    data = explorer_data(native_run)
    page.locator("svg[data-panel='J'] circle.mark[data-design='0']").dispatch_event("click")  # marks may overlap
    detail = page.locator("#design-detail")
    band = detail.locator("svg.response polygon.band")
    assert band.count() == 1 and band.get_attribute("data-output") == "y"
    # the band's outline lies around the median's: above and below it at every time shown
    ys = lambda points: np.array([float(p.split(",")[1]) for p in points.split()])  # noqa: E731
    outline = ys(band.get_attribute("points"))
    median = ys(detail.locator("svg.response polyline.design-line").get_attribute("points"))
    upper, lower = outline[:len(median)], outline[len(median):][::-1]  # pixels: up is smaller
    assert np.all(upper <= median + 0.05) and np.all(median <= lower + 0.05) and np.any(lower - upper > 1)
    for k, name in enumerate(("J", "Jq")):
        row = detail.locator(f"tr[data-name='{name}']")
        assert float(row.get_attribute("data-se")) == pytest.approx(data["robust"]["errors"][0][k])
        assert "± " in row.inner_text() and ("mean" if k == 0 else "q90") in row.inner_text()
    assert "over 8 samples" in detail.locator("#samples-note").inner_text()
    assert page.locator("svg[data-panel='Jq'] .axis-title").first.text_content() == "Jq (q90)"
    detail.screenshot(path="/tmp/i31/explorer_robust_detail.png")

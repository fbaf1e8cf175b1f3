"""The interactive Level Diagrams explorer in report.html, driven in headless Chromium by
Playwright: brushing, the norm switch, a design's detail, the CSV export; checked against
numpy on pareto.csv. Offline: no console error, no network request."""
from __future__ import annotations

import csv
import shutil
import urllib.parse

import numpy as np
import pytest

from cosim_opt.cli import main

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
OBJECTIVES = ["J1", "J2", "J3", "J4"]
VARIABLES = ["kf1", "kr1", "bf", "br", "kf2", "kr2"]


pytestmark = pytest.mark.slow  # each test starts a browser (and the last one runs an optimisation)
OUTPUTS = ["acc_front", "acc_rear", "defl_front", "defl_rear"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """report.html of a synthetic front of 40 designs of the paper's study, built by the same
    functions a run calls (no FMU, no simulation): the explorer sees what a run would give it."""
    from cosim_opt.outputs import report
    from cosim_opt.problem.study import paper_study
    study, n = paper_study(), 40
    rng = np.random.default_rng(6)
    low, high = study.bounds()
    X = low + rng.random((n, len(low))) * (high - low)
    F = np.column_stack([20 + 16 * rng.random(n), 18 + 19 * rng.random(n), 0.34 + 0.15 * rng.random(n),
                         0.34 + 0.16 * rng.random(n)])
    front = report.Front.of(X, F)
    out = tmp_path_factory.mktemp("explorer")
    pareto_text = report.write_pareto_csv(out / "pareto.csv", study, front)
    t = np.linspace(0.0, 4.5, 451)

    def wave(k: int, amplitude: float) -> np.ndarray:
        return amplitude * np.sin(2 * np.pi * (1 + k % 3) * t) * np.exp(-t)

    responses = {"cases": {"default": {
        "times": t, "outputs": OUTPUTS,
        "designs": [{o: wave(j, (1 + front.F[i, 0] / 40) * 10 ** -(j // 2 * 2)) for j, o in enumerate(OUTPUTS)}
                    for i in range(n)],
        "reference": {o: wave(j, 1.2 * 10 ** -(j // 2 * 2)) for j, o in enumerate(OUTPUTS)}}}}
    units = {"acc_front": "m/s2", "acc_rear": "m/s2", "defl_front": "m", "defl_rear": "m"}
    explorer = report.explorer_html(study, front, pareto_text, responses, units)
    report.write_html(out, study, report.format_summary(study, []), {}, [], [], "", explorer)
    return out


@pytest.fixture(scope="module")
def front(run_dir):
    with open(run_dir / "pareto.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    F = np.array([[float(r[k]) for k in OBJECTIVES] for r in rows])
    X = np.array([[float(r[k]) for k in VARIABLES] for r in rows])
    span = np.where(F.max(0) > F.min(0), F.max(0) - F.min(0), 1.0)
    J = (F - F.min(0)) / span
    return {"rows": rows, "F": F, "X": X, "norm": {"1": np.abs(J).sum(1), "2": np.linalg.norm(J, axis=1),
                                                   "inf": np.abs(J).max(1)},
            "lines": (run_dir / "pareto.csv").read_bytes().decode().split("\r\n")}


@pytest.fixture
def page(run_dir):
    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine (.ci/run installs Debian's chromium)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS, headless=True)
        context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
        page = context.new_page()
        page.problems, page.requests = [], []
        page.on("console", lambda m: page.problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: page.problems.append(str(e)))
        page.on("request", lambda r: page.requests.append(r.url))
        page.goto((run_dir / "report.html").as_uri())
        page.wait_for_selector("body[data-explorer='ready']")
        yield page
        assert page.problems == [], page.problems  # no console error
        assert [u for u in page.requests if not u.startswith(("file:", "data:"))] == []  # nothing fetched
        context.close()
        browser.close()


def drag(page, panel: str, x_range, y_range) -> None:
    """Drag a rectangle over the data region x_range x y_range of a panel."""
    svg = page.locator(f"svg[data-panel='{panel}']")
    box = svg.locator("rect.plot-area").bounding_box()
    x0, x1 = map(float, svg.get_attribute("data-x-domain").split(","))
    y0, y1 = map(float, svg.get_attribute("data-y-domain").split(","))
    px = lambda v: box["x"] + (v - x0) / (x1 - x0) * box["width"]  # noqa: E731
    py = lambda v: box["y"] + box["height"] - (v - y0) / (y1 - y0) * box["height"]  # noqa: E731
    page.mouse.move(px(x_range[0]), py(y_range[1]))
    page.mouse.down()
    page.mouse.move(px(x_range[1]), py(y_range[0]), steps=5)
    page.mouse.up()


def between(values: np.ndarray, low_q: float, high_q: float) -> tuple[float, float]:
    """A range whose ends lie midway between neighbouring values: no design sits on an edge."""
    s = np.unique(values)
    i, j = int(low_q * (len(s) - 1)), int(high_q * (len(s) - 1))
    return (s[i] + s[max(i - 1, 0)]) / 2 if i else s[0] - 1, (s[j] + s[min(j + 1, len(s) - 1)]) / 2


def selected(page, selector: str) -> set[int]:
    return {int(d) for d in page.eval_on_selector_all(
        f"{selector} [data-selected='true']", "els => els.map(e => e.getAttribute('data-design'))")}


def test_brushing_selects_what_numpy_says_and_highlights_it_everywhere(page, front):
    j1, norm = front["F"][:, 0], front["norm"]["2"]
    xr, yr = between(j1, 0.2, 0.7), (0.0, between(norm, 0.0, 0.8)[1])
    drag(page, "J1", xr, yr)
    expected = set(np.flatnonzero((j1 > xr[0]) & (j1 < xr[1]) & (norm < yr[1])).tolist())
    assert expected and len(expected) < len(j1)
    for panel in OBJECTIVES + VARIABLES:
        assert selected(page, f"svg[data-panel='{panel}']") == expected, panel
    assert selected(page, "#scatter-view") == expected and selected(page, "#parallel-view") == expected
    assert f"{len(expected)} of {len(j1)} designs selected" in page.inner_text("#selection-count")
    # a second rectangle, in another panel, narrows the selection to the intersection
    kf1 = front["X"][:, 0]
    kr = between(kf1, 0.0, 0.6)
    drag(page, "kf1", kr, (0.0, float(norm.max()) * 1.04))
    narrowed = expected & set(np.flatnonzero(kf1 < kr[1]).tolist())
    assert selected(page, "svg[data-panel='J4']") == narrowed
    page.click("#reset")
    assert selected(page, "body") == set()


def test_the_norm_switch_moves_every_mark_where_numpy_puts_it(page, front):
    for norm in ("inf", "1", "2"):
        page.select_option("#norm", norm)
        svg = page.locator("svg[data-panel='J3']")
        y0, y1 = map(float, svg.get_attribute("data-y-domain").split(","))
        box = svg.locator("rect.plot-area")
        top, height = float(box.get_attribute("y")), float(box.get_attribute("height"))
        cy = page.eval_on_selector_all("svg[data-panel='J3'] circle.mark",
                                       "els => els.map(e => [+e.getAttribute('data-design'), +e.getAttribute('cy')])")
        shown = np.zeros(len(cy))
        for i, y in cy:
            shown[i] = y0 + (top + height - y) / height * (y1 - y0)
        np.testing.assert_allclose(shown, front["norm"][norm], atol=1e-9 * y1)
        assert y0 == 0 and y1 >= front["norm"][norm].max()


def test_clicking_a_design_shows_its_values_responses_and_parameter_set(page, front, tmp_path):
    from fmpy.ssp.ssd import read_ssv
    e = next(i for i, r in enumerate(front["rows"]) if "E" in r["label"].split(";"))
    page.click(f"svg[data-panel='J2'] circle[data-design='{e}']")
    detail = page.locator("#design-detail")
    assert "Table-2 design" in detail.inner_text() and "E" in detail.inner_text()
    for name in VARIABLES + OBJECTIVES:
        value = float(detail.locator(f"tr[data-name='{name}']").get_attribute("data-value"))
        assert value == float(front["rows"][e][name])
    assert detail.locator("svg.response").count() == 4  # J1..J4's outputs, one load case
    href = detail.locator("#download-ssv").get_attribute("href")
    (tmp_path / "e.ssv").write_text(urllib.parse.unquote(href.split(",", 1)[1]))
    values = {p.name: float(p.value) for p in read_ssv(str(tmp_path / "e.ssv"), validate=True).parameters}
    assert values == {k: float(front["rows"][e][k]) for k in VARIABLES}


def test_the_csv_export_holds_the_selected_rows_of_pareto_csv(page, front, tmp_path):
    j2 = front["F"][:, 1]
    xr = between(j2, 0.0, 0.5)
    drag(page, "J2", xr, (0.0, float(front["norm"]["2"].max()) * 1.04))
    chosen = np.flatnonzero(j2 < xr[1])
    with page.expect_download() as download:
        page.click("#export-csv")
    path = tmp_path / "selection.csv"
    download.value.save_as(path)
    lines = front["lines"]
    assert path.read_bytes().decode() == "\r\n".join([lines[0], *[lines[1 + i] for i in chosen]]) + "\r\n"


def test_the_report_stays_small_at_the_papers_size(halfcar_fmu, tmp_path):
    out = tmp_path / "big"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "120", "--generations", "2",
                 "--workers", "0"]) == 0
    rows = (out / "pareto.csv").read_text().count("\n") - 1
    size = (out / "report.html").stat().st_size
    assert rows > 40 and size < 6e6 * rows / 120  # at most 6 MB for a front of 120 designs


def assert_round_ticks(ticks: list[float], low: float, high: float, where: str) -> None:
    """Evenly spaced multiples of a step of 1, 2 or 5 x 10^n, from at or below low to at or above high."""
    assert len(ticks) >= 3, (where, ticks)
    step = (ticks[-1] - ticks[0]) / (len(ticks) - 1)
    np.testing.assert_allclose(np.diff(ticks), step, rtol=1e-6, err_msg=where)
    mantissa = step / 10 ** np.floor(np.log10(step) + 1e-9)
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-6, (where, step)
    multiples = np.array(ticks) / step
    np.testing.assert_allclose(multiples, np.round(multiples), atol=1e-6, err_msg=where)
    assert ticks[0] <= low + 1e-9 * abs(step) and ticks[-1] >= high - 1e-9 * abs(step), (where, ticks, low, high)


def tick_values(page, selector: str) -> list[float]:
    return [float(t) for t in page.eval_on_selector_all(selector, "els => els.map(e => e.textContent)")]


def test_every_axis_has_rounded_ticks_that_cover_its_values(page, front):
    columns = {name: front["F"][:, k] for k, name in enumerate(OBJECTIVES)}
    columns |= {name: front["X"][:, k] for k, name in enumerate(VARIABLES)}
    for norm in ("2", "inf", "1"):
        page.select_option("#norm", norm)
        for name, values in columns.items():
            panel = f"svg[data-panel='{name}']"
            assert_round_ticks(tick_values(page, f"{panel} text.x-tick"), values.min(), values.max(), name)
            assert_round_ticks(tick_values(page, f"{panel} text.y-tick"), 0.0, front["norm"][norm].max(), name)
            assert page.locator(f"{panel} text.y-title").text_content() == {"1": "‖J̄‖₁", "2": "‖J̄‖₂",
                                                                              "inf": "‖J̄‖∞"}[norm]
    e = next(i for i, r in enumerate(front["rows"]) if "E" in r["label"].split(";"))
    page.click(f"svg[data-panel='J1'] circle[data-design='{e}']")
    for chart in page.locator("svg.response").all():
        assert_round_ticks([float(t) for t in chart.locator("text.x-tick").all_text_contents()], 0.0, 4.5, "time")
        y = [float(t) for t in chart.locator("text.y-tick").all_text_contents()]
        assert len(y) >= 3 and y[0] < 0 < y[-1]  # the synthetic responses swing about 0


# the geometry, read from the rendered page: every label's box, each pick's mark and letter
GEOMETRY = """() => {
  const box = (e) => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
  return [...document.querySelectorAll("#level-panels svg, #scatter-view svg, #parallel-view svg, svg.response")].map((svg) => ({
    name: svg.getAttribute("data-panel") || svg.getAttribute("data-view") || svg.getAttribute("class"),
    svg: box(svg),
    texts: [...svg.querySelectorAll("text")].map((t) => [t.textContent, box(t), t.getAttribute("class") || ""]),
    picks: [...svg.querySelectorAll("text.pick-label")].map((t) =>
      [t.textContent, box(t), box(svg.querySelector(`circle[data-design='${t.getAttribute("data-label-of")}']`))]),
  }));
}"""


def overlap(a: list[float], b: list[float]) -> float:
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def test_labels_lie_inside_their_panels_and_clear_the_marks_they_name(page, front, tmp_path):
    e = next(i for i, r in enumerate(front["rows"]) if "E" in r["label"].split(";"))
    page.click(f"svg[data-panel='J1'] circle[data-design='{e}']")  # its response charts too
    for norm in ("2", "inf", "1"):
        page.select_option("#norm", norm)
        page.screenshot(path=str(tmp_path / f"explorer-{norm}.png"), full_page=True)
        views = page.evaluate(GEOMETRY)
        assert len(views) == len(OBJECTIVES) + len(VARIABLES) + len(OBJECTIVES) ** 2 + 1 + len(OUTPUTS)
        for view in views:
            left, top, right, bottom = view["svg"]
            for text, (x0, y0, x1, y1), _ in view["texts"]:
                assert x0 >= left - 0.5 and x1 <= right + 0.5 and y0 >= top - 0.5 and y1 <= bottom + 0.5, (
                    view["name"], text, (x0, y0, x1, y1), view["svg"])
            x_ticks = [b for _, b, kind in view["texts"] if "x-tick" in kind]
            assert all(overlap(a, b) == 0 for a, b in zip(x_ticks, x_ticks[1:])), view["name"]
            for letter, label, mark in view["picks"]:
                assert overlap(label, mark) == 0, (view["name"], norm, letter, label, mark)
        y_title = page.locator("svg[data-panel='J1'] text.y-title")
        assert y_title.get_attribute("transform") is None and y_title.bounding_box()["height"] >= 12

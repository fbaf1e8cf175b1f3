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


@pytest.fixture(scope="module")
def run_dir(halfcar_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("explorer") / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "40", "--generations", "3",
                 "--seed", "6", "--workers", "0"]) == 0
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
        assert y1 == pytest.approx(front["norm"][norm].max() * 1.05)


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

"""A run's outputs: pareto.csv, the Table-2 summary, figures, provenance."""
from __future__ import annotations

import csv
import html
import io
import json
import math
import platform
from importlib import metadata
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cosim_opt.files import write_atomic
from cosim_opt.outputs import page
from cosim_opt.outputs.drawing import Plot, draw_all
from cosim_opt.outputs.front import Front as Front  # re-exported: report.Front is the run's front
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.fmi.system import is_system
from cosim_opt.problem.statistics import backing, short
from cosim_opt.problem.study import DesignVariable, Study, paper_study

# the paper's Table-2: J1, J2, J3, J4, ||Jbar||_2 of its designs A-E
PAPER_TABLE_2 = {
    "A": (20.37, 31.65, 0.4760, 0.3780, 1.1957),
    "B": (33.26, 18.85, 0.3685, 0.4934, 1.2593),
    "C": (35.89, 25.72, 0.3428, 0.4142, 1.0818),
    "D": (23.09, 36.61, 0.4853, 0.3439, 1.4148),
    "E": (27.97, 26.16, 0.3823, 0.4137, 0.8081),
}
NORM = "norm_Jbar"


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("cosim-opt", "fmpy", "pymoo", "numpy", "matplotlib", "pythonfmu"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_pareto_csv(path: Path, study: Study, front: Front) -> str:
    """pareto.csv; returns its text. A robust study's ends with each objective's and constraint's <name>_se."""
    names = [o.name for o in study.objectives]
    errors = [] if front.errors is None else [f"{n}_se" for n in [*names, *(c.name for c in study.constraints)]]
    header = ["label", *[d.parameter for d in study.design_variables], *names,
              *[f"{n}_norm" for n in names], NORM, *[c.name for c in study.constraints], *errors]
    Jbar = front.normalised()
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(header)
    for i in range(len(front.F)):
        w.writerow([front.picks.label_of(i), *[d.text(v) for d, v in zip(study.design_variables, front.X[i])],
                    *[repr(float(v)) for v in front.F[i]], *[repr(float(v)) for v in Jbar[i]],
                    repr(float(front.picks.norm[i])), *[repr(float(v)) for v in front.C[i]],
                    *([] if front.errors is None else [repr(float(v)) for v in front.errors[i]])])
    write_atomic(path, f.getvalue())
    return f.getvalue()


def _value(variable: DesignVariable, value: float) -> float | int:
    """A design value for table2: a discrete variable's as an int (its whole number)."""
    return int(value) if variable.discrete and math.isfinite(value) else float(value)


def summary_rows(study: Study, front: Front, reference_x: np.ndarray, reference: Evaluation) -> list[dict[str, Any]]:
    """Table-2 rows: each pick (A, B, ...) and the reference design (its Evaluation)."""
    constraints = [c.name for c in study.constraints]
    names = [o.name for o in study.objectives]
    meaning = {letter: f"{study.objectives[i].sense} {names[i]}"
               for i, letter in enumerate(list(front.picks.labels())[:-1])}
    meaning[list(front.picks.labels())[-1]] = "trade-off"
    rows = []
    for letter, i in front.picks.labels().items():
        rows.append({"design": letter, "meaning": meaning[letter],
                     **dict(zip(names, front.F[i].tolist())), NORM: float(front.picks.norm[i]),
                     **dict(zip(constraints, front.C[i].tolist())),
                     **{d.parameter: _value(d, v) for d, v in zip(study.design_variables, front.X[i])}})
    rows.append({"design": "reference",
                 "meaning": ("the system's bound values" if is_system(study.fmu or "") else "the FMU's start values")
                 + ("" if reference.feasible else " (violates a constraint)"),
                 **dict(zip(names, reference.f.tolist())), NORM: front.norm_of(reference.f),
                 **dict(zip(constraints, reference.c.tolist())),
                 **{d.parameter: _value(d, v) for d, v in zip(study.design_variables, reference_x)}})
    return rows


def is_paper_study(study: Study) -> bool:
    """The paper's question, whatever the model calls its variables (halfcar.fmu, or the split
    half car's components): compared with paper_study() in all but the names of FMU variables."""
    return _question(study) == _question(paper_study())


def _question(study: Study) -> tuple[Any, ...]:
    """What a study asks, without the FMU's names: its road (kind, height, speed, one wheel or
    two), the time grid its metrics sample, each objective and design variable bar the variable
    it names, and anything else that changes the answer (inputs, constraints, load cases, fixed
    parameters). How the road reaches the FMU (rate inputs, the step) does not change the question."""
    road = study.road
    return ((road.kind, road.amplitude_m, road.speed_m_s, road.rear_input is not None) if road else None,
            study.simulation.stop_time_s, study.simulation.output_interval_s,
            [(o.name, o.metric or o.DEFAULT_METRIC, o.sense, o.aggregate, o.load_cases, o.window_s, o.expression,
              o.function, o.output is None) for o in study.objectives],
            [(d.low, d.high, d.type) for d in study.design_variables],
            study.inputs, study.constraints, study.load_cases, study.fixed_parameters)


def write_summary(run_dir: Path, study: Study, rows: list[dict[str, Any]]) -> str:
    """table2.csv and table2.md; returns the markdown."""
    names = [o.name for o in study.objectives]
    paper = is_paper_study(study)
    f = io.StringIO(newline="")
    fields = list(rows[0])
    if paper:
        fields += [f"paper_{n}" for n in names] + [f"paper_{NORM}"]
    w = csv.DictWriter(f, fieldnames=fields)
    w.writeheader()
    for row in rows:
        extra = {}
        if paper and row["design"] in PAPER_TABLE_2:
            extra = dict(zip([f"paper_{n}" for n in names] + [f"paper_{NORM}"], PAPER_TABLE_2[row["design"]]))
        w.writerow({**row, **extra})
    write_atomic(run_dir / "table2.csv", f.getvalue())
    md = format_summary(study, rows)
    write_atomic(run_dir / "table2.md", md + "\n")
    return md


def _fmt(v: float) -> str:
    return f"{v:.4g}" if abs(v) >= 1 else f"{v:.4f}"


def format_summary(study: Study, rows: list[dict[str, Any]]) -> str:
    names = [o.name for o in study.objectives]
    paper = is_paper_study(study)
    head = ["design", *[f"{o.name} [{o.unit}]" if o.unit else o.name for o in study.objectives], "‖Jbar‖₂",
            *[f"{c.name} [{c.unit}]" if c.unit else c.name for c in study.constraints]]
    if paper:
        head += [f"paper {n}" for n in names] + ["paper ‖Jbar‖₂"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [f"{row['design']} ({row['meaning']})", *[_fmt(row[n]) for n in names], f"{row[NORM]:.4f}",
                 *[_fmt(row[c.name]) for c in study.constraints]]
        if paper:
            ref = PAPER_TABLE_2.get(row["design"])
            cells += [_fmt(v) for v in ref[:-1]] + [f"{ref[-1]:.4f}"] if ref else ["-"] * (len(names) + 1)
        lines.append("| " + " | ".join(cells) + " |")
    dv = study.design_variables
    lines += ["", "| design | " + " | ".join(f"{d.parameter} [{d.unit}]" if d.unit else d.parameter for d in dv) + " |",
              "|" + "---|" * (len(dv) + 1)]
    for row in rows:
        lines.append(f"| {row['design']} | " + " | ".join(f"{row[d.parameter]:.6g}" for d in dv) + " |")
    return "\n".join(lines + (["", backing(study)] if study.robust is not None else []))


def write_history(path: Path, study: Study, history: Sequence[Generation]) -> None:
    names = [o.name for o in study.objectives]
    f = io.StringIO(newline="")
    w = csv.writer(f)
    w.writerow(["generation", "evaluations", "failed", "seconds", "n_front", "hypervolume",
                *[f"best_{n}" for n in names]])
    for g in history:
        w.writerow([g.number, g.evaluations, g.failed, f"{g.seconds:.3f}", g.n_front,
                    repr(g.hypervolume), *[repr(float(v)) for v in g.best]])
    write_atomic(path, f.getvalue())


def write_figures(run_dir: Path, study: Study, front: Front, history: Sequence[Generation],
                  responses: dict[str, dict[str, Any]], units: dict[str, str],
                  descriptions: dict[str, str] | None = None) -> list[str]:
    """The run's PNG figures (those whose data changed since the last report of run_dir);
    returns their file names."""
    labels = front.picks.labels()
    obj_cols = [(_axis_name(study, o.name, o.unit, short(o)) + (" (max)" if o.sense == "max" else ""), front.F[:, i])
                for i, o in enumerate(study.objectives)]
    dv_cols = [(f"{d.parameter} [{d.unit}]" if d.unit else d.parameter, front.X[:, i])
               for i, d in enumerate(study.design_variables)]
    plots = [
        Plot("level_diagrams_objectives.png", "level_diagrams", (
            obj_cols, front.picks.norm, labels, f"{study.name}: Level Diagrams of the objectives")),
        Plot("level_diagrams_design_variables.png", "level_diagrams", (
            dv_cols, front.picks.norm, labels, f"{study.name}: Level Diagrams of the design variables")),
        Plot("scatter_matrix.png", "scatter_matrix", (
            front.F, [c[0] for c in obj_cols], labels, f"{study.name}: objectives of the Pareto front")),
        Plot("parallel_coordinates.png", "parallel_coordinates", (
            dv_cols + obj_cols, labels, f"{study.name}: Pareto designs (design variables, then objectives)")),
        Plot("convergence.png", "convergence", (
            np.array([g.number for g in history]), np.array([g.hypervolume for g in history]),
            np.array([g.n_front for g in history]), f"{study.name}: convergence")),
    ]
    trade_off = list(labels)[-1]
    for case, r in responses.items():  # one figure per load case that measures an output
        if not r["reference"]:  # its objectives and constraints are all derived: no response to draw
            continue
        name = "responses_trade_off_vs_reference" + (f"_{case}" if study.load_cases else "") + ".png"
        where = f", load case {case}" if study.load_cases else ""
        if "trade_off_band" not in r:
            plots.append(Plot(name, "time_responses", (
                r["times"], {f"design {trade_off} (trade-off)": r["trade_off"], "reference design": r["reference"]},
                units, f"{study.name}: time responses of design {trade_off} against the reference design{where}",
                descriptions)))
            continue
        design = f"design {trade_off} (trade-off), median"  # a robust run's: over its samples
        plots.append(Plot(name, "time_responses", (
            r["times"], {design: r["trade_off"], "reference design, median": r["reference"]}, units,
            f"{study.name}: time responses of design {trade_off} against the reference design{where}, "
            f"over {r['samples']} samples", descriptions,
            {design: (f"design {trade_off}, 5-95 % of {r['samples']} samples", r["trade_off_band"])})))
    return draw_all(run_dir, plots)


def _axis_name(study: Study, name: str, unit: str, statistic: str) -> str:
    """An objective's axis label: 'J1 [m/s2]'; a robust study's says which statistic, 'J1 (mean) [m/s2]'."""
    named = name if study.robust is None else f"{name} ({statistic})"
    return f"{named} [{unit}]" if unit else named


def write_json(path: Path, data: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(data, indent=2, default=str) + "\n")


def constraints_html(study: Study, front: Front) -> str:
    """Which constraints hold the front at their limits."""
    if not study.constraints:
        return ""
    rows = "".join(
        f"<tr><td>{html.escape(c.name)}</td><td>{html.escape(c.describe())}</td>"
        f"<td>{'' if c.lower is None else format(c.lower, 'g')}</td><td>{'' if c.upper is None else format(c.upper, 'g')}"
        f"</td><td>{html.escape(c.unit)}</td><td>{'active' if n else 'inactive'} ({n} of {len(front.F)} designs "
        f"at the limit)</td></tr>" for c, n in zip(study.constraints, front.active()))
    return ("<h2>Constraints on the front</h2><p>Every design shown meets every constraint on each of its "
            "load cases; a constraint is active where a front design lies within 1 % of its limit.</p>"
            "<table><thead><tr><th>constraint</th><th>what</th><th>lower</th><th>upper</th><th>unit</th>"
            f"<th>on the front</th></tr></thead><tbody>{rows}</tbody></table>")


MAX_SAMPLES = 600  # per time response in the explorer: keeps report.html small at any grid
MAX_BAND_SAMPLES = 300  # a robust run's: its bands triple what each design shows


def _resampled(times: np.ndarray, values: np.ndarray, most: int = MAX_SAMPLES) -> list[float]:
    step = max(1, -(-len(times) // most))
    return [float(f"{v:.6g}") for v in values[::step]]


def explorer_html(study: Study, front: Front, pareto_text: str, responses: dict[str, Any],
                  units: dict[str, str]) -> str:
    """The interactive Level Diagrams explorer: the front's data as JSON and plain JavaScript
    (explorer.js), inside report.html; no library, no network.

    responses: {"cases": {case: {"times", "outputs": [...], "designs": [per front design
    {output: samples}], "reference": {output: samples}}}}; a robust run's (campaigns.optimisation
    front_responses) medians, with "bands": [per front design {output: (5 %, 95 %)}] and "samples".
    A robust run's data adds each objective's statistic, the standard errors and the bands."""
    from importlib import resources
    lines = pareto_text.rstrip("\r\n").split("\r\n")
    cases = responses["cases"]
    most = MAX_SAMPLES if study.robust is None else MAX_BAND_SAMPLES
    data = {
        "study": study.name,
        "objectives": [{"name": o.name, "unit": o.unit, "sense": o.sense} for o in study.objectives],
        "variables": [{"name": d.parameter, "unit": d.unit} for d in study.design_variables],
        "constraints": [{"name": c.name, "unit": c.unit, "lower": c.lower, "upper": c.upper}
                        for c in study.constraints],
        "X": front.X.tolist(), "F": front.F.tolist(), "C": front.C.tolist(),
        "labels": [front.picks.label_of(i) for i in range(len(front.F))],
        "Jbar": front.normalised().tolist(),
        "fixed": dict(study.fixed_parameters), "csv_header": lines[0], "csv_rows": lines[1:],
        "responses": {
            "cases": list(cases), "units": units,
            "outputs": {c: r["outputs"] for c, r in cases.items()},
            "times": {c: _resampled(r["times"], r["times"], most) for c, r in cases.items()},
            "designs": [{c: {o: _resampled(r["times"], r["designs"][i][o], most) for o in r["outputs"]}
                         for c, r in cases.items()} for i in range(len(front.F))],
            "reference": {c: {o: _resampled(r["times"], r["reference"][o], most) for o in r["outputs"]}
                          for c, r in cases.items()}},
    }
    if study.robust is not None and front.errors is not None:
        data["robust"] = {
            "samples": study.robust.samples, "errors": front.errors.tolist(),
            "statistics": [*map(short, study.objectives), *map(short, study.constraints)],
            "bands": [{c: {o: [_resampled(r["times"], side, most) for side in r["bands"][i][o]] for o in r["outputs"]}
                       for c, r in cases.items() if "bands" in r} for i in range(len(front.F))]}
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    script = resources.files("cosim_opt.outputs").joinpath("explorer.js").read_text(encoding="utf-8")
    return f"""<h2>Explore the front</h2>
<p class="controls"><label>y-axis: <select id="norm"><option value="1">1-norm of J̄</option>
<option value="2" selected>2-norm of J̄</option><option value="inf">∞-norm of J̄</option></select></label>
<button id="reset" type="button">reset the selection</button>
<button id="export-csv" type="button">download the selection as CSV</button>
<span id="selection-count"></span></p>
<p class="note">Drag a rectangle in any panel to select the designs inside it; rectangles in further panels
narrow the selection. Click a design for its values, its time responses and its SSP parameter set. The
norm switch moves every mark and label; the picks A–E stay those the run computed (with the 2-norm).</p>
<div id="level-panels"></div>
<div id="design-detail"><p>Click a design to see it here.</p></div>
<h3>Scatter matrix of the objectives</h3><div id="scatter-view"></div>
<h3>Parallel coordinates: design variables, then objectives</h3><div id="parallel-view"></div>
<script type="application/json" id="explorer-data">{payload}</script>
<script>{script}</script>
"""


EXPLORER_CSS = """
#level-panels svg, #scatter-view svg { margin: 2px; background: #fff; }
.plot-area { fill: #fafafa; stroke: #bbb; }
.mark { fill: #1f77b4; fill-opacity: 0.75; cursor: pointer; }
.mark.pick { fill: #d62728; stroke: #000; stroke-width: 0.8; }
.mark[data-selected="true"], .line[data-selected="true"] { fill: #ff7f0e; stroke: #000; stroke-width: 0.6; fill-opacity: 1; }
.faded { opacity: 0.15; }
.line { fill: none; stroke: #1f77b4; stroke-opacity: 0.5; cursor: pointer; }
.line[data-selected="true"] { stroke: #ff7f0e; stroke-opacity: 1; stroke-width: 2; fill: none; }
.axis { stroke: #888; } .brush { fill: #ff7f0e; fill-opacity: 0.12; stroke: #ff7f0e; }
svg text { font-size: 10px; fill: #333; pointer-events: none; } .grid { stroke: #e8e8e8; pointer-events: none; }
.pick-label { font-size: 11px; font-weight: bold; paint-order: stroke; stroke: #fff; stroke-width: 3px; }
.axis-title { font-size: 11px; } .y-title { font-size: 13px; } .design-line { fill: none; stroke: #d62728; stroke-width: 1.3; }
.reference-line { fill: none; stroke: #555; stroke-dasharray: 4 3; }
.band { fill: #d62728; fill-opacity: 0.18; stroke: none; }
#design-detail { border: 1px solid #ddd; padding: 0.5rem 1rem; margin: 1rem 0; }
.controls select, .controls button { margin-right: 0.8rem; } .note { color: #555; font-size: 0.9rem; }
"""


FIGURE_CAPTIONS = {
    "level_diagrams_objectives.png": "Level Diagrams: each objective against ||Jbar||2, picks A-E marked",
    "level_diagrams_design_variables.png": "Level Diagrams: each design variable against ||Jbar||2",
    "responses_trade_off_vs_reference.png": "Time responses of the trade-off design against the reference design",
    "scatter_matrix.png": "Objectives of the Pareto front, pair by pair",
    "parallel_coordinates.png": "Pareto designs in parallel coordinates",
    "convergence.png": "Convergence: hypervolume and non-dominated designs per generation",
}


def write_html(run_dir: Path, study: Study, summary_md: str, provenance_data: dict[str, Any],
               failures: list[tuple[str, str, int]], figures: list[str], constraints: str = "",
               explorer: str = "") -> Path:
    """report.html: one self-contained file (figures embedded), readable offline."""
    captions = {name: f"Time responses of the trade-off design against the reference design, load case "
                f"{name[len('responses_trade_off_vs_reference_'):-4]}"
                for name in figures if name.startswith("responses_trade_off_vs_reference_")}
    captions |= FIGURE_CAPTIONS
    if study.robust is not None:  # the figures show each design's band, the Level Diagrams its statistics
        captions = {name: text + (f": the median and the 5-95 % band over {study.robust.samples} samples"
                                  if name.startswith("responses_") else "") for name, text in captions.items()}
    failed_rows = "".join(f"<tr><td>{n}</td><td>{html.escape(s)}</td><td>{html.escape(r)}</td></tr>"
                          for s, r, n in failures)
    failed = (f"<table><thead><tr><th>designs</th><th>status</th><th>reason</th></tr></thead>"
              f"<tbody>{failed_rows}</tbody></table>") if failures else "<p>No design failed.</p>"
    p = provenance_data
    prov_rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in (
        ("FMU", p.get("fmu")), ("FMU sha256", p.get("fmu_sha256")), ("FMU GUID", p.get("fmu_guid")),
        ("seed", p.get("seed")), ("generations", p.get("generations")), ("evaluations", p.get("evaluations")),
        ("failed designs", p.get("failed")), ("non-dominated designs", f"{p.get('front_size')} of {p.get('population')}"),
        ("converged", p.get("converged")), ("run time", f"{p.get('seconds')} s"),
        ("started", p.get("started")), ("finished", p.get("finished")),
        ("versions", ", ".join(f"{k} {v}" for k, v in (p.get("versions") or {}).items()))))
    study_toml = (run_dir / "study.toml").read_text() if (run_dir / "study.toml").exists() else ""
    body = f"""<h1>Study “{html.escape(study.name)}”</h1>
<p>{len(study.design_variables)} design variables, {len(study.objectives)} objectives
({", ".join(html.escape(f"{o.name}: {o.describe()}") for o in study.objectives)}).</p>
<h2>Summary: Level-Diagram picks and the reference design</h2>
{page.tables_html(summary_md)}
{constraints}
{explorer}
<h2>Figures</h2>
{page.figures_html(run_dir, figures, captions)}
<h2>Failed designs</h2>
{failed}
<h2>Provenance</h2>
<table>{prov_rows}</table>
<h2>The study</h2>
<pre>{html.escape(study_toml)}</pre>"""
    return page.write_page(run_dir / "report.html", f"cosim-opt report: {study.name}", body, EXPLORER_CSS)

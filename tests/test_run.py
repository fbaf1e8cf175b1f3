"""`cosim-opt run`: the paper's study end to end, on a small budget."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cosim_opt.cli import main

SMALL = ["--pop-size", "16", "--generations", "4", "--seed", "3"]


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run(fmu, out, *extra):
    return main(["run", "--fmu", str(fmu), "--out", str(out), *SMALL, *extra])


@pytest.fixture(scope="module")
def small_run(halfcar_fmu, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "a"
    assert run(halfcar_fmu, out, "--workers", "0") == 0
    return out


def test_a_run_directory_holds_study_provenance_front_summary_and_figures(small_run, halfcar_fmu):
    names = {p.name for p in small_run.iterdir()}
    assert {"study.toml", "provenance.json", "pareto.csv", "table2.md", "table2.csv", "history.csv",
            "level_diagrams_objectives.png", "level_diagrams_design_variables.png", "scatter_matrix.png",
            "parallel_coordinates.png", "convergence.png", "responses_trade_off_vs_reference.png"} <= names
    prov = json.loads((small_run / "provenance.json").read_text())
    from cosim_opt.files import sha256_of
    assert prov["fmu_sha256"] == sha256_of(halfcar_fmu) and prov["seed"] == 3
    assert prov["versions"]["pymoo"] and prov["fmu_guid"]
    assert prov["evaluations"] == 16 * 4 and prov["generations"] == 4
    # which loop ran: the half car (PythonFMU, FMI 2.0) in the compiled loop wherever gcc is
    from cosim_opt.fmi.compiled import compiled_loop
    assert prov["loop"]["fmi_version"] == "2.0"
    assert prov["loop"]["loop"] == ("compiled" if compiled_loop()[0] is not None else "python")


def test_the_report_says_how_many_of_the_population_are_non_dominated(small_run):
    prov = json.loads((small_run / "provenance.json").read_text())
    front = len(read_csv(small_run / "pareto.csv"))
    assert prov["population"] == 16 and prov["front_size"] == front
    assert f"non-dominated designs</th><td>{front} of 16</td>" in (small_run / "report.html").read_text()


def test_pareto_csv_is_a_front_with_normalised_objectives_and_picks(small_run):
    rows = read_csv(small_run / "pareto.csv")
    F = np.array([[float(r[f"J{i}"]) for i in range(1, 5)] for r in rows])
    norm = np.array([float(r["norm_Jbar"]) for r in rows])
    bar = np.array([[float(r[f"J{i}_norm"]) for i in range(1, 5)] for r in rows])
    for i in range(len(F)):  # nothing in the file is dominated by anything else in it
        dominated = np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)
        assert not dominated.any(), f"row {i} is dominated by row {np.flatnonzero(dominated)[0]}"
    np.testing.assert_allclose(bar, (F - F.min(0)) / (F.max(0) - F.min(0)))
    np.testing.assert_allclose(norm, np.linalg.norm(bar, axis=1))
    labels = {lab for r in rows for lab in r["label"].split(";") if lab}
    assert labels == {"A", "B", "C", "D", "E"}
    e = next(i for i, r in enumerate(rows) if "E" in r["label"].split(";"))
    assert norm[e] == norm.min()
    a = next(i for i, r in enumerate(rows) if "A" in r["label"].split(";"))
    assert F[a, 0] == F[:, 0].min()


def test_the_summary_sets_the_picks_beside_the_papers_table(small_run):
    md = (small_run / "table2.md").read_text()
    assert "paper J1" in md and "| A (min J1) |" in md and "20.37" in md and "reference" in md
    rows = read_csv(small_run / "table2.csv")
    assert [r["design"] for r in rows] == ["A", "B", "C", "D", "E", "reference"]
    # the reference design is the paper's: J1 of 26.249 at the FMU's start values over the exact road (SPEC)
    assert float(rows[-1]["J1"]) == pytest.approx(26.249, rel=2e-4)


def test_same_seed_same_study_same_fmu_gives_the_identical_front(small_run, halfcar_fmu, tmp_path):
    again = tmp_path / "b"
    assert run(halfcar_fmu, again, "--workers", "2") == 0  # another runner, too
    assert (again / "pareto.csv").read_bytes() == (small_run / "pareto.csv").read_bytes()
    other = tmp_path / "c"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(other), "--pop-size", "16",
                 "--generations", "4", "--seed", "4", "--workers", "0"]) == 0
    assert (other / "pareto.csv").read_bytes() != (small_run / "pareto.csv").read_bytes()


def test_a_run_refuses_a_directory_that_holds_something(halfcar_fmu, small_run, capsys):
    assert run(halfcar_fmu, small_run, "--workers", "0") == 1
    assert "exists and holds another run" in capsys.readouterr().err


def test_the_terminal_shows_progress_and_ends_with_the_summary(halfcar_fmu, tmp_path, capsys):
    assert run(halfcar_fmu, tmp_path / "p", "--workers", "0") == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.startswith("gen ")]
    assert len(lines) == 4 and "ev/s" in lines[0] and "front" in lines[0] and "best J1" in lines[0]
    assert "left" in lines[0] and "[serial, 1 live]" in lines[0]
    assert "| E (trade-off) |" in captured.out and f"run directory: {tmp_path / 'p'}/" in captured.out


def test_by_default_a_run_stops_when_the_hypervolume_stalls(halfcar_fmu, tmp_path):
    out = tmp_path / "q"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out),
                 "--pop-size", "8", "--max-generations", "150", "--workers", "0"]) == 0
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["converged"] is True and 20 < prov["generations"] < 150
    history = read_csv(out / "history.csv")
    best = np.maximum.accumulate([float(r["hypervolume"]) for r in history])
    assert (best[-1] - best[-21]) / best[-1] < 1e-3 <= (best[-2] - best[-22]) / best[-2]


def test_a_modest_run_beats_the_reference_design_and_nears_the_global_minima(halfcar_fmu, tmp_path):
    import itertools

    from scipy.optimize import minimize

    from cosim_opt.problem.evaluator import Evaluator
    from cosim_opt.problem.study import paper_study
    study = paper_study()
    low = np.array([d.low for d in study.design_variables])
    high = np.array([d.high for d in study.design_variables])
    with Evaluator.open(study, halfcar_fmu) as evaluator:
        reference = evaluator.objectives(evaluator.reference_design)
        # the global search: every corner of the box (the minima have at least four variables
        # on their bounds), then L-BFGS-B from the best corner of each objective
        corners = np.array([np.where(c, high, low) for c in itertools.product([False, True], repeat=6)])
        values = np.array([evaluator.objectives(x) for x in corners])
        minima = values.min(axis=0)
        for i in range(4):
            def f(u):
                return evaluator.objectives(low + np.clip(u, 0, 1) * (high - low))[i]
            start = (corners[values[:, i].argmin()] - low) / (high - low)
            polished = minimize(f, start, method="L-BFGS-B", bounds=[(0, 1)] * 6,
                                options={"eps": 1e-6, "maxiter": 40})
            minima[i] = min(minima[i], polished.fun)
    out = tmp_path / "modest"
    assert main(["run", "--fmu", str(halfcar_fmu), "--out", str(out), "--pop-size", "40",
                 "--generations", "40", "--seed", "1", "--workers", "0"]) == 0
    rows = read_csv(out / "pareto.csv")
    F = np.array([[float(r[f"J{i}"]) for i in range(1, 5)] for r in rows])
    assert np.any(np.all(F < reference, axis=1))  # some front design is better in all four
    # 1,600 simulations bring every extreme within 3 % of its minimum (measured: 0.2-1.5 %)
    assert np.all(F.min(axis=0) <= minima * 1.03), F.min(axis=0) / minima - 1

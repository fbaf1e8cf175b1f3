"""Hard edges of a study (issue 29): what the loader refuses with a reason (an input fed twice
by a load case, names that would be two columns, an expression nested too deep to parse), an
optimisation of more objectives than its picks and hypervolume take refused before it runs,
what simply works (a study of derived objectives only; an exported design read back as fixed
parameters), and a user's function that exits or returns what is no number failing its design
with the reason."""
from __future__ import annotations

import csv
import dataclasses
import json
import re
import sqlite3
import sys
import tomllib
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.cli import main
from cosim_opt.campaigns.optimisation import check_settings
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.optimisers.pareto import MAX_OBJECTIVES, hypervolume, pick
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.expressions import MAX_DEPTH, function_value, load_function, parse
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import load_study

ROOT = Path(__file__).resolve().parents[1]

HEAD = """name = "edges"

[simulation]
stop_time_s = 1.0
step_s = 0.01
output_interval_s = 0.01

[road]
front_input = "z01"
"""
DESIGN = """
[[design_variables]]
parameter = "kf1"
low = 5000.0
high = 15000.0

[[design_variables]]
parameter = "bf"
low = 500.0
high = 2000.0
"""
HEAD += DESIGN


def problems_of(tmp_path: Path, text: str) -> list[str]:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(StudyError) as e:
        load_study(path)
    return e.value.problems


def objective(name: str, source: str = 'output = "acc_front"') -> str:
    return f'\n[[objectives]]\nname = "{name}"\n{source}\n'


# 3. a load case feeds one input once ------------------------------------------------------
def test_a_load_case_that_names_one_input_twice_is_refused_at_load(tmp_path):
    text = HEAD + objective("J1") + """
[[inputs]]
input = "u"
signal = "sine"
amplitude = 1.0
frequency_hz = 0.5

[[load_cases]]
name = "loud"
inputs = [{input = "u", amplitude = 1.0}, {input = "u", amplitude = 5.0}]
"""
    problems = problems_of(tmp_path, text)
    assert any("load case 'loud'" in p and "input 'u' is named twice" in p for p in problems), problems
    # once is one signal's settings replaced, as before
    (tmp_path / "once.toml").write_text(text.replace('{input = "u", amplitude = 1.0}, ', ""))
    assert load_study(tmp_path / "once.toml").load_cases[0].inputs[0].amplitude == 5.0


# 6. every name that becomes a column is one column ----------------------------------------
@pytest.mark.parametrize("tables, says", [
    (objective("kf1"), "objective 'kf1' and design variable 'kf1'"),
    ('\n[[constraints]]\nname = "bf"\noutput = "defl_front"\nupper = 1.0\n', "constraint 'bf' and design variable 'bf'"),
    (objective("J1") + '\n[[constraints]]\nname = "J1"\noutput = "defl_front"\nupper = 1.0\n',
     "constraint 'J1' and objective 'J1'"),
    (objective("J1") + objective("J1_norm", 'output = "defl_front"'), "objective 'J1_norm' and objective J1's"),
    (objective("J1") + objective("status", 'output = "defl_front"'), "objective 'status' and doe.csv's"),
    (objective("J1") + objective("norm_Jbar", 'output = "defl_front"'), "objective 'norm_Jbar' and pareto.csv's"),
    (objective("J1") + '\n[[constraints]]\nname = "label"\nexpression = "J1"\nupper = 1.0\n',
     "constraint 'label' and pareto.csv's"),
])
def test_names_that_would_share_a_column_of_pareto_or_doe_csv_are_refused_at_load(tmp_path, tables, says):
    text = HEAD + tables
    problems = problems_of(tmp_path, text)
    clash = [p for p in problems if says in p]
    assert len(clash) == 1, problems
    clashing = says.split("'")[1]
    # the line of the entry it asks to rename: the one named second (tests/test_edges_round5.py)
    line = [n for n, t in enumerate(text.splitlines(), 1) if t == f'name = "{clashing}"'][-1]
    assert f"(line {line})" in clash[0] and "rename" in clash[0]


def test_a_python_built_study_with_a_column_clash_is_refused_by_the_checks():
    paper = paper_study()
    clash = dataclasses.replace(paper, objectives=(*paper.objectives, Objective("kf1", "acc_front")))
    assert any("objective 'kf1' and design variable 'kf1'" in p for p in consistency_problems(clash))
    assert consistency_problems(paper) == []


def test_the_columns_a_clash_check_guards_are_the_ones_the_outputs_write(tmp_path):
    from cosim_opt.campaigns import doe
    from cosim_opt.outputs import report
    from cosim_opt.problem.objective_checks import OWN_COLUMNS
    study = dataclasses.replace(paper_study(), constraints=(Constraint("c", "theta", upper=1.0),))
    F = np.array([[1.0, 2.0, 3.0, 4.0], [2.0, 1.0, 3.0, 4.0]])
    front = report.Front.of(np.zeros((2, 6)), F, np.zeros((2, 1)), np.zeros((2, 1)))
    pareto = report.write_pareto_csv(tmp_path / "pareto.csv", study, front).splitlines()[0].split(",")
    doe_header = doe.csv_text(study, ["J1", "J2", "J3", "J4", "c"], np.zeros((0, 6)), []).splitlines()[0].split(",")
    names = {d.parameter for d in study.design_variables} | {o.name for o in study.objectives} | {"c"}
    norms = {f"{o.name}_norm" for o in study.objectives}
    assert set(pareto) | set(doe_header) == names | norms | (set(OWN_COLUMNS) - {"design", "meaning"})
    assert {"design", "meaning"} <= set(OWN_COLUMNS)  # table2.csv's


# 7. as many objectives as the picks and the hypervolume take ------------------------------
def with_objectives(n: int):
    paper = paper_study()
    return dataclasses.replace(paper, objectives=tuple(Objective(f"J{i}", "acc_front") for i in range(1, n + 1)))


def test_an_optimisation_of_more_objectives_than_the_picks_letters_is_refused_before_it_runs(tmp_path, capsys):
    with pytest.raises(StudyError) as e:
        check_settings(Settings(), with_objectives(MAX_OBJECTIVES + 1))
    assert e.value.problems == [p for p in e.value.problems if "objectives" in p] and len(e.value.problems) == 1
    assert e.value.problems[0].startswith(f"the study has {MAX_OBJECTIVES + 1} objectives; an optimisation takes "
                                          f"at most {MAX_OBJECTIVES}")
    check_settings(Settings(), with_objectives(MAX_OBJECTIVES))
    study = tmp_path / "many.toml"
    study.write_text(HEAD + "".join(objective(f"J{i}") for i in range(1, MAX_OBJECTIVES + 2)))
    assert len(load_study(study).objectives) == MAX_OBJECTIVES + 1  # a DOE or sensitivity analysis takes them
    out = tmp_path / "run"
    assert main(["run", "--fmu", str(tmp_path / "no.fmu"), "--study", str(study), "--out", str(out)]) != 0
    assert f"an optimisation takes at most {MAX_OBJECTIVES}" in capsys.readouterr().err and not out.exists()


def test_at_the_limit_the_picks_and_the_hypervolume_still_work():
    F = np.random.default_rng(3).random((6, MAX_OBJECTIVES))
    labels = pick(F).labels()
    assert len(labels) == MAX_OBJECTIVES + 1 and list(labels)[-1] == "Z"
    assert 0 < hypervolume(F, np.ones(MAX_OBJECTIVES)) < 2.0 ** MAX_OBJECTIVES
    with pytest.raises(IndexError):
        pick(np.random.default_rng(3).random((6, MAX_OBJECTIVES + 1))).labels()  # why the limit is where it is


# 8. an expression nests at most MAX_DEPTH deep --------------------------------------------
@pytest.mark.parametrize("terms", [1_000, 5_000, 50_000])
def test_a_long_expression_is_refused_with_the_limit_and_the_objectives_name(tmp_path, terms):
    text = HEAD + objective("J1") + objective("cost", f'expression = "{" + ".join(["kf1"] * terms)}"')
    problems = problems_of(tmp_path, text)
    assert len(problems) == 1, problems
    assert f"objective cost: the expression nests " in problems[0] and f"at most {MAX_DEPTH}" in problems[0]
    assert "function" in problems[0] and len(problems[0]) < 600  # not the whole expression quoted back


def test_an_expression_at_the_limit_parses_and_computes():
    longest = parse(" + ".join(["kf1"] * (MAX_DEPTH + 1)))  # n terms nest n - 1 deep
    assert longest.value({"kf1": 2.0}) == 2.0 * (MAX_DEPTH + 1)
    with pytest.raises(ValueError, match=f"nests {MAX_DEPTH + 1} operations deep"):
        parse(" + ".join(["kf1"] * (MAX_DEPTH + 2)))
    with pytest.raises(ValueError, match="nests"):
        parse("-" * (MAX_DEPTH + 1) + "kf1")
    with pytest.raises(ValueError, match="200 parentheses"):
        parse("(" * 201 + "kf1" + ")" * 201)
    docs = " ".join((ROOT / "docs" / "studies.md").read_text().split())  # its lines wrapped anywhere
    assert f"at most {MAX_DEPTH} operations" in docs and f"at most {MAX_OBJECTIVES} objectives" in docs


# 9, 10. a user's function: an exit or a value that is no number fails its design ---------
@pytest.fixture
def user_functions(tmp_path, monkeypatch):
    (tmp_path / "edge_functions.py").write_text("""import sys
import numpy as np

def leave(design, metrics):
    sys.exit()

def leave_with(design, metrics):
    sys.exit(3)

def interrupt(design, metrics):
    raise KeyboardInterrupt

def returns(design, metrics):
    return design["value"]

def exits_above(design, metrics):
    if design["kf1"] > 10000:
        sys.exit("too stiff to price")
    return design["kf1"] / 1000
""")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("edge_functions", None)
    load_function.cache_clear()


@pytest.mark.parametrize("name, says", [("leave", "exited (SystemExit: None)"), ("leave_with", "exited (SystemExit: 3)")])
def test_a_function_that_exits_fails_its_design_with_the_reason(user_functions, name, says):
    with pytest.raises(CosimOptError, match=rf"function edge_functions:{name} {re.escape(says)}"):
        function_value(f"edge_functions:{name}", {}, {})


def test_a_keyboard_interrupt_in_a_function_stays_an_interrupt(user_functions):
    with pytest.raises(KeyboardInterrupt):
        function_value("edge_functions:interrupt", {}, {})


@pytest.mark.parametrize("value", ["12.5", True, False, np.bool_(True), None, [1.0], np.array([1.0]), 1 + 0j])
def test_a_function_returning_what_is_no_real_number_fails_the_design(user_functions, value):
    with pytest.raises(CosimOptError, match=r"returned .*, not a number"):
        function_value("edge_functions:returns", {"value": value}, {})


@pytest.mark.parametrize("value", [3, 2.5, np.float32(1.5), np.float64(-4.0), np.int64(7), np.uint8(200)])
def test_real_numbers_of_python_and_numpy_count(user_functions, value):
    assert function_value("edge_functions:returns", {"value": value}, {}) == float(value)



# -- slow: on the half car ------------------------------------------------------------------
SMALL = ["--pop-size", "8", "--generations", "2", "--seed", "4", "--workers", "0"]
PAPER_ROAD = (ROOT / "examples" / "paper.toml").read_text().split("[[design_variables]]")[0].replace(
    'name = "paper"', 'name = "derived_only"')


def state_of(run: Path) -> str:
    with closing(sqlite3.connect(run / "run.sqlite")) as db:
        return json.loads(db.execute("SELECT value FROM meta WHERE key = 'state'").fetchone()[0])


def test_a_study_of_derived_objectives_only_runs_and_reports_without_a_response_figure(halfcar_fmu, tmp_path, capsys):
    study = tmp_path / "derived.toml"
    study.write_text(PAPER_ROAD + DESIGN + """
[[objectives]]
name = "stiffness"
expression = "kf1/1000"

[[objectives]]
name = "softness"
expression = "20000/kf1 + bf/1000"
""")
    run = tmp_path / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(run), *SMALL]) == 0
    assert state_of(run) == "finished"
    assert not list(run.glob("responses*.png")) and (run / "level_diagrams_objectives.png").is_file()
    with open(run / "pareto.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert all(float(r["stiffness"]) == pytest.approx(float(r["kf1"]) / 1000) for r in rows)
    (run / "report.html").unlink()
    assert main(["report", str(run)]) == 0 and (run / "report.html").is_file()
    capsys.readouterr()
    assert main(["simulate", "--fmu", str(halfcar_fmu), "--study", str(study), "--json", "--out", str(tmp_path / "s")]) == 0
    assert json.loads(capsys.readouterr().out)["stiffness"] == pytest.approx(10.0)  # the FMU's kf1 = 10000


def test_a_function_that_exits_in_a_serial_run_fails_its_designs_and_the_run_finishes(
        halfcar_fmu, tmp_path, user_functions, capsys):
    study = tmp_path / "exits.toml"
    study.write_text(PAPER_ROAD + DESIGN + objective("J1")
                     + '\n[[objectives]]\nname = "price"\nfunction = "edge_functions:exits_above"\n')
    run = tmp_path / "run"
    assert main(["run", "--fmu", str(halfcar_fmu), "--study", str(study), "--out", str(run), *SMALL]) == 0
    assert state_of(run) == "finished"
    with closing(sqlite3.connect(run / "run.sqlite")) as db:
        errors = [e for (e,) in db.execute("SELECT error FROM evaluations WHERE status = 'failed'")]
    assert errors and all("exited (SystemExit: too stiff to price)" in e for e in errors)


# 5. what export writes, a study reads ------------------------------------------------------
@pytest.mark.slow  # builds a native FMU
def test_an_exported_design_with_a_state_start_value_reads_back_as_fixed_parameters(tmp_path, capsys):
    from native_fmus import build_native_fmu
    from test_discrete import DISCRETE_STUDY, DISCRETE_XML, FMUS
    fmu = build_native_fmu(FMUS / "discrete_fmi2.c", DISCRETE_XML, "discrete", tmp_path / "discrete.fmu")
    (tmp_path / "drop.toml").write_text(DISCRETE_STUDY)
    run = tmp_path / "run"
    assert main(["run", "--fmu", str(fmu), "--study", str(tmp_path / "drop.toml"), "--out", str(run), *SMALL]) == 0
    assert main(["export", str(run), "--design", "C", "--out", str(tmp_path / "e.toml")]) == 0  # the trade-off
    exported = tomllib.loads((tmp_path / "e.toml").read_text())["fixed_parameters"]
    assert set(exported) == {"n", "doubled", "mode", "h"}  # h: a state's start value (local, initial="exact")
    # the design fixed, another state varied: the study the export is pasted into
    pinned = DISCRETE_STUDY.split("[[design_variables]]")[0] + """[[design_variables]]
parameter = "v"
low = -1.0
high = 0.0
""" + "[[objectives]]" + DISCRETE_STUDY.split("[[objectives]]", 1)[1] + "\n" + (tmp_path / "e.toml").read_text()
    (tmp_path / "pinned.toml").write_text(pinned)
    assert load_study(tmp_path / "pinned.toml").fixed_parameters["h"] == exported["h"]
    capsys.readouterr()
    assert main(["simulate", "--fmu", str(fmu), "--study", str(tmp_path / "pinned.toml"), "--json",
                 "--out", str(tmp_path / "sim")]) == 0  # v at the FMU's start value, 0: as in the run
    values = json.loads(capsys.readouterr().out)
    with open(run / "pareto.csv", newline="") as f:
        row = next(r for r in csv.DictReader(f) if "C" in r["label"].split(";"))
    assert (values["J1"], values["J2"]) == (float(row["J1"]), float(row["J2"]))

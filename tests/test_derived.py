"""Objectives and constraints in the study file: metrics over time windows, sense, and derived
ones (an expression or a Python function); every mistake named with its line, before anything runs."""
from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

from cosim_opt.errors import StudyError
from cosim_opt.problem.checks import consistency_problems
from cosim_opt.problem.evaluator import Evaluator, combine
from cosim_opt.problem.expressions import load_function
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import load_study, study_from_dict, write_study
from fakes import FakeModel, tunable

HEAD = """name = "derived"

[simulation]
stop_time_s = 4.5
step_s = 0.01
output_interval_s = 0.01

[road]
front_input = "z01"

[[design_variables]]
parameter = "kf1"
low = 5000.0
high = 15000.0

[[design_variables]]
parameter = "bf"
low = 500.0
high = 2000.0

[fixed_parameters]
br = 800.0
"""

MEASURED = """
[[objectives]]
name = "comfort"
output = "acc_front"
metric = "rms"
window_s = [1.0, 2.0]
"""


def study_text(*tables: str) -> str:
    return HEAD + MEASURED + "".join(tables)


def loaded(tmp_path, *tables: str):
    path = tmp_path / "s.toml"
    path.write_text(study_text(*tables))
    return load_study(path)


def problems_of(tmp_path, *tables: str) -> list[str]:
    with pytest.raises(StudyError) as e:
        loaded(tmp_path, *tables)
    return e.value.problems


def line_of(text: str, fragment: str) -> int:
    return next(n for n, line in enumerate(text.splitlines(), start=1) if fragment in line)


COST = """
[[objectives]]
name = "cost"
expression = "0.02*kf1 + 0.5*(bf + br)"
"""
RATIO = """
[[constraints]]
name = "ratio"
expression = "comfort / travel"
upper = 2.0

[[constraints]]
name = "travel"
output = "defl_front"
metric = "integral_abs"
upper = 1.0
"""


def test_a_derived_objective_lands_in_its_column_of_f(tmp_path):
    study = loaded(tmp_path, COST, """
[[objectives]]
name = "travel"
output = "defl_front"
""")
    assert [o.name for o in study.objectives] == ["comfort", "cost", "travel"]
    f, c, g = combine(study, {"default": {"comfort": 0.7, "travel": 0.05}}, {"kf1": 10000.0, "bf": 1000.0, "br": 800.0})
    np.testing.assert_allclose(f, [0.7, 0.02 * 10000 + 0.5 * (1000 + 800), 0.05], rtol=1e-12)
    assert c.size == 0 and g.size == 0


def test_a_derived_constraint_is_a_ratio_of_two_metrics_with_its_violation(tmp_path):
    study = loaded(tmp_path, RATIO)
    f, c, g = combine(study, {"default": {"comfort": 0.9, "travel": 0.3}}, {"kf1": 1.0, "bf": 1.0, "br": 1.0})
    np.testing.assert_allclose(c, [3.0, 0.3])
    np.testing.assert_allclose(g, [(3.0 - 2.0) / 2.0, (0.3 - 1.0) / 1.0])


def test_a_derived_item_reads_another_derived_one_and_the_worst_load_case(tmp_path):
    study = loaded(tmp_path, """
[[objectives]]
name = "double"
expression = "2 * half"

[[constraints]]
name = "half"
expression = "comfort / 2"
upper = 1.0
""")
    two_cases = dataclasses.replace(study, load_cases=tuple(
        dataclasses.replace(case, name=name) for name in ("a", "b") for case in study.cases()))
    f, c, _ = combine(two_cases, {"a": {"comfort": 0.4}, "b": {"comfort": 0.6}})
    np.testing.assert_allclose(f, [0.6, 0.6])  # comfort: the max over the cases; double = 2 * (0.6 / 2)
    np.testing.assert_allclose(c, [0.3])


@pytest.fixture
def cost_module(tmp_path, monkeypatch):
    (tmp_path / "car_costs.py").write_text(
        "def cost(design, metrics):\n    return design['kf1'] / 1000 + design['br'] / 100 + 10 * metrics['comfort']\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("car_costs", None)
    load_function.cache_clear()


def test_a_function_objective_gets_the_design_and_the_metrics(tmp_path, cost_module):
    study = loaded(tmp_path, '\n[[objectives]]\nname = "cost"\nfunction = "car_costs:cost"\n')
    f, _, _ = combine(study, {"default": {"comfort": 0.5}}, {"kf1": 12000.0, "bf": 900.0, "br": 800.0})
    np.testing.assert_allclose(f, [0.5, 12.0 + 8.0 + 5.0])


def test_new_keys_round_trip_through_the_file(tmp_path, cost_module):
    study = loaded(tmp_path, COST, RATIO, '\n[[objectives]]\nname = "f"\nfunction = "car_costs:cost"\n'
                                          'unit = "EUR"\nsense = "min"\n')
    assert study.objectives[0].window_s == (1.0, 2.0) and study.objectives[0].metric == "rms"
    assert study.constraints[1].metric == "integral_abs" and study.constraints[0].metric is None
    write_study(study, tmp_path / "again.toml")
    assert load_study(tmp_path / "again.toml") == study
    maximised = dataclasses.replace(study, objectives=(dataclasses.replace(study.objectives[0], sense="max"),))
    write_study(maximised, tmp_path / "max.toml")
    assert load_study(tmp_path / "max.toml") == maximised


def test_an_objective_without_a_metric_keeps_the_papers_default():
    assert Objective("J1", "acc_front").metric == "two_norm"
    assert Objective("cost", expression="kf1").metric is None


def test_the_minimisation_view_negates_the_maximised_objectives_only(tmp_path):
    study = loaded(tmp_path, COST.replace('name = "cost"', 'name = "grip"\nsense = "max"'))
    F = np.array([[0.7, 10.0], [0.2, -3.0]])
    view = study.minimisation_view(F)
    np.testing.assert_array_equal(view, [[0.7, -10.0], [0.2, 3.0]])
    np.testing.assert_array_equal(study.minimisation_view(view), F)  # and back
    np.testing.assert_array_equal(study.minimisation_view(F[0]), [0.7, -10.0])
    # combine keeps the objective's own value: never negated in front of the user
    f, _, _ = combine(study, {"default": {"comfort": 0.7}}, {"kf1": 0.0, "bf": 20.0, "br": 0.0})
    np.testing.assert_allclose(f, [0.7, 10.0])


def test_a_maximised_objective_passes_the_checks_as_a_minimised_one_does(tmp_path):
    study = loaded(tmp_path, COST.replace('name = "cost"', 'name = "grip"\nsense = "max"'))
    assert consistency_problems(study) == consistency_problems(loaded(tmp_path, COST))


@pytest.mark.parametrize("table, fragment, phrase", [
    ('name = "c"\nexpression = "0.02*kf + bf"\n', "expression",
     "objective c: 'kf' is not a design variable, fixed parameter, objective or constraint (did you mean 'kf1'"),
    ('name = "c"\nexpression = "__import__(\'os\')"\n', "expression",
     "objective c: the function '__import__' is not allowed in an expression: only abs, sqrt"),
    ('name = "c"\nexpression = "bf.real"\n', "expression", "(attribute access)"),
    ('name = "c"\noutput = "acc_rear"\nexpression = "bf"\n', "expression",
     "a derived objective (expression) has no output: it"),
    ('name = "c"\nmetric = "rms"\nexpression = "bf"\n', "expression",
     "a derived objective (expression) has no metric"),
    ('name = "c"\nexpression = "bf"\nwindow_s = [0.0, 1.0]\n', "expression", "has no window_s"),
    ('name = "c"\nexpression = "bf"\nfunction = "m:f"\n', "expression", "give expression or function, not both"),
    ('name = "c"\nunit = "m"\n', 'name = "c"', "give output (an FMU variable, with a metric), or expression or function"),
    ('name = "c"\nfunction = "no_such_module_here:f"\n', "function", "cannot import 'no_such_module_here'"),
    ('name = "c"\noutput = "x"\nsense = "maximise"\n', "sense", "must be 'min' or 'max'"),
    ('name = "c"\noutput = "x"\nwindow_s = [4.0, 5.0]\n', "[4.0, 5.0]",
     "objective c: window_s = [4, 5] is outside the simulation, which runs from 0 to 4.5 s"),
    ('name = "c"\noutput = "x"\nwindow_s = [-1.0, 1.0]\n', "[-1.0, 1.0]", "is outside the simulation"),
    ('name = "c"\noutput = "x"\nwindow_s = [2.0, 1.0]\n', "[2.0, 1.0]", "window_s = [2, 1]: t0 must be before t1"),
    ('name = "c"\noutput = "x"\nmetric = "integral_abs"\nwindow_s = [1.001, 1.009]\n', "[1.001, 1.009]",
     "holds 0 output samples of the simulation (every 0.01 s); integral_abs needs at least 2"),
    ('name = "c"\noutput = "x"\nmetric = "peak_to_peak"\nwindow_s = [1.0, 1.005]\n', "[1.0, 1.005]",
     "holds 1 output sample of the simulation (every 0.01 s); peak_to_peak needs at least 2"),
    ('name = "c"\noutput = "x"\nwindow_s = [1.0, "2"]\n', '"2"]', "must be two times in seconds"),
    ('name = "c"\noutput = "x"\nwindow_s = 2.0\n', None, "objectives]] #2.window_s: expected an array"),
])
def test_each_mistake_is_named_with_its_line(tmp_path, table, fragment, phrase):
    table = "\n[[objectives]]\n" + table
    problems = problems_of(tmp_path, table)
    assert any(phrase in p for p in problems), problems
    if fragment is not None:
        text = study_text(table)
        line = line_of(text[text.index(table):], fragment) + text[:text.index(table)].count("\n")
        assert any(f"(line {line}): " in p and phrase in p for p in problems), (line, problems)


def test_derived_items_that_need_each_other_are_refused(tmp_path):
    problems = problems_of(tmp_path, """
[[objectives]]
name = "a"
expression = "b + 1"

[[constraints]]
name = "b"
expression = "2 * a"
upper = 1.0

[[objectives]]
name = "selfish"
expression = "selfish * 2"

[[objectives]]
name = "fine"
expression = "a + b"
""")
    cycles = [p for p in problems if "derived from itself" in p]
    assert len(cycles) == 2, problems
    assert "objective a: derived from itself, through a -> b -> a" in cycles[0]
    assert "objective selfish: derived from itself, through selfish -> selfish" in cycles[1]


def test_a_name_that_is_a_parameter_and_an_objective_is_refused(tmp_path):
    problems = problems_of(tmp_path, '\n[[objectives]]\nname = "br"\noutput = "x"\n'
                                     '\n[[objectives]]\nname = "c"\nexpression = "br * 2"\n')
    assert any("'br' is both a parameter and an objective or constraint" in p for p in problems)


def test_a_window_outside_one_load_case_names_that_case(tmp_path):
    problems = problems_of(tmp_path, """
[[load_cases]]
name = "long"

[[load_cases]]
name = "short"
simulation = { stop_time_s = 1.5 }
""")
    assert problems == [p for p in problems if "window_s = [1, 2] is outside load case 'short', which runs "
                        "from 0 to 1.5 s" in p] and len(problems) == 1
    assert f"(line {line_of(study_text(), 'window_s')})" in problems[0]


def test_python_built_studies_get_the_same_checks():
    study = dataclasses.replace(paper_study(), objectives=(
        *paper_study().objectives, Objective("bad", expression="kf1 + nothere"),
        Objective("late", "acc_front", "rms", window_s=(4.0, 9.0))))
    text = "\n".join(consistency_problems(study))
    assert "objective bad: 'nothere' is not a design variable" in text
    assert "objective late: window_s = [4, 9] is outside the simulation" in text


def ramp(t: np.ndarray, parameters: dict[str, float], outputs: list[str]) -> np.ndarray:
    """Every output is the time t, at every output sample."""
    return np.repeat(t[:, None], len(outputs), axis=1)


def test_the_evaluator_takes_each_metric_over_its_window_and_fills_the_derived_columns(tmp_path):
    study = loaded(tmp_path, COST, """
[[objectives]]
name = "area"
output = "defl_front"
metric = "integral_abs"
window_s = [1.0, 3.0]

[[constraints]]
name = "late_mean"
output = "acc_front"
metric = "mean"
window_s = [4.0, 4.5]
upper = 1.0
""")
    # the evaluator's own code over a model without an FMU
    evaluator = Evaluator(study, FakeModel(tunable(("kf1", "bf", "br"), "7.0"), ramp))
    e = evaluator.evaluate(np.array([10000.0, 1000.0]))
    assert e.ok, e.error
    # the rms of the ramp from 1 to 2 s: of its 101 samples there, by another grid's arithmetic
    rms_1_2 = float(np.sqrt(np.mean(np.linspace(1.0, 2.0, 101) ** 2)))
    np.testing.assert_allclose(e.f, [rms_1_2, 0.02 * 10000 + 0.5 * (1000 + 800), (3.0**2 - 1.0**2) / 2], rtol=1e-9)
    np.testing.assert_allclose(e.c, [4.25], rtol=1e-12)
    np.testing.assert_allclose(e.g, [(4.25 - 1.0) / 1.0], rtol=1e-12)
    assert set(e.cases["default"]) == {"comfort", "area", "late_mean"}  # the derived ones are not per case
    reference = evaluator.objectives(None)  # the FMU's start values (7.0) stand in for the design
    assert reference[1] == pytest.approx(0.02 * 7.0 + 0.5 * (7.0 + 800))


def test_the_documented_examples_load_with_the_paper_study(tmp_path, monkeypatch):
    import re
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    docs = (root / "docs" / "studies.md").read_text(encoding="utf-8")
    blocks = [b for b in re.findall(r"```toml\n(.*?)```", docs, flags=re.S)  # those that only add items
              if set(re.findall(r"^\[.*\]$", b, flags=re.M)) <= {"[[objectives]]", "[[constraints]]"}]
    assert len(blocks) >= 2 and any("expression" in b for b in blocks) and any("window_s" in b for b in blocks)
    (tmp_path / "my_models").mkdir()
    (tmp_path / "my_models" / "__init__.py").write_text("")
    (tmp_path / "my_models" / "mass.py").write_text("def total(design, metrics):\n    return 1000.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "documented.toml"
    path.write_text((root / "examples" / "paper.toml").read_text() + "\n" + "\n".join(blocks))
    try:
        study = load_study(path)
    finally:
        for name in ("my_models", "my_models.mass"):
            sys.modules.pop(name, None)
        load_function.cache_clear()
    assert {"settling", "cost", "mass"} <= {o.name for o in study.objectives}
    assert {"final_pitch", "balance"} <= {c.name for c in study.constraints}
    assert not consistency_problems(study)


@pytest.mark.slow
def test_on_the_half_car_a_window_and_a_derived_objective_are_what_the_samples_say(halfcar_fmu, tmp_path):
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    path = tmp_path / "s.toml"
    path.write_text((root / "examples" / "paper.toml").read_text() + """
[[objectives]]
name = "late_travel"
output = "defl_front"
metric = "integral_square"
window_s = [1.5, 3.0]

[[objectives]]
name = "cost"
expression = "0.02*kf1 + 0.02*kr1 + 0.5*(bf + br) + 100 * J1 / J2"

[[constraints]]
name = "settled"
output = "theta"
metric = "final"
upper = 0.01
lower = -0.01
""")
    x = np.array([12000.0, 9000.0, 1500.0, 800.0, 100000.0, 120000.0])
    with Evaluator.open(load_study(path), halfcar_fmu) as evaluator:
        e = evaluator.evaluate(x)
        response = evaluator.response(x, ["defl_front", "theta"])
    assert e.ok, e.error
    t, y = response.times, response.outputs["defl_front"]
    inside = (t >= 1.5 - 1e-9) & (t <= 3.0 + 1e-9)
    from scipy.integrate import trapezoid
    assert e.f[4] == pytest.approx(trapezoid(y[inside] ** 2, t[inside]), rel=1e-12)
    assert e.f[5] == pytest.approx(0.02 * 12000 + 0.02 * 9000 + 0.5 * (1500 + 800) + 100 * e.f[0] / e.f[1])
    assert e.c[0] == response.outputs["theta"][-1]

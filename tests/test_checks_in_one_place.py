"""Each concern of a study in one place: its checks in the checks modules (the study alone:
problem.checks, problem.signal_checks and problem.objective_checks; against an FMU: problem.fmu_checks), every name of
the problem layer imported from the module that defines it (no module passes on another's
names), and the study file read by its dataclasses' declared field types."""
from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import pytest

from cosim_opt.errors import StudyError
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import study_from_dict

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "src" / "cosim_opt" / "problem"
CHECKS = {"checks", "signal_checks", "objective_checks", "fmu_checks", "robust_checks"}


def top_level_names(path: Path) -> set[str]:
    """The names a module defines itself (functions, classes, assignments), not those it imports."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
    return names


def test_every_name_of_the_problem_layer_is_imported_from_the_module_that_defines_it():
    """In the package, its tests, benchmarks and examples: `from cosim_opt.problem.study import
    Objective` would work through study's own import, and hide where Objective lives."""
    defined = {f"cosim_opt.problem.{p.stem}": top_level_names(p) for p in PROBLEM.glob("*.py")}
    passed_on = []
    for folder in ("src", "tests", "benchmarks", "examples"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module in defined:
                    passed_on += [f"{path.relative_to(ROOT)}:{node.lineno} takes {a.name} from {node.module}"
                                  for a in node.names if a.name not in defined[node.module]]
    assert not passed_on, "\n".join(passed_on)


def test_the_checks_of_a_study_are_defined_in_the_checks_modules():
    """A function of the problem layer that returns problems (`..._problem`, `..._problems`)
    lives in a checks module, so that a reader looking for a check has few files to read."""
    elsewhere = [f"problem/{path.name}: {node.name}"
                 for path in sorted(PROBLEM.glob("*.py")) if path.stem not in CHECKS
                 for node in ast.parse(path.read_text()).body
                 if isinstance(node, ast.FunctionDef) and re.search(r"(^|_)problems?$", node.name)]
    assert not elsewhere, "\n".join(elsewhere)


def test_the_architecture_lists_every_module_of_the_problem_layer():
    row = next(line for line in (ROOT / "docs" / "ARCHITECTURE.md").read_text().splitlines()
               if line.startswith("| `problem/` |"))
    listed = set(re.findall(r"`([a-z_]+)`", row.rsplit("|", 2)[1]))
    assert listed == {p.stem for p in PROBLEM.glob("*.py")} - {"__init__"}


# a study with one table of each kind the reader builds, each with every key given (the input's
# signal is none of SETTINGS, so that the reader checks its every key rather than refuse them)
EVERY_TABLE = {
    "simulation": {"stop_time_s": 1.0, "step_s": 0.01, "output_interval_s": 0.01, "master": "jacobi"},
    "road": {**paper_study().to_dict()["road"], "length_m": 100.0, "csv_path": "r.csv", "wheelbase_m": 2.0},
    "inputs": [{"input": "u", "signal": "any", "value": 1.0, "before": 0.0, "after": 1.0, "time_s": 0.5,
                "amplitude": 1.0, "frequency_hz": 1.0, "offset": 0.0, "phase_rad": 0.0, "f0_hz": 1.0, "f1_hz": 2.0,
                "duration_s": 1.0, "csv_path": "u.csv", "column": "u", "profile": "csv", "csv_by": "time",
                "iso_class": "C", "seed": 1, "track": "left", "length_m": 10.0, "speed_m_s": 1.0, "position_m": 1.0,
                "position_parameters": ["a"], "rate_input": "du", "curvature_input": "ddu"}],
    "design_variables": [{"parameter": "kf1", "low": 1.0, "high": 2.0, "unit": "N/m", "label": "k", "type": "real"}],
    "objectives": [{"name": "J1", "output": "y", "metric": "rms", "unit": "m", "load_cases": [], "aggregate": "max",
                    "window_s": [0.0, 1.0], "sense": "min", "expression": "1", "function": "m:f",
                    "statistic": "quantile", "k": 2.0, "q": 0.9}],
    "constraints": [{"name": "c", "output": "y", "metric": "peak", "upper": 1.0, "lower": 0.0, "load_cases": [],
                     "unit": "m", "window_s": [0.0, 1.0], "expression": "1", "function": "m:f",
                     "statistic": "probability", "k": 2.0, "q": 0.9, "max_probability": 0.1}],
    "execution": {"workers": 1, "dask": "tcp://h:1", "timeout_s": 1.0},
    "optimiser": {"algorithm": "nsga2", "max_evaluations": 10},
}
TABLES = {"simulation": "[simulation]", "road": "[road]", "inputs": "[[inputs]]", "execution": "[execution]",
          "optimiser": "[optimiser]", "design_variables": "[[design_variables]] #1", "objectives": "[[objectives]] #1",
          "constraints": "[[constraints]] #1"}


@pytest.mark.parametrize("table, key", [(table, key) for table, value in EVERY_TABLE.items()
                                        for key in (value[0] if isinstance(value, list) else value)])
def test_every_key_of_every_table_has_its_declared_type_checked(table, key):
    """A table where a key's value should be is no number, string, integer or array: the reader
    names the key, whatever its field's declared type (none is left unchecked)."""
    data = {name: [dict(v[0])] if isinstance(v, list) else dict(v) for name, v in EVERY_TABLE.items()}
    entry = data[table][0] if isinstance(data[table], list) else data[table]
    entry[key] = {"a": 1}
    where = "[[inputs]] #1" if (table, key) == ("inputs", "input") else TABLES[table]  # an input is named by its name
    with pytest.raises(StudyError) as raised:
        study_from_dict(data, source="s.toml")
    assert any(re.fullmatch(rf"s\.toml: {re.escape(where)}\.{key}: expected an? [a-z ]+, got \{{'a': 1\}}", p)
               for p in raised.value.problems), raised.value.problems



def test_the_tables_above_give_every_key_the_reader_knows():
    """So that a field added to a table's dataclass is in the test above."""
    from cosim_opt.problem.objectives import Constraint
    from cosim_opt.problem.signals import Input, Road
    from cosim_opt.problem.study import DesignVariable, Execution, Optimiser, Simulation
    classes = {"simulation": Simulation, "road": Road, "inputs": Input, "design_variables": DesignVariable,
               "objectives": Objective, "constraints": Constraint, "execution": Execution, "optimiser": Optimiser}
    for table, cls in classes.items():
        value = EVERY_TABLE[table]
        assert set(value[0] if isinstance(value, list) else value) == {f.name for f in dataclasses.fields(cls)}, table

def paper_with(**tables: object) -> dict:
    return {**paper_study().to_dict(), **tables}


@pytest.mark.parametrize("table, key, value", [
    ("objectives", "load_cases", [1]),
    ("constraints", "load_cases", ["a", 2.5]),
    ("inputs", "position_parameters", [True]),
])
def test_an_array_of_names_holding_another_value_is_refused_at_load(table, key, value):
    """`tuple[str, ...]` fields hold strings: a number among them was read, and became a
    traceback in the checks (a suggestion for a misspelt name of 1)."""
    entries = {"objectives": [{"name": "J9", "output": "acc_front"}],
               "constraints": [{"name": "c", "output": "acc_front", "upper": 1.0}],
               "inputs": [{"input": "u", "signal": "iso8608", "iso_class": "C", "speed_m_s": 20.0}]}
    data = paper_with(**{table: [{**entries[table][0], key: value}]})
    with pytest.raises(StudyError) as raised:
        study_from_dict(data, source="s.toml")
    assert any(p.endswith(f".{key}: expected an array of strings, got {value!r}") for p in raised.value.problems), \
        raised.value.problems


def test_a_road_of_names_holding_a_number_is_refused_at_load():
    road = {**paper_study().to_dict()["road"], "wheelbase_parameters": ["a", 1.5]}
    with pytest.raises(StudyError, match=r"s\.toml: \[road\]\.wheelbase_parameters: expected an array of strings, "
                                         r"got \['a', 1\.5\]"):
        study_from_dict(paper_with(road=road), source="s.toml")


@pytest.mark.parametrize("table", ["simulation", "road"])
def test_a_study_table_that_is_no_table_is_reported_once_beside_load_cases(table):
    """A load case replaces keys of the study's [road] and [simulation]; one that is no table
    was merged with the case's keys (a TypeError) instead of being reported."""
    data = paper_with(**{table: "fast", "load_cases": [{"name": "a"}, {"name": "b", table: {"step_s": 0.01}
                                                                       if table == "simulation" else {"speed_m_s": 9.0}}]})
    with pytest.raises(StudyError) as raised:
        study_from_dict(data, source="s.toml")
    assert raised.value.problems == [f"s.toml: [{table}]: expected a table, got str"]


def test_an_infinite_stop_time_beside_a_window_is_a_problem_not_a_traceback(tmp_path):
    """TOML writes infinity as inf; the window's check counted the samples of an endless run."""
    from cosim_opt.problem.checks import consistency_problems
    from cosim_opt.problem.study_file import load_study, write_study
    study = dataclasses.replace(paper_study(), objectives=(Objective("J1", "acc_front", window_s=(1.0, 2.0)),))
    write_study(study, tmp_path / "s.toml")
    text = (tmp_path / "s.toml").read_text().replace("stop_time_s = 4.5", "stop_time_s = inf")
    (tmp_path / "s.toml").write_text(text)
    assert "simulation.stop_time_s = inf must be a positive number" in consistency_problems(load_study(tmp_path / "s.toml"))

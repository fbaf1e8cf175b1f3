"""Each concern of a study in one place: its checks in the checks modules (the study alone:
problem.checks and problem.objective_checks; against an FMU: problem.fmu_checks), every name of
the problem layer imported from the module that defines it (no module passes on another's
names), and the study file read by its dataclasses' declared field types."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "src" / "cosim_opt" / "problem"
CHECKS = {"checks", "objective_checks", "fmu_checks"}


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
    lives in a checks module, so that a reader looking for a check has three files to read."""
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

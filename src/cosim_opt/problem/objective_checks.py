"""The checks of a study's objectives and constraints on their own (`item_problems`): where each
value comes from (measured or derived, not both), its sense, its time window against each load
case's simulation, the names its expression uses, its function's import, and derived items
computed from each other. The study file's reader calls it with the line of each problem; the
checks of the whole study (problem.checks) without."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence

from cosim_opt.problem.expressions import load_function, parse
from cosim_opt.problem.metrics import NEEDS_TWO_SAMPLES, window_slice
from cosim_opt.problem.names import suggest
from cosim_opt.problem.objectives import SENSES, Item, Objective


def _named(item: Item, key: str) -> str:
    return f"{item.KIND} {item.name}"


def item_problems(items: Sequence[Item], *, cases: Mapping[str, tuple[float, float]],
                  parameters: Iterable[str], where: Callable[[Item, str], str] = _named) -> list[str]:
    """What is wrong with the objectives and constraints: a source that is neither or both
    measured and derived, a bad sense, a window outside a load case's simulation (cases: name ->
    (stop_time_s, output_interval_s)), an expression that does not parse or names what is
    neither a parameter (`parameters`: design variables and fixed ones) nor another item, a
    function that cannot be imported, derived items computed from each other.
    `where(item, key)` names the item (and its line, where there is a file) in each problem."""
    p: list[str] = []
    known = set(parameters)
    names = [i.name for i in items]
    for item in items:
        p += [f"{where(item, key)}: {problem}" for key, problem in _source_problems(item, cases)]
        if isinstance(item, Objective) and item.sense not in SENSES:
            p.append(f"{where(item, 'sense')}: sense = {item.sense!r} must be 'min' or 'max'")
        if item.expression is not None:
            try:
                expression = parse(item.expression)
            except ValueError as e:
                p.append(f"{where(item, 'expression')}: {e}")
                continue
            for name in sorted(expression.names):
                if name in known and name in names:
                    p.append(f"{where(item, 'expression')}: {name!r} is both a parameter and an objective "
                             "or constraint: rename the objective or constraint")
                elif name not in known and name not in names:
                    p.append(f"{where(item, 'expression')}: {name!r} is not a design variable, fixed parameter, "
                             f"objective or constraint{suggest(name, [*known, *names])}")
        if item.function is not None:
            try:
                load_function(item.function)
            except ValueError as e:
                p.append(f"{where(item, 'function')}: {e}")
    for cycle in _cycles(items, known):
        p.append(f"{where(cycle[0], 'expression')}: derived from itself, through "
                 f"{' -> '.join(i.name for i in cycle + [cycle[0]])}: one of them must not need the next")
    return p


def _source_problems(item: Item, cases: Mapping[str, tuple[float, float]]) -> list[tuple[str, str]]:
    """(key, problem) of where the item's value comes from."""
    if item.expression is not None and item.function is not None:
        return [("expression", "give expression or function, not both")]
    if item.derived:
        key = "expression" if item.expression is not None else "function"
        given = [k for k, v in (("output", item.output), ("metric", item.metric), ("window_s", item.window_s),
                                ("load_cases", item.load_cases)) if v]
        if isinstance(item, Objective) and item.aggregate != "max":
            given.append("aggregate")
        if given:
            return [(key, f"a derived {item.KIND} ({key}) has no {', '.join(given)}: it is computed from the "
                          "design and the other objectives' and constraints' values over their load cases")]
        return []
    if item.output is None:
        return [("name", f"give output (an FMU variable, with a metric), or expression or function "
                         f"(a derived {item.KIND})")]
    return [("window_s", problem) for problem in _window_problems(item, cases)]


def _window_problems(item: Item, cases: Mapping[str, tuple[float, float]]) -> list[str]:
    window = item.window_s
    if window is None:
        return []
    if len(window) != 2 or not all(isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                                   for t in window):
        return [f"window_s = {list(window)!r} must be two times in seconds, [t0, t1]"]
    t0, t1 = window
    shown = f"window_s = [{t0:g}, {t1:g}]"
    if t0 >= t1:
        return [f"{shown}: t0 must be before t1"]
    needed = 2 if item.metric in NEEDS_TWO_SAMPLES else 1
    p = []
    for case in item.load_cases or tuple(cases):
        if case not in cases:
            continue  # an unknown load case: checks reports it
        stop, interval = cases[case]
        if not (0 < stop < math.inf and interval > 0):
            continue  # a bad simulation: checks reports it
        on = f"load case {case!r}" if len(cases) > 1 or case != "default" else "the simulation"
        if t0 < 0 or t1 > stop * (1 + 1e-12):
            p.append(f"{shown} is outside {on}, which runs from 0 to {stop:g} s")
            continue
        n = int(round(stop / interval)) + 1
        samples = len(range(n)[window_slice(n, interval, (t0, t1))])
        if samples < needed:
            p.append(f"{shown} holds {samples} output sample{'s' * (samples != 1)} of {on} (every "
                     f"{interval:g} s); {item.metric} needs at least {needed}: widen it")
    return p


def _cycles(items: Sequence[Item], parameters: set[str]) -> list[list[Item]]:
    """The chains of expressions that need themselves (each found once, by a depth-first search)."""
    by_name = {i.name: i for i in items if i.expression is not None}

    def needs(item: Item) -> list[Item]:
        try:
            names = parse(item.expression or "").names
        except ValueError:
            return []
        return [by_name[n] for n in sorted(names) if n in by_name and n not in parameters]

    found: list[list[Item]] = []
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(path: list[Item]) -> None:
        state[path[-1].name] = 1
        for other in needs(path[-1]):
            if state.get(other.name) == 1:
                found.append(path[[i.name for i in path].index(other.name):])
            elif other.name not in state:
                visit(path + [other])
        state[path[-1].name] = 2

    for item in by_name.values():
        if item.name not in state:
            visit([item])
    return found


# the columns that pareto.csv, doe.csv and table2.csv write besides the study's names
# (outputs.report, campaigns.doe), by file
OWN_COLUMNS = {"label": "pareto.csv", "norm_Jbar": "pareto.csv", "status": "doe.csv", "error": "doe.csv",
               "design": "table2.csv", "meaning": "table2.csv"}
_NAMED_COLUMNS = ("pareto.csv", "doe.csv", "table2.csv")  # a design variable's, objective's, constraint's


Claimant = tuple[str, int]  # an entry of the study file: its table and its index there ('objectives', 0)


def column_problems(design_variables: Sequence[str], items: Sequence[Item]) -> list[tuple[Claimant, str, str]]:
    """(entry, key, problem) of each name that would be a second column of pareto.csv, doe.csv
    or table2.csv (a design variable's, an objective's or constraint's, an objective's
    `<name>_norm`, the files' own); the entry (its table, its index among the given design
    variables or the items of its kind) and its `key` are the one the problem asks to rename,
    for the study file to name its line. The one named second is the one to rename: an
    objective or constraint rather than an FMU variable."""
    p: list[tuple[Claimant, str, str]] = []
    objectives = [i for i in items if isinstance(i, Objective)]
    # (column, who claims it, in which files, the entry that says it, its key)
    claims: list[tuple[str, str, tuple[str, ...], Claimant, str]] = [
        (column, f"{file}'s own column", (file,), ("", -1), "") for column, file in OWN_COLUMNS.items()]
    claims += [(name, f"design variable {name!r}", _NAMED_COLUMNS, ("design_variables", k), "parameter")
               for k, name in enumerate(design_variables)]
    claims += [(f"{o.name}_norm", f"objective {o.name}'s normalised value", ("pareto.csv",), ("objectives", k), "name")
               for k, o in enumerate(objectives) if o.name not in (other.name for other in objectives[:k])]
    kinds = [i.KIND for i in items]
    claims += [(i.name, f"{i.KIND} {i.name!r}", _NAMED_COLUMNS, (f"{i.KIND}s", kinds[:n].count(i.KIND)), "name")
               for n, i in enumerate(items)]
    owners: dict[str, tuple[str, tuple[str, ...]]] = {}
    for column, who, files, entry, key in claims:
        if column not in owners:
            owners[column] = who, files
            continue
        first, first_files = owners[column]
        shared = [f for f in files if f in first_files]
        fix = f"no design variable can be called {column!r}" if key == "parameter" else f"rename the {who.split()[0]}"
        if who == first:
            p.append((entry, key, f"{who} appears more than once"))
        elif shared:
            p.append((entry, key, f"{who} and {first} would both be the column {column!r} of "
                                  f"{', '.join(shared)}: {fix}"))
    return p

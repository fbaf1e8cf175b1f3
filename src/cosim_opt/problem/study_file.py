"""The study file: TOML read into a Study (`load_study`, `study_from_dict`) and written back
(`write_study`, which load_study reads back equal).

Every unknown key, missing key and wrong type is reported at once in a `StudyError`, with the
checks of each entry's values (problem.checks, problem.objective_checks) that can name the
entry's line; a key's type is its dataclass field's (typing.get_type_hints), so a field is read
as it is declared. A load case replaces keys of [road] and [simulation], and settings of
[[inputs]] matched by input name (`inputs = [{input = "u", amplitude = 3.0}]`; naming another
signal replaces all of that input's settings, naming an input the study does not feed adds it).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from cosim_opt.errors import StudyError
from cosim_opt.files import write_atomic
from cosim_opt.fmi.system import is_system
from cosim_opt.problem.checks import case_name_problem, design_variable_problems, float64_problem, run_name_problem
from cosim_opt.problem.signal_checks import fed_twice, input_problems, not_a_setting
from cosim_opt.problem.names import suggest
from cosim_opt.problem.objective_checks import column_problems, item_problems
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.signals import SETTINGS, Input, Road, allowed
from cosim_opt.problem.robust_checks import robust_problems
from cosim_opt.problem.study import DesignVariable, Execution, LoadCase, Optimiser, Simulation, Study
from cosim_opt.problem.uncertainty import Robustness, Uncertain

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

_Built = TypeVar("_Built", bound="DataclassInstance")


def _build(cls: type[_Built], data: Any, where: str, problems: list[str]) -> _Built | None:
    """cls(**data) with every unknown key, missing key and wrong type reported."""
    if not isinstance(data, dict):
        problems.append(f"{where}: expected a table, got {type(data).__name__}")
        return None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            problems.append(f"{where}: unknown key '{key}'{suggest(key, fields)}")
            continue
        kwargs[key] = value
    required = [n for n, f in fields.items()
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    for name in required:
        if name not in kwargs:
            problems.append(f"{where}: missing key '{name}'")
    if any(n not in kwargs for n in required):
        return None
    wrong = False
    for name, value in kwargs.items():
        kind = _schema(cls)[name]
        if kind is not None and float in kind and (inexact := _inexact_integer(value)):
            problems.append(f"{where}.{name}: {inexact}")
            wrong = True
            continue
        kwargs[name] = value if kind is None else _typed(value, *kind)
        if kwargs[name] is _WRONG:
            assert kind is not None
            expected, elements = kind
            shown = _TYPE_NAMES[expected] + (f" of {_ELEMENT_NAMES[elements]}" if elements and isinstance(value, list)
                                             else "")
            problems.append(f"{where}.{name}: expected {shown}, got {value!r}")
            wrong = True
    return None if wrong else cls(**kwargs)


# the Python types of the TOML values a field takes (an array read as a tuple), by their names in a problem
_TYPE_NAMES = {float: "a number", str: "a string", int: "an integer", tuple: "an array"}
_ELEMENT_NAMES = {float: "numbers", str: "strings", int: "integers"}  # of an array of one type
_WRONG = object()  # what _typed gives for a value of another type


@functools.cache
def _schema(cls: type) -> dict[str, tuple[type, type | None] | None]:
    """Field name -> (the type of _TYPE_NAMES its TOML value must have, that of its elements for
    an array of one type), from the field's declared type; None for one of another type, left unchecked."""
    hints = typing.get_type_hints(cls)
    return {f.name: _value_type(hints[f.name]) for f in dataclasses.fields(cls)}


def _value_type(hint: Any) -> tuple[type, type | None] | None:
    """`X | None`: X's; `tuple[str, ...]`: (tuple, str); a tuple of a fixed length (window_s) has
    its elements checked by its value's own check, which names its shape: (tuple, None)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        given = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(given) != 1:
            return None
        hint = given[0]
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        one_type = len(args) == 2 and args[1] is Ellipsis and args[0] in _ELEMENT_NAMES
        return tuple, args[0] if one_type else None
    return (hint, None) if hint in _TYPE_NAMES else None


def _inexact_integer(value: Any) -> str | None:
    """Why a TOML integer (or one in an array) for a number would be rounded on its way to float64."""
    values = value if isinstance(value, list) else [value]
    return next((p for v in values if isinstance(v, int) and not isinstance(v, bool)
                 and (p := float64_problem(v))), None)


def _typed(value: Any, expected: type, elements: type | None) -> Any:
    """The TOML value as a field of the expected type holds it (an integer as a float, an array
    as a tuple, of elements of the type `elements` if given), or _WRONG."""
    if isinstance(value, bool):
        return _WRONG
    if expected is float and isinstance(value, int):
        return float(value)
    if expected is tuple and isinstance(value, list):
        value = tuple(value)
    if not isinstance(value, expected):
        return _WRONG
    if elements is None or not isinstance(value, tuple):
        return value
    items = tuple(_typed(v, elements, None) for v in value)
    return _WRONG if any(i is _WRONG for i in items) else items


def study_from_dict(data: dict[str, Any], *, source: str = "study", text: str = "") -> Study:
    """Build a Study from plain data (parsed TOML; `text`, the file's, to name lines in the
    problems); raises StudyError listing every problem."""
    problems: list[str] = []
    known = {f.name for f in dataclasses.fields(Study)} | {"system"}
    for key in data:
        if key not in known:
            problems.append(f"{source}: unknown key '{key}'{suggest(key, known)}")
    simulation = _build(Simulation, data.get("simulation", {}), f"{source}: [simulation]", problems)
    road = _build(Road, data["road"], f"{source}: [road]", problems) if "road" in data else None
    raw_inputs = _list(data, "inputs", source, problems)
    inputs = _inputs(raw_inputs, source, text, problems)
    dvs = [_build(DesignVariable, d, f"{source}: [[design_variables]] #{i + 1}", problems)
           for i, d in enumerate(_list(data, "design_variables", source, problems))]
    # a discrete one's bounds at load, naming the line (a Real one's with the study's other problems)
    problems += [f"{source}{_line_of(text, 'parameter', dv.parameter)}: [[design_variables]] {dv.parameter}: {p}"
                 for dv in dvs if dv and dv.type != "real" for p in design_variable_problems(dv)]
    objectives = [_build(Objective, d, f"{source}: [[objectives]] #{i + 1}", problems)
                  for i, d in enumerate(_list(data, "objectives", source, problems))]
    execution = _build(Execution, data.get("execution", {}), f"{source}: [execution]", problems)
    optimiser = _build(Optimiser, data.get("optimiser", {}), f"{source}: [optimiser]", problems)
    robust = _robust(data["robust"], f"{source}: [robust]", problems) if "robust" in data else None
    constraints = [_build(Constraint, d, f"{source}: [[constraints]] #{i + 1}", problems)
                   for i, d in enumerate(_list(data, "constraints", source, problems))]
    load_cases = []
    for i, case in enumerate(_list(data, "load_cases", source, problems)):
        where = f"{source}: [[load_cases]] #{i + 1}"
        if not isinstance(case, dict) or not isinstance(case.get("name"), str) or not case.get("name"):
            problems.append(f"{where}: needs a name (a non-empty string)")
            continue
        bad_name = case_name_problem(case["name"])
        if bad_name:
            problems.append(f"{where}{_line_of(text, 'name', case['name'])}: {bad_name}")
        where = f"{source}: load case {case['name']!r}"
        for key in case:
            if key not in _CASE_KEYS:
                problems.append(f"{where}: unknown key '{key}'{suggest(key, _CASE_KEYS)}"
                                " (a load case replaces keys of road, simulation and inputs)")
        overrides = {k: case.get(k, {}) for k in ("road", "simulation")}
        if not all(isinstance(v, dict) for v in overrides.values()):
            problems.append(f"{where}: road and simulation must be tables of keys to replace")
            continue
        if not all(isinstance(data.get(k, {}), dict) for k in ("road", "simulation")):
            continue  # the study's own [road] or [simulation] is no table: reported above
        case_road = None
        if "road" in data or "road" in case:
            case_road = _build(Road, {**data.get("road", {}), **overrides["road"]}, f"{where}: road", problems)
        case_sim = _build(Simulation, {**data.get("simulation", {}), **overrides["simulation"]},
                          f"{where}: simulation", problems)
        case_inputs = inputs if "inputs" not in case else \
            _case_inputs(case["inputs"], raw_inputs, inputs, where, problems)
        if not (case_road is None and ("road" in data or "road" in case)) and case_sim is not None:
            load_cases.append(LoadCase(case["name"], case_road, case_sim, case_inputs))
    fed = fed_twice(road, inputs)  # the study's own signals, with the line; a load case's where they differ
    problems += [f"{source}{_line_of(text, key, name)}: {problem}" for problem, key, name in fed]
    problems += [f"{source}: load case {case.name!r}: {problem}" for case in load_cases
                 for problem, _, _ in fed_twice(case.road, case.inputs) if problem not in {f[0] for f in fed}]
    fixed = data.get("fixed_parameters", {})
    if not isinstance(fixed, dict):
        problems.append(f"{source}: [fixed_parameters] must be a table of parameter names to numbers")
        fixed = {}
    for key, value in fixed.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            quoted = isinstance(value, str) and _is_number(value)
            problems.append(f"{source}: [fixed_parameters] {key} = {value!r} must be a number"
                            + (f", written without quotes: {key} = {value}" if quoted else ""))
        elif inexact := _inexact_integer(value):
            problems.append(f"{source}{_line_of(text, key, value)}: [fixed_parameters] {key}: {inexact}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        problems.append(f"{source}: name must be a non-empty string")
    else:
        bad_name = run_name_problem(name, "name" if "name" in data else "name (the file's, none is given)")
        if bad_name:
            problems.append(f"{source}{_line_of(text, 'name', name)}: {bad_name}")
    fmu = data.get("fmu", data.get("system"))  # a system (.ssp, .ssd) takes the FMU's place
    key = "fmu" if "fmu" in data else "system"
    if "fmu" in data and "system" in data:
        problems.append(f"{source}: give 'fmu' (one FMU) or 'system' (an .ssp or .ssd), not both")
    elif fmu is not None and not isinstance(fmu, str):
        problems.append(f"{source}: {key} must be a path string")
    elif key == "system" and fmu is not None and not is_system(fmu):
        problems.append(f"{source}: system = {fmu!r}: a system is an .ssp archive or an .ssd file; give an FMU "
                        "as fmu = ...")
    default = {"default": (simulation.stop_time_s, simulation.output_interval_s)} if simulation else {}
    tables: dict[str, Sequence[object | None]] = {"objective": objectives, "constraint": constraints}
    problems += item_problems(
        [i for i in [*objectives, *constraints] if i], parameters=[*(d.parameter for d in dvs if d), *fixed],
        cases={c.name: (c.simulation.stop_time_s, c.simulation.output_interval_s) for c in load_cases} or default,
        where=lambda item, key: f"{source}{_line_of_item(text, item, key, tables[item.KIND])}: {item.KIND} {item.name}")
    entries: dict[str, Sequence[object | None]] = {"design_variables": dvs, "objectives": objectives,
                                                   "constraints": constraints}
    problems += [f"{source}{_line_in_entry(text, table, _file_index(entries[table], k), key)}: {problem}"
                 for (table, k), key, problem in column_problems(
                     [d.parameter for d in dvs if d], [i for i in [*objectives, *constraints] if i])]
    if problems:
        raise StudyError(problems)
    # a table that did not build was reported above: from here on every one is there
    assert simulation and execution and optimiser
    study = Study(name=name, fmu=fmu, simulation=simulation, road=road, inputs=inputs,
                  design_variables=tuple(d for d in dvs if d), fixed_parameters={k: float(v) for k, v in fixed.items()},
                  objectives=tuple(o for o in objectives if o), execution=execution, load_cases=tuple(load_cases),
                  constraints=tuple(c for c in constraints if c), optimiser=optimiser, robust=robust)
    if problems := robust_problems(study):  # what needs the whole study: its load cases, signals, items
        raise StudyError([f"{source}: {problem}" for problem in problems])
    return study


def _robust(data: Any, where: str, problems: list[str]) -> Robustness | None:
    """[robust] with its [[robust.uncertain]] entries, each read by its declared types."""
    if not isinstance(data, dict) or not isinstance(data.get("uncertain", []), list):
        problems.append(f"{where}: expected a table, with its entries as [[robust.uncertain]]")
        return None
    entries = [_build(Uncertain, entry, f"{where} [[robust.uncertain]] #{i + 1}", problems)
               for i, entry in enumerate(data.get("uncertain", []))]
    robust = _build(Robustness, {k: v for k, v in data.items() if k != "uncertain"}, where, problems)
    built = tuple(entry for entry in entries if entry is not None)
    return None if robust is None or len(built) < len(entries) else dataclasses.replace(robust, uncertain=built)


_CASE_KEYS = ("name", "road", "simulation", "inputs")


def _inputs(entries: list[Any], source: str, text: str, problems: list[str], table: str = "[[inputs]]"
            ) -> tuple[Input, ...]:
    """[[inputs]] entries as Inputs, every problem named with the line of its `input = ...`."""
    built: list[Input] = []
    for i, entry in enumerate(entries):
        name = entry.get("input") if isinstance(entry, dict) else None
        at = f"{source}{_line_of(text, 'input', name)}: {table}" if isinstance(name, str) else \
            f"{source}: {table} #{i + 1}"
        signal = entry.get("signal") if isinstance(entry, dict) else None
        if isinstance(signal, str) and signal in SETTINGS:  # keys of no signal, named as such
            known = ("input", "signal", *allowed(signal))
            problems += [f"{at}: {not_a_setting(str(name), signal, key)}" for key in entry if key not in known]
            entry = {key: value for key, value in entry.items() if key in known}
        inp = _build(Input, entry, at, problems)
        if inp is not None and inp.input in (b.input for b in built):
            problems.append(f"{at}: input {inp.input!r} is named twice: one signal feeds one input")
        elif inp is not None:
            problems += [f"{at}: {p}" for p in input_problems(inp)]
            built.append(inp)
    return tuple(built)


def _case_inputs(overrides: Any, raw: list[Any], inputs: tuple[Input, ...], where: str,
                 problems: list[str]) -> tuple[Input, ...]:
    """A load case's inputs: the study's, each entry of `overrides` replacing settings of the input
    it names (all of them if it names another signal) or adding one the study does not feed."""
    if not isinstance(overrides, list) or not all(isinstance(o, dict) and isinstance(o.get("input"), str)
                                                  for o in overrides):
        problems.append(f"{where}: inputs: expected an array of tables, each naming its input, e.g. "
                        "inputs = [{input = \"u\", amplitude = 3.0}]")
        return inputs
    by_name = {inp.input: inp for inp in inputs}
    study_raw = {e["input"]: e for e in raw if isinstance(e, dict) and isinstance(e.get("input"), str)}
    named = [o["input"] for o in overrides]
    problems += [f"{where}: inputs: input {name!r} is named twice: one signal feeds one input"
                 for name in dict.fromkeys(n for n in named if named.count(n) > 1)]
    for override in overrides:
        base = study_raw.get(override["input"], {})
        if "signal" in override and override["signal"] != base.get("signal"):
            base = {}
        changed = _inputs([{**base, **override}], where, "", problems, "inputs")
        if changed:
            by_name[override["input"]] = changed[0]
    return tuple(by_name.values())


def _line_of(text: str, key: str, value: object) -> str:
    """' (line N)' of the first line of a TOML text that sets key to value, else ''."""
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            if tomllib.loads(line).get(key) == value:
                return f" (line {number})"
        except tomllib.TOMLDecodeError:
            continue
    return ""


def _file_index(built: Sequence[object | None], k: int) -> int:
    """The index in the file of the k-th entry of a table that built (None: one that did not)."""
    return [n for n, entry in enumerate(built) if entry is not None][k]


_HEADER = re.compile(r"\s*\[\[?\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")  # [table] or [[table]]


def _line_in_entry(text: str, table: str, index: int, key: str) -> str:
    """' (line N)' of the line that sets `key` in the index-th [[table]] entry of a TOML text,
    else '' (an entry of an inline array has no line of its own)."""
    seen, inside = -1, False
    for number, line in enumerate(text.splitlines(), start=1):
        header = _HEADER.match(line)
        if header:
            if line.strip().startswith("[[") and header.group(1) == table:
                seen += 1
            inside = line.strip().startswith("[[") and header.group(1) == table and seen == index
            continue
        try:
            if inside and key in tomllib.loads(line):
                return f" (line {number})"
        except tomllib.TOMLDecodeError:
            continue
    return ""


def _line_of_item(text: str, item: Objective | Constraint, key: str, built: Sequence[object | None]) -> str:
    """' (line N)' of an objective's or constraint's key in its entry of the file (`built`: the
    entries of its table), else of its name there."""
    index = next(n for n, entry in enumerate(built) if entry is item)
    table = f"{item.KIND}s"
    return _line_in_entry(text, table, index, key) or _line_in_entry(text, table, index, "name")


def _is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def _list(data: dict[str, Any], key: str, source: str, problems: list[str]) -> list[Any]:
    value = data.get(key, [])
    if not isinstance(value, list):
        problems.append(f"{source}: {key} must be an array of tables ([[{key}]])")
        return []
    return value


def load_study(path: str | Path) -> Study:
    """Read a TOML study file; relative paths inside it are relative to the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise StudyError([f"study file not found: {path}"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError([f"cannot read study file {path}: {e}"]) from None
    except tomllib.TOMLDecodeError as e:
        raise StudyError([f"{path}: not valid TOML: {e}"]) from None
    study = study_from_dict(data, source=str(path), text=text)
    base = path.parent.absolute()  # the study's paths mean the same from any working directory
    if study.fmu is not None and not Path(study.fmu).is_absolute():
        study = dataclasses.replace(study, fmu=str(base / study.fmu))
    def absolute(path: str | None) -> str | None:
        return path if path is None or Path(path).is_absolute() else str(base / path)

    def road(road: Road | None) -> Road | None:
        return road and dataclasses.replace(road, csv_path=absolute(road.csv_path))

    def inputs(inputs: tuple[Input, ...]) -> tuple[Input, ...]:
        return tuple(dataclasses.replace(i, csv_path=absolute(i.csv_path)) for i in inputs)

    return dataclasses.replace(study, road=road(study.road), inputs=inputs(study.inputs), load_cases=tuple(
        dataclasses.replace(case, road=road(case.road), inputs=inputs(case.inputs)) for case in study.load_cases))


def write_study(study: Study, path: str | Path) -> None:
    """The study as a TOML file that load_study reads back equal."""
    import tomli_w
    write_atomic(path, tomli_w.dumps(study.to_dict()))


"""A study: which FMU, how to simulate it, the road, the design variables, the objectives.

Frozen dataclasses, loaded from TOML (`load_study`) and checked on their own
(`consistency_problems`) and against an FMU's variables (`fmu_problems`); every problem is reported at once in a
`StudyError`. Every FMU variable name lives here as data, never in code: another
vehicle FMU needs another study file, not another program. The paper's study
(SPEC sections 1-4) is `paper_study()`, shipped as examples/paper.toml.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim_opt.errors import StudyError
from cosim_opt.files import write_atomic
from cosim_opt.problem.metrics import AGGREGATES, METRICS

ROAD_KINDS = ("double_bump", "iso8608", "csv")
ISO_CLASSES = "ABCDEFGH"


@dataclass(frozen=True)
class Simulation:
    """Time grid: from 0 to stop_time_s in steps of step_s; outputs every output_interval_s."""

    stop_time_s: float = 4.5
    step_s: float = 0.01
    output_interval_s: float = 0.01


@dataclass(frozen=True)
class Road:
    """The road scenario and which FMU inputs receive it.

    kind: "double_bump" (the paper's: amplitude_m), "iso8608" (random road of
    iso_class A-H, length_m, seed) or "csv" (csv_path, a profile by "time" or "distance").
    The rear wheel (if the model has one) sees the front profile delayed by wheelbase / speed; the wheelbase is
    wheelbase_m if given, else the sum of the FMU parameters named in wheelbase_parameters.
    Rate inputs (optional) receive the road's slope over each communication step.
    """

    front_input: str
    rear_input: str | None = None  # None: a single-track model (a quarter car)
    kind: str = "double_bump"
    speed_m_s: float = 30.0
    amplitude_m: float = 0.08
    iso_class: str = "C"
    length_m: float | None = None
    seed: int = 1
    csv_path: str | None = None
    csv_by: str = "time"
    wheelbase_m: float | None = None
    wheelbase_parameters: tuple[str, ...] = ()
    front_rate_input: str | None = None
    rear_rate_input: str | None = None
    front_curvature_input: str | None = None
    rear_curvature_input: str | None = None


@dataclass(frozen=True)
class DesignVariable:
    """One FMU parameter that the optimiser varies within [low, high]."""

    parameter: str
    low: float
    high: float
    unit: str = ""
    label: str = ""


@dataclass(frozen=True)
class Objective:
    """A minimised objective: the aggregate ("max", "mean" or "sum") over load cases (names;
    empty: all) of a metric of an FMU variable's samples."""

    name: str
    output: str
    metric: str = "two_norm"
    unit: str = ""
    load_cases: tuple[str, ...] = ()
    aggregate: str = "max"


@dataclass(frozen=True)
class Constraint:
    """lower <= metric(output) <= upper on each of its load cases (empty: all)."""

    name: str
    output: str
    metric: str = "peak"
    upper: float | None = None
    lower: float | None = None
    load_cases: tuple[str, ...] = ()
    unit: str = ""

    def violation(self, value: float) -> float:
        """Normalised by the limit's scale (|limit|, or 1 for a limit of 0); <= 0 satisfied."""
        out = -math.inf
        if self.upper is not None:
            out = max(out, (value - self.upper) / (abs(self.upper) or 1.0))
        if self.lower is not None:
            out = max(out, (self.lower - value) / (abs(self.lower) or 1.0))
        return out


@dataclass(frozen=True)
class LoadCase:
    """A named scenario: the study's road and simulation with some keys replaced (resolved)."""

    name: str
    road: "Road"
    simulation: "Simulation"


@dataclass(frozen=True)
class Execution:
    """Where designs are simulated (not part of the problem: a run may resume elsewhere).

    workers: local worker processes (None: one per CPU; 0: in the main process, which
    gives up the per-design timeout); dask: a scheduler address, e.g. "tcp://host:8786";
    timeout_s: a design that takes longer is stopped and stored as a timeout.
    """

    workers: int | None = None
    dask: str | None = None
    timeout_s: float = 60.0


@dataclass(frozen=True)
class Optimiser:
    """Which optimiser, and its budget (the command line's --algorithm, --max-evaluations win).

    algorithm: a name of cosim_opt.optimisers.algorithms.ALGORITHMS (nsga2, the paper's, by
    default; checked when a run starts);
    max_evaluations: the most designs a run evaluates (default: until converged).
    """

    algorithm: str = "nsga2"
    max_evaluations: int | None = None


@dataclass(frozen=True)
class Study:
    name: str
    simulation: Simulation
    road: Road
    design_variables: tuple[DesignVariable, ...] = ()
    fixed_parameters: dict[str, float] = field(default_factory=dict)
    objectives: tuple[Objective, ...] = ()
    fmu: str | None = None
    execution: Execution = field(default_factory=Execution)
    load_cases: tuple[LoadCase, ...] = ()
    constraints: tuple[Constraint, ...] = ()
    optimiser: Optimiser = field(default_factory=Optimiser)

    def cases(self) -> tuple[LoadCase, ...]:
        """The load cases; a study without [[load_cases]] is one, named "default"."""
        return self.load_cases or (LoadCase("default", self.road, self.simulation),)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The design box: the design variables' lower and upper bounds, in their order."""
        return (np.array([d.low for d in self.design_variables], dtype=float),
                np.array([d.high for d in self.design_variables], dtype=float))

    def problem(self) -> "Study":
        """The study without what does not change the problem (FMU path, execution, optimiser)."""
        return dataclasses.replace(self, fmu=None, execution=Execution(), optimiser=Optimiser())

    def to_dict(self) -> dict[str, Any]:
        """Plain data (TOML-writable: no None values)."""
        return _drop_none(dataclasses.asdict(self))


def paper_study() -> Study:
    """The published study: 6 design variables, J1..J4 over the double bump."""
    return Study(
        name="paper",
        simulation=Simulation(stop_time_s=4.5, step_s=0.01, output_interval_s=0.01),
        road=Road(kind="double_bump", amplitude_m=0.08, speed_m_s=30.0, wheelbase_parameters=("a", "b"),
                  front_input="z01", rear_input="z02", front_rate_input="dz01", rear_rate_input="dz02",
                  front_curvature_input="ddz01", rear_curvature_input="ddz02"),
        design_variables=(
            DesignVariable("kf1", 5000.0, 15000.0, "N/m", "front suspension stiffness"),
            DesignVariable("kr1", 5000.0, 15000.0, "N/m", "rear suspension stiffness"),
            DesignVariable("bf", 500.0, 2000.0, "N s/m", "front damping"),
            DesignVariable("br", 500.0, 2000.0, "N s/m", "rear damping"),
            DesignVariable("kf2", 50000.0, 150000.0, "N/m", "front tyre stiffness"),
            DesignVariable("kr2", 50000.0, 150000.0, "N/m", "rear tyre stiffness"),
        ),
        objectives=(
            Objective("J1", "acc_front", "two_norm", "m/s2"),
            Objective("J2", "acc_rear", "two_norm", "m/s2"),
            Objective("J3", "defl_front", "two_norm", "m"),
            Objective("J4", "defl_rear", "two_norm", "m"),
        ),
    )


# -- reading TOML --------------------------------------------------------------------
def _drop_none(value):
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_drop_none(v) for v in value]
    return value


def _suggest(name: str, choices) -> str:
    close = difflib.get_close_matches(name, list(choices), n=3)
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def _build(cls, data: Any, where: str, problems: list[str]):
    """cls(**data) with every unknown key, missing key and wrong type reported."""
    if not isinstance(data, dict):
        problems.append(f"{where}: expected a table, got {type(data).__name__}")
        return None
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            problems.append(f"{where}: unknown key '{key}'{_suggest(key, fields)}")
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
        expected = _expected_type(cls, name)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            kwargs[name] = float(value)
        elif expected is tuple and isinstance(value, list):
            kwargs[name] = tuple(value)
        elif expected is not None and (not isinstance(value, expected) or isinstance(value, bool)):
            problems.append(f"{where}.{name}: expected {_TYPE_NAMES[expected]}, got {value!r}")
            wrong = True
    return None if wrong else cls(**kwargs)


_TYPE_NAMES = {float: "a number", str: "a string", int: "an integer", tuple: "an array"}
_TYPES = {"float": float, "str": str, "int": int, "float | None": float, "str | None": str,
          "int | None": int, "tuple[str, ...]": tuple}
_OVERRIDABLE = {"road": "Road", "simulation": "Simulation"}


def _expected_type(cls, name: str):
    annotation = {f.name: f.type for f in dataclasses.fields(cls)}[name]
    return _TYPES.get(str(annotation))


def study_from_dict(data: dict[str, Any], *, source: str = "study") -> Study:
    """Build a Study from plain data (parsed TOML); raises StudyError listing every problem."""
    problems: list[str] = []
    known = {f.name for f in dataclasses.fields(Study)}
    for key in data:
        if key not in known:
            problems.append(f"{source}: unknown key '{key}'{_suggest(key, known)}")
    simulation = _build(Simulation, data.get("simulation", {}), f"{source}: [simulation]", problems)
    if "road" not in data:
        problems.append(f"{source}: missing table [road] (which FMU inputs take the road, and which road)")
    road = _build(Road, data.get("road", {}), f"{source}: [road]", problems)
    dvs = [_build(DesignVariable, d, f"{source}: [[design_variables]] #{i + 1}", problems)
           for i, d in enumerate(_list(data, "design_variables", source, problems))]
    objectives = [_build(Objective, d, f"{source}: [[objectives]] #{i + 1}", problems)
                  for i, d in enumerate(_list(data, "objectives", source, problems))]
    execution = _build(Execution, data.get("execution", {}), f"{source}: [execution]", problems)
    optimiser = _build(Optimiser, data.get("optimiser", {}), f"{source}: [optimiser]", problems)
    constraints = [_build(Constraint, d, f"{source}: [[constraints]] #{i + 1}", problems)
                   for i, d in enumerate(_list(data, "constraints", source, problems))]
    load_cases = []
    for i, case in enumerate(_list(data, "load_cases", source, problems)):
        where = f"{source}: [[load_cases]] #{i + 1}"
        if not isinstance(case, dict) or not isinstance(case.get("name"), str) or not case.get("name"):
            problems.append(f"{where}: needs a name (a non-empty string)")
            continue
        where = f"{source}: load case {case['name']!r}"
        for key in case:
            if key not in ("name", "road", "simulation"):
                problems.append(f"{where}: unknown key '{key}'{_suggest(key, ['name', 'road', 'simulation'])}"
                                " (a load case replaces keys of road and simulation)")
        overrides = {k: case.get(k, {}) for k in ("road", "simulation")}
        if not all(isinstance(v, dict) for v in overrides.values()):
            problems.append(f"{where}: road and simulation must be tables of keys to replace")
            continue
        case_road = _build(Road, {**data.get("road", {}), **overrides["road"]}, f"{where}: road", problems)
        case_sim = _build(Simulation, {**data.get("simulation", {}), **overrides["simulation"]},
                          f"{where}: simulation", problems)
        if case_road is not None and case_sim is not None:
            load_cases.append(LoadCase(case["name"], case_road, case_sim))
    fixed = data.get("fixed_parameters", {})
    if not isinstance(fixed, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              for v in fixed.values()):
        problems.append(f"{source}: [fixed_parameters] must map parameter names to numbers")
        fixed = {}
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        problems.append(f"{source}: name must be a non-empty string")
    fmu = data.get("fmu")
    if fmu is not None and not isinstance(fmu, str):
        problems.append(f"{source}: fmu must be a path string")
    if problems:
        raise StudyError(problems)
    return Study(name=name, fmu=fmu, simulation=simulation, road=road,
                 design_variables=tuple(dvs), fixed_parameters={k: float(v) for k, v in fixed.items()},
                 objectives=tuple(objectives), execution=execution, load_cases=tuple(load_cases),
                 constraints=tuple(constraints), optimiser=optimiser)


def _list(data, key, source, problems) -> list:
    value = data.get(key, [])
    if not isinstance(value, list):
        problems.append(f"{source}: {key} must be an array of tables ([[{key}]])")
        return []
    return value


def load_study(path: str | Path) -> Study:
    """Read a TOML study file; relative paths inside it are relative to the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StudyError([f"study file not found: {path}"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError([f"cannot read study file {path}: {e}"]) from None
    except tomllib.TOMLDecodeError as e:
        raise StudyError([f"{path}: not valid TOML: {e}"]) from None
    study = study_from_dict(data, source=str(path))
    base = path.parent.absolute()  # the study's paths mean the same from any working directory
    if study.fmu is not None and not Path(study.fmu).is_absolute():
        study = dataclasses.replace(study, fmu=str(base / study.fmu))
    def absolute(road: Road) -> Road:
        if road.csv_path is None or Path(road.csv_path).is_absolute():
            return road
        return dataclasses.replace(road, csv_path=str(base / road.csv_path))

    return dataclasses.replace(study, road=absolute(study.road), load_cases=tuple(
        dataclasses.replace(case, road=absolute(case.road)) for case in study.load_cases))


def write_study(study: Study, path: str | Path) -> None:
    import tomli_w
    write_atomic(path, tomli_w.dumps(study.to_dict()))


# -- checks --------------------------------------------------------------------------
def consistency_problems(study: Study) -> list[str]:
    """Problems that need no FMU: numbers, names, kinds."""
    p: list[str] = []
    if not _PLAIN_NAME.fullmatch(study.name) or study.name in (".", ".."):
        p.append(f"name = {study.name!r}: a study's name names its run directory, so it must be a plain "
                 "file name (letters, digits, '.', '_', '-'), e.g. \"paper\"")
    for case in study.cases():
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        p += [where + problem for problem in _simulation_problems(case.simulation, study)]
        p += [where + problem for problem in _road_problems(case.road)]
    p += _load_case_problems(study)
    p += _execution_and_design_problems(study)
    return p


def _simulation_problems(sim: Simulation, study: Study) -> list[str]:
    p: list[str] = []
    for name in ("stop_time_s", "step_s", "output_interval_s"):
        value = getattr(sim, name)
        if not (math.isfinite(value) and value > 0):
            p.append(f"simulation.{name} = {value!r} must be a positive number")
    if not p:
        every = sim.output_interval_s / sim.step_s
        if abs(every - round(every)) > 1e-9 * max(1.0, every) or round(every) < 1:
            p.append(f"simulation.output_interval_s = {sim.output_interval_s} must be a whole "
                     f"multiple of simulation.step_s = {sim.step_s}")
        steps = sim.stop_time_s / sim.step_s
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            p.append(f"simulation.stop_time_s = {sim.stop_time_s} must be a whole multiple of "
                     f"simulation.step_s = {sim.step_s}")
    if not p:
        p += _grid_problems(sim, study)
    return p


def _road_problems(road: Road) -> list[str]:
    p: list[str] = []
    if road.kind not in ROAD_KINDS:
        p.append(f"road.kind = {road.kind!r} is not one of {', '.join(ROAD_KINDS)}{_suggest(road.kind, ROAD_KINDS)}")
    if not (math.isfinite(road.speed_m_s) and road.speed_m_s > 0):
        p.append(f"road.speed_m_s = {road.speed_m_s!r} must be a positive number")
    if road.kind == "iso8608":
        if len(road.iso_class) != 1 or road.iso_class not in ISO_CLASSES:
            p.append(f"road.iso_class = {road.iso_class!r} must be one of the ISO 8608 classes "
                     f"{', '.join(ISO_CLASSES)}")
        if road.length_m is not None and not (math.isfinite(road.length_m) and road.length_m > 0):
            p.append(f"road.length_m = {road.length_m!r} must be a positive number of metres")
    if road.kind == "double_bump" and not (math.isfinite(road.amplitude_m) and road.amplitude_m > 0):
        p.append(f"road.amplitude_m = {road.amplitude_m!r} must be a positive number of metres")
    if road.kind == "csv":
        if road.csv_path is None:
            p.append("road.kind = 'csv' needs road.csv_path")
        if road.csv_by not in ("time", "distance"):
            p.append(f"road.csv_by = {road.csv_by!r} must be 'time' or 'distance'")
    if road.wheelbase_m is not None and not (math.isfinite(road.wheelbase_m) and road.wheelbase_m >= 0):
        p.append(f"road.wheelbase_m = {road.wheelbase_m!r} must be a finite number >= 0")
    for wheel in ("front", "rear"):
        if getattr(road, f"{wheel}_curvature_input") and not getattr(road, f"{wheel}_rate_input"):
            p.append(f"road.{wheel}_curvature_input needs road.{wheel}_rate_input too: the FMU gets the road "
                     "across a step as height, slope and curvature")
    if road.rear_input is not None and road.wheelbase_m is None and not road.wheelbase_parameters:
        p.append("road: give wheelbase_m or wheelbase_parameters (FMU parameters that sum to it)")
    return p


def _load_case_problems(study: Study) -> list[str]:
    """Load case names, and the objectives' and constraints' references to them."""
    p: list[str] = []
    names = [c.name for c in study.load_cases]
    for name in sorted({n for n in names if names.count(n) > 1}):
        p.append(f"load case {name!r} appears more than once")
    known = [c.name for c in study.cases()]
    for kind, items in (("objective", study.objectives), ("constraint", study.constraints)):
        for item in items:
            for name in item.load_cases:
                if name not in known:
                    p.append(f"{kind} {item.name}: no load case {name!r}{_suggest(name, known)} "
                             f"(the study has: {', '.join(known)})")
    for o in study.objectives:
        if o.aggregate not in AGGREGATES:
            p.append(f"objective {o.name}: aggregate {o.aggregate!r} is not one of {', '.join(AGGREGATES)}")
    for c in study.constraints:
        if c.metric not in METRICS:
            p.append(f"constraint {c.name}: metric {c.metric!r} is not one of "
                     f"{', '.join(METRICS)}{_suggest(c.metric, METRICS)}")
        if c.upper is None and c.lower is None:
            p.append(f"constraint {c.name}: give upper and/or lower")
        for bound in (c.upper, c.lower):
            if bound is not None and not math.isfinite(bound):
                p.append(f"constraint {c.name}: limit {bound!r} must be a finite number")
        if c.upper is not None and c.lower is not None and c.lower > c.upper:
            p.append(f"constraint {c.name}: lower = {c.lower} is above upper = {c.upper}")
    names = [o.name for o in study.objectives] + [c.name for c in study.constraints]
    for name in sorted({n for n in names if names.count(n) > 1}):
        p.append(f"the name {name!r} is used by more than one objective or constraint")
    return p


def _execution_and_design_problems(study: Study) -> list[str]:
    p: list[str] = []
    ex = study.execution
    if ex.workers is not None and ex.workers < 0:
        p.append(f"execution.workers = {ex.workers} must be >= 0 (0: evaluate in the main process)")
    if not (math.isfinite(ex.timeout_s) and ex.timeout_s > 0):
        p.append(f"execution.timeout_s = {ex.timeout_s!r} must be a positive number of seconds")
    if not study.design_variables:
        p.append("the study has no [[design_variables]]")
    if not study.objectives:
        p.append("the study has no [[objectives]]")
    for dv in study.design_variables:
        if not (math.isfinite(dv.low) and math.isfinite(dv.high)):
            p.append(f"design variable {dv.parameter}: bounds must be finite numbers")
        elif dv.low >= dv.high:
            p.append(f"design variable {dv.parameter}: low = {dv.low} must be below high = {dv.high}")
    for kind, names in (("design variable", [d.parameter for d in study.design_variables]),
                        ("objective", [o.name for o in study.objectives])):
        for name in sorted({n for n in names if names.count(n) > 1}):
            p.append(f"{kind} {name!r} appears more than once")
    for name, value in study.fixed_parameters.items():
        if not math.isfinite(value):
            p.append(f"fixed parameter {name} = {value!r} must be a finite number")
    for dv in study.design_variables:
        if dv.parameter in study.fixed_parameters:
            p.append(f"{dv.parameter} is both a design variable and a fixed parameter")
    for o in study.objectives:
        if o.metric not in METRICS:
            p.append(f"objective {o.name}: metric {o.metric!r} is not one of "
                     f"{', '.join(METRICS)}{_suggest(o.metric, METRICS)}")
    return p


_PLAIN_NAME = re.compile(r"[A-Za-z0-9._-]{1,100}")
MEMORY_FRACTION = 0.25  # of the machine's memory, at most, for one simulation's arrays


def _grid_problems(sim: Simulation, study: Study) -> list[str]:
    """A time grid whose arrays (road inputs, rates, outputs) would not fit in memory."""
    steps = sim.stop_time_s / sim.step_s
    columns = 3 * (2 if study.road.rear_input else 1) + len(study.objectives) + len(study.constraints) + 1
    needed = (steps + 1) * 8.0 * columns
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        memory = 8 << 30
    if needed > MEMORY_FRACTION * memory:
        return [f"simulation: {steps:.3g} communication steps (stop_time_s / step_s) need about "
                f"{needed / 2**30:.3g} GiB of arrays, more than {MEMORY_FRACTION:.0%} of this machine's "
                f"{memory / 2**30:.3g} GiB: shorten stop_time_s or lengthen step_s"]
    return []


def fmu_problems(study: Study, variables: dict, *, fmu_name: str = "the FMU") -> list[str]:
    """Every name and bound of the study checked against the FMU's variables (fmu.Variable)."""
    p: list[str] = []

    def lookup(name: str, what: str, causalities: tuple[str, ...], role: str):
        v = variables.get(name)
        if v is None:
            candidates = [n for n, var in variables.items() if var.causality in causalities]
            p.append(f"{what}: {fmu_name} has no variable '{name}'{_suggest(name, candidates)}")
            return None
        if v.causality not in causalities:
            p.append(f"{what}: '{name}' is {v.causality!r} in {fmu_name}, not {role}")
            return None
        return v

    for dv in study.design_variables:
        v = lookup(dv.parameter, f"design variable {dv.parameter}", ("parameter",), "a parameter")
        if v is None:
            continue
        if v.variability == "constant":
            p.append(f"design variable {dv.parameter}: it is a constant in {fmu_name}")
        for bound, value in (("low", dv.low), ("high", dv.high)):
            if v.min is not None and value < float(v.min):
                p.append(f"design variable {dv.parameter}: {bound} = {value} is below its declared min {v.min}")
            if v.max is not None and value > float(v.max):
                p.append(f"design variable {dv.parameter}: {bound} = {value} is above its declared max {v.max}")
    for name, value in study.fixed_parameters.items():
        v = lookup(name, f"fixed parameter {name}", ("parameter",), "a parameter")
        if v is None or not math.isfinite(value):
            continue
        if v.min is not None and value < float(v.min):
            p.append(f"fixed parameter {name} = {value!r} is below its declared min {v.min}")
        if v.max is not None and value > float(v.max):
            p.append(f"fixed parameter {name} = {value!r} is above its declared max {v.max}")
    roads = {(c.road.wheelbase_m, c.road.wheelbase_parameters, c.road.front_input, c.road.rear_input,
              c.road.front_rate_input, c.road.rear_rate_input, c.road.front_curvature_input,
              c.road.rear_curvature_input): c.road for c in study.cases()}
    for road in roads.values():  # each distinct mapping once
        if road.wheelbase_m is None:
            for name in road.wheelbase_parameters:
                lookup(name, f"road.wheelbase_parameters {name}", ("parameter",), "a parameter")
        for key in ("front_input", "rear_input", "front_rate_input", "rear_rate_input",
                    "front_curvature_input", "rear_curvature_input"):
            name = getattr(road, key)
            if name is not None:
                lookup(name, f"road.{key}", ("input",), "an input")
    for kind, items in (("objective", study.objectives), ("constraint", study.constraints)):
        for item in items:
            lookup(item.output, f"{kind} {item.name}", ("output", "local"), "an output or a local variable")
    return list(dict.fromkeys(p))

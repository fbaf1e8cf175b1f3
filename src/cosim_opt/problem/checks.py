"""A study checked before anything runs: on its own (`consistency_problems`: numbers, names,
kinds) and against an FMU's variables (`fmu_problems`: every name and bound). Each returns
every problem as one line; the caller raises them together in a StudyError."""
from __future__ import annotations

import itertools
import math
import os
from collections.abc import Collection, Mapping
from pathlib import Path

import numpy as np

from cosim_opt.errors import CosimOptError
from cosim_opt.fmi.model import Grid, Variable, range_problem
from cosim_opt.fmi.models import variables_of
from cosim_opt.fmi.system_runner import MASTERS
from cosim_opt.problem.metrics import AGGREGATES, METRICS
from cosim_opt.problem import signals
from cosim_opt.problem.names import suggest
from cosim_opt.problem.objectives import column_problems, item_problems
from cosim_opt.problem.study import (ISO_CLASSES, ROAD_KINDS, DesignVariable, Road, Simulation, Study,
                                    design_variable_problems, file_name_problems)

SIGNAL_TYPES = ("Real", "Float64", "Float32")  # the FMI variable types an input signal can feed
MEASURED_TYPES = SIGNAL_TYPES  # the FMI variable types an objective or constraint can measure

MEMORY_FRACTION = 0.25  # of the machine's memory, at most, for one simulation's arrays


def consistency_problems(study: Study) -> list[str]:
    """Problems that need no FMU: numbers, names, kinds."""
    p: list[str] = []
    p += file_name_problems(study)
    for case in study.cases():
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        grid = _simulation_problems(case.simulation, study)
        p += [where + problem for problem in grid]
        if not grid:
            sim = case.simulation
            p += [where + problem for problem in signals.grid_problems(case.signals(), sim.stop_time_s, sim.step_s)]
        if case.road is not None:
            p += [where + problem for problem in _road_problems(case.road)]
        own = [inp for inp in case.inputs if inp not in study.inputs or not study.load_cases]
        p += [where + problem for inp in own for problem in signals.problems(inp)]
        p += [where + problem for problem in signals.fed_twice(case.signals())]
    if study.load_cases:
        p += [problem for inp in study.inputs for problem in signals.problems(inp)]
    p += _load_case_problems(study)
    p += _execution_and_design_problems(study)
    p += item_problems([*study.objectives, *study.constraints],
                       cases={c.name: (c.simulation.stop_time_s, c.simulation.output_interval_s) for c in study.cases()},
                       parameters=[*(d.parameter for d in study.design_variables), *study.fixed_parameters])
    p += [problem for _, _, problem in column_problems([d.parameter for d in study.design_variables],
                                                       [*study.objectives, *study.constraints])]
    return p


def _simulation_problems(sim: Simulation, study: Study) -> list[str]:
    p: list[str] = []
    if sim.master not in (None, *MASTERS):
        p.append(f"simulation.master = {sim.master!r} must be one of {', '.join(map(repr, MASTERS))}"
                 f"{suggest(str(sim.master), MASTERS)}")
    elif sim.master != study.simulation.master:
        p.append("simulation.master must be the study's: one system runner steps every load case")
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
        p += grid_problems(sim, study)
    return p


def _road_problems(road: Road) -> list[str]:
    p: list[str] = []
    if road.kind not in ROAD_KINDS:
        p.append(f"road.kind = {road.kind!r} is not one of {', '.join(ROAD_KINDS)}{suggest(road.kind, ROAD_KINDS)}")
    if not (math.isfinite(road.speed_m_s) and road.speed_m_s > 0):
        p.append(f"road.speed_m_s = {road.speed_m_s!r} must be a positive number")
    if road.kind == "iso8608":
        if len(road.iso_class) != 1 or road.iso_class not in ISO_CLASSES:
            p.append(f"road.iso_class = {road.iso_class!r} must be one of the ISO 8608 classes "
                     f"{', '.join(ISO_CLASSES)}")
        if road.length_m is not None and not (math.isfinite(road.length_m) and road.length_m > 0):
            p.append(f"road.length_m = {road.length_m!r} must be a positive number of metres")
        if road.seed < 0:
            p.append(f"road.seed = {road.seed} must be a whole number >= 0 (numpy's random generator takes no "
                     "negative seed)")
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
                    p.append(f"{kind} {item.name}: no load case {name!r}{suggest(name, known)} "
                             f"(the study has: {', '.join(known)})")
    for o in study.objectives:
        if o.aggregate not in AGGREGATES:
            p.append(f"objective {o.name}: aggregate {o.aggregate!r} is not one of {', '.join(AGGREGATES)}")
    for c in study.constraints:
        if c.metric is not None and c.metric not in METRICS:
            p.append(f"constraint {c.name}: metric {c.metric!r} is not one of "
                     f"{', '.join(METRICS)}{suggest(c.metric, METRICS)}")
        if c.upper is None and c.lower is None:
            p.append(f"constraint {c.name}: give upper and/or lower")
        for bound in (c.upper, c.lower):
            if bound is not None and not math.isfinite(bound):
                p.append(f"constraint {c.name}: limit {bound!r} must be a finite number")
        if c.upper is not None and c.lower is not None and c.lower > c.upper:
            p.append(f"constraint {c.name}: lower = {c.lower} is above upper = {c.upper}")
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
    p += [f"design variable {dv.parameter}: {problem}" for dv in study.design_variables
          for problem in design_variable_problems(dv)]
    for name, value in study.fixed_parameters.items():
        if not math.isfinite(value):
            p.append(f"fixed parameter {name} = {value!r} must be a finite number")
    for dv in study.design_variables:
        if dv.parameter in study.fixed_parameters:
            p.append(f"{dv.parameter} is both a design variable and a fixed parameter")
    for o in study.objectives:
        if o.metric is not None and o.metric not in METRICS:
            p.append(f"objective {o.name}: metric {o.metric!r} is not one of "
                     f"{', '.join(METRICS)}{suggest(o.metric, METRICS)}")
    return p




def grid_problems(sim: Simulation, study: Study, *, row_bytes: float = 0.0, kept_by: str = "") -> list[str]:
    """A time grid whose arrays (road inputs, rates, outputs) would not fit in memory; row_bytes:
    what the simulator keeps besides, per output row (`kept_by` says who, for the message)."""
    steps = sim.stop_time_s / sim.step_s
    inputs = max(len(case.signals()) for case in study.cases())
    columns = 4 * inputs + len(study.objectives) + len(study.constraints) + 1
    rows = steps / max(1, round(sim.output_interval_s / sim.step_s)) + 1
    needed = (steps + 1) * 8.0 * columns + rows * row_bytes
    try:
        memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        memory = 8 << 30
    if needed > MEMORY_FRACTION * memory:
        return [f"simulation: {steps:.3g} communication steps (stop_time_s / step_s) need about "
                f"{needed / 2**30:.3g} GiB of arrays{kept_by}, more than {MEMORY_FRACTION:.0%} of this machine's "
                f"{memory / 2**30:.3g} GiB: shorten stop_time_s or lengthen step_s"]
    return []


def fmu_problems(study: Study, variables: Mapping[str, Variable], *, fmu_name: str = "the FMU") -> list[str]:
    """Every name, type and bound of the study checked against the FMU's variables (fmu.Variable);
    the steps against an FMU's fixed step are the runner's (step_problems)."""
    p: list[str] = []

    def lookup(name: str, what: str, causalities: tuple[str, ...], role: str) -> Variable | None:
        v = variables.get(name)
        if v is None:
            candidates = [n for n, var in variables.items() if var.causality in causalities]
            p.append(f"{what}: {fmu_name} has no variable '{name}'{suggest(name, candidates)}")
            return None
        if v.causality not in causalities:
            p.append(f"{what}: '{name}' is {v.causality!r} in {fmu_name}, not {role}")
            return None
        return v

    for dv in study.design_variables:
        v = lookup(dv.parameter, f"design variable {dv.parameter}", SETTABLE, SETTABLE_ROLE)
        if v is None:
            continue
        if v.variability == "constant":
            p.append(f"design variable {dv.parameter}: it is a constant in {fmu_name}")
        elif v.causality != "parameter" and v.initial != "exact":
            p.append(f"design variable {dv.parameter}: '{dv.parameter}' is {v.causality!r} in {fmu_name}, not "
                     f"{SETTABLE_ROLE} (its initial is {v.initial!r})")
        p += [f"design variable {dv.parameter}: {problem}" for problem in _type_problems(dv, v, fmu_name)]
        for bound, value in (("low", dv.low), ("high", dv.high)):
            beyond = range_problem(v.type, value, fmu_name) if math.isfinite(value) else None
            if beyond:
                p.append(f"design variable {dv.parameter}: {bound} = {value}: {beyond}")
            if v.min is not None and value < float(v.min):
                p.append(f"design variable {dv.parameter}: {bound} = {value} is below its declared min {v.min}")
            if v.max is not None and value > float(v.max):
                p.append(f"design variable {dv.parameter}: {bound} = {value} is above its declared max {v.max}")
    for name, value in study.fixed_parameters.items():  # what a design variable may be, fixed (export writes it)
        v = lookup(name, f"fixed parameter {name}", SETTABLE, SETTABLE_ROLE)
        if v is None or not math.isfinite(value):  # a non-finite one: consistency_problems
            continue
        if v.variability == "constant" or (v.causality != "parameter" and v.initial != "exact"):
            p.append(f"fixed parameter {name}: '{name}' is {v.causality!r} in {fmu_name}" +
                     (" and a constant" if v.variability == "constant" else f" (its initial is {v.initial!r})") +
                     f", not {SETTABLE_ROLE}")
            continue
        p += value_problems(f"fixed parameter {name} = {value!r}", value, v, fmu_name)
    def signal_input(name: str, what: str) -> None:
        v = lookup(name, what, ("input",), "an input")
        if v is not None and v.type not in SIGNAL_TYPES:
            p.append(f"{what}: '{name}' is of type {v.type} in {fmu_name}; a signal feeds only "
                     f"{', '.join(SIGNAL_TYPES)} inputs")

    for road in dict.fromkeys(c.road for c in study.cases() if c.road is not None):  # each distinct one once
        if road.wheelbase_m is None:
            for name in road.wheelbase_parameters:
                lookup(name, f"road.wheelbase_parameters {name}", ("parameter",), "a parameter")
        for key in ("front_input", "rear_input", "front_rate_input", "rear_rate_input",
                    "front_curvature_input", "rear_curvature_input"):
            name = getattr(road, key)
            if name is not None:
                signal_input(name, f"road.{key}")
    p += _analytic_series_problems(study, variables)
    for inp in dict.fromkeys(inp for c in study.cases() for inp in c.inputs):
        for key, fed in (("", inp.input), (" rate_input", inp.rate_input), (" curvature_input", inp.curvature_input)):
            if fed is not None:
                signal_input(fed, f"[[inputs]] {inp.input!r}{key}")
        for name in inp.position_parameters or ():
            lookup(name, f"[[inputs]] {inp.input!r} position_parameters {name}", ("parameter",), "a parameter")
    for kind, items in (("objective", study.objectives), ("constraint", study.constraints)):
        for item in items:
            if item.output is not None:
                v = lookup(item.output, f"{kind} {item.name}", ("output", "local"), "an output or a local variable")
                if v is not None and v.type not in MEASURED_TYPES:
                    p.append(f"{kind} {item.name}: '{item.output}' is of type {v.type} in {fmu_name}; a metric "
                             f"measures only {', '.join(MEASURED_TYPES)} outputs or locals")
    return list(dict.fromkeys(p))


def value_problems(what: str, value: float, v: Variable, fmu_name: str) -> list[str]:
    """What is wrong with setting an FMU variable to a value (a fixed parameter's, `simulate
    --set`'s), each a line starting with `what`: an integer, boolean or enumeration takes whole
    numbers (a boolean 0 or 1, an enumeration its items), every type only values within its
    range (an Int8's -128..127) and the variable's declared min and max."""
    if not math.isfinite(value):
        return [f"{what} must be a finite number"]
    p: list[str] = []
    if DESIGN_TYPE_OF.get(v.type, "real") != "real" and (value != round(value) or
                                                         (v.type == "Boolean" and value not in (0, 1))):
        p.append(f"{what}: it is {v.type} in {fmu_name}, which takes "
                 + ("0 (false) or 1 (true)" if v.type == "Boolean" else "whole numbers"))
    elif v.type == "Enumeration" and v.items and int(value) not in v.items:
        p.append(f"{what}: it is no item of its enumeration in {fmu_name} (its items: "
                 f"{', '.join(map(str, sorted(v.items)))})")
    elif beyond := range_problem(v.type, value, fmu_name):
        p.append(f"{what}: {beyond}")
    if v.min is not None and value < float(v.min):
        p.append(f"{what} is below its declared min {v.min}")
    if v.max is not None and value > float(v.max):
        p.append(f"{what} is above its declared max {v.max}")
    return p


def override_problems(values: Mapping[str, float], assigned: Collection[str], variables: Mapping[str, Variable],
                      fmu_name: str) -> list[str]:
    """What `simulate` may not set (`values`: --parameters' and --set's, `assigned` those of
    --set), checked as fixed parameters are: a name the FMU does not have, a variable that is
    no parameter or start value (settable), a value that does not fit it (value_problems)."""
    p: list[str] = []
    for name, value in values.items():
        what, v = f"{'--set' if name in assigned else '--parameters'} {name}", variables.get(name)
        if v is None:
            candidates = [n for n, var in variables.items() if settable(var)]
            p.append(f"--set/--parameters {name}: {fmu_name} has no parameter '{name}'{suggest(name, candidates)}")
        elif not settable(v):
            why = ("" if v.causality not in SETTABLE else " and a constant" if v.variability == "constant"
                   else f" (its initial is {v.initial!r})")
            p.append(f"{what}: '{name}' is {v.causality!r} in {fmu_name}{why}, not {SETTABLE_ROLE}")
        else:
            p += value_problems(f"{what} = {value!r}", value, v, fmu_name)
    return p


def settable(v: Variable) -> bool:
    """Whether a study may set the variable, as a design variable or a fixed parameter: a
    parameter, or a state's start value (initial="exact"); never a constant."""
    return v.causality in SETTABLE and v.variability != "constant" and (
        v.causality == "parameter" or v.initial == "exact")


ANALYTIC = ("constant", "step", "sine", "chirp")  # signals that are functions of time alone


def _analytic_series_problems(study: Study, variables: Mapping[str, Variable]) -> list[str]:
    """The constant, step, sine and chirp signals, computed over each load case's grid as the run
    feeds them, that overflow or exceed a Float32 input (signals.series_problems); the road and
    csv signals are checked when a design first computes them (their wheels' positions may be
    parameters)."""
    p: list[str] = []
    for case in study.cases():
        fed = [inp for inp in case.inputs if inp.signal in ANALYTIC and not signals.problems(inp)]
        if not fed or _simulation_problems(case.simulation, study):
            continue
        sim = case.simulation
        t = Grid(sim.stop_time_s, sim.step_s).times
        with np.errstate(over="ignore", invalid="ignore"):  # what overflows is the finding
            values, rates = signals.fmu_inputs(fed, [0.0] * len(fed), sim.stop_time_s, sim.step_s, t)
        narrow = [n for n in values if n in variables and variables[n].type == "Float32"]
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        p += [where + problem for problem in signals.series_problems(fed, values, rates, t, narrow)]
    return p


def signal_warnings(study: Study) -> list[str]:
    """What the signals of each load case lose on its time grid (signals.grid_warnings), each
    once, as a line 'warning: ...' that the command line prints before it runs."""
    w: list[str] = []
    for case in study.cases():
        sim = case.simulation
        if all(math.isfinite(x) and x > 0 for x in (sim.stop_time_s, sim.step_s)):
            where = "" if not study.load_cases else f"load case {case.name!r}: "
            w += [f"warning: {where}{line}"
                  for line in signals.grid_warnings(case.signals(), sim.stop_time_s, sim.step_s)]
    return list(dict.fromkeys(w))


# what a design variable may be in an FMU: a parameter, or a state's start value (initial="exact")
SETTABLE = ("parameter", "local", "output")
SETTABLE_ROLE = 'a parameter or a start value (initial="exact")'
# a design variable's type (study.DESIGN_TYPES) by the FMU type it sets (FMI 2 and FMI 3)
DESIGN_TYPE_OF = {"Real": "real", "Float64": "real", "Float32": "real", "Boolean": "boolean",
                  "Enumeration": "enumeration", "Integer": "integer",
                  **{t: "integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")}}


def _type_problems(dv: DesignVariable, v: Variable, fmu_name: str) -> list[str]:
    """A design variable whose type does not fit the FMU variable it sets (an integer may vary a
    Real in whole numbers); an enumeration's whole values between low and high that are no item."""
    fmu_type = DESIGN_TYPE_OF.get(v.type)
    if fmu_type is None:
        return [f"it is a {v.type} in {fmu_name}: a design variable sets a Real, Integer, Boolean or Enumeration"]
    if fmu_type != dv.type and not (dv.type == "integer" and fmu_type == "real"):
        if fmu_type == "real":
            return [f"type = {dv.type!r} needs a{'n' if dv.type[0] in 'aeiou' else ''} {dv.type.capitalize()} "
                    f"variable and it is {v.type} in {fmu_name}: leave type out (real), or type = \"integer\" "
                    "for whole numbers"]
        return [f"it is {v.type} in {fmu_name}: give type = \"{fmu_type}\" in its [[design_variables]] entry"]
    if dv.type == "enumeration" and v.items and not design_variable_problems(dv):  # whole, finite bounds
        # the first few only: scanning stops after at most len(items) + 5 values, whatever the span
        missing = list(itertools.islice((n for n in range(int(dv.low), int(dv.high) + 1) if n not in v.items), 5))
        if missing:
            return [f"{', '.join(map(str, missing))} between low and high {'is' if len(missing) == 1 else 'are'} "
                    f"no item of its enumeration in {fmu_name} (its items: {', '.join(map(str, sorted(v.items)))})"]
    return []


def unfed_inputs_note(study: Study, fmu: str) -> list[str]:
    """[a note naming the FMU's inputs that no signal feeds in some load case], or [] (also for an
    FMU that cannot be read: the evaluator reports that with the study's other problems)."""
    try:
        variables, connected = variables_of(fmu)
    except CosimOptError:
        return []
    fed = [{name for inp in case.signals() for name in inp.fed()} for case in study.cases()]
    unfed = [name for name, v in variables.items()
             if v.causality == "input" and name not in connected and any(name not in f for f in fed)]
    if not unfed:
        return []
    return [f"note: no signal feeds {', '.join(unfed)} of {Path(fmu).name}"
            + (" in some load case" if study.load_cases else "") + ": they keep their start values"]

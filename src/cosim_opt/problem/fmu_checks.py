"""A study checked against what it runs on, when the evaluator opens it: the FMU's (or the
system's) variables (`fmu_problems`: every name, causality, type and bound), its fixed step,
its connections, and the csv files its signals read (`file_problems`); `model_problems` gives
them all with the study's own (problem.checks). Each returns every problem as one line; the
caller raises them together in a StudyError. `series_problems` checks the signals' values as
a design computes them."""
from __future__ import annotations

import itertools
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import numpy as np

from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.fmi.model import FLOAT32_MAX, Grid, Variable, range_problem
from cosim_opt.fmi.models import ModelRunner, variables_of
from cosim_opt.problem import signals
from cosim_opt.problem.checks import consistency_problems, design_variable_problems, simulation_problems
from cosim_opt.problem.signal_checks import input_problems
from cosim_opt.problem.names import suggest
from cosim_opt.problem.robust_checks import robust_fmu_problems
from cosim_opt.problem.signals import Input
from cosim_opt.problem.study import DesignVariable, Study

SIGNAL_TYPES = ("Real", "Float64", "Float32")  # the FMI variable types an input signal can feed
MEASURED_TYPES = SIGNAL_TYPES  # the FMI variable types an objective or constraint can measure
# what a design variable may be in an FMU: a parameter, or a state's start value (initial="exact")
SETTABLE = ("parameter", "local", "output")
SETTABLE_ROLE = 'a parameter or a start value (initial="exact")'
# a design variable's type (study.DESIGN_TYPES) by the FMU type it sets (FMI 2 and FMI 3)
DESIGN_TYPE_OF = {"Real": "real", "Float64": "real", "Float32": "real", "Boolean": "boolean",
                  "Enumeration": "enumeration", "Integer": "integer",
                  **{t: "integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")}}


def model_problems(study: Study, runner: ModelRunner, fmu_name: str) -> list[str]:
    """Every problem of the study before it runs on an opened FMU or system, each once: its own
    (consistency_problems), against the variables, the fixed step and the system's connections,
    and of the csv files its signals read."""
    problems = consistency_problems(study) + fmu_problems(study, runner.variables, fmu_name=fmu_name)
    problems += robust_fmu_problems(study, runner.variables, fmu_name)
    for case in study.cases():
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        problems += [where + p for p in runner.step_problems(case.simulation.step_s)]
    connected = runner.sources
    problems += [f"input {name} is connected in {fmu_name} (from {connected[name]}): no signal "
                 "of the study may feed it; remove it from the study's inputs or from the system's connections"
                 for name in sorted({n for case in study.cases() for inp in case.signals() for n in inp.fed()})
                 if name in connected]
    for case in study.cases():
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        problems += [where + p for inp in case.signals()
                     for p in file_problems(inp, case.simulation.stop_time_s)]
    return list(dict.fromkeys(problems))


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
    feeds them, that overflow or exceed a Float32 input (series_problems); the road and
    csv signals are checked when a design first computes them (their wheels' positions may be
    parameters)."""
    p: list[str] = []
    for case in study.cases():
        fed = [inp for inp in case.inputs if inp.signal in ANALYTIC and not input_problems(inp)]
        if not fed or simulation_problems(case.simulation, study):
            continue
        sim = case.simulation
        t = Grid(sim.stop_time_s, sim.step_s).times
        with np.errstate(over="ignore", invalid="ignore"):  # what overflows is the finding
            values, rates = signals.fmu_inputs(fed, [0.0] * len(fed), sim.stop_time_s, sim.step_s, t)
        narrow = [n for n in values if n in variables and variables[n].type == "Float32"]
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        p += [where + problem for problem in series_problems(fed, values, rates, t, narrow)]
    return p


def series_problems(inputs: Sequence[Input], values: dict[str, np.ndarray],
                    rates: dict[str, tuple[np.ndarray, ...]], t: np.ndarray, narrow: Collection[str]) -> list[str]:
    """The signals (fmu_inputs' values and rates at the times t) that the FMU cannot be fed: a
    value or derivative that is no finite number, a value beyond Float32 for an input in `narrow`
    (its Float32 inputs); a line per FMU input, naming the signal and the first such time."""
    p: list[str] = []
    for inp in inputs:
        where = f"input {inp.input!r} ({inp.signal})"
        for name in (n for n in inp.fed() if n in values):
            value = values[name]
            derivatives = np.array(rates.get(name, ()), dtype=float).reshape(-1, len(value))  # sent with it
            bad = np.flatnonzero(~(np.isfinite(value) & np.isfinite(derivatives).all(axis=0)))
            wide = np.flatnonzero(np.abs(value) > FLOAT32_MAX) if name in narrow else np.array([], dtype=int)
            if bad.size:
                k = bad[0]
                at_k = np.append(value[k], derivatives[:, k])
                what = "its value" if not np.isfinite(value[k]) else "its derivative (sent with its value)"
                p.append(f"{where}: {what} for '{name}' is {at_k[~np.isfinite(at_k)][0]} at t = {t[k]:g} s, no finite "
                         "number: check its settings")
            elif wide.size:
                p.append(f"{where}: its value for '{name}' reaches {value[wide[0]]:g} at t = {t[wide[0]]:g} s, "
                         f"beyond the ±{FLOAT32_MAX:.6g} of that Float32 input")
    return p


def file_problems(inp: Input, stop_time_s: float) -> list[str]:
    """What is wrong with a csv signal's or csv road's file for this simulation, before any runs
    (named by the file: two wheels on one file get the same lines)."""
    if inp.csv_path is None or input_problems(inp):
        return []
    try:
        header, data = signals.csv_table(inp)
    except StudyError as e:
        return e.problems
    by_distance = inp.signal == "road" and inp.csv_by == "distance"
    end = stop_time_s * ((inp.speed_m_s or 1.0) if by_distance else 1.0)
    if inp.signal == "csv" and signals.csv_column(inp, header) is None:
        return [f"input {inp.input!r} ({inp.signal}): column = {inp.column!r} is not a column of "
                f"{inp.csv_path} (it has {', '.join(header[1:])}){suggest(inp.column or '', header[1:])}"]
    if data[0, 0] > 0 or data[-1, 0] < end * (1 - 1e-12):
        unit = "m" if by_distance else "s"
        return [f"{inp.csv_path}: the profile covers {data[0, 0]:g}..{data[-1, 0]:g} {unit}, the simulation "
                f"needs 0..{end:g} {unit} (stop_time_s = {stop_time_s:g}"
                + (f" at {inp.speed_m_s:g} m/s)" if by_distance else ")")]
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

"""A study checked on its own, before anything runs (`consistency_problems`): its time grids,
load cases, execution, design variables, and the names that become file names or columns; its
signals' and road's own checks are problem.signal_checks, its objectives' and constraints'
problem.objective_checks, those against an FMU problem.fmu_checks. The study file's reader calls the checks of one entry (a
design variable, a signal, a name) with the entry's line. Each returns every problem as one
line; the caller raises them together in a StudyError."""
from __future__ import annotations

import math
import os

from cosim_opt.fmi.system_runner import MASTERS
from cosim_opt.problem.metrics import AGGREGATES, METRICS
from cosim_opt.problem.names import FILE_NAME_RULE, as_file_name, is_file_name, suggest
from cosim_opt.problem.objective_checks import column_problems, item_problems
from cosim_opt.problem.robust_checks import robust_problems
from cosim_opt.problem.signal_checks import fed_twice, input_problems, iso8608_grid_problems, road_problems
from cosim_opt.problem.study import DESIGN_TYPES, DesignVariable, Simulation, Study

MEMORY_FRACTION = 0.25  # of the machine's memory, at most, for one simulation's arrays


def consistency_problems(study: Study) -> list[str]:
    """Problems that need no FMU: numbers, names, kinds."""
    p: list[str] = []
    p += file_name_problems(study)
    for case in study.cases():
        where = "" if not study.load_cases else f"load case {case.name!r}: "
        grid = simulation_problems(case.simulation, study)
        p += [where + problem for problem in grid]
        if not grid:
            sim = case.simulation
            p += [where + problem for problem in iso8608_grid_problems(case.signals(), sim.stop_time_s, sim.step_s)]
        if case.road is not None:
            p += [where + problem for problem in road_problems(case.road)]
        own = [inp for inp in case.inputs if inp not in study.inputs or not study.load_cases]
        p += [where + problem for inp in own for problem in input_problems(inp)]
        p += [where + problem for problem, _, _ in fed_twice(case.road, case.inputs)]
    if study.load_cases:
        p += [problem for inp in study.inputs for problem in input_problems(inp)]
    p += _load_case_problems(study)
    p += _execution_and_design_problems(study)
    p += item_problems([*study.objectives, *study.constraints],
                       cases={c.name: (c.simulation.stop_time_s, c.simulation.output_interval_s) for c in study.cases()},
                       parameters=[*(d.parameter for d in study.design_variables), *study.fixed_parameters])
    p += [problem for _, _, problem in column_problems([d.parameter for d in study.design_variables],
                                                       [*study.objectives, *study.constraints])]
    p += robust_problems(study)
    return p


def simulation_problems(sim: Simulation, study: Study) -> list[str]:
    """A load case's simulation: its master, its times, and whether its arrays fit in memory."""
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


def float64_problem(value: int) -> str | None:
    """Why an integer as written (a TOML integer, --set's digits) would not reach the FMU as it
    is: a study passes every value through float64, which holds every integer up to 2**53 only
    (None: it holds this one)."""
    try:
        nearest = float(value)
    except OverflowError:
        return f"an integer of {len(str(abs(value)))} digits is beyond the largest float64 (about 1.8e308)"
    if nearest == value:  # Python compares an int and a float exactly
        return None
    other = math.nextafter(nearest, math.inf if nearest < value else -math.inf)
    below, above = sorted((int(nearest), int(other)))
    return (f"{value} is not representable as a float64, which values pass through in a study: the nearest "
            f"it holds are {below} and {above}")


def design_variable_problems(dv: DesignVariable) -> list[str]:
    """What is wrong with a design variable's type and bounds on their own, one line each."""
    if dv.type not in DESIGN_TYPES:
        return [f"type = {dv.type!r} is not one of {', '.join(DESIGN_TYPES)}{suggest(dv.type, DESIGN_TYPES)}"]
    if not (math.isfinite(dv.low) and math.isfinite(dv.high)):
        return ["bounds must be finite numbers"]
    if dv.low >= dv.high:
        return [f"low = {dv.low} must be below high = {dv.high}"]
    if dv.type == "boolean" and (dv.low, dv.high) != (0, 1):
        return [f"a boolean takes 0 (false) and 1 (true): low = 0, high = 1, not low = {dv.low:g}, high = {dv.high:g}"]
    fractional = [f"{key} = {value:g}" for key, value in (("low", dv.low), ("high", dv.high)) if value != round(value)]
    if dv.discrete and fractional:
        return [f"an {dv.type} takes whole numbers: {' and '.join(fractional)} is not one "
                f"(e.g. low = {math.ceil(dv.low)}, high = {math.floor(dv.high)})"]
    return []


def run_name_problem(name: str, what: str = "name") -> str | None:
    """The problem of a study's name, which names its run directory, or None."""
    return _file_name_problem(name, what, "a study's name names its run directory")


def case_name_problem(name: str, what: str = "name") -> str | None:
    """The problem of a load case's name, which names its figures and time-series files, or None."""
    return _file_name_problem(name, what, "a load case's name names its figures and time-series files")


def file_name_problems(study: Study) -> list[str]:
    """The study's names that become file or directory names and cannot be ones."""
    found = [run_name_problem(study.name)]
    found += [case_name_problem(case.name, f"load case {case.name!r}: name") for case in study.load_cases]
    return [p for p in found if p is not None]


def _file_name_problem(name: str, what: str, becomes: str) -> str | None:
    """The problem of a name that becomes a file or directory name, or None if it can.

    Refused rather than mapped to a safe name: two names would map to one file ('a/b', 'a_b'),
    and the name the user wrote is the name the run's files and report must carry."""
    if is_file_name(name):
        return None
    return (f"{what} = {name!r}: {becomes}, so it must be a plain file name "
            f"({FILE_NAME_RULE}), e.g. {as_file_name(name)!r}")

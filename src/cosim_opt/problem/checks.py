"""A study checked on its own, before anything runs (`consistency_problems`): its time grids,
road, signals, load cases, execution, design variables, and the names that become file names
or columns; its objectives' and constraints' own checks are problem.objective_checks, those
against an FMU problem.fmu_checks. The study file's reader calls the checks of one entry (a
design variable, a signal, a name) with the entry's line. Each returns every problem as one
line; the caller raises them together in a StudyError."""
from __future__ import annotations

import math
import os
from collections.abc import Sequence

from cosim_opt.fmi.system_runner import MASTERS
from cosim_opt.problem import roads
from cosim_opt.problem.metrics import AGGREGATES, METRICS
from cosim_opt.problem.names import FILE_NAME_RULE, as_file_name, is_file_name, suggest
from cosim_opt.problem.objective_checks import column_problems, item_problems
from cosim_opt.problem.signals import (CSV_BY, ISO_CLASSES, PROFILES, ROAD_KINDS, SETTINGS, TRACKS, Input, Road,
                                       allowed, realisation)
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
            p += [where + problem for problem in _iso8608_grid_problems(case.signals(), sim.stop_time_s, sim.step_s)]
        if case.road is not None:
            p += [where + problem for problem in _road_problems(case.road)]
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


def input_problems(inp: Input) -> list[str]:
    """What is wrong with one input's signal and settings, each a line naming the input and what
    is allowed; [] if nothing."""
    where = f"input {inp.input!r}"
    if inp.signal not in SETTINGS:
        return [f"{where}: signal = {inp.signal!r} is not one of {', '.join(SETTINGS)}{suggest(inp.signal, SETTINGS)}"]
    required, _ = SETTINGS[inp.signal]
    where = f"input {inp.input!r} ({inp.signal})"
    p = [not_a_setting(inp.input, inp.signal, key) for key in inp.settings() if key not in allowed(inp.signal)]
    p += [f"{where}: missing setting '{key}' (a {inp.signal} needs {', '.join(required)})"
          for key in required if getattr(inp, key) is None]
    return p or [f"{where}: {problem}" for problem in _setting_problems(inp)]


def not_a_setting(name: str, signal: str, key: str) -> str:
    return (f"input {name!r} ({signal}): '{key}' is not a setting of {signal}, which takes "
            f"{', '.join(allowed(signal))}{suggest(key, allowed(signal))}")


def _setting_problems(inp: Input) -> list[str]:
    p = [f"{key} = {value!r} must be a finite number" for key, value in inp.settings().items()
         if isinstance(value, float) and not math.isfinite(value)]
    for key in ("frequency_hz", "f0_hz", "f1_hz"):
        value = getattr(inp, key)
        if value is not None and value < 0:
            p.append(f"{key} = {value!r}: a frequency cannot be negative (give phase_rad = pi for the opposite sign)")
    for key in ("duration_s", "speed_m_s", "length_m"):
        value = getattr(inp, key)
        if value is not None and not value > 0:
            p.append(f"{key} = {value!r} must be a positive number")
    if inp.position_m is not None and not inp.position_m >= 0:
        p.append(f"position_m = {inp.position_m!r} must be >= 0 (the distance behind the leading wheel)")
    if inp.position_m is not None and inp.position_parameters:
        p.append("give position_m or position_parameters, not both")
    if inp.signal == "road":
        profile = inp.profile or "double_bump"
        if profile not in PROFILES:
            p.append(f"profile = {profile!r} is not one of {', '.join(PROFILES)}")
        elif profile == "double_bump":
            if inp.amplitude is None or not inp.amplitude > 0:
                p.append("the double bump needs amplitude, a positive number of metres")
            p += [f"{key} is a setting of a csv profile, not of the double bump"
                  for key in ("csv_path", "csv_by") if getattr(inp, key) is not None]
        else:
            if inp.csv_path is None:
                p.append("profile = 'csv' needs csv_path")
            if inp.amplitude is not None:
                p.append("amplitude is a setting of the double bump, not of a csv profile")
        if inp.csv_by is not None and inp.csv_by not in CSV_BY:
            p.append(f"csv_by = {inp.csv_by!r} must be 'time' or 'distance'")
    if inp.iso_class is not None and (len(inp.iso_class) != 1 or inp.iso_class not in ISO_CLASSES):
        p.append(f"iso_class = {inp.iso_class!r} must be one of the ISO 8608 classes {', '.join(ISO_CLASSES)}")
    if inp.seed is not None and inp.seed < 0:
        p.append(f"seed = {inp.seed} must be a whole number >= 0 (numpy's random generator takes no negative seed)")
    if inp.track is not None and inp.track not in TRACKS:
        p.append(f"track = {inp.track!r} must be one of {', '.join(TRACKS)}")
    if inp.curvature_input is not None and inp.rate_input is None:
        p.append("curvature_input needs rate_input too: the FMU gets the signal across a step as value, "
                 "slope and curvature")
    return p


ROAD_FEEDS = ("front_input", "front_rate_input", "front_curvature_input",
              "rear_input", "rear_rate_input", "rear_curvature_input")


def fed_twice(road: Road | None, inputs: Sequence[Input]) -> list[tuple[str, str, str]]:
    """The FMU inputs that more than one feeder would feed (a [road] key, an [[inputs]] entry's
    input, rate_input or curvature_input): (the problem naming each feeder, then the key and
    value of the last one given, by which the study file finds its line)."""
    feeds: dict[str, list[tuple[str, str]]] = {}  # FMU input -> (who feeds it, its key)
    for key in ROAD_FEEDS if road is not None else ():
        if (name := getattr(road, key)) is not None:
            feeds.setdefault(name, []).append((f"[road] {key}", key))
    for inp in inputs:
        for key in ("input", "rate_input", "curvature_input"):
            if (name := getattr(inp, key)) is not None:
                who = f"[[inputs]] {inp.input!r}" if key == "input" else f"the {key} of [[inputs]] {inp.input!r}"
                feeds.setdefault(name, []).append((who, key))
    return [(f"input {name!r} is fed {'twice' if len(by) == 2 else f'{len(by)} times'}: by "
             + " and by ".join(who for who, _ in by) + "; an FMU input takes one signal: feed it once", by[-1][1], name)
            for name, by in sorted(feeds.items()) if len(by) > 1]


def _iso8608_grid_problems(inputs: Sequence[Input], stop_time_s: float, step_s: float) -> list[str]:
    """The ISO 8608 roads of a load case (its signals) that have no harmonic to draw on this time
    grid (their heights would be NaN): the band's wavelengths, those the road's length holds and
    those the communication step resolves at its speed, do not overlap."""
    p: list[str] = []
    for inp in inputs:
        if inp.signal != "iso8608" or input_problems(inp):
            continue
        assert inp.speed_m_s is not None
        v, where = inp.speed_m_s, f"input {inp.input!r} (iso8608)"
        finest = 1.0 / (2.0 * v * step_s)  # cycles/m: the Nyquist frequency of the step at this speed
        if finest <= roads.ISO8608_BAND[0]:
            p.append(f"{where}: at speed_m_s = {v:g} the communication step (step_s = {step_s:g}) resolves no "
                     f"wavelength shorter than {1 / finest:.3g} m, longer than the ISO 8608 band's longest "
                     f"({1 / roads.ISO8608_BAND[0]:.3g} m): lower speed_m_s or step_s")
            continue
        track = [o for o in inputs if o.signal == "iso8608" and realisation(o) == realisation(inp)]
        if inp.length_m is None and any(o.position_parameters for o in track):
            continue  # its length depends on parameters: the run checks the heights (series_problems)
        length = inp.length_m or v * stop_time_s + max(o.position_m or 0.0 for o in track)
        shortest = 1.0 / min(roads.ISO8608_BAND[1], finest)
        if length <= shortest:
            given = "length_m" if inp.length_m else f"speed_m_s × stop_time_s = {v:g} × {stop_time_s:g}"
            p.append(f"{where}: the road is only {length:.3g} m long ({given}), not longer than the shortest "
                     f"wavelength it can be drawn with ({shortest:.3g} m, the ISO 8608 band and step_s): "
                     "no harmonic fits on it; raise speed_m_s or give a longer length_m")
    return p


def _grid_warnings(inputs: Sequence[Input], stop_time_s: float, step_s: float) -> list[str]:
    """What a load case's signals lose on its time grid, each a line naming the input: a sine or
    chirp at or above the Nyquist frequency of the communication step (aliased: at a multiple
    of 1 / step_s a constant), a step at or after the stop time, an ISO 8608 road shorter than the
    distance travelled."""
    nyquist = 1.0 / (2.0 * step_s)
    w: list[str] = []
    for inp in inputs:
        if input_problems(inp):
            continue
        where = f"input {inp.input!r} ({inp.signal})"
        highest = None
        if inp.signal == "sine":
            highest = inp.frequency_hz
        elif inp.signal == "chirp":
            assert inp.f0_hz is not None and inp.f1_hz is not None
            duration = inp.duration_s or stop_time_s
            highest = max(inp.f0_hz, inp.f0_hz + (inp.f1_hz - inp.f0_hz) * min(1.0, stop_time_s / duration))
        if highest is not None and highest >= nyquist:
            w.append(f"{where}: it reaches {highest:g} Hz, at or above the Nyquist frequency of the communication "
                     f"step, 1 / (2 step_s) = {nyquist:g} Hz: the FMU sees it aliased to a lower frequency (at a "
                     f"multiple of {2 * nyquist:g} Hz, as a constant); shorten step_s below {1 / (2 * highest):g} s")
        # at the stop time too: the last step starts before it, and nothing steps from the stop time on
        if inp.signal == "step" and inp.time_s is not None and inp.time_s >= stop_time_s:
            when = "at" if inp.time_s == stop_time_s else "after"
            w.append(f"{where}: time_s = {inp.time_s:g} is {when} stop_time_s = {stop_time_s:g}: the FMU only "
                     f"ever sees before = {inp.before:g}")
        if inp.signal == "iso8608" and inp.length_m is not None and inp.speed_m_s is not None \
                and inp.length_m < inp.speed_m_s * stop_time_s:
            travelled = inp.speed_m_s * stop_time_s
            w.append(f"{where}: length_m = {inp.length_m:g} is shorter than the distance travelled, speed_m_s × "
                     f"stop_time_s = {travelled:g} m: the wheels run past the end of the road it describes; "
                     f"leave length_m out or give at least {travelled:g}")
    return w


def signal_warnings(study: Study) -> list[str]:
    """What the signals of each load case lose on its time grid (_grid_warnings), each
    once, as a line 'warning: ...' that the command line prints before it runs."""
    w: list[str] = []
    for case in study.cases():
        sim = case.simulation
        if all(math.isfinite(x) and x > 0 for x in (sim.stop_time_s, sim.step_s)):
            where = "" if not study.load_cases else f"load case {case.name!r}: "
            w += [f"warning: {where}{line}"
                  for line in _grid_warnings(case.signals(), sim.stop_time_s, sim.step_s)]
    return list(dict.fromkeys(w))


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

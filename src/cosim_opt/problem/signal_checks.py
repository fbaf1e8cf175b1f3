"""A study's input signals and road checked on their own, before anything runs: each signal's
settings (`input_problems`), the road's (`road_problems`), an input fed twice (`fed_twice`), an
ISO 8608 road the grid cannot draw (`iso8608_grid_problems`); and the warnings of what the FMU
would not see as the study means it (`signal_warnings`: above Nyquist, after the stop, past the
road's end). problem.checks calls them for the whole study, the study file's reader for one
entry with its line."""
from __future__ import annotations

import math
from collections.abc import Sequence

from cosim_opt.problem import roads
from cosim_opt.problem.names import suggest
from cosim_opt.problem.signals import (CSV_BY, ISO_CLASSES, PROFILES, ROAD_KINDS, SETTINGS, TRACKS, Input, Road,
                                       allowed, realisation)
from cosim_opt.problem.study import Study


def road_problems(road: Road) -> list[str]:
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


def iso8608_grid_problems(inputs: Sequence[Input], stop_time_s: float, step_s: float) -> list[str]:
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

"""Input signals: what a study's [[inputs]] feed an FMU's inputs.

Each `Input` names one FMU input and its signal (`SETTINGS` lists each signal's settings);
`fmu_inputs` turns a load case's inputs into what the FMU runner takes: the value at every
communication point, and across each step a ramp slope (to the next value), an initial slope
and a curvature, sent as FMI input derivatives where the FMU can interpolate inputs.
Analytic signals (constant, step, sine, chirp) give their exact derivatives; sampled ones
(csv, road, iso8608) a quadratic through the start, middle and end of each step, as the
paper's road always had. The ramp is the secant to the next value for every signal.

Signals that travel along a road (road, iso8608) are seen by a wheel `position_m` behind the
leading one (or the sum of the FMU parameters named in position_parameters, e.g. a wheelbase
a + b), at `speed_m_s`: z(t - position / speed). The iso8608 wheels on one track (same class,
seed, track, speed and length) see one realisation: its length is length_m, else the distance
the rearmost of them travels plus its position; the left track's phases are drawn from
numpy's default_rng(seed), the right track's from default_rng([seed, 1]).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, fields

import numpy as np

from cosim_opt.errors import StudyError
from cosim_opt.fmi.model import FLOAT32_MAX
from cosim_opt.problem import roads
from cosim_opt.problem.names import suggest

ISO_CLASSES = "ABCDEFGH"
ROAD_KINDS = ("double_bump", "iso8608", "csv")
PROFILES = ("double_bump", "csv")
TRACKS = ("left", "right")
CSV_BY = ("time", "distance")
COMMON = ("rate_input", "curvature_input")  # any signal: FMU inputs that take its slope and curvature
# signal -> (required settings, optional settings)
SETTINGS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "constant": (("value",), ()),
    "step": (("before", "after", "time_s"), ()),
    "sine": (("amplitude", "frequency_hz"), ("offset", "phase_rad")),
    "chirp": (("amplitude", "f0_hz", "f1_hz"), ("duration_s", "offset", "phase_rad")),
    "csv": (("csv_path",), ("column",)),
    "road": (("speed_m_s",), ("profile", "amplitude", "csv_path", "csv_by", "position_m", "position_parameters")),
    "iso8608": (("iso_class", "speed_m_s"), ("seed", "track", "length_m", "position_m", "position_parameters")),
}


@dataclass(frozen=True)
class Input:
    """One FMU input and the signal that feeds it; a setting not given is None (see SETTINGS)."""

    input: str
    signal: str
    value: float | None = None
    before: float | None = None
    after: float | None = None
    time_s: float | None = None
    amplitude: float | None = None
    frequency_hz: float | None = None
    offset: float | None = None
    phase_rad: float | None = None
    f0_hz: float | None = None
    f1_hz: float | None = None
    duration_s: float | None = None
    csv_path: str | None = None
    column: str | None = None
    profile: str | None = None
    csv_by: str | None = None
    iso_class: str | None = None
    seed: int | None = None
    track: str | None = None
    length_m: float | None = None
    speed_m_s: float | None = None
    position_m: float | None = None
    position_parameters: tuple[str, ...] | None = None
    rate_input: str | None = None
    curvature_input: str | None = None

    def settings(self) -> dict[str, object]:
        """The settings given (not None), besides input and signal."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name not in ("input", "signal") and getattr(self, f.name) is not None}

    def fed(self) -> list[str]:
        """The FMU inputs this signal feeds: its input, and its rate and curvature inputs."""
        return [n for n in (self.input, self.rate_input, self.curvature_input) if n is not None]


@dataclass(frozen=True)
class Road:
    """The road scenario and which FMU inputs receive it: sugar for the road (or iso8608) signals
    of one or two wheels (`road_signals`), kept as the paper's studies wrote it.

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


def road_signals(road: Road | None) -> tuple[Input, ...]:
    """What a [road] means: the signal each wheel sees, the rear one wheelbase behind the front."""
    if road is None:
        return ()
    if road.kind == "iso8608":
        wheel = Input(road.front_input, "iso8608", iso_class=road.iso_class, seed=road.seed,
                      length_m=road.length_m, speed_m_s=road.speed_m_s)
    elif road.kind == "csv":
        wheel = Input(road.front_input, "road", profile="csv", csv_path=road.csv_path, csv_by=road.csv_by,
                      speed_m_s=road.speed_m_s)
    else:
        wheel = Input(road.front_input, "road", profile="double_bump", amplitude=road.amplitude_m,
                      speed_m_s=road.speed_m_s)
    front = dataclasses.replace(wheel, rate_input=road.front_rate_input, curvature_input=road.front_curvature_input)
    if road.rear_input is None:
        return (front,)
    rear = dataclasses.replace(wheel, input=road.rear_input, rate_input=road.rear_rate_input,
                               curvature_input=road.rear_curvature_input, position_m=road.wheelbase_m,
                               position_parameters=None if road.wheelbase_m is not None else road.wheelbase_parameters)
    return front, rear


def problems(inp: Input) -> list[str]:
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
    return p or [f"{where}: {problem}" for problem in _value_problems(inp)]


def allowed(signal: str) -> tuple[str, ...]:
    """The settings a (known) signal takes."""
    required, optional = SETTINGS[signal]
    return (*required, *optional, *COMMON)


def not_a_setting(name: str, signal: str, key: str) -> str:
    return (f"input {name!r} ({signal}): '{key}' is not a setting of {signal}, which takes "
            f"{', '.join(allowed(signal))}{suggest(key, allowed(signal))}")


def _value_problems(inp: Input) -> list[str]:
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


def fed_twice(inputs: Sequence[Input]) -> list[str]:
    """The FMU inputs that more than one signal (or one twice) would feed."""
    names = [name for inp in inputs for name in inp.fed()]
    return [f"input {name!r} is fed more than once (by [road] and [[inputs]] together, or named twice)"
            for name in sorted({n for n in names if names.count(n) > 1})]


def grid_problems(inputs: Sequence[Input], stop_time_s: float, step_s: float) -> list[str]:
    """The ISO 8608 roads of a load case (its signals) that have no harmonic to draw on this time
    grid (their heights would be NaN): the band's wavelengths, those the road's length holds and
    those the communication step resolves at its speed, do not overlap."""
    p: list[str] = []
    for inp in inputs:
        if inp.signal != "iso8608" or problems(inp):
            continue
        assert inp.speed_m_s is not None
        v, where = inp.speed_m_s, f"input {inp.input!r} (iso8608)"
        finest = 1.0 / (2.0 * v * step_s)  # cycles/m: the Nyquist frequency of the step at this speed
        if finest <= roads.ISO8608_BAND[0]:
            p.append(f"{where}: at speed_m_s = {v:g} the communication step (step_s = {step_s:g}) resolves no "
                     f"wavelength shorter than {1 / finest:.3g} m, longer than the ISO 8608 band's longest "
                     f"({1 / roads.ISO8608_BAND[0]:.3g} m): lower speed_m_s or step_s")
            continue
        track = [o for o in inputs if o.signal == "iso8608" and _track(o) == _track(inp)]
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


def grid_warnings(inputs: Sequence[Input], stop_time_s: float, step_s: float) -> list[str]:
    """What a load case's signals lose on its time grid, each a line naming the input: a sine or
    chirp at or above the Nyquist frequency of the communication step (aliased: at a multiple
    of 1 / step_s a constant), a step after the stop time, an ISO 8608 road shorter than the
    distance travelled."""
    nyquist = 1.0 / (2.0 * step_s)
    w: list[str] = []
    for inp in inputs:
        if problems(inp):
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
        if inp.signal == "step" and inp.time_s is not None and inp.time_s > stop_time_s:
            w.append(f"{where}: time_s = {inp.time_s:g} is after stop_time_s = {stop_time_s:g}: the FMU only "
                     f"ever sees before = {inp.before:g}")
        if inp.signal == "iso8608" and inp.length_m is not None and inp.speed_m_s is not None \
                and inp.length_m < inp.speed_m_s * stop_time_s:
            travelled = inp.speed_m_s * stop_time_s
            w.append(f"{where}: length_m = {inp.length_m:g} is shorter than the distance travelled, speed_m_s × "
                     f"stop_time_s = {travelled:g} m: the wheels run past the end of the road it describes; "
                     f"leave length_m out or give at least {travelled:g}")
    return w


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
    if inp.csv_path is None or problems(inp):
        return []
    try:
        header, data = _table(inp)
    except StudyError as e:
        return e.problems
    by_distance = inp.signal == "road" and inp.csv_by == "distance"
    end = stop_time_s * ((inp.speed_m_s or 1.0) if by_distance else 1.0)
    if inp.signal == "csv" and _column(inp, header) is None:
        return [f"input {inp.input!r} ({inp.signal}): column = {inp.column!r} is not a column of "
                f"{inp.csv_path} (it has {', '.join(header[1:])}){suggest(inp.column or '', header[1:])}"]
    if data[0, 0] > 0 or data[-1, 0] < end * (1 - 1e-12):
        unit = "m" if by_distance else "s"
        return [f"{inp.csv_path}: the profile covers {data[0, 0]:g}..{data[-1, 0]:g} {unit}, the simulation "
                f"needs 0..{end:g} {unit} (stop_time_s = {stop_time_s:g}"
                + (f" at {inp.speed_m_s:g} m/s)" if by_distance else ")")]
    return []


def _table(inp: Input) -> tuple[list[str], np.ndarray]:
    assert inp.csv_path is not None
    return roads.read_csv_table(inp.csv_path, 2 if inp.signal == "road" else None, what="csv_path")


def _column(inp: Input, header: list[str]) -> int | None:
    if inp.column is None:
        return 1
    return header.index(inp.column) if inp.column in header[1:] else None


def position(inp: Input, parameter: Callable[[str], float]) -> float:
    """How far behind the leading wheel this wheel runs: position_m, else the sum of its position
    parameters' values (`parameter(name)`), else 0."""
    if inp.position_m is not None:
        return inp.position_m
    return float(sum(parameter(n) for n in inp.position_parameters or ()))


def _track(inp: Input) -> tuple[object, ...]:
    return inp.iso_class, inp.seed, inp.track, inp.speed_m_s, inp.length_m


def fmu_inputs(inputs: Sequence[Input], positions: Sequence[float], stop_time_s: float, step_s: float,
               t: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, ...]]]:
    """(values, derivatives) of the signals at the communication points t, as FmuRunner.simulate
    takes them (`positions`: of each input, see position()).

    A signal with rate and curvature inputs sends them its initial slope and curvature across
    each step; with a rate input alone, the ramp slope; with neither, the FMU input gets
    (ramp slope, initial slope, curvature) as input derivatives."""
    rearmost: dict[tuple[object, ...], float] = {}
    for inp, at in zip(inputs, positions, strict=True):
        if inp.signal == "iso8608":
            rearmost[_track(inp)] = max(at, rearmost.get(_track(inp), 0.0))
    values: dict[str, np.ndarray] = {}
    rates: dict[str, tuple[np.ndarray, ...]] = {}
    for inp, at in zip(inputs, positions, strict=True):
        if inp.signal in ("road", "iso8608", "csv"):
            profile = _sampled(inp, at, stop_time_s, step_s, rearmost.get(_track(inp), 0.0))
            value, slope, curvature = roads.quadratic_steps(profile, t, step_s)
        else:
            value, slope, curvature = analytic(inp, t, stop_time_s)
        ramp = roads.secant_rates(value, step_s)
        values[inp.input] = value
        if inp.rate_input and inp.curvature_input:
            values[inp.rate_input], values[inp.curvature_input] = slope, curvature
        elif inp.rate_input:
            values[inp.rate_input] = ramp
        else:
            rates[inp.input] = (ramp, slope, curvature)
    return values, rates


def _sampled(inp: Input, at: float, stop_time_s: float, step_s: float, rearmost: float
             ) -> Callable[[np.ndarray], np.ndarray]:
    """The signal as a function of time, for the wheel `at` metres behind the leading one."""
    if inp.signal == "csv":
        header, data = _table(inp)
        column = _column(inp, header)
        assert column is not None  # file_problems, at validation
        return lambda tt: np.interp(np.asarray(tt), data[:, 0], data[:, column])
    assert inp.speed_m_s is not None  # problems(): a road signal has a speed
    v = inp.speed_m_s
    delay = at / v
    if inp.signal == "iso8608":
        assert inp.iso_class is not None
        seed = inp.seed if inp.seed is not None else 1
        length = inp.length_m or v * stop_time_s + rearmost
        zx = roads.iso8608_profile(inp.iso_class, length, seed if inp.track != "right" else [seed, 1],
                                   max_frequency=1.0 / (2.0 * v * step_s))
        return lambda tt: zx(v * (np.asarray(tt) - delay))
    if (inp.profile or "double_bump") == "double_bump":
        assert inp.amplitude is not None
        amplitude = inp.amplitude
        return lambda tt: roads.double_bump(np.asarray(tt) - delay, amplitude)
    assert inp.csv_path is not None
    position_or_time, height = roads.read_csv_profile(inp.csv_path)  # its coverage: file_problems()
    scale = v if inp.csv_by == "distance" else 1.0
    # before the profile starts (a rear wheel at t < delay) the first height holds
    return lambda tt: np.interp(scale * (np.asarray(tt) - delay), position_or_time, height)


def analytic(inp: Input, t: np.ndarray, stop_time_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(value, first, second derivative) of a constant, step, sine or chirp signal at times t."""
    t = np.asarray(t, dtype=float)
    zero = np.zeros_like(t)
    if inp.signal == "constant":
        assert inp.value is not None
        return np.full_like(t, inp.value), zero, zero.copy()
    if inp.signal == "step":
        assert inp.before is not None and inp.after is not None and inp.time_s is not None
        return np.where(t >= inp.time_s, inp.after, inp.before), zero, zero.copy()
    assert inp.amplitude is not None
    amplitude, offset, phase0 = inp.amplitude, inp.offset or 0.0, inp.phase_rad or 0.0
    if inp.signal == "sine":
        assert inp.frequency_hz is not None
        w = 2.0 * np.pi * inp.frequency_hz
        phase, rate, acceleration = phase0 + w * t, np.full_like(t, w), zero
    elif inp.signal == "chirp":
        # the frequency sweeps linearly from f0 to f1 over the duration, then stays at f1
        assert inp.f0_hz is not None and inp.f1_hz is not None
        duration = inp.duration_s or stop_time_s
        sweep = (inp.f1_hz - inp.f0_hz) / duration
        s = np.minimum(t, duration)
        phase = phase0 + 2.0 * np.pi * (inp.f0_hz * s + 0.5 * sweep * s**2 + inp.f1_hz * (t - s))
        rate = 2.0 * np.pi * (inp.f0_hz + sweep * s)
        acceleration = np.where(t < duration, 2.0 * np.pi * sweep, 0.0)
    else:
        raise StudyError([f"input {inp.input!r}: signal {inp.signal!r} is not an analytic signal"])
    value = offset + amplitude * np.sin(phase)
    slope = amplitude * rate * np.cos(phase)
    curvature = amplitude * (acceleration * np.cos(phase) - rate**2 * np.sin(phase))
    return value, slope, curvature

"""Input signals: what a study's [[inputs]] feed an FMU's inputs.

Each `Input` names one FMU input and its signal (`SETTINGS` lists each signal's settings,
problem.checks checks them); `fmu_inputs` turns a load case's inputs into what the FMU runner
takes: the value at every communication point, and across each step a ramp slope (to the next
value), an initial slope and a curvature, sent as FMI input derivatives where the FMU can
interpolate inputs.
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from cosim_opt.errors import StudyError
from cosim_opt.problem import roads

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


def allowed(signal: str) -> tuple[str, ...]:
    """The settings a (known) signal takes."""
    required, optional = SETTINGS[signal]
    return (*required, *optional, *COMMON)


def csv_table(inp: Input) -> tuple[list[str], np.ndarray]:
    """(header, rows) of a csv signal's or csv road's file."""
    assert inp.csv_path is not None
    return roads.read_csv_table(inp.csv_path, 2 if inp.signal == "road" else None, what="csv_path")


def csv_column(inp: Input, header: list[str]) -> int | None:
    """The index of a csv signal's column in its file's header, None if it has none such."""
    if inp.column is None:
        return 1
    return header.index(inp.column) if inp.column in header[1:] else None


def position(inp: Input, parameter: Callable[[str], float]) -> float:
    """How far behind the leading wheel this wheel runs: position_m, else the sum of its position
    parameters' values (`parameter(name)`), else 0."""
    if inp.position_m is not None:
        return inp.position_m
    return float(sum(parameter(n) for n in inp.position_parameters or ()))


def realisation(inp: Input) -> tuple[object, ...]:
    """What makes iso8608 wheels see one road: its class, seed, track, speed and length."""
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
            rearmost[realisation(inp)] = max(at, rearmost.get(realisation(inp), 0.0))
    values: dict[str, np.ndarray] = {}
    rates: dict[str, tuple[np.ndarray, ...]] = {}
    for inp, at in zip(inputs, positions, strict=True):
        if inp.signal in ("road", "iso8608", "csv"):
            profile = _sampled(inp, at, stop_time_s, step_s, rearmost.get(realisation(inp), 0.0))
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
        header, data = csv_table(inp)
        column = csv_column(inp, header)
        assert column is not None  # fmu_checks.file_problems, at validation
        return lambda tt: np.interp(np.asarray(tt), data[:, 0], data[:, column])
    assert inp.speed_m_s is not None  # checks.input_problems: a road signal has a speed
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
    position_or_time, height = roads.read_csv_profile(inp.csv_path)  # its coverage: fmu_checks.file_problems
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

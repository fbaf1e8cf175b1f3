"""Road profiles as pure functions (heights in m, rates in m/s).

`front_profile(road, ...)` turns a study's Road into z(t) under the front wheel; the
rear wheel sees z(t - wheelbase / speed).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from cosim_opt.errors import StudyError
from cosim_opt.problem.study import Road

# ISO 8608 displacement PSD Gd(n0) at n0 = 0.1 cycle/m, geometric mean of each class (m^3)
ISO8608_GD0 = {c: 16e-6 * 4**i for i, c in enumerate("ABCDEFGH")}
ISO8608_N0 = 0.1
ISO8608_BAND = (0.011, 2.83)  # cycle/m, the standard's range


def double_bump(t: np.ndarray, amplitude_m: float,
                windows_s: tuple[tuple[float, float], ...] = ((0.5, 0.75), (3.0, 3.25))) -> np.ndarray:
    """The paper's raised-cosine bumps: (A/2)(1 - cos(8 pi t)) inside each window, else 0."""
    t = np.asarray(t, dtype=float)
    inside = np.zeros(t.shape, dtype=bool)
    for start, end in windows_s:
        inside |= (t >= start) & (t <= end)
    return np.where(inside, 0.5 * amplitude_m * (1.0 - np.cos(8.0 * np.pi * t)), 0.0)


def iso8608_profile(iso_class: str, length_m: float, seed: int, max_frequency: float,
                    n_components: int = 2000) -> Callable[[np.ndarray], np.ndarray]:
    """A random road of an ISO 8608 class as z(x): harmonic superposition of the
    standard's PSD Gd(n) = Gd(n0) (n / n0)^-2 with seeded random phases."""
    low = max(ISO8608_BAND[0], 1.0 / length_m)
    high = min(ISO8608_BAND[1], max_frequency)
    n = np.linspace(low, high, n_components)
    dn = n[1] - n[0]
    amplitude = np.sqrt(2.0 * ISO8608_GD0[iso_class] * (n / ISO8608_N0) ** -2.0 * dn)
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, n_components)

    def z(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float).ravel()
        out = np.empty(len(x))
        for s in range(0, len(x), 4096):  # in chunks: the full outer product of a long road is GiBs
            out[s:s + 4096] = np.cos(2.0 * np.pi * np.multiply.outer(x[s:s + 4096], n) + phase) @ amplitude
        return out

    return z


def read_csv_profile(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Two columns (time_s or distance_m, height_m), an optional header line; raises
    StudyError naming every problem of the file."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise StudyError([f"road.csv_path: {path} does not exist"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError([f"road.csv_path: cannot read {path}: {e}"]) from None
    rows: list[list[float]] = []
    problems: list[str] = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and not problems and number == 1:
                continue  # a header
            problems.append(f"{path}:{number}: not two numbers: {line[:60]!r}")
            continue
        if len(values) != 2:
            problems.append(f"{path}:{number}: expected 2 columns (position, height), got {len(values)}")
            continue
        rows.append(values)
    if len(problems) > 5:
        problems[5:] = [f"{path}: ... and {len(problems) - 5} more such lines"]
    data = np.array(rows).reshape(-1, 2)
    if len(data) < 2:
        problems.append(f"{path}: a road profile needs at least 2 rows of (position, height), it has {len(data)}")
    elif not np.all(np.isfinite(data)):
        problems.append(f"{path}: the profile holds NaN or infinite values "
                        f"(line {_line_of(lines, int(np.flatnonzero(~np.all(np.isfinite(data), axis=1))[0]))})")
    elif np.any(np.diff(data[:, 0]) <= 0):
        first = int(np.flatnonzero(np.diff(data[:, 0]) <= 0)[0]) + 1
        problems.append(f"{path}: the first column must increase strictly "
                        f"(it does not at line {_line_of(lines, first)})")
    if problems:
        raise StudyError(problems)
    return data[:, 0], data[:, 1]


def _line_of(lines: list[str], row: int) -> int:
    """The line number of data row `row` (0-based), skipping a header and blank lines."""
    seen = -1
    for number, line in enumerate(lines, start=1):
        cells = line.split(",")
        try:
            [float(c) for c in cells]
        except ValueError:
            continue
        seen += 1
        if seen == row:
            return number
    return len(lines)


def problems(road: Road, stop_time_s: float) -> list[str]:
    """What is wrong with the road's data (a CSV file) for this simulation, before any runs."""
    if road.kind != "csv" or road.csv_path is None:
        return []
    try:
        position, _ = read_csv_profile(road.csv_path)
    except StudyError as e:
        return e.problems
    scale = 1.0 if road.csv_by == "time" else road.speed_m_s
    end = stop_time_s * scale
    if position[0] > 0 or position[-1] < end * (1 - 1e-12):
        unit = "s" if road.csv_by == "time" else "m"
        return [f"{road.csv_path}: the profile covers {position[0]:g}..{position[-1]:g} {unit}, "
                f"the simulation needs 0..{end:g} {unit} (stop_time_s = {stop_time_s:g}"
                + (f" at {road.speed_m_s:g} m/s)" if road.csv_by == "distance" else ")")]
    return []


def front_profile(road: Road, stop_time_s: float, step_s: float,
                  wheelbase_m: float) -> Callable[[np.ndarray], np.ndarray]:
    """z(t) under the front wheel for the study's road."""
    v = road.speed_m_s
    if road.kind == "double_bump":
        return lambda t: double_bump(t, road.amplitude_m)
    if road.kind == "iso8608":
        length = road.length_m or v * stop_time_s + wheelbase_m
        zx = iso8608_profile(road.iso_class, length, road.seed, max_frequency=1.0 / (2.0 * v * step_s))
        return lambda t: zx(v * np.asarray(t))
    if road.kind == "csv":
        assert road.csv_path is not None  # checks.consistency_problems: a csv road has a path
        position, height = read_csv_profile(road.csv_path)  # its coverage: problems(), at validation
        scale = 1.0 if road.csv_by == "time" else v
        # before the profile starts (the rear wheel at t < delay) the first height holds
        return lambda t: np.interp(scale * np.asarray(t), position, height)
    raise StudyError([f"road.kind = {road.kind!r} is unknown"])


def quadratic_steps(profile: Callable[[np.ndarray], np.ndarray], t: np.ndarray, step_s: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The road as a quadratic across each communication step, through its heights at the
    step's start, middle and end: (heights z_k, initial slopes, curvatures), so that
    z(t_k + s) ~ z_k + s slope_k + s^2/2 curvature_k for 0 <= s <= step_s (the last point holds).
    Third-order accurate per step where the road is smooth, exact where it is a quadratic."""
    z0 = profile(t)
    zm = profile(t + 0.5 * step_s)
    z1 = np.append(z0[1:], z0[-1])
    slope = (-3.0 * z0 + 4.0 * zm - z1) / step_s
    curvature = 4.0 * (z0 - 2.0 * zm + z1) / step_s**2
    slope[-1] = curvature[-1] = 0.0
    return z0, slope, curvature


def secant_rates(heights: np.ndarray, step_s: float) -> np.ndarray:
    """Slope of the road over each communication step (the last point holds)."""
    rates = np.zeros_like(heights, dtype=float)
    rates[:-1] = np.diff(heights) / step_s
    return rates

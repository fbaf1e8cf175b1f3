"""Road profiles and sampled signals as pure functions (heights in m, rates in m/s): the
paper's double bump, ISO 8608 random roads, CSV tables, and a sampled signal as values
and derivatives across each communication step. `problem.signals` puts them together."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from cosim_opt.errors import StudyError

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


def iso8608_profile(iso_class: str, length_m: float, seed: int | list[int], max_frequency: float,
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


def read_csv_table(path: str | Path, columns: int | None = 2, what: str = "csv_path"
                   ) -> tuple[list[str], np.ndarray]:
    """A table of numbers (`columns` of them, None: any number >= 2), the first column strictly
    increasing, an optional header line: (column names, or "1", "2", ... without a header;
    rows). Raises StudyError naming every problem of the file (`what`: the study's setting)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise StudyError([f"{what}: {path} does not exist"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError([f"{what}: cannot read {path}: {e}"]) from None
    header: list[str] = []
    rows: list[list[float]] = []
    problems: list[str] = []
    expected = "2 columns (position, height)" if columns == 2 else f"{columns} columns"
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if not rows and not problems and number == 1:
                header = cells
                continue
            problems.append(f"{path}:{number}: not {'two ' if columns == 2 else ''}numbers: {line[:60]!r}")
            continue
        if columns is not None and len(values) != columns:
            problems.append(f"{path}:{number}: expected {expected}, got {len(values)}")
            continue
        if columns is None and rows and len(values) != len(rows[0]):
            problems.append(f"{path}:{number}: expected {len(rows[0])} columns as the first row, got {len(values)}")
            continue
        rows.append(values)
    if len(problems) > 5:
        problems[5:] = [f"{path}: ... and {len(problems) - 5} more such lines"]
    width = columns or (len(rows[0]) if rows else 2)
    data = np.array(rows).reshape(-1, width)
    if len(data) < 2:
        problems.append(f"{path}: a {'road profile' if columns == 2 else 'signal'} needs at least 2 rows "
                        f"of ({'position, height' if columns == 2 else 'time, values'}), it has {len(data)}")
    elif width < 2:
        problems.append(f"{path}: expected a first column of times and at least one column of values")
    elif not np.all(np.isfinite(data)):
        problems.append(f"{path}: the {'profile' if columns == 2 else 'table'} holds NaN or infinite values "
                        f"(line {_line_of(lines, int(np.flatnonzero(~np.all(np.isfinite(data), axis=1))[0]))})")
    elif np.any(np.diff(data[:, 0]) <= 0):
        first = int(np.flatnonzero(np.diff(data[:, 0]) <= 0)[0]) + 1
        problems.append(f"{path}: the first column must increase strictly "
                        f"(it does not at line {_line_of(lines, first)})")
    if problems:
        raise StudyError(problems)
    if len(header) != width:
        header = [str(i + 1) for i in range(width)]
    return header, data


def read_csv_profile(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Two columns (time_s or distance_m, height_m), an optional header line."""
    _, data = read_csv_table(path)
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

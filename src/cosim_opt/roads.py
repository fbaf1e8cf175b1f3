"""Road profiles as pure functions of time (heights in m, rates in m/s)."""
from __future__ import annotations

import numpy as np


def double_bump(t: np.ndarray, amplitude_m: float,
                windows_s: tuple[tuple[float, float], ...] = ((0.5, 0.75), (3.0, 3.25))) -> np.ndarray:
    """The paper's raised-cosine bumps: (A/2)(1 - cos(8 pi t)) inside each window, else 0."""
    t = np.asarray(t, dtype=float)
    inside = np.zeros(t.shape, dtype=bool)
    for start, end in windows_s:
        inside |= (t >= start) & (t <= end)
    return np.where(inside, 0.5 * amplitude_m * (1.0 - np.cos(8.0 * np.pi * t)), 0.0)


def secant_rates(heights: np.ndarray, step_s: float) -> np.ndarray:
    """Slope of the road over each communication step (the last step holds)."""
    rates = np.zeros_like(heights, dtype=float)
    rates[:-1] = np.diff(heights) / step_s
    return rates

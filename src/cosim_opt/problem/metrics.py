"""Metrics of sampled signals, by name: each maps (samples, sample interval in s) to a float.

Besides the paper's sample 2-norm: rms, peak, the signed extremes, mean, final value,
peak-to-peak, integrals by the trapezoid rule on the output grid, and ride comfort after
ISO 2631-1:1997 (vertical weighting Wk, SPEC section 7), applied in the frequency domain
so that the weighting is exact at every frequency up to the Nyquist frequency. Any of them
may be taken over a time window (`window_slice`).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def two_norm(x: np.ndarray, dt: float = 0.0) -> float:
    """The paper's sample 2-norm sqrt(sum x_i^2): no dt factor, so it depends on the sampling."""
    return float(np.sqrt(np.sum(np.square(x))))


def rms(x: np.ndarray, dt: float = 0.0) -> float:
    """Root mean square over the samples."""
    return float(np.sqrt(np.mean(np.square(x))))


def peak(x: np.ndarray, dt: float = 0.0) -> float:
    """Largest absolute sample."""
    return float(np.max(np.abs(x)))


def maximum(x: np.ndarray, dt: float = 0.0) -> float:
    """Largest sample, signed."""
    return float(np.max(x))


def minimum(x: np.ndarray, dt: float = 0.0) -> float:
    """Smallest sample, signed (e.g. a tyre load that must stay >= 0)."""
    return float(np.min(x))


def mean(x: np.ndarray, dt: float = 0.0) -> float:
    """Mean of the samples (on the uniform output grid, the trapezoid time average but for the
    half weight of the two end samples)."""
    return float(np.mean(x))


def final(x: np.ndarray, dt: float = 0.0) -> float:
    """The last sample: the value at the end of the simulation (or of the window)."""
    return float(x[-1])


def peak_to_peak(x: np.ndarray, dt: float = 0.0) -> float:
    """Largest minus smallest sample."""
    return float(np.max(x) - np.min(x))


def integral_abs(x: np.ndarray, dt: float) -> float:
    """Integral of |x| dt by the trapezoid rule on the samples."""
    return _trapezoid(np.abs(x), dt)


def integral_square(x: np.ndarray, dt: float) -> float:
    """Integral of x^2 dt by the trapezoid rule on the samples (a signal's energy)."""
    return _trapezoid(np.square(x), dt)


def _trapezoid(y: np.ndarray, dt: float) -> float:
    if not dt > 0:
        raise ValueError("an integral needs the sample interval")
    return float(dt * (np.sum(y) - 0.5 * (y[0] + y[-1])))


def wk(f: np.ndarray) -> np.ndarray:
    """ISO 2631-1 Wk (vertical) as a complex frequency response at f in Hz: band limits
    0.4-100 Hz, acceleration-velocity transition at 12.5 Hz, upward step 2.37-3.35 Hz."""
    s = 2j * np.pi * np.asarray(f, dtype=float)
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * fi for fi in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q4, q5, q6 = 0.63, 0.91, 0.91
    with np.errstate(divide="ignore", invalid="ignore"):
        high_pass = 1.0 / (1.0 + np.sqrt(2.0) * w1 / s + (w1 / s) ** 2)
    high_pass = np.where(s == 0, 0.0, high_pass)  # no DC passes
    low_pass = 1.0 / (1.0 + np.sqrt(2.0) * s / w2 + (s / w2) ** 2)
    transition = (1.0 + s / w3) / (1.0 + s / (q4 * w4) + (s / w4) ** 2)
    step = (1.0 + s / (q5 * w5) + (s / w5) ** 2) / (1.0 + s / (q6 * w6) + (s / w6) ** 2) * (w5 / w6) ** 2
    return np.asarray(high_pass * low_pass * transition * step)


def wk_weighted(x: np.ndarray, dt: float) -> np.ndarray:
    """x filtered by Wk, exactly at every FFT bin; zero-padded to at least twice its length
    so that the response to the signal's end does not wrap round onto its start."""
    if not dt > 0:
        raise ValueError("the ISO 2631 metrics need the sample interval")
    x = np.asarray(x, dtype=float)
    n = len(x)
    padded = 1 << int(np.ceil(np.log2(max(2 * n, 2))))
    spectrum = np.fft.rfft(x, padded) * wk(np.fft.rfftfreq(padded, dt))
    return np.fft.irfft(spectrum, padded)[:n]


def iso2631_wk_rms(x: np.ndarray, dt: float) -> float:
    """Frequency-weighted RMS acceleration a_w (m/s2) of an acceleration signal."""
    return rms(wk_weighted(x, dt))


def iso2631_vdv(x: np.ndarray, dt: float) -> float:
    """Vibration dose value (integral of a_w^4 dt)^(1/4), m/s^1.75."""
    return _dose(wk_weighted(x, dt), dt)


def _dose(a_w: np.ndarray, dt: float) -> float:
    return float(float(np.sum(a_w ** 4) * dt) ** 0.25)


METRICS: dict[str, Callable[[np.ndarray, float], float]] = {
    "two_norm": two_norm, "rms": rms, "peak": peak, "max": maximum, "min": minimum, "mean": mean,
    "final": final, "peak_to_peak": peak_to_peak, "integral_abs": integral_abs,
    "integral_square": integral_square, "iso2631_wk_rms": iso2631_wk_rms, "iso2631_vdv": iso2631_vdv}
# a difference, an integral or a filter means nothing over one sample
NEEDS_TWO_SAMPLES = frozenset({"peak_to_peak", "integral_abs", "integral_square", "iso2631_wk_rms", "iso2631_vdv"})
# the largest of one load case's value is that value (numpy's sum and mean of -0.0 are 0.0: no shortcut)
AGGREGATES: dict[str, Callable[[list[float]], float]] = {
    "max": lambda v: float(v[0]) if len(v) == 1 else float(np.max(v)), "mean": lambda v: float(np.mean(v)),
    "sum": lambda v: float(np.sum(v))}

# of the Wk-weighted signal: over a window, the whole record is weighted first, so that the
# window's value is the steady weighted signal's, not a filter starting up at t0
_OF_WEIGHTED: dict[str, Callable[[np.ndarray, float], float]] = {"iso2631_wk_rms": rms, "iso2631_vdv": _dose}


def metric_over(name: str, x: np.ndarray, dt: float, window_s: tuple[float, float] | None = None) -> float:
    """The metric `name` of the samples x (every dt from t = 0) within window_s (None: all)."""
    if name in _OF_WEIGHTED:
        return _OF_WEIGHTED[name](wk_weighted(x, dt)[window_slice(len(x), dt, window_s)], dt)
    x = np.asarray(x)
    return METRICS[name](x if window_s is None else x[window_slice(len(x), dt, window_s)], dt)


def window_slice(n: int, dt: float, window_s: tuple[float, float] | None) -> slice:
    """The samples t_k = k dt, k < n, with t0 <= t_k <= t1 (both ends included; a sample
    within 1e-9 dt of an end counts as on it, so that 0.1 + 0.2 is 0.3); None: all of them."""
    if window_s is None:
        return slice(0, n)
    t0, t1 = window_s
    first = max(0, math.ceil(t0 / dt - 1e-9))
    last = min(n - 1, math.floor(t1 / dt + 1e-9))
    return slice(first, max(first, last + 1))

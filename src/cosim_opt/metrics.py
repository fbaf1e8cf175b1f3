"""Objective metrics of sampled signals, by name."""
from __future__ import annotations

from typing import Callable

import numpy as np


def two_norm(x: np.ndarray) -> float:
    """The paper's sample 2-norm sqrt(sum x_i^2): no dt factor, so it depends on the sampling."""
    return float(np.sqrt(np.sum(np.square(x))))


def rms(x: np.ndarray) -> float:
    """Root mean square over the samples."""
    return float(np.sqrt(np.mean(np.square(x))))


def peak(x: np.ndarray) -> float:
    """Largest absolute sample."""
    return float(np.max(np.abs(x)))


METRICS: dict[str, Callable[[np.ndarray], float]] = {"two_norm": two_norm, "rms": rms, "peak": peak}

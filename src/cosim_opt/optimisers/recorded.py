"""An earlier session's designs, found again by a replay to within a few ulps.

A resume asks the algorithm again, from its seed or a saved state, for the designs an earlier
session asked for and stored. On the machine that stored them it asks for the same bytes. On
another CPU numpy and OpenBLAS pick other kernels, whose floats differ in their last bits: an
offspring comes out 1-2 ulps from the design the store holds. A replay (and the generation the
earlier session left unfinished) therefore takes the stored design within REPLAY_RTOL,
relative, in every coordinate, and goes on from the stored design's own bytes (the algorithm
is told the stored evaluation, its design included), so the difference never grows.

Designs asked for in a live run are looked up by their exact bytes (the store's `known`):
there a design 1e-13 away is another design.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from cosim_opt.optimisers.protocol import Store
from cosim_opt.problem.records import Evaluation

REPLAY_RTOL = 1e-12  # some ten thousand ulps: CPUs differ by a few, designs an optimiser tells apart by far more


def relative_differences(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|A - x| over the larger magnitude, elementwise (0 where equal, NaN where either is NaN)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(A == x, 0.0, np.abs(A - x) / np.maximum(np.abs(A), np.abs(x)))


def same_designs(A: np.ndarray, B: np.ndarray, rtol: float = REPLAY_RTOL) -> bool:
    """Whether A and B hold the same designs, row for row, to within `rtol` in every coordinate."""
    return A.shape == B.shape and bool(np.all(relative_differences(A, B) <= rtol))


def nearest(stored: np.ndarray, x: np.ndarray, rtol: float = REPLAY_RTOL) -> int | None:
    """The row of `stored` within `rtol` of x, relative to the larger magnitude, in every
    coordinate (the closest; of equally close, the last); None when no row is."""
    if stored.shape[0] == 0 or stored.shape[1] != len(x):
        return None
    worst = relative_differences(stored, x).max(axis=1)  # NaN (a NaN coordinate) never compares as close
    close = np.flatnonzero(worst <= rtol)
    if len(close) == 0:
        return None
    return int(close[::-1][np.argmin(worst[close][::-1])])


class Recorded:
    """The evaluations a store held when a session began, looked up as a replay needs them:
    by exact bytes first, else the nearest stored design within REPLAY_RTOL."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._evaluations: list[Evaluation] | None = None  # read at the first design not found exactly
        self._X = np.empty((0, 0))

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        """Row of X -> the stored Evaluation of that design (its own, stored, design vector)."""
        found = self.store.known(X)
        for i in (i for i in range(len(X)) if i not in found):
            if self._evaluations is None:
                self._evaluations = self.store.evaluations()
                self._X = np.array([e.x for e in self._evaluations], dtype=float).reshape(
                    len(self._evaluations), np.shape(X)[1])
            j = nearest(self._X, np.asarray(X[i], dtype=float))
            if j is not None:
                found[i] = self._evaluations[j]
        return found

    def add_evaluations(self, generation: int, evaluations: Sequence[Evaluation]) -> None:
        self.store.add_evaluations(generation, evaluations)

"""pymoo's duplicate elimination over design matrices, with pymoo's answers.

pymoo's DefaultDuplicateElimination calls a design a duplicate when it lies
within epsilon (1e-16, Euclidean) of an earlier design of its own population or of any design
of the others it is given. It finds out from every pairwise distance: at population 1,200 that
is 1.4 million distances, twice, for each of the five or so matings a generation takes to make
enough new offspring (most of a design's coordinates can come through crossover and mutation
unchanged, so a child is often its parent). `SortedDuplicates` gives the same answer from the
few pairs that can be that close: designs whose weighted sums of coordinates, sorted, lie within
the bound such a pair has (Cauchy-Schwarz, plus the rounding of the sums). Each such pair's
distance is then computed as pymoo's cdist does (the square root of the squared differences
summed in coordinate order; within a millionth of epsilon by cdist itself) and compared with
epsilon; so the same designs are duplicates. Small populations, designs on a grid whose sums
coincide and designs whose sums overflow take pymoo's full distance matrix.

tests/test_duplicates.py pins it against pymoo's (exact and near duplicates, NaN, infinities, grids
of equal sums, designs near the float64 limit, integers and booleans), and a run's designs
against a run with pymoo's own.

Imported only by the code that builds a pymoo algorithm: pymoo is slow to import.
"""
from __future__ import annotations

import functools
from typing import Any

import numpy as np
from pymoo.core.duplicate import DefaultDuplicateElimination
from scipy.spatial.distance import cdist

from cosim_opt.optimisers.genetic import design_matrix

# the full distance matrix is as cheap for at most this many pairs in all (measured: 120 x 120
# designs about even), or when more than this fraction of them are candidates
DENSE_FRACTION = 0.05
DENSE_PAIRS = 16_384


def close_pairs(X: np.ndarray, Y: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Row pairs (i, j) of X and Y, finite both, that may lie within epsilon of each other: every
    pair that does, and few others; None when too many qualify (DENSE_FRACTION)."""
    n_var = X.shape[1]
    weights = _weights(n_var)
    finite_x, finite_y = np.flatnonzero(np.isfinite(X).all(axis=1)), np.flatnonzero(np.isfinite(Y).all(axis=1))
    if len(finite_x) == 0 or len(finite_y) == 0:
        return np.empty(0, dtype=int), np.empty(0, dtype=int)
    with np.errstate(over="ignore", invalid="ignore"):  # designs near the float64 limit: the full matrix
        sx, sy = X[finite_x] @ weights, Y[finite_y] @ weights
    if not (np.isfinite(sx).all() and np.isfinite(sy).all()):
        return None
    # |w.(x - y)| <= |w| |x - y| <= |w| epsilon (and the distance pymoo computes can be a few ulps
    # below the true one); a sum of n_var products is within about n_var u sum|w x| of its true
    # value in any order of summation, with or without FMA (u = eps / 2; four times that is taken)
    magnitude = max(float(np.abs(X[finite_x]).max(initial=0.0)), float(np.abs(Y[finite_y]).max(initial=0.0)))
    rounding = 2 * n_var * np.finfo(float).eps * float(weights.sum()) * magnitude
    window = float(np.linalg.norm(weights)) * epsilon * (1 + 1e-6) + 2 * rounding + np.finfo(float).tiny
    order = np.argsort(sy, kind="stable")
    sorted_y = sy[order]
    low = np.searchsorted(sorted_y, sx - window, side="left")
    high = np.searchsorted(sorted_y, sx + window, side="right")
    counts = high - low
    if counts.sum() > DENSE_FRACTION * len(X) * len(Y) + 4 * len(X):
        return None
    before = np.cumsum(counts) - counts  # each design's first candidate among all of them
    i = np.repeat(np.arange(len(finite_x)), counts)
    j = order[np.repeat(low, counts) + np.arange(len(i)) - np.repeat(before, counts)]
    return finite_x[i], finite_y[j]


@functools.lru_cache(maxsize=None)
def _weights(n_var: int) -> np.ndarray:
    """Weights in [1, 2), unequal so that designs on a grid of integers do not share their sums;
    drawn once for each number of variables (the same on every machine: PCG64, an exact conversion)."""
    weights = np.random.default_rng(20261224).random((n_var,)) + 1.0
    weights.flags.writeable = False
    return weights


def distances(X: np.ndarray, Y: np.ndarray, epsilon: float) -> np.ndarray:
    """The distance of each row of X to the same row of Y: the squared differences summed in
    coordinate order, as scipy's cdist sums them; those within a millionth of epsilon from it
    computed by cdist itself, pair by pair (a build of scipy may sum otherwise)."""
    squares = np.zeros(len(X))
    with np.errstate(over="ignore"):  # an infinite distance is no duplicate, as in cdist
        for k in range(X.shape[1]):
            squares += (X[:, k] - Y[:, k]) ** 2
    d = np.sqrt(squares)
    for near in np.flatnonzero(np.abs(d - epsilon) <= 1e-6 * epsilon):
        d[near] = cdist(X[near:near + 1], Y[near:near + 1])[0, 0]
    return d


def duplicates(X: np.ndarray, Y: np.ndarray | None, epsilon: float) -> np.ndarray:
    """Which rows of X lie within epsilon of a row of Y, or (Y None) of an earlier row of X:
    pymoo's DefaultDuplicateElimination._do over design matrices."""
    X = np.asarray(X, dtype=float)  # as cdist takes them
    others = X if Y is None else np.asarray(Y, dtype=float)
    pairs = close_pairs(X, others, epsilon) if len(X) * len(others) > DENSE_PAIRS else None
    if pairs is None:  # pymoo's way
        D = cdist(X, others)
        if Y is None:
            D[np.triu_indices(len(X))] = np.inf
        D[np.isnan(D)] = np.inf
        return np.asarray(np.any(D <= epsilon, axis=1))
    i, j = pairs
    if Y is None:
        i, j = i[j < i], j[j < i]
    duplicate = np.zeros(len(X), dtype=bool)
    duplicate[i[distances(X[i], others[j], epsilon) <= epsilon]] = True
    return duplicate


class SortedDuplicates(DefaultDuplicateElimination):  # type: ignore[misc]  # pymoo has no type hints
    """pymoo's DefaultDuplicateElimination (a design within epsilon of another: the module's
    docstring), each population's designs read once (design_matrix)."""

    def __init__(self, epsilon: float = 1e-16) -> None:
        super().__init__(epsilon=epsilon, func=design_matrix)

    def do(self, pop: Any, *others: Any, return_indices: bool = False, to_itself: bool = True) -> Any:
        """pop without its duplicates: of an earlier design of its own (to_itself), of any design
        of the others (pymoo's DuplicateElimination.do, which filters pop step by step: a
        design's being a duplicate of another population's does not depend on the rest of pop)."""
        if len(pop) == 0:
            return (pop, [], []) if return_indices else pop
        X = self.func(pop)
        duplicate = duplicates(X, None, self.epsilon) if to_itself else np.zeros(len(pop), dtype=bool)
        for other in others:
            if len(other) > 0 and not duplicate.all():
                rest = np.flatnonzero(~duplicate)
                duplicate[rest] = duplicates(X[rest], self.func(other), self.epsilon)
        kept = pop[~duplicate]
        if return_indices:
            return kept, np.flatnonzero(~duplicate).tolist(), np.flatnonzero(duplicate).tolist()
        return kept


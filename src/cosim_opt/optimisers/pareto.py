"""Fronts: which evaluations count, the non-dominated ones, their hypervolume, and the
Level Diagrams' A-E picks (SPEC section 5).

Everything here minimises: a study's maximised objectives reach it negated, as
Study.minimisation_view gives them (`minimised` for evaluations), and what the user sees
is turned back to their own values by the same view.

Only finite values reach a front or a hypervolume (moocore does not return on inf): an
evaluation whose objectives or constraints are not all finite counts as failed, whatever
its status says.
"""
from __future__ import annotations

import dataclasses
import string
from dataclasses import dataclass

import numpy as np

from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study


def minimised(study: Study, evaluations: list[Evaluation]) -> list[Evaluation]:
    """The evaluations as the optimisers see them: objectives in the study's minimisation view
    (its maximised ones negated); the same list when it maximises none."""
    if all(o.sense == "min" for o in study.objectives):
        return evaluations
    return [dataclasses.replace(e, f=study.minimisation_view(e.f)) for e in evaluations]


def succeeded(e: Evaluation) -> bool:
    """Simulated, with finite objectives and constraints: something an optimiser may learn from."""
    return e.succeeded


def feasible(e: Evaluation) -> bool:
    """Succeeded and within every constraint."""
    return succeeded(e) and all(v <= 0 for v in np.asarray(e.g).tolist())


def feasible_front(evaluations: list[Evaluation]) -> np.ndarray:
    """Indices of the feasible non-dominated evaluations, in their order."""
    kept = np.flatnonzero([feasible(e) for e in evaluations])
    if len(kept) == 0:
        return np.empty(0, dtype=int)
    return np.asarray(kept[non_dominated(np.array([evaluations[i].f for i in kept]))])


def hypervolume_scale(F: np.ndarray) -> np.ndarray:
    """The normalisation a run fixes from its first front F: each objective's worst value (1
    where that is 0). Negative for an objective whose front is all negative (a maximised
    objective's negated values, or a minimised one below zero)."""
    worst = np.asarray(F, dtype=float).max(axis=0)
    return np.where(worst != 0, worst, 1.0)


def hypervolume(F: np.ndarray, scale: np.ndarray) -> float:
    """Hypervolume of F / |scale| with the reference point one |scale| beyond the scale: 2 for
    a positive scale (twice the first front's worst value), 0 for a negative one.

    A scale stored by an earlier version is positive (it took 1 for a worst value <= 0), so
    its runs keep the arithmetic they had: F / scale, reference 2."""
    from moocore import hypervolume as exact
    if len(F) == 0:
        return 0.0
    scale = np.asarray(scale, dtype=float)
    return float(exact(_finite(F) / np.abs(scale), ref=np.where(scale > 0, 2.0, 0.0)))


def _finite(F: np.ndarray) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    if not np.all(np.isfinite(F)):  # a caller's bug: moocore would spin at 100 % CPU on it
        raise ValueError("a hypervolume of values that are not all finite")
    return F


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Indices of the rows of F (minimised) that no other row dominates, in row order."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting
    F = np.asarray(F, dtype=float)
    if len(F) == 0:
        return np.empty(0, dtype=int)
    return np.sort(np.asarray(NonDominatedSorting().do(F, only_non_dominated_front=True), dtype=int))


def normalise(F: np.ndarray, lower: np.ndarray | None = None, upper: np.ndarray | None = None) -> np.ndarray:
    """Jbar = (J - min) / (max - min) per objective over the front; an objective with zero
    range is 0 for every design (it cannot tell them apart)."""
    F = np.asarray(F, dtype=float)
    lower = F.min(axis=0) if lower is None else lower
    upper = F.max(axis=0) if upper is None else upper
    span = upper - lower
    safe = np.where(span > 0, span, 1.0)
    return np.where(span > 0, (F - lower) / safe, 0.0)


# the most objectives an optimisation takes: the picks name each objective's best design by a
# letter, A-Y, and the trade-off Z; the hypervolume (moocore: at most 31 columns) that records,
# stops and cuts a run costs steeply more with each objective
MAX_OBJECTIVES = len(string.ascii_uppercase) - 1


@dataclass(frozen=True)
class Picks:
    """The designs of a front chosen by Level Diagrams.

    norm: ||Jbar||_2 of every front design; extremes[i]: index of min objective i;
    trade_off: index of min ||Jbar||_2. Ties go to the design with the smaller norm,
    then to the lower index, so the picks are deterministic.
    """

    norm: np.ndarray
    extremes: tuple[int, ...]
    trade_off: int
    lower: np.ndarray
    upper: np.ndarray

    def labels(self) -> dict[str, int]:
        """Letter -> index: A, B, ... for the objective minima, then the trade-off."""
        letters = string.ascii_uppercase
        out = {letters[i]: j for i, j in enumerate(self.extremes)}
        out[letters[len(self.extremes)]] = self.trade_off
        return out

    def label_of(self, index: int) -> str:
        """'A', 'C;E', or '' for a design that is no pick."""
        return ";".join(k for k, j in self.labels().items() if j == index)


def pick(F: np.ndarray) -> Picks:
    """Level-Diagram picks of a front F (n designs x k objectives, n >= 1, minimised)."""
    F = np.asarray(F, dtype=float)
    if F.ndim != 2 or len(F) == 0:
        raise ValueError("a front needs at least one design")
    lower, upper = F.min(axis=0), F.max(axis=0)
    norm = np.linalg.norm(normalise(F, lower, upper), axis=1)
    order = np.arange(len(F))
    extremes = tuple(int(np.lexsort((order, norm, F[:, i]))[0]) for i in range(F.shape[1]))
    trade_off = int(np.lexsort((order, norm))[0])
    return Picks(norm, extremes, trade_off, lower, upper)


def hypervolume_subset(F: np.ndarray, size: int) -> np.ndarray:
    """Indices (ascending) of at most `size` rows of a non-dominated F with a greedily largest
    hypervolume: each objective's minimum first, then each step the row that adds the most.

    F is normalised to [0, 1] by its own minima and maxima, the reference point 1.1. A row's
    gain can only shrink as the subset grows, so stale gains are upper bounds (lazy greedy).
    """
    import heapq

    from moocore import Hypervolume
    F = _finite(F)
    if len(F) <= size:
        return np.arange(len(F))
    Z = normalise(F)
    ref = np.full(F.shape[1], 1.1)
    volume = Hypervolume(ref=ref)
    chosen = list(dict.fromkeys(int(i) for i in np.argmin(F, axis=0)))[:size]
    points = np.empty((size + 1, F.shape[1]))  # the chosen rows, then the one tried (no copy a try)
    points[:len(chosen)] = Z[chosen]
    base = float(volume(points[:len(chosen)]))
    heap = [(-float(np.prod(ref - z)), i) for i, z in enumerate(Z) if i not in chosen]
    heapq.heapify(heap)
    while len(chosen) < size and heap:
        _, i = heapq.heappop(heap)
        points[len(chosen)] = Z[i]
        gain = float(volume(points[:len(chosen) + 1])) - base
        if not heap or gain >= -heap[0][0]:
            chosen.append(i)
            base += gain
        else:
            heapq.heappush(heap, (-gain, i))
    return np.sort(np.array(chosen, dtype=int))

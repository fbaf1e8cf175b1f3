"""The final non-dominated designs of a run, with their Level-Diagram picks: what outputs.report
writes as pareto.csv, Table 2, the figures and the explorer."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from cosim_opt.optimisers.pareto import Picks, normalise, pick


def _own(F: np.ndarray) -> np.ndarray:
    return np.asarray(F, dtype=float)


@dataclass(frozen=True)
class Front:
    """The final non-dominated designs, with their Level-Diagram picks.

    F holds each objective's own value; the picks and the normalisation (0 best, 1 worst)
    rank the minimisation view (Study.minimisation_view: a maximised objective negated)."""

    X: np.ndarray
    F: np.ndarray
    picks: Picks
    C: np.ndarray  # each constraint's worst value (n x n_constraints)
    G: np.ndarray  # and its normalised violation (<= 0)
    minimisation_view: Callable[[np.ndarray], np.ndarray] = _own
    errors: np.ndarray | None = None  # a robust study's: each objective's, then constraint's standard error

    @classmethod
    def of(cls, X: np.ndarray, F: np.ndarray, C: np.ndarray | None = None, G: np.ndarray | None = None, *,
           minimisation_view: Callable[[np.ndarray], np.ndarray] = _own, errors: np.ndarray | None = None) -> "Front":
        """The front ordered best trade-off first (ties by position), with its picks."""
        C = np.empty((len(F), 0)) if C is None else C
        G = np.empty((len(F), 0)) if G is None else G
        minimised = minimisation_view(F)
        norm = np.linalg.norm(normalise(minimised), axis=1)
        order = np.lexsort((np.arange(len(F)), norm))
        return cls(X[order], F[order], pick(minimised[order]), C[order], G[order], minimisation_view,
                   None if errors is None else errors[order])

    def active(self, tolerance: float = 0.01) -> list[int]:
        """How many front designs hold each constraint at its limit (within 1 % of its scale)."""
        return [int(np.sum(self.G[:, j] > -tolerance)) for j in range(self.G.shape[1])]

    def normalised(self) -> np.ndarray:
        """Jbar of every front design: 0 the front's best value of an objective, 1 its worst."""
        return normalise(self.minimisation_view(self.F), self.picks.lower, self.picks.upper)

    def norm_of(self, f: np.ndarray) -> float:
        """||Jbar||_2 of any design (own values), normalised over this front (may exceed the front's)."""
        return float(np.linalg.norm(normalise(self.minimisation_view(f[None, :]), self.picks.lower,
                                              self.picks.upper)[0]))

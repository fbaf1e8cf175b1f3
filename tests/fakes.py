"""In-memory fakes of the seams, for the fast tests: the run store's part the ask/tell loop uses."""
from __future__ import annotations

import numpy as np

from cosim_opt.problem.records import Evaluation, Generation


class FakeStore:
    """The run store's part the loop uses (protocol.Store), in memory; like the run store it
    keeps only the last generation's algorithm state."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, Evaluation]] = []
        self.records: list[Generation] = []
        self.state: bytes | None = None
        self.state_generation = 0  # the generation `state` is of
        self.population = np.empty(0)
        self.scale: np.ndarray | None = None

    def history(self) -> list[Generation]:
        return list(self.records)

    def last_algorithm(self) -> tuple[int, bytes] | None:
        return None if self.state is None else (self.state_generation, self.state)

    def evaluations(self, before_generation: int | None = None) -> list[Evaluation]:
        return [e for g, e in self.rows if before_generation is None or g < before_generation]

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        index = {np.asarray(e.x, float).tobytes(): e for _, e in self.rows}
        return {i: index[x.tobytes()] for i, x in enumerate(np.asarray(X, float)) if x.tobytes() in index}

    def add_evaluation(self, generation: int, e: Evaluation) -> None:
        self.rows.append((generation, e))

    def save_generation(self, record: Generation, population: np.ndarray, algorithm: bytes | None) -> None:
        self.records.append(record)
        self.population = population
        if algorithm is not None:
            self.state, self.state_generation = algorithm, record.number

    def hv_scale(self) -> np.ndarray | None:
        return self.scale

    def set_hv_scale(self, scale: np.ndarray) -> None:
        self.scale = scale

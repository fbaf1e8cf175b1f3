"""In-memory fakes of the seams, for the fast tests: the run store's part the ask/tell loop uses,
and a runner that evaluates a pymoo test problem instead of simulating."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
from pymoo.core.problem import Problem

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


class FakeProposalStore(FakeStore):
    """FakeStore with the asynchronous surrogate's proposals (protocol.ProposalStore)."""

    def __init__(self) -> None:
        super().__init__()
        self.recorded: list = []  # protocol.Proposal, in order
        self.proposal_state: tuple[int, bytes] | None = None
        self.responses: dict[bytes, dict] = {}  # design -> its time responses

    def add_proposal(self, proposal, state: bytes | None) -> None:
        self.recorded = [p for p in self.recorded if p.number != proposal.number] + [proposal]
        if state is not None:
            self.proposal_state = (proposal.number, state)

    def proposals(self) -> list:
        return list(self.recorded)

    def last_proposal_state(self) -> tuple[int, bytes] | None:
        return self.proposal_state

    def add_responses(self, x: np.ndarray, responses: dict, outputs: dict) -> None:
        self.responses[np.asarray(x, float).tobytes()] = responses

    def keep_responses(self, X: np.ndarray) -> None:
        keep = {np.asarray(x, float).tobytes() for x in X}
        self.responses = {k: v for k, v in self.responses.items() if k in keep}


class FakeRunner:
    """Evaluates a pymoo test problem; `broken(x)` marks designs that come back with inf objectives."""

    name = "fake"
    live_workers = 1

    def __init__(self, problem: Problem, broken=None, constraint=None) -> None:
        self.problem, self.broken, self.constraint = problem, broken, constraint
        self.simulated: list[np.ndarray] = []

    def evaluate(self, X: np.ndarray, on_result) -> None:
        F = self.problem.evaluate(X, return_values_of=["F"])
        for i, (x, f) in enumerate(zip(X, F)):
            self.simulated.append(x)
            if self.broken is not None and self.broken(x):
                f = np.full(len(f), np.inf)
            g = np.array([self.constraint(f)]) if self.constraint is not None else np.zeros(0)
            on_result(i, Evaluation(x, f, "ok", None, 0.0, "fake", g, g))

    def close(self) -> None:
        pass


class Killed(Exception):
    """A session's end, raised from inside a run (a kill, for a test that resumes it)."""


def killed_after(generation: int) -> Callable[[Generation, Any], None]:
    """An on_generation callback that ends the session once `generation` is stored."""
    def on_generation(record: Generation, settings: Any) -> None:
        if record.number == generation:
            raise Killed
    return on_generation

"""The seams of the ask/tell loop: what it needs of an algorithm, and of the run store.

The loop (loop.optimise) names no concrete algorithm: anything with this shape runs
through it, is saved every few seconds and resumed from its state.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from cosim_opt.problem.records import Evaluation, Generation

Known = Callable[[np.ndarray], dict[int, Evaluation]]  # row of X -> its stored Evaluation (store.known)


class Algorithm(Protocol):
    """An optimiser driven by ask and tell, one generation (or batch) at a time."""

    @property
    def keeps_population(self) -> bool:
        """Whether the store saves its members' designs each generation (a GA's population)."""
        ...

    @property
    def model_error(self) -> float | None:
        """Of the last batch told, for a model-based algorithm; None for the GAs."""
        ...

    def ask(self, limit: int | None = None) -> np.ndarray:
        """The next designs (rows), at most `limit` of them; none: it stops here."""
        ...

    def tell(self, evaluations: list[Evaluation]) -> None:
        """The evaluations of what it asked last, in the order asked (the study's minimisation
        view: pareto.minimised)."""
        ...

    def members(self, known: Known) -> list[Evaluation]:
        """The designs it holds now, whose front the generation reports (all are stored)."""
        ...

    def state(self) -> bytes:
        """Its state between generations, for the store (algorithms.restore reads it back)."""
        ...

    def resumed(self, told: list[Evaluation]) -> None:
        """After it was restored from its state: every evaluation told before (the store's)."""
        ...

    def order_ties(self, stable: bool) -> None:
        """Whether it orders tied designs by stable sorts from now on, the same on every CPU
        (optimisers.ties), or as pymoo does (a run stored before the order was recorded)."""
        ...


class Asynchronous(Protocol):
    """An optimiser the asynchronous driver runs (optimisers.asynchronous): asked for designs
    whenever a worker frees, told each result the moment it arrives (the asynchronous
    surrogate, the steady-state NSGA-II). What it proposes is a function of its seed, the
    proposal's number, the designs pending and the results told before, in their order, so
    the driver's records replay it."""

    @property
    def proposals(self) -> int:
        """Proposals made so far: the last one's number."""
        ...

    @property
    def keeps_population(self) -> bool:
        """Whether the store saves its members' designs with each generation record (a GA's)."""
        ...

    @property
    def record_size(self) -> int:
        """Results told per generation record (the history, the progress line, the stopping rules)."""
        ...

    @property
    def start_size(self) -> int:
        """The designs of its start: all of them failed, it has nothing to learn from."""
        ...

    def propose(self, q: int, pending: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The next q designs (rows) while the rows of `pending` simulate, and their predicted
        objectives (None: it predicts none)."""
        ...

    def told(self, evaluation: Evaluation) -> None:
        """One result, as it arrived (the study's minimisation view: pareto.minimised)."""
        ...

    def members(self) -> list[Evaluation]:
        """The designs it holds now, whose front a generation record reports."""
        ...

    def state(self) -> bytes:
        ...

    def resumed(self, told: list[Evaluation]) -> None:
        """After it was restored from its state: every result told before it was saved."""
        ...

    def order_ties(self, stable: bool) -> None:
        """As Algorithm.order_ties (a replay of proposals recorded before the order was)."""
        ...


class Store(Protocol):
    """What the loop needs of the run store (campaigns.store.RunStore), and nothing more."""

    def history(self) -> list[Generation]:
        ...

    def last_algorithm(self) -> tuple[int, bytes] | None:
        """(generation, the algorithm's state after it) of the last state saved (the only one kept)."""
        ...

    def evaluations(self, before_generation: int | None = None) -> list[Evaluation]:
        ...

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        ...

    def add_evaluation(self, generation: int, e: Evaluation) -> None:
        ...

    def add_evaluations(self, generation: int, evaluations: Sequence[Evaluation]) -> None:
        """In their order, in one transaction (execution.protocol.Arrivals commits in groups)."""
        ...

    def save_generation(self, record: Generation, population: np.ndarray, algorithm: bytes | None) -> None:
        """The generation's record and population; the algorithm's state after it unless None."""
        ...

    def hv_scale(self) -> np.ndarray | None:
        ...

    def set_hv_scale(self, scale: np.ndarray) -> None:
        ...

    def population_of(self, generation: int) -> np.ndarray:
        """The members kept after that generation (rows, in the algorithm's order; none stored: no rows)."""
        ...

    def stable_ties_from(self) -> int | None:
        """The first generation whose survival ordered tied designs stably (optimisers.ties);
        None: a run stored before that was recorded, made by pymoo's own order."""
        ...

    def set_stable_ties_from(self, generation: int) -> None:
        ...


@dataclass(frozen=True)
class Proposal:
    """What one proposal of an asynchronous algorithm saw and gave (optimisers.asynchronous)."""

    number: int  # from 1
    told: int  # evaluations it had been told: the store's first, in the order they arrived
    pending: np.ndarray  # the designs in flight then (rows)
    designs: np.ndarray  # what it proposed (rows)


class ProposalStore(Store, Protocol):
    """The run store as the asynchronous driver needs it: the loop's, and the proposals."""

    def add_proposal(self, proposal: Proposal, state: bytes | None) -> None:
        """The proposal, and the optimiser's state after it unless None (the only one kept)."""
        ...

    def proposals(self) -> list[Proposal]:
        ...

    def last_proposal_state(self) -> tuple[int, bytes] | None:
        ...

    def add_responses(self, x: np.ndarray, responses: dict[str, np.ndarray], outputs: dict[str, list[str]]) -> None:
        """Design x's time responses (the report's): load case -> a row of samples per output."""
        ...

    def keep_responses(self, X: np.ndarray) -> None:
        """Drop the time responses of every design but X's."""
        ...

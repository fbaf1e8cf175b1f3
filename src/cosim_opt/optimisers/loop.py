"""The ask/tell loop: any algorithm (protocol.Algorithm) over a study, every evaluation saved
in the run store (protocol.Store), stopped by the settings' rule (stopping.py).

A failed simulation is an evaluation with NaN objectives and its reason; no algorithm
learns from it as if it were a value (algorithms.py says how each sees it). Every generation
(a round, for the surrogate) is stored as it ends; the algorithm's state with it after the
first generation, then at most every STATE_EVERY_S seconds (pickling it costs more than a
fast FMU's simulations) and after the last. A run killed at any moment resumes from its last
saved state, replaying the generations stored since (algorithms.continued) and re-using every
evaluation already stored: the same seed gives the same designs (to within a few ulps on
another CPU: recorded.py), hence the same front as an uninterrupted run. A
run's result is the non-dominated feasible set of every evaluation, reduced to the
population size by hypervolume.

The algorithms, fronts and hypervolumes see the study's minimisation view (pareto.minimised:
a maximised objective negated); the store, the result and the generation's best hold each
objective's own value.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from cosim_opt.errors import AllDesignsFailed
from cosim_opt.execution.protocol import Runner, evaluate_missing
from cosim_opt.optimisers import stopping
from cosim_opt.optimisers.algorithms import continued
from cosim_opt.optimisers.pareto import feasible, feasible_front, hypervolume, hypervolume_scale, \
    hypervolume_subset, minimised, non_dominated, succeeded
from cosim_opt.optimisers.protocol import Store
from cosim_opt.optimisers.recorded import Recorded
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.study import Study


@dataclass
class Result:
    front: list[Evaluation]  # the run's result: non-dominated, feasible, at most pop_size
    history: list[Generation]
    converged: bool
    seconds: float  # this session's optimisation time
    evaluation_seconds: float  # of which waiting for the runner
    simulated: int  # designs simulated in this session (the rest came from the store)

    @property
    def X(self) -> np.ndarray:
        return np.array([e.x for e in self.front])


STATE_EVERY_S = 5.0  # a resume replays at most this much of the optimiser's own work


def optimise(study: Study, runner: Runner, settings: Settings, store: Store, *,
             on_generation: Callable[[Generation, Settings], None] | None = None,
             state_every_s: float = STATE_EVERY_S) -> Result:
    """Run (or continue) the settings' algorithm on the study; `runner` simulates, `store` keeps everything."""
    start = time.perf_counter()
    algorithm = continued(study, settings, store)
    state_saved = -math.inf
    history = store.history()
    rule = stopping.rule_for(settings)
    scale = store.hv_scale()
    waited, simulated = 0.0, 0
    elapsed_before = history[-1].seconds if history else 0.0
    n_objectives = len(study.objectives)
    recent: dict[bytes, Evaluation] = {}  # the last members and this generation's evaluations, by design
    # the generation a killed session left unfinished holds designs asked for there: found to
    # within a few ulps, as a replay finds them (recorded.py); every later one by exact bytes
    unfinished: Recorded | None = Recorded(store)
    candidates = Candidates(study, settings.pop_size, store.evaluations())
    while (allowance := rule.allowance(history)) > 0:
        X = algorithm.ask(None if math.isinf(allowance) else int(allowance))
        if len(X) == 0:
            break  # its next generation would pass the budget
        generation = len(history) + 1
        t0 = time.perf_counter()
        done, simulated_now = evaluate_missing(Noted(unfinished or store, candidates.add), runner, X, generation)
        unfinished = None
        waited += time.perf_counter() - t0
        simulated += simulated_now
        told = minimised(study, done)
        algorithm.tell(told)
        failed = sum(not succeeded(e) for e in done)
        recent.update((_key(e.x), e) for e in told)
        members = algorithm.members(lambda X: _known(recent, study, store, X))
        recent = {_key(e.x): e for e in members}
        front_F = np.array([members[i].f for i in feasible_front(members)]).reshape(-1, n_objectives)
        record, scale = generation_record(study, store, scale, generation,
                                          (history[-1].evaluations if history else 0) + len(X), failed,
                                          elapsed_before + time.perf_counter() - start, front_F,
                                          algorithm.model_error)
        history.append(record)
        kept = np.array([e.x for e in members]) if algorithm.keeps_population else np.empty((0, X.shape[1]))
        state = None
        if time.perf_counter() - state_saved >= state_every_s or rule.allowance(history) <= 0:
            state, state_saved = algorithm.state(), time.perf_counter()
        store.save_generation(record, kept.reshape(-1, X.shape[1]), state)
        if on_generation is not None:
            on_generation(record, settings)
        if failed == len(done):  # the next generation would fail the same way: stop and say why
            raise AllDesignsFailed(f"every one of the {len(X)} designs of generation {generation} failed, "
                                   "so the optimiser has nothing to work with; the reasons:")
    return Result(candidates.result(), history, rule.converged(history), time.perf_counter() - start, waited,
                  simulated)


class Noted:
    """A journal (the store) that also hands what it adds, in the order it adds it, to `also`."""

    def __init__(self, journal: Recorded | Store, also: Callable[[Sequence[Evaluation]], None]) -> None:
        self.journal, self.also = journal, also

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        return self.journal.known(X)

    def add_evaluations(self, generation: int, evaluations: Sequence[Evaluation]) -> None:
        self.journal.add_evaluations(generation, evaluations)
        self.also(evaluations)


class Candidates:
    """What result_set would read back from the store at the end, kept as the evaluations are
    stored: the feasible ones, in the order stored, those dominated by others dropped now and
    then (a design dominated in a subset is dominated in the whole, and the non-dominated rows
    of a subset holding every non-dominated one are the same, in the same order), so that
    `result()` is result_set's, without reading every evaluation back."""

    REDUCE_AT = 1000  # kept beyond twice those of the last reduction: reduced again

    def __init__(self, study: Study, size: int, stored: Sequence[Evaluation]) -> None:
        self.study, self.size = study, size
        self.kept: list[Evaluation] = []
        self._reduced = 0  # len(kept) after the last reduction
        self.add(stored)

    def add(self, evaluations: Sequence[Evaluation]) -> None:
        self.kept += [e for e in evaluations if feasible(e)]
        if len(self.kept) > 2 * self._reduced + self.REDUCE_AT:
            self.kept = _non_dominated(self.study, self.kept)
            self._reduced = len(self.kept)

    def result(self) -> list[Evaluation]:
        return best_of(self.study, self.kept, self.size)


def _non_dominated(study: Study, evaluations: list[Evaluation]) -> list[Evaluation]:
    """The non-dominated ones (minimisation view), in their order."""
    F = study.minimisation_view(np.array([e.f for e in evaluations]))
    return [evaluations[i] for i in non_dominated(F)]


def generation_record(study: Study, store: Store, scale: np.ndarray | None, number: int, evaluations: int,
                      failed: int, seconds: float, front_F: np.ndarray, model_error: float | None
                      ) -> tuple[Generation, np.ndarray | None]:
    """A generation's record from its front (minimised values), and the run's hypervolume scale:
    the first front's worst values, fixed (and stored) when the first front is there."""
    if scale is None and len(front_F):
        scale = hypervolume_scale(front_F)
        store.set_hv_scale(scale)
    best = study.minimisation_view(front_F.min(axis=0)) if len(front_F) else np.full(len(study.objectives), np.nan)
    return Generation(number, evaluations, failed, seconds, len(front_F),
                      hypervolume(front_F, scale) if scale is not None else 0.0, best, model_error), scale


def _key(x: np.ndarray) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


def _known(recent: dict[bytes, Evaluation], study: Study, store: Store, X: np.ndarray) -> dict[int, Evaluation]:
    """Row of X -> its Evaluation (minimised): from `recent` (an algorithm's members are its last
    members and what it was told last), else from the store (after a resume)."""
    keys = [_key(x) for x in X]
    found = {i: recent[key] for i, key in enumerate(keys) if key in recent}
    missing = [i for i in range(len(X)) if i not in found]
    if missing:
        stored = store.known(X[missing])
        found.update(zip((missing[j] for j in stored), minimised(study, list(stored.values()))))
    return found


def result_set(study: Study, store: Store, size: int) -> list[Evaluation]:
    """The run's result: the non-dominated feasible designs of every evaluation it stored, at
    most `size` of them chosen by hypervolume (each objective's best always among them), in
    the order of the first objective (best first); their own values."""
    return best_of(study, store.evaluations(), size)


def best_of(study: Study, stored: Sequence[Evaluation], size: int) -> list[Evaluation]:
    """result_set of these evaluations, in the order stored."""
    evaluations = [e for e in stored if feasible(e)]
    if not evaluations:
        return []
    F = study.minimisation_view(np.array([e.f for e in evaluations]))
    X = np.array([e.x for e in evaluations])
    order = np.lexsort(np.column_stack([F, X]).T[::-1])  # a canonical order: the store's is the workers'
    F, evaluations = F[order], [evaluations[i] for i in order]
    front = non_dominated(F)
    keep = front[hypervolume_subset(F[front], size)]
    return [evaluations[i] for i in keep]

"""The asynchronous algorithms (protocol.Asynchronous): a new design the moment a worker
frees, proposed while the others simulate, each result told the moment it arrives. Two run
here: the asynchronous surrogate (every design in flight believed: surrogate.Surrogate.propose)
and the steady-state NSGA-II (`nsga2-async`: an offspring per free worker, each result
inserted into the population by non-dominated rank and crowding: steady_state.py).

The runner streams (execution.protocol.stream): whenever it has room it asks for designs;
local worker processes hold two each (the one simulating and the next; a Dask worker two tasks), so a worker goes on
at once when it finishes and the model's fitting and search overlap the simulations. Runners
that do not stream (this process) are asked for blocking batches of `batch_size`: the
synchronous rounds, each proposal seeing every design before it evaluated.

The workers send each evaluation's time responses with it, and those of the designs on the
evaluated front are stored as they arrive (the table holds the front's only), so the report
simulates none of them again.

Every `record_size` evaluations told (the surrogate's batch_size; the GA's pop_size, a
generation's worth) make a generation record (the history, the progress line, the stopping
rules, as the synchronous rounds and the generational loop do) of the front of the
algorithm's members; the budget counts the designs in flight.

Resume: a proposal depends on when results arrived, so each one is recorded before its designs
go out (the store's proposals: how many evaluations it had been told, in the order stored,
which designs were pending, what it proposed), with the optimiser's state after it every few
seconds. A resume replays the proposals since the last saved state from those records, each
told the results stored before it in their order (and writes the generation records a stop left
unwritten as it passes them), checks that each gives the designs recorded, simulates the
designs that were in flight when the run stopped, and goes on: the designs of an interrupted
and resumed run are those of an uninterrupted run whose results arrived in the same order.
"""
from __future__ import annotations

import dataclasses
import math
import pickle
import time
from contextlib import AbstractContextManager, nullcontext
from typing import Any, Callable

import numpy as np

from cosim_opt.errors import AllDesignsFailed, CosimOptError
from cosim_opt.execution.protocol import Runner, stream
from cosim_opt.optimisers import stopping
from cosim_opt.optimisers.algorithms import new_algorithm, new_steady_state, proposes_generations, streams_only
from cosim_opt.optimisers.loop import STATE_EVERY_S, Result, generation_record, result_set
from cosim_opt.optimisers.pareto import feasible_front, minimised, succeeded
from cosim_opt.optimisers.protocol import Asynchronous, Proposal, ProposalStore
from cosim_opt.optimisers.recorded import same_designs
from cosim_opt.optimisers.settings import Settings, batch_size_for
from cosim_opt.optimisers.surrogate import Surrogate, model_error
from cosim_opt.problem.evaluator import case_outputs
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.study import Study


def applies(settings: Settings, store: ProposalStore) -> bool:
    """Whether the run goes through this driver: a steady-state NSGA-II run; a surrogate run that
    is new or that this driver began (one the synchronous rounds began, with evaluations but no
    proposals, stays in rounds)."""
    if streams_only(settings.algorithm):
        return True
    return not proposes_generations(settings.algorithm) and (bool(store.proposals()) or not store.evaluations())


def one_blas_thread() -> AbstractContextManager[Any]:
    """BLAS on one thread in this process while the workers simulate: the model's fitting does
    not fight them for the cores, and a proposal is the same whatever the runner (a threaded
    BLAS may sum in another order). threadpoolctl comes with scikit-learn."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - scikit-learn depends on it
        return nullcontext()
    limits: AbstractContextManager[Any] = threadpool_limits(limits=1, user_api="blas")
    return limits


def _key(x: np.ndarray) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


class _Driver:
    """One session of an asynchronous run: what is told, what is in flight, the records."""

    def __init__(self, study: Study, settings: Settings, store: ProposalStore,
                 on_generation: Callable[[Generation, Settings], None] | None, state_every_s: float,
                 rounds: bool) -> None:
        self.study, self.settings, self.store = study, settings, store
        self.rounds = rounds  # the runner does not stream: blocking batches
        self.on_generation, self.state_every_s = on_generation, state_every_s
        self.batch = settings.batch_size or batch_size_for(1)  # designs per batch when it does not stream
        self.rule = stopping.rule_for(settings)
        self.history = store.history()
        self.scale = store.hv_scale()
        self.start = time.perf_counter()
        self.elapsed_before = self.history[-1].seconds if self.history else 0.0
        self.own = 0.0  # seconds proposing and recording (the rest of the stream is waiting)
        self.simulated = 0
        self.state_saved = -math.inf
        self.stored = minimised(study, store.evaluations())  # in the order they arrived
        self.told: list[Evaluation] = []  # of those, what the algorithm has been told, then every new one
        self.recorded = self.history[-1].evaluations if self.history else 0
        self.flight: dict[int, np.ndarray] = {}  # the stream's index -> design
        self.given = 0
        self.predicted: dict[bytes, np.ndarray] = {}
        self.outputs = case_outputs(study)
        self.algorithm = self._new()
        self.q = self.algorithm.record_size  # evaluations per generation record
        limits = [settings.max_evaluations or math.inf, (settings.generations or settings.max_generations) * self.q]
        self.budget = min(limits)  # evaluations in all
        self.front: list[Evaluation] = []  # the feasible front of every evaluation recorded
        self.resend = self._resumed()

    # -- resume ------------------------------------------------------------------------
    def _new(self) -> Asynchronous:
        """The settings' algorithm from its seed: the steady-state NSGA-II, or the surrogate."""
        if streams_only(self.settings.algorithm):
            return new_steady_state(self.study, self.settings)
        algorithm = new_algorithm(self.study, self.settings)
        if not isinstance(algorithm, Surrogate):
            raise TypeError(f"the asynchronous driver runs no {self.settings.algorithm}")
        return algorithm

    def _resumed(self) -> list[np.ndarray]:
        """Bring the algorithm to where the stored run stopped: its saved state, the proposals
        since replayed from their records, each told the results stored before it (and the
        generation records a stop left unwritten written); and the designs proposed that the
        store does not hold (in flight when it stopped), to be simulated first."""
        proposals = self.store.proposals()
        after, how = 0, "from its seed"
        saved = self.store.last_proposal_state()
        if saved is not None:
            try:
                restored = pickle.loads(saved[1])
                if type(restored) is type(self.algorithm):
                    told = next(p.told for p in proposals if p.number == saved[0])
                    self.algorithm, after = restored, saved[0]
                    how = f"from its state saved after proposal {after}"
                    self.told = self.stored[:told]
                    self.algorithm.resumed(self.told)
            except Exception:
                pass  # another cosim-opt, pymoo or scikit-learn wrote it: replayed from the seed
        # a store from before the tie order was recorded: its proposals were made with pymoo's own
        # order (optimisers.ties), and it goes on with the stable one from the next
        recorded_from = self.store.stable_ties_from()
        stable_from = (proposals[-1].number + 1 if proposals else 1) if recorded_from is None else recorded_from
        recorded = self.stored[:self.recorded]
        self.front = [recorded[i] for i in feasible_front(recorded)]
        for p in proposals:
            if p.number <= after:
                continue
            self._tell_stored(p.told)
            self.algorithm.order_ties(p.number >= stable_from)
            X, predicted = self.algorithm.propose(len(p.designs), p.pending)
            if not same_designs(X, p.designs):  # to within a few ulps: recorded there, replayed here
                raise CosimOptError(
                    f"replaying {self.settings.algorithm} {how} proposes other designs than proposal {p.number} "
                    "recorded (further off than the last bits another CPU changes), so the run cannot continue "
                    "as it began: resume it on the machine and with the cosim-opt, pymoo and scikit-learn "
                    "versions it was started with, or start a new run")
            self._remember(p.designs, predicted)
        self._tell_stored(len(self.stored))
        self.algorithm.order_ties(True)
        if recorded_from is None:
            self.store.set_stable_ties_from(stable_from)
        stored = {_key(e.x) for e in self.stored}
        return [x for p in proposals for x in p.designs if _key(x) not in stored]

    def _tell_stored(self, upto: int) -> None:
        for e in self.stored[len(self.told):upto]:
            self._tell(e)

    def _remember(self, X: np.ndarray, predicted: np.ndarray | None) -> None:
        if predicted is not None:
            self.predicted.update((_key(x), f) for x, f in zip(X, predicted))

    def _tell(self, e: Evaluation) -> None:
        """One result to the algorithm; a generation record when it completes one."""
        self.told.append(e)
        self.algorithm.told(e)
        if len(self.told) - self.recorded >= self.q:
            self.record()

    # -- the stream's two callbacks ----------------------------------------------------
    def propose(self, room: int) -> np.ndarray:
        """First the designs a stopped session left in flight, then new ones, up to `room`."""
        t0 = time.perf_counter()
        try:
            d = len(self.study.design_variables)
            again, self.resend = self.resend[:room], self.resend[room:]
            self._send(again)
            if again and self.rounds:  # the stopped round finished first: the next proposal sees it all told
                return np.array(again).reshape(-1, d)
            X = self._designs(room - len(again)) if room > len(again) else np.empty((0, d))
            self._send(list(X))
            return np.array([*again, *X]).reshape(-1, d)
        finally:
            self.own += time.perf_counter() - t0

    def _send(self, X: list[np.ndarray]) -> None:
        for x in X:
            self.flight[self.given] = x
            self.given += 1

    def _designs(self, room: int) -> np.ndarray:
        d = len(self.study.design_variables)
        left = self.budget - len(self.told) - len(self.flight)
        if left <= 0 or self.rule.allowance(self.history) <= 0:
            return np.empty((0, d))
        pending = np.array(list(self.flight.values())).reshape(-1, d)
        X, predicted = self.algorithm.propose(int(min(room, left)), pending)
        if len(X) == 0:
            return X
        self._remember(X, predicted)
        state = None
        if time.perf_counter() - self.state_saved >= self.state_every_s:
            state, self.state_saved = self.algorithm.state(), time.perf_counter()
        # recorded before the designs go out: a resume replays it
        self.store.add_proposal(Proposal(self.algorithm.proposals, len(self.told), pending, X), state)
        return X

    def on_result(self, index: int, e: Evaluation) -> None:
        t0 = time.perf_counter()
        try:
            self.flight.pop(index, None)
            responses, e = e.responses, dataclasses.replace(e, responses=None)
            self.store.add_evaluation(len(self.history) + 1, e)
            if responses is not None and e.feasible:  # the report's, should it stay on the front
                self.store.add_responses(e.x, responses, self.outputs)
            self.simulated += 1
            self._tell(minimised(self.study, [e])[0])
        finally:
            self.own += time.perf_counter() - t0

    # -- generation records --------------------------------------------------------------
    def record(self) -> None:
        """A generation record of the results told since the last: the front of the
        algorithm's members (of every result, for the surrogate)."""
        batch = self.told[self.recorded:]
        if not batch:
            return
        members = self.algorithm.members()
        front_F = np.array([members[i].f for i in feasible_front(members)]).reshape(-1, len(self.study.objectives))
        record, self.scale = generation_record(self.study, self.store, self.scale, len(self.history) + 1,
                                               len(self.told), sum(not succeeded(e) for e in batch),
                                               self.elapsed_before + time.perf_counter() - self.start, front_F,
                                               self._model_error(batch))
        self.recorded = len(self.told)
        self.front = [*self.front, *batch]
        self.front = [self.front[i] for i in feasible_front(self.front)]
        d = len(self.study.design_variables)
        self.store.keep_responses(np.array([e.x for e in self.front]).reshape(-1, d))  # the front's only
        self.history.append(record)
        population = np.array([e.x for e in members]) if self.algorithm.keeps_population else np.empty((0, d))
        self.store.save_generation(record, population.reshape(-1, d), None)
        if self.on_generation is not None:
            self.on_generation(record, self.settings)
        if not any(succeeded(e) for e in self.told) and len(self.told) >= self.algorithm.start_size:
            raise AllDesignsFailed(f"every one of the {len(self.told)} designs simulated so far failed, so the "
                                   "optimiser has nothing to work with; the reasons:")

    def _model_error(self, batch: list[Evaluation]) -> float | None:
        """surrogate.model_error over the batch's designs that were predicted."""
        pairs = [(e.f, self.predicted[_key(e.x)]) for e in batch if succeeded(e) and _key(e.x) in self.predicted]
        if not pairs:
            return None
        return model_error(np.array([f for f, _ in pairs]), np.array([p for _, p in pairs]))


def optimise(study: Study, runner: Runner, settings: Settings, store: ProposalStore, *,
             on_generation: Callable[[Generation, Settings], None] | None = None,
             state_every_s: float = STATE_EVERY_S) -> Result:
    """Run (or continue) the settings' asynchronous algorithm on the study (loop.optimise's contract)."""
    t0 = time.perf_counter()
    with one_blas_thread():
        driver = _Driver(study, settings, store, on_generation, state_every_s,
                         rounds=getattr(runner, "stream", None) is None)
        stream(runner, driver.propose, driver.on_result, driver.batch, keep_responses=True)
        driver.record()  # what arrived after the last full generation
    seconds = time.perf_counter() - t0
    return Result(result_set(study, store, settings.pop_size), driver.history, driver.rule.converged(driver.history),
                  seconds, seconds - driver.own, driver.simulated)

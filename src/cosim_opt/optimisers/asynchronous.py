"""The asynchronous surrogate: a new design the moment a worker frees, proposed while the
others simulate, every design in flight believed (surrogate.Surrogate.propose).

The runner streams (execution.protocol.stream): whenever it has room it asks for designs;
local worker processes hold two each (the one simulating and the next), so a worker goes on
at once when it finishes and the model's fitting and search overlap the simulations. Runners
that do not stream (this process, Dask) are asked for blocking batches of `batch_size`: the
synchronous rounds, each proposal seeing every design before it evaluated.

The workers send each evaluation's time responses with it, and those of the designs on the
evaluated front are stored as they arrive (the table holds the front's only), so the report
simulates none of them again.

Every `batch_size` evaluations told make a generation record (the history, the progress line,
the stopping rules, as the synchronous rounds do); the budget counts the designs in flight.

Resume: a proposal depends on when results arrived, so each one is recorded before its designs
go out (the store's proposals: how many evaluations it had been told, in the order stored,
which designs were pending, what it proposed), with the optimiser's state after it every few
seconds. A resume replays the proposals since the last saved state from those records, checks
that each gives the designs recorded, simulates the designs that were in flight when the run
stopped, and goes on: the designs of an interrupted and resumed run are those of an
uninterrupted run whose results arrived in the same order.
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
from cosim_opt.optimisers.algorithms import new_algorithm, proposes_generations
from cosim_opt.optimisers.loop import STATE_EVERY_S, Result, generation_record, result_set
from cosim_opt.optimisers.pareto import feasible_front, minimised, succeeded
from cosim_opt.optimisers.protocol import Proposal, ProposalStore
from cosim_opt.optimisers.recorded import same_designs
from cosim_opt.optimisers.settings import Settings, batch_size_for
from cosim_opt.optimisers.surrogate import Surrogate, model_error
from cosim_opt.problem.evaluator import case_outputs
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.study import Study


def applies(settings: Settings, store: ProposalStore) -> bool:
    """Whether the run goes through this driver: a surrogate run that is new or that this driver
    began (one the synchronous rounds began, with evaluations but no proposals, stays in rounds)."""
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
        self.rounds = rounds  # the runner does not stream: blocking batches of q
        self.on_generation, self.state_every_s = on_generation, state_every_s
        self.q = settings.batch_size or batch_size_for(1)
        self.rule = stopping.rule_for(settings)
        limits = [settings.max_evaluations or math.inf, (settings.generations or settings.max_generations) * self.q]
        self.budget = min(limits)  # evaluations in all
        self.history = store.history()
        self.scale = store.hv_scale()
        self.start = time.perf_counter()
        self.elapsed_before = self.history[-1].seconds if self.history else 0.0
        self.own = 0.0  # seconds proposing and recording (the rest of the stream is waiting)
        self.simulated = 0
        self.state_saved = -math.inf
        self.told = minimised(study, store.evaluations())  # in the order they arrived
        self.recorded = self.history[-1].evaluations if self.history else 0
        self.flight: dict[int, np.ndarray] = {}  # the stream's index -> design
        self.given = 0
        self.predicted: dict[bytes, np.ndarray] = {}
        self.outputs = case_outputs(study)
        self.surrogate, self.resend = self._resumed()
        while len(self.told) - self.recorded >= self.q:  # stopped between an evaluation and its record
            self.record(self.recorded + self.q)

    # -- resume ------------------------------------------------------------------------
    def _new(self) -> Surrogate:
        algorithm = new_algorithm(self.study, self.settings)
        if not isinstance(algorithm, Surrogate):
            raise TypeError(f"the asynchronous driver runs the surrogate, not {self.settings.algorithm}")
        return algorithm

    def _resumed(self) -> tuple[Surrogate, list[np.ndarray]]:
        """The surrogate after the last recorded proposal (its saved state, the proposals since
        replayed), and the designs proposed that the store does not hold (in flight when it stopped)."""
        proposals = self.store.proposals()
        surrogate, after, how = self._new(), 0, "from its seed"
        saved = self.store.last_proposal_state()
        if saved is not None:
            try:
                restored = pickle.loads(saved[1])
                if isinstance(restored, Surrogate):
                    surrogate, after, how = restored, saved[0], f"from its state saved after proposal {saved[0]}"
            except Exception:
                pass  # another cosim-opt or scikit-learn wrote it: replayed from the seed
        # a store from before the tie order was recorded: its proposals were made with pymoo's own
        # order (optimisers.ties), and it goes on with the stable one from the next
        recorded_from = self.store.stable_ties_from()
        stable_from = (proposals[-1].number + 1 if proposals else 1) if recorded_from is None else recorded_from
        for p in proposals:
            if p.number <= after:
                continue
            surrogate.evaluations = self.told[:p.told]
            surrogate.order_ties(p.number >= stable_from)
            X, predicted = surrogate.propose(len(p.designs), p.pending)
            if not same_designs(X, p.designs):  # to within a few ulps: recorded there, replayed here
                raise CosimOptError(
                    f"replaying the surrogate {how} proposes other designs than proposal {p.number} recorded "
                    "(further off than the last bits another CPU changes: its models fit otherwise here), so the "
                    "run cannot continue as it began: resume it on the machine and with the cosim-opt, "
                    "scikit-learn and pymoo versions it was started with, or start a new run")
            self._remember(p.designs, predicted)
        surrogate.evaluations = self.told
        surrogate.order_ties(True)
        if recorded_from is None:
            self.store.set_stable_ties_from(stable_from)
        stored = {_key(e.x) for e in self.told}
        resend = [x for p in proposals for x in p.designs if _key(x) not in stored]
        return surrogate, resend

    def _remember(self, X: np.ndarray, predicted: np.ndarray | None) -> None:
        if predicted is not None:
            self.predicted.update((_key(x), f) for x, f in zip(X, predicted))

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
        self.surrogate.evaluations = self.told
        X, predicted = self.surrogate.propose(int(min(room, left)), pending)
        if len(X) == 0:
            return X
        self._remember(X, predicted)
        state = None
        if time.perf_counter() - self.state_saved >= self.state_every_s:
            state, self.state_saved = self.surrogate.state(), time.perf_counter()
        # recorded before the designs go out: a resume replays it
        self.store.add_proposal(Proposal(self.surrogate.round, len(self.told), pending, X), state)
        return X

    def on_result(self, index: int, e: Evaluation) -> None:
        t0 = time.perf_counter()
        try:
            self.flight.pop(index, None)
            responses, e = e.responses, dataclasses.replace(e, responses=None)
            self.store.add_evaluation(len(self.history) + 1, e)
            if responses is not None and e.feasible:  # the report's, should it stay on the front
                self.store.add_responses(e.x, responses, self.outputs)
            self.told.append(minimised(self.study, [e])[0])
            self.simulated += 1
            if len(self.told) - self.recorded >= self.q:
                self.record()
        finally:
            self.own += time.perf_counter() - t0

    # -- generation records --------------------------------------------------------------
    def record(self, upto: int | None = None) -> None:
        """A generation record of the evaluations told since the last, up to `upto` (the loop's, for rounds)."""
        told = self.told[:upto]
        batch = told[self.recorded:]
        if not batch:
            return
        front = feasible_front(told)
        front_F = np.array([told[i].f for i in front]).reshape(-1, len(self.study.objectives))
        record, self.scale = generation_record(self.study, self.store, self.scale, len(self.history) + 1, len(told),
                                               sum(not succeeded(e) for e in batch),
                                               self.elapsed_before + time.perf_counter() - self.start, front_F,
                                               self._model_error(batch))
        self.recorded = len(told)
        front_X = np.array([told[i].x for i in front])
        self.store.keep_responses(front_X.reshape(-1, len(self.study.design_variables)))  # the front's only
        self.history.append(record)
        self.store.save_generation(record, np.empty((0, len(self.study.design_variables))), None)
        if self.on_generation is not None:
            self.on_generation(record, self.settings)
        if not any(succeeded(e) for e in told) and len(told) >= self.settings.initial_designs:
            raise AllDesignsFailed(f"every one of the {len(told)} designs simulated so far failed, so the "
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
    """Run (or continue) the asynchronous surrogate on the study (loop.optimise's contract)."""
    t0 = time.perf_counter()
    with one_blas_thread():
        driver = _Driver(study, settings, store, on_generation, state_every_s,
                         rounds=getattr(runner, "stream", None) is None)
        stream(runner, driver.propose, driver.on_result, driver.q, keep_responses=True)
        driver.record()  # what arrived after the last full generation
    seconds = time.perf_counter() - t0
    return Result(result_set(study, store, settings.pop_size), driver.history, driver.rule.converged(driver.history),
                  seconds, seconds - driver.own, driver.simulated)

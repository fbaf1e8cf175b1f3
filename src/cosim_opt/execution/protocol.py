"""The seam between what asks for designs to be evaluated and what evaluates them.

A `Runner` turns a batch of design vectors into Evaluations, reporting each one through
`on_result(index, evaluation)` the moment it is done (in any order), and calling `settle()`
whenever it is about to block waiting for more (every result that has arrived handed on): the
caller then stores what it has been handed in one transaction. An `EvaluationJournal` is what
remembers evaluations (the run store); `evaluate_missing` serves a batch from it, simulating
only what it does not hold, its results committed in groups (`Arrivals`) that lose none that
had arrived when the head node blocked again.
`Runner.responses` simulates designs again for the report's time responses (`design_responses`).

`stream(runner, propose, on_result)` keeps workers busy without rounds: the runner asks
`propose(room)` for more designs whenever it has room for them (a worker free, or about to
be), so a model-based optimiser proposes while the workers simulate. A runner that streams
(local processes, Dask) says so with a `stream` method; the serial one is driven in batches.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Literal, Protocol, Sequence

import numpy as np

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

OnResult = Callable[[int, Evaluation], None]
# called by a runner that is about to block waiting for results, having handed every result that
# has arrived to on_result: what it was handed can be committed now, in one transaction
Settle = Callable[[], None]
# load case -> the samples of the outputs its objectives and constraints read (Evaluator.outputs_of),
# one row per output, float64 as simulated
DesignResponses = dict[str, np.ndarray]
OnResponses = Callable[[int, "DesignResponses | None"], None]
# room -> the designs to start now (rows; none: nothing now, and the stream ends once nothing is in flight)
Propose = Callable[[int], np.ndarray]
# what a worker does with a design: Runner.evaluate, .responses, or evaluate keeping the responses (stream)
Job = Literal["evaluate", "responses", "evaluate_responses"]


class Runner(Protocol):
    """Evaluates designs somewhere: this process, local workers, a cluster."""

    name: str  # shown in the progress line: serial, processes, dask

    @property
    def live_workers(self) -> int:
        """Workers able to take a design now (1 for the serial runner)."""
        ...

    @property
    def loop_info(self) -> dict[str, Any]:
        """Which co-simulation loop simulates, and why (fmi.loop_info.loop_info_for)."""
        ...

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        """Evaluate every row of X, calling on_result(row, evaluation) once for each, as it finishes,
        and settle() (when given) each time before it blocks waiting for results: whatever arrived
        while it was busy is handed on first. A runner that never blocks (the serial one: it
        simulates itself) need not call it; the caller commits at least every Arrivals.WITHIN_S."""
        ...

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        """Simulate every row of X again for its time responses, calling on_result(row, design_responses
        or None if it failed) once for each, as it finishes."""
        ...

    def close(self) -> None:
        ...


class Streaming(Protocol):
    """A runner that takes designs as they are proposed (execution.local.ProcessRunner)."""

    def stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False,
               settle: Settle | None = None) -> None:
        """Ask propose(room) whenever it has room, start what it returns at once, and call
        on_result(n, evaluation) for the n-th design it was given (counting from 0, over the
        whole stream) as each finishes; return when propose gives none and none is in flight.
        keep_responses: each Evaluation with its outputs' samples (Evaluation.responses).
        settle: as Runner.evaluate's, before it blocks (and before it asks propose)."""
        ...


def stream(runner: Runner, propose: Propose, on_result: OnResult, batch: int, keep_responses: bool = False,
           settle: Settle | None = None) -> None:
    """Evaluate what `propose` gives until it gives nothing with nothing in flight: through the
    runner's own `stream` when it has one (keep_responses passed on); else in blocking batches of
    `propose(batch)` (the serial runner: each proposal sees every design before it
    evaluated; no responses kept, the report simulates them). settle: as Runner.evaluate's, and
    after each batch."""
    own = getattr(runner, "stream", None)
    if own is not None:
        own(propose, on_result, keep_responses, settle)
        return
    given = 0
    while len(X := np.asarray(propose(batch), dtype=float)):
        start = given
        given += len(X)
        runner.evaluate(X, lambda i, e: on_result(start + i, e), settle)
        if settle is not None:
            settle()


class EvaluationJournal(Protocol):
    """Where evaluations are kept as they arrive (the run store)."""

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        """Row index of X -> its stored Evaluation, for the rows evaluated before."""
        ...

    def add_evaluations(self, generation: int, evaluations: Sequence[Evaluation]) -> None:
        """The evaluations, in their order, in one transaction."""
        ...


class Arrivals:
    """The results a runner has handed on and the journal does not hold yet, committed in one
    transaction when the runner settles (it is about to block: nothing else in hand), when
    MOST of them wait, WITHIN_S after the first that arrived since the runner last settled or
    after the last commit (a runner that never blocks: the serial one loses at most that much
    of its simulations to a kill; the time a runner spends blocked does not count), and when
    the batch ends, however it ends (`settle` in a finally). So a SIGKILL loses no result that
    had arrived before the head node blocked again."""

    MOST = 500
    WITHIN_S = 0.1

    def __init__(self, write: Callable[[list[Evaluation]], None]) -> None:
        self.write = write  # one group, in one transaction
        self.waiting: list[Evaluation] = []
        self._since: float | None = time.monotonic()  # None: the runner has settled since

    def add(self, evaluation: Evaluation) -> None:
        now = time.monotonic()
        if self._since is None:  # the first result after the runner blocked
            self._since = now
        self.waiting.append(evaluation)
        if len(self.waiting) >= self.MOST or now - self._since >= self.WITHIN_S:
            self._commit()
            self._since = now

    def settle(self) -> None:
        """The runner's: it is about to block (or done)."""
        self._commit()
        self._since = None

    def _commit(self) -> None:
        if self.waiting:
            group, self.waiting = self.waiting, []  # not written twice if the write fails
            self.write(group)


def evaluate_missing(journal: EvaluationJournal, runner: Runner, X: np.ndarray,
                     generation: int) -> tuple[list[Evaluation], int]:
    """X's Evaluations, in order: those the journal holds from it, the others from `runner`,
    added to the journal in groups as they arrive (Arrivals: a killed process loses none that
    had arrived when it blocked again); and how many were simulated."""
    evaluations: list[Evaluation | None] = [None] * len(X)
    for i, e in journal.known(X).items():
        evaluations[i] = e
    missing = [i for i, e in enumerate(evaluations) if e is None]
    arrivals = Arrivals(lambda group: journal.add_evaluations(generation, group))

    def on_result(j: int, e: Evaluation) -> None:
        evaluations[missing[j]] = e
        arrivals.add(e)

    if missing:
        try:
            runner.evaluate(X[missing], on_result, arrivals.settle)
        finally:
            arrivals.settle()
    done = [e for e in evaluations if e is not None]
    if len(done) != len(X):
        raise RuntimeError(f"the {runner.name} runner left {len(X) - len(done)} of {len(X)} designs unevaluated")
    return done, len(missing)


def simulated_responses(evaluator: Evaluator, x: np.ndarray) -> DesignResponses:
    """x's time responses in every load case; raises as Evaluator.response does."""
    responses = {}
    for case in evaluator.cases:
        response = evaluator.response(x, evaluator.outputs_of(case.name), case.name)
        rows = np.empty((len(response.outputs), len(response.times)))
        for i, samples in enumerate(response.outputs.values()):
            rows[i] = samples
        responses[case.name] = rows
    return responses


def design_responses(evaluator: Evaluator, x: np.ndarray) -> DesignResponses | None:
    """simulated_responses, None if a simulation fails (an FMU's own crash too: a worker goes on,
    the caller decides what a missing response costs)."""
    try:
        return simulated_responses(evaluator, x)
    except Exception:
        return None


def lost(study: Study, x: np.ndarray, status: str, error: str, seconds: float, worker: str) -> Evaluation:
    """The Evaluation of a design whose simulation never reported back."""
    return Evaluation.failure(x, len(study.objectives), len(study.constraints), status, error, seconds, worker)


def run_job(job: Job, evaluator: Evaluator, x: np.ndarray, worker: str) -> Evaluation | DesignResponses | None:
    """A worker's answer for design x: its Evaluation, or its time responses."""
    if job == "responses":
        return design_responses(evaluator, x)
    return evaluator.evaluate(x, worker, keep_responses=job == "evaluate_responses")


def lost_result(job: Job, study: Study, x: np.ndarray, status: str, error: str, seconds: float,
                worker: str) -> Evaluation | None:
    """The answer for a design whose simulation never reported back (no responses: None)."""
    return lost(study, x, status, error, seconds, worker) if job != "responses" else None

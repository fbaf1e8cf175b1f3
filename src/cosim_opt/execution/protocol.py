"""The seam between what asks for designs to be evaluated and what evaluates them.

A `Runner` turns a batch of design vectors into Evaluations, reporting each one through
`on_result(index, evaluation)` the moment it is done (in any order), so that it can be
stored at once. An `EvaluationJournal` is what remembers evaluations (the run store);
`evaluate_missing` serves a batch from it, simulating only what it does not hold.
`Runner.responses` simulates designs again for the report's time responses (`design_responses`).

`stream(runner, propose, on_result)` keeps workers busy without rounds: the runner asks
`propose(room)` for more designs whenever it has room for them (a worker free, or about to
be), so a model-based optimiser proposes while the workers simulate. A runner that streams
(local processes) says so with a `stream` method; the others are driven in batches.
"""
from __future__ import annotations

from typing import Any, Callable, Literal, Protocol

import numpy as np

from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import Study

OnResult = Callable[[int, Evaluation], None]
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

    def evaluate(self, X: np.ndarray, on_result: OnResult) -> None:
        """Evaluate every row of X, calling on_result(row, evaluation) once for each, as it finishes."""
        ...

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        """Simulate every row of X again for its time responses, calling on_result(row, design_responses
        or None if it failed) once for each, as it finishes."""
        ...

    def close(self) -> None:
        ...


class Streaming(Protocol):
    """A runner that takes designs as they are proposed (execution.local.ProcessRunner)."""

    def stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False) -> None:
        """Ask propose(room) whenever it has room, start what it returns at once, and call
        on_result(n, evaluation) for the n-th design it was given (counting from 0, over the
        whole stream) as each finishes; return when propose gives none and none is in flight.
        keep_responses: each Evaluation with its outputs' samples (Evaluation.responses)."""
        ...


def stream(runner: Runner, propose: Propose, on_result: OnResult, batch: int, keep_responses: bool = False) -> None:
    """Evaluate what `propose` gives until it gives nothing with nothing in flight: through the
    runner's own `stream` when it has one (keep_responses passed on); else in blocking batches of
    `propose(batch)` (the serial and Dask runners: each proposal sees every design before it
    evaluated; no responses kept, the report simulates them)."""
    own = getattr(runner, "stream", None)
    if own is not None:
        own(propose, on_result, keep_responses)
        return
    given = 0
    while len(X := np.asarray(propose(batch), dtype=float)):
        start = given
        given += len(X)
        runner.evaluate(X, lambda i, e: on_result(start + i, e))


class EvaluationJournal(Protocol):
    """Where evaluations are kept the moment they arrive (the run store)."""

    def known(self, X: np.ndarray) -> dict[int, Evaluation]:
        """Row index of X -> its stored Evaluation, for the rows evaluated before."""
        ...

    def add_evaluation(self, generation: int, evaluation: Evaluation) -> None:
        ...


def evaluate_missing(journal: EvaluationJournal, runner: Runner, X: np.ndarray,
                     generation: int) -> tuple[list[Evaluation], int]:
    """X's Evaluations, in order: those the journal holds from it, the others from `runner`, each
    added to the journal the moment it arrives (a killed process loses none); and how many
    were simulated."""
    evaluations: list[Evaluation | None] = [None] * len(X)
    for i, e in journal.known(X).items():
        evaluations[i] = e
    missing = [i for i, e in enumerate(evaluations) if e is None]

    def on_result(j: int, e: Evaluation) -> None:
        evaluations[missing[j]] = e
        journal.add_evaluation(generation, e)

    if missing:
        runner.evaluate(X[missing], on_result)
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

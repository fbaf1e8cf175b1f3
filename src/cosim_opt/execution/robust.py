"""A robust study's runner: each design is its samples' simulations (problem.uncertainty), run on
any runner like designs, each stored the moment it completes; a design is told once its samples
are all in, as their statistics (problem.statistics).

`RobustRunner(inner, study, journal)` satisfies protocol.Runner (and streams when `inner`
does): `evaluate(X, on_result)` expands each design into its rows [x..., s], serves from the
samples journal the samples it holds (a killed run simulates no finished sample twice), sends
the others to `inner`, and calls on_result(design, its summary) when the design's last sample
arrives. Every campaign gets a robust study's runner from `robust_runner`.
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from cosim_opt.execution.protocol import OnResponses, OnResult, Propose, Runner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.statistics import summarise
from cosim_opt.problem.study import Study
from cosim_opt.problem.uncertainty import sample_rows


class SamplesJournal(Protocol):
    """Where each sample's evaluation is kept the moment it arrives (campaigns.samples)."""

    def known_samples(self, X: np.ndarray, samples: int) -> dict[tuple[int, int], Evaluation]:
        """(row of X, sample) -> the sample's stored Evaluation (its x the row [x..., s])."""
        ...

    def add_sample(self, evaluation: Evaluation) -> None:
        """One sample's Evaluation, its x the row [x..., s]."""
        ...


class MemorySamples:
    """A samples journal in memory (a runner outside a run directory)."""

    def __init__(self) -> None:
        self.rows: dict[bytes, Evaluation] = {}

    def known_samples(self, X: np.ndarray, samples: int) -> dict[tuple[int, int], Evaluation]:
        rows = sample_rows(X, samples)
        return {(j // samples, j % samples): self.rows[row.tobytes()] for j, row in enumerate(rows)
                if row.tobytes() in self.rows}

    def add_sample(self, evaluation: Evaluation) -> None:
        self.rows[np.asarray(evaluation.x, dtype=float).tobytes()] = evaluation


class RobustRunner:
    """Runs a robust study's designs as their samples on `inner` (see the module's docstring)."""

    def __init__(self, inner: Runner, study: Study, journal: SamplesJournal | None = None) -> None:
        assert study.robust is not None
        self.inner, self.study, self.samples = inner, study, study.robust.samples
        self.journal: SamplesJournal = journal if journal is not None else MemorySamples()
        self.name = inner.name
        self.simulated = 0  # samples simulated (not served from the journal)
        if hasattr(inner, "stream"):
            self.stream = self._stream

    @property
    def live_workers(self) -> int:
        return self.inner.live_workers

    @property
    def loop_info(self) -> dict[str, Any]:
        return self.inner.loop_info

    def evaluate(self, X: np.ndarray, on_result: OnResult) -> None:
        gather = _Gathering(self, on_result)
        rows = gather.add(np.asarray(X, dtype=float))
        if rows:
            self.inner.evaluate(np.array(rows), gather.arrived)

    def _stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False) -> None:
        """Designs as `propose` gives them, their samples streamed to the inner runner (no
        responses kept: a robust design's responses are the report's nominal simulation)."""
        gather = _Gathering(self, on_result)
        queue: list[np.ndarray] = []

        def more(room: int) -> np.ndarray:
            while len(queue) < room:
                X = np.asarray(propose(max(1, -(-(room - len(queue)) // self.samples))), dtype=float)
                if not len(X):
                    break
                queue.extend(gather.add(X))
            rows, queue[:] = queue[:room], queue[room:]
            return np.array(rows) if rows else np.empty((0, len(self.study.design_variables) + 1))

        getattr(self.inner, "stream")(more, gather.arrived, False)

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        """The designs' time responses in the nominal world (no parameter scattered, the study's seeds)."""
        self.inner.responses(X, on_result)

    def close(self) -> None:
        self.inner.close()


class _Gathering:
    """The samples of the designs given so far, until each design's are all in."""

    def __init__(self, runner: RobustRunner, on_result: OnResult) -> None:
        self.runner, self.on_result = runner, on_result
        self.designs: list[np.ndarray] = []
        self.found: list[dict[int, Evaluation]] = []
        self.sent: list[tuple[int, int]] = []  # (design, sample) of each row sent to the inner runner

    def add(self, X: np.ndarray) -> list[np.ndarray]:
        """Take designs (numbered on from those before); the rows their samples still need."""
        n, first = self.runner.samples, len(self.designs)
        known: dict[int, dict[int, Evaluation]] = {}  # by design: a resumed generation's are many
        for (j, s), e in self.runner.journal.known_samples(X, n).items():
            known.setdefault(j, {})[s] = e
        rows = []
        for i, x in enumerate(X):
            self.designs.append(x)
            self.found.append(known.get(i, {}))
            missing = [s for s in range(n) if s not in self.found[-1]]
            self.sent += [(first + i, s) for s in missing]
            rows += [np.append(x, float(s)) for s in missing]
        for i in range(first, len(self.designs)):
            self._told_if_complete(i)
        return rows

    def arrived(self, j: int, evaluation: Evaluation) -> None:
        design, sample = self.sent[j]
        self.runner.journal.add_sample(evaluation)
        self.runner.simulated += 1
        self.found[design][sample] = evaluation
        self._told_if_complete(design)

    def _told_if_complete(self, i: int) -> None:
        n = self.runner.samples
        if len(self.found[i]) == n:
            evaluations = [self.found[i][s] for s in range(n)]
            self.found[i] = {}  # told once; its samples are in the journal
            self.on_result(i, summarise(self.runner.study, self.designs[i], evaluations))


def robust_runner(runner: Runner, study: Study, journal: SamplesJournal | None = None) -> Runner:
    """The runner a campaign uses: `runner` itself, or for a robust study a RobustRunner on it."""
    return runner if study.robust is None else RobustRunner(runner, study, journal)


def sampled(evaluator: Evaluator, x: np.ndarray, fixed: dict[str, float] | None = None,
            journal: SamplesJournal | None = None, keep: bool = True) -> tuple[Evaluation, list[Evaluation]]:
    """Design x's statistics and each of its samples' Evaluation, simulated in this process (those
    `journal` holds served from it, the others added to it if `keep`); `fixed` over the study's fixed parameters."""
    study = evaluator.study
    assert study.robust is not None
    n = study.robust.samples
    known = journal.known_samples(np.asarray(x, dtype=float)[None, :], n) if journal is not None else {}
    samples = []
    for s in range(n):
        e = known.get((0, s))
        if e is None:
            e = evaluator.evaluate(np.append(x, float(s)), "main", fixed)
            if journal is not None and keep:
                journal.add_sample(e)
        samples.append(e)
    return summarise(study, x, samples), samples

"""A robust study's runner: each design is its samples' simulations (problem.uncertainty), run on
any runner like designs, each stored the moment it completes; a design is told once its samples
are all in, as their statistics (problem.statistics).

`RobustRunner(inner, study, journal)` satisfies protocol.Runner (and streams when `inner`
does): `evaluate(X, on_result)` expands each design into its rows [x..., s], serves from the
samples journal the samples it holds (a killed run simulates no finished sample twice), sends
the others to `inner`, and calls on_result(design, its summary) when the design's last sample
arrives. Every campaign gets a robust study's runner from `robust_runner`.

`responses(X, on_result)` gives each design's time responses over its samples as their band
(problem.statistics.response_band): per load case, one row per (band row, output), the medians
first, then the 5 % and the 95 % percentiles (`band_names` names them). The samples' responses
are reduced as each design's last arrives, a few designs at a time: at most BAND_ROWS_AT_ONCE
sample responses are held (the paper's 32 samples x 4 outputs x 451 times: 3.7 MB).
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from cosim_opt.execution.protocol import Arrivals, DesignResponses, OnResponses, OnResult, Propose, Runner, \
    Settle, simulated_responses
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.statistics import BAND, response_band, summarise
from cosim_opt.problem.study import Study
from cosim_opt.problem.uncertainty import sample_rows

BAND_ROWS_AT_ONCE = 256  # sample rows whose responses are simulated (and held) together

class SamplesJournal(Protocol):
    """Where each sample's evaluation is kept the moment it arrives (campaigns.samples)."""

    def known_samples(self, X: np.ndarray, samples: int) -> dict[tuple[int, int], Evaluation]:
        """(row of X, sample) -> the sample's stored Evaluation (its x the row [x..., s])."""
        ...

    def add_samples(self, evaluations: list[Evaluation]) -> None:
        """Samples' Evaluations (each x the row [x..., s]), in one transaction."""
        ...


class MemorySamples:
    """A samples journal in memory (a runner outside a run directory)."""

    def __init__(self) -> None:
        self.rows: dict[bytes, Evaluation] = {}

    def known_samples(self, X: np.ndarray, samples: int) -> dict[tuple[int, int], Evaluation]:
        rows = sample_rows(X, samples)
        return {(j // samples, j % samples): self.rows[row.tobytes()] for j, row in enumerate(rows)
                if row.tobytes() in self.rows}

    def add_samples(self, evaluations: list[Evaluation]) -> None:
        for e in evaluations:
            self.rows[np.asarray(e.x, dtype=float).tobytes()] = e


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

    def evaluate(self, X: np.ndarray, on_result: OnResult, settle: Settle | None = None) -> None:
        gather = _Gathering(self, on_result, settle)
        rows = gather.add(np.asarray(X, dtype=float))
        try:
            if rows:
                self.inner.evaluate(np.array(rows), gather.arrived, gather.settle)
        finally:
            gather.arrivals.settle()

    def _stream(self, propose: Propose, on_result: OnResult, keep_responses: bool = False,
                settle: Settle | None = None) -> None:
        """Designs as `propose` gives them, their samples streamed to the inner runner (no
        responses kept: a robust design's responses are the report's nominal simulation)."""
        gather = _Gathering(self, on_result, settle)
        queue: list[np.ndarray] = []

        def more(room: int) -> np.ndarray:
            while len(queue) < room:
                X = np.asarray(propose(max(1, -(-(room - len(queue)) // self.samples))), dtype=float)
                if not len(X):
                    break
                queue.extend(gather.add(X))
            rows, queue[:] = queue[:room], queue[room:]
            return np.array(rows) if rows else np.empty((0, len(self.study.design_variables) + 1))

        try:  # gather.settle: the samples that arrived are committed before the inner runner blocks
            getattr(self.inner, "stream")(more, gather.arrived, False, gather.settle)
        finally:
            gather.arrivals.settle()

    def responses(self, X: np.ndarray, on_result: OnResponses) -> None:
        """Each design's band over its samples (see the module's docstring), None if a sample fails."""
        X = np.asarray(X, dtype=float).reshape(len(X), -1)
        per_batch = max(1, BAND_ROWS_AT_ONCE // self.samples)
        for start in range(0, len(X), per_batch):
            self._bands(X[start:start + per_batch], start, on_result)

    def _bands(self, X: np.ndarray, first: int, on_result: OnResponses) -> None:
        """The bands of designs X, numbered from `first`."""
        n = self.samples
        held: list[list[DesignResponses | None]] = [[] for _ in X]

        def arrived(j: int, responses: DesignResponses | None) -> None:
            design = j // n
            held[design].append(responses)
            if len(held[design]) == n:
                samples, held[design] = held[design], []
                on_result(first + design, None if any(r is None for r in samples) else band_of(samples))

        self.inner.responses(sample_rows(X, n), arrived)

    def close(self) -> None:
        self.inner.close()


class _Gathering:
    """The samples of the designs given so far, until each design's are all in. The samples that
    arrive go to the journal in groups (protocol.Arrivals: committed before the runner blocks,
    before a design they complete is told, and at the end), so a kill loses none that had
    arrived, and a design is never stored without its samples."""

    def __init__(self, runner: RobustRunner, on_result: OnResult, settle: Settle | None = None) -> None:
        self.runner, self.on_result, self.outer_settle = runner, on_result, settle
        self.arrivals = Arrivals(runner.journal.add_samples)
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

    def settle(self) -> None:
        """The inner runner is about to block: the samples that arrived first, then the designs."""
        self.arrivals.settle()
        if self.outer_settle is not None:
            self.outer_settle()

    def arrived(self, j: int, evaluation: Evaluation) -> None:
        design, sample = self.sent[j]
        self.arrivals.add(evaluation)
        self.runner.simulated += 1
        self.found[design][sample] = evaluation
        self._told_if_complete(design)

    def _told_if_complete(self, i: int) -> None:
        n = self.runner.samples
        if len(self.found[i]) == n:
            self.arrivals.settle()  # its samples stored before the design can be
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
                journal.add_samples([e])
        samples.append(e)
    return summarise(study, x, samples), samples


def band_names(outputs: list[str]) -> list[str]:
    """The rows of a band's responses (RobustRunner.responses): 'acc (median)', ..., 'acc (q95)'."""
    return [f"{name} ({row})" for row, _ in BAND for name in outputs]


def band_of(samples: list[DesignResponses | None]) -> DesignResponses:
    """The band of one design's samples' responses (load case -> a row per output each)."""
    assert all(r is not None for r in samples)
    cases = samples[0] or {}
    return {case: response_band(np.array([r[case] for r in samples if r is not None])).reshape(
        -1, cases[case].shape[-1]) for case in cases}


def sampled_responses(evaluator: Evaluator, x: np.ndarray) -> DesignResponses:
    """Design x's band, its samples simulated in this process; raises as Evaluator.response does."""
    study = evaluator.study
    assert study.robust is not None
    return band_of([simulated_responses(evaluator, np.append(x, float(s))) for s in range(study.robust.samples)])

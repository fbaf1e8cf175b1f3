"""A robust design's samples reach the journal in groups, and none that arrived is lost.

Each (design, sample) simulation is stored as it completes, but a commit per sample would cost
the head node 32 commits a design: the samples that arrive together go in one transaction
(protocol.Arrivals), before the inner runner blocks, before the design they complete is told,
and when the batch ends however it ends.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim_opt.execution.robust import MemorySamples, RobustRunner
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.records import Evaluation
from fakes import FakeModel, Killed
from test_robust_design import VARIABLES, analytic, robust_study


class CountingSamples(MemorySamples):
    """The in-memory journal, counting its transactions."""

    def __init__(self) -> None:
        super().__init__()
        self.groups: list[int] = []

    def add_samples(self, evaluations: list[Evaluation]) -> None:
        self.groups.append(len(evaluations))
        super().add_samples(evaluations)


class BurstRunner:
    """Simulates sample rows in bursts of `burst`, settling (about to block) after each, as local
    workers do; raises Killed after `kill_after` rows."""

    name = "bursts"
    live_workers = 2
    loop_info: dict = {}

    def __init__(self, evaluator: Evaluator, burst: int, kill_after: int | None = None) -> None:
        self.evaluator, self.burst, self.kill_after = evaluator, burst, kill_after
        self.done = 0

    def evaluate(self, X, on_result, settle=None) -> None:
        for start in range(0, len(X), self.burst):
            for j in range(start, min(start + self.burst, len(X))):
                if self.done == self.kill_after:
                    raise Killed
                on_result(j, self.evaluator.evaluate(X[j], "w"))
                self.done += 1
            if settle is not None:
                settle()

    def close(self) -> None:
        pass


def runner(burst: int, kill_after: int | None = None, journal: CountingSamples | None = None
           ) -> tuple[RobustRunner, CountingSamples]:
    study = robust_study(8)
    journal = journal or CountingSamples()
    inner = BurstRunner(Evaluator(study, FakeModel(VARIABLES, analytic)), burst, kill_after)
    return RobustRunner(inner, study, journal), journal


def test_samples_that_arrive_together_are_stored_in_one_transaction():
    robust, journal = runner(burst=8)
    told: list[int] = []
    settled: list[int] = []
    robust.evaluate(np.array([[0.1], [0.2], [0.3], [0.4]]), lambda i, e: told.append(i),
                    lambda: settled.append(len(journal.rows)))
    assert sorted(told) == [0, 1, 2, 3] and len(journal.rows) == 32
    assert len(journal.groups) <= 4 and sum(journal.groups) == 32  # a commit a design at most, not one a sample
    assert settled and all(n % 8 == 0 for n in settled)  # the outer settle sees every arrived sample stored


def test_a_design_is_told_only_once_its_samples_are_stored():
    robust, journal = runner(burst=3)
    stored_when_told: list[int] = []
    robust.evaluate(np.array([[0.1], [0.2]]), lambda i, e: stored_when_told.append(len(journal.rows)))
    assert stored_when_told == [8, 16]


def test_a_kill_between_arrivals_loses_no_sample_that_arrived_and_the_resume_simulates_only_the_rest():
    robust, journal = runner(burst=5, kill_after=13)
    with pytest.raises(Killed):
        robust.evaluate(np.array([[0.1], [0.2]]), lambda i, e: None)
    assert len(journal.rows) == 13  # the 3 after the last settle too: stored as the batch ended
    resumed, _ = runner(burst=5, journal=journal)
    told: dict[int, Evaluation] = {}
    resumed.evaluate(np.array([[0.1], [0.2]]), told.__setitem__)
    assert resumed.simulated == 3 and sorted(told) == [0, 1]
    fresh, _ = runner(burst=5)
    again: dict[int, Evaluation] = {}
    fresh.evaluate(np.array([[0.1], [0.2]]), again.__setitem__)
    assert [told[i].f.tolist() for i in (0, 1)] == [again[i].f.tolist() for i in (0, 1)]

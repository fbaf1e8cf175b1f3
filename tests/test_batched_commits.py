"""Grouped commits that lose no finished evaluation: the results a runner has handed on are
stored in one transaction when it is about to block (it settles), every Arrivals.MOST results
or Arrivals.WITHIN_S, and when its batch ends however it ends; a SIGKILL then loses no result
that had arrived before the head node blocked again, and a resume simulates none of them
again. And the run's result kept as it goes (loop.Candidates) is the one the store gives."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import sqlite3
import subprocess
import sys
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from pymoo.problems import get_problem

from cosim_opt.campaigns.store import RunStore
from cosim_opt.execution import protocol
from cosim_opt.execution.protocol import Arrivals, evaluate_missing
from cosim_opt.optimisers import loop
from cosim_opt.optimisers.loop import optimise, result_set
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import DesignVariable, Study, paper_study
from cosim_opt.problem.objectives import Objective
from fakes import FakeRunner, FakeStore, Killed, killed_after

ZDT1 = get_problem("zdt1", n_var=6)
STUDY = dataclasses.replace(
    paper_study(), design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(6)),
    objectives=(Objective("f0", "y0"), Objective("f1", "y1")))


def evaluation(x: np.ndarray) -> Evaluation:
    return Evaluation(np.array(x, float), np.array([x[0], 1 - x[0]]), "ok", None, 0.0, "fake", np.zeros(0),
                      np.zeros(0))


def stored_count(run_dir: Path) -> int:
    """What another process (a resume after a SIGKILL) would read: committed rows only."""
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db:
        return db.execute("SELECT COUNT(*) FROM evaluations").fetchone()[0]


class BurstRunner:
    """Hands its results on in bursts, settling between them as a runner does before it blocks;
    `then` is called after each settle with the results handed on so far; raises `fail_after`'s
    exception once that many results are handed on."""

    name = "bursts"
    live_workers = 1

    def __init__(self, burst: int, then=None, fail_after: int | None = None) -> None:
        self.burst, self.then, self.fail_after = burst, then, fail_after

    def evaluate(self, X: np.ndarray, on_result, settle=None) -> None:
        handed = 0
        for start in range(0, len(X), self.burst):
            for i in range(start, min(start + self.burst, len(X))):
                if handed == self.fail_after:
                    raise Killed
                on_result(i, evaluation(X[i]))
                handed += 1
            settle()
            if self.then is not None:
                self.then(handed)


@pytest.fixture
def store(tmp_path) -> RunStore:
    run_store = RunStore(tmp_path, create=True)
    yield run_store
    run_store.close()


@pytest.fixture
def transactions(store, monkeypatch) -> list[int]:
    """The number of evaluations in each transaction that writes evaluations."""
    sizes: list[int] = []
    real = RunStore.add_evaluations
    monkeypatch.setattr(RunStore, "add_evaluations", lambda self, generation, evaluations: (
        sizes.append(len(evaluations)), real(self, generation, evaluations))[1])
    return sizes


def test_results_that_arrive_together_are_stored_in_one_transaction_per_group(store, transactions):
    X = np.random.default_rng(1).random((100, 6))
    done, simulated = evaluate_missing(store, BurstRunner(burst=25), X, 1)
    assert simulated == 100 and transactions == [25, 25, 25, 25]  # 4 commits for 100 evaluations
    stored = store.evaluations()
    assert [e.x.tobytes() for e in stored] == [x.tobytes() for x in X]  # in the order they arrived
    assert [e.x.tobytes() for e in done] == [x.tobytes() for x in X]


def test_when_the_runner_settles_everything_it_handed_on_is_committed_for_another_process(store, tmp_path):
    seen: list[tuple[int, int]] = []
    runner = BurstRunner(burst=7, then=lambda handed: seen.append((handed, stored_count(tmp_path))))
    evaluate_missing(store, runner, np.random.default_rng(2).random((30, 6)), 1)
    assert seen == [(7, 7), (14, 14), (21, 21), (28, 28), (30, 30)]


def test_an_exception_between_arrivals_loses_none_of_the_results_that_arrived(store, tmp_path, transactions):
    X = np.random.default_rng(3).random((40, 6))
    with pytest.raises(Killed):
        evaluate_missing(store, BurstRunner(burst=10, fail_after=17), X, 1)
    assert stored_count(tmp_path) == 17 and transactions == [10, 7]  # the 7 unsettled ones on the way out
    done, simulated = evaluate_missing(store, BurstRunner(burst=10), X, 1)
    assert simulated == 40 - 17 and stored_count(tmp_path) == 40  # none of them simulated again


def test_a_runner_that_never_blocks_has_its_results_committed_at_least_every_within_s(store, transactions,
                                                                                     monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(protocol.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(Arrivals, "WITHIN_S", 1.0)  # quarters of it add up exactly

    def serial(X, on_result, settle=None):  # as the serial runner: it simulates, it never settles
        for i, x in enumerate(X):
            clock[0] += Arrivals.WITHIN_S / 4 if i < 8 else Arrivals.WITHIN_S  # 8 fast designs, then slow ones
            on_result(i, evaluation(x))

    runner = FakeRunner(ZDT1)
    monkeypatch.setattr(runner, "evaluate", serial)
    evaluate_missing(store, runner, np.random.default_rng(4).random((11, 6)), 1)
    # every WITHIN_S of simulations while they are fast, each one on its own once they are slow
    assert transactions == [4, 4, 1, 1, 1]


def test_the_time_a_runner_spends_blocked_does_not_split_the_results_that_end_it(store, transactions,
                                                                                 monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(protocol.time, "monotonic", lambda: clock[0])

    def blocking(X, on_result, settle):  # as local processes and Dask: results come in drains, then a wait
        for start in range(0, len(X), 3):
            settle()
            clock[0] += 10 * Arrivals.WITHIN_S  # blocked until the next drain
            for i in range(start, start + 3):
                on_result(i, evaluation(X[i]))

    runner = FakeRunner(ZDT1)
    monkeypatch.setattr(runner, "evaluate", blocking)
    evaluate_missing(store, runner, np.random.default_rng(6).random((9, 6)), 1)
    assert transactions == [3, 3, 3]


def test_at_most_MOST_results_wait_for_a_commit(store, transactions, monkeypatch):
    monkeypatch.setattr(Arrivals, "MOST", 8)
    evaluate_missing(store, BurstRunner(burst=20), np.random.default_rng(5).random((20, 6)), 1)
    assert transactions == [8, 8, 4]


def rows_of(run_dir: Path) -> dict[str, list]:
    """The store's evaluations, generations and population, without the clock's columns."""
    with closing(sqlite3.connect(run_dir / "run.sqlite")) as db:
        return {"evaluations": db.execute("SELECT id, generation, x_key, x, f, g, c, cases, status, error, worker "
                                          "FROM evaluations ORDER BY id").fetchall(),
                "generations": db.execute("SELECT number, evaluations, failed, n_front, hypervolume, best "
                                          "FROM generations ORDER BY number").fetchall(),
                "population": db.execute("SELECT * FROM population ORDER BY generation, position").fetchall()}


def test_grouped_commits_store_byte_for_byte_what_a_commit_per_evaluation_stores(tmp_path, monkeypatch):
    settings = Settings(pop_size=16, generations=6, seed=3)
    fronts = {}
    for label, most in (("one by one", 1), ("grouped", Arrivals.MOST)):
        monkeypatch.setattr(Arrivals, "MOST", most)
        (tmp_path / label).mkdir()
        with closing(RunStore(tmp_path / label, create=True)) as store:
            fronts[label] = optimise(STUDY, FakeRunner(ZDT1), settings, store).front
    assert rows_of(tmp_path / "one by one") == rows_of(tmp_path / "grouped")
    assert [e.x.tobytes() + e.f.tobytes() for e in fronts["one by one"]] == \
        [e.x.tobytes() + e.f.tobytes() for e in fronts["grouped"]]


def same(a: list[Evaluation], b: list[Evaluation]) -> bool:
    return [(e.x.tobytes(), e.f.tobytes(), e.g.tobytes()) for e in a] == \
        [(e.x.tobytes(), e.f.tobytes(), e.g.tobytes()) for e in b]


@pytest.mark.parametrize("reduce_at", [3, loop.Candidates.REDUCE_AT])
def test_the_result_kept_as_the_run_goes_is_the_one_the_store_gives(monkeypatch, reduce_at):
    """Candidates drops dominated designs now and then (reduce_at small: every few generations);
    with failures, infeasible designs, designs met twice and a maximised objective."""
    monkeypatch.setattr(loop.Candidates, "REDUCE_AT", reduce_at)
    study = dataclasses.replace(STUDY, objectives=(Objective("f0", "y0"), Objective("f1", "y1", sense="max")))
    rounded = lambda X: np.round(ZDT1.evaluate(X, return_values_of=["F"]) * [1, -1], 2)  # ties
    store = FakeStore()
    runner = FakeRunner(rounded, broken=lambda x: x[1] > 0.9, constraint=lambda f: f[0] - 0.8)
    result = optimise(study, runner, Settings(pop_size=12, generations=8, seed=2), store)
    assert len(result.front) >= 3 and same(result.front, result_set(study, store, 12))


def test_a_resumed_run_keeps_the_result_of_every_session_stored(monkeypatch):
    monkeypatch.setattr(loop.Candidates, "REDUCE_AT", 3)
    store, settings = FakeStore(), Settings(pop_size=12, generations=8, seed=4)
    with pytest.raises(Killed):
        optimise(STUDY, FakeRunner(ZDT1), settings, store, on_generation=killed_after(4))
    result = optimise(STUDY, FakeRunner(ZDT1), settings, store)
    assert same(result.front, result_set(STUDY, store, 12))


# -- a real run killed between two arrivals ---------------------------------------------------------
KILLED_RUN = """
import json, os, signal, sys
from pathlib import Path
sys.path.insert(0, {benchmarks!r})
from bench_native import study
from cosim_opt.campaigns.optimisation import start
from cosim_opt.execution import local, protocol
from cosim_opt.optimisers.settings import Settings

arrived = [0]
real_add, real_wait = protocol.Arrivals.add, local.wait

def add(self, evaluation):  # on_result's own work: it has returned once this returns
    real_add(self, evaluation)
    arrived[0] += 1

def wait(handles, timeout=None):
    if timeout != 0 and arrived[0] >= {kill_after}:  # the head node is about to block: killed right here
        Path({note!r}).write_text(json.dumps(arrived[0]))
        os.kill(os.getpid(), signal.SIGKILL)
    return real_wait(handles, timeout)

if __name__ == "__main__":  # the workers import this script again
    protocol.Arrivals.add, local.wait = add, wait
    start(study(), {fmu!r}, Settings(pop_size=20, generations=6, seed=7), {out!r}, workers=2)
"""


@pytest.mark.slow
def test_a_run_killed_as_it_blocks_keeps_every_result_that_had_arrived_and_resumes_without_them(
        halfcar_native_fmu, tmp_path):
    from bench_native import study  # the script's study (benchmarks/ is on the path)
    from cosim_opt.campaigns.optimisation import resume, start
    out, note = tmp_path / "killed", tmp_path / "arrived.json"
    script = tmp_path / "killed_run.py"
    script.write_text(KILLED_RUN.format(benchmarks=str(BENCHMARKS), kill_after=37, note=str(note),
                                        fmu=str(halfcar_native_fmu), out=str(out)))
    process = subprocess.Popen([sys.executable, str(script)], stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        _, stderr = process.communicate(timeout=300)
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)  # its workers, should any outlive it
        except ProcessLookupError:
            pass
    assert process.returncode == -signal.SIGKILL, stderr[-2000:]
    arrived = json.loads(note.read_text())
    assert arrived >= 37
    assert stored_count(out) == arrived  # every result that had arrived is committed, before the block
    outcome = resume(out, workers=0)
    assert outcome.result.simulated == 120 - arrived  # none of them simulated again
    with closing(sqlite3.connect(out / "run.sqlite")) as db:
        assert db.execute("SELECT COUNT(*), COUNT(DISTINCT x_key) FROM evaluations").fetchone() == (120, 120)
    whole = start(study(), halfcar_native_fmu, Settings(pop_size=20, generations=6, seed=7), tmp_path / "whole",
                  workers=0)
    assert (out / "pareto.csv").read_bytes() == (whole.run_dir / "pareto.csv").read_bytes()


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))


# -- what the head node does per result, made cheaper: the same answers ---------------------------
WIRED = [
    Evaluation(np.array([0.1, -0.0, 5e-324, 1e300]), np.array([1.5, np.nextafter(2.0, 3.0)]), "ok", None, 0.25,
               "pid 7", np.array([-0.5]), np.array([3.25]), {"a": {"J1": 1.5}}),
    Evaluation.failure(np.array([1.0, 2.0]), 2, 1, "timeout", "no result after 1 s", 1.0, "pid 8"),
    Evaluation(np.array([1.0]), np.array([np.inf, np.nan]), "ok", None, 0.0, "w", responses={"a": np.ones((2, 3))}),
]


@pytest.mark.parametrize("e", WIRED)
def test_an_evaluation_crosses_the_pipe_bit_for_bit(e):
    import pickle
    from cosim_opt.execution.local import from_wire, to_wire
    back = from_wire(pickle.loads(pickle.dumps(to_wire(e))))
    for name in ("x", "f", "g", "c"):
        assert getattr(back, name).tobytes() == getattr(e, name).tobytes()
        assert getattr(back, name).flags.writeable
    assert (back.status, back.error, back.seconds, back.worker, back.cases, back.fmi) == \
        (e.status, e.error, e.seconds, e.worker, e.cases, e.fmi)
    assert (back.responses is None) == (e.responses is None)
    assert from_wire(to_wire({"case": np.ones(2)}))["case"].tolist() == [1.0, 1.0]  # responses pass as they are


def test_succeeded_and_feasible_say_what_numpy_says():
    from cosim_opt.optimisers.pareto import feasible, succeeded
    values = [0.0, -1.0, 1.0, np.nan, np.inf, -np.inf, -0.0, 1e-320]
    rng = np.random.default_rng(9)
    for _ in range(300):
        f, g = rng.choice(values, rng.integers(1, 4)), rng.choice(values, rng.integers(0, 3))
        e = Evaluation(np.zeros(1), f, rng.choice(["ok", "failed"]), None, 0.0, "", g, g)
        expected = e.ok and bool(np.isfinite(f).all()) and bool(np.isfinite(g).all())
        assert succeeded(e) == expected
        assert feasible(e) == (expected and bool(np.all(g <= 0)))


@pytest.mark.slow
def test_the_dask_runner_hands_on_a_finished_task_s_results_together(halfcar_native_fmu, store, transactions):
    from bench_native import designs, study
    from processes import local_cluster
    with local_cluster(2) as cluster:
        from cosim_opt.execution.cluster import DaskRunner
        runner = DaskRunner(study(), halfcar_native_fmu, cluster.scheduler_address, batch_size=3)
        try:
            done, simulated = evaluate_missing(store, runner, designs(12), 1)
        finally:
            runner.close()
    assert simulated == 12 and all(e.ok for e in done) and store.evaluation_count() == 12
    assert sum(transactions) == 12 and len(transactions) <= 4  # a commit per task (of 3) at most

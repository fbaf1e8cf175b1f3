"""A Dask task evaluates a chunk of designs: the chunks leave no worker without work, their
answers are the Evaluations one design per task (or this process) gives, a hanging design in a
chunk costs its timeout and only itself, a worker lost mid-chunk costs only that chunk, which is
simulated again, and the Dask runner streams as local workers do."""
from __future__ import annotations

import os
import pickle
import signal
import threading
import time
from dataclasses import fields, replace
from typing import Any

import numpy as np
import pytest

from cosim_opt.execution.chunks import TASK_S, chunk_size, pack, per_task, unpack
from cosim_opt.problem.records import Evaluation, FmiFailure
from native_fmus import build_sleepy_fmu
from processes import local_cluster

HANGS = [0.5, 0.995]  # sleepy_fmi2.c: p = 0.5 with q > 0.99 never returns from its first step


# -- how many designs a task takes (no cluster) ------------------------------------------------
@pytest.mark.parametrize("designs", [1, 7, 120, 1200])
@pytest.mark.parametrize("workers", [1, 8, 32, 128])
@pytest.mark.parametrize("seconds", [None, 1e-4, 3e-3, TASK_S, 2.0])
def test_chunks_leave_no_worker_without_work_and_fast_designs_share_a_task(designs, workers, seconds):
    size = chunk_size(designs, workers, seconds)
    tasks = -(-designs // size)
    assert size >= 1 and tasks >= min(designs, workers)  # every worker gets work while there is any
    if seconds is not None and seconds >= TASK_S:
        assert size == 1  # costly designs one by one: the best balance for times that vary
    elif seconds is not None and size < designs // workers:
        assert size * seconds >= TASK_S  # fast ones: a task long enough for its round trip not to count
    assert per_task(None) == 1


def evaluation(i: int, **changes: Any) -> Evaluation:
    base = Evaluation(np.array([0.1 * i, 0.2]), np.array([i + 0.5, -i / 3]), "ok", None, 0.01 * i, f"pid {i % 2}",
                      np.array([0.25 * i]), np.array([1.5]), {"default": {"f1": i + 0.5, "f2": -i / 3, "g": 0.25 * i},
                                                               "gust": {"f1": 2.0 * i}})
    return replace(base, **changes)


def same(a: Any, b: Any) -> bool:
    """Equal, field by field, array by array (dtype too), NaN as NaN."""
    if isinstance(a, Evaluation):
        return type(b) is Evaluation and all(same(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


def test_a_chunks_answers_packed_by_column_are_the_same_answers():
    failed = Evaluation.failure(np.array([0.3, 0.4]), 2, 1, "failed", "fmi2DoStep returned fmi2Error", 0.2, "pid 1",
                                FmiFailure("fmi2DoStep", "fmi2Error", 0.5, ("a message",)))
    timeout = Evaluation.failure(np.array([0.5, 0.6]), 2, 1, "timeout", "no result after 2 s: the worker was killed")
    answers = [(7, evaluation(1)), (3, failed), (9, evaluation(2)), (4, timeout),
               (5, evaluation(3, responses={"default": np.ones((2, 3))})), (6, evaluation(4, cases={"other": {}})),
               (8, evaluation(5))]
    for chunk in (answers, answers[1:2], [], [(0, {"default": np.zeros((1, 4))}), (1, None)]):
        back = dict(unpack(pickle.loads(pickle.dumps(pack(chunk)))))
        assert back.keys() == dict(chunk).keys()
        assert all(same(answer, back[i]) for i, answer in chunk)


def test_plain_evaluations_travel_by_column_and_one_with_standard_errors_whole():
    """A field the columns do not carry must not be dropped on the wire, nor turn the columns off."""
    import dataclasses

    from cosim_opt.execution.local import from_wire, to_wire
    robust = dataclasses.replace(evaluation(6), f_se=np.array([0.1, 0.2]), c_se=np.array([0.3]))
    columns, rest = pack([(1, evaluation(1)), (2, robust)])
    assert len(columns) and [i for i, _ in rest] == [2]  # the plain one by column, the other as it is
    back = dict(unpack(pickle.loads(pickle.dumps((columns, rest)))))
    assert back[2].f_se.tolist() == [0.1, 0.2] and back[2].c_se.tolist() == [0.3]
    wired = from_wire(pickle.loads(pickle.dumps(to_wire(robust))))
    assert wired.f_se.tolist() == [0.1, 0.2] and wired.c_se.tolist() == [0.3]


# -- on a local cluster --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sleepy(tmp_path_factory):
    """The sleeping C FMU at 0.1 s a design (median) and its study."""
    from cosim_opt.problem.study_file import load_study
    fmu = build_sleepy_fmu(tmp_path_factory.mktemp("sleepy") / "sleepy.fmu", 0.1)
    return fmu, load_study(fmu.with_suffix(".toml"))


@pytest.fixture
def cluster():
    with local_cluster(2) as c:
        yield c


def evaluated(runner: Any, X: Any) -> dict[int, Evaluation]:
    results: dict[int, Evaluation] = {}

    def keep(i: int, e: Evaluation) -> None:
        assert i not in results, f"design {i} came back twice"
        results[i] = e

    runner.evaluate(np.asarray(X, dtype=float), keep)
    return results


def serial(sleepy, X) -> dict[int, Evaluation]:
    from cosim_opt.execution.local import SerialRunner
    fmu, study = sleepy
    runner = SerialRunner(study, fmu)
    try:
        return evaluated(runner, X)
    finally:
        runner.close()


def the_same_outcome(a: Evaluation, b: Evaluation) -> bool:
    """Everything but the time it took and where."""
    return (a.status, a.error, a.cases) == (b.status, b.error, b.cases) and all(
        np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in ("x", "f", "g", "c"))


def dask_runner(sleepy, cluster, **options):
    from cosim_opt.execution.cluster import DaskRunner
    fmu, study = sleepy
    return DaskRunner(study, fmu, cluster.scheduler_address, **options)


def designs(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((n, 2)) * [1.0, 0.9]  # q < 0.99: none hangs


@pytest.mark.slow
def test_chunked_tasks_give_the_evaluations_of_one_design_a_task_and_of_this_process(sleepy, cluster):
    X = designs(24)
    expected = serial(sleepy, X)
    for options in ({}, {"batch_size": 1}, {"batch_size": 7}):
        runner = dask_runner(sleepy, cluster, **options)
        try:
            first, again = evaluated(runner, X), evaluated(runner, X)  # again: chunks sized from the designs' cost
        finally:
            runner.close()
        for results in (first, again):
            assert sorted(results) == list(range(len(X)))
            assert all(the_same_outcome(results[i], expected[i]) for i in expected), options


@pytest.mark.slow
def test_a_hanging_design_in_a_chunk_times_out_alone_and_the_rest_of_its_chunk_comes_back(sleepy, cluster):
    X = np.array([*designs(3), HANGS, *designs(3, seed=1)])
    runner = dask_runner(sleepy, cluster, timeout_s=2.0, batch_size=len(X))  # one chunk: one worker
    try:
        results = evaluated(runner, X)
    finally:
        runner.close()
    hung = results.pop(3)
    assert hung.status == "timeout" and hung.error == "no result after 2 s: the worker was killed"
    assert 2.0 <= hung.seconds < 4.0
    expected = serial(sleepy, np.delete(X, 3, axis=0))
    assert [the_same_outcome(results[i], expected[j]) for j, i in enumerate(sorted(results))] == [True] * 6


def worker_pids(runner: Any) -> dict[str, int]:
    return runner.client.run(os.getpid)


def kill_a_busy_worker(runner: Any, after_s: float) -> None:
    """SIGKILL a Dask worker `after_s` into the first task it runs (its nanny starts another)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        busy = [w for w, tasks in runner.client.processing().items() if tasks]
        if busy:
            time.sleep(after_s)
            os.kill(worker_pids(runner)[busy[0]], signal.SIGKILL)
            return
        time.sleep(0.02)
    pytest.fail("no worker took a task within 60 s")


@pytest.mark.slow
def test_a_worker_lost_mid_chunk_costs_only_that_chunk_which_is_simulated_again(sleepy, cluster):
    X = designs(16, seed=2)
    runner = dask_runner(sleepy, cluster, batch_size=4)  # 4 chunks of 4 designs, ~0.5 s each
    try:
        evaluated(runner, designs(4, seed=3))  # each worker has its simulating child
        results: dict[int, Evaluation] = {}
        thread = threading.Thread(target=lambda: results.update(evaluated(runner, X)))
        thread.start()
        kill_a_busy_worker(runner, 0.3)
        thread.join(120)
        assert not thread.is_alive()
        assert sorted(results) == list(range(len(X)))  # each once
        expected = serial(sleepy, X)
        assert all(the_same_outcome(results[i], expected[i]) for i in expected)
        assert len(evaluated(runner, designs(4))) == 4  # and the run goes on
    finally:
        runner.close()


@pytest.fixture
def cluster_without_retries():
    """A task whose worker dies is not tried again by the scheduler: it fails at once (KilledWorker)."""
    import dask
    pytest.importorskip("distributed")  # its defaults loaded first: leaving the `with` restores them, not nothing
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), local_cluster(2) as c:
        yield c


@pytest.mark.slow
@pytest.mark.parametrize("batch_size", [1, 4])
def test_with_no_retries_a_lost_chunk_is_split_and_a_design_lost_alone_fails_with_its_reason(
        sleepy, cluster_without_retries, batch_size):
    X = designs(8, seed=4)
    runner = dask_runner(sleepy, cluster_without_retries, batch_size=batch_size)
    try:
        evaluated(runner, designs(4, seed=3))
        results: dict[int, Evaluation] = {}
        thread = threading.Thread(target=lambda: results.update(evaluated(runner, X)))
        thread.start()
        kill_a_busy_worker(runner, 0.05)
        thread.join(120)
        assert not thread.is_alive() and sorted(results) == list(range(len(X)))
        lost = {i: e for i, e in results.items() if not e.ok}
        expected = serial(sleepy, X)
        assert all(the_same_outcome(results[i], expected[i]) for i in expected if i not in lost)
        if batch_size == 1:  # the designs its worker held: the one simulating, and the next the scheduler gave it
            assert 1 <= len(lost) <= 2
            assert all(e.status == "failed" and e.error.startswith("the Dask workers died simulating it")
                       for e in lost.values())
        else:  # the chunk's designs again one by one, on the worker left and the new one
            assert not lost
        assert len(evaluated(runner, designs(4))) == 4
    finally:
        runner.close()


@pytest.mark.slow
def test_the_dask_runner_streams_proposing_whenever_results_arrive(sleepy, cluster):
    runner = dask_runner(sleepy, cluster)
    X = designs(12, seed=5)
    asked: list[tuple[int, int]] = []  # (room, designs still in flight) at each proposal
    results: dict[int, Evaluation] = {}
    given = [0]

    def propose(room: int) -> np.ndarray:
        asked.append((room, given[0] - len(results)))
        new = X[given[0]:given[0] + min(room, 2)]
        given[0] += len(new)
        return new

    try:
        runner.stream(propose, results.__setitem__)
    finally:
        runner.close()
    assert sorted(results) == list(range(len(X)))
    assert all(the_same_outcome(results[i], e) for i, e in serial(sleepy, X).items())
    assert all(room > 0 for room, _ in asked)
    assert any(flying > 0 for _, flying in asked[1:]), "it waited for every design before proposing again"

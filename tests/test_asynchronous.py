"""The asynchronous surrogate (optimisers.asynchronous) on an analytic problem (ZDT1) with a
fake runner whose timeline is scripted: designs in flight are believed and never proposed
again, no worker waits while the surrogate has a design to give, a run killed mid-way and
resumed proposes what the uninterrupted run did, and the runners that do not stream are
driven in rounds."""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from pymoo.problems import get_problem

from cosim_opt.errors import CosimOptError
from cosim_opt.execution.protocol import stream
from cosim_opt.optimisers import asynchronous
from cosim_opt.optimisers.settings import Settings
from cosim_opt.optimisers.settings import SurrogateSettings
from cosim_opt.optimisers.surrogate import Surrogate
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, paper_study
from fakes import FakeProposalStore

PROBLEM = get_problem("zdt1", n_var=3)
STUDY = dataclasses.replace(
    paper_study(), design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(3)),
    objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(2)))
SETTINGS = Settings(algorithm="surrogate", max_evaluations=22, initial_designs=8, batch_size=4, seed=5)


CHEAP = dict(inner_generations=8, inner_pop_size=24)  # the inner search is not what is tested here


@pytest.fixture(autouse=True, scope="module")
def cheap_inner_search():
    def new_algorithm(study, settings):
        return Surrogate(*study.bounds(), len(study.objectives), len(study.constraints), settings.seed,
                         SurrogateSettings(batch_size=settings.batch_size, initial_designs=settings.initial_designs,
                                           **CHEAP))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(asynchronous, "new_algorithm", new_algorithm)
        yield


def evaluation(x: np.ndarray) -> Evaluation:
    f = PROBLEM.evaluate(np.asarray(x)[None, :], return_values_of=["F"])[0]
    return Evaluation(np.asarray(x), f, "ok", None, 0.0, "fake", np.zeros(0), np.zeros(0))


class Killed(Exception):
    pass


class ScriptedRunner:
    """`workers` workers on a virtual clock; a design takes duration(x) to simulate (scripted
    from its values, so a resumed run sees the same timeline for the same designs). Whenever a
    worker is free it asks propose(room) at once; it records every ask and when each worker
    was busy. `kill_after`: raise after storing that many results (a kill mid-run)."""

    name = "scripted"
    live_workers = 2

    def __init__(self, workers: int = 2, kill_after: int | None = None, going_on: "ScriptedRunner | None" = None) -> None:
        """going_on: the runner of a killed session, whose timeline this one continues (its clock,
        and its designs in flight finishing when they would have: the same schedule)."""
        self.workers, self.kill_after = workers, kill_after
        self.asks: list[tuple[float, int, int]] = []  # (time, room, designs given)
        self.busy: list[tuple[int, float, float]] = []  # (worker, from, to)
        self.done = 0
        self.clock = going_on.clock if going_on else 0.0
        self.carried = going_on.in_flight if going_on else {}
        self.in_flight: dict[bytes, tuple[float, float]] = {}

    @staticmethod
    def duration(x: np.ndarray) -> float:
        return 1.0 + float(np.modf(np.sum(x) * 7919.0)[0])  # 1-2 time units, a scrambled function of x

    def stream(self, propose, on_result, keep_responses: bool = False, settle=None) -> None:
        given = 0
        running: dict[int, tuple[float, float, int, np.ndarray]] = {}  # worker -> (starts, finishes, index, x)
        while True:
            free = [w for w in range(self.workers) if w not in running]
            if free:
                X = np.asarray(propose(len(free)))
                self.asks.append((self.clock, len(free), len(X)))
                for w, x in zip(free, X):
                    starts, finishes = self.carried.get(x.tobytes(), (self.clock, self.clock + self.duration(x)))
                    running[w] = (starts, finishes, given, x)
                    given += 1
            if not running:
                return
            w = min(running, key=lambda k: running[k][1])
            starts, finishes, index, x = running.pop(w)
            self.busy.append((w, starts, finishes))
            self.clock = finishes
            e = evaluation(x)
            on_result(index, dataclasses.replace(e, responses={"default": e.f[:, None]}) if keep_responses else e)
            self.done += 1
            if self.kill_after is not None and self.done == self.kill_after:
                self.in_flight = {x.tobytes(): (a, b) for a, b, _, x in running.values()}
                raise Killed


def designs(store: FakeProposalStore) -> list[list[float]]:
    return [e.x.tolist() for _, e in store.rows]


@pytest.fixture(scope="module")
def uninterrupted():
    store, runner = FakeProposalStore(), ScriptedRunner()
    result = asynchronous.optimise(STUDY, runner, SETTINGS, store)
    return store, runner, result


def test_the_budget_is_spent_with_every_design_distinct_and_a_generation_every_batch(uninterrupted):
    store, _, result = uninterrupted
    X = np.array(designs(store))
    assert len(X) == 22 and len(np.unique(X, axis=0)) == 22
    assert [g.evaluations for g in store.records] == [4, 8, 12, 16, 20, 22]
    assert len(result.front) > 0 and result.simulated == 22
    # the time responses the workers sent with the evaluations: kept for the front's designs only
    F = np.array([e.f for _, e in store.rows])
    front = [x for x, f in zip(X, F) if not any(np.all(o <= f) and np.any(o < f) for o in F)]
    assert set(store.responses) == {x.tobytes() for x in front}
    assert all(np.array_equal(store.responses[e.x.tobytes()]["default"][:, 0], e.f) for _, e in store.rows
               if e.x.tobytes() in store.responses)


def test_no_design_is_proposed_near_one_in_flight_and_the_pending_are_those_not_yet_told(uninterrupted):
    store, _, _ = uninterrupted
    told = np.array(designs(store))
    proposed: list[np.ndarray] = []
    for p in store.recorded:
        expected_pending = [x for x in proposed if not any(np.array_equal(x, t) for t in told[:p.told])]
        assert np.array_equal(p.pending.reshape(-1, 3), np.array(expected_pending).reshape(-1, 3))
        if len(p.pending):
            gaps = np.sqrt(((p.designs[:, None, :] - p.pending[None, :, :]) ** 2).sum(axis=2))
            assert gaps.min() >= SurrogateSettings().min_distance
        proposed.extend(p.designs)
    assert any(len(p.pending) and p.told >= SETTINGS.initial_designs for p in store.recorded)


def test_no_worker_waits_while_the_surrogate_has_a_design_to_give(uninterrupted):
    _, runner, _ = uninterrupted
    given = sum(n for _, _, n in runner.asks)
    assert given == 22
    # every ask before the budget was spent was answered in full: a free worker got a design at once
    handed = 0
    for _, room, n in runner.asks:
        if handed + room <= 22:
            assert n == room
        handed += n
    # so each worker went from one design to the next without a gap until the last was handed out
    last_start = max(start for _, start, _ in runner.busy)
    for w in range(runner.workers):
        spans = sorted((a, b) for k, a, b in runner.busy if k == w)
        for (_, end), (start, _) in zip(spans, spans[1:]):
            assert start == end or start > last_start


def test_with_designs_pending_a_proposal_differs_from_the_synchronous_one_and_equals_it_without():
    surrogate = Surrogate(np.zeros(3), np.ones(3), 2, 0, seed=2, settings=SurrogateSettings(initial_designs=8, batch_size=3, **CHEAP))
    start, _ = surrogate.propose(8, np.empty((0, 3)))
    synchronous, without, pending = copy.deepcopy(surrogate), copy.deepcopy(surrogate), copy.deepcopy(surrogate)
    for s in (synchronous, without, pending):
        s.evaluations = [evaluation(x) for x in start]
    synchronous.round = 1  # the synchronous rounds: the start was round 0
    X_sync = synchronous.ask(3)
    X_without, _ = without.propose(3, np.empty((0, 3)))
    assert np.array_equal(X_sync, X_without)
    in_flight = X_sync[:2]
    X_pending, predicted = pending.propose(3, in_flight)
    assert not np.array_equal(X_pending, X_sync) and predicted is not None
    gaps = np.sqrt(((X_pending[:, None, :] - in_flight[None, :, :]) ** 2).sum(axis=2))
    assert gaps.min() >= SurrogateSettings().min_distance


@pytest.mark.parametrize("kill_after, every_s", [(11, 0.0), (17, 1e9)])
def test_a_run_killed_mid_way_and_resumed_proposes_what_the_uninterrupted_run_did(uninterrupted, kill_after,
                                                                                    every_s):
    whole, _, _ = uninterrupted
    store, killed = FakeProposalStore(), ScriptedRunner(kill_after=kill_after)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store, state_every_s=every_s)
    assert len(store.rows) == kill_after and asynchronous.applies(SETTINGS, store)
    runner = ScriptedRunner(going_on=killed)
    asynchronous.optimise(STUDY, runner, SETTINGS, store, state_every_s=every_s)
    assert designs(store) == designs(whole)
    assert runner.done == 22 - kill_after  # nothing stored was simulated again
    assert [(p.number, p.told, p.designs.tolist()) for p in store.recorded] == \
        [(p.number, p.told, p.designs.tolist()) for p in whole.recorded]


def test_a_run_stopped_between_an_evaluation_and_its_generation_record_gets_the_record_on_resume(uninterrupted):
    whole, _, _ = uninterrupted
    store, killed = FakeProposalStore(), ScriptedRunner(kill_after=12)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store)
    store.records.pop()  # the record of evaluations 9-12 never written
    asynchronous.optimise(STUDY, ScriptedRunner(going_on=killed), SETTINGS, store)
    assert [g.evaluations for g in store.records] == [g.evaluations for g in whole.records]
    assert designs(store) == designs(whole)


def test_a_saved_state_that_cannot_be_read_is_replayed_from_the_seed(uninterrupted):
    whole, _, _ = uninterrupted
    store, killed = FakeProposalStore(), ScriptedRunner(kill_after=13)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store, state_every_s=0.0)
    store.proposal_state = (store.proposal_state[0], b"garbage")
    asynchronous.optimise(STUDY, ScriptedRunner(going_on=killed), SETTINGS, store)
    assert designs(store) == designs(whole)


def test_a_replay_that_proposes_other_designs_than_recorded_says_it_cannot_continue(uninterrupted):
    store = FakeProposalStore()
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, ScriptedRunner(kill_after=13), SETTINGS, store)
    last = store.recorded[-1]
    store.recorded[-1] = dataclasses.replace(last, designs=last.designs + 1e-9)
    with pytest.raises(CosimOptError, match=f"other designs than proposal {last.number} recorded"):
        asynchronous.optimise(STUDY, ScriptedRunner(), SETTINGS, store)


def test_a_run_recorded_on_another_cpu_resumes_where_the_replay_proposes_designs_an_ulp_off(uninterrupted,
                                                                                           monkeypatch):
    whole, _, _ = uninterrupted
    store, killed = FakeProposalStore(), ScriptedRunner(kill_after=13)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store, state_every_s=0.0)
    store.proposal_state = (store.proposal_state[0], b"written by another scikit-learn")  # replayed from the seed
    propose = Surrogate.propose  # here, each proposal comes out an ulp off what was computed and recorded there

    def an_ulp_off(self, q, pending):
        X, predicted = propose(self, q, pending)
        return np.nextafter(X, np.inf), predicted
    monkeypatch.setattr(Surrogate, "propose", an_ulp_off)
    proposed_there = sum(len(p.designs) for p in store.recorded)
    runner = ScriptedRunner(going_on=killed)
    asynchronous.optimise(STUDY, runner, SETTINGS, store)
    assert runner.done == 22 - 13  # nothing stored simulated again, the designs in flight sent once
    # what was proposed there is what was simulated, its bytes (the later proposals see this CPU's
    # designs, and a model fitted to other last bits may well propose elsewhere)
    assert sorted(designs(store)[:proposed_there]) == sorted(designs(whole)[:proposed_there])
    assert len(store.rows) == len(whole.rows)


class RoundsRunner:
    """A runner that does not stream (as the serial and Dask runners): blocking batches."""

    name = "rounds"
    live_workers = 1

    def __init__(self, fail=lambda x: False) -> None:
        self.batches: list[int] = []
        self.fail = fail

    def evaluate(self, X: np.ndarray, on_result, settle=None) -> None:
        self.batches.append(len(X))
        for i, x in enumerate(X):
            e = evaluation(x)
            if self.fail(x):
                e = Evaluation.failure(x, 2, 0, "failed", "scripted failure", 0.0, "fake")
            on_result(i, e)


def test_a_runner_that_does_not_stream_is_driven_in_rounds_of_the_batch_size_with_nothing_pending():
    store, runner = FakeProposalStore(), RoundsRunner()
    asynchronous.optimise(STUDY, runner, SETTINGS, store)
    assert runner.batches == [4, 4, 4, 4, 4, 2] and len(store.rows) == 22
    assert all(len(p.pending) == 0 for p in store.recorded)


def test_failed_simulations_do_not_stop_the_run_and_teach_the_models_nothing():
    store = FakeProposalStore()
    asynchronous.optimise(STUDY, RoundsRunner(fail=lambda x: x[1] < 0.3), SETTINGS, store)
    failed = [e for _, e in store.rows if not e.ok]
    assert len(store.rows) == 22 and failed


def test_the_stream_helper_numbers_the_designs_over_the_whole_stream_for_a_runner_in_rounds():
    given = iter([np.ones((2, 3)), np.zeros((1, 3)), np.empty((0, 3))])
    seen: list[int] = []
    stream(RoundsRunner(), lambda room: next(given), lambda i, e: seen.append(i), 4)
    assert seen == [0, 1, 2]


# -- the store's record of the proposals -----------------------------------------------------
def test_the_run_store_keeps_each_proposal_exactly_and_only_the_last_state(tmp_path):
    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.optimisers.protocol import Proposal
    store = RunStore(tmp_path, create=True)
    X = np.array([[0.1, 1 / 3, 2e-17], [np.pi, 1e300, -0.0]])
    store.add_proposal(Proposal(1, 0, np.empty((0, 3)), X), b"first")
    store.add_proposal(Proposal(2, 5, X[:1], X[1:]), None)
    store.add_proposal(Proposal(3, 6, X, X[:1]), b"third")
    read = RunStore(tmp_path).proposals()
    assert [(p.number, p.told) for p in read] == [(1, 0), (2, 5), (3, 6)]
    assert read[0].designs.tobytes() == X.tobytes() and read[1].pending.tobytes() == X[:1].tobytes()
    assert read[0].pending.size == 0
    assert store.last_proposal_state() == (3, b"third")
    assert len([1 for (s,) in store.db.execute("SELECT state FROM proposals") if s is not None]) == 1


def test_a_version_4_store_opens_to_read_untouched_and_gains_the_proposals_on_resume(tmp_path):
    import sqlite3
    from contextlib import closing
    from cosim_opt.campaigns.store import SCHEMA_VERSION, RunStore
    from cosim_opt.problem.records import Generation
    store = RunStore(tmp_path, create=True)
    store.add_evaluation(1, evaluation(np.array([0.2, 0.4, 0.6])))
    store.save_generation(Generation(1, 1, 0, 1.0, 1, 0.5, np.ones(2), None), np.empty((0, 3)), b"state")
    store.close()
    with closing(sqlite3.connect(tmp_path / "run.sqlite")) as db, db:  # as cosim-opt with schema 4 wrote it
        db.execute("DROP TABLE proposals")
        db.execute("UPDATE meta SET value = '4' WHERE key = 'schema'")
    before = (tmp_path / "run.sqlite").read_bytes()
    reader = RunStore(tmp_path)
    assert reader.proposals() == [] and reader.last_proposal_state() is None and len(reader.evaluations()) == 1
    assert not asynchronous.applies(SETTINGS, reader)  # begun in rounds: it goes on in rounds
    reader.close()
    assert (tmp_path / "run.sqlite").read_bytes() == before
    RunStore(tmp_path, write=True).close()
    with closing(sqlite3.connect(tmp_path / "run.sqlite")) as db:
        assert db.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == (str(SCHEMA_VERSION),)
        assert db.execute("SELECT COUNT(*) FROM proposals").fetchone() == (0,)


# -- on a real FMU ---------------------------------------------------------------------------
@pytest.mark.slow
def test_a_surrogate_run_on_worker_processes_streams_its_designs_and_its_report_simulates_nothing_again(
        halfcar_native_fmu, tmp_path, monkeypatch):
    from cosim_opt.campaigns import optimisation
    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.execution.local import ProcessRunner
    from cosim_opt.problem.study_file import study_from_dict
    from native_fmus import OUTPUTS
    study = study_from_dict({
        "name": "native", "simulation": {"stop_time_s": 4.5, "step_s": 1e-4, "output_interval_s": 0.01},
        "road": {"kind": "double_bump", "amplitude_m": 0.08, "speed_m_s": 30.0, "wheelbase_m": 2.7,
                 "front_input": "z01", "rear_input": "z02"},
        "design_variables": [{"parameter": n, "low": lo, "high": hi} for n, lo, hi in
                             [("kf1", 5000, 15000), ("bf", 500, 2000), ("kf2", 50000, 150000)]],
        "objectives": [{"name": f"J{i + 1}", "output": o} for i, o in enumerate(OUTPUTS)]})
    simulated_again: list[int] = []
    responses = ProcessRunner.responses
    monkeypatch.setattr(ProcessRunner, "responses",
                        lambda self, X, on_result: (simulated_again.append(len(X)), responses(self, X, on_result)))
    settings = Settings(algorithm="surrogate", max_evaluations=16, initial_designs=8, seed=2)
    outcome = optimisation.start(study, halfcar_native_fmu, settings, tmp_path / "run", workers=2)
    store = RunStore(outcome.run_dir)
    X = np.array([e.x for e in store.evaluations()])
    assert len(X) == 16 and len(np.unique(X, axis=0)) == 16 and outcome.result.simulated == 16
    assert sum(len(p.designs) for p in store.proposals()) == 16
    # the front's responses came with the evaluations, the reference design's with its evaluation for the report
    assert simulated_again == []
    assert len(outcome.result.front) > 0

"""The asynchronous steady-state NSGA-II (`nsga2-async`: optimisers.steady_state through the
asynchronous driver) on analytic problems with in-memory fakes, no FMU: it converges to ZDT1's
known front, keeps every worker busy while the budget lasts, inserts results in the order they
arrive (not the order proposed), resumes after a kill to the run that was never stopped given
the same order of arrivals (streaming and in rounds), keeps failed designs out and constraints
kept, and proposes only designs on the grid of discrete variables, none twice."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from moocore import hypervolume as exact_hypervolume
from pymoo.problems import get_problem

from cosim_opt.campaigns.optimisation import check_settings
from cosim_opt.errors import CosimOptError, StudyError
from cosim_opt.optimisers import asynchronous
from cosim_opt.optimisers.algorithms import ALGORITHMS, new_algorithm, problems_with
from cosim_opt.optimisers.settings import Settings
from cosim_opt.optimisers.steady_state import SteadyStateNSGA2
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.records import Evaluation
from cosim_opt.problem.study import DesignVariable, Study, paper_study
from fakes import FakeProposalStore, FakeRunner, Killed

ZDT1 = get_problem("zdt1", n_var=4)


def study_of(n_var: int, constraints: tuple[Constraint, ...] = ()) -> Study:
    return dataclasses.replace(
        paper_study(), design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(n_var)),
        objectives=(Objective("f1", "y1"), Objective("f2", "y2")), constraints=constraints)


STUDY = study_of(4)
SETTINGS = Settings(algorithm="nsga2-async", pop_size=12, max_evaluations=96, seed=3)


def evaluation(x: np.ndarray) -> Evaluation:
    f = ZDT1.evaluate(np.asarray(x)[None, :], return_values_of=["F"])[0]
    return Evaluation(np.asarray(x, dtype=float), f, "ok", None, 0.0, "fake", np.zeros(0), np.zeros(0))


class StreamingRunner:
    """`workers` workers on a virtual clock, a design taking duration(x) (1 to 3 time units, a
    scrambled function of its values: results arrive in another order than proposed, the same
    for the same designs). Whenever workers are free it asks propose(room) at once, and
    records how many designs were in flight after each ask and whether the ask was answered
    in full. kill_after: raise Killed after that many results (each stored first). going_on:
    the runner of a killed session, whose timeline this one continues."""

    name = "streaming"
    live_workers = 2

    def __init__(self, workers: int = 3, kill_after: int | None = None,
                 going_on: "StreamingRunner | None" = None) -> None:
        self.workers, self.kill_after = workers, kill_after
        self.asks: list[tuple[int, int, int]] = []  # (room, designs given, in flight after)
        self.done = 0
        self.clock = going_on.clock if going_on else 0.0
        self.carried = going_on.in_flight if going_on else {}
        self.in_flight: dict[bytes, float] = {}
        self.proposed: list[list[float]] = []  # in the order handed out

    @staticmethod
    def duration(x: np.ndarray) -> float:
        return 1.0 + 2.0 * float(np.modf(np.sum(x) * 7919.0)[0])

    def stream(self, propose, on_result, keep_responses: bool = False, settle=None) -> None:
        given = 0
        running: dict[int, tuple[float, np.ndarray]] = {}  # stream index -> (finishes, x)
        while True:
            room = self.workers - len(running)
            if room:
                X = np.asarray(propose(room))
                for x in X:
                    running[given] = (self.carried.get(x.tobytes(), self.clock + self.duration(x)), x)
                    self.proposed.append(x.tolist())
                    given += 1
                self.asks.append((room, len(X), len(running)))
            if not running:
                return
            index = min(running, key=lambda i: running[i][0])
            self.clock, x = running.pop(index)
            on_result(index, evaluation(x))
            self.done += 1
            if self.done == self.kill_after:
                self.in_flight = {x.tobytes(): finishes for finishes, x in running.values()}
                raise Killed


def designs(store: FakeProposalStore) -> list[list[float]]:
    return [e.x.tolist() for _, e in store.rows]


def records(store: FakeProposalStore) -> list[tuple[int, int, float]]:
    return [(g.number, g.evaluations, g.hypervolume) for g in store.records]


@pytest.fixture(scope="module")
def uninterrupted():
    store, runner = FakeProposalStore(), StreamingRunner()
    result = asynchronous.optimise(STUDY, runner, SETTINGS, store)
    return store, runner, result


def test_it_is_in_the_table_runs_through_the_asynchronous_driver_and_has_no_ask_and_tell():
    assert "nsga2-async" in ALGORITHMS and asynchronous.applies(SETTINGS, FakeProposalStore())
    with pytest.raises(TypeError, match="asynchronous driver"):
        new_algorithm(STUDY, SETTINGS)


def test_it_converges_to_the_known_front_of_zdt1():
    reference = np.array([1.1, 1.1])
    best = exact_hypervolume(ZDT1.pareto_front(), ref=reference)
    settings = Settings(algorithm="nsga2-async", pop_size=24, max_evaluations=1200, seed=1)
    result = asynchronous.optimise(STUDY, StreamingRunner(workers=4), settings, FakeProposalStore())
    F = np.array([e.f for e in result.front])
    random = ZDT1.evaluate(np.random.default_rng(1).random((1200, 4)), return_values_of=["F"])
    assert exact_hypervolume(F, ref=reference) >= 0.95 * best
    assert exact_hypervolume(random, ref=reference) < 0.8 * best  # what as many random designs reach


def test_no_worker_waits_while_the_budget_lasts_and_every_design_is_new(uninterrupted):
    store, runner, result = uninterrupted
    assert len(store.rows) == SETTINGS.max_evaluations == sum(n for _, n, _ in runner.asks)
    handed = 0
    for room, given, in_flight in runner.asks:
        if handed + room <= SETTINGS.max_evaluations:  # budget left for every free worker
            assert given == room and in_flight == runner.workers
        handed += given
    X = np.array(designs(store))
    assert len(np.unique(X, axis=0)) == len(X)  # no copy of a parent simulated again
    # a generation record per population's worth of results, the population with it
    assert [g.evaluations for g in store.records] == list(range(12, 97, 12))
    assert len(store.population) == SETTINGS.pop_size and result.simulated == len(X)


def test_each_result_is_inserted_as_it_arrives_and_the_arrival_order_steers_the_run(uninterrupted):
    store, runner, _ = uninterrupted
    assert designs(store) != runner.proposed  # they arrived in another order than proposed
    # the same seed with the results arriving in another order (other durations) is another run
    other = StreamingRunner()
    other.duration = lambda x: 1.0 + 2.0 * float(np.modf(np.sum(x) * 104729.0)[0])
    elsewhere = FakeProposalStore()
    asynchronous.optimise(STUDY, other, SETTINGS, elsewhere)
    start = [x.tolist() for x in SteadyStateNSGA2(STUDY, SETTINGS).start]
    assert sorted(other.proposed[:12]) == sorted(runner.proposed[:12]) == sorted(start)  # the same random start
    assert other.proposed[12:] != runner.proposed[12:]


@pytest.mark.parametrize("kill_after, every_s", [
    (29, 0.0),  # the state saved with every proposal: nothing to replay
    (53, math.inf),  # the state of the first proposal only: every proposal since replayed from the records
])
def test_a_run_killed_mid_way_resumes_to_the_run_never_stopped_simulating_nothing_twice(
        uninterrupted, kill_after, every_s):
    whole, whole_runner, whole_result = uninterrupted
    store, killed = FakeProposalStore(), StreamingRunner(kill_after=kill_after)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store, state_every_s=every_s)
    assert len(store.rows) == kill_after and killed.in_flight  # designs were in flight when it died
    assert designs(store) != killed.proposed[:kill_after]  # they had arrived in another order than proposed
    runner = StreamingRunner(going_on=killed)
    result = asynchronous.optimise(STUDY, runner, SETTINGS, store, state_every_s=every_s)
    assert designs(store) == designs(whole)  # the same results inserted in the same order
    assert records(store) == records(whole)
    assert np.array_equal(result.X, whole_result.X) and len(result.front) > 0
    assert runner.done == SETTINGS.max_evaluations - kill_after  # nothing stored simulated again
    assert [(p.number, p.told, p.designs.tolist()) for p in store.recorded] == \
        [(p.number, p.told, p.designs.tolist()) for p in whole.recorded]


def test_a_saved_state_that_cannot_be_read_is_replayed_from_the_seed(uninterrupted):
    whole, _, _ = uninterrupted
    store, killed = FakeProposalStore(), StreamingRunner(kill_after=40)
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, killed, SETTINGS, store, state_every_s=0.0)
    store.proposal_state = (store.proposal_state[0], b"written by another pymoo")
    asynchronous.optimise(STUDY, StreamingRunner(going_on=killed), SETTINGS, store)
    assert designs(store) == designs(whole)


def test_a_replay_that_proposes_other_designs_than_recorded_says_it_cannot_continue():
    store = FakeProposalStore()
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, StreamingRunner(kill_after=40), SETTINGS, store, state_every_s=math.inf)
    last = store.recorded[-1]
    store.recorded[-1] = dataclasses.replace(last, designs=last.designs * 0.5)
    with pytest.raises(CosimOptError, match=f"nsga2-async .* other designs than proposal {last.number} recorded"):
        asynchronous.optimise(STUDY, StreamingRunner(), SETTINGS, store)


# -- runners that do not stream (serial, Dask): blocking batches through execution.protocol.stream --
@pytest.mark.parametrize("kill_after", [30, 41])  # between two batches of 4, inside one
def test_in_batches_a_run_killed_and_resumed_is_the_run_never_stopped(kill_after):
    settings = dataclasses.replace(SETTINGS, batch_size=4)
    whole = FakeProposalStore()
    asynchronous.optimise(STUDY, FakeRunner(ZDT1), settings, whole)
    assert [len(p.designs) for p in whole.recorded] == [4] * 24 and len(whole.rows) == 96
    store = FakeProposalStore()
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, FakeRunner(ZDT1, kill_after=kill_after), settings, store, state_every_s=0.0)
    runner = FakeRunner(ZDT1)
    asynchronous.optimise(STUDY, runner, settings, store, state_every_s=0.0)
    assert designs(store) == designs(whole) and records(store) == records(whole)
    assert len(runner.simulated) == 96 - kill_after


# -- failed designs, constraints, discrete variables ---------------------------------------------
def test_failed_designs_leave_the_population_and_constraints_are_kept():
    study = study_of(4, constraints=(Constraint("c", "y1", lower=0.3),))
    broken = lambda x: x[1] < 0.15  # noqa: E731
    runner = FakeRunner(ZDT1, broken=broken, constraint=lambda f: 0.3 - f[0])  # f1 >= 0.3
    store = FakeProposalStore()
    settings = Settings(algorithm="nsga2-async", pop_size=16, max_evaluations=400, seed=2)
    result = asynchronous.optimise(study, runner, settings, store)
    assert any(broken(e.x) for _, e in store.rows[:16])  # the random start had some
    members = store.known(store.population)
    assert len(members) == 16 and not any(broken(e.x) or e.g[0] > 0 for e in members.values())
    assert result.front and all(e.f[0] >= 0.3 and np.isfinite(e.f).all() for e in result.front)
    assert sum(g.failed for g in store.records) == sum(broken(e.x) for _, e in store.rows) > 0


def test_a_run_whose_whole_start_failed_stops_and_says_why():
    from cosim_opt.errors import AllDesignsFailed
    runner = FakeRunner(ZDT1, broken=lambda x: True)
    with pytest.raises(AllDesignsFailed, match="every one of the 12 designs simulated so far failed"):
        asynchronous.optimise(STUDY, runner, dataclasses.replace(SETTINGS, batch_size=4), FakeProposalStore())
    assert len(runner.simulated) == 12  # the random start, no more


def test_discrete_variables_stay_on_their_grid_and_no_design_is_proposed_twice():
    from test_discrete import Mixed, mixed_study, on_grid
    assert problems_with(Settings(algorithm="nsga2-async"), mixed_study()) == []
    runner = FakeRunner(Mixed())
    store = FakeProposalStore()
    asynchronous.optimise(mixed_study(), runner, Settings(algorithm="nsga2-async", pop_size=20,
                                                          max_evaluations=300, seed=2, batch_size=4), store)
    X = np.array(runner.simulated)
    assert on_grid(X) and len(np.unique(X, axis=0)) == len(X) == 300
    front = [e.x for e in store.evaluations() if not any(np.all(o.f <= e.f) and np.any(o.f < e.f)
                                                          for o in store.evaluations())]
    assert sorted({x[1] for x in front}) == [1, 2, 3, 4, 5] and all(x[2] == 0 for x in front)


def test_its_settings_are_checked_before_a_run():
    check_settings(Settings(algorithm="nsga2-async", batch_size=8))  # its batch on runners that do not stream
    with pytest.raises(StudyError, match="confidence is the surrogate's"):
        check_settings(Settings(algorithm="nsga2-async", confidence=1.0))
    with pytest.raises(StudyError, match="less than one generation of nsga2-async"):
        check_settings(Settings(algorithm="nsga2-async", max_evaluations=50))


# -- on a real FMU, through the command line: serial, local worker processes, a Dask cluster ----------
@pytest.mark.slow
@pytest.mark.parametrize("runner", ["serial", "processes", "dask"])
def test_it_runs_on_every_runner(halfcar_native_fmu, tmp_path, runner):
    from contextlib import closing
    from pathlib import Path

    from cosim_opt.campaigns.store import RunStore
    from cosim_opt.cli import main
    from processes import local_cluster
    study = Path(__file__).parent / "fmus" / "halfcar_native.toml"
    args = ["run", "--fmu", str(halfcar_native_fmu), "--study", str(study), "--out", str(tmp_path / "run"),
            "--algorithm", "nsga2-async", "--pop-size", "10", "--max-evaluations", "60", "--seed", "3"]
    if runner == "dask":
        with local_cluster(2) as cluster:
            assert main([*args, "--dask", cluster.scheduler_address]) == 0
    else:
        assert main([*args, "--workers", "0" if runner == "serial" else "2"]) == 0
    with closing(RunStore(tmp_path / "run")) as store:
        X = np.array([e.x for e in store.evaluations()])
        proposals = store.proposals()
        assert len(X) == 60 and len(np.unique(X, axis=0)) == 60 and all(e.ok for e in store.evaluations())
        assert [g.evaluations for g in store.history()] == [10, 20, 30, 40, 50, 60]
        assert sum(len(p.designs) for p in proposals) == 60
        if runner == "processes":  # streamed: offspring proposed while others simulated
            assert any(len(p.pending) for p in proposals[10:])
        elif runner == "serial":  # in rounds of --batch-size (4 for one worker), each seeing all before it
            assert all(len(p.pending) == 0 for p in proposals) and len(proposals[0].designs) == 4
        # Dask streams too, in tasks of as many designs as last about 50 ms (execution.chunks): this
        # FMU's take a millisecond, so a task's designs come back together and whether a proposal
        # meets designs in flight depends on the timing (tests/test_cluster_batches.py: it streams)
    assert (tmp_path / "run" / "pareto.csv").exists()


def test_the_same_run_whatever_sort_numpy_uses_for_tied_designs(uninterrupted, monkeypatch):
    """Its survival orders ties stably (optimisers.ties), so another CPU's sort kernels change nothing."""
    from test_tie_order import OTHER_SORTS, unstable_as
    store, runner, _ = uninterrupted
    for other in OTHER_SORTS:
        monkeypatch.setattr(np, "argsort", unstable_as(other))
        elsewhere, elsewhere_runner = FakeProposalStore(), StreamingRunner()
        asynchronous.optimise(STUDY, elsewhere_runner, SETTINGS, elsewhere)
        assert designs(elsewhere) == designs(store), other

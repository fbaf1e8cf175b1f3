"""A surrogate run killed and resumed from its saved state is the run that was never stopped:
the same evaluations in the same order, the same generation records, the same front, and no
design simulated twice. On ZDT1 with in-memory fakes (no FMU), for each way a surrogate run
resumes: the rounds driver (loop.optimise through algorithms.continued: a surrogate run begun
in rounds, before the asynchronous driver kept proposals) from its saved state, and the
asynchronous driver driving a runner that does not stream (the serial and Dask runners) in
rounds. The asynchronous driver's streaming resume is test_asynchronous.py's."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pymoo.problems import get_problem

from cosim_opt.optimisers import algorithms, asynchronous
from cosim_opt.optimisers.loop import optimise
from cosim_opt.optimisers.settings import Settings
from cosim_opt.optimisers.settings import SurrogateSettings
from cosim_opt.optimisers.surrogate import Surrogate
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, paper_study
from fakes import FakeProposalStore, FakeRunner, FakeStore, Killed, killed_after

PROBLEM = get_problem("zdt1", n_var=3)
STUDY = dataclasses.replace(
    paper_study(), design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(3)),
    objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(2)))
# in rounds: generations of 8 (the Sobol start), 4, 4, 4; the kills below fall between and inside them
SETTINGS = Settings(algorithm="surrogate", max_evaluations=20, initial_designs=8, batch_size=4, seed=2)


@pytest.fixture(autouse=True, scope="module")
def cheap_inner_search():
    """A small inner search (its quality is not what is tested here), in both drivers: the
    restored state keeps these settings, so a resume runs the same search."""
    def new_algorithm(study, settings):
        return Surrogate(*study.bounds(), len(study.objectives), len(study.constraints), settings.seed,
                         SurrogateSettings(batch_size=settings.batch_size, initial_designs=settings.initial_designs,
                                           inner_generations=8, inner_pop_size=24))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(algorithms, "new_algorithm", new_algorithm)
        patch.setattr(asynchronous, "new_algorithm", new_algorithm)
        yield


def evaluations(store: FakeStore) -> list[tuple[int, list[float], list[float]]]:
    """Every stored evaluation: its generation, design and objectives, in the order stored."""
    return [(g, e.x.tolist(), e.f.tolist()) for g, e in store.rows]


def records(store: FakeStore) -> list[tuple[int, int, float]]:
    return [(g.number, g.evaluations, g.hypervolume) for g in store.records]


def assert_resumed_as_never_stopped(store: FakeStore, whole: FakeStore, result, whole_result, stored_before: int,
                                    runner: FakeRunner) -> None:
    assert evaluations(store) == evaluations(whole)
    assert records(store) == records(whole)
    assert np.array_equal(result.X, whole_result.X) and len(result.front) > 0
    # none simulated twice: the resumed session simulated exactly what the store lacked
    assert len(runner.simulated) == result.simulated == len(whole.rows) - stored_before
    assert [x.tolist() for x in runner.simulated] == [x for _, x, _ in evaluations(whole)[stored_before:]]


# -- the rounds driver: loop.optimise, the algorithm from algorithms.continued ------------------
@pytest.fixture(scope="module")
def rounds_uninterrupted():
    store = FakeProposalStore()
    result = optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store)
    assert [g.evaluations for g in result.history] == [8, 12, 16, 20]
    return store, result


@pytest.mark.parametrize("kill_after, after_generation, every_s, saved_at", [
    # in generation 3, two of its four stored: restored from generation 2's state, nothing to
    # replay, generation 3 asked again, its two stored designs taken from the store
    (14, None, 0.0, 2),
    (None, 3, math.inf, 1),  # killed after generation 3, the state after generation 1 only: 2 and 3 replayed
])
def test_a_surrogate_run_in_rounds_resumed_from_its_saved_state_is_the_run_never_stopped(
        rounds_uninterrupted, kill_after, after_generation, every_s, saved_at):
    whole, whole_result = rounds_uninterrupted
    store = FakeProposalStore()  # none recorded: the rounds' run
    killed = FakeRunner(PROBLEM, kill_after=kill_after)
    on_generation = killed_after(after_generation) if after_generation else None
    with pytest.raises(Killed):
        optimise(STUDY, killed, SETTINGS, store, on_generation=on_generation, state_every_s=every_s)
    assert store.state_generation == saved_at and isinstance(algorithms.restore(store.state, STUDY), Surrogate)
    assert not asynchronous.applies(SETTINGS, store)  # begun in rounds (no proposals): it goes on in rounds
    stored_before = len(store.rows)
    runner = FakeRunner(PROBLEM)
    result = optimise(STUDY, runner, SETTINGS, store, state_every_s=every_s)
    assert_resumed_as_never_stopped(store, whole, result, whole_result, stored_before, runner)


# -- the asynchronous driver on a runner that does not stream: rounds of batch_size ------------
@pytest.fixture(scope="module")
def asynchronous_uninterrupted():
    store = FakeProposalStore()
    result = asynchronous.optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store)
    assert [g.evaluations for g in result.history] == [4, 8, 12, 16, 20]
    return store, result


@pytest.mark.parametrize("kill_after, every_s", [
    # between two rounds, the next one proposed and recorded, none of it simulated:
    (8, 0.0),  # the state saved with that proposal: nothing to replay, its four designs sent again
    (12, math.inf),  # the state of the first proposal only: the three since replayed
    # two of a round's four stored: the other two are simulated before the next proposal, which
    # sees the whole round told (asynchronous._Driver.propose sends them alone)
    (14, 0.0),
])
def test_a_surrogate_run_on_a_runner_that_does_not_stream_resumed_is_the_run_never_stopped(
        asynchronous_uninterrupted, kill_after, every_s):
    whole, whole_result = asynchronous_uninterrupted
    store = FakeProposalStore()
    with pytest.raises(Killed):
        asynchronous.optimise(STUDY, FakeRunner(PROBLEM, kill_after=kill_after), SETTINGS, store, state_every_s=every_s)
    assert len(store.rows) == kill_after and asynchronous.applies(SETTINGS, store)
    assert len(store.known(store.recorded[-1].designs)) < SETTINGS.batch_size  # the last proposal was cut short
    runner = FakeRunner(PROBLEM)
    result = asynchronous.optimise(STUDY, runner, SETTINGS, store, state_every_s=every_s)
    assert_resumed_as_never_stopped(store, whole, result, whole_result, kill_after, runner)
    assert [(p.number, p.told, p.designs.tolist()) for p in store.recorded] == \
        [(p.number, p.told, p.designs.tolist()) for p in whole.recorded]

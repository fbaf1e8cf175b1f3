"""A run stored on one CPU resumes on another: a replay finds the stored designs to within a
few ulps (optimisers/recorded.py), since another CPU's numpy and OpenBLAS compute the same
offspring with other last bits. Shown here by nudging every stored design by an ulp or two, as
such a CPU would have computed it, then resuming: nothing finished is simulated again, and the
run goes on as the uninterrupted one did. (test_golden.py's runs under other kernels show the
whole front of the paper's study to 1e-9.)"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymoo.problems import get_problem

from cosim_opt.errors import CosimOptError
from cosim_opt.optimisers.loop import optimise
from cosim_opt.optimisers.recorded import REPLAY_RTOL, Recorded, nearest
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, paper_study
from fakes import FakeRunner, FakeStore, Killed, killed_after

PROBLEM = get_problem("zdt1", n_var=6)
STUDY = dataclasses.replace(
    paper_study(), design_variables=tuple(DesignVariable(f"x{i}", 0.0, 1.0) for i in range(6)),
    objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(2)))
SETTINGS = Settings(algorithm="nsga2", pop_size=16, generations=6, seed=3)


def nudged(store: FakeStore, ulps: int = 1, generations: tuple[int, ...] | None = None) -> None:
    """The stored designs (of `generations`, or all) moved by `ulps` in their last bits,
    alternately up and down."""
    for _ in range(ulps):
        store.rows = [(g, dataclasses.replace(e, x=np.nextafter(e.x, np.inf if k % 2 else -np.inf))
                       if generations is None or g in generations else e) for k, (g, e) in enumerate(store.rows)]


@pytest.fixture(scope="module")
def whole() -> FakeStore:
    store = FakeStore()
    optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store)
    return store


def assert_continued_as_uninterrupted(store: FakeStore, whole: FakeStore, through_generation: int) -> None:
    """The resumed run asked, through its first generation after the stored ones, the designs of
    the uninterrupted run to within REPLAY_RTOL (so its algorithm, random state included, was
    rebuilt), and went on to the same budget. Later generations are not compared: on another
    CPU the survival's near-ties go either way (they would in an uninterrupted run there too)."""
    assert [g for g, _ in store.rows] == [g for g, _ in whole.rows]
    n = sum(g <= through_generation for g, _ in whole.rows)
    np.testing.assert_allclose(np.array([e.x for _, e in store.rows[:n]]),
                               np.array([e.x for _, e in whole.rows[:n]]), rtol=REPLAY_RTOL, atol=0)


def test_a_replay_from_the_seed_finds_designs_one_ulp_off_and_simulates_none_again(whole):
    store = FakeStore()
    with pytest.raises(Killed):
        optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store, on_generation=killed_after(3))
    nudged(store)
    store.state = b"written by another pymoo"  # cannot be read: replayed from the seed
    runner = FakeRunner(PROBLEM)
    optimise(STUDY, runner, SETTINGS, store)
    assert len(runner.simulated) == sum(g > 3 for g, _ in whole.rows)  # generations 4 to 6 only
    assert_continued_as_uninterrupted(store, whole, through_generation=4)


def test_a_generation_left_unfinished_on_another_cpu_is_finished_without_simulating_its_stored_designs(whole):
    store = FakeStore()
    with pytest.raises(Killed):  # killed after 5 of generation 4's 16 evaluations
        optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store, on_generation=killed_after(3))
    with pytest.raises(Killed):
        optimise(STUDY, FakeRunner(PROBLEM, kill_after=5), SETTINGS, store)
    assert len(store.rows) == 3 * 16 + 5
    # its state after generation 3 (pickled with the store's bytes) is read here, where the
    # offspring of generation 4 come out an ulp or two off those computed there
    nudged(store, ulps=2, generations=(4,))
    runner = FakeRunner(PROBLEM)
    optimise(STUDY, runner, SETTINGS, store)
    assert len(runner.simulated) == 3 * 16 - 5
    assert_continued_as_uninterrupted(store, whole, through_generation=4)


def test_a_design_further_off_than_a_few_ulps_is_another_design(whole):
    store = FakeStore()
    with pytest.raises(Killed):
        optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store, on_generation=killed_after(3))
    store.rows = [(g, dataclasses.replace(e, x=e.x * (1 + 1e-10))) for g, e in store.rows]
    store.state = b"garbage"
    with pytest.raises(CosimOptError, match="asks in generation 1 for 16 of 16 designs the store does not hold"):
        optimise(STUDY, FakeRunner(PROBLEM), SETTINGS, store)


def test_the_nearest_stored_design_is_within_the_tolerance_in_every_coordinate():
    stored = np.array([[1.0, 0.0, 5.0], [1.0 + 4e-13, 0.0, 5.0], [1.0 + 2e-13, 0.0, 5.0 * (1 + 5e-12)]])
    assert nearest(stored, np.array([1.0, 0.0, 5.0])) == 0
    assert nearest(stored, np.array([1.0 + 3e-13, 0.0, 5.0])) == 1  # the closest in its worst coordinate
    assert nearest(stored, np.array([1.0, 1e-300, 5.0])) is None  # relative: 0 and 1e-300 differ
    assert nearest(stored, np.array([1.0, np.nan, 5.0])) is None
    assert nearest(stored, np.array([1.0, 0.0])) is None
    assert nearest(np.empty((0, 3)), np.array([1.0, 0.0, 5.0])) is None


def test_exact_matches_come_first_and_the_stored_design_is_what_is_found():
    store = FakeStore()
    FakeRunner(PROBLEM).evaluate(np.array([[0.5] * 6, [0.25] * 6]), lambda i, e: store.add_evaluation(1, e))
    found = Recorded(store).known(np.array([[0.5] * 6, np.nextafter(np.full(6, 0.25), 1.0), [0.7] * 6]))
    assert sorted(found) == [0, 1]
    assert found[1].x.tobytes() == np.full(6, 0.25).tobytes()

"""Tied designs in the same order on every CPU (optimisers/ties.py): a genetic algorithm's
survival picks the same designs, in the same order, whatever sort numpy's kernels for the CPU
make of equal values; a run stored before the order was recorded replays its generations with
pymoo's own order, whatever the CPU, and goes on with the stable one, which its store records.

"Another CPU" is numpy's unstable sort replaced by another unstable one: heapsort, or a sort
that reverses the order of equal values (what an AVX-512, an AVX2 or a baseline quicksort does
with ties is whichever its kernel happens to give)."""
from __future__ import annotations

import copy
import dataclasses
import itertools

import numpy as np
import pytest
from pymoo.core.evaluator import Evaluator
from pymoo.core.population import Population
from pymoo.core.problem import Problem
from pymoo.problems import get_problem
from pymoo.problems.static import StaticProblem

from cosim_opt.optimisers import algorithms
from cosim_opt.optimisers.algorithms import ALGORITHMS, new_algorithm
from cosim_opt.optimisers.loop import optimise
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.objectives import Objective
from cosim_opt.problem.study import DesignVariable, paper_study
from fakes import FakeRunner, FakeStore, Killed, killed_after

_ARGSORT = np.argsort


def reversing_ties(a, axis=-1):
    """An argsort that puts equal values in reverse order: the reversed array's stable order, read back."""
    a = np.asarray(a)
    return a.shape[axis] - 1 - _ARGSORT(np.flip(a, axis=axis), axis=axis, kind="stable")


def unstable_as(other: str):
    """np.argsort with its quicksort (numpy's default) replaced by another unstable sort."""
    def argsort(a, axis=-1, kind=None, order=None, **kwargs):
        if kind not in (None, "quicksort"):
            return _ARGSORT(a, axis=axis, kind=kind, order=order, **kwargs)
        return _ARGSORT(a, axis=axis, kind="heapsort") if other == "heapsort" else reversing_ties(a, axis)
    return argsort


OTHER_SORTS = ("heapsort", "reversing")


@pytest.fixture(autouse=True)
def lattice_directions(monkeypatch):
    """Das-Dennis directions (Riesz energy's take seconds): the survival takes whatever it is given."""
    from pymoo.util.ref_dirs import get_reference_directions
    monkeypatch.setattr(algorithms, "reference_directions",
                        lambda n_objectives, settings: get_reference_directions("das-dennis", n_objectives,
                                                                                n_partitions=3))


def a_population_with_ties(seed: int = 4) -> tuple[Population, np.ndarray, np.ndarray]:
    """24 designs of 4 objectives: 16 on one front (every objective's best and worst: 8 with an
    infinite crowding distance), 8 failed (the same violation each); 20 survive: 4 of the
    failed, and the front is not cut. Then 12 survive: 12 of the front, among 8 equal at infinity."""
    rng = np.random.default_rng(seed)
    F = np.vstack([rng.dirichlet(np.ones(4), 16), np.zeros((8, 4))])  # a plane: none dominates another
    G = np.vstack([np.zeros((16, 1)), np.full((8, 1), 1e12)])  # genetic.FAILED_VIOLATION
    return Population.new(X=rng.random((24, 2))), F, G


def survival_of(name: str, stable: bool = True):
    study = dataclasses.replace(paper_study(), design_variables=(DesignVariable("a", 0.0, 1.0),
                                                                 DesignVariable("b", 0.0, 1.0)),
                                objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(4)))
    wrapped = new_algorithm(study, Settings(algorithm=name, pop_size=15, seed=2), stable_ties=stable)
    return wrapped.algorithm


def survivors(algorithm, n_survive: int, seed: int = 7) -> list[int]:
    pop, F, G = a_population_with_ties()
    problem = Problem(n_var=2, n_obj=4, n_ieq_constr=1, xl=0.0, xu=1.0)
    Evaluator().eval(StaticProblem(problem, F=F, G=G), pop)
    survival = copy.deepcopy(algorithm.survival)  # some keep a normalisation: each call starts afresh
    kept = survival.do(problem, pop, n_survive=n_survive, random_state=np.random.default_rng(seed),
                       algorithm=algorithm, n_gen=2, n_max_gen=10)  # RVEA adapts by generation
    index = {id(individual): i for i, individual in enumerate(pop)}
    return [index[id(individual)] for individual in kept]


SURVIVING = [name for name, info in ALGORITHMS.items() if info.build is not None and name != "moead"]
SURVIVING = [pytest.param(n, marks=pytest.mark.slow) if n == "agemoea" else n for n in SURVIVING]


@pytest.mark.parametrize("n_survive", [20, 12])
@pytest.mark.parametrize("name", SURVIVING)
def test_every_survival_keeps_the_same_designs_in_the_same_order_whatever_sort_numpy_uses(name, n_survive,
                                                                                           monkeypatch):
    algorithm = survival_of(name)
    here = survivors(algorithm, n_survive)
    assert len(here) == n_survive
    for other in OTHER_SORTS:
        monkeypatch.setattr(np, "argsort", unstable_as(other))
        assert survivors(algorithm, n_survive) == here, other
        monkeypatch.setattr(np, "argsort", _ARGSORT)


def test_pymoos_own_nsga2_survival_keeps_other_designs_when_the_sort_orders_ties_otherwise(monkeypatch):
    """What the test above guards against: the stock survival, on the same population."""
    stock = survival_of("nsga2", stable=False)
    kept = {}
    for other in OTHER_SORTS:
        monkeypatch.setattr(np, "argsort", unstable_as(other))
        kept[other] = (survivors(stock, 20), survivors(stock, 12))
    monkeypatch.setattr(np, "argsort", _ARGSORT)
    failed_kept, front_kept = zip(*kept.values())
    assert len({tuple(k) for k in failed_kept}) > 1  # which failed designs, or their order
    assert len({tuple(k) for k in front_kept}) > 1  # which of the tied extremes


def test_moeads_neighbourhoods_are_the_same_whatever_sort_numpy_uses(monkeypatch):
    here = survival_of("moead").neighbors
    for other in OTHER_SORTS:
        monkeypatch.setattr(np, "argsort", unstable_as(other))
        assert np.array_equal(survival_of("moead").neighbors, here), other
        monkeypatch.setattr(np, "argsort", _ARGSORT)


# -- a run stored before the tie order was recorded -----------------------------------------

def legacy_store(problem, settings: Settings, killed_at: int, state_loads: bool) -> FakeStore:
    """A store as a run of pymoo's own tie order left it: no record of the order, killed after
    `killed_at` generations, its state saved after generation 1 (with pymoo's own survival), or
    one that does not load (another cosim-opt wrote it)."""
    store = FakeStore()
    original = algorithms.new_algorithm
    algorithms.new_algorithm = lambda study, settings, stable_ties=True: original(study, settings, False)
    try:
        with pytest.raises(Killed):
            optimise(study_of(problem), FakeRunner(problem), settings, store, on_generation=killed_after(killed_at))
    finally:
        algorithms.new_algorithm = original
    store.ties_from = None
    if not state_loads:
        store.state = b"not a state"
    return store


def study_of(problem):
    return dataclasses.replace(
        paper_study(), design_variables=tuple(DesignVariable(f"x{i}", float(lo), float(hi))
                                              for i, (lo, hi) in enumerate(zip(problem.xl, problem.xu))),
        objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(problem.n_obj)))


def test_a_new_run_records_the_stable_order_from_its_first_generation():
    problem, store = get_problem("dtlz2", n_var=6, n_obj=4), FakeStore()
    optimise(study_of(problem), FakeRunner(problem), Settings(pop_size=12, generations=2, seed=3), store)
    assert store.stable_ties_from() == 1


@pytest.mark.parametrize("state_loads", [False, True], ids=["replayed from the seed", "from its saved state"])
def test_a_legacy_store_replays_with_pymoos_order_on_any_cpu_and_goes_on_stably_as_it_records(state_loads,
                                                                                             monkeypatch):
    problem = get_problem("dtlz2", n_var=6, n_obj=4)  # four objectives: many extremes, tied at infinity
    settings = Settings(pop_size=12, generations=6, seed=3)
    fronts = []
    for sort in (None, *OTHER_SORTS):  # this CPU, then two others
        store = legacy_store(problem, settings, killed_at=3, state_loads=state_loads)
        assert store.state_generation == 1
        stored = [e.x.tolist() for _, e in store.rows]
        if sort is not None:
            monkeypatch.setattr(np, "argsort", unstable_as(sort))
        runner = FakeRunner(problem)
        optimise(study_of(problem), runner, settings, store)
        monkeypatch.setattr(np, "argsort", _ARGSORT)
        # the stored generations replayed as they were made: nothing simulated again
        assert [e.x.tolist() for _, e in store.rows][:len(stored)] == stored
        assert len(runner.simulated) == 3 * settings.pop_size
        assert store.stable_ties_from() == 4  # recorded: every later resume replays it alike
        fronts.append([e.x.tolist() for _, e in store.rows])
    assert fronts[0] == fronts[1] == fronts[2]  # its continuation, too, is the same on every CPU


@pytest.mark.slow
def test_the_old_codes_killed_store_resumes_with_its_recorded_order_and_says_so(halfcar_fmu, tmp_path):
    """The golden killed store (pymoo's order, no record): its resume records that generation 3,
    the one its kill left unfinished, is the first ordered stably (test_golden.py shows its
    front, on this CPU's kernels and on older ones)."""
    from contextlib import closing

    from cosim_opt import cli
    from cosim_opt.campaigns.store import RunStore
    from tables import table_differences
    from test_golden import GOLDEN, old_store
    run_dir = old_store("killed", tmp_path, halfcar_fmu)
    with closing(RunStore(run_dir)) as store:
        assert store.meta().stable_ties_from is None
    assert cli.main(["resume", str(run_dir), "--workers", "0"]) == 0
    with closing(RunStore(run_dir)) as store:
        assert store.meta().stable_ties_from == 3
    assert table_differences(run_dir / "pareto.csv", GOLDEN / "resumed" / "pareto.csv") == []


def test_a_legacy_store_without_populations_replays_with_pymoos_own_order_on_the_cpu_that_made_it():
    """A store of schema 1 holds no population to take: its replay must make the survival's own
    choices again, with the order that made them (on another CPU it may not: a replay then
    stops and says why, as before)."""
    problem = get_problem("dtlz2", n_var=6, n_obj=4)
    settings = Settings(pop_size=12, generations=6, seed=3)
    store = legacy_store(problem, settings, killed_at=3, state_loads=False)
    store.populations = {}
    runner = FakeRunner(problem)
    optimise(study_of(problem), runner, settings, store)
    assert len(runner.simulated) == 3 * settings.pop_size
    assert store.stable_ties_from() == 4


# -- the split by feasibility left out while every design is feasible ------------------------

def failing_from(design: int):
    """broken(x) for FakeRunner: from the `design`-th simulated on, one design in five fails."""
    count = itertools.count()
    return lambda x: (n := next(count)) >= design and (n - design) % 5 == 0


@pytest.mark.parametrize("first_failure, splits_then", [(None, 0), (0, 6), (40, 4)],
                         ids=["every design feasible", "failures from the first generation",
                              "failures from the third"])
def test_a_run_without_the_split_by_feasibility_is_the_run_with_it(monkeypatch, first_failure, splits_then):
    """genetic.PymooAlgorithm tells the survival when every design so far is feasible, and the
    survival then skips the split (ties.StableSplit.all_feasible), and NSGA-II the look for a
    feasible design as it takes its optimum (ties.NSGA2Told): the same designs, generation after
    generation, and the same optimum, as with the split and the look done every time; from the
    first failure on it splits."""
    from cosim_opt.optimisers import ties
    problem, settings = get_problem("dtlz2", n_var=6, n_obj=3), Settings(pop_size=16, generations=6, seed=5)
    splits, optima = [], []
    original, set_optimum = ties.split_by_feasibility, ties.NSGA2Told._set_optimum
    monkeypatch.setattr(ties, "split_by_feasibility", lambda pop: splits.append(1) or original(pop))
    monkeypatch.setattr(ties.NSGA2Told, "_set_optimum",
                        lambda self, **kwargs: set_optimum(self, **kwargs) or optima.append(self.opt.get("X")))

    def run() -> tuple[list[np.ndarray], int, list[np.ndarray]]:
        store, before = FakeStore(), len(splits)
        optima.clear()
        broken = None if first_failure is None else failing_from(first_failure)
        optimise(study_of(problem), FakeRunner(problem, broken=broken), settings, store)
        return [e.x for e in store.evaluations()], len(splits) - before, list(optima)

    shortcut, split_in_shortcut, shortcut_optima = run()
    monkeypatch.setattr(ties.StableSplit, "all_feasible", property(lambda self: False, lambda self, value: None))
    split, split_every_time, pymoos_optima = run()
    assert len(split) == len(shortcut) == 16 * 6
    assert all(np.array_equal(a, b) for a, b in zip(split, shortcut))
    assert len(shortcut_optima) == len(pymoos_optima) == 6
    assert all(np.array_equal(a, b) for a, b in zip(shortcut_optima, pymoos_optima))
    assert split_every_time == 6  # one survival a generation
    assert split_in_shortcut == splits_then  # none while every design is feasible, every time from a failure on

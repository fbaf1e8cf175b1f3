"""The algorithm seam, on analytic problems (pymoo's ZDT1 and DTLZ2) through the ask/tell loop
with an in-memory store and runner (no FMU): every algorithm of the table runs as pymoo's own
`minimize` runs it, resumes from its saved state as if never stopped, is replayed from its
seed when that state cannot be read; the stopping rules; non-finite objectives."""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from pymoo.core.problem import Problem
from pymoo.optimize import minimize
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.problems import get_problem

from cosim_opt.errors import CosimOptError

from cosim_opt.optimisers import algorithms, stopping
from cosim_opt.optimisers.algorithms import ALGORITHMS, problems_with
from cosim_opt.optimisers.loop import optimise
from cosim_opt.optimisers.pareto import non_dominated
from cosim_opt.optimisers.settings import Settings
from cosim_opt.optimisers.ties import order_ties
from fakes import FakeRunner, FakeStore, Killed, killed_after
from cosim_opt.problem.records import Evaluation, Generation
from cosim_opt.problem.objectives import Constraint, Objective
from cosim_opt.problem.study import DesignVariable, Study, paper_study

# AGE-MOEA's numba kernels take half a minute to compile in a fresh process: its cases are slow
GENETIC_NAMES = [name for name, info in ALGORITHMS.items() if info.build is not None]
GENETIC = [pytest.param(name, marks=pytest.mark.slow) if name == "agemoea" else name for name in GENETIC_NAMES]


def study_of(problem: Problem) -> Study:
    """A study with the problem's box and number of objectives (its names do not matter here)."""
    return dataclasses.replace(
        paper_study(), design_variables=tuple(DesignVariable(f"x{i}", float(lo), float(hi))
                                              for i, (lo, hi) in enumerate(zip(problem.xl, problem.xu))),
        objectives=tuple(Objective(f"f{i}", f"y{i}") for i in range(problem.n_obj)))


def pymoo_reference(problem: Problem, settings: Settings) -> np.ndarray:
    """The final population of pymoo's own run (as minimize runs it): the table's algorithm, same
    operators and seed, its ties ordered stably as every run's are (optimisers.ties)."""
    info = ALGORITHMS[settings.algorithm]
    operators = dict(pop_size=settings.pop_size, crossover=SBX(prob=settings.crossover_prob, eta=settings.crossover_eta),
                     mutation=PM(prob=1.0, prob_var=settings.mutation_prob_var, eta=settings.mutation_eta))
    ref_dirs = algorithms.reference_directions(problem.n_obj, settings) if info.reference_directions else None
    algorithm = copy.deepcopy(info.build(ref_dirs, operators))  # as minimize copies: defaults are shared
    algorithm.setup(problem, termination=("n_gen", settings.generations), seed=settings.seed)
    order_ties(algorithm, stable=True)
    return algorithm.run().pop.get("X")


def problem_for(name: str) -> Problem:
    # the reference-direction algorithms on three objectives, the others on two
    if ALGORITHMS[name].reference_directions:
        return get_problem("dtlz2", n_var=6, n_obj=3)
    return get_problem("zdt1", n_var=6)


@pytest.fixture(autouse=True)
def lattice_directions(monkeypatch):
    """Das-Dennis directions instead of Riesz energy's (seconds to compute): what is tested here
    is the loop, which takes whatever directions the table's algorithm is given."""
    from pymoo.util.ref_dirs import get_reference_directions
    monkeypatch.setattr(algorithms, "reference_directions",
                        lambda n_objectives, settings: get_reference_directions("das-dennis", n_objectives,
                                                                                n_partitions=4))


def runnable(name: str) -> str:
    missing = [p for p in problems_with(Settings(algorithm=name)) if "not installed" in p]
    if missing:
        pytest.skip(missing[0])
    return name


def settings_for(name: str, **changes) -> Settings:
    # 15: Das-Dennis's directions for 3 objectives, 4 partitions
    return Settings(**{"algorithm": name, "pop_size": 15, "generations": 5, "seed": 3, **changes})


@pytest.mark.parametrize("name", GENETIC)
def test_every_genetic_algorithm_runs_through_the_loop_as_pymoos_minimize_runs_it(name):
    problem, settings = problem_for(runnable(name)), settings_for(name)
    store = FakeStore()
    optimise(study_of(problem), FakeRunner(problem), settings, store)
    # the same seed, the same operators: the same final population, member for member
    assert np.array_equal(store.population, pymoo_reference(problem, settings))
    assert len(store.records) == 5


@pytest.mark.parametrize("every_s, saved_at", [(0.0, 3), (math.inf, 1)])
@pytest.mark.parametrize("name", GENETIC)
def test_every_genetic_algorithm_resumes_from_its_saved_state_as_if_never_stopped(name, every_s, saved_at):
    problem, settings = problem_for(runnable(name)), settings_for(name)
    whole = FakeStore()
    optimise(study_of(problem), FakeRunner(problem), settings, whole, state_every_s=every_s)
    assert whole.state_generation == 5  # the state after the last generation is always saved
    store = FakeStore()
    with pytest.raises(Killed):
        optimise(study_of(problem), FakeRunner(problem), settings, store, on_generation=killed_after(3),
                 state_every_s=every_s)
    # saved after every generation, or after the first only (then replayed from the store up to 3)
    assert store.state_generation == saved_at
    runner = FakeRunner(problem)
    optimise(study_of(problem), runner, settings, store)  # from the state the store kept
    assert len(runner.simulated) == sum(g > 3 for g, _ in whole.rows)  # generations 4 and 5 only
    assert np.array_equal(store.population, whole.population)
    assert [e.x.tolist() for _, e in store.rows] == [e.x.tolist() for _, e in whole.rows]


def front(store: FakeStore) -> np.ndarray:
    F = np.array([e.f for e in store.evaluations()])
    return np.unique(F[non_dominated(F)], axis=0)


@pytest.mark.parametrize("name", GENETIC)
def test_a_state_that_cannot_be_read_is_replayed_from_the_seed_without_simulating_again(name):
    problem, settings = problem_for(runnable(name)), settings_for(name)
    whole = FakeStore()
    optimise(study_of(problem), FakeRunner(problem), settings, whole)
    store = FakeStore()
    with pytest.raises(Killed):
        optimise(study_of(problem), FakeRunner(problem), settings, store, on_generation=killed_after(3))
    stored_before = len(store.rows)
    store.state = b"written by another pymoo"  # cannot be unpickled
    runner = FakeRunner(problem)
    result = optimise(study_of(problem), runner, settings, store)
    # nothing of generations 1-3 simulated again: what the runner saw went to generations 4 and 5
    assert len(runner.simulated) == result.simulated == len(store.rows) - stored_before
    assert {g for g, _ in store.rows[stored_before:]} <= {4, 5}
    assert np.array_equal(store.population, whole.population)
    assert np.array_equal(front(store), front(whole))


def test_a_replay_that_asks_for_designs_the_store_lacks_says_why_it_cannot_continue():
    problem = problem_for("nsga2")
    store = FakeStore()
    optimise(study_of(problem), FakeRunner(problem), settings_for("nsga2", seed=4), store)
    store.state = b"garbage"
    with pytest.raises(CosimOptError, match=r"cannot be read \(UnpicklingError.*replaying nsga2 from seed 3 asks in "
                                            r"generation 1 for 15 of 15 designs the store does not hold"):
        optimise(study_of(problem), FakeRunner(problem), settings_for("nsga2"), store)


@pytest.mark.slow  # its models are fitted again for every round replayed: seconds
def test_the_surrogate_is_replayed_too():
    problem = get_problem("zdt1", n_var=3)
    settings = Settings(algorithm="surrogate", max_evaluations=20, initial_designs=8, batch_size=4, seed=2)
    whole = FakeStore()
    optimise(study_of(problem), FakeRunner(problem), settings, whole)
    store = FakeStore()
    with pytest.raises(Killed):
        optimise(study_of(problem), FakeRunner(problem), settings, store, on_generation=killed_after(2))
    store.state = b"garbage"
    runner = FakeRunner(problem)
    optimise(study_of(problem), runner, settings, store)
    assert len(runner.simulated) == 8 and [n for n, _ in store.rows].count(1) == 8
    assert [e.x.tolist() for _, e in store.rows] == [e.x.tolist() for _, e in whole.rows]


@pytest.mark.parametrize("name", ["nsga2", "moead", pytest.param("surrogate", marks=pytest.mark.slow)])
def test_designs_whose_objectives_are_not_finite_count_as_failed(name):
    problem = get_problem("zdt1", n_var=6)
    broken = lambda x: x[1] < 0.3  # noqa: E731  # where ZDT1's front is (x1 = 0): the GAs must keep out
    if name == "surrogate":
        # it learns nothing from a failed design, so with the failures over its front a whole
        # batch of 4 could fail, which ends a run as designed (AllDesignsFailed): it did for 5 seeds
        # of 8 here, the luck of each CPU's last bits. A band off the front: 2 of its 8 Sobol designs
        broken = lambda x: 0.25 <= x[1] < 0.5  # noqa: E731
    settings = settings_for(name) if name != "surrogate" else \
        Settings(algorithm=name, max_evaluations=16, initial_designs=8, batch_size=4, seed=1)
    store = FakeStore()
    result = optimise(study_of(problem), FakeRunner(problem, broken), settings, store)
    # every one counted (moead may ask for a design twice: counted twice, stored once)
    assert sum(g.failed for g in result.history) >= sum(broken(e.x) for _, e in store.rows) > 0
    assert all(np.isfinite(g.hypervolume) and g.hypervolume > 0 for g in result.history)
    assert result.front and all(np.isfinite(e.f).all() and not broken(e.x) for e in result.front)


@pytest.mark.parametrize("name", [case for case, name in zip(GENETIC, GENETIC_NAMES) if ALGORITHMS[name].constraints])
def test_every_algorithm_that_handles_constraints_keeps_to_them_and_to_what_simulated(name):
    problem = problem_for(runnable(name))
    study = dataclasses.replace(study_of(problem), constraints=(Constraint("c", "y0", lower=0.3),))
    runner = FakeRunner(problem, broken=lambda x: x[1] < 0.2, constraint=lambda f: 0.3 - f[0])  # f0 >= 0.3
    store = FakeStore()
    result = optimise(study, runner, settings_for(name), store)
    told = [e for _, e in store.rows]
    assert any(e.g[0] > 0 for e in told if np.isfinite(e.f).all()), "the constraint never bit"
    assert result.front and all(e.f[0] >= 0.3 and np.isfinite(e.f).all() for e in result.front)
    # the last population holds more designs within the limit than the random first one
    first = [e for g, e in store.rows if g == 1]
    last = store.known(store.population)
    feasible = lambda es: np.mean([np.isfinite(e.f).all() and e.g[0] <= 0 for e in es])  # noqa: E731
    assert feasible(list(last.values())) > feasible(first)


def test_moead_handles_no_constraints_and_says_which_algorithms_do():
    study = dataclasses.replace(study_of(get_problem("zdt1", n_var=6)),
                                constraints=(Constraint("c", "y0", upper=1.0),))
    problems = problems_with(Settings(algorithm="moead"), study)
    assert len(problems) == 1 and "handles no constraints" in problems[0] and "nsga2" in problems[0]
    assert "moead" not in problems[0].split("choose one that does")[1]
    assert problems_with(Settings(algorithm="nsga2"), study) == []
    with pytest.raises(CosimOptError, match="handles no constraints"):
        algorithms.new_algorithm(study, Settings(algorithm="moead"))


def test_the_command_line_offers_every_algorithm_of_the_table():
    from cosim_opt.cli import build_parser
    action = next(a for a in build_parser()._subparsers._group_actions[0].choices["run"]._actions
                  if "--algorithm" in a.option_strings)
    assert list(action.choices) == list(ALGORITHMS) and len(ALGORITHMS) >= 9


# -- stopping rules ------------------------------------------------------------------------------------
def generation(number: int, evaluations: int, hypervolume: float) -> Generation:
    return Generation(number, evaluations, 0, 0.0, 1, hypervolume, np.zeros(2))


def test_the_stopping_rules_answer_how_many_designs_the_next_generation_may_have():
    history = [generation(i + 1, 10 * (i + 1), hv) for i, hv in enumerate([1.0, 2.0, 2.0, 2.001, 2.001])]
    assert stopping.MaxGenerations(5).allowance(history) == 0
    assert stopping.MaxGenerations(6).allowance(history) == math.inf
    assert stopping.MaxEvaluations(56).allowance(history) == 6 and stopping.MaxEvaluations(50).allowance(history) == 0
    assert stopping.MaxEvaluations(5).allowance([]) == 5
    # best-so-far hypervolume over the last 2 generations: (2.001 - 2.0) / 2.001 = 5e-4
    assert stopping.HypervolumeStalled(2, 1e-3).allowance(history) == 0
    assert stopping.HypervolumeStalled(2, 1e-4).allowance(history) == math.inf
    assert stopping.HypervolumeStalled(5, 1.0).allowance(history) == math.inf  # not yet a whole window
    rule = stopping.AnyOf((stopping.MaxGenerations(9), stopping.MaxEvaluations(56)))
    assert rule.allowance(history) == 6 and not rule.converged(history)
    assert stopping.rule_for(Settings(hv_window=2)).converged(history)
    assert not stopping.rule_for(Settings(hv_window=2, generations=9)).converged(history)  # exactly 9: no rule


def test_a_generation_that_would_pass_the_evaluation_budget_is_not_run():
    problem = problem_for("nsga2")
    store = FakeStore()
    result = optimise(study_of(problem), FakeRunner(problem), settings_for("nsga2", generations=None,
                                                                          max_evaluations=40), store)
    assert [g.evaluations for g in result.history] == [15, 30] and len(store.rows) == 30
    assert not result.converged

"""NSGA-II as the paper and the README describe it: its operators, their parameters, and
what the mutation does to a design."""
from __future__ import annotations

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.population import Population
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM

from cosim_opt.optimisers.algorithms import new_algorithm
from cosim_opt.optimisers.settings import Settings
from cosim_opt.problem.study import paper_study


def value(v) -> float:
    return float(getattr(v, "value", v))


def test_the_operators_are_nsga2_sbx_and_polynomial_mutation_with_the_papers_numbers():
    algorithm = new_algorithm(paper_study(), Settings()).algorithm
    assert isinstance(algorithm, NSGA2) and algorithm.pop_size == 120
    crossover, mutation = algorithm.mating.crossover, algorithm.mating.mutation
    assert isinstance(crossover, SBX) and isinstance(mutation, PM)
    assert (value(crossover.prob), value(crossover.eta)) == (0.9, 15.0)
    # README: every offspring is mutated, each variable with probability 0.1 (not PM(prob=0.1))
    assert (value(mutation.prob), value(mutation.prob_var), value(mutation.eta)) == (1.0, 0.1, 20.0)
    assert algorithm.problem.n_var == 6 and algorithm.problem.n_obj == 4


def test_the_mutation_changes_one_variable_in_ten():
    algorithm = new_algorithm(paper_study(), Settings(seed=7)).algorithm
    problem = algorithm.problem
    rng = np.random.default_rng(3)
    X = problem.xl + rng.random((20000, problem.n_var)) * (problem.xu - problem.xl)
    np.random.seed(5)  # pymoo 0.6 draws from numpy's global generator
    mutated = algorithm.mating.mutation.do(problem, Population.new(X=X))
    changed = np.mean(mutated.get("X") != X)
    assert 0.09 < changed < 0.11, changed  # PM(prob=0.1) would change ~0.017

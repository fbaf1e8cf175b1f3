"""The genetic algorithms' duplicate elimination (optimisers/duplicates.py) calls the same designs
duplicates as pymoo's DefaultDuplicateElimination: a design within 1e-16 of an earlier design of
its own population, or of any design of the others, found from the few pairs that can be that
close instead of every pairwise distance; so a run asks for the same designs."""
from __future__ import annotations

import numpy as np
import pytest
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.core.evaluator import Evaluator
from pymoo.core.population import Population
from pymoo.problems import get_problem

from cosim_opt.optimisers import duplicates
from cosim_opt.optimisers.duplicates import SortedDuplicates, close_pairs

EPSILON = 1e-16


@pytest.fixture
def sorted_always(monkeypatch):
    """Every comparison by the sorted candidates (none by the full matrix for its size alone);
    the list of close_pairs' answers, to see that they were taken."""
    answers = []
    monkeypatch.setattr(duplicates, "DENSE_PAIRS", 0)
    real = duplicates.close_pairs
    monkeypatch.setattr(duplicates, "close_pairs", lambda *a: answers.append(real(*a)) or answers[-1])
    return answers


def pymoos(pop, *others, to_itself=True):
    return DefaultDuplicateElimination().do(pop, *others, return_indices=True, to_itself=to_itself)[1:]


def ours(pop, *others, to_itself=True):
    return SortedDuplicates().do(pop, *others, return_indices=True, to_itself=to_itself)[1:]


def population_with_duplicates(rng, n, n_var, scale, copies_of=None):
    """Random designs, a third of them copies (of each other, or of `copies_of`), some nudged by
    less or more than epsilon (at a scale where such a nudge is representable), some not finite."""
    X = rng.random((n, n_var)) * scale
    source = X if copies_of is None else copies_of
    picked = rng.integers(0, len(source), n // 3)
    X[: n // 3] = source[picked]
    for row in rng.integers(0, n // 3, max(1, n // 10)):
        X[row] += rng.choice([0.3, 0.9, 1.1, 3.0]) * EPSILON / np.sqrt(n_var) * rng.choice([-1, 1], n_var)
    if rng.random() < 0.5:
        X[rng.integers(0, n), rng.integers(0, n_var)] = rng.choice([np.nan, np.inf, -np.inf])
    return X[rng.permutation(n)]


@pytest.mark.parametrize("seed", range(40))
def test_the_same_designs_are_duplicates_as_pymoos(seed, sorted_always):
    rng = np.random.default_rng(seed)
    n_var = int(rng.integers(1, 10))
    scale = float(rng.choice([1e-15, 1e-3, 1.0, 2e4]))  # 1e-15: nudges of 1e-16 count
    A = population_with_duplicates(rng, int(rng.integers(3, 80)), n_var, scale)
    B = population_with_duplicates(rng, int(rng.integers(3, 80)), n_var, scale, copies_of=A)
    C = population_with_duplicates(rng, int(rng.integers(3, 30)), n_var, scale, copies_of=B)
    pop, other, another = (Population.new("X", M) for M in (A, B, C))
    assert ours(pop) == pymoos(pop)
    assert ours(pop, other, another) == pymoos(pop, other, another)
    assert ours(pop, other, to_itself=False) == pymoos(pop, other, to_itself=False)
    assert ours(pop, Population.create(), other) == pymoos(pop, Population.create(), other)
    assert any(answer is not None for answer in sorted_always)


def test_populations_too_small_to_sort_are_pymoos_too():
    rng = np.random.default_rng(3)
    A = population_with_duplicates(rng, 60, 4, 1e-15)
    B = population_with_duplicates(rng, 60, 4, 1e-15, copies_of=A)
    pop, other = Population.new("X", A), Population.new("X", B)
    assert ours(pop, other) == pymoos(pop, other)


def test_designs_near_the_float64_limit_are_pymoos(sorted_always):
    """Weighted sums that overflow (to inf or NaN, by the order BLAS sums in) decide nothing:
    the full matrix does, and quietly, as pymoo's cdist does."""
    rng = np.random.default_rng(7)
    X = (rng.random((171, 19)) - 0.5) * 1e306
    X[0] = X[170] = rng.choice([-1, 1], 19) * rng.uniform(0.5, 1.0, 19) * 1.79e308
    pop = Population.new("X", X)
    assert ours(pop) == pymoos(pop)
    assert ours(pop)[1] == [170]


def test_integer_and_boolean_designs_are_compared_as_floats(sorted_always):
    rng = np.random.default_rng(0)
    flags = Population.new("X", rng.random((200, 30)) < 0.5)
    assert ours(flags) == pymoos(flags)
    near_limit = rng.integers(-2 ** 40, 2 ** 40, (200, 2))
    near_limit[1] = near_limit[0] + np.array([-36715, 38659]) * 2 ** 32  # int64 squares that wrap to 0
    pop = Population.new("X", near_limit)
    assert ours(pop) == pymoos(pop)


def test_near_duplicates_on_either_side_of_epsilon(sorted_always):
    x = np.full(3, 1e-15)
    inside, outside = x + 0.9 * EPSILON / np.sqrt(3), x + 1.1 * EPSILON / np.sqrt(3)
    pop = Population.new("X", np.array([x, outside, inside, x]))
    assert ours(pop) == pymoos(pop) == ([0, 1], [2, 3])


def test_designs_on_an_integer_grid_are_found_among_few_candidates():
    """Integer designs share their plain sums by the hundred; the weighted sums keep them apart."""
    grid = np.array(np.meshgrid(*[np.arange(6.0)] * 3)).reshape(3, -1).T  # 216 designs
    rng = np.random.default_rng(1)
    A = grid[rng.integers(0, len(grid), 300)]
    i, j = close_pairs(A, grid, EPSILON)
    assert len(i) == len(A)  # each design's one candidate: itself
    pop, other = Population.new("X", A), Population.new("X", grid[:100])
    assert ours(pop, other) == pymoos(pop, other)


def test_where_most_pairs_are_candidates_the_full_distances_decide(sorted_always):
    A = np.tile([[1.0, 2.0]], (50, 1))
    A[::7] += [1e-3, -1e-3]  # other designs, each with its copies
    pop = Population.new("X", A)
    assert ours(pop) == pymoos(pop)
    assert sorted_always == [None]  # 43 copies of one design: too many candidates to sort


@pytest.mark.parametrize("name", ["zdt1", "bnh"])  # bnh: two constraints, infeasible designs
def test_an_nsga2_run_asks_for_the_same_designs_as_with_pymoos_elimination(name):
    """Two variables: a child is often its parent, so duplicates are eliminated every generation."""
    problem = get_problem(name, n_var=2) if name == "zdt1" else get_problem(name)
    runs = [NSGA2(pop_size=200),
            NSGA2(pop_size=200, eliminate_duplicates=SortedDuplicates())]
    for algorithm in runs:
        algorithm.setup(problem, seed=5, termination=("n_gen", 30))
    found, infeasible = [], 0
    runs[1].eliminate_duplicates.do = _counting(runs[1].eliminate_duplicates.do, found)
    for _ in range(30):
        asked = [algorithm.ask() for algorithm in runs]
        np.testing.assert_array_equal(asked[0].get("X"), asked[1].get("X"))
        for algorithm, pop in zip(runs, asked):
            Evaluator().eval(problem, pop)
            algorithm.tell(infills=pop)
        infeasible += int(np.sum(~asked[0].get("FEAS")))
    assert sum(found) > 100  # duplicates were there to eliminate
    assert (infeasible > 0) == (name == "bnh")  # and infeasible designs to compare by violation


def _counting(do, found):
    def counted(pop, *others, **kwargs):
        kept = do(pop, *others, **kwargs)
        found.append(len(pop) - len(kept))
        return kept
    return counted



def test_a_pairs_distance_is_the_one_scipys_cdist_computes():
    """Bit for bit, and near epsilon by cdist itself: the same side of epsilon as pymoo's."""
    from scipy.spatial.distance import cdist
    rng = np.random.default_rng(11)
    X = rng.random((2000, 5)) * 1e-15
    Y = X + rng.standard_normal((2000, 5)) * rng.choice([0.2, 0.45, 0.5, 1.0], (2000, 1)) * EPSILON
    np.testing.assert_array_equal(duplicates.distances(X, Y, EPSILON), np.diag(cdist(X, Y)))

"""Level Diagrams' picks cope with any front."""
from __future__ import annotations

import numpy as np

from cosim_opt.optimisers.pareto import non_dominated, normalise, pick


def test_non_dominated_keeps_exactly_the_undominated_rows():
    F = np.array([[1, 4], [2, 2], [3, 3], [4, 1], [2, 2], [5, 5]], dtype=float)
    assert non_dominated(F).tolist() == [0, 1, 3, 4]  # equal rows do not dominate each other


def test_picks_follow_the_paper_definition():
    F = np.array([[0.0, 10.0], [10.0, 0.0], [4.0, 4.0], [6.0, 3.0]])
    p = pick(F)
    np.testing.assert_allclose(p.norm, np.hypot([0, 1, 0.4, 0.6], [1, 0, 0.4, 0.3]))
    assert p.extremes == (0, 1) and p.trade_off == 2
    assert p.labels() == {"A": 0, "B": 1, "C": 2}
    assert p.label_of(2) == "C" and p.label_of(3) == ""


def test_a_single_design_is_every_pick():
    p = pick(np.array([[3.0, 1.0, 2.0]]))
    assert p.extremes == (0, 0, 0) and p.trade_off == 0 and p.norm.tolist() == [0.0]
    assert p.label_of(0) == "A;B;C;D"


def test_an_objective_with_zero_range_does_not_divide_by_zero():
    F = np.array([[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]])
    assert np.all(normalise(F)[:, 1] == 0.0)
    p = pick(F)
    assert np.all(np.isfinite(p.norm)) and p.trade_off == 0
    assert p.extremes[1] == 0  # a tie in J2 goes to the smallest norm


def test_ties_are_broken_deterministically():
    F = np.array([[1.0, 2.0], [2.0, 1.0], [1.0, 2.0], [2.0, 1.0]])
    p = pick(F)
    assert p.extremes == (0, 1) and p.trade_off == 0

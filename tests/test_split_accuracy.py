"""The split half car (halfcar_split.ssp: body + two corners, our Gauss-Seidel master) against
the monolithic halfcar.fmu, through the evaluator with the paper's study (J1..J4: 2-norms of
the 10 ms output samples over the double bump), at the same communication step.

Measured (2026-12-16), J relative to the monolithic, reference design:
    10 ms   +0.0329 %   +0.0287 %   +0.0049 %   +0.0007 %
     5 ms   +0.0040 %   +0.0034 %   +0.0006 %   +0.00004 %
   2.5 ms   +0.00048 %  +0.00040 %  +0.00007 %  +0.000003 %
     1 ms   +0.00003 %  +0.00002 %  +0.000004 % ...
so the coupling error falls by ~8x per halving: order ~3 (the master hands a connection on
as a quadratic across the step, interpolated or extrapolated: local error O(h^3) in the input,
and reads feed-through outputs again once a component's inputs at t_k are set). The worst
of the design box's corners (soft springs, hard dampers, stiff tyres), the design checked
below, is 0.085 % at 10 ms and 0.00006 % at 1 ms.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.fmi.compiled import compiled_loop
from cosim_opt.problem.evaluator import Evaluator
from fmu_src.split.build import build_systems

sys.path.insert(0, str(Path(__file__).parent))
from split_study import monolithic_study, split_study  # noqa: E402

pytestmark = pytest.mark.slow

STEPS_S = (0.01, 0.005, 0.0025, 0.00125, 0.001)
# (kf1, kr1, bf, br, kf2, kr2), in the order of the paper's design variables; None: the reference design
HARDEST_CORNER = np.array([5000.0, 5000.0, 2000.0, 2000.0, 150000.0, 150000.0])
DESIGNS = {"reference": None, "hardest corner": HARDEST_CORNER}


@pytest.fixture(scope="module")
def halfcar_split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return next(p for p in build_systems(tmp_path_factory.mktemp("split")) if p.stem == "halfcar_split")


@pytest.fixture(scope="module")
def relative_errors(halfcar_split: Path, halfcar_fmu: Path) -> dict[tuple[str, float], np.ndarray]:
    """(design, step) -> J1..J4 of the split system relative to the monolithic FMU's, minus 1."""
    errors = {}
    for step in STEPS_S:
        with Evaluator.open(split_study(step), halfcar_split) as split, \
                Evaluator.open(monolithic_study(step), halfcar_fmu) as monolithic:
            for name, x in DESIGNS.items():
                errors[name, step] = split.objectives(x) / monolithic.objectives(x) - 1.0
    return errors


@pytest.mark.parametrize("design", list(DESIGNS))
def test_split_meets_the_goals_at_10_and_1_ms(relative_errors: dict[tuple[str, float], np.ndarray],
                                              design: str) -> None:
    """The issue's goals: within 0.5 % of the monolithic at 10 ms, within 0.05 % at 1 ms."""
    assert np.all(np.abs(relative_errors[design, 0.01]) < 5e-3), relative_errors[design, 0.01]
    assert np.all(np.abs(relative_errors[design, 0.001]) < 5e-4), relative_errors[design, 0.001]


def test_coupling_error_shrinks_at_third_order(relative_errors: dict[tuple[str, float], np.ndarray]) -> None:
    """log |error| against log step over 10, 5, 2.5, 1.25 ms: a slope of ~2.9 measured for each
    J; asserted >= 2.5 (a master that handed connections on as constants or lines would show
    1 or 2), and every halving shrinks every J's error."""
    steps = STEPS_S[:4]
    errors = np.abs(np.array([relative_errors["reference", s] for s in steps]))  # (steps, J)
    assert np.all(errors[1:] < errors[:-1]), errors
    orders = [np.polyfit(np.log(steps), np.log(errors[:, j]), 1)[0] for j in range(errors.shape[1])]
    assert min(orders) >= 2.5, orders


def test_compiled_and_python_loops_agree(halfcar_split: Path) -> None:
    """The compiled master (master.c's run_system) and the Python reference loop give the same
    J values at the reference design and the hardest corner, to 1e-12 relative."""
    if compiled_loop()[0] is None:
        pytest.skip(f"no compiled loop on this machine: {compiled_loop()[1]}")
    with Evaluator.open(split_study(0.01), halfcar_split) as evaluator:
        assert evaluator.runner.loop_info["loop"] == "compiled"
        compiled = [evaluator.objectives(x) for x in DESIGNS.values()]
        evaluator.runner.use_compiled_loop = False
        python = [evaluator.objectives(x) for x in DESIGNS.values()]
        assert evaluator.runner.loop_info["loop"] == "python"
    for a, b in zip(compiled, python):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0)

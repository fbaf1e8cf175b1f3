"""A single FMU at its old speed in the one stack (issue 30): a component fed by the study alone
(every input external, of one unit) is sent rows made once per simulation (StepPlan.R: its
inputs' values, then the derivatives it takes, in its call's order), which both loops read as
they are; nothing of its inputs is worked out step by step. Anything else (a connected input,
a unit conversion) keeps the general per-step path."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim_opt.fmi import compiled, python_loop
from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.plan import EXTERNAL, FRESH, Wiring, plan_steps
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.stack import read_outputs, simulate_plan

GRID = Grid(1.0, 0.1, 2)


def road() -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    t = GRID.times
    return np.sin(3 * t), (np.full(t.size, 0.5), 3 * np.cos(3 * t), -9 * np.sin(3 * t))


def test_a_component_fed_by_the_study_alone_gets_its_values_and_derivatives_as_rows_in_call_order():
    u, (ramp, initial, curvature) = road()
    w = np.cos(GRID.times)
    one = Wiring("", 2, 2, ((7, "u", EXTERNAL), (9, "w", EXTERNAL)), ((8, "y"),))
    plan = plan_steps(GRID, [one], {"u": u, "w": w}, {"u": (ramp, initial, curvature)})
    (c,) = plan.components
    assert c.row_start == 0
    assert c.der_vr.tolist() == [7, 7] and c.der_order.tolist() == [1, 2]  # u alone has rates: orders 1 and 2
    np.testing.assert_array_equal(plan.R, np.column_stack([u, w, initial, curvature]))
    # at interpolation 1 (a component refusing second derivatives) the ramp's slope alone
    plan = plan_steps(GRID, [Wiring("", 2, 1, one.inputs, one.outputs)], {"u": u, "w": w},
                      {"u": (ramp, initial, curvature)})
    assert plan.components[0].der_order.tolist() == [1]
    np.testing.assert_array_equal(plan.R, np.column_stack([u, w, ramp]))


def test_a_connected_component_or_one_converting_units_works_out_its_inputs_per_step():
    u, _ = road()
    source = Wiring("A", 2, 0, ((0, "A.u", EXTERNAL),), ((1, "A.y"),))
    consumer = Wiring("B", 2, 2, ((0, "A.y", FRESH),), ((1, "B.z"),))
    plan = plan_steps(GRID, [source, consumer], {"A.u": u}, {})
    a, b = plan.components
    assert (a.row_start, b.row_start) == (0, -1) and plan.R.shape == (GRID.n_steps + 1, 1)
    assert b.der_vr.tolist() == [0, 0] and b.der_order.tolist() == [1, 2]  # made once, not per step
    converted = Wiring("A", 2, 0, source.inputs, source.outputs, conversions=((1000.0, 0.0),))
    assert plan_steps(GRID, [converted], {"A.u": u}, {}).components[0].row_start == -1


def test_the_arguments_made_once_per_layout_and_those_of_each_simulation_make_one_call():
    from test_compiled_loop import system_values
    values = system_values()
    once = {name: values.pop(name) for name in ("version", "in_vr", "in_start", "out_vr", "t")}
    assert compiled.c_arguments("run_system", values, compiled.c_values("run_system", once)) == \
        compiled.c_arguments("run_system", {**values, **once})
    with pytest.raises(TypeError, match="missing in_start, in_vr, out_vr, t$"):
        compiled.c_arguments("run_system", values, compiled.c_values("run_system", {"version": once["version"]}))


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_a_single_fmu_is_sent_its_rows_without_reading_the_signal_table(native_fmu: Path, loop: str, monkeypatch):
    # the study's signals spoilt in S after planning: a fed FMU's inputs come from its rows alone,
    # and the Python loop works out no input value at any step
    u, rates = road()
    monkeypatch.setattr(python_loop, "input_values", lambda *a: pytest.fail("input values worked out per step"))
    results = []
    with FmuRunner(native_fmu) as runner:
        wiring, read_as = runner.wiring(["u"], ["y", "area", "last_du"])
        for spoil in (False, True):
            plan = plan_steps(GRID, [wiring], {"u": u}, {"u": rates})
            if spoil:
                plan.S[:, plan.signals.index("u")] = np.nan
            assert simulate_plan([runner], plan, [{"p": 0.9, "q": 1.0}], compiled=loop == "compiled") is None
            results.append(read_outputs(plan, read_as, ["y", "area", "last_du"], "native.fmu", []))
    np.testing.assert_array_equal(results[0], results[1])
    assert np.abs(results[0]).max() > 0

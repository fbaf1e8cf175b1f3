"""One co-simulation stack (issue 30): a single FMU is a system of one component whose inputs
are all external, planned, initialised and stepped by the same code as a system; so a system
may hold what one FMU may be (an FMI 1.0 component, FMI 3 Float32 inputs and outputs), each
component giving in a system what it gives alone."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.plan import EXTERNAL, Wiring, plan_steps
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system_runner import SystemRunner
from native_fmus import FMI1_XML, NATIVE_XML, build_native_fmu, stop3_xml, write_ssp

FMUS = Path(__file__).parent / "fmus"


def test_one_fmu_fed_by_the_study_gets_its_inputs_where_they_change_and_is_read_at_the_output_points():
    grid = Grid(1.0, 0.1, 2)
    held = np.where(grid.times >= 0.45, 1.0, 0.0)  # one change, before the step from 0.5 s
    one = Wiring("", 2, 0, ((7, "u", EXTERNAL),), ((8, "y"),))
    plan = plan_steps(grid, [one], {"u": held}, {})
    (c,) = plan.components
    assert np.flatnonzero(plan.changed[0]).tolist() == [5]  # row 0 is set at initialisation
    assert c.every == 2 and not c.in_der.any()
    # with rates where it interpolates: derivatives every step, so its inputs too
    rates = {"u": (np.ones(11), np.ones(11), np.zeros(11))}
    plan = plan_steps(grid, [Wiring("", 2, 2, one.inputs, one.outputs)], {"u": held}, rates)
    assert plan.changed[0].all() and plan.components[0].in_der.all() and plan.components[0].second_order


def test_a_component_whose_outputs_feed_a_connection_is_read_at_every_step():
    grid = Grid(1.0, 0.1, 2)
    source = Wiring("A", 2, 0, ((0, "A.u", EXTERNAL),), ((1, "A.y"),))
    consumer = Wiring("B", 2, 0, ((0, "A.y", 2),), ((1, "B.area"),))
    plan = plan_steps(grid, [source, consumer], {"A.u": np.zeros(11)}, {})
    a, b = plan.components
    assert (a.every, b.every) == (1, 2)
    assert plan.changed[1].all()  # a connection's value changes from step to step


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("one-stack")
    return {"fmi1": build_native_fmu(FMUS / "fmi1_cs.c", FMI1_XML, "fmi1cs", d / "fmi1cs.fmu"),
            "float32": build_native_fmu(FMUS / "stop_fmi3.c", stop3_xml(), "stop3", d / "stop3.fmu"),
            "native": build_native_fmu(FMUS / "native_fmi2.c", NATIVE_XML, "native", d / "native.fmu")}


def alone(fmu: Path, grid: Grid, parameters: dict[str, float], u: np.ndarray, outputs: list[str]) -> np.ndarray:
    with FmuRunner(fmu) as runner:
        return runner.simulate(grid=grid, parameters=parameters, inputs={"u": u}, outputs=outputs)


@pytest.mark.slow
@pytest.mark.parametrize("kind, parameters, outputs", [
    ("fmi1", {"k": 0.7, "y0": 1.0}, ["y"]),
    ("float32", {"t_stop": 5.0}, ["y", "u_seen"]),
], ids=["FMI 1.0", "Float32"])
def test_a_system_holds_a_component_the_compiled_loop_does_not_cover_and_gets_its_single_fmu_result(
        built: dict[str, Path], tmp_path: Path, kind: str, parameters: dict[str, float], outputs: list[str]) -> None:
    """F (FMI 1.0, or FMI 3 with a Float32 input and output) fed by the study, its y feeding a
    native FMU B that integrates it: F's y is in the system what it is alone, bit for bit, in
    the Python loop (which the runner says, and why), and B integrates it. A system reads an
    output of direct feed-through again once its inputs are set (u_seen: u(t_k) at t_k, as
    Float32), where one FMU alone reads it after the step (u held across it: u(t_k-1))."""
    grid = Grid(2.0, 0.05)
    u = 0.3 + np.sin(2 * np.pi * 1.7 * grid.times) / 3.0
    ssp = write_ssp(tmp_path / f"{kind}.ssp", {"F": built[kind], "B": built["native"]}, [("F.y", "B.u")])
    with SystemRunner(ssp) as runner:
        Y = runner.simulate(grid=grid, parameters={f"F.{k}": v for k, v in parameters.items()} | {"B.p": 0.9},
                            inputs={"F.u": u}, outputs=[f"F.{o}" for o in outputs] + ["B.area"])
        info = runner.loop_info
    assert info["loop"] == "python" and info["reason"].startswith("FMI 1.0" if kind == "fmi1" else "Float32")
    by_itself = alone(built[kind], grid, parameters, u, outputs)
    np.testing.assert_array_equal(Y[:, 0], by_itself[:, 0])
    if kind == "float32":
        np.testing.assert_array_equal(Y[:, 1], u.astype(np.float32).astype(float))
        np.testing.assert_array_equal(by_itself[1:, 1], u[:-1].astype(np.float32).astype(float))
    y = Y[:, 0]
    assert Y[-1, -1] == pytest.approx(np.trapezoid(y, grid.times), rel=1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_system_of_one_fmu_gives_the_single_fmus_result(built: dict[str, Path], tmp_path: Path,
                                                          compiled: bool) -> None:
    grid = Grid(1.0, 0.01, 5)
    u = np.cos(3 * grid.times)
    ssp = write_ssp(tmp_path / "one.ssp", {"A": built["native"]}, [], {"A": {"p": 2.0}})
    with SystemRunner(ssp) as system, FmuRunner(built["native"]) as single:
        system.use_compiled_loop = single.use_compiled_loop = compiled
        in_system = system.simulate(grid=grid, parameters={"A.q": 1.5}, inputs={"A.u": u},
                                    outputs=["A.area", "A.y", "A.u_mid"])
        by_itself = single.simulate(grid=grid, parameters={"p": 2.0, "q": 1.5}, inputs={"u": u},
                                    outputs=["area", "y", "u_mid"])
    np.testing.assert_array_equal(in_system, by_itself)
    assert np.abs(in_system).max() > 0

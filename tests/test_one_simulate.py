"""One simulate for both runners (issue 30): FmuRunner.simulate is the stack's call with one
component, SystemRunner.simulate its call with many (fmi/stack.py Stack.simulate); so the names
are wired once however many designs follow, and a component that refuses second input
derivatives is run again with first ones, alone or in a system, with the same numbers."""
from __future__ import annotations

import gc
import weakref
from pathlib import Path

import numpy as np
import pytest

from cosim_opt.fmi.model import Grid
from cosim_opt.fmi.runner import FmuRunner
from cosim_opt.fmi.system_runner import SystemRunner
from native_fmus import write_ssp

GRID = Grid(1.0, 0.01, 5)


def road(prefix: str = "") -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, ...]]]:
    t = GRID.times
    u = np.sin(3 * t)
    return {f"{prefix}u": u}, {f"{prefix}u": (np.append(np.diff(u) / GRID.step_s, 0.0), 3 * np.cos(3 * t),
                                              -9 * np.sin(3 * t))}


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_component_that_refuses_second_derivatives_gets_first_ones_alone_and_in_a_system_alike(
        first_order_fmu: Path, tmp_path: Path, compiled: bool) -> None:
    ssp = write_ssp(tmp_path / "one.ssp", {"A": first_order_fmu}, [])
    with SystemRunner(ssp) as system, FmuRunner(first_order_fmu) as single:
        system.use_compiled_loop = single.use_compiled_loop = compiled
        inputs, rates = road()
        with pytest.warns(RuntimeWarning, match=r"^native.fmu refuses second input derivatives"):
            alone = single.simulate(grid=GRID, parameters={"p": 0.9}, inputs=inputs, outputs=["u_mid", "y"],
                                    input_rates=rates)
        inputs, rates = road("A.")
        with pytest.warns(RuntimeWarning, match=r"^component A of one.ssp refuses second input derivatives"):
            in_system = system.simulate(grid=GRID, parameters={"A.p": 0.9}, inputs=inputs,
                                        outputs=["A.u_mid", "A.y"], input_rates=rates)
        assert not single.second_order_inputs and system.second_order == {"A": False}
        assert single.loop_info["input_derivatives"] == system.loop_info["input_derivatives"]
        again = system.simulate(grid=GRID, parameters={"A.p": 0.9}, inputs=inputs, outputs=["A.u_mid", "A.y"],
                                input_rates=rates)  # no second warning: warnings are errors here
    np.testing.assert_array_equal(in_system, alone)
    np.testing.assert_array_equal(again, alone)
    assert np.abs(alone).max() > 0


def test_each_set_of_names_is_wired_once_for_any_number_of_designs(native_fmu: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []

    def counted(cls: type) -> None:
        wiring = cls.wiring

        def wire(self: object, inputs: list[str], outputs: list[str]) -> object:
            calls.append(cls.__name__)
            return wiring(self, inputs, outputs)
        monkeypatch.setattr(cls, "wiring", wire)
    counted(FmuRunner)
    counted(SystemRunner)
    ssp = write_ssp(tmp_path / "chain.ssp", {"A": native_fmu, "B": native_fmu}, [("A.y", "B.u")])
    with SystemRunner(ssp) as system, FmuRunner(native_fmu) as single:
        for p in (0.9, 1.0, 1.1):
            single.simulate(grid=GRID, parameters={"p": p}, inputs=road()[0], outputs=["y"])
            system.simulate(grid=GRID, parameters={"A.p": p}, inputs=road("A.")[0], outputs=["B.y"])
        single.simulate(grid=GRID, parameters={"p": 0.9}, inputs=road()[0], outputs=["y", "area"])
    assert calls == ["FmuRunner", "SystemRunner", "FmuRunner"]


def test_a_runner_dropped_without_close_is_freed_at_once(native_fmu: Path) -> None:
    # the stack holds no runner: no reference cycle keeps one (and its unpacked files) until a collection
    gc.disable()
    try:
        runner = FmuRunner(native_fmu)
        runner.simulate(grid=GRID, parameters={"p": 0.9}, inputs=road()[0], outputs=["y"])
        alive = weakref.ref(runner)
        del runner
        assert alive() is None
    finally:
        gc.enable()


def test_a_design_that_succeeds_reads_no_log(native_fmu: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    # the FMUs log into C: their messages are read from it for a failed design alone
    monkeypatch.setattr(FmuRunner, "problem_log", lambda self: pytest.fail("the log read for a design that ran"))
    ssp = write_ssp(tmp_path / "chain.ssp", {"A": native_fmu, "B": native_fmu}, [("A.y", "B.u")])
    with SystemRunner(ssp) as system, FmuRunner(native_fmu) as single:
        assert np.isfinite(single.simulate(grid=GRID, parameters={"p": 0.9}, inputs=road()[0], outputs=["y"])).all()
        assert np.isfinite(system.simulate(grid=GRID, parameters={"A.p": 0.9}, inputs=road("A.")[0],
                                           outputs=["B.y"])).all()

"""The compiled co-simulation loop (master.c) gives the Python reference loop's answers exactly,
keeps its failure reports, refuses wrong arguments with a Python error, and falls back to the
Python loop, saying so in the runner's loop_info (no warning), where it cannot be built."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim_opt.fmi import compiled as compiled_module
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.study import paper_study
from cosim_opt.problem.study_file import load_study

FMUS = Path(__file__).resolve().parent / "fmus"


def both_loops(study, fmu, x, outputs):
    with Evaluator.open(study, fmu) as evaluator:
        assert evaluator.runner.loop_info["loop"] == "compiled", "the compiled loop should build on this machine"
        in_c = evaluator.response(x, outputs).outputs
        evaluator.runner.use_compiled_loop = False
        assert evaluator.runner.loop_info["loop"] == "python"
        in_python = evaluator.response(x, outputs).outputs
    return in_c, in_python


@pytest.mark.parametrize("case", ["halfcar, rate and curvature inputs", "native, input derivatives 1 and 2",
                                  "quarter car, FMI 3.0"])
def test_the_compiled_loop_gives_the_python_loops_answer(case, halfcar_fmu, native_fmu, quartercar3_fmu):
    if case.startswith("halfcar"):
        study, fmu, x = paper_study(), halfcar_fmu, np.array([7000.0, 12000.0, 1500.0, 800.0, 120000.0, 70000.0])
        outputs = ["acc_front", "defl_rear", "tyre_load_front", "theta"]
    elif case.startswith("native"):
        study, fmu, x, outputs = load_study(FMUS / "native.toml"), native_fmu, np.array([0.9, 1.2]), ["area", "u_mid", "y"]
    else:
        study, fmu = load_study(FMUS / "quartercar.toml"), quartercar3_fmu
        x, outputs = np.array([20000.0, 1500.0]), None
    compiled, python = both_loops(study, fmu, x, outputs)
    assert compiled.keys() == python.keys()
    for name in compiled:
        np.testing.assert_array_equal(compiled[name], python[name])  # the same calls: the same bits
        assert np.abs(compiled[name]).max() > 0


def test_a_failure_in_the_compiled_loop_names_the_call_and_the_time(native_fmu):
    from cosim_opt.errors import SimulationError
    with Evaluator.open(load_study(FMUS / "native.toml"), native_fmu) as evaluator:
        with pytest.raises(SimulationError, match=r"fmi2DoStep failed with status 3 \(ERROR\) at t = 0.05 s") as e:
            evaluator.objectives(np.array([0.1, 1.0]))
    assert (e.value.function, e.value.status, e.value.time_s) == ("fmi2DoStep", "ERROR", 0.05)


def test_without_a_compiler_the_python_loop_runs_and_the_runner_says_why(halfcar_fmu, monkeypatch):
    monkeypatch.setattr(compiled_module, "_compiled", None)
    monkeypatch.setattr(compiled_module, "_unavailable", None)
    monkeypatch.setattr(compiled_module.shutil, "which", lambda name: None)
    monkeypatch.setenv("PATH", "")
    with Evaluator.open(paper_study(), halfcar_fmu) as evaluator:
        first = evaluator.objectives(evaluator.reference_design)  # no warning: pytest makes them errors
        info = evaluator.runner.loop_info
    assert info["loop"] == "python" and info["reason"] == "no C compiler (cc, gcc) on PATH"
    np.testing.assert_allclose(first, [26.2486, 30.2760, 0.408284, 0.412755], rtol=1e-5)
    monkeypatch.setattr(compiled_module, "_unavailable", None)  # let the next test build it again


def test_a_native_half_car_driven_through_input_derivatives_meets_the_exact_road(halfcar_native_fmu):
    # orders 1 and 2 every step: the reference design's J1..J4 within 0.05 % of SPEC's exact-road values
    with Evaluator.open(load_study(FMUS / "halfcar_native.toml"), halfcar_native_fmu) as evaluator:
        assert evaluator.runner.can_interpolate_inputs and evaluator.runner.second_order_inputs
        values = evaluator.objectives(evaluator.reference_design)
    np.testing.assert_allclose(values, [26.249, 30.277, 0.4083, 0.4128], rtol=5e-4)


def test_a_native_fmi3_fmu_runs_in_the_compiled_loop_as_in_the_python_loop(native3_fmu):
    from cosim_opt.errors import SimulationError
    study = load_study(FMUS / "native3.toml")
    compiled, python = both_loops(study, native3_fmu, np.array([0.7]), ["y", "area"])
    for name in ("y", "area"):
        np.testing.assert_array_equal(compiled[name], python[name])
    t = np.arange(101) * 0.01
    np.testing.assert_allclose(compiled["y"], 0.7 * t, rtol=1e-12, atol=1e-15)
    road = np.where((t >= 0.5) & (t <= 0.75), 0.04 * (1 - np.cos(8 * np.pi * t)), 0.0)
    np.testing.assert_allclose(compiled["area"][1:], np.cumsum(road[:-1]) * 0.01, atol=1e-15)  # held across steps
    with Evaluator.open(study, native3_fmu) as evaluator:
        with pytest.raises(SimulationError, match=r"fmi3DoStep failed with status 3 \(ERROR\) at t = 0.05 s") as e:
            evaluator.objectives(np.array([0.1]))
    assert "planted FMI 3 error" in str(e.value)


def system_values(**changes):
    """run_system's named values for one FMI 3 component: one input fed, two outputs read."""
    n = 10
    i32, u32 = np.int32, np.uint32
    values = dict(component=np.ones(1, np.uintp), version=np.full(1, 3, i32), set_real=np.full(1, 2, np.uintp),
                  set_derivatives=np.zeros(1, np.uintp), do_step=np.full(1, 3, np.uintp),
                  get_real=np.full(1, 4, np.uintp), interp=np.zeros(1, i32), in_start=np.array([0, 1], i32),
                  in_vr=np.zeros(1, u32), in_sig=np.zeros(1, i32), in_kind=np.zeros(1, i32), in_der=np.zeros(1, np.uint8),
                  der_start=np.zeros(2, i32), der_vr=np.zeros(0, u32), der_order=np.zeros(0, i32),
                  row_start=np.zeros(1, i32), R=np.zeros((n + 1, 1)), n_rows=1, changed=np.ones(n + 1, np.uint8), every=np.ones(1, i32), out_start=np.array([0, 2], i32),
                  out_vr=np.array([1, 2], u32), out_sig=np.array([1, 2], i32), ref_start=np.zeros(2, i32),
                  ref_vr=np.zeros(0, u32), ref_sig=np.zeros(0, i32), in_gain=np.ones(1), in_offset=np.zeros(1),
                  S=np.zeros((n + 1, 3)), D1=np.zeros((n + 1, 1)), D2=np.zeros((n + 1, 1)), n_ext=1, n_sig=3,
                  n_steps=n, t=np.arange(n + 1) * 0.1, h=0.1, who=np.zeros(1, i32), where=np.zeros(1, i32),
                  which=np.zeros(1, i32), stopped_at=np.zeros(1))
    values.update(changes)
    return {k: v for k, v in values.items() if v is not None}


def test_the_signature_table_turns_named_values_into_the_c_arguments():
    args = compiled_module.c_arguments("run_system", system_values())
    table = compiled_module.SIGNATURES["run_system"]
    assert len(args) == len(table) == 41  # master.c's run_system takes 41 parameters
    by_name = {a.name: v for a, v in zip(table, args)}
    assert by_name["n_comp"] == 1  # sizes come from the arrays
    assert by_name["h"] == 0.1 and by_name["n_steps"] == 10
    values = system_values()
    values["S"].flags.writeable = False  # an array that cannot be written goes in too
    addresses = compiled_module.c_arguments("run_system", values)
    assert all(address == values[a.name].ctypes.data for a, address in zip(table, addresses) if a.dtype is not None)


@pytest.mark.parametrize("change, message", [
    ({"S": np.zeros((11, 3), np.float32)}, "S must be a C-ordered float64 array, not float32 array"),
    ({"in_vr": [0]}, "in_vr must be a C-ordered uint32 array, not list"),
    ({"S": np.zeros((3, 11)).T}, "S must be a C-ordered float64 array"),
    ({"n_steps": 10.0}, "n_steps must be an int, not float"),
    ({"h": "0.1"}, "h must be a number, not str"),
    ({"get_real": None}, "missing get_real"),
    ({"n_comp": 1}, "unexpected n_comp"),
])
def test_a_wrong_argument_to_the_compiled_loop_is_a_python_error(change, message):
    with pytest.raises(TypeError, match=message):
        compiled_module.c_arguments("run_system", system_values(**change))

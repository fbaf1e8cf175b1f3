"""FMUs of every kind (issue 23): an FMU that asks to stop, FMI 1.0 co-simulation, FMI 3
Float32 inputs, model exchange through FMPy's CVODE; and the checks made before anything runs
(variable types, a fixed internal step, case-blind name suggestions)."""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim_opt.errors import SimulationError, StudyError
from cosim_opt.fmi.model import step_problem
from cosim_opt.fmi.runner import FmuRunner, Grid, read_variables
from cosim_opt.problem.fmu_checks import fmu_problems
from cosim_opt.problem.evaluator import Evaluator
from cosim_opt.problem.names import suggest
from cosim_opt.problem.study_file import study_from_dict
from native_fmus import FMI1_XML, build_native_fmu, oscillator_xml, stop2_xml, stop3_xml

FMUS = Path(__file__).parent / "fmus"


def study(objective: str = "y", step_s: float = 0.01, stop_time_s: float = 1.0, parameter: str = "t_stop",
          low: float = 0.1, high: float = 2.0, inputs: list[dict[str, Any]] | None = None) -> Any:
    return study_from_dict({
        "name": "kinds", "simulation": {"stop_time_s": stop_time_s, "step_s": step_s, "output_interval_s": step_s},
        "inputs": inputs or [], "design_variables": [{"parameter": parameter, "low": low, "high": high}],
        "objectives": [{"name": "f", "output": objective, "metric": "peak"}]})


def model_description(xml: str, tmp_path: Path) -> Any:
    from fmpy import read_model_description
    path = tmp_path / "modelDescription.xml"
    path.write_text(xml)
    return read_model_description(str(path))


# -- checks before anything runs (fast: model descriptions only) ------------------------------

def test_close_name_suggestions_ignore_case():
    assert "'mu'" in suggest("Mu", ["mu", "k", "c"])
    assert "'Damping'" in suggest("dampnig", ["Damping", "mass"])
    assert suggest("zzz", ["mu", "k"]) == ""


def test_an_objective_on_an_integer_output_is_refused_before_it_runs(tmp_path):
    for xml, output, kind in ((stop2_xml(), "count", "Integer"), (stop3_xml(), "n", "Int32")):
        variables = read_variables(model_description(xml, tmp_path))
        problems = fmu_problems(study(objective=output), variables, fmu_name="m.fmu")
        assert f"objective f: '{output}' is of type {kind} in m.fmu; a metric measures only Real, Float64, " \
               "Float32 outputs or locals" in problems
        assert fmu_problems(study(objective="y"), variables, fmu_name="m.fmu") == []


def test_a_step_off_the_fmus_fixed_internal_step_is_refused_with_the_step_it_needs(tmp_path):
    md = model_description(stop3_xml(fixed_step_s=0.01), tmp_path)
    problem = step_problem(md, 0.015, "m.fmu")
    assert problem is not None and "step_s = 0.015 is not a whole multiple of m.fmu's fixed step 0.01 s (its " \
        "fixedInternalStepSize): use step_s = 0.01" in problem
    for fine in (0.01, 0.02):
        assert step_problem(md, fine, "m.fmu") is None
    # an FMI 2 FMU that cannot handle a variable step: its DefaultExperiment's step
    md2 = model_description(stop2_xml(variable_step=False, step_s=0.01), tmp_path)
    assert "fixed step 0.01 s (the step of its DefaultExperiment" in (step_problem(md2, 0.005, "m.fmu") or "")
    md2 = model_description(stop2_xml(variable_step=True, step_s=0.01), tmp_path)
    assert step_problem(md2, 0.005, "m.fmu") is None


# -- built FMUs ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("kinds")
    return {
        "stop2": build_native_fmu(FMUS / "stop_fmi2.c", stop2_xml(), "stop2", d / "stop2.fmu"),
        "stop2_silent": build_native_fmu(FMUS / "stop_fmi2.c", stop2_xml(), "stop2", d / "stop2_silent.fmu",
                                         defines=("NO_TERMINATED_STATUS",)),
        "stop3": build_native_fmu(FMUS / "stop_fmi3.c", stop3_xml(), "stop3", d / "stop3.fmu"),
        "fmi1": build_native_fmu(FMUS / "fmi1_cs.c", FMI1_XML, "fmi1cs", d / "fmi1cs.fmu"),
        "me": build_native_fmu(FMUS / "oscillator_me.c", oscillator_xml(co_simulation=False), "oscillator",
                               d / "osc_me.fmu"),
        "both": build_native_fmu(FMUS / "oscillator_me.c", oscillator_xml(co_simulation=True), "oscillator",
                                 d / "osc_both.fmu"),
    }


@pytest.mark.slow
@pytest.mark.parametrize("fmu", ["stop2", "stop3"])
def test_an_fmu_that_asks_to_stop_fails_its_design_with_that_reason_in_both_loops(fmus, fmu):
    outcomes = []
    for compiled in (True, False):
        with Evaluator.open(study(), fmus[fmu]) as evaluator:
            evaluator.runner.use_compiled_loop = compiled
            stopped = evaluator.evaluate(np.array([0.335]))
            whole = evaluator.evaluate(np.array([1.5]))  # asks to stop after the end: runs through
            assert evaluator.runner.loop_info["loop"] == ("compiled" if compiled else "python")
        assert stopped.status == "failed"
        assert "the FMU terminated at t = 0.335 s" in stopped.error
        assert stopped.fmi is not None and stopped.fmi.time_s == pytest.approx(0.335)
        assert stopped.fmi.function is None  # no FMI call failed: the FMU asked
        assert whole.status == "ok" and whole.f[0] == pytest.approx(1.0)  # peak of y = t
        outcomes.append((stopped.error, stopped.fmi))
    assert outcomes[0] == outcomes[1]


@pytest.mark.slow
def test_a_discard_from_an_fmu_that_does_not_say_it_terminated_is_a_stepping_failure(fmus):
    for compiled in (True, False):
        with Evaluator.open(study(), fmus["stop2_silent"]) as evaluator:
            evaluator.runner.use_compiled_loop = compiled
            failed = evaluator.evaluate(np.array([0.335]))
        assert failed.status == "failed" and "terminated" not in failed.error
        assert failed.fmi.function == "fmi2DoStep" and failed.fmi.status == "DISCARD"
        assert failed.fmi.time_s == pytest.approx(0.33)


@pytest.mark.slow
def test_an_fmi3_float32_input_is_set_as_float32(fmus):
    grid = Grid(1.0, 0.01)
    u = 0.3 + np.sin(2 * np.pi * 1.7 * grid.times) / 3.0
    with FmuRunner(fmus["stop3"]) as runner:
        Y = runner.simulate(grid=grid, parameters={"t_stop": 5.0}, inputs={"u": u}, outputs=["y", "u_seen"])
        assert runner.loop_info["loop"] == "python" and "Float32" in runner.loop_info["reason"]
    np.testing.assert_allclose(Y[:, 0], grid.times, atol=1e-12)
    # the u held across the step that ends at t_k is u(t_k-1), rounded to the nearest float32
    np.testing.assert_array_equal(Y[1:, 1], u[:-1].astype(np.float32).astype(float))
    assert not np.array_equal(Y[1:, 1], u[:-1])  # float32 rounding shows: not set as a double


@pytest.mark.slow
def test_an_fmi1_co_simulation_fmu_runs_in_the_python_loop(fmus):
    grid = Grid(2.0, 0.05)
    u = np.where(grid.times >= 0.5, 1.0, 0.0)  # a step of u at 0.5 s, held across each step
    with FmuRunner(fmus["fmi1"]) as runner:
        assert runner.loop_info["loop"] == "python" and runner.loop_info["reason"].startswith("FMI 1.0")
        for k in (2.0, 0.7):  # a second design: a fresh instance (this FMU cannot reset)
            Y = runner.simulate(grid=grid, parameters={"k": k, "y0": 1.0}, inputs={"u": u}, outputs=["y"])
            t = grid.times
            exact = np.where(t <= 0.5, np.exp(-k * t),
                             1 / k + (np.exp(-k * 0.5) - 1 / k) * np.exp(-k * (t - 0.5)))
            np.testing.assert_allclose(Y[:, 0], exact, rtol=1e-12, atol=1e-14)


def oscillator_reference(t_out: np.ndarray, t_in: np.ndarray, u: np.ndarray, *, k: float, c: float,
                         x0: float) -> tuple[np.ndarray, int]:
    """x at t_out by scipy's solve_ivp (the input linearly interpolated), and x's zero crossings."""
    def rhs(t: float, s: np.ndarray) -> list[float]:
        return [s[1], float(np.interp(t, t_in, u)) - k * s[0] - c * s[1]]

    def crossing(t: float, s: np.ndarray) -> float:
        return float(s[0])

    sol = solve_ivp(rhs, (0.0, t_out[-1]), [x0, 0.0], t_eval=t_out, events=crossing, rtol=1e-10, atol=1e-12,
                    method="DOP853", max_step=0.01)
    return sol.y[0], len(sol.t_events[0])


@pytest.mark.slow
def test_a_model_exchange_fmu_runs_through_cvode_with_its_state_events(fmus):
    grid = Grid(3.0, 0.01, output_every=5)
    forced = 0.5 * np.sin(2 * np.pi * 0.8 * grid.times)
    with FmuRunner(fmus["me"]) as runner:
        info = runner.loop_info
        assert info["loop"] == "python" and "model exchange" in info["reason"] and "CVode" in info["reason"]
        for k in (40.0, 15.0):
            free_x, free_crossings = oscillator_reference(grid.output_times, grid.times, 0 * forced, k=k, c=0.5, x0=0.1)
            x, crossings = oscillator_reference(grid.output_times, grid.times, forced, k=k, c=0.5, x0=0.1)
            Y = runner.simulate(grid=grid, parameters={"k": k, "c": 0.5, "x0": 0.1}, inputs={"u": 0 * forced},
                                outputs=["x", "crossings"])
            assert Y.shape == (grid.output_times.size, 2)
            np.testing.assert_allclose(Y[:, 0], free_x, atol=2e-5)  # CVODE's tolerance: 1e-6 relative
            assert Y[-1, 1] == free_crossings > 3  # every zero crossing found as a state event
            Y = runner.simulate(grid=grid, parameters={"k": k, "c": 0.5, "x0": 0.1}, inputs={"u": forced},
                                outputs=["x", "crossings"])
            # FMPy refreshes the input only where it evaluates event indicators (model_exchange.py):
            # the response to the input is followed to within a fifth of its size, not to 2e-5
            assert np.abs(Y[:, 0] - x).max() < 0.2 * np.abs(x - free_x).max()
            assert Y[-1, 1] == crossings


@pytest.mark.slow
def test_an_fmu_with_both_interfaces_keeps_co_simulation(fmus):
    grid = Grid(2.0, 0.001, output_every=10)
    with FmuRunner(fmus["both"]) as runner:
        assert runner.loop_info["loop"] == "compiled"
        Y = runner.simulate(grid=grid, parameters={"k": 40.0, "c": 1.0, "x0": 0.1}, inputs={}, outputs=["x", "crossings"])
    x, crossings = oscillator_reference(grid.output_times, grid.times, np.zeros(grid.times.size), k=40.0, c=1.0, x0=0.1)
    np.testing.assert_allclose(Y[:, 0], x, atol=1e-9)
    assert Y[-1, 1] == crossings


@pytest.mark.slow
def test_a_model_exchange_fmu_in_a_study_and_its_failure(fmus):
    s = study(objective="x", parameter="k", low=10.0, high=50.0, stop_time_s=2.0,
              inputs=[{"input": "u", "signal": "sine", "amplitude": 0.2, "frequency_hz": 1.0}])
    with Evaluator.open(s, fmus["me"]) as evaluator:
        ok = evaluator.evaluate(np.array([30.0]))
        assert ok.status == "ok" and 0.09 < ok.f[0] < 0.2  # starts at x0 = 0.1, forced by 0.2 N
        failed = evaluator.evaluate(np.array([float("nan")]))  # k = NaN: CVODE cannot integrate it
        assert failed.status == "failed" and failed.error
    with pytest.raises(StudyError, match="'crossingz'.*did you mean 'crossings'"):
        Evaluator.open(study(objective="crossingz", parameter="k"), fmus["me"])


@pytest.mark.slow
def test_a_model_exchange_fmu_that_asks_to_stop_fails_where_it_asked(fmus):
    grid = Grid(3.0, 0.01)
    with FmuRunner(fmus["me"]) as runner:
        with pytest.raises(SimulationError, match="the FMU terminated at t = ") as stopped:
            runner.simulate(grid=grid, parameters={"k": 40.0, "c": 0.5, "x0": 0.1, "stop_after": 3.0},
                            inputs={}, outputs=["x"])
    sol = solve_ivp(lambda t, s: [s[1], -40.0 * s[0] - 0.5 * s[1]], (0.0, 3.0), [0.1, 0.0], rtol=1e-10, atol=1e-12,
                    events=lambda t, s: s[0])
    assert stopped.value.time_s == pytest.approx(sol.t_events[0][2], abs=1e-4)  # the third zero crossing

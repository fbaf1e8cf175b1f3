"""fullcar.fmu, driven through plain fmpy in a process of its own, against SPEC section 10's
equations integrated by scipy and, for equal left and right roads, against half cars.

Two different PythonFMU FMUs cannot share a process (PITFALLS): this session may load
halfcar.fmu, so every call on fullcar.fmu runs in one spawned worker. This module imports
nothing from fmu_src at its top, so the worker runs the FMU's own copy of its modules.
"""
from __future__ import annotations

import math
import multiprocessing
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

pytestmark = pytest.mark.slow
Worker = Callable[..., Any]  # in_worker: call(worker_function, *args) in the FMU's process

SPEC = dict(M=1200.0, I_pitch=2100.0, I_roll=460.0, a=1.2, b=1.4, track_front=1.5, track_rear=1.5,
            m_front=40.0, m_rear=35.0, k_front=20000.0, k_rear=18000.0, c_front=1500.0, c_rear=1500.0,
            kt_front=200000.0, kt_rear=200000.0)
G = 9.80665
CORNERS = ("fl", "fr", "rl", "rr")
DESIGNS = {
    "spec": {},
    "skewed": dict(track_front=1.6, track_rear=1.4, m_front=45.0, k_front=30000.0, k_rear=12000.0,
                   c_front=800.0, c_rear=2500.0, kt_front=150000.0, I_roll=380.0),
    "undamped-stiff": dict(c_front=0.0, c_rear=0.0, k_front=40000.0, k_rear=40000.0, kt_rear=300000.0),
}
SPEED = 20.0
STEP = 0.01
STOP = 3.0
COMPARED = ("acc_heave", "acc_pitch", "acc_roll", *(f"travel_{c}" for c in CORNERS),
            *(f"tyre_defl_{c}" for c in CORNERS), "heave", "pitch", "roll")


# -- the worker: every FMU call happens here ----------------------------------------------
_DRIVERS: dict[str, Any] = {}


def _driver(fmu: str) -> Any:
    if fmu not in _DRIVERS:
        from conftest import PlainFmpyDriver
        _DRIVERS[fmu] = PlainFmpyDriver(Path(fmu))
    return _DRIVERS[fmu]


def worker_run(fmu: str, step_s: float, stop_s: float, parameters: dict[str, float],
               inputs: dict[str, np.ndarray] | None, outputs: tuple[str, ...]) -> np.ndarray:
    return np.asarray(_driver(fmu).run(step_s, stop_s, parameters, inputs, outputs))


def worker_where_the_slave_modules_came_from(fmu: str) -> list[str]:
    driver = _driver(fmu)
    driver.run(0.01, 0.01, {}, None, ())
    return [sys.modules[name].__file__ or "" for name in ("fullcar", "fullcar_dynamics")] + [driver.unzipdir]


def worker_refusal(fmu: str, name: str, value: float, input_value: bool) -> tuple[list[str], list[float], str]:
    """Set a bad parameter (before initialisation) or input (after one step): the error
    messages logged, two outputs after initialisation, and what the next doStep raised."""
    from fmpy.fmi1 import FMICallException
    driver = _driver(fmu)
    f, vr = driver.fmu, driver.vr
    driver.log.clear()
    f.reset()
    if not input_value:
        f.setReal([vr[name]], [value])
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    outputs = f.getReal([vr["acc_heave"], vr["travel_rr"]])
    time = 0.0
    if input_value:
        f.doStep(0.0, STEP)
        f.setReal([vr[name]], [value])
        time = STEP
    raised = ""
    try:
        f.doStep(time, STEP)
    except FMICallException as e:
        raised = str(e)
    return [msg for status, msg in driver.log if status >= 3], outputs, raised


def worker_corrected(fmu: str, name: str, bad: float, good: float) -> tuple[float, list[float]]:
    """Set a bad value, then a good one, and step: the value read back and two outputs."""
    driver = _driver(fmu)
    f, vr = driver.fmu, driver.vr
    f.reset()
    f.setReal([vr[name]], [bad])
    f.setReal([vr[name]], [good])
    f.setupExperiment(startTime=0.0)
    f.setReal([vr["roll_0"]], [0.01])
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, STEP)  # raises if still refused
    return f.getReal([vr[name]])[0], f.getReal([vr["roll"], vr["acc_roll"]])


def worker_roll_rate_drift(fmu: str, roll_inertia_after_first_step: float | None) -> float:
    driver = _driver(fmu)
    f, vr = driver.fmu, driver.vr
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.setReal([vr["roll_0"]], [0.02])
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, STEP)
    rate = f.getReal([vr["roll_rate"]])[0]
    if roll_inertia_after_first_step is not None:
        f.setReal([vr["I_roll"]], [roll_inertia_after_first_step])
    f.doStep(STEP, STEP)
    return float(f.getReal([vr["roll_rate"]])[0] - rate)


@pytest.fixture(scope="module")
def fullcar_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import build_fmu
    return build_fmu.build_fullcar(tmp_path_factory.mktemp("fullcar") / "fullcar.fmu")


@pytest.fixture(scope="module")
def in_worker(fullcar_fmu: Path) -> Iterator[Worker]:
    """call(worker_function, *args): worker_function(fmu, *args) in the FMU's own process."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield lambda function, *args: pool.submit(function, str(fullcar_fmu), *args).result(timeout=300)


def run(in_worker: Worker, parameters: dict[str, float], inputs: dict[str, np.ndarray] | None,
        outputs: tuple[str, ...] = COMPARED, step_s: float = STEP, stop_s: float = STOP) -> np.ndarray:
    return in_worker(worker_run, step_s, stop_s, parameters, inputs, outputs)


# -- the independent reference: SPEC section 10 written out again -------------------------
def corners(p: dict[str, float]) -> list[tuple[float, float, float, float, float, float]]:
    """(lever +forward, offset +left, unsprung mass, spring, damper, tyre) per corner."""
    front = (p["m_front"], p["k_front"], p["c_front"], p["kt_front"])
    rear = (p["m_rear"], p["k_rear"], p["c_rear"], p["kt_rear"])
    return [(p["a"], p["track_front"] / 2, *front), (p["a"], -p["track_front"] / 2, *front),
            (-p["b"], p["track_rear"] / 2, *rear), (-p["b"], -p["track_rear"] / 2, *rear)]


def full_car_rhs(t: float, x: np.ndarray, p: dict[str, float], road: Callable[[float], np.ndarray]) -> np.ndarray:
    z, th, phi, vz, vth, vphi = x[0], x[1], x[2], x[7], x[8], x[9]
    zr = road(t)
    dx = np.empty(14)
    dx[:7] = x[7:]
    heave = pitch = roll = 0.0
    for i, (l, y, m, k, c, kt) in enumerate(corners(p)):
        force = k * (x[3 + i] - z - l * th - y * phi) + c * (x[10 + i] - vz - l * vth - y * vphi)
        heave, pitch, roll = heave + force, pitch + l * force, roll + y * force
        dx[10 + i] = (kt * (zr[i] - x[3 + i]) - force) / m
    dx[7:10] = heave / p["M"], pitch / p["I_pitch"], roll / p["I_roll"]
    return dx


def integrated(rhs: Callable[..., np.ndarray], t: np.ndarray, x0: np.ndarray, args: tuple[Any, ...]) -> np.ndarray:
    """The states at t from solve_ivp (DOP853, rtol 1e-11), restarted at every t: the FMU's road
    is one quadratic across each step, its slope and curvature jumping at the step's end, and
    an 8th-order method that steps across such a jump is only as accurate as where its steps
    happen to fall. Integrated in one go, that moved with the last bits of the error estimate:
    OpenBLAS's kernels for another CPU (OPENBLAS_CORETYPE=Sandybridge) made the reference, not
    the FMU (1e-13 apart between kernels), 1.8e-7 off in the half car's acc_pitch instead of
    3e-10. Within a step the right-hand side is smooth and the reference good to its rtol."""
    X = [np.asarray(x0, dtype=float)]
    for t0, t1 in zip(t[:-1], t[1:]):
        sol = solve_ivp(rhs, (t0, t1), X[-1], args=args, method="DOP853", rtol=1e-11, atol=1e-13, max_step=0.005)
        assert sol.success
        X.append(sol.y[:, -1])
    return np.array(X)


def reference(p: dict[str, float], road: Callable[[float], np.ndarray], t: np.ndarray,
              x0: np.ndarray | None = None) -> np.ndarray:
    """The COMPARED outputs at t, integrated (DOP853, rtol 1e-11, restarted at every t)."""
    X = integrated(full_car_rhs, t, np.zeros(14) if x0 is None else x0, (p, road))
    acc = np.array([full_car_rhs(tk, xk, p, road)[7:10] for tk, xk in zip(t, X)])
    travel = np.column_stack([X[:, 3 + i] - X[:, 0] - l * X[:, 1] - y * X[:, 2]
                              for i, (l, y, *_) in enumerate(corners(p))])
    tyre = X[:, 3:7] - np.array([road(tk) for tk in t])
    return np.column_stack([acc, travel, tyre, X[:, 0:3]])


def bump(t: float, start_s: float, length_s: float, height_m: float) -> float:
    inside = 0 <= t - start_s <= length_s
    return height_m / 2 * (1 - math.cos(2 * math.pi * (t - start_s) / length_s)) if inside else 0.0


def left_track(t: float) -> float:
    return bump(t, 0.5, 0.25, 0.05) + bump(t, 1.8, 0.1, -0.02)  # a long bump, then a short dip


def right_track(t: float) -> float:
    return bump(t, 0.62, 0.2, 0.03)


def wheel_roads(p: dict[str, float], left: Callable[[float], float] = left_track,
                right: Callable[[float], float] = right_track) -> Callable[[float], np.ndarray]:
    """(fl, fr, rl, rr) heights: the rear wheels follow the front ones by wheelbase / speed."""
    delay = (p["a"] + p["b"]) / SPEED
    return lambda t: np.array([left(t), right(t), left(t - delay), right(t - delay)])


def quadratic_inputs(road: Callable[[float], np.ndarray], step_s: float = STEP,
                     stop_s: float = STOP) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The road as the quadratic through its heights at each step's start, middle and end."""
    t = np.arange(int(round(stop_s / step_s)) + 1) * step_s
    z0 = np.array([road(tk) for tk in t])
    zm = np.array([road(tk + step_s / 2) for tk in t])
    z1 = np.vstack([z0[1:], z0[-1:]])
    slope, curvature = (-3 * z0 + 4 * zm - z1) / step_s, 4 * (z0 - 2 * zm + z1) / step_s**2
    slope[-1], curvature[-1] = 0.0, 0.0
    inputs = {}
    for i, c in enumerate(CORNERS):
        inputs[f"zr_{c}"], inputs[f"dzr_{c}"], inputs[f"ddzr_{c}"] = z0[:, i], slope[:, i], curvature[:, i]
    return t, inputs


def piecewise_quadratic(t: np.ndarray, inputs: dict[str, np.ndarray]) -> Callable[[float], np.ndarray]:
    h = t[1] - t[0]

    def road(tt: float) -> np.ndarray:
        k = min(int(tt / h + 1e-9), len(t) - 1)
        s = tt - t[k]
        return np.array([inputs[f"zr_{c}"][k] + s * inputs[f"dzr_{c}"][k] + 0.5 * s * s * inputs[f"ddzr_{c}"][k]
                         for c in CORNERS])
    return road


def worst_error(fmu: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per output: max |fmu - ref| over the samples / max |ref| (signed and pointwise, so a
    sign flip or a time shift fails)."""
    return np.abs(fmu - ref).max(axis=0) / np.abs(ref).max(axis=0)


# -- the interface -------------------------------------------------------------------------
def test_fmu_passes_fmpy_validation_and_runs_its_own_modules(fullcar_fmu: Path, in_worker: Worker) -> None:
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fullcar_fmu)) == []
    *files, unzipdir = in_worker(worker_where_the_slave_modules_came_from)
    assert all(Path(f).is_relative_to(unzipdir) for f in files), files


def test_interface_names_units_and_start_values(fullcar_fmu: Path) -> None:
    from fmpy import read_model_description
    md = read_model_description(str(fullcar_fmu))
    v = {x.name: x for x in md.modelVariables}
    for name, value in SPEC.items():
        assert v[name].causality == "parameter" and v[name].variability == "tunable"
        assert float(v[name].start) == value and v[name].unit and v[name].description
    initial = ["heave_0", "pitch_0", "roll_0", *(f"zu_{c}_0" for c in CORNERS)]
    for name in (*initial, "g"):
        assert v[name].causality == "parameter" and v[name].variability == "fixed"
    assert [float(v[n].start) for n in initial] == [0.0] * 7 and float(v["g"].start) == G
    inputs = [x.name for x in md.modelVariables if x.causality == "input"]
    assert inputs == [f"{kind}_{c}" for kind in ("zr", "dzr", "ddzr") for c in CORNERS]
    assert {v[f"{kind}_fl"].unit for kind in ("zr", "dzr", "ddzr")} == {"m", "m/s", "m/s2"}
    outputs = {x.name: x.unit for x in md.modelVariables if x.causality == "output"}
    assert {k: outputs[k] for k in ("acc_heave", "acc_pitch", "acc_roll", "pitch", "roll", "travel_fl",
                                    "tyre_defl_rr", "tyre_load_rl", "zu_fr_rate")} == {
        "acc_heave": "m/s2", "acc_pitch": "rad/s2", "acc_roll": "rad/s2", "pitch": "rad", "roll": "rad",
        "travel_fl": "m", "tyre_defl_rr": "m", "tyre_load_rl": "N", "zu_fr_rate": "m/s"}
    assert len(outputs) == 29 and all(outputs.values())
    assert all(v[n].description for n in outputs)
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 4.5, 0.01)
    assert md.coSimulation is not None and md.modelExchange is None


# -- accuracy ------------------------------------------------------------------------------
@pytest.mark.parametrize("design", DESIGNS, ids=list(DESIGNS))
def test_the_fmu_matches_an_independent_integration_over_a_bump_road(in_worker: Worker, design: str) -> None:
    # the FMU's step is exact (a matrix exponential): what is left is the reference's own error at
    # rtol 1e-11, measured at most 1.2e-10 of an output's peak (the undamped design's rear tyre;
    # 5e-12 for the others), the same with OpenBLAS's and numpy's kernels for an older CPU
    p = {**SPEC, **DESIGNS[design]}
    t, inputs = quadratic_inputs(wheel_roads(p))
    fmu = run(in_worker, DESIGNS[design], inputs)
    ref = reference(p, piecewise_quadratic(t, inputs), t)
    assert np.abs(ref[:, 2]).max() > 0.5 and np.abs(ref[:, 1]).max() > 0.5  # the road rolls and pitches the car
    worst = worst_error(fmu, ref)
    assert np.all(worst < 1e-9), dict(zip(COMPARED, worst))


def test_the_quadratic_road_is_close_to_the_exact_road(in_worker: Worker) -> None:
    # the road's description across a step is the only approximation left at a 10 ms step
    t, inputs = quadratic_inputs(wheel_roads(SPEC))
    fmu = run(in_worker, {}, inputs)
    exact = reference(SPEC, wheel_roads(SPEC), t)
    worst = worst_error(fmu, exact)
    assert np.all(worst < 1e-3), dict(zip(COMPARED, worst))  # measured 2.5e-4 of an output's peak


def test_long_communication_steps_are_as_exact(in_worker: Worker) -> None:
    t, inputs = quadratic_inputs(wheel_roads(SPEC), step_s=0.05)
    fmu = run(in_worker, {}, inputs, step_s=0.05)
    ref = reference(SPEC, piecewise_quadratic(t, inputs), t)
    assert np.all(worst_error(fmu, ref) < 1e-9)  # measured 8e-12: no sub-steps needed, the step is exact


def test_a_free_roll_and_pitch_decay_from_an_initial_state(in_worker: Worker) -> None:
    t = np.arange(201) * STEP
    x0 = np.zeros(14)
    x0[1], x0[2], x0[5] = 0.01, -0.03, 0.004  # pitch, roll, rear-left wheel
    fmu = run(in_worker, {"pitch_0": 0.01, "roll_0": -0.03, "zu_rl_0": 0.004}, None, stop_s=2.0)
    ref = reference(SPEC, lambda tt: np.zeros(4), t, x0)
    assert np.all(worst_error(fmu, ref) < 1e-9)  # measured 5.5e-12


# -- the half-car limit --------------------------------------------------------------------
def doubled_half_car(p: dict[str, float]) -> dict[str, float]:
    return dict(M=p["M"], I=p["I_pitch"], mf=2 * p["m_front"], mr=2 * p["m_rear"], a=p["a"], b=p["b"],
                kf1=2 * p["k_front"], kr1=2 * p["k_rear"], bf=2 * p["c_front"], br=2 * p["c_rear"],
                kf2=2 * p["kt_front"], kr2=2 * p["kt_rear"])


def linear_half_car_rhs(t: float, x: np.ndarray, p: dict[str, float],
                        road: Callable[[float], np.ndarray]) -> np.ndarray:
    """A linear 4-DOF half car (pitch front up), written here: SPEC section 1 with sin th = th."""
    zc, th, z1, z2, vzc, vth, vz1, vz2 = x
    z01, z02 = road(t)
    ff = p["kf1"] * (z1 - zc - p["a"] * th) + p["bf"] * (vz1 - vzc - p["a"] * vth)
    fr = p["kr1"] * (z2 - zc + p["b"] * th) + p["br"] * (vz2 - vzc + p["b"] * vth)
    return np.array([vzc, vth, vz1, vz2, (ff + fr) / p["M"], (ff * p["a"] - fr * p["b"]) / p["I"],
                     (p["kf2"] * (z01 - z1) - ff) / p["mf"], (p["kr2"] * (z02 - z2) - fr) / p["mr"]])


SYMMETRIC = ("heave", "pitch", "acc_heave", "acc_pitch", "travel_fl", "travel_rl", "tyre_defl_fl", "tyre_defl_rl")
MIRRORED = ("roll", "acc_roll", "roll_rate", "travel_fr", "travel_rr", "tyre_defl_fr", "tyre_defl_rr")


@pytest.mark.parametrize("design", ["spec", "skewed"])
def test_equal_left_and_right_roads_keep_the_roll_zero_and_make_a_linear_half_car(in_worker: Worker,
                                                                                   design: str) -> None:
    p = {**SPEC, **DESIGNS[design]}
    t, inputs = quadratic_inputs(wheel_roads(p, left_track, left_track))
    out = run(in_worker, DESIGNS[design], inputs, SYMMETRIC + ("pitch_rate",) + MIRRORED)
    fmu, pitch_rate, mirrored = out[:, :len(SYMMETRIC)], out[:, len(SYMMETRIC)], out[:, len(SYMMETRIC) + 1:]
    # roll, its acceleration and its rate stay at rounding level (measured 1e-16 of pitch's)
    pitch_scale = np.abs(np.column_stack([fmu[:, 1], fmu[:, 3], pitch_rate])).max(axis=0)
    assert np.all(np.abs(mirrored[:, :3]) <= 1e-12 * pitch_scale)
    np.testing.assert_allclose(mirrored[:, 3:], fmu[:, 4:], rtol=0, atol=1e-12 * np.abs(fmu[:, 4:]).max())
    half = doubled_half_car(p)
    road = piecewise_quadratic(t, inputs)
    X = integrated(linear_half_car_rhs, t, np.zeros(8), (half, lambda tt: road(tt)[[0, 2]]))
    acc = np.array([linear_half_car_rhs(tk, xk, half, lambda tt: road(tt)[[0, 2]])[4:6] for tk, xk in zip(t, X)])
    ref = np.column_stack([X[:, 0], X[:, 1], acc, X[:, 2] - X[:, 0] - p["a"] * X[:, 1],
                           X[:, 3] - X[:, 0] + p["b"] * X[:, 1], X[:, 2] - road_heights(t, road, 0),
                           X[:, 3] - road_heights(t, road, 2)])
    worst = worst_error(fmu, ref)
    assert np.all(worst < 1e-9), dict(zip(SYMMETRIC, worst))  # measured 5.1e-12, on every kernel (integrated)


def road_heights(t: np.ndarray, road: Callable[[float], np.ndarray], corner: int) -> np.ndarray:
    return np.array([road(tk)[corner] for tk in t])


def test_equal_roads_match_the_projects_nonlinear_half_car_where_its_angles_are_small(in_worker: Worker) -> None:
    # the project's half car (halfcar_dynamics) is nonlinear in the pitch: on a 2.5 mm bump its
    # pitch stays below 1e-3 rad, where sin th - th is 1e-7 of th, so the two must agree closely
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu_src"))
    from halfcar_dynamics import OUTPUT_NAMES, HalfCarIntegrator
    small = lambda tt: left_track(tt) / 20  # noqa: E731
    t, inputs = quadratic_inputs(wheel_roads(SPEC, small, small))
    fmu = run(in_worker, {}, inputs, ("heave", "pitch", "travel_fl", "travel_rl"))
    half = HalfCarIntegrator(doubled_half_car(SPEC))
    half.set_state([0.0] * 8, 0.0, 0.0)
    rows = [half.outputs]
    for k in range(len(t) - 1):
        half.advance(STEP, *(inputs[n][k] for n in ("zr_fl", "zr_rl", "dzr_fl", "dzr_rl", "ddzr_fl", "ddzr_rl")))
        rows.append(half.outputs)
    columns = [OUTPUT_NAMES.index(n) for n in ("zc", "theta", "defl_front", "defl_rear")]
    ref = np.array(rows)[:, columns]
    assert np.abs(ref[:, 1]).max() < 1e-3
    worst = worst_error(fmu, ref)
    assert np.all(worst < 2e-6), worst  # measured 3.3e-7 (pitch): its sin th and its own scheme


# -- statics, tunables, bad input ----------------------------------------------------------
def test_a_flat_road_keeps_the_car_at_rest_on_its_static_tyre_loads(fullcar_fmu: Path, in_worker: Worker) -> None:
    from fmpy import read_model_description
    zero = {f"zr_{c}": np.zeros(101) for c in CORNERS}
    names = [x.name for x in read_model_description(str(fullcar_fmu)).modelVariables if x.causality == "output"]
    out = dict(zip(names, run(in_worker, {}, zero, tuple(names), stop_s=1.0).T))
    loads = np.array([out.pop(f"tyre_load_{c}") for c in CORNERS])
    assert all(np.all(v == 0.0) for v in out.values())
    front = G * (SPEC["M"] * SPEC["b"] / (SPEC["a"] + SPEC["b"]) / 2 + SPEC["m_front"])
    rear = G * (SPEC["M"] * SPEC["a"] / (SPEC["a"] + SPEC["b"]) / 2 + SPEC["m_rear"])
    np.testing.assert_allclose(loads, np.tile([[front], [front], [rear], [rear]], (1, 101)), rtol=1e-14)


def test_tunable_parameter_changes_mid_run_take_effect(in_worker: Worker) -> None:
    # a near-infinite roll inertia set between steps freezes the roll rate
    assert abs(in_worker(worker_roll_rate_drift, 1e9)) < 1e-3 * abs(in_worker(worker_roll_rate_drift, None))


BAD = [("M", 0.0), ("I_roll", -460.0), ("track_rear", 0.0), ("a", -1.2), ("kt_front", 0.0), ("c_rear", -1.0),
       ("k_front", math.nan), ("roll_0", math.inf)]


@pytest.mark.parametrize("name,value", BAD)
def test_a_bad_parameter_is_named_in_the_log_and_the_fmu_refuses_to_step(in_worker: Worker, name: str,
                                                                         value: float) -> None:
    messages, outputs, raised = in_worker(worker_refusal, name, value, False)
    assert any(f"parameter {name} = {value!r}" in m for m in messages), messages
    assert np.all(np.isnan(outputs)) and "discard" in raised.lower()
    _, inputs = quadratic_inputs(wheel_roads(SPEC))  # the same instance, reset, simulates normally
    assert np.all(np.isfinite(run(in_worker, {}, inputs)))


@pytest.mark.parametrize("name,value", [("zr_fl", math.nan), ("dzr_rr", math.inf), ("ddzr_fr", -math.inf)])
def test_a_bad_input_fails_the_step_and_is_named_in_the_log(in_worker: Worker, name: str, value: float) -> None:
    messages, _, raised = in_worker(worker_refusal, name, value, True)
    assert any(f"input {name} = {value!r}" in m for m in messages), messages
    assert "discard" in raised.lower()


def test_a_corrected_parameter_lifts_the_refusal(in_worker: Worker) -> None:
    value, (roll, acc_roll) = in_worker(worker_corrected, "I_roll", -1.0, 500.0)
    assert value == 500.0
    assert 0 < roll < 0.01 and acc_roll < 0  # released from 0.01 rad, the roll springs back

"""halfcar.fmu, driven through plain fmpy, against the SPEC's equations integrated by scipy."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.integrate import solve_ivp

TABLE_1 = dict(M=580.0, I=910.0, mf=40.0, mr=30.0, a=1.25, b=1.45,
               kf1=10000.0, kr1=10000.0, bf=1000.0, br=1000.0, kf2=100000.0, kr2=100000.0)
BOUNDS = dict(kf1=(5000.0, 15000.0), kr1=(5000.0, 15000.0), bf=(500.0, 2000.0),
              br=(500.0, 2000.0), kf2=(50000.0, 150000.0), kr2=(50000.0, 150000.0))
OUTPUTS = ("acc_front", "acc_rear", "defl_front", "defl_rear")
ROAD_INPUTS = ("z01", "z02", "dz01", "dz02", "ddz01", "ddz02")
AMPLITUDE = 0.08
SPEED = 30.0


def corner(pattern: str) -> dict[str, float]:
    """A design at a corner of the bounds: pattern 'LHLHLH' picks low/high per variable."""
    return {name: BOUNDS[name][0 if c == "L" else 1] for name, c in zip(BOUNDS, pattern)}


# -- the independent reference: SPEC section 1, written out again -----------------------
def half_car_rhs(t, x, p, road):
    zc, th, z1, z2, vzc, vth, vz1, vz2 = x
    z01, z02 = road(t)
    ff = p["kf1"] * (z1 - zc - p["a"] * np.sin(th)) + p["bf"] * (vz1 - vzc - p["a"] * vth * np.cos(th))
    fr = p["kr1"] * (z2 - zc + p["b"] * np.sin(th)) + p["br"] * (vz2 - vzc + p["b"] * vth * np.cos(th))
    return np.array([
        vzc, vth, vz1, vz2,
        (ff + fr) / p["M"],
        (ff * p["a"] - fr * p["b"]) * np.cos(th) / p["I"],
        (-p["kf2"] * (z1 - z01) - ff) / p["mf"],
        (-p["kr2"] * (z2 - z02) - fr) / p["mr"],
    ])


def reference_outputs(p, road, t_samples, x0=None, rhs=half_car_rhs):
    """acc_front, acc_rear, defl_front, defl_rear at t_samples, from solve_ivp (rtol 1e-10)."""
    x0 = np.zeros(8) if x0 is None else x0
    sol = solve_ivp(rhs, (0.0, t_samples[-1]), x0, args=(p, road), method="DOP853",
                    rtol=1e-10, atol=1e-12, t_eval=t_samples, max_step=0.005)
    assert sol.success
    X = sol.y.T
    acc = np.array([rhs(t, x, p, road)[4:6] for t, x in zip(t_samples, X)])
    a, b = p["a"], p["b"]
    return np.column_stack([acc[:, 0] + a * acc[:, 1], acc[:, 0] - b * acc[:, 1],
                            X[:, 2] - X[:, 0] - a * np.sin(X[:, 1]),
                            X[:, 3] - X[:, 0] + b * np.sin(X[:, 1])])


def bump(t):
    in_window = (0.5 <= t <= 0.75) or (3.0 <= t <= 3.25)
    return AMPLITUDE / 2 * (1 - math.cos(8 * math.pi * t)) if in_window else 0.0


def exact_road(p):
    delay = (p["a"] + p["b"]) / SPEED
    return lambda t: (bump(t), bump(t - delay))


def road_inputs(p, step_s, stop_s=4.5):
    """FMU inputs for the exact road sampled at the communication points, rates = secant slopes."""
    t = np.arange(int(round(stop_s / step_s)) + 1) * step_s
    road = exact_road(p)
    z = np.array([road(tk) for tk in t])
    rates = np.vstack([np.diff(z, axis=0) / step_s, [0.0, 0.0]])
    return t, {"z01": z[:, 0], "z02": z[:, 1], "dz01": rates[:, 0], "dz02": rates[:, 1]}


def piecewise_linear_road(t, inputs):
    return lambda tt: (np.interp(tt, t, inputs["z01"]), np.interp(tt, t, inputs["z02"]))


def quadratic_road_inputs(p, step_s, stop_s=4.5):
    """The exact road as a quadratic across each step, through its heights at the step's start,
    middle and end: heights, initial slopes and curvatures (written again here, not the tool's)."""
    t = np.arange(int(round(stop_s / step_s)) + 1) * step_s
    road = exact_road(p)
    z0 = np.array([road(tk) for tk in t])
    zm = np.array([road(tk + step_s / 2) for tk in t])
    z1 = np.vstack([z0[1:], z0[-1:]])
    slope = (-3 * z0 + 4 * zm - z1) / step_s
    curvature = 4 * (z0 - 2 * zm + z1) / step_s**2
    slope[-1], curvature[-1] = 0.0, 0.0
    inputs = {"z01": z0[:, 0], "z02": z0[:, 1], "dz01": slope[:, 0], "dz02": slope[:, 1],
              "ddz01": curvature[:, 0], "ddz02": curvature[:, 1]}
    return t, inputs


def piecewise_quadratic_road(t, inputs):
    h = t[1] - t[0]

    def road(tt):
        k = min(int(tt / h + 1e-9), len(t) - 1)
        s = tt - t[k]
        return tuple(inputs[z][k] + s * inputs["d" + z][k] + 0.5 * s * s * inputs["dd" + z][k] for z in ("z01", "z02"))
    return road


def norms(samples):
    return np.linalg.norm(samples, axis=0)


def assert_same_signals(fmu, ref, tolerance):
    """Pointwise, signed, per output: |fmu - ref| <= tolerance * max |ref| at every sample
    (a sign flip or a time shift fails, which a comparison of norms would miss)."""
    scale = np.abs(ref).max(axis=0)
    worst = np.abs(fmu - ref).max(axis=0) / scale
    assert np.all(worst <= tolerance), f"worst pointwise error / max |ref| per output: {worst}"


# -- the interface -----------------------------------------------------------------------
def test_fmu_passes_fmpy_validation(halfcar_fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(halfcar_fmu)) == []


def test_interface_names_units_and_start_values(halfcar_fmu):
    from fmpy import read_model_description
    md = read_model_description(str(halfcar_fmu))
    v = {x.name: x for x in md.modelVariables}
    for name, value in TABLE_1.items():
        assert v[name].causality == "parameter" and v[name].variability == "tunable"
        assert float(v[name].start) == value
        assert v[name].unit and v[name].description
    for name in ("zc_0", "theta_0", "z1_0", "z2_0"):
        assert v[name].causality == "parameter" and float(v[name].start) == 0.0
    for name in ROAD_INPUTS:
        assert v[name].causality == "input" and float(v[name].start) == 0.0
    assert v["ddz01"].unit == "m/s2"
    assert {v["z01"].unit, v["dz01"].unit, v["acc_front"].unit, v["theta"].unit} == {"m", "m/s", "m/s2", "rad"}
    assert v["g"].causality == "parameter" and v["g"].variability == "fixed" and float(v["g"].start) == 9.80665
    outputs = {x.name for x in md.modelVariables if x.causality == "output"}
    assert outputs == {"acc_front", "acc_rear", "defl_front", "defl_rear", "tyre_defl_front",
                       "tyre_defl_rear", "zc", "theta", "z1", "z2", "zc_dot", "theta_dot",
                       "z1_dot", "z2_dot", "tyre_load_front", "tyre_load_rear"}
    assert v["tyre_load_front"].unit == "N"
    assert all(v[n].unit for n in outputs)
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 4.5, 0.01)
    assert md.coSimulation is not None and md.modelExchange is None


def test_outputs_read_together_or_with_other_variables_are_the_same_values(halfcar_fmu, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(halfcar_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(halfcar_fmu), str(tmp_path / "x")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="car")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["z01"], vr["dz01"]], [0.01, 0.5])
    for k in range(20):
        fmu.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
    outputs = ["acc_front", "defl_rear", "tyre_load_front", "z1_dot"]
    together = fmu.getReal([vr[n] for n in outputs])
    one_by_one = [fmu.getReal([vr[n]])[0] for n in outputs]
    mixed = fmu.getReal([vr["kf1"], vr[outputs[0]], vr["z01"], vr[outputs[1]]])
    fmu.terminate()
    fmu.freeInstance()
    assert together == one_by_one and all(v != 0.0 for v in together)
    assert mixed == [10000.0, together[0], 0.01, together[1]]


# -- accuracy ----------------------------------------------------------------------------
DESIGNS = {"reference": {}, "all-low": corner("LLLLLL"), "all-high": corner("HHHHHH"),
           "soft-body-stiff-tyre": corner("LLHHHH"), "mixed": corner("HLLHLH")}


@pytest.mark.parametrize("design", DESIGNS, ids=list(DESIGNS))
def test_own_integration_error_is_below_3e_6_pointwise(fmpy_driver, design):
    # measured: at most 2.2e-6 of each output's peak (all-high), ~4e-7 for the reference design
    p = {**TABLE_1, **DESIGNS[design]}
    t, inputs = road_inputs(p, 0.01)
    fmu = fmpy_driver.run(0.01, 4.5, DESIGNS[design], inputs, OUTPUTS)
    ref = reference_outputs(p, piecewise_linear_road(t, inputs), t)
    assert_same_signals(fmu, ref, 3e-6)
    np.testing.assert_allclose(norms(fmu), norms(ref), rtol=1e-5)


@pytest.mark.parametrize("design", ["reference", "all-high"])
def test_a_quadratic_road_is_integrated_exactly_across_each_step(fmpy_driver, design):
    p = {**TABLE_1, **DESIGNS[design]}
    t, inputs = quadratic_road_inputs(p, 0.01)
    fmu = fmpy_driver.run(0.01, 4.5, DESIGNS[design], inputs, OUTPUTS)
    ref = reference_outputs(p, piecewise_quadratic_road(t, inputs), t)
    assert_same_signals(fmu, ref, 3e-6)  # the FMU's own error, on the road its inputs describe


def test_the_quadratic_road_brings_the_reference_design_within_0_05_percent_of_the_exact_road(fmpy_driver):
    t = np.arange(451) * 0.01
    exact = norms(reference_outputs(TABLE_1, exact_road(TABLE_1), t))
    _, quadratic = quadratic_road_inputs(TABLE_1, 0.01)
    ours = norms(fmpy_driver.run(0.01, 4.5, {}, quadratic, OUTPUTS))
    np.testing.assert_allclose(ours, exact, rtol=1e-4)  # measured 2e-5; the goal is 5e-4 (SPEC: 26.249, ...)
    np.testing.assert_allclose(exact, [26.249, 30.277, 0.4083, 0.4128], rtol=2e-4)
    _, linear = road_inputs(TABLE_1, 0.01)
    ramp = norms(fmpy_driver.run(0.01, 4.5, {}, linear, OUTPUTS))
    assert np.max(np.abs(ramp / exact - 1)) > 4e-3  # a ramp across each step is off by ~0.5 %


def test_long_communication_steps_are_substepped(fmpy_driver):
    # a 0.05 s step: the FMU sub-steps internally and stays as accurate
    p = TABLE_1
    t, inputs = road_inputs(p, 0.05)
    fmu = fmpy_driver.run(0.05, 4.5, {}, inputs, OUTPUTS)
    ref = reference_outputs(p, piecewise_linear_road(t, inputs), t)
    assert_same_signals(fmu, ref, 3e-6)


def test_reference_design_against_the_exact_road(fmpy_driver):
    t = np.arange(451) * 0.01
    ref = norms(reference_outputs(TABLE_1, exact_road(TABLE_1), t))
    # the SPEC's reading: J ~ (26.25, 30.28, 0.408, 0.413) for the reference design
    np.testing.assert_allclose(ref, [26.25, 30.28, 0.408, 0.413], rtol=2e-3)
    _, inputs = road_inputs(TABLE_1, 0.01)
    coarse = norms(fmpy_driver.run(0.01, 4.5, {}, inputs, OUTPUTS))
    np.testing.assert_allclose(coarse, ref, rtol=1e-2)
    _, inputs = road_inputs(TABLE_1, 0.001)
    fine = fmpy_driver.run(0.001, 4.5, {}, inputs, OUTPUTS)[::10]
    np.testing.assert_allclose(norms(fine), ref, rtol=5e-4)


def linearised_rhs(t, x, p, road):
    zc, th, z1, z2, vzc, vth, vz1, vz2 = x
    z01, z02 = road(t)
    ff = p["kf1"] * (z1 - zc - p["a"] * th) + p["bf"] * (vz1 - vzc - p["a"] * vth)
    fr = p["kr1"] * (z2 - zc + p["b"] * th) + p["br"] * (vz2 - vzc + p["b"] * vth)
    return np.array([vzc, vth, vz1, vz2, (ff + fr) / p["M"], (ff * p["a"] - fr * p["b"]) / p["I"],
                     (-p["kf2"] * (z1 - z01) - ff) / p["mf"], (-p["kr2"] * (z2 - z02) - fr) / p["mr"]])


def test_free_pitch_response_is_nonlinear(fmpy_driver):
    t = np.arange(301) * 0.01
    x0 = np.zeros(8)
    x0[1] = 0.3
    flat = lambda tt: (0.0, 0.0)  # noqa: E731
    ref = norms(reference_outputs(TABLE_1, flat, t, x0))
    linear = norms(reference_outputs(TABLE_1, flat, t, x0, rhs=linearised_rhs))
    fmu = norms(fmpy_driver.run(0.01, 3.0, {"theta_0": 0.3}, None, OUTPUTS))
    np.testing.assert_allclose(fmu, ref, rtol=1e-3)
    # a model linearised in th misses by more than the tolerance: the test can tell them apart
    assert np.max(np.abs(linear / ref - 1)) > 1e-3


def test_the_nonlinear_remainder_is_integrated_to_second_order(fmpy_driver):
    # free pitch from 0.3 rad: the error is the remainder's extrapolation; halving the step
    # must divide it by ~4 (measured 4.9 and 4.5), a first-order scheme would give ~2
    t = np.arange(301) * 0.01
    x0 = np.zeros(8)
    x0[1] = 0.3
    ref = reference_outputs(TABLE_1, lambda tt: (0.0, 0.0), t, x0)
    errors = []
    for h in (0.01, 0.005, 0.0025):
        fmu = fmpy_driver.run(h, 3.0, {"theta_0": 0.3}, None, OUTPUTS)[::int(round(0.01 / h))]
        errors.append(np.abs(fmu - ref).max() / np.abs(ref).max())
    assert errors[0] < 1e-3
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(3.2 < r < 6.5 for r in ratios), (errors, ratios)


def test_zero_road_keeps_every_output_exactly_zero(fmpy_driver):
    outputs = [v for v in fmpy_driver.vr if v not in TABLE_1 and not v.endswith("_0") and v != "g"
               and v not in ROAD_INPUTS and not v.startswith("tyre_load")]
    zero = {k: np.zeros(451) for k in ("z01", "z02", "dz01", "dz02")}
    out = fmpy_driver.run(0.01, 4.5, {}, zero, tuple(outputs))
    assert len(outputs) == 14 and np.all(out == 0.0)
    loads = fmpy_driver.run(0.01, 4.5, {}, zero, ("tyre_load_front", "tyre_load_rear"))
    np.testing.assert_allclose(loads, np.tile([3446.9, 2927.5], (451, 1)), atol=0.05)  # SPEC section 8


@pytest.mark.parametrize("design", ["reference", "all-high"])
def test_tyre_loads_are_the_static_load_plus_the_tyre_force(fmpy_driver, design):
    p = {**TABLE_1, **DESIGNS[design]}
    g = 9.80665
    t, inputs = road_inputs(p, 0.01)
    out = fmpy_driver.run(0.01, 4.5, {**DESIGNS[design], "M": 620.0, "a": 1.2}, inputs,
                          ("tyre_load_front", "tyre_load_rear", "z1", "z2"))
    M, a, b = 620.0, 1.2, p["b"]
    front = g * (M * b / (a + b) + p["mf"]) + p["kf2"] * (inputs["z01"] - out[:, 2])
    rear = g * (M * a / (a + b) + p["mr"]) + p["kr2"] * (inputs["z02"] - out[:, 3])
    np.testing.assert_allclose(out[:, 0], front, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out[:, 1], rear, rtol=1e-12, atol=1e-9)
    assert out[:, 0].min() < front[0] - 500  # the bump really moves the load
    driver_g = fmpy_driver.run(0.01, 0.1, {"g": 0.0}, None, ("tyre_load_front",))
    assert np.all(driver_g == 0.0)  # no gravity, no static load, a flat road: no load


def test_tunable_parameter_changes_mid_run_take_effect(fmpy_driver):
    f, vr = fmpy_driver.fmu, fmpy_driver.vr

    def pitch_rate_drift(inertia_after_first_step):
        f.reset()
        f.setupExperiment(startTime=0.0)
        f.setReal([vr["theta_0"]], [0.05])
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(0.0, 0.01)
        rate = f.getReal([vr["theta_dot"]])[0]
        if inertia_after_first_step is not None:
            f.setReal([vr["I"]], [inertia_after_first_step])
        f.doStep(0.01, 0.01)
        return f.getReal([vr["theta_dot"]])[0] - rate

    # a near-infinite inertia set between steps freezes the pitch rate
    assert abs(pitch_rate_drift(1e9)) < 1e-3 * abs(pitch_rate_drift(None))


# -- bad input ---------------------------------------------------------------------------
BAD_PARAMETERS = [("M", 0.0), ("I", -910.0), ("mf", 0.0), ("a", -1.25), ("kf1", 0.0),
                  ("kr2", -1.0), ("bf", -0.5), ("br", math.nan), ("b", math.inf), ("theta_0", math.nan)]


def error_messages(driver):
    return [msg for status, msg in driver.log if status >= 3]  # fmi2Error or worse


@pytest.mark.parametrize("name,value", BAD_PARAMETERS)
def test_bad_parameter_is_named_in_the_log_and_the_fmu_refuses_to_step(fmpy_driver, name, value):
    f, vr = fmpy_driver.fmu, fmpy_driver.vr
    f.reset()
    f.setReal([vr[name]], [value])
    # the message reaches the importer's logger at once, naming the variable and its value
    assert any(f"parameter {name} = {value!r}" in msg for msg in error_messages(fmpy_driver))
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    assert np.all(np.isnan(f.getReal([vr["acc_front"], vr["defl_rear"]])))  # no made-up numbers
    with pytest.raises(FMICallException, match="discard"):
        f.doStep(0.0, 0.01)
    # the same instance, reset, simulates a valid design normally
    _, inputs = road_inputs(TABLE_1, 0.01)
    out = fmpy_driver.run(0.01, 4.5, {}, inputs, OUTPUTS)
    np.testing.assert_allclose(norms(out), [26.12, 30.14, 0.4075, 0.4120], rtol=1e-3)


def test_a_corrected_parameter_lifts_the_refusal(fmpy_driver):
    f, vr = fmpy_driver.fmu, fmpy_driver.vr
    f.reset()
    f.setReal([vr["kf1"]], [-1.0])
    f.setReal([vr["kf1"]], [12000.0])
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 0.01)
    assert f.getReal([vr["kf1"]]) == [12000.0]


@pytest.mark.parametrize("name,value", [("z01", math.nan), ("dz02", math.inf), ("z02", -math.inf)])
def test_bad_input_fails_the_step_and_is_named_in_the_log(fmpy_driver, name, value):
    f, vr = fmpy_driver.fmu, fmpy_driver.vr
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 0.01)
    f.setReal([vr[name]], [value])
    with pytest.raises(FMICallException, match="discard"):
        f.doStep(0.01, 0.01)
    assert any(f"input {name} = {value!r}" in msg for msg in error_messages(fmpy_driver))


def test_refusals_leave_the_importing_process_healthy(halfcar_fmu):
    # many refused instances, each terminated and freed as a careful host would
    from conftest import PlainFmpyDriver
    for _ in range(30):
        driver = PlainFmpyDriver(halfcar_fmu)
        driver.fmu.setReal([driver.vr["M"]], [-1.0])
        driver.fmu.setupExperiment(startTime=0.0)
        driver.fmu.enterInitializationMode()
        driver.fmu.exitInitializationMode()
        with pytest.raises(FMICallException):
            driver.fmu.doStep(0.0, 0.01)
        driver.close()
    fresh = PlainFmpyDriver(halfcar_fmu)
    _, inputs = road_inputs(TABLE_1, 0.01)
    out = fresh.run(0.01, 4.5, {"bf": 0.0}, inputs, OUTPUTS)  # zero damping is a valid design
    assert np.all(np.isfinite(out)) and norms(out)[0] > 0
    fresh.close()

"""Metrics, against independent references: ISO 2631-1's table of Wk factors, and sines
whose weighted RMS and vibration dose value are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim_opt.problem.metrics import AGGREGATES, METRICS, iso2631_vdv, iso2631_wk_rms, metric_over, window_slice, wk

# ISO 2631-1:1997 Table 3 (SPEC section 7): |Wk| at the one-third-octave centre frequencies
WK_TABLE = {0.5: 0.418, 0.63: 0.459, 0.8: 0.477, 1.0: 0.482, 1.25: 0.485, 1.6: 0.494, 2.0: 0.531,
            2.5: 0.631, 3.15: 0.804, 4.0: 0.967, 5.0: 1.039, 6.3: 1.054, 8.0: 1.036, 10.0: 0.988,
            12.5: 0.902, 16.0: 0.769, 20.0: 0.636, 25.0: 0.513, 31.5: 0.405, 40.0: 0.314}


@pytest.mark.parametrize("f", [f for f in WK_TABLE if f <= 31.5])
def test_the_weighting_matches_the_standards_table(f):
    assert abs(abs(wk(f)) / WK_TABLE[f] - 1) < 0.01


@pytest.mark.parametrize("f", [1.0, 4.0, 8.0, 12.5, 31.5, 40.0])
def test_a_sines_weighted_rms_is_the_table_factor_times_its_rms(f):
    # 100 Hz sampling: 40 Hz is close to the 50 Hz Nyquist frequency, where a bilinear
    # filter would be off by far more than 1 %
    dt = 0.01
    t = np.arange(0, 120, dt)
    x = 2.0 * np.sin(2 * np.pi * f * t)
    assert iso2631_wk_rms(x, dt) == pytest.approx(WK_TABLE[f] * 2.0 / math.sqrt(2), rel=0.01)


def test_a_sines_vibration_dose_value_is_known_in_closed_form():
    # a_w = W A sin(wt): integral of a_w^4 over T = 3/8 (W A)^4 T
    dt, T, f, A = 0.005, 100.0, 5.0, 1.5
    t = np.arange(0, T, dt)
    expected = WK_TABLE[f] * A * (3 * T / 8) ** 0.25
    assert iso2631_vdv(A * np.sin(2 * np.pi * f * t), dt) == pytest.approx(expected, rel=0.01)


def test_no_constant_passes_the_weighting():
    x = np.full(2000, 3.0)
    assert iso2631_wk_rms(x, 0.01) < 0.05 * 3.0  # the 0.4 Hz high-pass: a constant is not vibration


def test_the_plain_metrics():
    x = np.array([1.0, -3.0, 2.0, 0.5])
    assert METRICS["two_norm"](x, 0.01) == pytest.approx(math.sqrt(1 + 9 + 4 + 0.25))
    assert METRICS["rms"](x, 0.01) == pytest.approx(math.sqrt((1 + 9 + 4 + 0.25) / 4))
    assert METRICS["peak"](x, 0.01) == 3.0
    assert METRICS["max"](x, 0.01) == 2.0 and METRICS["min"](x, 0.01) == -3.0


# -- the metrics of issue 23, each against a reference computed another way --------------------
def test_integral_square_of_a_sine_over_whole_periods_is_half_the_duration():
    dt, f, A, periods = 0.001, 2.0, 3.0, 5
    t = np.arange(int(round(periods / f / dt)) + 1) * dt  # both ends on the grid
    assert METRICS["integral_square"](A * np.sin(2 * np.pi * f * t), dt) == pytest.approx(A**2 * periods / f / 2,
                                                                                            rel=1e-9)


def test_integral_abs_of_a_sine_over_whole_periods_is_its_mean_rectified_value():
    dt, f, A, periods = 0.0005, 1.5, 2.0, 3
    T = periods / f
    t = np.arange(int(round(T / dt)) + 1) * dt
    # the trapezoid rule's error on |sin| is O(dt^2): 1e-5 relative here
    assert METRICS["integral_abs"](A * np.sin(2 * np.pi * f * t), dt) == pytest.approx(2 * A * T / np.pi, rel=1e-5)


def test_the_integrals_are_the_trapezoid_rule_as_scipy_computes_it():
    from scipy.integrate import trapezoid
    rng = np.random.default_rng(3)
    x, dt = rng.normal(size=1001), 0.004
    assert METRICS["integral_abs"](x, dt) == pytest.approx(trapezoid(np.abs(x), dx=dt), rel=1e-12)
    assert METRICS["integral_square"](x, dt) == pytest.approx(trapezoid(x**2, dx=dt), rel=1e-12)


def test_a_ramps_mean_final_value_and_peak_to_peak():
    dt = 0.01
    t = np.arange(401) * dt  # 0 .. 4 s
    ramp = 2.0 * t - 1.0  # -1 .. 7
    assert METRICS["mean"](ramp, dt) == pytest.approx((-1.0 + 7.0) / 2, rel=1e-12)
    assert METRICS["final"](ramp, dt) == pytest.approx(7.0)
    assert METRICS["peak_to_peak"](ramp, dt) == pytest.approx(8.0)
    assert METRICS["peak"](ramp, dt) == pytest.approx(7.0) and METRICS["min"](ramp, dt) == pytest.approx(-1.0)


def test_a_sampled_sines_peak_to_peak_is_twice_its_amplitude():
    t = np.arange(0, 2, 0.0125)  # 80 samples a second: the 5 Hz sine's crests are samples
    assert METRICS["peak_to_peak"](0.3 * np.sin(2 * np.pi * 5 * t), 0.0125) == pytest.approx(0.6)


@pytest.mark.parametrize("window", [(0.1, 0.3), (0.0, 4.5), (1.005, 2.0), (0.3, 0.3 + 1e-12), (4.4, 4.5)])
def test_a_window_holds_the_samples_within_it_ends_included(window):
    dt, n = 0.1, 46  # 0 .. 4.5 s
    times = np.linspace(0.0, 4.5, n)  # the same grid, computed another way
    t0, t1 = window
    inside = np.flatnonzero((times >= t0 - 1e-9) & (times <= t1 + 1e-9))
    assert list(range(n)[window_slice(n, dt, window)]) == list(inside)


def test_a_metric_over_a_window_is_the_metric_of_that_span_alone():
    dt = 0.01
    t = np.arange(451) * dt
    y = np.where(t < 1.0, 100.0, t)  # a spike before the window must not count
    part = y[window_slice(len(y), dt, (1.0, 2.0))]
    assert METRICS["mean"](part, dt) == pytest.approx(1.5)
    assert METRICS["integral_abs"](part, dt) == pytest.approx((2.0**2 - 1.0**2) / 2)  # exact for a ramp
    assert METRICS["max"](part, dt) == pytest.approx(2.0) and METRICS["final"](part, dt) == pytest.approx(2.0)
    assert window_slice(len(y), dt, None) == slice(0, len(y))


@pytest.mark.parametrize("f", [1.0, 4.0])
def test_a_windowed_weighted_metric_is_the_steady_signals_not_a_filter_starting_at_t0(f):
    # weighting only the window's 2 s would start the filter there: 5 % low at 1 Hz
    dt, A, (t0, t1) = 0.01, 1.5, (10.0, 12.0)
    x = A * np.sin(2 * np.pi * f * np.arange(2001) * dt)  # 0 .. 20 s
    W = WK_TABLE[f]
    assert metric_over("iso2631_wk_rms", x, dt, (t0, t1)) == pytest.approx(W * A / math.sqrt(2), rel=0.005)
    assert metric_over("iso2631_vdv", x, dt, (t0, t1)) == pytest.approx(W * A * (3 * (t1 - t0) / 8) ** 0.25, rel=0.005)
    assert metric_over("rms", x, dt, (t0, t1)) == pytest.approx(A / math.sqrt(2), rel=0.005)  # 201 samples, 2 zeros


@pytest.mark.parametrize("name, numpy_aggregate", [("max", np.max), ("mean", np.mean), ("sum", np.sum)])
def test_an_aggregate_over_load_cases_is_numpys_also_for_one_case(name, numpy_aggregate):
    # the largest of one load case's value takes a shortcut past numpy: numpy's value to the bit
    for values in ([-0.0], [1e308], [0.1], [0.1, 0.2, 0.3], [3.0, -1.0, 2.5]):
        got, expected = AGGREGATES[name](values), float(numpy_aggregate(values))
        assert type(got) is float and np.float64(got).tobytes() == np.float64(expected).tobytes()

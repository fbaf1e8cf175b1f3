"""Metrics, against independent references: ISO 2631-1's table of Wk factors, and sines
whose weighted RMS and vibration dose value are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim_opt.problem.metrics import METRICS, iso2631_vdv, iso2631_wk_rms, wk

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

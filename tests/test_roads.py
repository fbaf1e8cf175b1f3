"""Road profiles."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cosim_opt.problem.roads import ISO8608_GD0, double_bump, iso8608_profile, secant_rates
from cosim_opt.problem.fmu_checks import file_problems
from cosim_opt.problem.signals import Road, fmu_inputs, road_signals

ROAD = Road(front_input="zf", rear_input="zr", wheelbase_m=2.7)


def front_profile(road: Road, stop_time_s: float, t: np.ndarray) -> np.ndarray:
    """The heights [road] feeds its front wheel at times t (steps of 0.01 s)."""
    front, rear = road_signals(road)
    return fmu_inputs([front, rear], [0.0, road.wheelbase_m], stop_time_s, 0.01, t)[0]["zf"]


def road_problems(road: Road, stop_time_s: float) -> list[str]:
    return [p for signal in road_signals(road) for p in file_problems(signal, stop_time_s)]


def test_double_bump_follows_the_papers_formula():
    t = np.array([0.0, 0.49, 0.5, 0.625, 0.75, 0.76, 3.125, 4.0])
    np.testing.assert_allclose(double_bump(t, 0.08), [0, 0, 0, 0.08, 0, 0, 0.08, 0], atol=1e-15)


def test_secant_rates_ramp_exactly_to_the_next_point():
    z = np.array([0.0, 1.0, 3.0, 3.0])
    rates = secant_rates(z, 0.5)
    np.testing.assert_allclose(z[:-1] + 0.5 * rates[:-1], z[1:])
    assert rates[-1] == 0.0


@pytest.mark.parametrize("iso_class", ["A", "C", "E"])
def test_iso8608_profile_has_the_standards_variance(iso_class):
    # variance of a harmonic superposition = integral of the PSD over the band
    low, high = 0.011, 2.83
    z = iso8608_profile(iso_class, length_m=1 / low, seed=3, max_frequency=high)
    x = np.random.default_rng(0).uniform(0.0, 1e5, 20000)  # scattered: no aliasing
    expected = ISO8608_GD0[iso_class] * 0.1**2 * (1 / low - 1 / high)
    assert np.var(z(x)) == pytest.approx(expected, rel=0.1)


def test_iso8608_profile_is_seeded():
    a = iso8608_profile("C", 200.0, seed=1, max_frequency=1.0)(np.arange(10.0))
    b = iso8608_profile("C", 200.0, seed=1, max_frequency=1.0)(np.arange(10.0))
    c = iso8608_profile("C", 200.0, seed=2, max_frequency=1.0)(np.arange(10.0))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_csv_profiles_by_time_and_by_distance(tmp_path):
    path = tmp_path / "road.csv"
    path.write_text("distance_m,height_m\n0,0\n30,0.3\n60,0\n")
    by_distance = dataclasses.replace(ROAD, kind="csv", csv_path=str(path), csv_by="distance", speed_m_s=15.0)
    z = front_profile(by_distance, 4.0, np.array([0.0, 1.0, 2.0, 4.0]))
    np.testing.assert_allclose(z, [0.0, 0.15, 0.3, 0.0])
    path.write_text("0,0\n1,0.1\n2,0\n")
    by_time = dataclasses.replace(ROAD, kind="csv", csv_path=str(path), csv_by="time")
    z = front_profile(by_time, 2.0, np.array([-0.5, 0.5, 1.0]))
    np.testing.assert_allclose(z, [0.0, 0.05, 0.1])


def test_csv_profile_problems_are_named(tmp_path):
    path = tmp_path / "road.csv"
    path.write_text("time_s,height_m\n0,0\n1,0.1\n")
    short = dataclasses.replace(ROAD, kind="csv", csv_path=str(path))
    assert any("covers 0..1 s, the simulation needs 0..4.5 s" in p for p in road_problems(short, 4.5))
    assert road_problems(short, 1.0) == []
    path.write_text("0,0\n1,x\n")
    assert any("road.csv:2: not two numbers" in p for p in road_problems(short, 1.0))
    path.write_text("0,0\n0,1\n")
    assert any("must increase strictly (it does not at line 2)" in p for p in road_problems(short, 1.0))

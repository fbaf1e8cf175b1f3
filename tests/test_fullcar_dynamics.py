"""The full car FMU's numerics in isolation (no FMU): its matrices against the equations written
out again corner by corner, its exact step against scipy, its statics and its half-car limit."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu_src"))

import halfcar_dynamics  # noqa: E402
from fullcar_dynamics import (OUTPUT_NAMES, FullCarIntegrator, expm, linear_matrices,  # noqa: E402
                              output_matrix, step_matrix)

# SPEC section 10
SPEC = dict(M=1200.0, I_pitch=2100.0, I_roll=460.0, a=1.2, b=1.4, track_front=1.5, track_rear=1.5,
            m_front=40.0, m_rear=35.0, k_front=20000.0, k_rear=18000.0, c_front=1500.0, c_rear=1500.0,
            kt_front=200000.0, kt_rear=200000.0, g=9.80665)
# every corner different, the tracks too: a sign or an index swapped cannot hide behind symmetry
SKEWED = dict(SPEC, track_front=1.6, track_rear=1.4, m_front=45.0, k_rear=15000.0, c_front=900.0,
              c_rear=2100.0, kt_front=180000.0)
CORNERS = ("fl", "fr", "rl", "rr")


def corners(p: dict[str, float]) -> list[dict[str, float]]:
    """Per corner: longitudinal lever (+ forward), lateral offset (+ left) and its rates."""
    front = dict(l=p["a"], m=p["m_front"], k=p["k_front"], c=p["c_front"], kt=p["kt_front"])
    rear = dict(l=-p["b"], m=p["m_rear"], k=p["k_rear"], c=p["c_rear"], kt=p["kt_rear"])
    return [dict(front, y=p["track_front"] / 2), dict(front, y=-p["track_front"] / 2),
            dict(rear, y=p["track_rear"] / 2), dict(rear, y=-p["track_rear"] / 2)]


def full_car_rhs(x: np.ndarray, road: np.ndarray, p: dict[str, float]) -> np.ndarray:
    """SPEC section 10, one corner at a time (heave up, pitch front up, roll left up)."""
    z, th, phi = x[0:3]
    vz, vth, vphi = x[7:10]
    acc = np.zeros(7)
    for i, c in enumerate(corners(p)):
        zb = z + c["l"] * th + c["y"] * phi
        vb = vz + c["l"] * vth + c["y"] * vphi
        force = c["k"] * (x[3 + i] - zb) + c["c"] * (x[10 + i] - vb)  # on the body, up
        acc[0] += force / p["M"]
        acc[1] += c["l"] * force / p["I_pitch"]
        acc[2] += c["y"] * force / p["I_roll"]
        acc[3 + i] = (-force + c["kt"] * (road[i] - x[3 + i])) / c["m"]
    return np.concatenate([x[7:], acc])


def independent_matrices(p: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The rhs is linear: its matrices are its responses to unit states and unit roads."""
    A = np.column_stack([full_car_rhs(e, np.zeros(4), p) for e in np.eye(14)])
    W = np.column_stack([full_car_rhs(np.zeros(14), e, p) for e in np.eye(4)])
    return A, W


@pytest.mark.parametrize("p", [SPEC, SKEWED], ids=["spec", "skewed"])
def test_the_linear_matrices_are_the_equations(p: dict[str, float]) -> None:
    A, W = independent_matrices(p)
    ours_A, ours_W = linear_matrices(p)
    np.testing.assert_allclose(ours_A, A, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(ours_W, W, rtol=1e-14, atol=1e-12)


def test_outputs_are_their_formulas_at_any_state() -> None:
    p = SKEWED
    x = np.random.default_rng(3).normal(size=14) * 0.01
    road = np.array([0.02, -0.01, 0.005, 0.03])
    D, offset = output_matrix(p)
    out = dict(zip(OUTPUT_NAMES, D @ np.concatenate([x, road]) + offset))
    acc = full_car_rhs(x, road, p)[7:10]
    assert (out["acc_heave"], out["acc_pitch"], out["acc_roll"]) == pytest.approx(tuple(acc), rel=1e-13)
    g, M, a, b = p["g"], p["M"], p["a"], p["b"]
    for i, (name, c) in enumerate(zip(CORNERS, corners(p))):
        zb = x[0] + c["l"] * x[1] + c["y"] * x[2]
        assert out[f"travel_{name}"] == pytest.approx(x[3 + i] - zb, rel=1e-13)
        assert out[f"tyre_defl_{name}"] == pytest.approx(x[3 + i] - road[i], rel=1e-13)
        axle_share = M * (b if c["l"] > 0 else a) / (a + b) / 2
        load = g * (axle_share + c["m"]) + c["kt"] * (road[i] - x[3 + i])
        assert out[f"tyre_load_{name}"] == pytest.approx(load, rel=1e-13)
        assert out[f"zu_{name}"] == x[3 + i] and out[f"zu_{name}_rate"] == x[10 + i]
    assert [out[n] for n in ("heave", "pitch", "roll", "heave_rate", "pitch_rate", "roll_rate")] == \
        [x[0], x[1], x[2], x[7], x[8], x[9]]


def test_static_tyre_loads_carry_the_whole_car() -> None:
    D, offset = output_matrix(SPEC)
    loads = offset[[OUTPUT_NAMES.index(f"tyre_load_{c}") for c in CORNERS]]
    weight = SPEC["g"] * (SPEC["M"] + 2 * SPEC["m_front"] + 2 * SPEC["m_rear"])
    assert loads.sum() == pytest.approx(weight, rel=1e-14)
    # moments about the CG balance: the front pair at a, the rear pair at b (wheels aside)
    body_front, body_rear = loads[0] - SPEC["g"] * SPEC["m_front"], loads[2] - SPEC["g"] * SPEC["m_rear"]
    assert body_front * SPEC["a"] == pytest.approx(body_rear * SPEC["b"], rel=1e-14)
    assert loads[:2] == pytest.approx([3560.568, 3560.568], abs=1e-3)


@pytest.mark.parametrize("scale", [1e-3, 0.1, 1.0, 30.0])
def test_expm_matches_scipy(scale: float) -> None:
    X = np.random.default_rng(1).normal(size=(14, 14)) * scale
    np.testing.assert_allclose(expm(X), scipy_expm(X), rtol=1e-12, atol=1e-12 * np.abs(scipy_expm(X)).max())


@pytest.mark.parametrize("h", [0.001, 0.01, 0.1])
def test_step_matrix_blocks_are_the_exact_integrals(h: float) -> None:
    A, W = independent_matrices(SKEWED)
    m = step_matrix(A, W, h)
    np.testing.assert_allclose(m[:, :14], scipy_expm(A * h), rtol=1e-10, atol=1e-13)
    nodes, weights = np.polynomial.legendre.leggauss(40)
    s = 0.5 * h * (nodes + 1)
    lam, V = np.linalg.eig(A)  # e^{A t} = V e^{lam t} V^-1: distinct eigenvalues, and fast
    modal_W = np.linalg.solve(V, W)
    kernels = [((V * np.exp(lam * (h - si))) @ modal_W).real for si in s]
    for block, power in ((slice(14, 18), 0), (slice(18, 22), 1), (slice(22, 26), 2)):
        # int_0^h e^{A(h-s)} W s^n/n! ds by Gauss-Legendre quadrature
        P = sum(w * si**power / [1, 1, 2][power] * k for si, w, k in zip(s, weights, kernels)) * 0.5 * h
        np.testing.assert_allclose(m[:, block], P, rtol=1e-9, atol=1e-9 * np.abs(P).max())


def series_spring_statics(p: dict[str, float], road: np.ndarray) -> np.ndarray:
    """(heave, pitch, roll) at rest on a held road: each corner a spring k in series with its tyre."""
    K, f = np.zeros((3, 3)), np.zeros(3)
    for c, zr in zip(corners(p), road):
        t = np.array([1.0, c["l"], c["y"]])
        k = c["k"] * c["kt"] / (c["k"] + c["kt"])
        K += k * np.outer(t, t)
        f += k * t * zr
    return np.linalg.solve(K, f)


def test_a_raised_front_left_corner_settles_to_the_series_spring_statics_with_the_stated_signs() -> None:
    road = np.array([0.02, 0.0, 0.0, 0.0])
    car = FullCarIntegrator(SKEWED)
    car.set_state([0.0] * 14, [0.0] * 4)
    car.advance(30.0, road.tolist(), [0.0] * 4, [0.0] * 4)  # one exact step, long enough to settle
    heave, pitch, roll = (car.outputs[OUTPUT_NAMES.index(n)] for n in ("heave", "pitch", "roll"))
    np.testing.assert_allclose([heave, pitch, roll], series_spring_statics(SKEWED, road), rtol=1e-9)
    assert heave > 0 and pitch > 0 and roll > 0  # front-left up: body up, nose up, left side up


def doubled_half_car(p: dict[str, float]) -> dict[str, float]:
    """The project's half car parameters for one side's axle pair: both corners' rates summed."""
    return dict(M=p["M"], I=p["I_pitch"], mf=2 * p["m_front"], mr=2 * p["m_rear"], a=p["a"], b=p["b"],
                kf1=2 * p["k_front"], kr1=2 * p["k_rear"], bf=2 * p["c_front"], br=2 * p["c_rear"],
                kf2=2 * p["kt_front"], kr2=2 * p["kt_rear"])


def test_equal_left_and_right_roads_make_the_linearised_half_car_with_doubled_corner_rates() -> None:
    # the project's half car (halfcar_dynamics, linearised: sin th ~ th) on the subspace of no
    # roll and equal left/right wheels: that subspace is invariant and the dynamics on it agree
    A, W = linear_matrices(SKEWED)
    A_half, W_half = halfcar_dynamics.linear_matrices(doubled_half_car(SKEWED))
    embed = np.zeros((14, 8))  # (zc, th, z1, z2, rates) -> (z, th, phi = 0, z1, z1, z2, z2, rates)
    for half, full in enumerate([[0], [1], [3, 4], [5, 6]]):
        embed[full, half] = 1.0
        embed[[7 + f for f in full], 4 + half] = 1.0
    road_embed = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(A @ embed, embed @ A_half, rtol=1e-13, atol=1e-9)
    np.testing.assert_allclose(W @ road_embed, embed @ W_half[:, :2], rtol=1e-13, atol=1e-9)

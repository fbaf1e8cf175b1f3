"""The FMU's numerics in isolation: its numpy-only matrix exponential against scipy's."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu_src"))

from halfcar_dynamics import expm, linear_matrices, step_matrix  # noqa: E402

TABLE_1 = dict(M=580.0, I=910.0, mf=40.0, mr=30.0, a=1.25, b=1.45,
               kf1=10000.0, kr1=10000.0, bf=1000.0, br=1000.0, kf2=100000.0, kr2=100000.0)


def linearised_rhs(x, z01, z02, p=TABLE_1):
    """SPEC section 1 with sin th ~ th, cos th ~ 1, written out again (not the FMU's code)."""
    zc, th, z1, z2, vzc, vth, vz1, vz2 = x
    ff = p["kf1"] * (z1 - zc - p["a"] * th) + p["bf"] * (vz1 - vzc - p["a"] * vth)
    fr = p["kr1"] * (z2 - zc + p["b"] * th) + p["br"] * (vz2 - vzc + p["b"] * vth)
    return np.array([vzc, vth, vz1, vz2, (ff + fr) / p["M"], (ff * p["a"] - fr * p["b"]) / p["I"],
                     (-p["kf2"] * (z1 - z01) - ff) / p["mf"], (-p["kr2"] * (z2 - z02) - fr) / p["mr"]])


def independent_matrices():
    """A and W (road heights, then the nonlinear remainder added to the 4 accelerations) of
    the linear rhs, column by column: it is linear, so each column is the response to a unit."""
    A = np.column_stack([linearised_rhs(e, 0.0, 0.0) for e in np.eye(8)])
    W = np.zeros((8, 6))
    W[:, 0], W[:, 1] = linearised_rhs(np.zeros(8), 1.0, 0.0), linearised_rhs(np.zeros(8), 0.0, 1.0)
    W[4:8, 2:6] = np.eye(4)
    return A, W


def test_the_linear_matrices_are_the_linearised_equations():
    A, W = independent_matrices()
    ours_A, ours_W = linear_matrices(TABLE_1)
    np.testing.assert_allclose(ours_A, A, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(ours_W, W, rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("scale", [1e-3, 0.1, 1.0, 30.0])
def test_expm_matches_scipy(scale):
    X = np.random.default_rng(1).normal(size=(12, 12)) * scale
    np.testing.assert_allclose(expm(X), scipy_expm(X), rtol=1e-12, atol=1e-12 * np.abs(scipy_expm(X)).max())


@pytest.mark.parametrize("h", [0.001, 0.01, 0.1])
def test_step_matrix_blocks_are_the_exact_integrals(h):
    A, W = independent_matrices()
    m = step_matrix(A, W, h)
    np.testing.assert_allclose(m[:, :8], scipy_expm(A * h), rtol=1e-11, atol=1e-13)
    # int_0^h e^{A(h-s)} W ds and int_0^h e^{A(h-s)} W s ds by Gauss-Legendre quadrature
    nodes, weights = np.polynomial.legendre.leggauss(40)
    s = 0.5 * h * (nodes + 1)
    P0 = sum(w * scipy_expm(A * (h - si)) @ W for si, w in zip(s, weights)) * 0.5 * h
    P1 = sum(w * si * scipy_expm(A * (h - si)) @ W for si, w in zip(s, weights)) * 0.5 * h
    np.testing.assert_allclose(m[:, 8:14], P0, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(m[:, 14:20], P1, rtol=1e-9, atol=1e-15)
    P2 = sum(w * si**2 / 2 * scipy_expm(A * (h - si)) @ W[:, :2] for si, w in zip(s, weights)) * 0.5 * h
    np.testing.assert_allclose(m[:, 20:22], P2, rtol=1e-9, atol=1e-17)  # the road's curvature

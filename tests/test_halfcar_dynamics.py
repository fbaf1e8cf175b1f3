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


@pytest.mark.parametrize("scale", [1e-3, 0.1, 1.0, 30.0])
def test_expm_matches_scipy(scale):
    X = np.random.default_rng(1).normal(size=(12, 12)) * scale
    np.testing.assert_allclose(expm(X), scipy_expm(X), rtol=1e-12, atol=1e-12 * np.abs(scipy_expm(X)).max())


@pytest.mark.parametrize("h", [0.001, 0.01, 0.1])
def test_step_matrix_blocks_are_the_exact_integrals(h):
    A, W = linear_matrices(TABLE_1)
    m = step_matrix(A, W, h)
    np.testing.assert_allclose(m[:, :8], scipy_expm(A * h), rtol=1e-11, atol=1e-13)
    # int_0^h e^{A(h-s)} W ds and int_0^h e^{A(h-s)} W s ds by Gauss-Legendre quadrature
    nodes, weights = np.polynomial.legendre.leggauss(40)
    s = 0.5 * h * (nodes + 1)
    P0 = sum(w * scipy_expm(A * (h - si)) @ W for si, w in zip(s, weights)) * 0.5 * h
    P1 = sum(w * si * scipy_expm(A * (h - si)) @ W for si, w in zip(s, weights)) * 0.5 * h
    np.testing.assert_allclose(m[:, 8:14], P0, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(m[:, 14:20], P1, rtol=1e-9, atol=1e-15)

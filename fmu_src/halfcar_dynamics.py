"""Numerics of the nonlinear 4-DOF half car: an exponential integrator.

State x = (zc, th, z1, z2, zc', th', z1', z2'). The model is split into its
linearisation (sin th ~ th, cos th ~ 1) and a small nonlinear remainder g(x)
acting on the four accelerations:

    x' = A x + Bu u(t) + G g(x)

The linear part is integrated exactly (matrix exponential, road linear across
the step); the remainder g is extrapolated linearly from the last two steps
(second-order exponential Adams-Bashforth). Both the step matrix and the
remainder are cheap, so one step costs one 8x20 matrix-vector product and a
few dozen float operations.
"""
from __future__ import annotations

from math import ceil, cos, sin

import numpy as np

N_STATE = 8
# the outputs that _evaluate computes, in order
OUTPUT_NAMES = ("acc_front", "acc_rear", "defl_front", "defl_rear", "tyre_defl_front",
                "tyre_defl_rear", "zc", "theta", "z1", "z2", "zc_dot", "theta_dot", "z1_dot",
                "z2_dot", "tyre_load_front", "tyre_load_rear")
# forcing channels: road (z01, z02) then the nonlinear accelerations (zc'', th'', z1'', z2'')
N_FORCING = 6


def linear_matrices(p: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """A (8x8) and the forcing matrix W (8x6) of the linearised half car."""
    M, I, mf, mr, a, b = p["M"], p["I"], p["mf"], p["mr"], p["a"], p["b"]
    kf1, kr1, bf, br, kf2, kr2 = p["kf1"], p["kr1"], p["bf"], p["br"], p["kf2"], p["kr2"]
    # linear suspension forces ff = cf . x, fr = cr . x
    cf = np.array([-kf1, -kf1 * a, kf1, 0.0, -bf, -bf * a, bf, 0.0])
    cr = np.array([-kr1, kr1 * b, 0.0, kr1, -br, br * b, 0.0, br])
    A = np.zeros((N_STATE, N_STATE))
    A[0:4, 4:8] = np.eye(4)
    A[4] = (cf + cr) / M
    A[5] = (a * cf - b * cr) / I
    A[6] = -cf / mf
    A[6, 2] -= kf2 / mf
    A[7] = -cr / mr
    A[7, 3] -= kr2 / mr
    W = np.zeros((N_STATE, N_FORCING))
    W[6, 0] = kf2 / mf
    W[7, 1] = kr2 / mr
    W[4:8, 2:6] = np.eye(4)
    return A, W


def expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series.

    numpy only, so the FMU needs nothing beyond numpy at run time.
    """
    norm = np.linalg.norm(X, 1)
    if not np.isfinite(norm):
        return np.full_like(X, np.nan)  # the caller's non-finite check reports it
    squarings = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    Y = X / 2.0**squarings
    result = np.eye(X.shape[0])
    term = np.eye(X.shape[0])
    for k in range(1, 20):  # ||Y|| <= 1/4: 0.25**20 / 20! is far below 1e-16
        term = term @ Y / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


N_ROAD = 2  # the first forcing channels, the road heights, may also curve across a step


def step_matrix(A: np.ndarray, W: np.ndarray, h: float) -> np.ndarray:
    """[E | P0 | P1 | P2] (8x22) such that, for forcing w(s) = w0 + s w1 + s^2/2 w2 on [0, h]
    (w2 only in the road channels), x(h) = E x(0) + P0 w0 + P1 w1 + P2 w2 exactly."""
    n, m = W.shape
    size = n + 2 * m + N_ROAD
    C = np.zeros((size, size))
    C[:n, :n] = A * h
    C[:n, n:n + m] = W * h
    C[n:n + m, n + m:n + 2 * m] = np.eye(m) * h
    C[n + m:n + m + N_ROAD, n + 2 * m:] = np.eye(N_ROAD) * h
    # exp(C) solves x' = A x + W w, w' = w1, w1' = w2 (road channels), w2' = 0 over [0, h]:
    # its top rows are E, int e^{A(h-s)} W ds, int e^{A(h-s)} W s ds, int e^{A(h-s)} W s^2/2 ds
    return expm(C)[:n, :].copy()


class HalfCarIntegrator:
    """Steps the half car across communication steps; all sizes in SI units.

    The hot path works on plain Python floats: numpy is used once per step,
    for the matrix-vector product, where it pays for its call overhead.
    """

    def __init__(self, p: dict[str, float], max_step_s: float = 0.01):
        self.p = dict(p)
        self._coefficients = tuple(p[k] for k in ("M", "I", "mf", "mr", "a", "b", "kf1", "kr1",
                                                  "bf", "br", "kf2", "kr2"))
        # the static wheel loads (SPEC section 8): the states are measured from equilibrium
        g = p.get("g", 9.80665)
        self._static_loads = (g * (p["M"] * p["b"] / (p["a"] + p["b"]) + p["mf"]),
                              g * (p["M"] * p["a"] / (p["a"] + p["b"]) + p["mr"]))
        self.max_step_s = max_step_s
        self.A, self.W = linear_matrices(p)
        self._exact: dict[float, np.ndarray] = {}  # step length -> step_matrix
        self._matrices: dict[tuple[float, float | None], np.ndarray] = {}
        self.x = [0.0] * N_STATE
        self.outputs = [0.0] * len(OUTPUT_NAMES)  # at the current time
        self.g = [0.0] * 4  # nonlinear remainder at the current time
        self.g_prev = self.g  # ... and one step earlier
        self.h_prev = None  # length of that step (None: no history yet)

    def set_state(self, x: list[float], z01: float, z02: float) -> None:
        """Start from state x (and the road under it); forget the history."""
        self.x = [float(v) for v in x]
        self.h_prev = None  # no history: the first step holds the remainder constant
        self._evaluate(z01, z02)
        self.g_prev = self.g

    def _evaluate(self, z01: float, z02: float) -> None:
        """Outputs and nonlinear remainder at the current state."""
        M, I, mf, mr, a, b, kf1, kr1, bf, br, kf2, kr2 = self._coefficients
        zc, th, z1, z2, zcd, thd, z1d, z2d = self.x
        s, c = sin(th), cos(th)
        travel_f = z1 - zc
        travel_r = z2 - zc
        rate_f = z1d - zcd
        rate_r = z2d - zcd
        ff = kf1 * (travel_f - a * s) + bf * (rate_f - a * thd * c)
        fr = kr1 * (travel_r + b * s) + br * (rate_r + b * thd * c)
        ff_lin = kf1 * (travel_f - a * th) + bf * (rate_f - a * thd)
        fr_lin = kr1 * (travel_r + b * th) + br * (rate_r + b * thd)
        pitch_moment = (ff * a - fr * b) * c
        zcdd = (ff + fr) / M
        thdd = pitch_moment / I
        self.outputs = [zcdd + a * thdd, zcdd - b * thdd, travel_f - a * s, travel_r + b * s,
                        z1 - z01, z2 - z02, zc, th, z1, z2, zcd, thd, z1d, z2d,
                        self._static_loads[0] + kf2 * (z01 - z1), self._static_loads[1] + kr2 * (z02 - z2)]
        dff, dfr = ff - ff_lin, fr - fr_lin
        self.g = [(dff + dfr) / M, (pitch_moment - (ff_lin * a - fr_lin * b)) / I,
                  -dff / mf, -dfr / mr]

    def _matrix(self, h: float, h_prev: float | None) -> np.ndarray:
        """Step matrix acting on [x, u, g_n, du, g_n-1]: the remainder's rate is
        extrapolated as (g_n - g_n-1) / h_prev, folded into the matrix."""
        key = (h, h_prev)
        m = self._matrices.get(key)
        if m is None:
            exact = self._exact.get(h)
            if exact is None:  # the first step and the others share it: one matrix exponential
                exact = self._exact[h] = step_matrix(self.A, self.W, h)
            m = exact.copy()
            g0, g1 = slice(10, 14), slice(16, 20)
            if h_prev is None:
                m[:, g1] = 0.0
            else:
                rate = m[:, g1] / h_prev
                m[:, g0] += rate
                m[:, g1] = -rate
            self._matrices[key] = m
        return m

    def advance(self, step_s: float, z01: float, z02: float, dz01: float, dz02: float,
                ddz01: float = 0.0, ddz02: float = 0.0) -> None:
        """Advance by step_s with the road z0(t0 + s) = z0 + s dz0 + s^2/2 ddz0."""
        if step_s <= self.max_step_s:  # the usual case: one step, no sub-step arithmetic
            g = self.g
            v = np.fromiter([*self.x, z01, z02, *g, dz01, dz02, *self.g_prev, ddz01, ddz02], float, 22)
            self.x = self._matrix(step_s, self.h_prev).dot(v).tolist()
            self.g_prev, self.h_prev = g, step_s
            half = 0.5 * step_s * step_s
            self._evaluate(z01 + step_s * dz01 + half * ddz01, z02 + step_s * dz02 + half * ddz02)
            return
        n_sub = ceil(step_s / self.max_step_s - 1e-9)
        h = step_s / n_sub
        for i in range(n_sub):
            s = i * h  # the road's height and slope where this sub-step starts
            u1, u2 = z01 + s * dz01 + 0.5 * s * s * ddz01, z02 + s * dz02 + 0.5 * s * s * ddz02
            r1, r2 = dz01 + s * ddz01, dz02 + s * ddz02
            g = self.g
            v = np.fromiter([*self.x, u1, u2, *g, r1, r2, *self.g_prev, ddz01, ddz02], float, 22)
            self.x = self._matrix(h, self.h_prev).dot(v).tolist()
            self.g_prev, self.h_prev = g, h
            self._evaluate(u1 + h * r1 + 0.5 * h * h * ddz01, u2 + h * r2 + 0.5 * h * h * ddz02)

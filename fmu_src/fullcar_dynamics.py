"""Numerics of the linear 7-DOF full car (SPEC section 10): exact steps by matrix exponential.

Axes and signs (all coordinates measured from static equilibrium, so gravity drops out):

- heave z: body vertical displacement at the centre of gravity, positive up;
- pitch th: positive front up; roll phi: positive left side up;
- corner i (fl, fr, rl, rr) sits at longitudinal lever l_i (+a front, -b rear) and lateral
  offset y_i (+t/2 left, -t/2 right; t = track_front or track_rear), so with small angles
  its body attachment point is at height

      zb_i = z + l_i th + y_i phi

  which is SPEC's `z - x_i th +/- (t/2) phi` with x_i = -l_i measured rearward from the CG
  (fl: z + a th + tf/2 phi, fr: z + a th - tf/2 phi, rl: z - b th + tr/2 phi,
  rr: z - b th - tr/2 phi);
- zu_i: unsprung mass displacement, positive up; zr_i: road height under its tyre.

Per corner: suspension force on the body (tension negative)
F_i = k_i (zu_i - zb_i) + c_i (zu_i' - zb_i'), and a linear tyre kt_i (zr_i - zu_i) on the wheel:

    M z''     = sum F_i
    I_pitch th''  = sum l_i F_i
    I_roll phi''  = sum y_i F_i
    m_i zu_i'' = -F_i + kt_i (zr_i - zu_i)

The model is linear, x' = A x + W zr(t) with x = (z, th, phi, zu_fl, zu_fr, zu_rl, zu_rr and
their rates). With the road a quadratic across each step the step is exact: one matrix
exponential per parameter set and step length gives a matrix that maps (state, road height,
slope, curvature) at the step's start to the state and every output at its end.
"""
from __future__ import annotations

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
N_DOF = 7
N_STATE = 2 * N_DOF
N_ROAD = len(CORNERS)
PARAMETER_NAMES = ("M", "I_pitch", "I_roll", "a", "b", "track_front", "track_rear", "m_front", "m_rear",
                   "k_front", "k_rear", "c_front", "c_rear", "kt_front", "kt_rear")
# the outputs, in the order of the rows of output_matrix
OUTPUT_NAMES = (
    "acc_heave", "acc_pitch", "acc_roll",
    *(f"travel_{c}" for c in CORNERS), *(f"tyre_defl_{c}" for c in CORNERS), *(f"tyre_load_{c}" for c in CORNERS),
    "heave", "pitch", "roll", *(f"zu_{c}" for c in CORNERS),
    "heave_rate", "pitch_rate", "roll_rate", *(f"zu_{c}_rate" for c in CORNERS),
)
MAX_CACHED_STEPS = 64  # a host that varies its step freely must not grow the cache without bound


def corner_values(p: dict[str, float], front: str, rear: str) -> np.ndarray:
    """A per-axle parameter pair as the four corners' values (fl, fr, rl, rr)."""
    return np.array([p[front], p[front], p[rear], p[rear]])


def attachment_matrix(p: dict[str, float]) -> np.ndarray:
    """T (4x3): the attachment heights zb = T (z, th, phi)."""
    lever = [p["a"], p["a"], -p["b"], -p["b"]]
    lateral = [p["track_front"] / 2, -p["track_front"] / 2, p["track_rear"] / 2, -p["track_rear"] / 2]
    return np.column_stack([np.ones(N_ROAD), lever, lateral])


def linear_matrices(p: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """A (14x14) and the road matrix W (14x4) of x' = A x + W zr."""
    T = attachment_matrix(p)
    k, c = np.diag(corner_values(p, "k_front", "k_rear")), np.diag(corner_values(p, "c_front", "c_rear"))
    kt = np.diag(corner_values(p, "kt_front", "kt_rear"))
    # second-order form M q'' + C q' + K q = B zr over q = (z, th, phi, zu_1..4)
    mass = np.diag([p["M"], p["I_pitch"], p["I_roll"], *corner_values(p, "m_front", "m_rear")])
    stiffness = np.block([[T.T @ k @ T, -T.T @ k], [-k @ T, k + kt]])
    damping = np.block([[T.T @ c @ T, -T.T @ c], [-c @ T, c]])
    B = np.vstack([np.zeros((3, N_ROAD)), kt])
    inverse_mass = np.diag(1.0 / np.diag(mass))
    A = np.block([[np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)],
                  [-inverse_mass @ stiffness, -inverse_mass @ damping]])
    W = np.vstack([np.zeros((N_DOF, N_ROAD)), inverse_mass @ B])
    return A, W


def static_tyre_loads(p: dict[str, float]) -> np.ndarray:
    """Each corner's static load (N): half its axle's share of the body plus its wheel."""
    g = p["g"]
    front = g * (p["M"] * p["b"] / (2 * (p["a"] + p["b"])) + p["m_front"])
    rear = g * (p["M"] * p["a"] / (2 * (p["a"] + p["b"])) + p["m_rear"])
    return np.array([front, front, rear, rear])


def output_matrix(p: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(D, offset): the outputs are D (x, zr) + offset, rows in OUTPUT_NAMES order."""
    A, W = linear_matrices(p)
    T = attachment_matrix(p)
    eye = np.eye(N_ROAD)
    kt = corner_values(p, "kt_front", "kt_rear")
    body, wheels, road = slice(0, 3), slice(3, N_DOF), slice(N_STATE, N_STATE + N_ROAD)
    D = np.zeros((len(OUTPUT_NAMES), N_STATE + N_ROAD))
    D[0:3, :N_STATE], D[0:3, road] = A[N_DOF:N_DOF + 3], W[N_DOF:N_DOF + 3]  # body accelerations
    D[3:7, body], D[3:7, wheels] = -T, eye  # travel zu - zb: positive in compression
    D[7:11, wheels], D[7:11, road] = eye, -eye  # tyre deflection zu - zr: negative when compressed
    D[11:15, wheels], D[11:15, road] = -np.diag(kt), np.diag(kt)  # + static: tyre load
    D[15:29, :N_STATE] = np.eye(N_STATE)  # the states
    offset = np.zeros(len(OUTPUT_NAMES))
    offset[11:15] = static_tyre_loads(p)
    return D, offset


def expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (numpy only, for the FMU).

    The half car's FMU has the same function; this one is kept apart so that the two FMUs
    share no module (PythonFMU FMUs with like-named modules collide in one process)."""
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


def step_matrix(A: np.ndarray, W: np.ndarray, h: float) -> np.ndarray:
    """[E | P0 | P1 | P2] (14x26) such that, for the road zr(s) = r0 + s r1 + s^2/2 r2 on [0, h],
    x(h) = E x(0) + P0 r0 + P1 r1 + P2 r2 exactly."""
    n, m = W.shape
    C = np.zeros((n + 3 * m, n + 3 * m))
    C[:n, :n] = A * h
    C[:n, n:n + m] = W * h
    C[n:n + 2 * m, n + m:] = np.eye(2 * m) * h  # r0' = r1, r1' = r2, r2' = 0
    return expm(C)[:n, :].copy()


class FullCarIntegrator:
    """Steps the full car across communication steps; all sizes in SI units.

    The state and outputs are plain lists: numpy is called once per step, for the one
    matrix-vector product that gives them both."""

    def __init__(self, p: dict[str, float]):
        self.p = dict(p)
        self.A, self.W = linear_matrices(p)
        self.D, self.offset = output_matrix(p)
        self._matrices: dict[float, np.ndarray] = {}
        self.x = [0.0] * N_STATE
        self.outputs = [0.0] * len(OUTPUT_NAMES)  # at the current time

    def set_state(self, x: list[float], road: list[float]) -> None:
        """Start from state x with the road heights road (fl, fr, rl, rr) under the tyres."""
        self.x = [float(v) for v in x]
        self.outputs = (self.D @ np.array([*self.x, *road]) + self.offset).tolist()

    def _matrix(self, h: float) -> np.ndarray:
        """[new state; outputs] (43x27) from [state, road height, slope, curvature, 1]."""
        m = self._matrices.get(h)
        if m is None:
            step = step_matrix(self.A, self.W, h)
            eye = np.eye(N_ROAD)
            road_at_end = np.hstack([np.zeros((N_ROAD, N_STATE)), eye, h * eye, 0.5 * h * h * eye])
            outputs = self.D[:, :N_STATE] @ step + self.D[:, N_STATE:] @ road_at_end
            m = np.block([[step, np.zeros((N_STATE, 1))], [outputs, self.offset[:, None]]])
            if len(self._matrices) >= MAX_CACHED_STEPS:
                self._matrices.clear()
            self._matrices[h] = m
        return m

    def advance(self, step_s: float, road: list[float], slope: list[float], curvature: list[float]) -> None:
        """Advance by step_s over the road zr(t0 + s) = road + s slope + s^2/2 curvature."""
        v = np.fromiter([*self.x, *road, *slope, *curvature, 1.0], float, N_STATE + 3 * N_ROAD + 1)
        result = self._matrix(step_s).dot(v).tolist()
        self.x, self.outputs = result[:N_STATE], result[N_STATE:]

"""Path coordinates ξ1 … ξ6 of the robot's output relative to the tape path (paper Sec. IV).

The part moves with the flange and the roll stands still, so the output y = h(q) is
the pose of the tool frame T in the object frame O (18).  Along the path the parallel
contact frame C(p) = (e1, e2, e3) of eq. (38) is tabulated on the controller path's
0.05 mm grid; between grid points it is interpolated linearly and re-orthonormalised.
Everything here is SI: lengths in m, the path parameter s in m of arc length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from tapeplan.path.controller_path import FRAME_STEP_MM, ControllerPath, parallel_contact_frame, path_quantities
from tapeplan.small_linalg import cross_into, fdot, fma, mm_into

PROJECTION_TOL_M = 1e-12
PROJECTION_ITERATIONS = 8


@dataclass(frozen=True)
class PathTable:
    """The controller path on a fine grid (SI).

    ``s`` (n,) m; ``position`` π(s) (n,3) m; ``frame`` (n,3,3) rows e1, e2, e3;
    ``tangent`` π′(s); ``frame_rate`` de_i/ds (n,3,3) in 1/m; ``omega`` the frame's
    angular velocity per unit s, π_o′ (n,3) rad/m; ``xi1`` the geodesic position (26)
    and ``lateral`` π_l, both m.
    """

    s: np.ndarray
    position: np.ndarray
    frame: np.ndarray
    tangent: np.ndarray
    frame_rate: np.ndarray
    omega: np.ndarray
    xi1: np.ndarray
    lateral: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def evaluate(self, s: float):
        """π, (e1, e2, e3) as rows, π′, de/ds, π_o′ at s (linear between grid points, s clamped)."""
        return evaluate_path(self.s, self.position, self.frame, self.tangent, self.frame_rate, self.omega, float(s))

    def s_at_xi1(self, xi1: float) -> float:
        """The path parameter where the geodesic position is xi1 (ξ1 grows with s, Remark 5)."""
        return float(np.interp(xi1, self.xi1, self.s))

    def lateral_at_xi1(self, xi1) -> np.ndarray:
        return np.interp(xi1, self.xi1, self.lateral)

    @property
    def lateral_centre(self) -> float:
        """Middle of the lateral range of π_l (m): the tape starts this far off the roll's
        middle, so that its lateral travel (Remark 1) stays centred on the roll."""
        return 0.5 * float(self.lateral.min() + self.lateral.max())

    def roll_xi2(self, xi1) -> np.ndarray:
        """ξ2^d = −(π_l(ξ1) − c), the paper's −π_l with the path centred on the roll (Sec. IV-E)."""
        return -(self.lateral_at_xi1(xi1) - self.lateral_centre)


def path_table(path: ControllerPath) -> PathTable:
    """Tabulate a controller path (mm) in SI on its FRAME_STEP_MM grid."""
    s_mm = np.union1d(np.arange(0.0, path.length_mm, FRAME_STEP_MM), [path.length_mm])
    frame = parallel_contact_frame(path, s_mm)
    q = path_quantities(path, s_mm, frame)
    tangent = path.position.derivative(1)(s_mm)
    s = s_mm / 1000.0
    rate = np.gradient(frame, s, axis=0)
    # Angular velocity of the frame: ω = ½ Σ e_i × e_i′ (exact for a rigid frame).
    omega = 0.5 * np.cross(frame, rate).sum(axis=1)
    return PathTable(s=s, position=path.position(s_mm) / 1000.0, frame=frame, tangent=tangent, frame_rate=rate,
                     omega=omega, xi1=q.xi1 / 1000.0, lateral=q.lateral / 1000.0)


def project(table: PathTable, y_p: np.ndarray, s_prev: float) -> float:
    """The parallel projection operator P(y_p), eq. (22), by Newton's iteration (39).

    f(s) = (y_p − π(s))ᵀ e1(s), f′(s) = −π′ᵀe1 + (y_p − π)ᵀ e1′; started from the
    previous step's s (warm start), stopped when the step is below PROJECTION_TOL_M.
    """
    t = table
    return _project(t.s, t.position, t.frame, t.tangent, t.frame_rate, t.omega, np.asarray(y_p, dtype=float),
                    float(s_prev))


def coordinates(table: PathTable, T_ot: np.ndarray, s_star: float) -> np.ndarray:
    """ξ (6,) at the projected s*: ξ1 (26), ξ2, ξ3 (28), ξ_o (30) as the rotation vector
    of R_y R_C(s*)ᵀ in O (m, rad).  ``T_ot``: pose of T in O (4×4, m)."""
    t = table
    return _coordinates(t.s, t.position, t.frame, t.tangent, t.frame_rate, t.omega, t.xi1,
                        np.ascontiguousarray(T_ot, dtype=float), float(s_star))


def coordinate_map(table: PathTable, y_p: np.ndarray, s_star: float) -> np.ndarray:
    """L of eq. (32): ξ̇ = L ẏ with ẏ = (ẏ_p, ω_y) in O (6×6), using β (24), α_i (29), Λ (31)."""
    t = table
    return _coordinate_map(t.s, t.position, t.frame, t.tangent, t.frame_rate, t.omega,
                           np.asarray(y_p, dtype=float), float(s_star))


# -- compiled kernels (the start-pose search calls these a few hundred thousand times) --
# The public ones (evaluate_path, evaluate_path_into, project_into, coordinates_into,
# coordinate_map_into) are the simulation's step's too: they take a PathTable's arrays
# (grid = s, position, frame, tangent, rate = frame_rate, omega; m, rad) and write into
# the buffers they are given, so the step allocates nothing.

@njit(cache=True)
def _interval(grid, s):
    """The grid interval i of s (clamped to the grid) and the weight w of its right end."""
    s = min(max(s, grid[0]), grid[-1])
    i = min(max(np.searchsorted(grid, s, side="right") - 1, 0), len(grid) - 2)
    return i, (s - grid[i]) / (grid[i + 1] - grid[i])


@njit(cache=True)
def evaluate_path(grid, position, frame, tangent, rate, omega, s):
    """π(s), C(s) (rows e1, e2, e3), π′(s), C′(s), π_o′(s) of a path table at s (m), interpolated
    linearly between the grid's samples and C re-orthonormalised."""
    pi, e, d1, de, om = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    evaluate_path_into(grid, position, frame, tangent, rate, omega, s, pi, e, d1, de, om)
    return pi, e, d1, de, om


@njit(cache=True)
def evaluate_path_into(grid, position, frame, tangent, rate, omega, s, pi, e, d1, de, om):
    """``evaluate_path`` into given arrays ``pi`` (3), ``e`` (3×3), ``d1`` (3), ``de`` (3×3), ``om``
    (3) (the simulation's step evaluates a few times a step and reuses its buffers); returns the
    grid interval i and weight w of s."""
    i, w = _interval(grid, s)
    u = 1.0 - w
    for a in range(3):
        for b in range(3):
            e[a, b] = u * frame[i, a, b] + w * frame[i + 1, a, b]
            de[a, b] = u * rate[i, a, b] + w * rate[i + 1, a, b]
        pi[a] = u * position[i, a] + w * position[i + 1, a]
        d1[a] = u * tangent[i, a] + w * tangent[i + 1, a]
        om[a] = u * omega[i, a] + w * omega[i + 1, a]
    # re-orthonormalise the interpolated frame: e3 normalised, e1 ⟂ e3, e2 = e3 × e1
    n3 = np.sqrt(fdot(e[2], e[2]))
    for b in range(3):
        e[2, b] = e[2, b] / n3
    c = fdot(e[0], e[2])
    for b in range(3):
        e[0, b] = e[0, b] - c * e[2, b]
    n1 = np.sqrt(fdot(e[0], e[0]))
    for b in range(3):
        e[0, b] = e[0, b] / n1
    cross_into(e[2], e[0], e[1])
    return i, w


@njit(cache=True)
def _project(grid, position, frame, tangent, rate, omega, y_p, s):
    pi, e, d1, de, om = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    return project_into(grid, position, frame, tangent, rate, omega, y_p, s, pi, e, d1, de, om)


@njit(cache=True)
def project_into(grid, position, frame, tangent, rate, omega, y_p, s, pi, e, d1, de, om):
    """s* (m) of the point ``y_p`` (m, in O): the projection (39) onto the path by Newton steps
    from ``s``, with the buffers of ``evaluate_path_into`` given (left holding π, e … at the
    last iterate before s*, not at s*)."""
    r = np.empty(3)
    for _ in range(PROJECTION_ITERATIONS):
        evaluate_path_into(grid, position, frame, tangent, rate, omega, s, pi, e, d1, de, om)
        for a in range(3):
            r[a] = y_p[a] - pi[a]
        s_new = min(max(s - fdot(r, e[0]) / (-fdot(d1, e[0]) + fdot(r, de[0])), grid[0]), grid[-1])
        if abs(s_new - s) < PROJECTION_TOL_M:
            return s_new
        s = s_new
    return s


@njit(cache=True)
def rotation_vector(R):
    """log of a rotation matrix as a rotation vector (rad), stable near 0 and π."""
    c = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    angle = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * v
    if angle < np.pi - 1e-4:
        return angle / (2.0 * np.sin(angle)) * v
    # near π: R = c I + s [a×] + (1 − c) a aᵀ, so the axis comes from the symmetric
    # part, by the column of its largest diagonal term.
    k = np.argmax(np.array([R[0, 0], R[1, 1], R[2, 2]]))
    a_k = np.sqrt(max((R[k, k] - c) / (1.0 - c), 0.0))
    a = 0.5 * (R[:, k] + R[k, :]) / ((1.0 - c) * a_k)
    a[k] = a_k
    a = a / np.sqrt(fdot(a, a))
    if fdot(a, v) < 0:
        a = -a
    return angle * a


@njit(cache=True)
def rotation_matrix(v):
    """exp of a rotation vector (Rodrigues)."""
    return rotation_matrix_into(v, np.empty((3, 3)))


@njit(cache=True)
def rotation_matrix_into(v, out):
    """``rotation_matrix`` into ``out`` (3×3)."""
    angle = np.sqrt(fdot(v, v))
    # K = [v×] as a tuple of rows: indexable in the loops, no array to allocate
    K = ((0.0, -v[2], v[1]), (v[2], 0.0, -v[0]), (-v[1], v[0], 0.0))
    if angle < 1e-9:
        for i in range(3):
            for j in range(3):
                out[i, j] = (1.0 if i == j else 0.0) + K[i][j]
        return out
    # I + sin(θ)/θ K + (1 − cos θ)/θ² K², entry by entry (no temporaries); K² as BLAS forms K @ K
    a, b = np.sin(angle) / angle, (1.0 - np.cos(angle)) / angle**2
    for i in range(3):
        for j in range(3):
            kk = fma(K[i][2], K[2][j], fma(K[i][1], K[1][j], K[i][0] * K[0][j]))
            out[i, j] = ((1.0 if i == j else 0.0) + a * K[i][j]) + b * kk
    return out


@njit(cache=True)
def _coordinates(grid, position, frame, tangent, rate, omega, xi1_table, T, s):
    pi, e, d1, de, om = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    i, w = evaluate_path_into(grid, position, frame, tangent, rate, omega, s, pi, e, d1, de, om)
    return _coordinates_at(xi1_table, i, w, pi, e, T)


@njit(cache=True)
def _coordinates_at(xi1_table, i, w, pi, e, T):
    """``_coordinates`` from π(s*), C(s*) and the grid interval i, weight w of s* (``evaluate_path_into``)."""
    return coordinates_into(xi1_table, i, w, pi, e, T, np.empty((3, 3)), np.empty(6))


@njit(cache=True)
def coordinates_into(xi1_table, i, w, pi, e, T, R, out):
    """ξ (26)–(30) of the pose ``T`` (4×4, T in O, m) into ``out`` (6: m, rad), from π(s*), C(s*)
    and the grid interval i, weight w of s* (``evaluate_path_into``; ``xi1_table``: the
    table's ξ1 at its grid), with R_y R_Cᵀ formed in ``R`` (3×3)."""
    out[0] = (1.0 - w) * xi1_table[i] + w * xi1_table[i + 1]
    for a in (1, 2):  # (T's origin − π)·e_a, as ``dot`` sums
        acc = 0.0
        for b in range(3):
            acc += (T[b, 3] - pi[b]) * e[a, b]
        out[a] = acc
    out[3:] = rotation_vector(mm_into(T[:3, :3], e, R))  # R_y R_Cᵀ (e holds R_C's columns as rows)
    return out


@njit(cache=True)
def _coordinate_map(grid, position, frame, tangent, rate, omega, y_p, s):
    pi, e, d1, de, om = evaluate_path(grid, position, frame, tangent, rate, omega, s)
    return _coordinate_map_at(pi, e, d1, de, om, y_p)


@njit(cache=True)
def _coordinate_map_at(pi, e, d1, de, om, y_p):
    """``_coordinate_map`` from π, C, π′, C′ and π_o′ at s* (``evaluate_path_into``)."""
    return coordinate_map_into(pi, e, d1, de, om, y_p, np.empty((6, 6)))


@njit(cache=True)
def coordinate_map_into(pi, e, d1, de, om, y_p, L):
    """The map L (32) (6×6) into ``L``, from π, C, π′, C′, π_o′ at s* (``evaluate_path_into``)
    and T's position ``y_p`` in O (m)."""
    r = y_p - pi
    beta = 1.0 / (fdot(e[0], d1) - fdot(r, de[0]))
    L[:, :] = 0.0
    c = fdot(d1, e[0]) * beta
    for b in range(3):
        L[0, b] = c * e[0, b]
    for i in (1, 2):
        alpha = beta * (fdot(de[i], r) - fdot(e[i], d1))
        for b in range(3):
            L[i, b] = alpha * e[0, b] + e[i, b]
    for a in range(3):
        for b in range(3):
            L[3 + a, b] = -beta * om[a] * e[0, b]
        L[3 + a, 3 + a] = 1.0
    return L


def desired_pose(table: PathTable, xi: np.ndarray) -> tuple[np.ndarray, float]:
    """The pose of T in O (4×4, m) whose coordinates are ξ, and its s*.

    s* is where the geodesic position is ξ1; T's origin is π(s*) + ξ2 e2 + ξ3 e3, so
    (22) holds; its orientation is exp(ξ_o) R_C(s*).
    """
    s = table.s_at_xi1(xi[0])
    pi, e, _, _, _ = table.evaluate(s)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[3:]).as_matrix() @ e.T
    T[:3, 3] = pi + xi[1] * e[1] + xi[2] * e[2]
    return T, s

"""Contact of the part's mesh with the compliant draping roll (for ``tapeplan simulate``).

The roll is a cylinder of radius R and length L about T's y axis, its compliant layer a
Winkler foundation: each mesh vertex inside the cylinder pushes back with the pressure
k_w·d + c_w·ḋ (d its depth below the roll surface, ḋ the rate of it) over its share of
the surface (a third of its faces' area).  So tessellation, smoothing and tracking errors
show up as force variations, as they would on the robot.  The roll turns freely: the
only tangential force is the rolling resistance μ_r·F_n against the circumferential
motion.  SI: m, N, s; T-frame coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.small_linalg import fma


@dataclass(frozen=True)
class RollContact:
    """The roll's geometry and layer (SI): k_w in N/m³ (pressure per depth), c_w in N·s/m³."""

    radius: float
    length: float
    stiffness: float
    damping: float
    rolling_resistance: float


def roll_contact(cell) -> RollContact:
    r = cell.roll
    return RollContact(radius=r.radius_mm / 1000, length=r.length_mm / 1000,
                       stiffness=r.layer_stiffness_n_per_mm3 * 1e9, damping=r.layer_damping_ns_per_mm3 * 1e9,
                       rolling_resistance=r.rolling_resistance)


def vertex_areas(mesh: SurfaceMesh) -> np.ndarray:
    """A third of the area of each vertex's faces (mm²)."""
    tri = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    out = np.zeros(len(mesh.vertices))
    np.add.at(out, mesh.faces.ravel(), np.repeat(area / 3.0, 3))
    return out


@njit(cache=True)
def _wrench(points, areas, R, v_lin, omega, radius, half_length, k, c, mu):
    """Force and torque (about T's origin) on the part, in T coordinates; also F_n, contacts, depth.

    ``points`` (n,3) in the part's frame; R (3×3), v_lin[:3]: the part's pose in T
    (x_T = R p + v_lin[:3]); a point x (in T) of the part moves with v_lin[3:] + ω × x.
    Scalar arithmetic only: this runs at every controller step.
    """
    fx = fy = fz = mx = my = mz = 0.0
    normal_total = 0.0
    n_contact = 0
    deepest = 0.0
    cx = cz = 0.0            # Σ p a (ŷ × radial): the circumferential direction, weighted
    vx = vz = 0.0            # Σ p a · velocity (x, z: the circumferential plane)
    for i in range(points.shape[0]):
        p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
        x0 = R[0, 0] * p0 + R[0, 1] * p1 + R[0, 2] * p2 + v_lin[0]
        x1 = R[1, 0] * p0 + R[1, 1] * p1 + R[1, 2] * p2 + v_lin[1]
        if abs(x1) > half_length:
            continue
        x2 = R[2, 0] * p0 + R[2, 1] * p1 + R[2, 2] * p2 + v_lin[2]
        r = np.sqrt(x0 * x0 + x2 * x2)
        d = radius - r
        if d <= 0.0 or r == 0.0:
            continue
        n0, n2 = x0 / r, x2 / r
        u0 = v_lin[3] + omega[1] * x2 - omega[2] * x1
        u2 = v_lin[5] + omega[0] * x1 - omega[1] * x0
        pa = (k * d - c * (n0 * u0 + n2 * u2)) * areas[i]
        if pa <= 0.0:  # the layer only pushes
            continue
        f0, f2 = pa * n0, pa * n2
        fx += f0
        fz += f2
        mx += x1 * f2
        my += x2 * f0 - x0 * f2
        mz += -x1 * f0
        normal_total += pa
        n_contact += 1
        deepest = max(deepest, d)
        vx += u0 * pa
        vz += u2 * pa
        cx += n2 * pa      # ŷ × (n0, 0, n2) = (n2, 0, −n0)
        cz += -n0 * pa
    if mu > 0.0 and normal_total > 0.0:
        # rolling resistance at the pressure centroid, against its circumferential velocity
        norm = np.sqrt(cx * cx + cz * cz)
        if norm > 0.0:
            t0, t2 = cx / norm, cz / norm
            vt = (vx * t0 + vz * t2) / normal_total
            if abs(vt) > 1e-9:
                s = -np.sign(vt) * mu * normal_total
                fx += s * t0
                fz += s * t2
    return np.array([fx, fy, fz]), np.array([mx, my, mz]), normal_total, n_contact, deepest


def near_roll(contact: RollContact, points_o: np.ndarray, T_ot: np.ndarray, margin: float) -> np.ndarray:
    """Indices of the points within ``margin`` of the roll's cylinder (radially and axially)."""
    x = (points_o - T_ot[:3, 3]) @ T_ot[:3, :3]   # in T coordinates
    r = np.hypot(x[:, 0], x[:, 2])
    return np.flatnonzero((np.abs(x[:, 1]) <= 0.5 * contact.length + margin) & (r <= contact.radius + margin))


@dataclass(frozen=True)
class VertexGrid:
    """The part's vertices bucketed in a uniform grid of cubes (for ``near_roll_in_grid``).

    Cell (i, j, l) spans ``origin + cell_m·(i, j, l)`` … ``+ cell_m``; its vertices are
    ``order[starts[c] : starts[c + 1]]`` with c = (i·dims[1] + j)·dims[2] + l."""

    order: np.ndarray    # (n,) int64, vertex indices by cell
    starts: np.ndarray   # (n_cells + 1,) int64
    origin: np.ndarray   # (3,) m
    cell_m: float
    dims: np.ndarray     # (3,) int64


def vertex_grid(points_o: np.ndarray, cell_m: float) -> VertexGrid:
    """Bucket ``points_o`` (m) in cubes of edge ``cell_m``."""
    points_o = np.asarray(points_o, dtype=float).reshape(-1, 3)
    origin = points_o.min(axis=0) if len(points_o) else np.zeros(3)
    ijk = np.floor((points_o - origin) / cell_m).astype(np.int64)
    dims = (ijk.max(axis=0) + 1) if len(points_o) else np.ones(3, dtype=np.int64)
    cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.argsort(cell, kind="stable").astype(np.int64)
    starts = np.searchsorted(cell[order], np.arange(int(np.prod(dims)) + 1)).astype(np.int64)
    return VertexGrid(order=order, starts=starts, origin=origin, cell_m=float(cell_m), dims=dims.astype(np.int64))


@njit(cache=True, inline="always")
def _within_roll(points, v, T_ot, reach_r, reach_y):
    """Whether vertex v lies within reach_r of the roll's axis (T's y) and within reach_y of
    its middle plane; T coordinates formed as BLAS forms ``(points_o − t) @ R`` in ``near_roll``."""
    d0, d1, d2 = points[v, 0] - T_ot[0, 3], points[v, 1] - T_ot[1, 3], points[v, 2] - T_ot[2, 3]
    x1 = fma(d2, T_ot[2, 1], fma(d1, T_ot[1, 1], d0 * T_ot[0, 1]))
    if abs(x1) > reach_y:
        return False
    x0 = fma(d2, T_ot[2, 0], fma(d1, T_ot[1, 0], d0 * T_ot[0, 0]))
    x2 = fma(d2, T_ot[2, 2], fma(d1, T_ot[1, 2], d0 * T_ot[0, 2]))
    return np.hypot(x0, x2) <= reach_r


@njit(cache=True)
def near_roll_in_grid(points, order, starts, origin, cell_m, dims, T_ot, radius, half_length, margin, out):
    """``near_roll`` over the cells of a ``VertexGrid`` (its ``order``, ``starts``, ``origin``,
    ``cell_m``, ``dims``) the roll's cylinder (``radius``, ``half_length``, m, grown by
    ``margin``) can reach, the roll placed by ``T_ot`` (T in O): writes the indices of the
    vertices ``points`` (m, in O) within it, ascending, to ``out`` and returns how many."""
    reach_r, reach_y = radius + margin, half_length + margin
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for a in range(3):
        # the cylinder's extent along O's axis a: its axis (T's y) and a disc of radius reach_r
        ax = T_ot[a, 1]
        ext = abs(ax) * reach_y + reach_r * np.sqrt(max(1.0 - ax * ax, 0.0)) + cell_m * 1e-6
        lo[a] = max(int(np.floor((T_ot[a, 3] - ext - origin[a]) / cell_m)), 0)
        hi[a] = min(int(np.floor((T_ot[a, 3] + ext - origin[a]) / cell_m)), dims[a] - 1)
    n = 0
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            for l in range(lo[2], hi[2] + 1):
                c = (i * dims[1] + j) * dims[2] + l
                for m in range(starts[c], starts[c + 1]):
                    if _within_roll(points, order[m], T_ot, reach_r, reach_y):
                        out[n] = order[m]
                        n += 1
    out[:n] = np.sort(out[:n])
    return n


@njit(cache=True)
def near_roll_among(points, idx, T_ot, radius, half_length, margin, out):
    """The entries of ``idx`` (indices into ``points``, m in O) within ``margin`` (m) of the roll
    (``radius``, ``half_length``, m; placed by ``T_ot``), in their order, written to ``out``;
    returns how many."""
    n = 0
    for m in range(idx.shape[0]):
        if _within_roll(points, idx[m], T_ot, radius + margin, half_length + margin):
            out[n] = idx[m]
            n += 1
    return n


@njit(cache=True)
def _contact_in_o(points, areas, T_ot, v_o, omega_o, radius, half_length, k, c, mu):
    wrench = np.empty(6)
    fn, n, deepest = contact_in_o_into(points, areas, T_ot, v_o, omega_o, radius, half_length, k, c, mu,
                                        np.empty((3, 3)), np.empty(6), np.empty(3), wrench)
    return wrench[:3], wrench[3:], fn, n, deepest


@njit(cache=True)
def contact_in_o_into(points, areas, T_ot, v_o, omega_o, radius, half_length, k, c, mu, R_to, lin, w_t, wrench):
    """``contact_wrench``'s kernel (the simulation's step calls it with its own buffers): the
    Winkler roll's wrench on the vertices ``points`` (m, in O) with ``areas`` (m²), the part
    moving with ``v_o``, ``omega_o`` (in O), the roll (``radius``, ``half_length`` m,
    stiffness ``k`` N/m³, damping ``c``, rolling resistance ``mu``) placed by ``T_ot``: the
    wrench (f, m in O about O's origin) to ``wrench`` (6);
    returns F_n, the number of contacts, the deepest penetration.  ``R_to`` (3×3), ``lin`` (6),
    ``w_t`` (3) are scratch: the O → T rotation, the part's position and velocity in T
    (``_wrench``'s v_lin) and its angular velocity in T.  Scalar loops in ``mv``'s order of sums."""
    for a in range(3):
        for b in range(3):
            R_to[a, b] = T_ot[b, a]
    for a in range(3):
        t = v = w = 0.0
        for b in range(3):
            t += R_to[a, b] * T_ot[b, 3]
            v += R_to[a, b] * v_o[b]
            w += R_to[a, b] * omega_o[b]
        lin[a] = -t                    # O's origin in T
        lin[3 + a] = v
        w_t[a] = w
    # a point x of the part (in T) moves with lin[3:] + ω × x, so lin[3:] = v_t − ω_t × t
    t0, t1, t2 = lin[0], lin[1], lin[2]
    lin[3] -= w_t[1] * t2 - w_t[2] * t1
    lin[4] -= w_t[2] * t0 - w_t[0] * t2
    lin[5] -= w_t[0] * t1 - w_t[1] * t0
    f, m_t, fn, n, deepest = _wrench(points, areas, R_to, lin, w_t, radius, half_length, k, c, mu)
    m0 = m_t[0] - (t1 * f[2] - t2 * f[1])   # about O's origin: m_t − t × f
    m1 = m_t[1] - (t2 * f[0] - t0 * f[2])
    m2 = m_t[2] - (t0 * f[1] - t1 * f[0])
    for a in range(3):                      # back to O: R_toᵀ f, R_toᵀ m
        wrench[a] = (0.0 + R_to[0, a] * f[0] + R_to[1, a] * f[1]) + R_to[2, a] * f[2]
        wrench[3 + a] = (0.0 + R_to[0, a] * m0 + R_to[1, a] * m1) + R_to[2, a] * m2
    return fn, n, deepest


def contact_wrench(contact: RollContact, points_o: np.ndarray, areas_m2: np.ndarray, T_ot: np.ndarray,
                   v_o: np.ndarray, omega_o: np.ndarray):
    """The roll's wrench on the part in O coordinates about O's origin (f, m in N, N·m), F_n (N),
    the number of vertices in contact and the deepest penetration (m).

    ``points_o`` (m) and ``areas_m2`` are the candidate vertices (those near the roll);
    ``T_ot`` the pose of T in O; ``v_o``, ``omega_o`` the part's velocity (of O's
    origin) and angular velocity, in O coordinates.
    """
    return _contact_in_o(np.ascontiguousarray(points_o, dtype=float), np.ascontiguousarray(areas_m2, dtype=float),
                         np.ascontiguousarray(T_ot, dtype=float), np.ascontiguousarray(v_o, dtype=float),
                         np.ascontiguousarray(omega_o, dtype=float), contact.radius, 0.5 * contact.length,
                         contact.stiffness, contact.damping, contact.rolling_resistance)


def press_depth(contact: RollContact, force_n: float) -> float:
    """Depth (m) a flat part must sink into the layer, over the roll's whole length, to be
    pushed back with ``force_n``: F(δ) = 2 k L h (R asinh(b/h) − b), h = R − δ,
    b = √(R² − h²) (tests/test_contact.py checks the contact against it).  A curved part
    touches less of the roll and sinks a little deeper."""
    R, L, k = contact.radius, contact.length, contact.stiffness

    def force(d):
        h = R - d
        b = math.sqrt(max(R * R - h * h, 0.0))
        return 2.0 * k * L * h * (R * math.asinh(b / h) - b)

    lo, hi = 0.0, 0.5 * R
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if force(mid) < force_n else (lo, mid)
    return 0.5 * (lo + hi)

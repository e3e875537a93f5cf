"""The smooth surface model's geometry (``--surface smooth``): Phong patches on fitted normals.

The polyhedron's own geodesics err by the order of the edge length times the surface
curvature, and that error only falls linearly with the edge length.  The smooth model
traces the path on a smooth surface through the mesh vertices instead
(:mod:`tapeplan.geometry.smooth_trace`).  Every triangle f carries
a Phong tessellation patch (Boubekeur & Alexa 2008) built from its corner positions
P_i and vertex normals n_i,

.. math::

    \\sigma_f(b) = p(b) + \\alpha \\sum_i b_i \\,((P_i - p(b))\\cdot n_i)\\, n_i,
    \\qquad p(b) = \\sum_i b_i P_i ,

in the barycentric coordinates b = (1 − u − v, u, v) with the surface parameters
s = (u, v).  With α = 1/2 and exact normals the offset is the height of the surface's
osculating quadric over the triangle, i.e. the patch matches the surface to second
order (Boubekeur & Alexa's α = 3/4 overshoots).  σ_f is a quadratic polynomial in (u, v); neighbouring patches agree
along shared edges (C0), and where all normals are equal (a plane) the patch *is* the
triangle.  The vertex normals come from a local cubic fit (:func:`fitted_vertex_normals`):
the Phong surface inherits the normals' error times the edge length, and the fit is
~30–60× more accurate than angle weighting on smooth surfaces.

This file holds the patches (:class:`SmoothGeometry`, built once per mesh by
:func:`build_smooth_geometry`), the fitted normals and the look-up of a patch's point and
normal (:func:`patch_frame`, compiled, also called by the tracer's kernels).

Units: mm, rad, 1/mm.  The tape lies on the side the face normals point to.  The fit is
compiled with numba when it is installed (cached on disk); without it the same code runs
in Python, ~100× slower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - same results, pure Python speed
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda fn: fn)

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.small_linalg import cholesky_into, cholesky_substitute_into

#: Phong shape factor α: with 1/2 the patch matches the surface to second order (module docstring).
PHONG_ALPHA = 0.5
#: A step turns the tangent (κg) or the surface normal (patch curvature) by at most this (rad);
#: with the 8th-order formula the local error is ~1e-12 of the radius of curvature.
STEP_TURN_RAD = 0.1

#: Vertex normals: cubic fit over this many rings of neighbours, fitted this many times
#: in the frame of the previous estimate (a refit changed nothing measurable); rejected
#: when turned more than this from the area-weighted normal (rad); Cholesky pivots below
#: this relative size mean "not determined".
JET_RINGS = 2
JET_ITERATIONS = 1
JET_MAX_DEVIATION_RAD = 0.25
JET_PIVOT_TOL = 1e-10
#: In-plane distance (in units of the neighbourhood's mean distance) below which a
#: neighbour's fit weight stops growing (see _jet_normals).
JET_MIN_DISTANCE = 0.1


# --------------------------------------------------------------------------- patches


@dataclass(frozen=True, eq=False)
class SmoothGeometry:
    """Per-face Phong patches of a mesh, in monomial form.

    Attributes:
        coef: (F, 6, 3) rows (a, b, c, d, e, g) of σ_f(u, v) = a + b u + c v + d u² + e uv + g v², mm.
        step_mm: (F,) longest integration step on the face (curvature bound), mm.
        min_edge_mm: shortest edge of the mesh, mm.
    """

    coef: np.ndarray
    step_mm: np.ndarray
    min_edge_mm: float


def phong_coefficients(P: np.ndarray, n: np.ndarray, alpha: float = PHONG_ALPHA) -> np.ndarray:
    """Monomial coefficients of Phong patches.

    Args:
        P: (F, 3, 3) corner positions, mm.  n: (F, 3, 3) unit corner normals.
    Returns:
        (F, 6, 3) rows (a, b, c, d, e, g) of σ = a + b u + c v + d u² + e uv + g v² with
        (u, v) = (b1, b2).  Expanding the module docstring's σ with
        (P_i − p)·n_i = m_i − u (e1·n_i) − v (e2·n_i), e_k = P_k − P0, m_i = (P_i − P0)·n_i.
    """
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    n0, n1, n2 = n[:, 0], n[:, 1], n[:, 2]
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)[:, None]
    a01, a02 = dot(e1, n0), dot(e2, n0)
    m11, m12 = dot(e1, n1), dot(e2, n1)
    m21, m22 = dot(e1, n2), dot(e2, n2)
    coef = np.empty((len(P), 6, 3))
    coef[:, 0] = P[:, 0]
    coef[:, 1] = e1 + alpha * (-a01 * n0 + m11 * n1)
    coef[:, 2] = e2 + alpha * (-a02 * n0 + m22 * n2)
    coef[:, 3] = alpha * (a01 * n0 - m11 * n1)
    coef[:, 4] = alpha * ((a01 + a02) * n0 - m12 * n1 - m21 * n2)
    coef[:, 5] = alpha * (a02 * n0 - m22 * n2)
    return coef


def face_step_lengths(P: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Longest step per face (mm): STEP_TURN_RAD / normal curvature of the patch.

    The normal curvature is estimated as max |n_i − n_j| / |P_i − P_j| over the edges.
    """
    edge = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2)
    turn = np.linalg.norm(n - np.roll(n, 1, axis=1), axis=2)
    curv = np.max(turn / np.maximum(edge, 1e-300), axis=1)
    return STEP_TURN_RAD / np.maximum(curv, 1e-300)


# --------------------------------------------------------------------------- normals


def _vertex_rings(faces: np.ndarray, n_vertices: int, rings: int):
    """CSR (ptr, idx) of the vertices within ``rings`` edges of each vertex (itself included)."""
    import scipy.sparse as sp

    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    adj = sp.csr_matrix((np.ones(2 * len(a)), (np.concatenate((a, b)), np.concatenate((b, a)))),
                        shape=(n_vertices, n_vertices)) + sp.identity(n_vertices, format="csr")
    reach = adj
    for _ in range(rings - 1):
        reach = reach @ adj
    reach = reach.tocsr()
    reach.sort_indices()
    return reach.indptr.astype(np.int64), reach.indices.astype(np.int64)


@njit(cache=True)
def _solve_spd(N, r, m):
    """Cholesky solve of the leading m×m block of N x = r; None-like (ok=False) if not well posed."""
    scale = 0.0
    for i in range(m):
        scale = max(scale, N[i, i])
    L = np.zeros((m, m))
    if not cholesky_into(N, m, L, JET_PIVOT_TOL * scale):
        return np.zeros(m), False
    return cholesky_substitute_into(L, m, r[:m].copy().reshape(m, 1), np.zeros((m, 1)))[:, 0], True


@njit(cache=True)
def _jet_normals(V, n0, ptr, idx, n_iter, max_dev_cos):
    """Normals of a least-squares cubic height function over each vertex's neighbourhood.

    z(x, y) = c1 x + c2 y + quadratic + cubic terms through the vertex, in a frame whose
    z axis is the current normal estimate (the osculating jet of Cazals & Pouget); the
    fitted normal is (−c1, −c2, 1).  Residuals are weighted by 1/r² (r the in-plane
    distance): of the weights 1, 1/r, …, 1/r⁴ this gave the smallest normal errors on
    regular and irregular meshes of spheres, ellipsoids and tori.
    n0 is the first frame.  Falls back to a quadratic fit, then to n0, when the
    neighbourhood does not determine the cubic, and to n0 when the fit turns away from
    it by more than arccos(max_dev_cos) (a crease, not a smooth surface).
    """
    nv = V.shape[0]
    n = n0.copy()
    row = np.empty(9)
    for _ in range(n_iter):
        out = np.empty_like(n)
        for v in range(nv):
            zx, zy, zz = n[v, 0], n[v, 1], n[v, 2]
            # Frame (a, b, z): a ⟂ z from the coordinate axis least aligned with z.
            if abs(zx) < 0.9:
                ax, ay, az = 0.0, zz, -zy
            else:
                ax, ay, az = -zz, 0.0, zx
            la = math.sqrt(ax * ax + ay * ay + az * az)
            ax, ay, az = ax / la, ay / la, az / la
            bx, by, bz = zy * az - zz * ay, zz * ax - zx * az, zx * ay - zy * ax
            # Length scale of the neighbourhood, for conditioning.
            ell, cnt = 0.0, 0
            for q in range(ptr[v], ptr[v + 1]):
                w = idx[q]
                if w != v:
                    dx, dy, dz = V[w, 0] - V[v, 0], V[w, 1] - V[v, 1], V[w, 2] - V[v, 2]
                    ell += math.sqrt(dx * dx + dy * dy + dz * dz)
                    cnt += 1
            if cnt < 5:
                out[v] = n0[v]
                continue
            ell /= cnt
            N = np.zeros((9, 9))
            r = np.zeros(9)
            for q in range(ptr[v], ptr[v + 1]):
                w = idx[q]
                if w == v:
                    continue
                dx, dy, dz = V[w, 0] - V[v, 0], V[w, 1] - V[v, 1], V[w, 2] - V[v, 2]
                x = (dx * ax + dy * ay + dz * az) / ell
                y = (dx * bx + dy * by + dz * bz) / ell
                h = (dx * zx + dy * zy + dz * zz) / ell
                r2 = x * x + y * y
                # Floored: a neighbour almost on top of the vertex (a sliver's other end,
                # 1e-4 mm away) would get ~1e18 times the others' weight, the Cholesky
                # pivots of the rest fall below JET_PIVOT_TOL and the normal drops to the
                # area-weighted fallback — on a prism cylinder with one 1e-4 mm facet that
                # moved the surface by 0.025 mm instead of 1e-4 mm.  The floor only
                # touches neighbours nearer than JET_MIN_DISTANCE × the mean distance.
                r2f = max(r2, JET_MIN_DISTANCE * JET_MIN_DISTANCE)
                wt = 1.0 / (r2f * r2f)
                row[0], row[1], row[2], row[3], row[4] = x, y, x * x, x * y, y * y
                row[5], row[6], row[7], row[8] = x * x * x, x * x * y, x * y * y, y * y * y
                for i in range(9):
                    r[i] += wt * row[i] * h
                    for j in range(i + 1):
                        N[i, j] += wt * row[i] * row[j]
            for i in range(9):
                for j in range(i + 1, 9):
                    N[i, j] = N[j, i]
            c, ok = _solve_spd(N, r, 9) if cnt >= 12 else _solve_spd(N, r, 5)
            if not ok:
                c, ok = _solve_spd(N, r, 5)
            if not ok:
                out[v] = n0[v]
                continue
            mx = zx - c[0] * ax - c[1] * bx
            my = zy - c[0] * ay - c[1] * by
            mz = zz - c[0] * az - c[1] * bz
            lm = math.sqrt(mx * mx + my * my + mz * mz)
            mx, my, mz = mx / lm, my / lm, mz / lm
            if mx * n0[v, 0] + my * n0[v, 1] + mz * n0[v, 2] < max_dev_cos:
                out[v] = n0[v]
            else:
                out[v, 0], out[v, 1], out[v, 2] = mx, my, mz
        n = out
    return n


def fitted_vertex_normals(mesh: SurfaceMesh) -> np.ndarray:
    """(V, 3) unit vertex normals from a cubic fit over each vertex's 2-ring.

    On smooth surfaces these are ~30× (regular meshes) to ~60× (irregular meshes) closer
    to the true normals than the angle-weighted ones, whose error is second order in
    the edge length (and first order on irregular meshes); the Phong surface inherits
    that error as position error ~ edge × normal error.
    """
    ptr, idx = _vertex_rings(mesh.faces, len(mesh.vertices), JET_RINGS)
    return _jet_normals(mesh.vertices, area_weighted_normals(mesh), ptr, idx,
                        JET_ITERATIONS, math.cos(JET_MAX_DEVIATION_RAD))


def area_weighted_normals(mesh: SurfaceMesh) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals: the fit's frame and fallback.

    Unlike angle weights, area weights give a folded-over sliver (a corner angle near π,
    next to no area) next to no say, so the frame stays usable on such defects.
    """
    tri = mesh.vertices[mesh.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    corners = mesh.faces.ravel()
    n = np.column_stack([np.bincount(corners, weights=np.repeat(cross[:, c], 3), minlength=len(mesh.vertices))
                         for c in range(3)])
    norm = np.linalg.norm(n, axis=1)
    bad = norm <= 0.0
    n[bad] = mesh.vertex_normals[bad]
    norm[bad] = 1.0
    return np.ascontiguousarray(n / norm[:, None])


def build_smooth_geometry(mesh: SurfaceMesh) -> SmoothGeometry:
    """The mesh's Phong patches (the smooth surface model builds them once per mesh)."""
    P = mesh.vertices[mesh.faces]
    n = fitted_vertex_normals(mesh)[mesh.faces]
    edge = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2)
    return SmoothGeometry(coef=np.ascontiguousarray(phong_coefficients(P, n)),
                          step_mm=face_step_lengths(P, n), min_edge_mm=float(edge.min()))


@njit(cache=True)
def patch_frame(cf, u, v):
    """Point σ, tangents σ_u, σ_v and unit normal σ_n (eq. (2)) of a patch at (u, v)."""
    x = cf[0] + cf[1] * u + cf[2] * v + cf[3] * (u * u) + cf[4] * (u * v) + cf[5] * (v * v)
    su = cf[1] + 2.0 * cf[3] * u + cf[4] * v
    sv = cf[2] + cf[4] * u + 2.0 * cf[5] * v
    nrm = np.cross(su, sv)
    nrm /= math.sqrt(nrm[0] ** 2 + nrm[1] ** 2 + nrm[2] ** 2)
    return x, su, sv, nrm


def patch_point_normal(geometry: SmoothGeometry, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
    """Point σ (mm) and unit normal σ_n of the smooth surface on ``face`` at barycentric ``bary``."""
    b = np.asarray(bary, dtype=float)
    x, _, _, n = patch_frame(geometry.coef[face], float(b[1]), float(b[2]))
    return x, n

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
triangle.  The normals come from a local cubic fit (:func:`fitted_vertex_normals`):
the Phong surface inherits the normals' error times the edge length, and the fit is
~30–60× more accurate than angle weighting on smooth surfaces.

The normals are per face corner, not per vertex: a vertex's fan is split at feature edges
(:mod:`tapeplan.geometry.smooth_features`) into wedges, and each wedge gets a normal fitted
on its own side only (:func:`smooth_corner_normals`).  So no normal is averaged across a
crease: a plane is its own triangles (a box's top face of two triangles has zero lift), a
CAD cylinder's rim-to-rim slivers carry radial normals and a cylinder-like patch, and every
patch lies within FEATURE_LIFT_MM of its triangle.  Patches sharing an edge inside a wedge
share its corner normals and meet C0; across a feature edge they meet where the corner
normals are perpendicular to the edge (planes, straight rims), else with a gap of the
order of the chord's sagitta (a curved rim: 0.05 mm on a 64-gon of r 40).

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

from tapeplan.geometry.mesh import SurfaceMesh, cross3
from tapeplan.geometry.smooth_features import (FEATURE_DIHEDRAL_RAD, bulging_planes, corner_wedges, edge_dihedrals,
                                               feature_edges, plane_regions)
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
#: Feature rule 2 (smooth_corner_normals): a face whose patch lies more than this (mm) off its
#: triangle's plane, sampled on a lattice of LIFT_LATTICE intervals per edge, keeps its plane;
#: the normals are refitted at most FEATURE_ROUNDS times.
FEATURE_LIFT_MM = 0.5
LIFT_LATTICE = 6
FEATURE_ROUNDS = 10


# --------------------------------------------------------------------------- patches


@dataclass(frozen=True, eq=False)
class SmoothGeometry:
    """Per-face Phong patches of a mesh, in monomial form.

    Attributes:
        coef: (F, 6, 3) rows (a, b, c, d, e, g) of σ_f(u, v) = a + b u + c v + d u² + e uv + g v², mm.
        step_mm: (F,) longest integration step on the face (curvature bound), mm.
        min_edge_mm: shortest edge of the mesh, mm.
        wedge: (F, 3) the wedge of each face corner
            (:func:`tapeplan.geometry.smooth_features.corner_wedges`): corners of one vertex in
            one wedge share their normal; between two wedges lies a feature edge.
    """

    coef: np.ndarray
    step_mm: np.ndarray
    min_edge_mm: float
    wedge: np.ndarray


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
    """CSR (ptr, idx) of the vertices within ``rings`` edges of each vertex (itself included),
    each row ascending (the order the fit sums its neighbours in)."""
    from tapeplan.geometry.mesh_sorts import vertex_rings

    return vertex_rings(np.ascontiguousarray(faces, dtype=np.int64), int(n_vertices), int(rings))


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
    """(V, 3) unit vertex normals from a cubic fit over each vertex's 2-ring, features ignored.

    On smooth surfaces these are ~30× (regular meshes) to ~60× (irregular meshes) closer
    to the true normals than the angle-weighted ones, whose error is second order in
    the edge length (and first order on irregular meshes); the Phong surface inherits
    that error as position error ~ edge × normal error.  The smooth model takes its normals
    per face corner, split at feature edges (:func:`fitted_corner_normals`); on a mesh
    without feature edges the two are the same.
    """
    ptr, idx = _vertex_rings(mesh.faces, len(mesh.vertices), JET_RINGS)
    return _jet_normals(mesh.vertices, area_weighted_normals(mesh), ptr, idx,
                        JET_ITERATIONS, math.cos(JET_MAX_DEVIATION_RAD))


def area_weighted_normals(mesh: SurfaceMesh) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals: the fit's frame and fallback.

    Unlike angle weights, area weights give a folded-over sliver (a corner angle near π,
    next to no area) next to no say, so the frame stays usable on such defects.
    """
    return _area_weighted(mesh.vertices, mesh.faces, len(mesh.vertices), mesh.vertex_normals)


def _area_weighted(vertices: np.ndarray, faces: np.ndarray, n_out: int, fallback: np.ndarray) -> np.ndarray:
    """(n_out, 3) unit sums of the face cross products over the corners ``faces`` name
    (``fallback`` rows where they cancel)."""
    tri = vertices[faces]
    cross = cross3(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    corners = faces.ravel()
    n = np.column_stack([np.bincount(corners, weights=np.repeat(cross[:, c], 3), minlength=n_out)
                         for c in range(3)])
    norm = np.linalg.norm(n, axis=1)
    bad = norm <= 0.0
    n[bad] = fallback[bad]
    norm[bad] = 1.0
    return np.ascontiguousarray(n / norm[:, None])


# --------------------------------------------------------------------------- normals at features


def angle_weighted_wedge_normals(mesh: SurfaceMesh, wedge: np.ndarray, n_wedges: int) -> np.ndarray:
    """(W, 3) unit angle-weighted normals of the wedges (the face normals weighted by the corner angles).

    Angle weights do not see how a region is split into triangles: a cylinder's side of
    rim-to-rim quads, each split into two triangles, gives a rim vertex two triangles of one
    quad and one of the next, and area weights tilt its normal by a sixth of the facet angle
    (0.94° on a 64-gon); angle weights give a quarter turn to each quad, the radial normal.
    """
    w = mesh.corner_angles[:, :, None] * mesh.face_normals[:, None, :]
    n = np.column_stack([np.bincount(wedge.ravel(), weights=w[..., c].ravel(), minlength=n_wedges)
                         for c in range(3)])
    norm = np.linalg.norm(n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / norm[:, None]  # NaN where the faces cancel (the caller keeps its fallback there)


def fitted_corner_normals(mesh: SurfaceMesh, feature: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) unit normal of every face corner and (F, 3) its wedge (:func:`corner_wedges`):
    the cubic fit of :func:`fitted_vertex_normals` on the mesh cut open along its feature
    edges (``feature``, (F, 3) bool, by default rule 1 only: :func:`feature_edges`).

    Every wedge of a vertex's fan is a vertex of its own, so the fit of a wedge sees only the
    faces on its side of the features, and every corner of the wedge gets that one normal: no
    normal is averaged across a feature, the patches stay C0 across the other edges, and a
    wedge whose faces are coplanar gets their plane's normal (every height in the fit is 0),
    so a planar face whose corners are all such wedges is its own triangle.  The fit's frame
    and fallback is the area-weighted normal (as in :func:`fitted_vertex_normals`) except at
    the vertices of feature edges, where it is the wedge's angle-weighted normal
    (:func:`angle_weighted_wedge_normals`): there the fit is one-sided and, on rim-to-rim
    slivers, sees only two rims and does not determine the normal, so the fallback is what
    the corner gets.  More than two rings from a feature nothing changes.
    """
    if feature is None:
        feature = feature_edges(mesh)
    wedge, wedge_vertex = corner_wedges(mesh, feature)
    n_wedges = len(wedge_vertex)
    V = np.ascontiguousarray(mesh.vertices[wedge_vertex])
    n0 = _area_weighted(V, wedge, n_wedges, mesh.vertex_normals[wedge_vertex])
    on_feature = np.zeros(len(mesh.vertices), dtype=bool)
    on_feature[mesh.faces[feature]] = True  # both ends: every feature edge is marked in both its faces
    at_feature = on_feature[wedge_vertex]
    if at_feature.any():
        angle_n = angle_weighted_wedge_normals(mesh, wedge, n_wedges)
        use = at_feature & np.isfinite(angle_n).all(axis=1)
        n0[use] = angle_n[use]
    ptr, idx = _vertex_rings(wedge, n_wedges, JET_RINGS)
    n = _jet_normals(V, n0, ptr, idx, JET_ITERATIONS, math.cos(JET_MAX_DEVIATION_RAD))
    return n[wedge], wedge


def patch_lifts(P: np.ndarray, n: np.ndarray, lattice: int = LIFT_LATTICE) -> np.ndarray:
    """(F,) largest distance (mm) of each Phong patch from its triangle's plane, sampled on the
    barycentric lattice of spacing 1/``lattice`` (what map's lift check measures at the path's
    samples, :meth:`tapeplan.geometry.surface.SurfaceModel.lift`).

    P: (F, 3, 3) corner positions, mm; n: (F, 3, 3) unit corner normals.  The lift at b is
    (σ(b) − p(b))·n_f = α Σ_i b_i ((P_i − p)·n_i)(n_i·n_f).
    """
    return _patch_lifts(np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(n, dtype=np.float64),
                        int(lattice), PHONG_ALPHA)


@njit(cache=True)
def _patch_lifts(P, n, k, alpha):
    out = np.zeros(P.shape[0])
    m = np.empty((3, 3))
    c = np.empty(3)
    for f in range(P.shape[0]):
        e1 = P[f, 1] - P[f, 0]
        e2 = P[f, 2] - P[f, 0]
        nf = np.cross(e1, e2)
        ln = math.sqrt(nf[0] ** 2 + nf[1] ** 2 + nf[2] ** 2)
        if ln == 0.0:
            continue
        nf /= ln
        for i in range(3):
            c[i] = n[f, i, 0] * nf[0] + n[f, i, 1] * nf[1] + n[f, i, 2] * nf[2]  # n_i·n_f
            for j in range(3):
                m[i, j] = n[f, i, 0] * P[f, j, 0] + n[f, i, 1] * P[f, j, 1] + n[f, i, 2] * P[f, j, 2]  # n_i·P_j
        worst = 0.0
        for a in range(k + 1):
            for bb in range(k + 1 - a):
                b = ((k - a - bb) / k, a / k, bb / k)
                lift = 0.0
                for i in range(3):
                    h = m[i, i] - (b[0] * m[i, 0] + b[1] * m[i, 1] + b[2] * m[i, 2])  # (P_i − p)·n_i
                    lift += b[i] * h * c[i]
                worst = max(worst, abs(alpha * lift))
        out[f] = worst
    return out


def smooth_corner_normals(mesh: SurfaceMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smooth model's corner normals (F, 3, 3), their wedges (F, 3) and the feature edges (F, 3).

    The feature edges (:mod:`tapeplan.geometry.smooth_features`) are (1) the edges whose
    dihedral exceeds FEATURE_DIHEDRAL_RAD (:func:`feature_edges`); (2) every edge of a face the
    fit leaves unfit — a corner normal more than FEATURE_DIHEDRAL_RAD from the face's, or the
    patch more than FEATURE_LIFT_MM off the triangle's plane (:func:`patch_lifts`): that face
    keeps its own plane; (3) the edges round a plane region that bulges
    (:func:`bulging_planes`): it stays flat.  After (2) and (3) the normals are fitted again,
    since the neighbours' wedges have changed, until nothing changes (at most FEATURE_ROUNDS
    times; a face left alone is its own plane, so the rounds end: one or two on every part
    tried).  Guarantees (beyond rounding), on every mesh: a face whose corners are all on
    features or in a plane is its own triangle; once the rounds end with nothing left to
    change (as on every mesh tried), every patch lies within FEATURE_LIFT_MM of its triangle
    (sampled by :func:`patch_lifts`) and every corner normal within FEATURE_DIHEDRAL_RAD of
    its face's.
    """
    dihedral = edge_dihedrals(mesh)
    feature = feature_edges(mesh, dihedral)
    region = plane_regions(mesh, dihedral)
    has = mesh.neighbors >= 0
    for _ in range(FEATURE_ROUNDS):
        n, wedge = fitted_corner_normals(mesh, feature)
        lift = patch_lifts(mesh.vertices[mesh.faces], n)
        cos = np.einsum("fcx,fx->fc", n, mesh.face_normals).min(axis=1)
        unfit = (cos < math.cos(FEATURE_DIHEDRAL_RAD)) | (lift > FEATURE_LIFT_MM)
        new = (unfit[:, None] & has & ~feature) | bulging_planes(mesh, region, lift, feature)
        if not new.any():
            break
        f, e = np.nonzero(new)  # marked in both faces
        feature = feature.copy()
        feature[f, e] = True
        feature[mesh.neighbors[f, e], mesh.neighbor_edge[f, e]] = True
    return n, wedge, feature


def build_smooth_geometry(mesh: SurfaceMesh) -> SmoothGeometry:
    """The mesh's Phong patches (the smooth surface model builds them once per mesh)."""
    P = mesh.vertices[mesh.faces]
    n, wedge, _ = smooth_corner_normals(mesh)
    edge = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2)
    return SmoothGeometry(coef=np.ascontiguousarray(phong_coefficients(P, n)),
                          step_mm=face_step_lengths(P, n), min_edge_mm=float(edge.min()),
                          wedge=wedge)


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

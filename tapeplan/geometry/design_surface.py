"""The design surface model's geometry (``--surface design``): a STEP part's own B-rep surfaces.

A STEP part's mesh knows the B-rep face of every triangle and, where the face is analytic,
its surface (:mod:`tapeplan.geometry.brep`).  The design model maps tapes on those surfaces
themselves, so the path follows the design and not its tessellation, whatever
``--step-tolerance``.  The surface is cut into *pieces*:

* one per analytic surface (plane, cylinder, cone, sphere, torus; B-rep faces on the same
  surface, such as a bore's two half-cylinders, share one), exact: closest point, normal and
  normal curvature in closed form (:func:`surface_point`, :func:`normal_curvature`);
* one per free-form face (B-spline, NURBS, Bezier, an extrusion or revolution of a curve)
  whose surface was read (:class:`tapeplan.geometry.brep.FreeformSurface`), exact: its
  rational B-spline evaluated compiled (:mod:`tapeplan.geometry.bspline`), the closest point by
  Newton from the last parameters;
* one per triangle of a free-form face whose surface was not read (OpenCASCADE's Python
  bindings not installed, an offset surface) or does not hold the face's triangles: the Phong
  patch of the smooth model (:mod:`tapeplan.geometry.smooth_surface`) on the B-rep's exact
  normals at the triangle's corners, the mesh-based fallback on those faces.

Each piece is oriented to the side the mesh's faces point to (the tape side).  A point over a
triangle of an analytic or B-spline piece is found from the triangle by its *footprint*: the
point of the piece on the line through the triangle's point along the triangle's normal (the
inverse of the orthogonal projection onto the triangle's plane, :func:`footprint_bary`); over a
patch, by the patch's parameters.  Pieces are rows of floats, one after the other in a flat
table (a B-spline's row holds its knots and poles, so rows differ in length), so that the
compiled kernels of the tracer (:mod:`tapeplan.geometry.design_trace`) can evaluate them.

Units: mm, rad, 1/mm.  Compiled with numba when it is installed (cached on disk); without it
the same code runs in Python, much slower.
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

from tapeplan.geometry.brep import BrepFaces, FreeformSurface, Primitive
from tapeplan.geometry.bspline import (bspline_derivatives, bspline_normal_curvature, bspline_project, bspline_row,
                                       project_points)
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.mesh_sorts import closest_near
from tapeplan.geometry.smooth_surface import STEP_TURN_RAD, face_step_lengths, phong_coefficients

#: Piece kinds (column 0 of a piece row).
PLANE, CYLINDER, CONE, SPHERE, TORUS, PATCH, BSPLINE = 0, 1, 2, 3, 4, 5, 6
_KIND = {"plane": PLANE, "cylinder": CYLINDER, "cone": CONE, "sphere": SPHERE, "torus": TORUS}
#: Floats per analytic piece row: kind, side, origin (3), axis (3), radius, minor radius or
#: semi-angle, cos and sin of the semi-angle; a patch: kind, side, its 6 × 3 monomial
#: coefficients.  A B-spline row is longer (:func:`tapeplan.geometry.bspline.bspline_row`).
ROW = 20
#: Newton iterations of the patch projection and of the footprint line's intersection.
NEWTON_STEPS = 30
#: Two B-rep faces whose surfaces agree to this (mm, and rad in the axes) are one piece.
SAME_SURFACE_MM = 1e-6
#: A free-form surface holds its face's triangles when every corner lies this close to it (mm;
#: the tessellation's nodes are points of the surface, stored in float32 metres: ~1e-5 mm).
ON_SURFACE_MM = 1e-3


@dataclass(frozen=True, eq=False)
class DesignGeometry:
    """The pieces of a STEP part's design surface over its mesh.

    Attributes:
        table: the piece rows one after the other (module docstring).
        piece_start: (P + 1,) where each piece's row starts in ``table`` (and the end).
        piece_of_face: (F,) the piece over each triangle.
        face_origin: (F, 3) each triangle's corner 0, mm.
        face_dual: (F, 2, 3) rows giving the plane barycentric (u, v) = dual @ (x − corner 0).
        step_mm: (F,) longest integration step over each triangle (its longest edge, and a
            turn of STEP_TURN_RAD of the surface normal), mm.
        min_edge_mm: shortest edge of the mesh, mm.
        analytic_faces: B-rep faces with an analytic surface; freeform_faces: free-form ones
            on their B-spline; fallback_faces: free-form ones on patches.
    """

    table: np.ndarray
    piece_start: np.ndarray
    piece_of_face: np.ndarray
    face_origin: np.ndarray
    face_dual: np.ndarray
    step_mm: np.ndarray
    min_edge_mm: float
    analytic_faces: int
    fallback_faces: int
    freeform_faces: int = 0

    @property
    def n_pieces(self) -> int:
        return len(self.piece_start) - 1

    def row(self, piece: int) -> np.ndarray:
        """The row of ``piece``."""
        return self.table[self.piece_start[piece]:self.piece_start[piece + 1]]

    def kind(self, piece: int) -> int:
        """The kind of ``piece`` (PLANE, ..., PATCH, BSPLINE)."""
        return int(self.table[self.piece_start[piece]])

    def side(self, piece: int) -> float:
        """+1 where the tape side is the piece's natural normal's, −1 where it is the other."""
        return float(self.table[self.piece_start[piece] + 1])


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def cross(a, b):
    """a × b of two 3-vectors (compiled)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _radial(w, a):
    """The part of w normal to the unit axis a, its length and unit direction (any normal one on the axis)."""
    h = w[0] * a[0] + w[1] * a[1] + w[2] * a[2]
    r = w - h * a
    rho = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if rho > 1e-300:
        return h, rho, r / rho
    e = cross(a, np.array([1.0, 0.0, 0.0]))
    if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] < 1e-6:
        e = cross(a, np.array([0.0, 1.0, 0.0]))
    return h, 0.0, e / math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])


@njit(cache=True)
def _patch_eval(row, u, v):
    """Point, σ_u and σ_v of a patch row at (u, v)."""
    c = row[2:20].reshape(6, 3)
    x = c[0] + c[1] * u + c[2] * v + c[3] * (u * u) + c[4] * (u * v) + c[5] * (v * v)
    su = c[1] + 2.0 * c[3] * u + c[4] * v
    sv = c[2] + c[4] * u + 2.0 * c[5] * v
    return x, su, sv


@njit(cache=True)
def _patch_project(row, x, uv):
    """Parameters (u, v) of the patch point closest to x (Newton from uv; updates uv)."""
    c = row[2:20].reshape(6, 3)
    u, v = uv[0], uv[1]
    if not (np.isfinite(u) and np.isfinite(v)):
        # Start from the linear part: least squares of b u + c v = x − a.
        r = x - c[0]
        g11 = c[1] @ c[1]
        g12 = c[1] @ c[2]
        g22 = c[2] @ c[2]
        det = g11 * g22 - g12 * g12
        u = (g22 * (r @ c[1]) - g12 * (r @ c[2])) / det
        v = (g11 * (r @ c[2]) - g12 * (r @ c[1])) / det
    for _ in range(NEWTON_STEPS):
        p, su, sv = _patch_eval(row, u, v)
        r = p - x
        f1, f2 = r @ su, r @ sv
        h11 = su @ su + 2.0 * (r @ c[3])
        h12 = su @ sv + r @ c[4]
        h22 = sv @ sv + 2.0 * (r @ c[5])
        det = h11 * h22 - h12 * h12
        if det == 0.0:
            break
        du = (h22 * f1 - h12 * f2) / det
        dv = (h11 * f2 - h12 * f1) / det
        u -= du
        v -= dv
        if abs(du) + abs(dv) < 1e-15:
            break
    uv[0], uv[1] = u, v
    return u, v


@njit(cache=True)
def surface_point(row, x, uv):
    """The piece's point q closest to x (mm), its natural unit normal N there and the signed
    distance (x − q)·N (mm).  ``uv`` (2,): a patch's parameters, the start in (NaN: none), the
    result out; unused by the analytic kinds."""
    kind = int(row[0])
    o = row[2:5]
    a = row[5:8]
    if kind == PLANE:
        d = (x - o) @ a
        return x - d * a, a.copy(), d
    if kind == CYLINDER:
        h, rho, e = _radial(x - o, a)
        return o + h * a + row[8] * e, e, rho - row[8]
    if kind == CONE:
        h, rho, e = _radial(x - o, a)
        ca, sa = row[10], row[11]
        n = ca * e - sa * a
        d = rho * ca - h * sa
        return x - d * n, n, d
    if kind == SPHERE:
        w = x - o
        rho = math.sqrt(w @ w)
        n = w / rho
        return o + row[8] * n, n, rho - row[8]
    if kind == TORUS:
        h, ell, e = _radial(x - o, a)
        m = o + row[8] * e
        w = x - m
        dist = math.sqrt(w @ w)
        n = w / dist
        return m + row[9] * n, n, dist - row[9]
    if kind == BSPLINE:
        u, v = bspline_project(row, x, uv)
        dv = bspline_derivatives(row, u, v)
        n = cross(dv[1], dv[2])
        n /= math.sqrt(n @ n)
        return dv[0], n, (x - dv[0]) @ n
    u, v = _patch_project(row, x, uv)
    p, su, sv = _patch_eval(row, u, v)
    n = cross(su, sv)
    n /= math.sqrt(n @ n)
    return p, n, (x - p) @ n


@njit(cache=True)
def normal_curvature(row, q, n, t, uv):
    """Normal curvature κn = II(t, t) (1/mm) about the natural normal n at the piece's point q,
    for the unit tangent t: −t·dN[t] (the x″·n of a curve on the piece through q along t)."""
    kind = int(row[0])
    o = row[2:5]
    a = row[5:8]
    if kind == PLANE:
        return 0.0
    if kind == CYLINDER or kind == CONE:
        h, rho, e = _radial(q - o, a)
        c = t @ cross(a, e)
        return -(row[10] if kind == CONE else 1.0) * c * c / rho
    tt = t @ t - (t @ n) ** 2
    if kind == SPHERE:
        w = q - o
        return -tt / math.sqrt(w @ w)
    if kind == TORUS:
        h, ell, e = _radial(q - o, a)
        c = t @ cross(a, e)
        return -(tt - row[8] * c * c / ell) / row[9]
    if kind == BSPLINE:
        return bspline_normal_curvature(row, n, t, uv[0], uv[1])
    c = row[2:20].reshape(6, 3)
    p, su, sv = _patch_eval(row, uv[0], uv[1])
    g11, g12, g22 = su @ su, su @ sv, sv @ sv
    det = g11 * g22 - g12 * g12
    r1, r2 = t @ su, t @ sv
    du = (g22 * r1 - g12 * r2) / det
    dv = (g11 * r2 - g12 * r1) / det
    return n @ (2.0 * c[3] * du * du + 2.0 * c[4] * du * dv + 2.0 * c[5] * dv * dv)


@njit(cache=True)
def plane_bary(face_origin, face_dual, f, x, out):
    """Barycentric coordinates of x's orthogonal projection onto triangle f's plane (into out)."""
    w = x - face_origin[f]
    u = face_dual[f, 0] @ w
    v = face_dual[f, 1] @ w
    out[0], out[1], out[2] = 1.0 - u - v, u, v


@njit(cache=True)
def footprint_bary(table, piece_start, piece_of_face, face_origin, face_dual, f, x, out):
    """Where x lies over triangle f (into out): its patch parameters over a patch triangle, else
    the barycentric coordinates of its orthogonal projection onto the triangle's plane."""
    c = piece_of_face[f]
    row = table[piece_start[c]:piece_start[c + 1]]
    if int(row[0]) == PATCH:
        uv = np.empty(2)
        plane_bary(face_origin, face_dual, f, x, out)
        uv[0], uv[1] = out[1], out[2]
        u, v = _patch_project(row, x, uv)
        out[0], out[1], out[2] = 1.0 - u - v, u, v
    else:
        plane_bary(face_origin, face_dual, f, x, out)


@njit(cache=True)
def footprint_point(row, q, nf):
    """The piece's point on the line q + λ nf (q a point of a triangle, nf its unit normal):
    Newton on the signed distance, from λ = 0.  Returns (point, natural normal)."""
    lam = 0.0
    uv = np.full(2, np.nan)
    x = q.copy()
    for _ in range(NEWTON_STEPS):
        x = q + lam * nf
        p, n, d = surface_point(row, x, uv)
        slope = n @ nf
        if abs(slope) < 1e-12:
            break
        step = d / slope
        lam -= step
        if abs(step) < 1e-14 * (1.0 + abs(lam)):
            break
    x = q + lam * nf
    p, n, d = surface_point(row, x, uv)
    return p, n


# --------------------------------------------------------------------------- building


def _primitive_row(prim: Primitive) -> np.ndarray:
    row = np.zeros(ROW)
    row[0] = _KIND[prim.kind]
    row[1] = 1.0
    row[2:5] = prim.origin
    axis = np.asarray(prim.axis, dtype=float)
    row[5:8] = axis / np.linalg.norm(axis)
    row[8] = prim.radius
    row[9] = prim.minor_radius if prim.kind == "torus" else prim.semi_angle
    row[10], row[11] = math.cos(prim.semi_angle), math.sin(prim.semi_angle)
    return row


def _surface_key(row: np.ndarray) -> tuple:
    """A key equal for the rows of one oriented surface (same kind, tape side and geometry to
    SAME_SURFACE_MM): B-rep faces cut from one cylinder, plane, ... become one piece."""
    kind, side = int(row[0]), row[1]
    o, a = row[2:5], row[5:8]
    if kind == PLANE:
        n = side * a  # the tape side's normal, and the plane's offset along it
        side, geometry = 1.0, (*n, o @ n)
    elif kind in (CYLINDER, TORUS):
        a = -a if a[np.argmax(np.abs(a))] < 0 else a  # their natural normal ignores the axis's sense
        geometry = (*a, *(o - (o @ a) * a), row[8]) if kind == CYLINDER else (*o, *a, row[8], row[9])
    elif kind == SPHERE:
        geometry = (*o, row[8])
    else:
        geometry = (*o, *a, row[9])
    return (kind, side) + tuple(np.round(np.asarray(geometry) / SAME_SURFACE_MM).astype(np.int64).tolist())


@njit(cache=True)
def _natural_normals(row, points):
    """The piece's natural normal at (the closest point to) each point (n, 3)."""
    out = np.empty_like(points)
    uv = np.full(2, np.nan)
    for k in range(points.shape[0]):
        out[k] = surface_point(row, points[k], uv)[1]
    return out


def _curvature_bound(row: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Largest principal curvature (1/mm) of an analytic piece over each triangle (corners (n, 3, 3))."""
    kind = int(row[0])
    n = len(corners)
    if kind == PLANE:
        return np.zeros(n)
    if kind in (CYLINDER, SPHERE):
        return np.full(n, 1.0 / row[8])
    if kind == TORUS:
        return np.full(n, max(1.0 / row[9], 1.0 / max(abs(row[8] - row[9]), 1e-9 * row[9])))
    w = corners - row[2:5]
    h = w @ row[5:8]
    rho = np.linalg.norm(w - h[..., None] * row[5:8], axis=2).min(axis=1)
    return row[10] / np.maximum(rho, 1e-9)


def _groups(keys: np.ndarray, order: np.ndarray):
    """(unique keys, the indices of each) from ``order``, a stable argsort of ``keys``."""
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.concatenate(([True], sorted_keys[1:] != sorted_keys[:-1])))
    return sorted_keys[starts].tolist(), np.split(order, starts[1:])


def freeform_row(surface: FreeformSurface) -> np.ndarray:
    return bspline_row(BSPLINE, surface.degree_u, surface.degree_v, surface.knots_u, surface.knots_v, surface.poles,
                       surface.weights, surface.period_u, surface.period_v)


def freeform_piece(surface: FreeformSurface, vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray,
                    area: np.ndarray):
    """(row, largest principal curvature at each triangle's corners (1/mm)) of a free-form
    face's B-spline over its triangles (``faces`` (n, 3) into ``vertices``; their unit normals
    and areas), the row's side set by the triangles' vote; None where a corner lies more than
    ON_SURFACE_MM off it: then the surface is not the face's (or its projection did not
    converge) and the face keeps the fallback."""
    row = freeform_row(surface)
    used, corner = np.unique(faces, return_inverse=True)
    corner = corner.reshape(faces.shape)
    points = np.ascontiguousarray(vertices[used])
    n = len(points)
    uv, dist, normal, curv = np.empty((n, 2)), np.empty(n), np.empty((n, 3)), np.empty(n)
    project_points(row, points, uv, dist, normal, curv)
    if not np.all(dist <= ON_SURFACE_MM):
        return None
    # The side: the natural normal's, or the other, as the triangles' normals vote.
    vote = np.einsum("ij,ij->i", normal[corner].sum(axis=1), face_normals) @ area
    row[1] = 1.0 if vote >= 0 else -1.0
    return row, curv[corner].max(axis=1)


def build_design_geometry(mesh: SurfaceMesh) -> DesignGeometry:
    """The pieces of the design surface of ``mesh`` (which must carry its B-rep, ``mesh.brep``)."""
    brep: BrepFaces = mesh.brep
    V, F = mesh.vertices, mesh.faces
    P = V[F]
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    centroid = P.mean(axis=1)
    ids = brep.face_ids
    rows, keys = [], {}
    piece_of_face = np.full(mesh.n_faces, -1, dtype=np.int64)
    curvature = np.zeros(mesh.n_faces)
    analytic = freeform = fallback = 0
    for b, tri in zip(*_groups(ids, np.argsort(ids, kind="stable"))):
        prim = brep.primitives[b]
        if prim is not None:
            analytic += 1
            row = _primitive_row(prim)
            bound = None
        else:
            surface = brep.freeform[b] if b < len(brep.freeform) else None
            built = None if surface is None else freeform_piece(surface, V, F[tri], mesh.face_normals[tri], area[tri])
            if built is None:
                fallback += 1
                continue
            freeform += 1
            row, bound = built
        if bound is None:
            # The piece's side: the natural normal's, or the other, as the triangles' normals vote.
            vote = np.einsum("ij,ij->i", _natural_normals(row, centroid[tri]), mesh.face_normals[tri]) @ area[tri]
            row[1] = 1.0 if vote >= 0 else -1.0
        key = _surface_key(row) if bound is None else (BSPLINE, row.tobytes())
        if key not in keys:
            keys[key] = len(rows)
            rows.append(row)
        piece_of_face[tri] = keys[key]
        curvature[tri] = _curvature_bound(row, P[tri]) if bound is None else bound
    patch = np.flatnonzero(piece_of_face < 0)
    step = np.full(mesh.n_faces, np.inf)
    if len(patch):
        normals = brep.corner_normals[patch].copy()
        # Orient each fallback B-rep face's normals to the tape side, as the pieces are.
        along = np.einsum("ijk,ik->i", normals, mesh.face_normals[patch]) * area[patch]
        for b, tri in zip(*_groups(ids[patch], np.argsort(ids[patch], kind="stable"))):
            if along[tri].sum() < 0:
                normals[tri] *= -1.0
        coef = phong_coefficients(P[patch], normals)
        patch_rows = np.zeros((len(patch), ROW))
        patch_rows[:, 0] = PATCH
        patch_rows[:, 1] = 1.0
        patch_rows[:, 2:20] = coef.reshape(len(patch), 18)
        piece_of_face[patch] = len(rows) + np.arange(len(patch))
        rows.extend(patch_rows)
        step[patch] = face_step_lengths(P[patch], normals)
    with np.errstate(divide="ignore"):
        step = np.minimum(step, np.where(curvature > 0, STEP_TURN_RAD / curvature, np.inf))
    edge = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2)
    step = np.minimum(step, edge.max(axis=1))
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    g11, g12, g22 = (np.einsum("ij,ij->i", a, b) for a, b in ((e1, e1), (e1, e2), (e2, e2)))
    det = g11 * g22 - g12 * g12
    dual = np.stack(((g22[:, None] * e1 - g12[:, None] * e2) / det[:, None],
                     (g11[:, None] * e2 - g12[:, None] * e1) / det[:, None]), axis=1)
    starts = np.concatenate(([0], np.cumsum([len(r) for r in rows], dtype=np.int64))).astype(np.int64)
    table = np.concatenate(rows) if rows else np.zeros(0)
    return DesignGeometry(table=np.ascontiguousarray(table, dtype=float), piece_start=starts,
                          piece_of_face=piece_of_face, face_origin=np.ascontiguousarray(P[:, 0]),
                          face_dual=np.ascontiguousarray(dual), step_mm=step, min_edge_mm=float(edge.min()),
                          analytic_faces=analytic, fallback_faces=fallback, freeform_faces=freeform)


def design_point_normal(geo: DesignGeometry, mesh: SurfaceMesh, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
    """The design surface's point (mm) and unit normal (tape side) over ``face`` at ``bary``: on
    the face's piece, the point whose footprint on the triangle is ``bary`` (module docstring)."""
    b = np.asarray(bary, dtype=float)
    row = geo.row(geo.piece_of_face[face])
    if int(row[0]) == PATCH:
        x, su, sv = _patch_eval(row, float(b[1]), float(b[2]))
        n = np.cross(su, sv)
        return x, n / np.linalg.norm(n)
    q = b @ mesh.vertices[mesh.faces[face]]
    x, n = footprint_point(row, q, mesh.face_normals[face])
    return x, row[1] * n


def nearest_piece(geo: DesignGeometry, mesh: SurfaceMesh, face: int, x: np.ndarray):
    """The piece nearest to x among those over ``face`` and the triangles round its corners
    (analytic and B-spline ones; a patch only over ``face`` itself): (piece, closest point, natural normal,
    signed distance, patch parameters).  Near a B-rep edge the triangle under a point of one
    surface may be the other's; the nearer surface is the point's (ties: ``face``'s piece)."""
    here = int(geo.piece_of_face[face])
    fan = np.unique(np.concatenate([mesh.vertex_faces(v) for v in mesh.faces[face]]))
    best = None
    for c in [here] + [int(c) for c in np.unique(geo.piece_of_face[fan]) if c != here and geo.kind(c) != PATCH]:
        uv = np.full(2, np.nan)
        q, n, d = surface_point(geo.row(c), x, uv)
        if best is None or abs(d) < abs(best[3]) - 1e-9:
            best = (c, q, n, d, uv)
    return best


@njit(cache=True)
def _closest_faces_near(V, F, NB, points, hints, max_faces):
    """The closest triangle to each point by :meth:`SurfaceMesh.closest_point`'s local search from
    its hint (``mesh_sorts.closest_near``), -1 where the search grew beyond ``max_faces`` (the
    caller searches the whole mesh then)."""
    out = np.empty(points.shape[0], dtype=np.int64)
    for k in range(points.shape[0]):
        out[k] = closest_near(V, F, NB, points[k], hints[k], max_faces)[0]
    return out


def design_normals(geo: DesignGeometry, mesh: SurfaceMesh, points: np.ndarray, hint_faces=None) -> np.ndarray:
    """Unit normals (tape side) of the design surface at points (n, 3) on or near it, each on
    the nearest piece round the closest triangle (``hint_faces``: faces near each point)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty((len(points), 3))
    # The closest triangles by the mesh's local search from the hints, all in one compiled call.
    near = np.full(len(points), -1, dtype=np.int64) if hint_faces is None else _closest_faces_near(
        mesh.vertices, mesh.faces, mesh.neighbors, points, np.asarray(hint_faces, dtype=np.int64), 4096)
    for k, x in enumerate(points):
        face = int(near[k]) if near[k] >= 0 else mesh.closest_point(x)[0]
        piece, _, n, _, _ = nearest_piece(geo, mesh, face, x)
        out[k] = geo.side(piece) * n
    return out

"""Unroll a 3D path on the part into its planar tape (paper Remark 3).

Each surface model unrolls by one of the two routes here (:meth:`SurfaceModel.unroll
<tapeplan.geometry.surface.SurfaceModel.unroll>`), the inverse of its mapping:

* ``flat`` (exact on the polyhedron): consecutive samples are joined by the
  straightest geodesic between them (a 2-parameter shooting on the exact tracer),
  and the strip of triangles is developed into the plane; the developed samples are
  the planar path's samples, the inverse of Algorithm 1 (:func:`unroll_points_flat`).
* ``smooth``: Remark 3 on a smooth interpolation, below (:func:`unroll_points`).

Given an arc-length parametrised path π(p) on the surface, its geodesic curvature is

    κg(p) = σ_n(s(p)) · (π′(p) × π″(p))                          (Remark 3)

and the planar tape path follows from eqs. (9)–(11).  The sampled 3D points are
interpolated by a quintic spline (C⁴), whose derivatives give π′ and π″; σ_n is the
normal of the surface model (the Phong patches of :mod:`tapeplan.geometry.smooth_surface`
for the smooth one), so that map → unroll is consistent and the normal components of π″
that come from sampling a polyhedron do not leak into κg.  The planar path is the clothoid
chain through κg sampled every ``spacing`` mm, integrated exactly (:mod:`tapeplan.geometry.planar`).
The cut outline of the unrolled tape is :func:`outline_polygon` (written to DXF / SVG by
:mod:`tapeplan.formats.outline`).
"""

from __future__ import annotations

import numpy as np

from tapeplan.errors import GeometryError, InputError
from tapeplan.geometry.flat import trace_flat
from tapeplan.geometry.mapping import SMOOTH_LIFT_LIMIT_MM, find_start
from tapeplan.geometry.mesh import SurfaceMesh, barycentric
from tapeplan.geometry.planar import (PlanarPath, arc_length_resample, planar_path_from_pieces,
                                      planar_path_from_points)
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import OK, PathEnds, SurfaceStart

#: Default: how far (mm) a path point may lie from the mesh (tessellation, smooth lift: as far
#: as map's smooth model may lift a path, mapping.SMOOTH_LIFT_LIMIT_MM).
DEFAULT_TOLERANCE_MM = 1.0


def path_ends(mesh: SurfaceMesh, cols: dict) -> PathEnds | None:
    """The ends of a path CSV that has map's t, n and kappa_g columns (None without them).

    κg is measured about the CSV's normals n; where those point against this mesh's
    (``--flip-normals``, a mesh with the other winding) its sign turns with them.
    """
    names = ("tx", "ty", "tz", "nx", "ny", "nz", "kappa_g")
    if not all(c in cols for c in names) or len(cols["tx"]) < 2:
        return None
    tangents, kappas = [], []
    for row in (0, -1):
        t = np.array([cols["tx"][row], cols["ty"][row], cols["tz"][row]], dtype=float)
        n = np.array([cols["nx"][row], cols["ny"][row], cols["nz"][row]], dtype=float)
        x = np.array([cols["x"][row], cols["y"][row], cols["z"][row]], dtype=float)
        kappa = float(cols["kappa_g"][row])
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(n)) and np.isfinite(kappa)) or np.linalg.norm(t) < 0.5:
            return None
        face = mesh.closest_point(x)[0]
        tangents.append(t / np.linalg.norm(t))
        kappas.append(kappa if n @ mesh.face_normals[face] >= 0 else -kappa)
    return PathEnds(tuple(tangents), tuple(kappas))


def _off_surface(k: int, x, dist: float, tolerance_mm: float) -> InputError:
    return InputError(f"row {k + 1} ({np.round(x, 3).tolist()} mm) is {dist:.3f} mm off the surface "
                      f"(tolerance {tolerance_mm:g} mm): is this the mesh the path was mapped on?")


def surface_normals(surface: SurfaceModel, points: np.ndarray,
                    tolerance_mm: float = DEFAULT_TOLERANCE_MM) -> np.ndarray:
    """Unit normals σ_n of the surface model at the points.

    The same surface the model's tracer maps on (for the smooth model: its patches), at the
    barycentric coordinates of the closest mesh point, so that map → unroll is consistent.
    """
    mesh = surface.mesh
    out = np.empty_like(points)
    for i, x in enumerate(points):
        face, q, dist = mesh.closest_point(x)
        if dist > tolerance_mm:
            raise _off_surface(i, x, dist, tolerance_mm)
        lifted, out[i] = surface.point_normal(face, np.clip(barycentric(mesh, face, q), 0.0, 1.0))
        lift = float(np.linalg.norm(lifted - q))
        if lift > SMOOTH_LIFT_LIMIT_MM:  # as map refuses it: σ_n there is not the part's normal
            raise GeometryError(f"the {surface.name} surface model lies {lift:.2f} mm off the mesh at row {i + 1} "
                                f"(limit {SMOOTH_LIFT_LIMIT_MM:g} mm: long faces beside a crease, or a mesh too coarse "
                                f"for its curvature); unroll with --surface flat")
    return out


def unroll_points(surface: SurfaceModel, points, spacing: float = 0.5,
                  tolerance_mm: float = DEFAULT_TOLERANCE_MM, ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
    """Planar tape path of a 3D path (points (n, 3), mm, in order along the path) on a surface
    model with normals (Remark 3; ``--surface smooth``).

    ``ends`` clamp the spline's ends: r′ = t and r″ = κg (σ_n × t) + κn σ_n, with the normal
    curvature κn (which no geodesic-curvature change disturbs) from the not-a-knot spline.
    Returns the planar path (starting at the origin heading +x) and a report with
    the 3D length and the largest |κg|.
    """
    pts = np.asarray(points, dtype=float)
    pts = pts[np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9))]
    if len(pts) < 4:
        raise InputError("the path needs at least four distinct points")
    # Every input point must lie on the part (checked here, before any fitting).
    point_normals = surface_normals(surface, pts, tolerance_mm)
    s, t, spline, chord = arc_length_resample(pts, spacing)
    if ends is not None:
        clamp = []
        for tangent, kappa, n, knot in zip(ends.tangents, ends.kappa_g, point_normals[[0, -1]],
                                           (chord[0], chord[-1])):
            tangent = tangent - (tangent @ n) * n
            tangent /= np.linalg.norm(tangent)
            kappa_n = float(spline.derivative(2)(knot) @ n)
            clamp.append((tangent, kappa * np.cross(n, tangent) + kappa_n * n))
        s, t, spline, _ = arc_length_resample(pts, spacing, clamp)
    total = float(s[-1])
    d1, d2 = spline.derivative(1), spline.derivative(2)
    r1, r2 = d1(t), d2(t)
    normals = surface_normals(surface, spline(t), np.inf)  # along the spline
    kappa_g = np.einsum("ij,ij->i", normals, np.cross(r1, r2)) / np.linalg.norm(r1, axis=1) ** 3
    path = planar_path_from_pieces(np.diff(s), kappa_g[:-1], kappa_g[1:])
    return path, {"length_mm": total, "max_abs_kappa_g": float(np.max(np.abs(kappa_g))),
                  "input_points": int(len(pts))}


def _rotate_into_plane(v, n_from, n_to):
    """Rotate ``v`` by the smallest rotation taking n_from to n_to (unfolds about a shared edge)."""
    axis = np.cross(n_from, n_to)
    s, c = np.linalg.norm(axis), float(n_from @ n_to)
    if s < 1e-15:
        return v
    k = axis / s
    return v * c + np.cross(k, v) * s + k * (k @ v) * (1 - c)


def _turn(a, b, n) -> float:
    """Signed angle (rad) from a to b about n (both in the plane normal to n)."""
    return float(np.arctan2(np.cross(a, b) @ n, a @ b))


def develop_points(mesh: SurfaceMesh, points, tolerance_mm: float = DEFAULT_TOLERANCE_MM,
                   max_iter: int = 20, end_tangents=None) -> tuple[np.ndarray, dict]:
    """Develop a path given by samples on the polyhedron into the plane (mm).

    Each pair of consecutive samples is joined by the straightest geodesic that hits
    the next sample (Newton on start angle and length: the end point moves by
    dℓ·t + ℓ·dψ·(n × t)); the turn between consecutive geodesics at a sample is
    measured in the sample's face.  Returns (n, 2) developed samples, the first at
    the origin with the first chord along +x, and a report.  With ``end_tangents`` (the
    path's unit tangents at the first and last sample, 3D) the report also gives their
    developed headings (rad): ``start_heading_rad`` and ``end_heading_rad``.
    """
    pts = np.asarray(points, dtype=float)
    chords, d_out, t_in, n_out, n_in = [], [], [], [], []
    worst = 0.0
    for k, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        try:
            start = find_start(mesh, a, b - a, tolerance_mm, where="path")
        except InputError:
            dist = mesh.closest_point(a)[2]
            if dist > tolerance_mm:
                raise _off_surface(k, a, dist, tolerance_mm) from None
            raise
        direction, length = start.direction, float(np.linalg.norm(b - a))
        n0 = mesh.face_normals[start.face]
        for _ in range(max_iter):
            res = trace_flat(mesh, planar_path_from_pieces([length], [0.0], [0.0]),
                             SurfaceStart(start.face, start.point, direction), np.array([length]))
            if res.status != OK:
                raise InputError(f"the path leaves the surface between samples near {np.round(a, 3).tolist()} mm")
            e, t, n = res.points[-1], res.tangents[-1], res.normals[-1]
            r = b - e
            r -= (r @ n) * n
            if np.linalg.norm(r) < 1e-11:
                break
            dpsi = (r @ np.cross(n, t)) / length
            length += r @ t
            direction = direction * np.cos(dpsi) + np.cross(n0, direction) * np.sin(dpsi)
        worst = max(worst, float(np.linalg.norm(r)))
        chords.append(length)
        d_out.append(direction)
        n_out.append(n0)
        t_in.append(t)
        n_in.append(n)
    heading = [0.0]
    for k in range(1, len(chords)):
        incoming = _rotate_into_plane(t_in[k - 1], n_in[k - 1], n_out[k])
        heading.append(heading[-1] + _turn(incoming, d_out[k], n_out[k]))
    heading = np.array(heading)
    steps = np.column_stack((np.cos(heading), np.sin(heading))) * np.array(chords)[:, None]
    developed = np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0)))
    report = {"max_shooting_residual_mm": worst}
    if end_tangents is not None:
        # The first geodesic develops along +x; the last arrives at heading[-1].
        first, last = (np.asarray(t, dtype=float) for t in end_tangents)
        report["start_heading_rad"] = _turn(d_out[0], first - (first @ n_out[0]) * n_out[0], n_out[0])
        report["end_heading_rad"] = float(heading[-1]) + _turn(t_in[-1], last - (last @ n_in[-1]) * n_in[-1],
                                                               n_in[-1])
    return developed, report


def unroll_points_flat(mesh: SurfaceMesh, points, tolerance_mm: float = DEFAULT_TOLERANCE_MM,
                       ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
    """Planar tape path of samples on the polyhedron, by development (``--surface flat``).

    ``ends`` (the path's tangents and geodesic curvatures at its first and last sample, as
    ``map`` writes them) clamp the fit there; see :func:`tapeplan.geometry.planar.arc_length_resample`.
    """
    pts = np.asarray(points, dtype=float)
    keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9))
    pts = pts[keep]
    if len(pts) < 2:
        raise InputError("the path needs at least two distinct points")
    developed, report = develop_points(mesh, pts, tolerance_mm,
                                       end_tangents=None if ends is None else ends.tangents)
    fit_ends = None
    if ends is not None:
        fit_ends = ((report["start_heading_rad"], ends.kappa_g[0]), (report["end_heading_rad"], ends.kappa_g[1]))
    path, fit = planar_path_from_points(developed, ends=fit_ends)
    return path, {**report, **fit, "length_mm": path.total_length, "input_points": int(len(pts)),
                  "max_abs_kappa_g": float(np.max(np.abs(np.concatenate((path.k0, path.k1)))))}


def outline_polygon(path: PlanarPath, width_mm: float, spacing: float = 1.0) -> np.ndarray:
    """Closed cut outline (m, 2) of a tape of width ``width_mm`` centred on the planar path."""
    L = path.total_length
    p = np.linspace(0.0, L, max(2, int(np.ceil(L / spacing)) + 1))
    xy = path.position(p)
    th = path.heading(p)
    nrm = np.column_stack((-np.sin(th), np.cos(th)))
    left = xy + 0.5 * width_mm * nrm
    right = xy - 0.5 * width_mm * nrm
    return np.vstack((right, left[::-1]))

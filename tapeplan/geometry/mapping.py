"""Map a tape onto a part: the start on the surface, the trace, the sampled path.

This module is the ``map`` stage: planar path + SurfaceModel → MappedPath.  The trace
itself is the surface model's (:mod:`tapeplan.geometry.surface_models`): exact on the
polyhedron (``flat``, :func:`tapeplan.geometry.flat.trace_flat`) or on a smooth surface
fitted to the mesh (``smooth``, :func:`tapeplan.geometry.smooth_trace.trace_smooth`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tapeplan.errors import GeometryError, InputError
from tapeplan.geometry.creases import CreaseRule, crease_message, first_crease
from tapeplan.geometry.mesh import SurfaceMesh, barycentric
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import (BOUNDARY, ITERATION_CAP, NON_MANIFOLD, OK, ON_EDGE_BARY, SurfaceStart,
                                           TraceResult)
#: The start direction must lean at least this much (sine of the angle) into the tangent plane.
MIN_TANGENTIAL = 0.01
#: Fewest samples of a mapped path: the controller path interpolates them with a quintic
#: spline, which needs at least 6.
MIN_SAMPLES = 6
#: How far (mm) the smooth model may lift the path off the mesh's triangles.  A well tessellated
#: part is lifted by its chordal sag (≤ 0.03 mm on every bundled example).  Normals averaged
#: across a crease over long faces lifted a CAD cylinder's rim-to-rim triangles by 13 mm, a
#: surface the part does not have; the model now keeps creases sharp and every patch within
#: smooth_surface.FEATURE_LIFT_MM of its triangle, so this is a safety net.  1 mm is the mounting
#: error the impedance controller absorbs (simulate: ±1 mm passes); unroll's default tolerance, too.
SMOOTH_LIFT_LIMIT_MM = 1.0


@dataclass(frozen=True)
class MappedPath:
    """A tape's application path mapped onto the surface, sampled every ``step_mm``.

    Per sample (shape (n,) or (n, 3)): p (mm), points (mm), normals, tangents (unit),
    faces, kappa_g (1/mm, eq. (8)), lateral π_l and geodesic π_g (mm, eqs. (10)–(11));
    surface: the surface model the path was mapped on (path.json records its name);
    max_surface_lift_mm: how far the surface model lifts the samples off the triangles.
    """

    surface: SurfaceModel
    step_mm: float
    length_mm: float
    p: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    tangents: np.ndarray
    faces: np.ndarray
    kappa_g: np.ndarray
    lateral: np.ndarray
    geodesic: np.ndarray
    start: SurfaceStart
    trace: TraceResult
    max_surface_lift_mm: float


def sample_positions(length_mm: float, step_mm: float) -> np.ndarray:
    """Arc lengths 0, step, 2·step, … and the exact end (mm).

    A sample within 1e-6 mm of the end becomes the end: two rows a hair apart (a fitted length
    of 100.0000001 mm) would only give a reader a zero-length interval.
    """
    n = int(math.floor(length_mm / step_mm + 1e-9))
    p = np.arange(n + 1) * step_mm
    if length_mm - p[-1] > max(1e-6, 1e-9 * length_mm):
        p = np.append(p, length_mm)
    else:
        p[-1] = length_mm
    return p


def _direction_angle_in_corner(mesh: SurfaceMesh, face: int, v: int, direction) -> float:
    """How far (rad) the direction, projected on the face, lies outside the corner at v."""
    n = mesh.face_normals[face]
    d = direction - (direction @ n) * n
    iv = int(np.flatnonzero(mesh.faces[face] == v)[0])
    P = mesh.vertices[mesh.faces[face]]
    a = P[(iv + 1) % 3] - P[iv]
    ang = lambda u: math.atan2(np.cross(a, u) @ n, a @ u) % (2 * math.pi)
    alpha = ang(d)
    corner = mesh.corner_angles[face, iv]
    if alpha <= corner:
        return 0.0
    return min(alpha - corner, 2 * math.pi - alpha)


def find_start(mesh: SurfaceMesh, point, direction, tolerance_mm: float, where: str = "placement",
               hint_face: int | None = None, closest: tuple[int, np.ndarray, float] | None = None) -> SurfaceStart:
    """The surface start closest to ``point`` and the face the start direction points into.

    ``closest``: ``mesh.closest_point(point, hint_face)`` when the caller has it already (the
    two tape edges start from the same centre point).  Raises InputError when the point is
    farther than ``tolerance_mm`` from the surface (a wrong placement, most often m for mm:
    the input is wrong, not the geometry) or when the direction is normal to the surface there.
    """
    point = np.asarray(point, dtype=float)
    face, q, dist = mesh.closest_point(point, hint_face) if closest is None else closest
    if dist > tolerance_mm:
        raise InputError(f"{where}.start is {dist:.3f} mm from the surface (tolerance "
                         f"{tolerance_mm:g} mm); is it in the mesh's units and frame?")
    direction = np.asarray(direction, dtype=float)
    bary = barycentric(mesh, face, q)
    on = "face"
    candidates = [face]
    if np.max(bary) > 1.0 - ON_EDGE_BARY:  # on a vertex: the fan face containing the direction
        v = int(mesh.faces[face][int(np.argmax(bary))])
        q = mesh.vertices[v].copy()
        on = "vertex"
        fan = mesh.vertex_faces(v)
        miss = [(_direction_angle_in_corner(mesh, int(g), v, direction), int(g)) for g in fan]
        candidates = [min(miss)[1]]
    elif np.min(bary) < ON_EDGE_BARY:  # on an edge: the side the direction points into
        on = "edge"
        k = int(np.argmin(bary))
        e = (k + 1) % 3  # edge opposite vertex k
        g = int(mesh.neighbors[face, e])
        if g >= 0:
            P = mesh.vertices[mesh.faces[face]]
            inward = P[k] - P[e] - ((P[k] - P[e]) @ (P[(e + 1) % 3] - P[e])) / np.sum(
                (P[(e + 1) % 3] - P[e]) ** 2) * (P[(e + 1) % 3] - P[e])
            if direction @ inward < 0:
                candidates = [g]
    f0 = candidates[0]
    # The direction must have a clear tangential part w.r.t. the smooth normal there.
    smooth_n = np.clip(barycentric(mesh, f0, q), 0, 1) @ mesh.vertex_normals[mesh.faces[f0]]
    smooth_n /= np.linalg.norm(smooth_n)
    unit = direction / np.linalg.norm(direction)
    if np.linalg.norm(unit - (unit @ smooth_n) * smooth_n) < MIN_TANGENTIAL:
        raise InputError(f"{where}.direction is (almost) normal to the surface at the start")
    n = mesh.face_normals[f0]
    t = direction - (direction @ n) * n
    return SurfaceStart(face=f0, point=q, direction=t / np.linalg.norm(t), distance_mm=dist, on=on,
                        requested_direction=unit, requested_point=point)


def map_path(surface: SurfaceModel, path: PlanarPath, start: SurfaceStart, step_mm: float = 4.0,
             crease: CreaseRule | None = None) -> MappedPath:
    """Map a planar path onto the surface model and sample it every ``step_mm`` (Algorithm 1).

    A path shorter than (MIN_SAMPLES − 1) steps is sampled every (MIN_SAMPLES − 1)th of
    its length instead (``MappedPath.step_mm`` says which).  Raises GeometryError when
    the path crosses a crease beyond ``crease`` (:mod:`tapeplan.geometry.creases`; not
    checked when None), leaves the surface (boundary, non-manifold edge), the trace does
    not finish, or the smooth model lifts it more than SMOOTH_LIFT_LIMIT_MM off the mesh
    (a crease is named when it lies at or before where the others stop).
    """
    if not step_mm > 0:
        raise InputError(f"--step must be positive (got {step_mm})")
    L = path.total_length
    # With fewer samples the controller path's quintic spline cannot be built: every tape
    # shorter than 5 steps (20 mm at the default --step 4) ended in exit 1, "internal error
    # (ValueError: The number of derivatives at boundaries does not match ...)".
    step_mm = min(float(step_mm), L / (MIN_SAMPLES - 1))
    p = sample_positions(L, step_mm)
    result = surface.trace(path, start, p)
    found = first_crease(result, crease) if crease is not None else None
    # The trace's own stop (boundary, cap) and then the lift, as before; a crease at or before
    # the p of either is reported instead: past it the path is not applied whatever the surface does.
    other = None
    if result.status != OK:
        why = {BOUNDARY: "reaches a mesh boundary (hole or open edge)",
               NON_MANIFOLD: "reaches a non-manifold edge",
               ITERATION_CAP: "did not finish within the iteration cap"}[result.status]
        other = GeometryError(f"the path {why} at p = {result.end_p:.3f} mm of {L:.3f} mm", p=result.end_p)
    lift = surface.lift(result.points, result.faces)
    if other is None and lift.size and lift.max() > SMOOTH_LIFT_LIMIT_MM:
        k = int(np.argmax(lift > SMOOTH_LIFT_LIMIT_MM))  # where it starts
        other = GeometryError(f"the smooth surface model lies up to {lift.max():.2f} mm off the mesh, beyond "
                              f"{SMOOTH_LIFT_LIMIT_MM:g} mm from p = {result.p[k]:.3f} mm on (long faces beside a "
                              f"crease, or a mesh too coarse for its curvature); map with --surface flat or a finer "
                              f"mesh", p=float(result.p[k]))
    if found is not None and (other is None or found.p_mm <= other.p):
        raise GeometryError(crease_message(found, crease, L), p=found.p_mm)
    if other is not None:
        raise other
    return MappedPath(surface=surface, step_mm=float(step_mm), length_mm=L, p=result.p,
                      points=result.points, normals=result.normals, tangents=result.tangents,
                      faces=result.faces, kappa_g=path.curvature(result.p),
                      lateral=path.lateral(result.p), geodesic=path.geodesic(result.p),
                      start=start, trace=result, max_surface_lift_mm=float(lift.max()) if lift.size else 0.0)

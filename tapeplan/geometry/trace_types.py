"""Values that flow between the start-point search, the tracers, unrolling and the writers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Trace status values.
OK = "ok"
BOUNDARY = "boundary"          # the path reached a mesh boundary (hole, open edge)
NON_MANIFOLD = "non_manifold"  # the path reached an edge shared by more than two faces
ITERATION_CAP = "iteration_cap"

#: A start within this barycentric margin of an edge or vertex counts as on it (the start search,
#: :func:`tapeplan.geometry.mapping.find_start`, and the smooth tracer's lift of the start).
ON_EDGE_BARY = 1e-9


@dataclass(frozen=True)
class TraceTolerances:
    """The tolerances and limits of one tracer (flat, smooth or design).

    The three tracers locate the same events (the path leaving a triangle or a surface piece,
    reaching a vertex) but measure "outside" in different coordinates, so ``outside`` and
    ``vertex`` are in the tracer's own measure, ``unit``: "mm" for the flat tracer (the
    distance to an edge in the unfolded tape plane), "barycentric" for the smooth and the design
    tracer (a triangle's barycentric coordinate: of the patch parameter, of the footprint).

    Attributes:
        unit: "mm" or "barycentric", the measure of ``outside`` and ``vertex``.
        outside: the path has left a triangle only beyond this (noise on a path running exactly
            along an edge must not make it leave).
        vertex: an exit this close to a corner is a vertex transition (flat: distance, mm;
            smooth: the corner's barycentric coordinate above 1 − vertex); 0: no vertex rule.
        root_mm: tolerance of every event root (exit, crossing, B-rep edge), arc length, mm.
        cap_per_edge, cap_base: the default cap on transitions, ``cap_per_edge`` per edge length
            of path plus ``cap_base`` (:meth:`transition_cap`).
    """

    unit: str
    outside: float
    vertex: float
    root_mm: float = 1e-13
    cap_per_edge: int = 20
    cap_base: int = 1000

    def transition_cap(self, path_length_mm: float, edge_mm: float) -> int:
        """Generous default cap on transitions: cap_per_edge per ``edge_mm`` of path, plus cap_base."""
        return int(self.cap_per_edge * path_length_mm / max(edge_mm, 1e-9)) + self.cap_base


#: The flat tracer (:mod:`tapeplan.geometry.flat`): exit distances are closed forms in the unfolded
#: plane, whose triangle coordinates carry the rounding of every unfolding along the path (one
#: rotation per face crossed), so an edge counts as crossed only 1e-9 mm beyond it.  Its cap counts per *mean* edge (a
#: transition costs well under a microsecond, so the cap only stops a spin).
FLAT_TOLERANCES = TraceTolerances(unit="mm", outside=1e-9, vertex=1e-7, cap_per_edge=100, cap_base=10_000)
#: The smooth tracer (:mod:`tapeplan.geometry.smooth_trace`): the patch parameters are the
#: integrated state itself, accurate to the root tolerance, so 1e-12 (≈ 1e-12 × edge, mm) suffices.
#: Its cap counts per *shortest* edge.
SMOOTH_TOLERANCES = TraceTolerances(unit="barycentric", outside=1e-12, vertex=1e-9)
#: The design tracer (:mod:`tapeplan.geometry.design_trace`): the footprint is the point on the exact
#: surface carried onto a triangle, after each step's projection back onto the surface (a drift of
#: ~1e-12 mm); 1e-10 keeps a margin of 100 over it.  It has no vertex rule (the B-rep decides the
#: crossing, not the mesh's corners).  Its cap counts per *shortest* edge.
DESIGN_TOLERANCES = TraceTolerances(unit="barycentric", outside=1e-10, vertex=0.0)


@dataclass(frozen=True)
class SurfaceStart:
    """Start of a mapped path on the mesh.

    Attributes:
        face: face index that contains ``point`` and into which ``direction`` points.
        point: (3,) start point on the surface, mm.
        direction: (3,) unit start tangent t0 in the plane of ``face``.
        distance_mm: distance from the requested start to ``point``.
        on: "face", "edge" or "vertex" (where on the triangle the start lies).
        requested_direction: (3,) unit direction as the user gave it, before projection;
            a smooth surface model projects it onto its own tangent plane (projecting
            the face-plane direction again would add an error of the order of the
            squared angle between the planes).
        requested_point: (3,) the point as the user (or a tape edge's centre point) gave it,
            before it was put on the mesh; the design surface model starts there, on its exact
            surface, not at the mesh point up to the tessellation's sag away.
    """

    face: int
    point: np.ndarray
    direction: np.ndarray
    distance_mm: float = 0.0
    on: str = "face"
    requested_direction: np.ndarray | None = None
    requested_point: np.ndarray | None = None


@dataclass(frozen=True)
class TraceResult:
    """A planar path mapped onto a surface model (Algorithm 1).

    Samples (one row each, p ascending, p[-1] = end_p):
        p: (n,) arc length, mm.
        points: (n, 3) position on the surface model, mm.
        tangents: (n, 3) unit path tangent π′(p).
        normals: (n, 3) unit surface normal σ_n at the point.
        faces: (n,) face index containing the point.
    Nodes (the polyline through every edge and vertex crossing, for diagnostics):
        node_p: (m,) arc length, mm; node_points: (m, 3), mm.
        node_normals: (m, 2, 3) unit surface normal just before and just after each node
            (the two differ by the turn of the surface across the edge or vertex; the
            crease check, :mod:`tapeplan.geometry.creases`, sums these turns).
    Other:
        faces_crossed: number of triangle transitions.
        vertex_hits: transitions through a vertex.
        status: one of OK, BOUNDARY, NON_MANIFOLD, ITERATION_CAP.
        end_p: arc length where the trace stopped (the path length when OK), mm.
    """

    p: np.ndarray
    points: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    node_p: np.ndarray
    node_points: np.ndarray
    faces_crossed: int
    vertex_hits: int
    status: str
    end_p: float
    node_normals: np.ndarray | None = None


@dataclass(frozen=True)
class PathEnds:
    """What a path file says of its two ends: unit tangents (3D) and geodesic curvatures
    (1/mm, positive turning left about the mesh's outward normal), first sample then last."""

    tangents: tuple[np.ndarray, np.ndarray]
    kappa_g: tuple[float, float]

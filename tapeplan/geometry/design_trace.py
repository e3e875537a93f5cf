"""The design surface model's tracer: Algorithm 1 on a STEP part's exact B-rep surfaces.

The mapped path π(p) carries the planar path's geodesic curvature κg(p) (eq. (12)); with the
normal curvature κn = II(π′, π′) of the surface (eq. (13)) that is eq. (14) written in space,

.. math::

    \\pi'' = \\kappa_g(p)\\, \\sigma_n \\times \\pi' + \\kappa_n(\\pi')\\, \\sigma_n ,

an ODE in y = (π, π′) ∈ R⁶ whose solutions stay on the surface.  On each piece of the design
surface (:mod:`tapeplan.geometry.design_surface`: an analytic B-rep surface, a free-form
face's B-spline, or the Phong patch of the fallback) σ_n and κn are exact, so the ODE is integrated with the
8th-order Dormand–Prince formula at fixed steps that turn the tangent or the surface normal
by at most STEP_TURN_RAD, never cross a path breakpoint (κg may jump there) and land on every
sample; after each step the point is put back on the piece by its closest point and the
tangent into the tangent plane (the drift is the step's truncation error, ~1e-12 mm).

The mesh says where the pieces end.  After each step the tracer walks the mesh from the last
triangle to the one under the point (its *footprint*, :func:`footprint_bary`); when that
triangle belongs to another piece, the crossing of the mesh edge is found by root-finding
over the step, and, between two exact pieces, the exact B-rep edge near it: where the
path on the first surface meets the second (a crease: the signed distance to it changes
sign) or touches it (a tangent edge, a fillet: the second surface's normal turns
perpendicular to the path); the same between analytic and B-spline pieces.  There the path moves on to the next piece, its tangent turned
with the surface normal about the edge (Algorithm 1, line 10); the normals before and after
are a node of the trace, so that the crease rule (:mod:`tapeplan.geometry.creases`) sees a
real crease's dihedral and no jump at a tangent edge.  Near the edge the footprint may lie a
sliver across, over the old piece's triangles, and a path may run along the edge: so after a
crossing those round the crossed mesh edge are passable, no switch back, until the footprint is
over the new piece's own.  A mesh boundary or non-manifold edge stops the trace where the
footprint reaches it.  Nodes are the start, the end of every
integration step, every change of piece and the end.

The steps that stay on a piece run in one compiled kernel (:func:`_advance`), which returns for
a due sample, an event (the footprint leaving the piece's triangles) or a cap; the events are
handled here.  The tape's edges, one short trace per row and side, are all taken by that same
kernel in one compiled call (:func:`trace_design_ends`), the traces that meet an event by
:func:`trace_design`.

Units: mm, rad, 1/mm.  The tape lies on the side the face normals point to; κg > 0 turns
left seen from there.
"""

from __future__ import annotations

import functools
import math

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - same results, pure Python speed
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda fn: fn)

from tapeplan.geometry.design_surface import (PATCH, DesignGeometry, cross, footprint_bary, nearest_piece,
                                              normal_curvature, surface_point)
from tapeplan.geometry.mesh import NON_MANIFOLD as MESH_NON_MANIFOLD, SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.smooth_surface import STEP_TURN_RAD
from tapeplan.geometry.smooth_trace import transfer_tangent
from tapeplan.geometry.trace_recorder import TraceRecorder
from tapeplan.geometry.trace_types import (BOUNDARY, DESIGN_TOLERANCES, ITERATION_CAP, NON_MANIFOLD, OK, SurfaceStart,
                                           TraceResult)

# The kernels read the tolerances (trace_types.DESIGN_TOLERANCES) as compile-time constants.
#: A footprint is over a triangle while no barycentric coordinate is below −EPS_OUTSIDE.
EPS_OUTSIDE = DESIGN_TOLERANCES.outside
#: Triangles the footprint walk visits at most from one step's start to its end.
MAX_HOPS = 256
#: Root finding: arc-length tolerance (mm).
ROOT_TOL_MM = DESIGN_TOLERANCES.root_mm
#: Two pieces that meet at a tangent edge may miss each other by this much (CAD tolerances):
#: the path moves on where the second surface's normal turns perpendicular to it, if the
#: surfaces are this close there (mm).
TANGENT_GAP_MM = 1e-3
#: Pieces closer than this (mm) over a whole window are the same surface.
SAME_SURFACE_MM = 1e-9
#: Shortest step the pass cap allows for (mm): a cone's apex asks for ever shorter ones.
MIN_STEP_MM = 1e-4

# Walk results and event functions.
_DONE, _LEAVE, _SWITCH = 0, 1, 2
_EV_BARY, _EV_GAP, _EV_TOUCH = 0, 1, 2


@functools.cache
def _tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 12 stages of Dormand–Prince 8(5,3) as scipy's DOP853 carries them: (A, B, C)."""
    from scipy.integrate import DOP853

    n = DOP853.n_stages
    return (np.ascontiguousarray(DOP853.A[:n, :n], dtype=np.float64), np.ascontiguousarray(DOP853.B, dtype=np.float64),
            np.ascontiguousarray(DOP853.C[:n], dtype=np.float64))


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def _rhs(row, y, kappa, uv, out):
    """y′ for y = (π, π′): (π′, κg σ_n × π′ + κn σ_n) on the piece, at the closest point to π."""
    x, t = y[:3], y[3:]
    q, n, _ = surface_point(row, x, uv)
    kn = normal_curvature(row, q, n, t, uv)
    turn = cross(n, t) * (kappa * row[1])  # σ_n of the tape side is row[1] · n
    out[:3] = t
    out[3:] = turn + kn * n


@njit(cache=True)
def _project_state(row, y, uv):
    """Put the point on the piece (closest point) and the tangent into its tangent plane, unit."""
    q, n, _ = surface_point(row, y[:3], uv)
    y[:3] = q
    t = y[3:] - (y[3:] @ n) * n
    y[3:] = t / math.sqrt(t @ t)


@njit(cache=True)
def _rk_step(row, y, p, h, k0, kc, pk, A, B, C, K, out, uv):
    """One Runge–Kutta step of length h (mm, either sign) from y at arc length p, projected back
    onto the piece; κg(p) = k0 + kc (p − pk)."""
    ns = B.shape[0]
    ys = np.empty(6)
    for i in range(ns):
        ys[:] = y
        for j in range(i):
            a = A[i, j] * h
            if a != 0.0:
                ys += a * K[j]
        _rhs(row, ys, k0 + kc * (p + C[i] * h - pk), uv, K[i])
    out[:] = y
    for i in range(ns):
        out += (h * B[i]) * K[i]
    _project_state(row, out, uv)


@njit(cache=True)
def _walk(f, x, piece, passable, neighbors, table, piece_start, piece_of_face, face_origin, face_dual):
    """Walk the mesh from triangle f to the one whose footprint holds x.

    Moves across the edge of the most negative barycentric coordinate.  Returns (code, under,
    own, exit_face, exit_index, across, hops): _DONE with the triangle under x (or, where x lies
    in the gap over a convex edge or vertex, the nearest one visited); _LEAVE where the walk
    would cross a boundary or non-manifold edge (across < 0), _SWITCH where it would enter a
    triangle of a piece other than ``piece`` (piece < 0: never) that is not one of
    ``passable``: exit_face and its barycentric index exit_index say which edge.  ``own``: the
    last triangle of ``piece`` visited (-1: none).
    """
    b = np.empty(3)
    cur, prev = f, -1
    best, best_val = f, -np.inf
    own = f if piece_of_face[f] == piece else -1
    hops = 0
    for _ in range(MAX_HOPS):
        footprint_bary(table, piece_start, piece_of_face, face_origin, face_dual, cur, x, b)
        i = int(np.argmin(b))
        if b[i] > best_val:
            best, best_val = cur, b[i]
        if b[i] >= -EPS_OUTSIDE:
            return _DONE, cur, own, -1, -1, -1, hops
        g = neighbors[cur, (i + 1) % 3]
        if g < 0:
            return _LEAVE, cur, own, cur, i, g, hops
        pg = piece_of_face[g]
        if piece >= 0 and pg != piece:
            known = False
            for h in passable:
                if h == g:
                    known = True
                    break
            if not known:
                return _SWITCH, cur, own, cur, i, g, hops
        if g == prev:  # back over the edge just crossed: x is in the gap between the two
            return _DONE, best, own, -1, -1, -1, hops
        prev, cur = cur, g
        hops += 1
        if pg == piece:
            own = cur
    return _DONE, best, own, -1, -1, -1, hops


@njit(cache=True)
def _event_value(code, row, y, p, s, k0, kc, pk, A, B, C, K, tmp, uv, table, piece_start, piece_of_face,
                 face_origin, face_dual, face, index, other):
    """At the state s mm on from y along the piece ``row``: the barycentric coordinate ``index``
    of its footprint over ``face`` (_EV_BARY), its signed distance to piece ``other``
    (_EV_GAP) or the cosine between its tangent and that piece's normal (_EV_TOUCH)."""
    if s != 0.0:
        _rk_step(row, y, p, s, k0, kc, pk, A, B, C, K, tmp, uv)
    else:
        tmp[:] = y
    x = tmp[:3]
    if code == _EV_BARY:
        b = np.empty(3)
        footprint_bary(table, piece_start, piece_of_face, face_origin, face_dual, face, x, b)
        return b[index]
    uv2 = np.full(2, np.nan)
    q, n, d = surface_point(table[piece_start[other]:piece_start[other + 1]], x, uv2)
    if code == _EV_GAP:
        return d
    return n @ tmp[3:]


@njit(cache=True)
def _event_root(code, lo, f_lo, hi, f_hi, row, y, p, k0, kc, pk, A, B, C, K, tmp, uv, table, piece_start,
                piece_of_face, face_origin, face_dual, face, index, other):
    """The root in [lo, hi] (f_lo, f_hi of opposite signs) of an event value (Illinois method)."""
    side = 0
    s = lo
    for _ in range(200):
        s = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (min(lo, hi) < s < max(lo, hi)):
            s = 0.5 * (lo + hi)
        f = _event_value(code, row, y, p, s, k0, kc, pk, A, B, C, K, tmp, uv, table, piece_start, piece_of_face,
                         face_origin, face_dual, face, index, other)
        if f == 0.0:
            return s
        if (f > 0.0) == (f_hi > 0.0):
            hi, f_hi = s, f
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo = s, f
            if side == 1:
                f_hi *= 0.5
            side = 1
        if abs(hi - lo) <= ROOT_TOL_MM:
            break
    return s


# Why _advance returned (its first value).
_ADV_END, _ADV_STEPPED, _ADV_EVENT, _ADV_PASSES, _ADV_NODES = 0, 1, 2, 3, 4


@njit(cache=True)
def _piece_at(p_start, p):
    """Index of the path piece holding arc length p (PlanarPath.piece_index, clipped)."""
    j = -1
    for i in range(p_start.shape[0]):
        if p_start[i] <= p:
            j = i
    return min(max(j, 0), p_start.shape[0] - 1)


@njit(cache=True)
def _advance(row, piece, y, p, L, face, passable, uv, p_start, k0s, k1s, slopes, p_end_piece, next_p, step_mm,
             transitions, max_transitions, passes, max_passes, A, B, C, K, neighbors, table, piece_start,
             piece_of_face, face_origin, face_dual, node_p, node_x, node_n, y1):
    """The integration passes of :func:`trace_design` that stay on ``piece``: step by step from y
    (at p, over ``face``; updated in place) while the footprint stays over the piece's triangles
    (or ``passable`` ones), each step's end a node (into node_p, node_x, node_n).

    Returns (why, p, face, passable_cleared, transitions, passes, nodes, h, code, under, own,
    exit_face, exit_index, across): why _ADV_END at p ≥ L, _ADV_PASSES when ``max_passes`` are
    used, _ADV_NODES when the node buffer is full, _ADV_STEPPED after a step that reached
    ``next_p`` (a sample is due) or used more than ``max_transitions``, _ADV_EVENT when the step
    of length h (its end state in y1, y unchanged) leaves the piece's triangles: the walk's result
    (code, ...) says where.  One pass is one step, as in the tracer's loop."""
    n_pass = passable.shape[0]
    cleared = False
    nodes = 0
    out = np.empty(6)
    while True:
        if passes >= max_passes:
            return _ADV_PASSES, p, face, cleared, transitions, passes, nodes, 0.0, -1, -1, -1, -1, -1, -1
        passes += 1
        if p >= L:
            return _ADV_END, p, face, cleared, transitions, passes, nodes, 0.0, -1, -1, -1, -1, -1, -1
        j = _piece_at(p_start, p)
        kappa_max = max(abs(k0s[j]), abs(k1s[j]))
        h_max = max(step_mm[face], MIN_STEP_MM)
        if kappa_max > 0.0:
            h_max = min(h_max, STEP_TURN_RAD / kappa_max)
        target = min(p_end_piece[j], p + h_max, next_p)
        if target <= p:  # p sits on the piece's end: the next piece
            target = min(p + h_max, L)
        h = target - p
        _rk_step(row, y, p, h, k0s[j], slopes[j], p_start[j], A, B, C, K, out, uv)
        y1[:] = out
        code, under, own, exit_face, exit_index, across, hops = _walk(
            face, y1[:3], piece, passable[:n_pass], neighbors, table, piece_start, piece_of_face, face_origin,
            face_dual)
        transitions += hops
        if code != _DONE:
            return (_ADV_EVENT, p, face, cleared, transitions, passes, nodes, h, code, under, own, exit_face,
                    exit_index, across)
        p = target
        y[:] = y1
        if piece_of_face[under] == piece:
            face = under
            n_pass = 0  # clear of the sliver: back over the edge is a switch again
            cleared = True
        elif own >= 0:
            face = own
        _, n, _ = surface_point(row, y[:3], uv)
        node_p[nodes] = p
        node_x[nodes] = y[:3]
        node_n[nodes] = row[1] * n
        nodes += 1
        if next_p <= p or transitions > max_transitions:
            return _ADV_STEPPED, p, face, cleared, transitions, passes, nodes, h, -1, -1, -1, -1, -1, -1
        if nodes == node_p.shape[0]:
            return _ADV_NODES, p, face, cleared, transitions, passes, nodes, h, -1, -1, -1, -1, -1, -1


@njit(cache=True)
def _advance_ends(pieces, ys, faces, passable_flat, passable_start, uvs, L, p_start, k0s, k1s, slopes, p_end_piece,
                  step_mm, max_transitions, max_passes, A, B, C, K, neighbors, table, piece_start, piece_of_face,
                  face_origin, face_dual, ends, done):
    """Many traces of one path sampled only at its end L, each from its start state (pieces, ys,
    faces, passable triangles, uvs), in one call: the passes of :func:`trace_design` by
    :func:`_advance`, as that tracer takes them.  A trace whose footprint leaves its piece's
    triangles (an event: another piece, the mesh's boundary) or that uses up its passes or
    transitions is left to the tracer (done[k] False); the others' end points go to ends[k]."""
    node_p, node_x, node_n = np.empty(64), np.empty((64, 3)), np.empty((64, 3))
    y1 = np.empty(6)
    for k in range(pieces.shape[0]):
        piece = pieces[k]
        row = table[piece_start[piece]:piece_start[piece + 1]]
        y = ys[k].copy()
        uv = uvs[k].copy()
        passable = passable_flat[passable_start[k]:passable_start[k + 1]]
        # int64 counters, not literal constants (each literal argument is one more compilation of _advance)
        p, face, transitions, passes, next_p = 0.0, faces[k], np.int64(0), np.int64(0), L
        done[k] = False
        while True:
            why, p, face, cleared, transitions, passes, _, _, _, _, _, _, _, _ = _advance(
                row, piece, y, p, L, face, passable, uv, p_start, k0s, k1s, slopes, p_end_piece, next_p, step_mm,
                transitions, max_transitions, passes, max_passes, A, B, C, K, neighbors, table, piece_start,
                piece_of_face, face_origin, face_dual, node_p, node_x, node_n, y1)
            if cleared:
                passable = passable[:0]
            if why == _ADV_NODES:
                continue
            if why == _ADV_STEPPED:
                if next_p <= p:  # the one sample, at L
                    ends[k] = y[:3]
                    next_p = np.inf
                    done[k] = True
                if transitions > max_transitions:
                    done[k] = False
                    break
                continue
            if why != _ADV_END:
                done[k] = False
            break


# --------------------------------------------------------------------------- tracer


class _PathCurvature:
    """The planar path's pieces as the kernels read them: starts p_start (mm), κg at their starts
    k0 and ends k1 (1/mm) and its slope (1/mm²), contiguous float64."""

    def __init__(self, path: PlanarPath):
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        self.p_start, self.k0, self.k1 = f(path.p_start), f(path.k0), f(path.k1)
        self.slope = f((path.k1 - path.k0) / path.length)


class _NodeBuffer:
    """Where :func:`_advance` writes the nodes of its steps (arc length, point, normal)."""

    SIZE = 256

    def __init__(self):
        self.p, self.x, self.n = np.empty(self.SIZE), np.empty((self.SIZE, 3)), np.empty((self.SIZE, 3))


class _Tracer:
    """The state of one trace (a class only to keep the event handling readable)."""

    def __init__(self, mesh: SurfaceMesh, geo: DesignGeometry, path: PlanarPath, sample_p: np.ndarray):
        self.mesh, self.geo, self.path = mesh, geo, path
        self.A, self.B, self.C = _tableau()
        self.K = np.empty((len(self.B), 6))
        self.tmp = np.empty(6)
        self.kappa_slope = (path.k1 - path.k0) / path.length
        self.rec = TraceRecorder(sample_p)

    def kappa(self, p: float) -> tuple[float, float, float]:
        """(k0, slope, p_start) of the path piece holding arc length p."""
        j = int(self.path.piece_index(p))
        return float(self.path.k0[j]), float(self.kappa_slope[j]), float(self.path.p_start[j])

    def step(self, piece: int, y: np.ndarray, p: float, h: float, uv: np.ndarray) -> np.ndarray:
        """The state h mm on from y (at p) on ``piece``, κg taken from the path piece at p."""
        out = np.empty(6)
        k0, kc, pk = self.kappa(p if h >= 0 else p + h)
        _rk_step(self.geo.row(piece), y, p, h, k0, kc, pk, self.A, self.B, self.C, self.K, out, uv)
        return out

    def event(self, code: int, piece: int, y, p, s, uv, face=-1, index=-1, other=-1) -> float:
        k0, kc, pk = self.kappa(p)
        g = self.geo
        return _event_value(code, g.row(piece), y, p, s, k0, kc, pk, self.A, self.B, self.C, self.K, self.tmp, uv,
                            g.table, g.piece_start, g.piece_of_face, g.face_origin, g.face_dual, face, index, other)

    def root(self, code, lo, f_lo, hi, f_hi, piece, y, p, uv, face=-1, index=-1, other=-1) -> float:
        k0, kc, pk = self.kappa(p)
        g = self.geo
        return _event_root(code, lo, f_lo, hi, f_hi, g.row(piece), y, p, k0, kc, pk, self.A, self.B, self.C,
                           self.K, self.tmp, uv, g.table, g.piece_start, g.piece_of_face, g.face_origin, g.face_dual,
                           face, index, other)

    def normal(self, piece: int, x: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """The tape side's unit normal of ``piece`` at (the closest point to) x."""
        row = self.geo.row(piece)
        return row[1] * surface_point(row, x, uv)[1]

    def walk(self, f: int, x: np.ndarray, piece: int, passable: np.ndarray = np.empty(0, dtype=np.int64)):
        g, m = self.geo, self.mesh
        return _walk(f, x, piece, passable, m.neighbors, g.table, g.piece_start, g.piece_of_face, g.face_origin,
                     g.face_dual)

    def around(self, corners, piece: int) -> np.ndarray:
        """The triangles of ``piece`` round the given vertices."""
        fan = np.unique(np.concatenate([self.mesh.vertex_faces(int(v)) for v in corners])).astype(np.int64)
        return fan[self.geo.piece_of_face[fan] == piece]

    def emit(self, p: float, y: np.ndarray, piece: int, face: int, uv: np.ndarray) -> None:
        self.rec.sample(p, y[:3], y[3:], self.normal(piece, y[:3], uv), face)

    def node(self, p: float, x: np.ndarray, before: np.ndarray, after: np.ndarray) -> None:
        self.rec.node(p, x, before, after)

    def edge_offset(self, piece: int, other: int, y: np.ndarray, p: float, window: float, uv) -> float:
        """Where, from the mesh edge's crossing y (at p), the path on ``piece`` reaches the B-rep edge
        with ``other`` (mm, either sign, within ``window``): a sign change of the distance to
        ``other`` (a crease) or, failing that, a touch (a tangent edge); 0 if neither is found
        (the mesh edge is taken) or the two are the same surface."""
        offsets = window * np.array([0.0, 1 / 64, -1 / 64, 1 / 16, -1 / 16, 1 / 4, -1 / 4, 1.0, -1.0])
        for code in (_EV_GAP, _EV_TOUCH):
            values = np.array([self.event(code, piece, y, p, s, uv.copy(), other=other) for s in offsets])
            if code == _EV_GAP and np.all(np.abs(values) < SAME_SURFACE_MM):
                return 0.0
            # The sign changes nearest the crossing first: [0, ±w/64], then [±w/64, ±w/16], ...
            for a, b in ((0, 1), (0, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7), (6, 8)):
                if values[a] == 0.0:
                    return float(offsets[a])
                if (values[a] > 0) != (values[b] > 0):
                    s = self.root(code, offsets[a], values[a], offsets[b], values[b], piece, y, p, uv.copy(),
                                  other=other)
                    if code == _EV_GAP or abs(self.event(_EV_GAP, piece, y, p, s, uv.copy(), other=other)) \
                            <= TANGENT_GAP_MM:
                        return float(s)
                    break
        return 0.0


def _start_state(tr: _Tracer, start: SurfaceStart):
    """(piece, recorded face, passable triangles, y, uv) at the start: the requested point (the
    mesh point if none) on the nearest piece among those over the triangles around it; the
    triangles round the one under it are passable (the point may lie a sliver beyond a B-rep
    edge's chords, over the other piece's triangles)."""
    geo, mesh = tr.geo, tr.mesh
    x0 = np.asarray(start.point if start.requested_point is None else start.requested_point, dtype=float)
    _, under, _, _, _, _, _ = tr.walk(int(start.face), x0, -1)
    here = int(geo.piece_of_face[under])
    piece, q, n, _, uv = nearest_piece(geo, mesh, under, x0)
    fan = np.unique(np.concatenate([mesh.vertex_faces(v) for v in mesh.faces[under]]))
    own = under if here == piece else int(fan[np.flatnonzero(geo.piece_of_face[fan] == piece)[0]])
    n = geo.side(piece) * n
    d = np.asarray(start.direction if start.requested_direction is None else start.requested_direction, dtype=float)
    t = d - (d @ n) * n
    if np.linalg.norm(t) < 1e-9:
        d = np.asarray(start.direction, dtype=float)
        t = d - (d @ n) * n
    return piece, own, tr.around(mesh.faces[under], here), np.concatenate((q, t / np.linalg.norm(t))), uv


def default_transition_cap(path_length_mm: float, geo: DesignGeometry) -> int:
    """Generous cap on triangle and piece transitions (:meth:`TraceTolerances.transition_cap` per shortest edge)."""
    return DESIGN_TOLERANCES.transition_cap(path_length_mm, geo.min_edge_mm)


def trace_design(mesh: SurfaceMesh, geo: DesignGeometry, path: PlanarPath, start: SurfaceStart,
                 sample_p: np.ndarray, max_transitions: int | None = None) -> TraceResult:
    """Map ``path`` onto the design surface ``geo`` of ``mesh`` from ``start`` (Algorithm 1, eq. (14)).

    The start is the requested point (``start.requested_point``, else the mesh point) on the
    nearest piece, the start direction projected on its tangent plane.  Arc length p (mm) is
    measured on the design surface.  ``sample_p``: ascending arc lengths in [0, L] (mm);
    ``max_transitions``: cap on triangle and piece transitions (:func:`default_transition_cap`).

    Returns a TraceResult as the other models' (:mod:`tapeplan.geometry.trace_types`): when the
    trace stops early (BOUNDARY, NON_MANIFOLD, ITERATION_CAP) a last sample at end_p, the stop.
    ``faces`` are triangles of the piece each sample lies on (the footprint's, but near a B-rep
    edge the footprint may lie a sliver across on the other piece's triangles).
    """
    tr = _Tracer(mesh, geo, path, sample_p)
    rec = tr.rec
    L = path.total_length
    if max_transitions is None:
        max_transitions = default_transition_cap(L, geo)
    # The footprint may pass over other pieces' triangles round the B-rep edge last crossed
    # without a switch: near the edge it may lie a sliver across, over the other side's
    # triangles (module docstring), and a path along the edge would switch to and fro.
    piece, face, passable, y, uv = _start_state(tr, start)
    n0 = tr.normal(piece, y[:3], uv)
    tr.node(0.0, y[:3], n0, n0)
    p_end_piece = path.p_start + path.length
    p_end_piece[-1] = L
    p, transitions, status = 0.0, 0, OK
    while rec.pending(0.0):
        tr.emit(rec.next_p, y, piece, face, uv)
    max_passes = 4 * max_transitions + 4 * path.n_pieces + int(L / MIN_STEP_MM) + 100
    passes = 0
    kappa = _PathCurvature(path)
    y1 = np.empty(6)
    nodes = _NodeBuffer()
    while True:
        # The steps that stay on the piece, compiled (_advance); the events here.
        why, p, face, cleared, transitions, passes, n_nodes, h, code, under, own, exit_face, exit_index, across = \
            _advance(geo.row(piece), piece, y, p, L, face, passable, uv, kappa.p_start, kappa.k0, kappa.k1,
                     kappa.slope, p_end_piece, rec.next_p, geo.step_mm, transitions, max_transitions, passes,
                     max_passes, tr.A, tr.B, tr.C, tr.K, mesh.neighbors, geo.table, geo.piece_start,
                     geo.piece_of_face, geo.face_origin, geo.face_dual, nodes.p, nodes.x, nodes.n, y1)
        if cleared:
            passable = passable[:0]
        for k in range(n_nodes):
            n = nodes.n[k].copy()
            tr.node(float(nodes.p[k]), nodes.x[k], n, n)
        if why == _ADV_END:
            break
        if why == _ADV_PASSES:
            status = ITERATION_CAP
            break
        if why == _ADV_NODES:
            continue
        if why == _ADV_STEPPED:
            while rec.pending(p):
                tr.emit(rec.next_p, y, piece, face, uv)
            if transitions > max_transitions:
                status = ITERATION_CAP
                break
            continue
        # The footprint leaves the piece's triangles within this step: where exactly?
        b0 = tr.event(_EV_BARY, piece, y, p, 0.0, uv.copy(), face=exit_face, index=exit_index)
        b1 = tr.event(_EV_BARY, piece, y, p, h, uv.copy(), face=exit_face, index=exit_index)
        s_m = 0.0 if b0 <= 0.0 or b1 >= 0.0 else tr.root(_EV_BARY, 0.0, b0, h, b1, piece, y, p, uv.copy(),
                                                          face=exit_face, index=exit_index)
        y_m = tr.step(piece, y, p, s_m, uv) if s_m > 0.0 else y.copy()
        p_m = p + s_m
        if own >= 0:
            face = int(own)
        if code == _LEAVE:
            p, y = p_m, y_m
            status = NON_MANIFOLD if across == MESH_NON_MANIFOLD else BOUNDARY
            n = tr.normal(piece, y[:3], uv)
            tr.node(p, y[:3], n, n)
            break
        other = int(geo.piece_of_face[across])
        offset, window = 0.0, float(geo.step_mm[exit_face])
        if geo.kind(piece) != PATCH and geo.kind(other) != PATCH:
            offset = tr.edge_offset(piece, other, y_m, p_m, window, uv)
        p_sw = max(p_m + offset, 0.0)
        if p_sw < p:
            rec.back_to(p_sw)  # the path left its piece before them
        y_sw = tr.step(piece, y_m, p_m, p_sw - p_m, uv) if p_sw != p_m else y_m
        # Samples between the step's start and an edge beyond the mesh's: still on this piece.
        while rec.pending(p_sw) and rec.next_p > rec.last_p:
            tr.emit(rec.next_p, tr.step(piece, y_m, p_m, rec.next_p - p_m, uv), piece, face, uv)
        n_from = tr.normal(piece, y_sw[:3], uv)
        uv = np.full(2, np.nan)
        row = geo.row(other)
        x_new, n_nat, _ = surface_point(row, y_sw[:3], uv)
        n_to = row[1] * n_nat
        t = y_sw[3:]
        axis = np.cross(n_from, n_to)
        if np.linalg.norm(axis) > 1e-12:
            t = transfer_tangent(t, axis / np.linalg.norm(axis), n_from, n_to)
        t = t - (t @ n_to) * n_to
        tr.node(p_sw, y_sw[:3], n_from, n_to)
        # The footprint may still be over the old piece's triangles (an edge before the mesh's,
        # or a path along the edge): no switch back while it is over those round the edge.
        e = (exit_index + 1) % 3
        passable = tr.around(mesh.faces[exit_face, [e, (e + 1) % 3]], piece)
        piece, face = other, int(across)
        y = np.concatenate((x_new, t / np.linalg.norm(t)))
        p = p_sw
        transitions += 1
        if transitions > max_transitions:
            status = ITERATION_CAP
            break

    end_p = L if status == OK else p
    return rec.finish(status, end_p, lambda: (y[:3], y[3:], tr.normal(piece, y[:3], uv), face),
                      lambda: (y[:3], tr.normal(piece, y[:3], uv)), transitions, 0)


def trace_design_ends(mesh: SurfaceMesh, geo: DesignGeometry, path: PlanarPath, starts) -> np.ndarray:
    """The end points (n, 3) of ``path`` mapped from each of ``starts`` (:func:`trace_design`,
    sampled only at the path's end), NaN where a trace stops early.

    One compiled call (:func:`_advance_ends`) takes every trace that stays on the piece it starts
    on, by the tracer's own passes (:func:`_advance`), so their ends are the tracer's to the bit;
    the others (a B-rep edge, the mesh's boundary within reach) are traced by :func:`trace_design`.
    """
    L = path.total_length
    sample = np.array([L])
    n = len(starts)
    pieces, faces = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    ys, uvs = np.empty((n, 6)), np.empty((n, 2))
    passable, passable_start = [], np.zeros(n + 1, dtype=np.int64)
    tr = _Tracer(mesh, geo, path, sample)
    for k, start in enumerate(starts):
        piece, face, around, y, uv = _start_state(tr, start)
        tr.normal(piece, y[:3], uv)  # as trace_design's first node: the projection's warm start moves on
        pieces[k], faces[k], ys[k], uvs[k] = piece, face, y, uv
        passable.append(around)
        passable_start[k + 1] = passable_start[k] + len(around)
    kappa = _PathCurvature(path)
    p_end_piece = path.p_start + path.length
    p_end_piece[-1] = L
    max_transitions = default_transition_cap(L, geo)
    max_passes = 4 * max_transitions + 4 * path.n_pieces + int(L / MIN_STEP_MM) + 100
    ends, done = np.full((n, 3), np.nan), np.zeros(n, dtype=np.bool_)
    flat = np.concatenate(passable).astype(np.int64) if n else np.empty(0, dtype=np.int64)
    _advance_ends(pieces, ys, faces, flat, passable_start, uvs, L, kappa.p_start, kappa.k0, kappa.k1, kappa.slope,
                  np.ascontiguousarray(p_end_piece, dtype=np.float64), geo.step_mm, max_transitions, max_passes,
                  tr.A, tr.B, tr.C, tr.K, mesh.neighbors, geo.table, geo.piece_start, geo.piece_of_face,
                  geo.face_origin, geo.face_dual, ends, done)
    for k in np.flatnonzero(~done):
        res = trace_design(mesh, geo, path, starts[k], sample)
        ends[k] = res.points[-1] if res.status == OK else np.nan
    return ends

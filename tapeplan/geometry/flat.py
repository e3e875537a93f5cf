"""Exact mapping of a planar path onto the polyhedron (paper Algorithm 1, ``--surface flat``).

On a triangle the Christoffel symbols vanish and eq. (14) reduces to the planar
curve with curvature κg(p) (Sec. V-A).  Unfolding every triangle the path enters
into the tape plane A — the neighbour is rotated about the shared edge, so the
tangent keeps its angle to the edge — makes the mapped path *the planar path
itself*, evaluated in closed form (lines, arcs) or by the Fresnel integral
(clothoids, see :mod:`tapeplan.planar`).  What remains is event location: where
the planar curve leaves the unfolded triangle.

Event location is exact and robust to grazing: the outward distance d(s) of the
curve to an edge has d′(s) = −sin(θ(s) − φ_edge), so its extrema lie where the
heading θ(s) (a quadratic) equals φ_edge + mπ — found by solving quadratics.
Between those points d is monotone and holds at most one root, bracketed and
solved by the Illinois (modified regula falsi) method; for lines by one division.

At a vertex the straightest-geodesic rule (Polthier & Schmies) applies: the path
leaves so that the angles on both sides are equal, half the vertex's total angle
Θ; with κg ≠ 0 the curve carries on from there with its curvature.

The walk over the triangles is compiled with numba (one transition costs well
under a microsecond, against several in Python); the sampling around it is numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.trace_types import (BOUNDARY, FLAT_TOLERANCES, ITERATION_CAP, NON_MANIFOLD, OK, SurfaceStart,
                                           TraceResult)

# The kernels read the tolerances (trace_types.FLAT_TOLERANCES) as compile-time constants.
#: The curve counts as outside an edge only beyond this distance (mm).
EPS_OUTSIDE_MM = FLAT_TOLERANCES.outside
#: An exit closer than this to a vertex (mm) is a vertex transition.
EPS_VERTEX_MM = FLAT_TOLERANCES.vertex
#: Root tolerance of the exit location, in arc length (mm).
ROOT_TOL_MM = FLAT_TOLERANCES.root_mm
#: Clothoid quadrature: sub-intervals turning at most this much (rad), see planar.py.
MAX_TURN_PER_SUBINTERVAL = 0.25
#: Most faces around one vertex the fan walk visits before it gives up.
MAX_FAN = 4096

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)

# Walk status codes (kernel) → TraceResult status.
_OK, _BOUNDARY, _NON_MANIFOLD, _CAP = 0, 1, 2, 3
_STATUS = {_OK: OK, _BOUNDARY: BOUNDARY, _NON_MANIFOLD: NON_MANIFOLD, _CAP: ITERATION_CAP}
# Piece kinds.
_LINE, _ARC, _CLOTHOID = 0, 1, 2


def _pieces(path: PlanarPath) -> np.ndarray:
    """(n, 8) rows: kind, p_start, length, x0, y0, θ0, k0, c."""
    c = (path.k1 - path.k0) / path.length
    kind = np.where((path.k0 == 0) & (c == 0), _LINE, np.where(c == 0, _ARC, _CLOTHOID))
    return np.column_stack((kind, path.p_start, path.length, path.x0, path.y0, path.theta0,
                            path.k0, c)).astype(np.float64)


@njit(cache=True)
def _xy(pc, s):
    """Point at local arc length s of piece row pc (see _pieces), mm."""
    kind = int(pc[0])
    x0, y0, th0, k0, c = pc[3], pc[4], pc[5], pc[6], pc[7]
    if kind == _LINE:
        return x0 + s * math.cos(th0), y0 + s * math.sin(th0)
    if kind == _ARC:  # chord form: accurate however small k0 s is
        half = 0.5 * k0 * s
        chord = math.sin(half) / (0.5 * k0)
        return x0 + chord * math.cos(th0 + half), y0 + chord * math.sin(th0 + half)
    turn = abs(k0) * s + 0.5 * abs(c) * s * s
    n_sub = max(1, int(math.ceil(turn / MAX_TURN_PER_SUBINTERVAL)))
    h = s / n_sub
    x, y = x0, y0
    for j in range(n_sub):
        a = j * h
        for q in range(16):
            u = a + 0.5 * h * (1.0 + _GL_NODES[q])
            th = th0 + k0 * u + 0.5 * c * u * u
            w = 0.5 * h * _GL_WEIGHTS[q]
            x += w * math.cos(th)
            y += w * math.sin(th)
    return x, y


@njit(cache=True)
def _heading(pc, s):
    return pc[5] + pc[6] * s + 0.5 * pc[7] * s * s


@njit(cache=True)
def _dist(pc, s, ax, ay, ex, ey, elen):
    """Outward distance of the piece point at s from edge A + t·E (interior on the left)."""
    px, py = _xy(pc, s)
    return -(ex * (py - ay) - ey * (px - ax)) / elen


@njit(cache=True)
def _next_knot(pc, a, s1, phi):
    """Next s in (a, s1] where θ(s) ≡ φ (mod π) or θ has its extremum; s1 if none."""
    th0, k0, c = pc[5], pc[6], pc[7]
    b = s1
    if c != 0.0:
        s_star = -k0 / c
        if a + 1e-15 < s_star < b:
            b = s_star
    slope = k0 + c * a  # θ′ at a; θ is monotone on [a, b]
    if slope == 0.0:
        slope = k0 + c * b
    if slope == 0.0:
        return b
    th_a = th0 + k0 * a + 0.5 * c * a * a
    m = (th_a - phi) / math.pi
    target = phi + (math.floor(m) + 1.0) * math.pi if slope > 0 else phi + (math.ceil(m) - 1.0) * math.pi
    # Solve th0 + k0 s + c s²/2 = target on [a, b].
    q0 = th0 - target
    if c == 0.0:
        s = -q0 / k0
    else:
        disc = k0 * k0 - 2.0 * c * q0
        if disc < 0.0:
            return b
        sq = math.sqrt(disc)
        r1 = (-k0 + sq) / c
        r2 = (-k0 - sq) / c
        s = b
        if a < r1 <= b:
            s = r1
        if a < r2 <= b and r2 < s:
            s = r2
        return s
    if a < s < b:
        return s
    return b


@njit(cache=True)
def _root(pc, a, b, da, db, ax, ay, ex, ey, elen):
    """Root of the outward distance in [a, b] with da ≤ 0 < db (Illinois method)."""
    fa, fb = da, db
    side = 0
    for _ in range(200):
        if b - a <= ROOT_TOL_MM:
            break
        x = (a * fb - b * fa) / (fb - fa)
        if not (a < x < b):
            x = 0.5 * (a + b)
        fx = _dist(pc, x, ax, ay, ex, ey, elen)
        if fx > 0.0:
            b, fb = x, fx
            if side == -1:
                fa *= 0.5
            side = -1
        elif fx < 0.0:
            a, fa = x, fx
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            return x
    return b if fb <= -fa else a


@njit(cache=True)
def _first_exit(pc, s0, s1, U):
    """First local arc length in (s0, s1] where the piece leaves triangle U (3×2, CCW).

    Returns (s, edge), edge −1 if the piece stays inside.
    """
    best_s, best_e = 1e300, -1
    kind = int(pc[0])
    for e in range(3):
        ax, ay = U[e, 0], U[e, 1]
        ex, ey = U[(e + 1) % 3, 0] - ax, U[(e + 1) % 3, 1] - ay
        elen = math.hypot(ex, ey)
        if kind == _LINE:
            c, sn = math.cos(pc[5]), math.sin(pc[5])
            dprime = -(ex * sn - ey * c) / elen
            if dprime <= 0.0:
                continue
            d0 = _dist(pc, s0, ax, ay, ex, ey, elen)
            if d0 + (s1 - s0) * dprime <= EPS_OUTSIDE_MM:
                continue
            s = s0 if d0 >= 0.0 else s0 - d0 / dprime
        else:
            phi = math.atan2(ey, ex)
            a = s0
            da = _dist(pc, a, ax, ay, ex, ey, elen)
            s = -1.0
            while a < s1 and a < best_s:
                b = _next_knot(pc, a, s1, phi)
                db = _dist(pc, b, ax, ay, ex, ey, elen)
                if db > EPS_OUTSIDE_MM and db > da:
                    s = a if da >= 0.0 else _root(pc, a, b, da, db, ax, ay, ex, ey, elen)
                    break
                a, da = b, db
            if s < 0.0:
                continue
        if s < best_s:
            best_s, best_e = s, e
    return best_s, best_e


@njit(cache=True)
def _local_index(F, f, v):
    for k in range(3):
        if F[f, k] == v:
            return k
    return -1


@njit(cache=True)
def _edge_direction(V, F, FN, U, f, i):
    """Unit direction of face f's edge i → i+1 in its unfolding U (2D).

    Taken from f's longest edge — its 2D direction and the 3D frame (x3, n × x3) — and
    the edge's exact 3D vector, not from the difference of the edge's own 2D end points:
    their rounding (~1e-15 × |U|) turns a short edge by that over its length, and what
    is unfolded off it moves by its distance times that angle.  Crossing the 1e-5 mm
    edge of an aspect-1e6 sliver shifted the next faces by 3.5e-9 mm each time, a
    straight path on a plane ending 1.4e-8 mm off its line after five such crossings
    (tests/robustness/test_awkward_geometry.py).
    """
    best, kk = -1.0, 0
    for k in range(3):  # scalar arithmetic: array temporaries would allocate in the hot loop
        p, q = F[f, k], F[f, (k + 1) % 3]
        ln = math.sqrt((V[q, 0] - V[p, 0]) ** 2 + (V[q, 1] - V[p, 1]) ** 2 + (V[q, 2] - V[p, 2]) ** 2)
        if ln > best:
            best, kk = ln, k
    p, q = F[f, kk], F[f, (kk + 1) % 3]
    x0, x1, x2 = (V[q, 0] - V[p, 0]) / best, (V[q, 1] - V[p, 1]) / best, (V[q, 2] - V[p, 2]) / best
    n0, n1, n2 = FN[f, 0], FN[f, 1], FN[f, 2]
    y0, y1, y2 = n1 * x2 - n2 * x1, n2 * x0 - n0 * x2, n0 * x1 - n1 * x0
    ux, uy = U[(kk + 1) % 3, 0] - U[kk, 0], U[(kk + 1) % 3, 1] - U[kk, 1]
    lu = math.hypot(ux, uy)
    ux, uy = ux / lu, uy / lu
    p, q = F[f, i], F[f, (i + 1) % 3]
    e0, e1, e2 = V[q, 0] - V[p, 0], V[q, 1] - V[p, 1], V[q, 2] - V[p, 2]
    lE = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    a = (e0 * x0 + e1 * x1 + e2 * x2) / lE
    b = (e0 * y0 + e1 * y1 + e2 * y2) / lE
    return a * ux - b * uy, a * uy + b * ux  # a u + b ⊥u, ⊥ the CCW quarter turn


@njit(cache=True)
def _walk(V, F, FN, NB, NE, CA, pieces, face0, U0, max_transitions, vis_face, vis_U, vis_p, vis_via):
    """Walk the triangles along the unfolded planar path (Algorithm 1, lines 4–11).

    Fills, per visited face k: vis_face[k], its unfolding vis_U[k] (3×2) and the arc
    length vis_p[k] where the path enters it, vis_via[k] = 1 if through a vertex.
    Returns (visits, status, end_p, vertex_hits).
    """
    L = pieces[-1, 1] + pieces[-1, 2]
    f = face0
    U = U0.copy()
    k = 0
    vis_face[0] = f
    vis_U[0, :, :] = U
    vis_p[0] = 0.0
    vis_via[0] = 0
    j = 0
    p_cur = 0.0
    vertex_hits = 0
    fan = np.empty(MAX_FAN, dtype=np.int64)
    corners = np.empty(MAX_FAN)
    while True:
        s, e = 0.0, -1
        while j < pieces.shape[0]:
            pc = pieces[j]
            s, e = _first_exit(pc, max(p_cur - pc[1], 0.0), pc[2], U)
            if e >= 0:
                break
            j += 1
        if e < 0 or pieces[j, 1] + s >= L:
            return k + 1, _OK, L, vertex_hits
        pc = pieces[j]
        p_hit = pc[1] + s
        if k + 1 > max_transitions:
            return k + 1, _CAP, p_hit, vertex_hits
        X, Y = _xy(pc, s)
        a_loc, b_loc = e, (e + 1) % 3
        da = math.hypot(X - U[a_loc, 0], Y - U[a_loc, 1])
        db = math.hypot(X - U[b_loc, 0], Y - U[b_loc, 1])
        if min(da, db) < EPS_VERTEX_MM:
            # Vertex: leave with equal angles Θ/2 on both sides (straightest geodesic).
            iv = a_loc if da <= db else b_loc
            v = F[f, iv]
            n_fan = 0
            g = f
            closed = False
            while n_fan < MAX_FAN:
                gi = _local_index(F, g, v)
                fan[n_fan] = g
                corners[n_fan] = CA[g, gi]
                n_fan += 1
                g = NB[g, (gi + 2) % 3]
                if g < 0:
                    break
                if g == f:
                    closed = True
                    break
            if not closed:
                return k + 1, (_NON_MANIFOLD if g == -2 else _BOUNDARY), p_hit, vertex_hits
            total = 0.0
            for q in range(n_fan):
                total += corners[q]
            heading = _heading(pc, s)
            nx_, ny_ = _edge_direction(V, F, FN, U, f, iv)
            alpha_back = (heading + math.pi - math.atan2(ny_, nx_)) % (2.0 * math.pi)
            if alpha_back > corners[0]:  # numerical noise just outside the corner
                alpha_back = corners[0] if alpha_back - corners[0] < math.pi else 0.0
            a_out = (alpha_back + 0.5 * total) % total
            q, acc = 0, 0.0
            while q < n_fan - 1 and acc + corners[q] <= a_out:
                acc += corners[q]
                q += 1
            g = fan[q]
            gi = _local_index(F, g, v)
            first = heading - (a_out - acc)
            nxt, prv = (gi + 1) % 3, (gi + 2) % 3
            ln = math.sqrt(((V[F[g, nxt]] - V[v]) ** 2).sum())
            lp = math.sqrt(((V[F[g, prv]] - V[v]) ** 2).sum())
            U[gi, 0], U[gi, 1] = X, Y
            U[nxt, 0], U[nxt, 1] = X + ln * math.cos(first), Y + ln * math.sin(first)
            U[prv, 0] = X + lp * math.cos(first + CA[g, gi])
            U[prv, 1] = Y + lp * math.sin(first + CA[g, gi])
            f = g
            vertex_hits += 1
            via = 1
        else:
            g = NB[f, e]
            if g < 0:
                return k + 1, (_NON_MANIFOLD if g == -2 else _BOUNDARY), p_hit, vertex_hits
            jg = NE[f, e]
            Ax, Ay, Bx, By = U[b_loc, 0], U[b_loc, 1], U[a_loc, 0], U[a_loc, 1]
            # Third vertex of g from its 3D shape: C = A + t ê + h ⊥ê, ê the unit direction
            # of A → B (f's edge e reversed; see _edge_direction for why not B − A).
            PA, PB, PC = V[F[g, jg]], V[F[g, (jg + 1) % 3]], V[F[g, (jg + 2) % 3]]
            E3, R3 = PB - PA, PC - PA
            le = math.sqrt((E3 * E3).sum())
            t = (R3 * E3).sum() / le
            cx = E3[1] * R3[2] - E3[2] * R3[1]
            cy = E3[2] * R3[0] - E3[0] * R3[2]
            cz = E3[0] * R3[1] - E3[1] * R3[0]
            h = math.sqrt(cx * cx + cy * cy + cz * cz) / le
            ex, ey = _edge_direction(V, F, FN, U, f, e)
            ex, ey = -ex, -ey
            U[jg, 0], U[jg, 1] = Ax, Ay
            U[(jg + 1) % 3, 0], U[(jg + 1) % 3, 1] = Bx, By
            U[(jg + 2) % 3, 0], U[(jg + 2) % 3, 1] = Ax + t * ex - h * ey, Ay + t * ey + h * ex
            f = g
            via = 0
        k += 1
        vis_face[k] = f
        vis_U[k, :, :] = U
        vis_p[k] = p_hit
        vis_via[k] = via
        p_cur = p_hit


def unfold_face(mesh: SurfaceMesh, face: int, origin3, x_axis3):
    """2D coordinates (3×2) of a face's vertices in a frame at origin3 with +x along x_axis3."""
    n = mesh.face_normals[face]
    x = x_axis3 - (x_axis3 @ n) * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    rel = mesh.vertices[mesh.faces[face]] - origin3
    return np.column_stack((rel @ x, rel @ y))


def _map_to_3d(mesh: SurfaceMesh, faces, U, xy, direction2):
    """Points and unit directions on the faces from their unfolded 2D triangles (vectorised)."""
    P = mesh.vertices[mesh.faces[faces]]
    m00, m10 = U[:, 1, 0] - U[:, 0, 0], U[:, 1, 1] - U[:, 0, 1]
    m01, m11 = U[:, 2, 0] - U[:, 0, 0], U[:, 2, 1] - U[:, 0, 1]
    det = m00 * m11 - m01 * m10
    rx, ry = xy[:, 0] - U[:, 0, 0], xy[:, 1] - U[:, 0, 1]
    l1 = (m11 * rx - m01 * ry) / det
    l2 = (-m10 * rx + m00 * ry) / det
    E1, E2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    points = P[:, 0] + l1[:, None] * E1 + l2[:, None] * E2
    if direction2 is None:
        return points, None
    dx, dy = direction2[:, 0], direction2[:, 1]
    t = ((m11 * dx - m01 * dy) / det)[:, None] * E1 + ((-m10 * dx + m00 * dy) / det)[:, None] * E2
    return points, t / np.linalg.norm(t, axis=1)[:, None]


def trace_flat(mesh: SurfaceMesh, path: PlanarPath, start: SurfaceStart, sample_p,
               max_transitions: int | None = None) -> TraceResult:
    """Map ``path`` onto the polyhedron from ``start`` (Algorithm 1, exact).

    ``sample_p`` (ascending, mm) are the arc lengths where the result is sampled.
    The walk is capped at ``max_transitions`` triangle transitions.
    """
    sample_p = np.asarray(sample_p, dtype=float)
    L = path.total_length
    if max_transitions is None:
        max_transitions = FLAT_TOLERANCES.transition_cap(L, mesh.mean_edge_length)
    cap = max_transitions + 2
    vis_face = np.empty(cap, dtype=np.int64)
    vis_U = np.empty((cap, 3, 2))
    vis_p = np.empty(cap)
    vis_via = np.empty(cap, dtype=np.int8)
    U0 = unfold_face(mesh, start.face, start.point, start.direction)
    n, code, end_p, vertex_hits = _walk(
        mesh.vertices, mesh.faces, mesh.face_normals, mesh.neighbors, mesh.neighbor_edge, mesh.corner_angles,
        _pieces(path), start.face, U0, max_transitions, vis_face, vis_U, vis_p, vis_via)
    vis_face, vis_U, vis_p = vis_face[:n], vis_U[:n], vis_p[:n]

    ps = sample_p[sample_p <= end_p]
    # A sample belongs to the last face entered at or before it.
    k = np.clip(np.searchsorted(vis_p, ps, side="right") - 1, 0, n - 1)
    th = path.heading(ps)
    points, tangents = _map_to_3d(mesh, vis_face[k], vis_U[k], path.position(ps),
                                  np.column_stack((np.cos(th), np.sin(th))))
    # Nodes: where the path enters each face, and where it ends.
    node_p = np.append(vis_p, end_p)
    node_face = np.append(vis_face, vis_face[-1])
    node_U = np.concatenate((vis_U, vis_U[-1:]))
    node_points, _ = _map_to_3d(mesh, node_face, node_U, path.position(node_p), None)
    # Normals before and after each node: the face left and the face entered.
    after = mesh.face_normals[node_face]
    before = mesh.face_normals[np.concatenate((node_face[:1], node_face[:-1]))]
    return TraceResult(
        p=ps, points=points, tangents=tangents, normals=mesh.face_normals[vis_face[k]],
        faces=vis_face[k].astype(np.int64), node_p=node_p, node_points=node_points,
        faces_crossed=int(n - 1), vertex_hits=int(vertex_hits), status=_STATUS[int(code)],
        end_p=float(end_p), node_normals=np.stack((before, after), axis=1))


def trace_flat_ends(mesh: SurfaceMesh, path: PlanarPath, starts) -> np.ndarray:
    """The end points (n, 3) of ``path`` mapped from each of ``starts`` by :func:`trace_flat`
    sampled only at the path's end, NaN where a trace stops early (the tape's edges).

    The walks of all starts run in one compiled call (:func:`_walk_ends`): the same walk and the
    same end point arithmetic as :func:`trace_flat`'s, without its Python work per trace (the
    start's unfolding aside), so the ends are its ends to the bit.
    """
    n = len(starts)
    ends = np.full((n, 3), np.nan)
    if n == 0:
        return ends
    L = path.total_length
    max_transitions = FLAT_TOLERANCES.transition_cap(L, mesh.mean_edge_length)
    faces = np.array([int(s.face) for s in starts], dtype=np.int64)
    U0 = np.array([unfold_face(mesh, int(s.face), s.point, s.direction) for s in starts]).reshape(n, 3, 2)
    xy = path.position(np.array([L]))[0]
    stopped = _walk_ends(mesh.vertices, mesh.faces, mesh.face_normals, mesh.neighbors, mesh.neighbor_edge,
                         mesh.corner_angles, _pieces(path), faces, U0, max_transitions, float(xy[0]),
                         float(xy[1]), L, ends)
    for k in np.flatnonzero(stopped):  # (never seen: a walk that ended OK short of L) as trace_flat does
        res = trace_flat(mesh, path, starts[k], np.array([L]))
        ends[k] = res.points[-1] if res.status == OK else np.nan
    return ends


@njit(cache=True)
def _walk_ends(V, F, FN, NB, NE, CA, pieces, faces0, U0, max_transitions, x_end, y_end, L, ends):
    """:func:`_walk` from each start (faces0 (n,), unfoldings U0 (n, 3, 2)) and, where it ends OK,
    the point at the planar end (x_end, y_end) on the last face entered at or before L, written
    into ends (n, 3) as :func:`_map_to_3d` computes it.  Returns per start whether it ended OK
    before L (left to the caller)."""
    cap = max_transitions + 2
    vis_face = np.empty(cap, dtype=np.int64)
    vis_U = np.empty((cap, 3, 2))
    vis_p = np.empty(cap)
    vis_via = np.empty(cap, dtype=np.int8)
    stopped = np.zeros(faces0.shape[0], dtype=np.bool_)
    for t in range(faces0.shape[0]):
        n, code, end_p, _ = _walk(V, F, FN, NB, NE, CA, pieces, faces0[t], U0[t], max_transitions,
                                  vis_face, vis_U, vis_p, vis_via)
        if code != _OK:
            continue
        if not L <= end_p:
            stopped[t] = True
            continue
        # np.searchsorted(vis_p, L, side="right") - 1, clipped to the visits
        k = 0
        while k < n and vis_p[k] <= L:
            k += 1
        k = min(max(k - 1, 0), n - 1)
        U = vis_U[k]
        tri = F[vis_face[k]]
        m00, m10 = U[1, 0] - U[0, 0], U[1, 1] - U[0, 1]
        m01, m11 = U[2, 0] - U[0, 0], U[2, 1] - U[0, 1]
        det = m00 * m11 - m01 * m10
        rx, ry = x_end - U[0, 0], y_end - U[0, 1]
        l1 = (m11 * rx - m01 * ry) / det
        l2 = (-m10 * rx + m00 * ry) / det
        for c in range(3):
            p0 = V[tri[0], c]
            ends[t, c] = p0 + l1 * (V[tri[1], c] - p0) + l2 * (V[tri[2], c] - p0)
    return stopped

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
solved with Brent's method (linear interpolation, exact, for lines).

At a vertex the straightest-geodesic rule (Polthier & Schmies) applies: the path
leaves so that the angles on both sides are equal, half the vertex's total angle
Θ; with κg ≠ 0 the curve carries on from there with its curvature.
"""

from __future__ import annotations

import math

import numpy as np

from .mesh import BOUNDARY as MESH_BOUNDARY, SurfaceMesh
from .planar import PlanarPath, piece_position
from .trace_types import BOUNDARY, ITERATION_CAP, NON_MANIFOLD, OK, SurfaceStart, TraceResult

#: The curve counts as outside an edge only beyond this distance (mm): numerical noise
#: of a path running exactly along an edge must not make it leave.
EPS_OUTSIDE_MM = 1e-9
#: An exit closer than this to a vertex (mm) is a vertex transition.
EPS_VERTEX_MM = 1e-7
#: Root tolerance of the exit location, in arc length (mm).
XTOL_MM = 1e-13


def _cross2(ax, ay, bx, by):
    return ax * by - ay * bx


def _heading_crossings(theta0, k0, c, s0, s1, target_mod_pi) -> list[float]:
    """Arc lengths in (s0, s1) where θ(s) = target + mπ for some integer m."""
    cands = [s0, s1]
    if c != 0.0:
        s_star = -k0 / c
        if s0 < s_star < s1:
            cands.append(s_star)
    cands.sort()
    out = []
    for a, b in zip(cands[:-1], cands[1:]):
        ta = theta0 + k0 * a + 0.5 * c * a * a
        tb = theta0 + k0 * b + 0.5 * c * b * b
        lo, hi = min(ta, tb), max(ta, tb)
        m0 = math.ceil((lo - target_mod_pi) / math.pi)
        m1 = math.floor((hi - target_mod_pi) / math.pi)
        for m in range(m0, m1 + 1):
            target = target_mod_pi + m * math.pi
            s = _solve_heading(theta0 - target, k0, c, a, b)
            if s is not None and s0 < s < s1:
                out.append(s)
    return out


def _solve_heading(q0, k0, c, a, b):
    """Root of q0 + k0 s + ½ c s² in [a, b] (θ monotone there, so at most one)."""
    if c == 0.0:
        if k0 == 0.0:
            return None
        return -q0 / k0
    disc = k0 * k0 - 2.0 * c * q0
    if disc < 0:
        disc = 0.0
    sq = math.sqrt(disc)
    # Stable quadratic roots.
    qq = -0.5 * (k0 + math.copysign(sq, k0)) if k0 != 0 else -0.5 * sq
    roots = []
    if qq != 0:
        roots.append(qq / (0.5 * c))
        roots.append(q0 / qq)
    else:
        roots.append(0.0)
    best = None
    for r in roots:
        if a - 1e-12 <= r <= b + 1e-12:
            r = min(max(r, a), b)
            if best is None or abs(r - 0.5 * (a + b)) < abs(best - 0.5 * (a + b)):
                best = r
    return best


class _Piece:
    """One constant-dκ/ds piece of the planar path, evaluated in local arc length s."""

    __slots__ = ("x0", "y0", "theta0", "k0", "c", "p_start", "length", "kind", "cx", "cy", "r")

    def __init__(self, path: PlanarPath, j: int):
        self.x0, self.y0 = float(path.x0[j]), float(path.y0[j])
        self.theta0, self.k0 = float(path.theta0[j]), float(path.k0[j])
        self.length = float(path.length[j])
        self.c = float((path.k1[j] - path.k0[j]) / path.length[j])
        self.p_start = float(path.p_start[j])
        self.kind = "line" if self.k0 == 0.0 and self.c == 0.0 else "arc" if self.c == 0.0 else "clothoid"
        if self.kind == "arc":  # centre and radius, for a closed-form point
            self.cx = self.x0 - math.sin(self.theta0) / self.k0
            self.cy = self.y0 + math.cos(self.theta0) / self.k0

    def xy(self, s: float) -> tuple[float, float]:
        if self.kind == "line":
            return self.x0 + s * math.cos(self.theta0), self.y0 + s * math.sin(self.theta0)
        if self.kind == "arc":
            th = self.theta0 + self.k0 * s
            return self.cx + math.sin(th) / self.k0, self.cy - math.cos(th) / self.k0
        x, y = piece_position(self.x0, self.y0, self.theta0, self.k0, self.c, s)[0]
        return float(x), float(y)

    def heading(self, s):
        return self.theta0 + self.k0 * s + 0.5 * self.c * s * s


def _first_exit(piece: _Piece, s0: float, s1: float, U):
    """First local arc length in (s0, s1] where the piece leaves triangle U (CCW).

    ``U`` is ((x, y), (x, y), (x, y)).  Returns (s, edge) or None.
    """
    best_s, best_e = None, -1
    straight = piece.kind == "line"
    if straight:
        c, sn = math.cos(piece.theta0), math.sin(piece.theta0)
    for e in range(3):
        ax, ay = U[e]
        bx, by = U[(e + 1) % 3]
        ex, ey = bx - ax, by - ay
        elen = math.hypot(ex, ey)
        if straight:
            # d(s) = d(0) + s d′, linear: the exit is where it reaches 0 going out.
            dprime = -(ex * sn - ey * c) / elen
            if dprime <= 0.0:
                continue
            px, py = piece.x0 + s0 * c, piece.y0 + s0 * sn
            d0 = -(ex * (py - ay) - ey * (px - ax)) / elen
            d1 = d0 + (s1 - s0) * dprime
            if d1 <= EPS_OUTSIDE_MM:
                continue
            s = s0 if d0 >= 0.0 else s0 - d0 / dprime
        else:
            def dist(s, ax=ax, ay=ay, ex=ex, ey=ey, elen=elen):
                px, py = piece.xy(s)
                return -(ex * (py - ay) - ey * (px - ax)) / elen

            knots = [s0] + sorted(_heading_crossings(piece.theta0, piece.k0, piece.c, s0, s1,
                                                     math.atan2(ey, ex))) + [s1]
            s = None
            da = dist(knots[0])
            for a, b in zip(knots[:-1], knots[1:]):
                if best_s is not None and a >= best_s:
                    break
                db = dist(b)
                if db > EPS_OUTSIDE_MM and db > da:
                    from scipy.optimize import brentq  # only curved pieces need it

                    s = a if da >= 0.0 else brentq(dist, a, b, xtol=XTOL_MM, rtol=1e-15)
                    break
                da = db
            if s is None:
                continue
        if best_s is None or s < best_s:
            best_s, best_e = s, e
    return None if best_s is None else (best_s, best_e)


def unfold_face(mesh: SurfaceMesh, face: int, origin3, x_axis3):
    """2D coordinates (3×2) of a face's vertices in a frame at origin3 with +x along x_axis3."""
    n = mesh.face_normals[face]
    x = x_axis3 - (x_axis3 @ n) * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    rel = mesh.vertices[mesh.faces[face]] - origin3
    return np.column_stack((rel @ x, rel @ y))


def _vertex_fan(mesh: SurfaceMesh, v: int, f: int):
    """Faces around vertex v, counter-clockwise from f, with corner angles; None if open."""
    fan, angles = [], []
    g = f
    for _ in range(len(mesh.vertex_faces(v)) + 1):
        iv = int(np.flatnonzero(mesh.faces[g] == v)[0])
        fan.append(g)
        angles.append(float(mesh.corner_angles[g, iv]))
        g = int(mesh.neighbors[g, (iv + 2) % 3])
        if g < 0:
            return None, g
        if g == f:
            return (fan, np.array(angles)), 0
    return None, MESH_BOUNDARY


def _unfold_at_vertex(mesh: SurfaceMesh, g: int, v: int, X, first_edge_angle):
    """2D coordinates of face g with vertex v at X and edge v→next(v) at the given angle."""
    iv = int(np.flatnonzero(mesh.faces[g] == v)[0])
    P = mesh.vertices[mesh.faces[g]]
    nxt, prv = (iv + 1) % 3, (iv + 2) % 3
    corner = mesh.corner_angles[g, iv]
    U = np.empty((3, 2))
    U[iv] = X
    ln = np.linalg.norm(P[nxt] - P[iv])
    lp = np.linalg.norm(P[prv] - P[iv])
    U[nxt] = X + ln * np.array([math.cos(first_edge_angle), math.sin(first_edge_angle)])
    U[prv] = X + lp * np.array([math.cos(first_edge_angle + corner), math.sin(first_edge_angle + corner)])
    return U


def _face_map(mesh: SurfaceMesh, face: int, U: np.ndarray):
    """Affine map from the unfolded 2D triangle to 3D: (origin2, origin3, D (3×2))."""
    P = mesh.vertices[mesh.faces[face]]
    M2 = np.column_stack((U[1] - U[0], U[2] - U[0]))
    M3 = np.column_stack((P[1] - P[0], P[2] - P[0]))
    D = M3 @ np.linalg.inv(M2)
    return U[0], P[0], D


def _opposite_in_edge_frame(vflat, fflat, g: int, jg: int) -> tuple[float, float]:
    """Vertex C opposite edge jg (A→B) of face g as C = A + t (B − A) + h ⊥(B − A).

    Scale-free and intrinsic, so it places C in any unfolding of A and B; scalar
    arithmetic because it runs once per triangle transition.
    """
    ia, ib, ic = (fflat.item(3 * g + (jg + k) % 3) for k in range(3))
    ax, ay, az = vflat.item(3 * ia), vflat.item(3 * ia + 1), vflat.item(3 * ia + 2)
    ex, ey, ez = vflat.item(3 * ib) - ax, vflat.item(3 * ib + 1) - ay, vflat.item(3 * ib + 2) - az
    rx, ry, rz = vflat.item(3 * ic) - ax, vflat.item(3 * ic + 1) - ay, vflat.item(3 * ic + 2) - az
    l2 = ex * ex + ey * ey + ez * ez
    cx, cy, cz = ey * rz - ez * ry, ez * rx - ex * rz, ex * ry - ey * rx
    return (rx * ex + ry * ey + rz * ez) / l2, math.sqrt(cx * cx + cy * cy + cz * cz) / l2


def _bary2(U, x, y):
    """Barycentric coordinates of (x, y) in the 2D triangle U."""
    (ax, ay), (bx, by), (cx, cy) = U
    det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    l1 = ((x - ax) * (cy - ay) - (cx - ax) * (y - ay)) / det
    l2 = ((bx - ax) * (y - ay) - (x - ax) * (by - ay)) / det
    return 1.0 - l1 - l2, l1, l2


def trace_flat(mesh: SurfaceMesh, path: PlanarPath, start: SurfaceStart, sample_p,
               max_transitions: int | None = None) -> TraceResult:
    """Map ``path`` onto the polyhedron from ``start`` (Algorithm 1, exact).

    ``sample_p`` (ascending, mm) are the arc lengths where the result is sampled.
    The loop is capped at ``max_transitions`` triangle transitions.
    """
    sample_p = np.asarray(sample_p, dtype=float)
    L = path.total_length
    if max_transitions is None:
        max_transitions = int(100 * L / max(mesh.mean_edge_length, 1e-9)) + 10_000
    pieces = [_Piece(path, j) for j in range(path.n_pieces)]
    # Flat views with .item(): Python scalars without numpy's per-index overhead.
    neighbors, neighbor_edge = mesh.neighbors.ravel(), mesh.neighbor_edge.ravel()
    vflat = mesh.vertices.ravel()
    fflat = mesh.faces.ravel()

    f = start.face
    U = tuple(map(tuple, unfold_face(mesh, f, start.point, start.direction).tolist()))
    p_cur = 0.0
    j = 0
    node_p, node_face, node_bary = [0.0], [f], [_bary2(U, 0.0, 0.0)]
    out = {"p": [], "pts": [], "tan": [], "nrm": [], "face": []}
    k_sample = 0
    n_samples = len(sample_p)
    transitions = vertex_hits = 0
    status = OK

    def emit(f, U, p_hi):
        nonlocal k_sample
        if k_sample >= n_samples or sample_p[k_sample] > p_hi:
            return
        hi = np.searchsorted(sample_p, p_hi, side="right")
        if hi <= k_sample:
            return
        ps = sample_p[k_sample:hi]
        xy, th = path.position(ps), path.heading(ps)
        o2, o3, D = _face_map(mesh, f, np.array(U))
        t = np.column_stack((np.cos(th), np.sin(th))) @ D.T
        out["p"].append(ps)
        out["pts"].append(o3 + (xy - o2) @ D.T)
        out["tan"].append(t / np.linalg.norm(t, axis=1)[:, None])
        out["nrm"].append(np.repeat(mesh.face_normals[f][None], len(ps), axis=0))
        out["face"].append(np.full(len(ps), f))
        k_sample = hi

    while True:
        # First exit from the current face over the remaining pieces.
        hit = None
        while j < len(pieces):
            pc = pieces[j]
            hit = _first_exit(pc, max(p_cur - pc.p_start, 0.0), pc.length, U)
            if hit is not None:
                break
            j += 1
        if hit is None or pieces[j].p_start + hit[0] >= L:
            emit(f, U, L)
            x, y = path.position(L)
            node_p.append(L), node_face.append(f), node_bary.append(_bary2(U, x, y))
            break
        s, e = hit
        pc = pieces[j]
        p_hit = pc.p_start + s
        emit(f, U, p_hit)
        X = pc.xy(s)
        node_p.append(p_hit), node_face.append(f), node_bary.append(_bary2(U, *X))
        transitions += 1
        if transitions > max_transitions:
            status, p_cur = ITERATION_CAP, p_hit
            break

        a_loc, b_loc = e, (e + 1) % 3
        da = math.hypot(X[0] - U[a_loc][0], X[1] - U[a_loc][1])
        db = math.hypot(X[0] - U[b_loc][0], X[1] - U[b_loc][1])
        if min(da, db) < EPS_VERTEX_MM:
            # Vertex transition: straightest-geodesic rule, angles Θ/2 on both sides.
            iv = a_loc if da <= db else b_loc
            v = int(mesh.faces[f][iv])
            fan, why = _vertex_fan(mesh, v, f)
            if fan is None:
                status, p_cur = (NON_MANIFOLD if why == -2 else BOUNDARY), p_hit
                break
            faces_fan, corners = fan
            cum = np.concatenate(([0.0], np.cumsum(corners)))
            total = cum[-1]
            heading = float(pc.heading(s))
            first = (U[(iv + 1) % 3][0] - U[iv][0], U[(iv + 1) % 3][1] - U[iv][1])
            alpha_back = (heading + math.pi - math.atan2(first[1], first[0])) % (2 * math.pi)
            if alpha_back > corners[0]:  # numerical noise just outside the corner
                alpha_back = corners[0] if alpha_back - corners[0] < math.pi else 0.0
            a_out = (alpha_back + 0.5 * total) % total
            k = int(np.clip(np.searchsorted(cum, a_out, side="right") - 1, 0, len(faces_fan) - 1))
            f = faces_fan[k]
            Uv = _unfold_at_vertex(mesh, f, v, np.array(X), heading - (a_out - cum[k]))
            U = tuple(map(tuple, Uv.tolist()))
            vertex_hits += 1
        else:
            g = neighbors.item(3 * f + e)
            if g < 0:
                status, p_cur = (NON_MANIFOLD if g == -2 else BOUNDARY), p_hit
                break
            jg = neighbor_edge.item(3 * f + e)
            A, B = U[b_loc], U[a_loc]  # the shared edge runs the other way in g
            t, h = _opposite_in_edge_frame(vflat, fflat, g, jg)
            ex, ey = B[0] - A[0], B[1] - A[1]
            C = (A[0] + t * ex - h * ey, A[1] + t * ey + h * ex)
            Ug = [None, None, None]
            Ug[jg], Ug[(jg + 1) % 3], Ug[(jg + 2) % 3] = A, B, C
            U, f = tuple(Ug), g
        p_cur = p_hit

    if status != OK:
        emit(f, U, p_cur)
    end_p = L if status == OK else p_cur
    nb = np.array(node_bary)
    node_points = np.einsum("ij,ijk->ik", nb, mesh.vertices[mesh.faces[np.array(node_face)]])
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    return TraceResult(
        p=cat(out["p"], (0,)), points=cat(out["pts"], (0, 3)), tangents=cat(out["tan"], (0, 3)),
        normals=cat(out["nrm"], (0, 3)), faces=cat(out["face"], (0,)).astype(np.int64),
        node_p=np.array(node_p), node_points=node_points,
        faces_crossed=transitions, vertex_hits=vertex_hits, status=status, end_p=float(end_p))

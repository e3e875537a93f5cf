"""Contact of the part's surface with the compliant draping roll (τ_e of eq. (1), for ``tapeplan simulate``).

The roll is a cylinder of radius R and length L about T's y axis, its compliant layer a
Winkler foundation: wherever the part's surface lies inside the cylinder it is pushed back
radially with the pressure k_w·d + c_w·ḋ (d the depth below the roll's surface, ḋ its rate),
integrated over the part's triangles — not sampled at its vertices, so a face of two
triangles presses like the same face meshed finely.  The roll turns freely: the only
tangential force is the rolling resistance μ_r·F_n against the circumferential motion.
SI: m, N, s; T-frame coordinates inside the kernels.

The integral over a triangle (docs/method.md, "Contact"):

* A *fine* triangle (every edge within ``fine_edge_m``, twice the patch half-width a at the
  process force) inside the cylinder is integrated by its centroid with the curvature of d:
  for a quadratic d the integral over a triangle of area A and centroid c is
  A·d(c) + ½ tr(∇²d · M), M its second moment about c, and ∇²d = −ĉĉᵀ/r (ĉ the
  circumferential direction), so A·(d(c) − Σᵢ((vᵢ − c)·ĉ)²/24r).  One across the roll's
  surface is clipped at the exact points where its edges cross it and the pieces (1–3)
  integrated so; one across an end plane of the roll, or with its corners outside and an edge
  in, is clipped to the cylinder and the ends and integrated as one polygon by its centroid
  and second moment.  The error is d's departure from a quadratic over a triangle and the
  roll's surface between two crossings taken straight.
* A *coarse* triangle is integrated along chords across the roll's axis: in the face's plane
  the distance h of a chord from the axis and its axial position are affine in the chord's
  coordinate α, the depth along it is R − √(t² + h²); the α-range is split where the integrand
  has kinks (the middle vertex, where an edge crosses the roll's surface, the roll's ends) and
  each piece integrated by 3 × 3 Gauss–Legendre points, α across, t along the chord clipped
  exactly to the cylinder: a face of any size, the roll's surface curved in it or not.

The pressure is clamped at zero at each integration point (the layer only pushes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.path.roll_reach import contact_half_length_mm

#: A triangle whose edges are all within this many patch half-widths a (at the process force)
#: is integrated by clipping (fine), a larger one along chords (coarse): up to 2a its edges
#: cross the patch (2a wide), so the clipped polygon holds all of the pressed region in it.
FINE_EDGE_PATCHES = 2.0
#: Columns of a triangle table (``surface_triangles``): the corners (m, in O), the area (m²),
#: 1.0 if the triangle is integrated along chords, its centroid and the radius of the sphere
#: about it that holds the triangle (m: the broad phase's first test), and a lower bound of its
#: distance from the roll when it was chosen (m; −inf in a fresh table: always integrated).
TRIANGLE_COLUMNS = 16
GAP_COLUMN = 15
#: Gauss–Legendre points and weights on [−1, 1] (the chords of a coarse triangle).
_GAUSS_X = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
_GAUSS_W = np.array([5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0])
#: Scratch a contact evaluation needs (``contact_scratch``): two polygons of up to 16 corners
#: (the clipped fine triangle); up to 16 breaks of a coarse triangle's α-range, a triangle's 9
#: coordinates in T and the 6 of the wrench in T.
_POLY_ROWS = 16
_WORK = 16 + 9 + 6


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
    return RollContact(radius=r.radius_m, length=r.length_m,
                       stiffness=r.layer_stiffness_n_per_m3, damping=r.layer_damping_ns_per_m3,
                       rolling_resistance=r.rolling_resistance)


def surface_triangles(vertices_m: np.ndarray, faces: np.ndarray, fine_edge_m: float) -> np.ndarray:
    """The triangle table the contact integrates (``TRIANGLE_COLUMNS`` columns): each face's
    corners (m), its area (m²), 1.0 where an edge is longer than ``fine_edge_m`` (coarse), its
    centroid and bounding radius about it (m), and −inf for its distance from the roll."""
    tri = np.asarray(vertices_m, dtype=float)[np.asarray(faces, dtype=np.int64).reshape(-1, 3)].reshape(-1, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    centroid = tri.mean(axis=1)
    bound = np.linalg.norm(tri - centroid[:, None], axis=2).max(axis=1)
    return np.ascontiguousarray(np.column_stack((tri.reshape(-1, 9), area, (longest > fine_edge_m).astype(float),
                                                 centroid, bound, np.full(len(tri), -np.inf))))


def part_triangles(cell, mesh: SurfaceMesh) -> np.ndarray:
    """``surface_triangles`` of the part's mesh (mm) for the cell's roll and process force."""
    fine_edge_mm = FINE_EDGE_PATCHES * contact_half_length_mm(cell.roll, cell.process.normal_force_n)
    return surface_triangles(mesh.vertices / 1000.0, mesh.faces, fine_edge_mm / 1000.0)


def contact_scratch() -> tuple[np.ndarray, np.ndarray]:
    """The buffers ``contact_in_o_into`` works in: (32 × 3) polygon corners and a work vector."""
    return np.empty((2 * _POLY_ROWS, 3)), np.empty(_WORK)


# -- the integrand ---------------------------------------------------------------------------
# The kernels pass coordinates as scalars and return their sums as tuples (f_x, f_z, m_x, m_z
# about T's origin, F_n, Σ u_x·p·A, Σ u_z·p·A): through arrays the compiler reloads every
# operand after each store (they might alias), which made a triangle ~3× dearer.  f has no y
# part and a radial push no moment about the roll's axis.  ``motion`` is (v_x, v_z, ω_x, ω_y,
# ω_z): a point x (T) of the part moves in the cross-section with u_x = v_x + ω_y x_z − ω_z x_y,
# u_z = v_z + ω_x x_y − ω_y x_x.

_NONE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, inline="always")
def _plus(s, r):
    return s[0] + r[0], s[1] + r[1], s[2] + r[2], s[3] + r[3], s[4] + r[4], s[5] + r[5], s[6] + r[6]


@njit(cache=True, inline="always")
def _push(x0, x1, x2, inv_r, d, weight, motion, k, c):
    """The layer's push at a point x (T) of the part, 1/r from the axis, at depth d (m), over
    ``weight`` (m²): radial, (k·d + c·ḋ)·weight, ḋ = −n·u; nothing where that is ≤ 0 (the
    layer only pushes)."""
    n0, n2 = x0 * inv_r, x2 * inv_r
    u0 = motion[0] + motion[3] * x2 - motion[4] * x1
    u2 = motion[1] + motion[2] * x1 - motion[3] * x0
    pa = (k * d - c * (n0 * u0 + n2 * u2)) * weight
    if pa <= 0.0:
        return _NONE
    f0, f2 = pa * n0, pa * n2
    return f0, f2, x1 * f2, -x1 * f0, pa, u0 * pa, u2 * pa


@njit(cache=True, inline="always")
def _by_centroid(a0, a1, a2, b0, b1, b2, c0, c1, c2, area, radius, motion, k, c):
    """A triangle (T, ``area`` m²) inside the cylinder, by its centroid with d's curvature
    (module doc)."""
    g0, g1, g2 = (a0 + b0 + c0) * (1.0 / 3.0), (a1 + b1 + c1) * (1.0 / 3.0), (a2 + b2 + c2) * (1.0 / 3.0)
    r2 = g0 * g0 + g2 * g2
    if r2 == 0.0:
        return _NONE
    # r·(vᵢ − g)·ĉ with ĉ = (g_z, −g_x)/r: g's own part cancels
    sa, sb, sc = a0 * g2 - a2 * g0, b0 * g2 - b2 * g0, c0 * g2 - c2 * g0
    inv = 1.0 / math.sqrt(r2)
    d = radius - r2 * inv - (sa * sa + sb * sb + sc * sc) * (inv * inv * inv) * (1.0 / 24.0)
    return _push(g0, g1, g2, inv, d, area, motion, k, c)


@njit(cache=True, inline="always")
def _put(poly, n, x0, x1, x2):
    poly[n, 0], poly[n, 1], poly[n, 2] = x0, x1, x2
    return n + 1


@njit(cache=True, inline="always")
def _line_meets(p0, p2, q0, q2, R2):
    """The line p + λ(q − p) against the roll's surface in the cross-section (x, z): A, B and
    the discriminant of Aλ² + 2Bλ + C = 0, C = |p|² − R²."""
    e0, e2 = q0 - p0, q2 - p2
    A = e0 * e0 + e2 * e2
    B = p0 * e0 + p2 * e2
    return A, B, B * B - A * (p0 * p0 + p2 * p2 - R2)


@njit(cache=True, inline="always")
def _crossing(p0, p1, p2, q0, q1, q2, R2, leaving):
    """Where the edge p → q from inside the cylinder (``leaving``) or from outside into it
    crosses the roll's surface, exactly."""
    A, B, disc = _line_meets(p0, p2, q0, q2, R2)
    sq = math.sqrt(max(disc, 0.0))
    lam = ((-B + sq) if leaving else (-B - sq)) / A
    return p0 + lam * (q0 - p0), p1 + lam * (q1 - p1), p2 + lam * (q2 - p2)


@njit(cache=True, inline="always")
def _dips(p0, p2, q0, q2, R2):
    """Whether the edge p → q, both ends outside the cylinder, enters it: its line's point
    closest to the axis lies between them and inside."""
    A, B, disc = _line_meets(p0, p2, q0, q2, R2)
    return A > 0.0 and 0.0 < -B < A and disc > 0.0


@njit(cache=True, inline="always")
def _edge_in_cylinder(p0, p1, p2, q0, q1, q2, R2):
    """Sutherland–Hodgman's step for the edge p → q against the cylinder (convex): whether p is
    inside, how many points where the edge crosses the roll's surface follow it (0–2: an edge
    from outside to outside may enter and leave) and those points."""
    p_in = p0 * p0 + p2 * p2 < R2
    q_in = q0 * q0 + q2 * q2 < R2
    if p_in and q_in:
        return True, 0, p0, p1, p2, p0, p1, p2
    if p_in:
        x0, x1, x2 = _crossing(p0, p1, p2, q0, q1, q2, R2, True)
        return True, 1, x0, x1, x2, p0, p1, p2
    if q_in:
        x0, x1, x2 = _crossing(p0, p1, p2, q0, q1, q2, R2, False)
        return False, 1, x0, x1, x2, p0, p1, p2
    if not _dips(p0, p2, q0, q2, R2):
        return False, 0, p0, p1, p2, p0, p1, p2
    x0, x1, x2 = _crossing(p0, p1, p2, q0, q1, q2, R2, False)
    y0, y1, y2 = _crossing(p0, p1, p2, q0, q1, q2, R2, True)
    return False, 2, x0, x1, x2, y0, y1, y2


@njit(cache=True, inline="always")
def _fan(fan, x0, x1, x2, N0, N1, N2):
    """Adds the next corner x of a convex polygon to ``fan`` = (n, its first corner a, its last
    corner, the area and the moments about a of the pieces (a, last, x) so far: A, ∫(x − a),
    ∫ over the cross-section components (xx, xz, zz) of (x − a)(x − a)ᵀ).  A piece's area
    is ½ |(e × f)·N| (N the triangle's normal over twice its area); ∫_T x xᵀ = A/12 (Σ vᵢvᵢᵀ
    + 9 c cᵀ) for a triangle of corners vᵢ and centroid c."""
    n, a0, a1, a2, b0, b1, b2, A, m0, m1, m2, sxx, sxz, szz = fan
    if n == 0:
        return 1, x0, x1, x2, x0, x1, x2, A, m0, m1, m2, sxx, sxz, szz
    if n >= 2:
        f0, f1, f2 = b0 - a0, b1 - a1, b2 - a2
        g0, g1, g2 = x0 - a0, x1 - a1, x2 - a2
        piece = 0.5 * abs((f1 * g2 - f2 * g1) * N0 + (f2 * g0 - f0 * g2) * N1 + (f0 * g1 - f1 * g0) * N2)
        c0, c1, c2 = (f0 + g0) * (1.0 / 3.0), (f1 + g1) * (1.0 / 3.0), (f2 + g2) * (1.0 / 3.0)
        w = piece * (1.0 / 12.0)
        A += piece
        m0, m1, m2 = m0 + piece * c0, m1 + piece * c1, m2 + piece * c2
        sxx += w * (f0 * f0 + g0 * g0 + 9.0 * c0 * c0)
        sxz += w * (f0 * f2 + g0 * g2 + 9.0 * c0 * c2)
        szz += w * (f2 * f2 + g2 * g2 + 9.0 * c2 * c2)
    return n + 1, a0, a1, a2, x0, x1, x2, A, m0, m1, m2, sxx, sxz, szz


@njit(cache=True, inline="always")
def _polygon_push(fan, radius, motion, k, c):
    """The polygon ``_fan`` gathered (inside the cylinder), by its centroid with d's curvature:
    A·d(c) − ĉᵀMĉ/2r, M its second moment about the centroid c (module doc)."""
    n, a0, a1, a2, _, _, _, A, m0, m1, m2, sxx, sxz, szz = fan
    if n < 3 or not A > 0.0:
        return _NONE
    inv_a = 1.0 / A
    d0, d1, d2 = m0 * inv_a, m1 * inv_a, m2 * inv_a        # the centroid from a
    g0, g1, g2 = a0 + d0, a1 + d1, a2 + d2
    r2 = g0 * g0 + g2 * g2
    if r2 == 0.0:
        return _NONE
    mxx, mxz, mzz = sxx - A * d0 * d0, sxz - A * d0 * d2, szz - A * d2 * d2
    inv = 1.0 / math.sqrt(r2)
    # ĉ = (g_z, −g_x)/r: r²·ĉᵀMĉ
    q = mxx * g2 * g2 - 2.0 * mxz * g0 * g2 + mzz * g0 * g0
    d = radius - r2 * inv - 0.5 * q * (inv * inv * inv) * inv_a
    return _push(g0, g1, g2, inv, d, A, motion, k, c)


_NO_FAN = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True)
def _clip_to_length(poly, n, half_length, sign):
    """The polygon ``poly[:n]`` clipped to sign·x_y ≤ half_length, in place (rows from
    ``_POLY_ROWS`` on hold the result first); returns its size."""
    m = _POLY_ROWS
    for i in range(n):
        j = i + 1 if i < n - 1 else 0
        si, sj = half_length - sign * poly[i, 1], half_length - sign * poly[j, 1]
        if si >= 0.0:
            m = _put(poly, m, poly[i, 0], poly[i, 1], poly[i, 2])
        if (si >= 0.0) != (sj >= 0.0):
            lam = si / (si - sj)
            m = _put(poly, m, poly[i, 0] + lam * (poly[j, 0] - poly[i, 0]), poly[i, 1] + lam * (poly[j, 1] - poly[i, 1]),
                     poly[i, 2] + lam * (poly[j, 2] - poly[i, 2]))
    m -= _POLY_ROWS
    for i in range(m):
        poly[i, 0], poly[i, 1], poly[i, 2] = poly[_POLY_ROWS + i, 0], poly[_POLY_ROWS + i, 1], poly[_POLY_ROWS + i, 2]
    return m


@njit(cache=True)
def _clipped(X, area, radius, half_length, motion, k, c, poly):
    """A fine triangle X (9, T) across an end plane of the roll or with its corners outside
    the cylinder and an edge in it: clipped to the cylinder, then to the ends (in ``poly``),
    the polygon by its centroid and second moment (``_fan``, ``_polygon_push``)."""
    R2 = radius * radius
    n = 0
    for i in range(3):
        j = i + 1 if i < 2 else 0
        p0, p1, p2, q0, q1, q2 = X[3 * i], X[3 * i + 1], X[3 * i + 2], X[3 * j], X[3 * j + 1], X[3 * j + 2]
        p_in, m, x0, x1, x2, y0, y1, y2 = _edge_in_cylinder(p0, p1, p2, q0, q1, q2, R2)
        if p_in:
            n = _put(poly, n, p0, p1, p2)
        if m >= 1:
            n = _put(poly, n, x0, x1, x2)
        if m == 2:
            n = _put(poly, n, y0, y1, y2)
    for sign in (1.0, -1.0):
        if n >= 3:
            n = _clip_to_length(poly, n, half_length, sign)
    e10, e11, e12 = X[3] - X[0], X[4] - X[1], X[5] - X[2]
    e20, e21, e22 = X[6] - X[0], X[7] - X[1], X[8] - X[2]
    s = 0.5 / area
    N0, N1, N2 = (e11 * e22 - e12 * e21) * s, (e12 * e20 - e10 * e22) * s, (e10 * e21 - e11 * e20) * s
    fan = _NO_FAN
    for i in range(n):
        fan = _fan(fan, poly[i, 0], poly[i, 1], poly[i, 2], N0, N1, N2)
    return _polygon_push(fan, radius, motion, k, c)


@njit(cache=True, inline="always")
def _piece(p0, p1, p2, q0, q1, q2, r0, r1, r2, N0, N1, N2, radius, motion, k, c):
    """A piece (p, q, r) of a clipped triangle by its centroid; its area ½ |(q − p) × (r − p)·N|,
    N the triangle's unit normal."""
    f0, f1, f2 = q0 - p0, q1 - p1, q2 - p2
    g0, g1, g2 = r0 - p0, r1 - p1, r2 - p2
    area = 0.5 * abs((f1 * g2 - f2 * g1) * N0 + (f2 * g0 - f0 * g2) * N1 + (f0 * g1 - f1 * g0) * N2)
    return _by_centroid(p0, p1, p2, q0, q1, q2, r0, r1, r2, area, radius, motion, k, c)


@njit(cache=True)
def _one_inside(a0, a1, a2, b0, b1, b2, c0, c1, c2, N0, N1, N2, radius, motion, k, c):
    """Corner a inside the cylinder, b and c outside: the triangle (a, a→b's exit, c→a's entry),
    or the pentagon with the two points where b→c dips into the cylinder."""
    R2 = radius * radius
    x0, x1, x2 = _crossing(a0, a1, a2, b0, b1, b2, R2, True)
    y0, y1, y2 = _crossing(c0, c1, c2, a0, a1, a2, R2, False)
    if not _dips(b0, b2, c0, c2, R2):
        return _piece(a0, a1, a2, x0, x1, x2, y0, y1, y2, N0, N1, N2, radius, motion, k, c)
    u0, u1, u2 = _crossing(b0, b1, b2, c0, c1, c2, R2, False)
    v0, v1, v2 = _crossing(b0, b1, b2, c0, c1, c2, R2, True)
    return _plus(_plus(_piece(a0, a1, a2, x0, x1, x2, u0, u1, u2, N0, N1, N2, radius, motion, k, c),
                       _piece(a0, a1, a2, u0, u1, u2, v0, v1, v2, N0, N1, N2, radius, motion, k, c)),
                 _piece(a0, a1, a2, v0, v1, v2, y0, y1, y2, N0, N1, N2, radius, motion, k, c))


@njit(cache=True)
def _two_inside(a0, a1, a2, b0, b1, b2, c0, c1, c2, N0, N1, N2, radius, motion, k, c):
    """Corners a and b inside the cylinder, c outside: the quadrilateral (a, b, b→c's exit,
    c→a's entry) in two pieces."""
    R2 = radius * radius
    x0, x1, x2 = _crossing(b0, b1, b2, c0, c1, c2, R2, True)
    y0, y1, y2 = _crossing(c0, c1, c2, a0, a1, a2, R2, False)
    return _plus(_piece(a0, a1, a2, b0, b1, b2, x0, x1, x2, N0, N1, N2, radius, motion, k, c),
                 _piece(a0, a1, a2, x0, x1, x2, y0, y1, y2, N0, N1, N2, radius, motion, k, c))


@njit(cache=True, inline="always")
def _fine_triangle(a0, a1, a2, b0, b1, b2, c0, c1, c2, a_in, b_in, c_in, area, radius, motion, k, c):
    """A fine triangle (T, ``area`` m²) between the roll's ends with one to three corners inside
    the cylinder (``a_in`` …): inside → by its centroid; across the roll's surface → clipped
    at the exact crossings, each piece by its centroid (module doc)."""
    if a_in and b_in and c_in:  # inside (the cylinder is convex)
        return _by_centroid(a0, a1, a2, b0, b1, b2, c0, c1, c2, area, radius, motion, k, c)
    e10, e11, e12 = b0 - a0, b1 - a1, b2 - a2
    e20, e21, e22 = c0 - a0, c1 - a1, c2 - a2
    s = 0.5 / area
    N0, N1, N2 = (e11 * e22 - e12 * e21) * s, (e12 * e20 - e10 * e22) * s, (e10 * e21 - e11 * e20) * s
    # turned so that the odd corner comes first (the turn keeps the orientation, so N), then one
    # call of each kind.  _one_inside and _two_inside are functions of their own, not inlined:
    # six inlined copies of their pieces made this kernel a minute of numba's cold start, for
    # no gain in speed (a crossing triangle's call is a few ns of its clipping)
    two = a_in + b_in + c_in == 2
    if two:
        turns = 1 if not a_in else (2 if not b_in else 0)
    else:
        turns = 0 if a_in else (1 if b_in else 2)
    if turns == 1:
        a0, a1, a2, b0, b1, b2, c0, c1, c2 = b0, b1, b2, c0, c1, c2, a0, a1, a2
    elif turns == 2:
        a0, a1, a2, b0, b1, b2, c0, c1, c2 = c0, c1, c2, a0, a1, a2, b0, b1, b2
    if two:
        return _two_inside(a0, a1, a2, b0, b1, b2, c0, c1, c2, N0, N1, N2, radius, motion, k, c)
    return _one_inside(a0, a1, a2, b0, b1, b2, c0, c1, c2, N0, N1, N2, radius, motion, k, c)


@njit(cache=True, inline="always")
def _edge_t(ai, ti, aj, tj, a):
    """t of the edge (ai, ti)–(aj, tj) at α = a."""
    if aj == ai:
        return ti
    return ti + (tj - ti) * (a - ai) / (aj - ai)


@njit(cache=True)
def _coarse_triangle(X, radius, half_length, motion, k, c, brk):
    """A coarse triangle X (9: its corners in T) along chords across the roll's axis (module
    doc); ``brk`` (16) scratch.

    In the face's plane (unit normal n): w = ŷ × n/|ŷ × n| runs across the axis at a constant
    x_y, u = n × w; a point's α = x·u, t = x·w, and h = x·N (N = (n_x, 0, n_z)/|…| the face's
    normal in the cross-section) its chord's distance from the axis: h = h'α + h_c and x_y =
    y'α + y_c are affine in α alone, and r² = t² + h².  dA = dα dt."""
    e10, e11, e12 = X[3] - X[0], X[4] - X[1], X[5] - X[2]
    e20, e21, e22 = X[6] - X[0], X[7] - X[1], X[8] - X[2]
    m0, m1, m2 = e11 * e22 - e12 * e21, e12 * e20 - e10 * e22, e10 * e21 - e11 * e20
    norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    if norm == 0.0:
        return _NONE
    n0, n1, n2 = m0 / norm, m1 / norm, m2 / norm
    s = math.sqrt(n0 * n0 + n2 * n2)
    N0, N2 = (n0 / s, n2 / s) if s > 1e-12 else (1.0, 0.0)   # (a face across the axis: any N)
    W0, W2 = N2, -N0
    u0, u1, u2 = n1 * W2, n2 * W0 - n0 * W2, -n1 * W0
    hp, yp = u0 * N0 + u2 * N2, u1
    a0, a1, a2 = X[0] * u0 + X[1] * u1 + X[2] * u2, X[3] * u0 + X[4] * u1 + X[5] * u2, X[6] * u0 + X[7] * u1 + X[8] * u2
    t0, t1, t2 = X[0] * W0 + X[2] * W2, X[3] * W0 + X[5] * W2, X[6] * W0 + X[8] * W2
    hc = ((X[0] * N0 + X[2] * N2 - hp * a0) + (X[3] * N0 + X[5] * N2 - hp * a1) + (X[6] * N0 + X[8] * N2 - hp * a2)) / 3
    yc = ((X[1] - yp * a0) + (X[4] - yp * a1) + (X[7] - yp * a2)) / 3
    if a0 > a1:
        a0, a1, t0, t1 = a1, a0, t1, t0
    if a1 > a2:
        a1, a2, t1, t2 = a2, a1, t2, t1
    if a0 > a1:
        a0, a1, t0, t1 = a1, a0, t1, t0
    # the α-range within the roll's length and where the chord's line meets the cylinder
    lo, hi = a0, a2
    if abs(yp) > 1e-12:
        p, q = (-half_length - yc) / yp, (half_length - yc) / yp
        lo, hi = max(lo, min(p, q)), min(hi, max(p, q))
    elif abs(yc) > half_length:
        return _NONE
    if abs(hp) > 1e-12:
        p, q = (-radius - hc) / hp, (radius - hc) / hp
        lo, hi = max(lo, min(p, q)), min(hi, max(p, q))
    elif abs(hc) >= radius:
        return _NONE
    if not lo < hi:
        return _NONE
    R2 = radius * radius
    brk[0], brk[1], nb = lo, hi, 2
    if lo < a1 < hi:
        brk[nb] = a1
        nb += 1
    for e in range(3):  # where an edge's line crosses the roll's surface: (mα + q)² + (h'α + h_c)² = R²
        ai, ti, aj, tj = (a0, t0, a1, t1) if e == 0 else ((a1, t1, a2, t2) if e == 1 else (a0, t0, a2, t2))
        if not aj > ai:
            continue
        m = (tj - ti) / (aj - ai)
        q = ti - m * ai
        A, B, C = m * m + hp * hp, m * q + hp * hc, q * q + hc * hc - R2
        disc = B * B - A * C
        if A == 0.0 or disc <= 0.0:
            continue
        sq = math.sqrt(disc)
        for root in ((-B - sq) / A, (-B + sq) / A):
            if lo < root < hi and ai < root < aj:
                brk[nb] = root
                nb += 1
    for i in range(1, nb):  # insertion sort of the breaks
        v, j = brk[i], i - 1
        while j >= 0 and brk[j] > v:
            brk[j + 1] = brk[j]
            j -= 1
        brk[j + 1] = v
    total = _NONE
    for piece in range(nb - 1):
        mid, half = 0.5 * (brk[piece] + brk[piece + 1]), 0.5 * (brk[piece + 1] - brk[piece])
        if not half > 0.0:
            continue
        for g in range(3):
            a = mid + half * _GAUSS_X[g]
            h = hp * a + hc
            b2 = R2 - h * h
            if b2 <= 0.0:
                continue
            b = math.sqrt(b2)
            t_long = _edge_t(a0, t0, a2, t2, a)
            t_short = _edge_t(a0, t0, a1, t1, a) if a < a1 else _edge_t(a1, t1, a2, t2, a)
            c_lo, c_hi = max(min(t_long, t_short), -b), min(max(t_long, t_short), b)
            if not c_lo < c_hi:
                continue
            x1 = yp * a + yc
            t_mid, t_half = 0.5 * (c_lo + c_hi), 0.5 * (c_hi - c_lo)
            for gi in range(3):
                t = t_mid + t_half * _GAUSS_X[gi]
                x0, x2 = t * W0 + h * N0, t * W2 + h * N2
                r = math.sqrt(x0 * x0 + x2 * x2)
                if r > 0.0:
                    total = _plus(total, _push(x0, x1, x2, 1.0 / r, max(radius - r, 0.0),
                                               half * _GAUSS_W[g] * t_half * _GAUSS_W[gi], motion, k, c))
    return total


@njit(cache=True)
def _wrench(tris, R, v_lin, omega, radius, half_length, k, c, mu, moved, poly, brk, X, out):
    """Force and torque (about T's origin) on the part, in T coordinates, to ``out`` (6);
    returns F_n and the number of triangles that push.

    ``tris`` (n, ``TRIANGLE_COLUMNS``) in the part's frame; R (3×3), v_lin[:3]: the part's pose
    in T (x_T = R p + v_lin[:3]); a point x (in T) of the part moves with v_lin[3:] + ω × x.
    A triangle whose distance from the roll, when it was chosen, exceeds ``moved`` (m, the
    most the part can have come closer since) cannot touch it and is passed over.  ``poly``
    (32 × 3), ``brk`` (16), ``X`` (9) scratch."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], \
        R[2, 1], R[2, 2]
    t0, t1, t2 = v_lin[0], v_lin[1], v_lin[2]
    motion = (v_lin[3], v_lin[5], omega[0], omega[1], omega[2])
    R2 = radius * radius
    total = _NONE
    n_contact = 0
    for f in range(tris.shape[0]):
        if tris[f, GAP_COLUMN] > moved:
            continue
        p0, p1, p2, q0, q1, q2 = tris[f, 0], tris[f, 1], tris[f, 2], tris[f, 3], tris[f, 4], tris[f, 5]
        s0, s1, s2, area, coarse = tris[f, 6], tris[f, 7], tris[f, 8], tris[f, 9], tris[f, 10] > 0.5
        a0, a1, a2 = r00 * p0 + r01 * p1 + r02 * p2 + t0, r10 * p0 + r11 * p1 + r12 * p2 + t1, \
            r20 * p0 + r21 * p1 + r22 * p2 + t2
        b0, b1, b2 = r00 * q0 + r01 * q1 + r02 * q2 + t0, r10 * q0 + r11 * q1 + r12 * q2 + t1, \
            r20 * q0 + r21 * q1 + r22 * q2 + t2
        c0, c1, c2 = r00 * s0 + r01 * s1 + r02 * s2 + t0, r10 * s0 + r11 * s1 + r12 * s2 + t1, \
            r20 * s0 + r21 * s1 + r22 * s2 + t2
        top, bottom = max(a1, b1, c1), min(a1, b1, c1)
        if bottom > half_length or top < -half_length:  # beyond the roll's ends
            continue
        a_in, b_in, c_in = a0 * a0 + a2 * a2 < R2, b0 * b0 + b2 * b2 < R2, c0 * c0 + c2 * c2 < R2
        any_in = a_in or b_in or c_in
        if not coarse and not any_in and not _dips(a0, a2, b0, b2, R2) and not _dips(b0, b2, c0, c2, R2) \
                and not _dips(c0, c2, a0, a2, R2):
            continue  # (outside the cylinder)
        if not coarse and any_in and top <= half_length and bottom >= -half_length:
            push = _fine_triangle(a0, a1, a2, b0, b1, b2, c0, c1, c2, a_in, b_in, c_in, area, radius, motion, k, c)
        else:
            X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7], X[8] = a0, a1, a2, b0, b1, b2, c0, c1, c2
            if coarse:
                push = _coarse_triangle(X, radius, half_length, motion, k, c, brk)
            else:
                push = _clipped(X, area, radius, half_length, motion, k, c, poly)
        if push[4] > 0.0:
            total = _plus(total, push)
            n_contact += 1
    fx, fz, normal_total = total[0], total[1], total[4]
    if mu > 0.0 and normal_total > 0.0:
        # rolling resistance at the pressure centroid, against its circumferential velocity:
        # Σ p·A (ŷ × n) = (f_z, 0, −f_x)
        norm = math.sqrt(fx * fx + fz * fz)
        if norm > 0.0:
            e0, e2 = fz / norm, -fx / norm
            vt = (total[5] * e0 + total[6] * e2) / normal_total
            if abs(vt) > 1e-9:
                s = -np.sign(vt) * mu * normal_total
                fx += s * e0
                fz += s * e2
    out[0], out[1], out[2] = fx, 0.0, fz
    out[3], out[4], out[5] = total[2], 0.0, total[3]
    return normal_total, n_contact


@njit(cache=True)
def contact_in_o_into(tris, T_ot, v_o, omega_o, radius, half_length, k, c, mu, moved, R_to, lin, w_t, poly, work,
                      wrench):
    """``contact_wrench``'s kernel (the simulation's step calls it with its own buffers): the
    Winkler roll's wrench on the triangles ``tris`` (``surface_triangles``, m in O), the part
    moving with ``v_o``, ``omega_o`` (in O), the roll (``radius``, ``half_length`` m,
    stiffness ``k`` N/m³, damping ``c``, rolling resistance ``mu``) placed by ``T_ot``: the
    wrench (f, m in O about O's origin) to ``wrench`` (6); returns F_n and the number of
    triangles that push.  Triangles farther from the roll than ``moved`` (m) when they were
    chosen (their ``GAP_COLUMN``) are passed over.  ``R_to`` (3×3), ``lin`` (6), ``w_t`` (3) are scratch: the O → T
    rotation, the part's position and velocity in T (``_wrench``'s v_lin) and its angular
    velocity in T; ``poly`` and ``work`` as ``contact_scratch`` gives them."""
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
    w_tt = work[_POLY_ROWS + 9:_POLY_ROWS + 15]
    fn, n = _wrench(tris, R_to, lin, w_t, radius, half_length, k, c, mu, moved, poly, work[:_POLY_ROWS],
                    work[_POLY_ROWS:_POLY_ROWS + 9], w_tt)
    f0, f1, f2 = w_tt[0], w_tt[1], w_tt[2]
    m0 = w_tt[3] - (t1 * f2 - t2 * f1)   # about O's origin: m_t − t × f
    m1 = w_tt[4] - (t2 * f0 - t0 * f2)
    m2 = w_tt[5] - (t0 * f1 - t1 * f0)
    for a in range(3):                      # back to O: R_toᵀ f, R_toᵀ m
        wrench[a] = (0.0 + R_to[0, a] * f0 + R_to[1, a] * f1) + R_to[2, a] * f2
        wrench[3 + a] = (0.0 + R_to[0, a] * m0 + R_to[1, a] * m1) + R_to[2, a] * m2
    return fn, n


def contact_wrench(contact: RollContact, triangles_o: np.ndarray, T_ot: np.ndarray, v_o: np.ndarray,
                   omega_o: np.ndarray):
    """The roll's wrench on the part in O coordinates about O's origin (f, m in N, N·m), F_n (N)
    and the number of triangles that push.

    ``triangles_o`` a triangle table (``surface_triangles``, m); ``T_ot`` the pose of T in O;
    ``v_o``, ``omega_o`` the part's velocity (of O's origin) and angular velocity, in O.
    """
    wrench = np.empty(6)
    poly, work = contact_scratch()
    fn, n = contact_in_o_into(np.ascontiguousarray(triangles_o, dtype=float).reshape(-1, TRIANGLE_COLUMNS),
                              np.ascontiguousarray(T_ot, dtype=float), np.ascontiguousarray(v_o, dtype=float),
                              np.ascontiguousarray(omega_o, dtype=float), contact.radius, 0.5 * contact.length,
                              contact.stiffness, contact.damping, contact.rolling_resistance, np.inf, np.empty((3, 3)),
                              np.empty(6), np.empty(3), poly, work, wrench)
    return wrench[:3], wrench[3:], float(fn), int(n)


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


# -- which triangles the contact sums over -----------------------------------------------------

@dataclass(frozen=True)
class TriangleGrid:
    """A triangle table's triangles bucketed in a uniform grid of cubes (for ``near_roll_in_grid``):
    each in every cell its bounding box overlaps.

    Cell (i, j, l) spans ``origin + cell_m·(i, j, l)`` … ``+ cell_m``; its triangles are
    ``order[starts[c] : starts[c + 1]]`` with c = (i·dims[1] + j)·dims[2] + l, and ``spheres``
    holds their bounding spheres in the same order: the first test reads them in sequence, not
    the table's rows at random (a refresh every 8 ms finds them out of the caches)."""

    order: np.ndarray    # (m,) int64, triangle indices by cell
    spheres: np.ndarray  # (m, 4): their centroids and bounding radii (m)
    starts: np.ndarray   # (n_cells + 1,) int64
    origin: np.ndarray   # (3,) m
    cell_m: float
    dims: np.ndarray     # (3,) int64


@njit(cache=True)
def _grid_cells(tris, origin, cell_m, dims, count_only, starts, order):
    """Counts (``count_only``) or lists each triangle in the cells its bounding box overlaps."""
    for f in range(tris.shape[0]):
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a in range(3):
            v_lo = min(tris[f, a], tris[f, 3 + a], tris[f, 6 + a])
            v_hi = max(tris[f, a], tris[f, 3 + a], tris[f, 6 + a])
            lo[a] = min(max(int(np.floor((v_lo - origin[a]) / cell_m)), 0), dims[a] - 1)
            hi[a] = min(max(int(np.floor((v_hi - origin[a]) / cell_m)), 0), dims[a] - 1)
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                for l in range(lo[2], hi[2] + 1):
                    c = (i * dims[1] + j) * dims[2] + l
                    if count_only:
                        starts[c + 1] += 1
                    else:
                        order[starts[c]] = f
                        starts[c] += 1


def triangle_grid(triangles_o: np.ndarray, cell_m: float) -> TriangleGrid:
    """Bucket the triangles of a triangle table (m) in cubes of edge ``cell_m``."""
    tris = np.ascontiguousarray(triangles_o, dtype=float).reshape(-1, TRIANGLE_COLUMNS)
    corners = tris[:, :9].reshape(-1, 3)
    origin = corners.min(axis=0) if len(corners) else np.zeros(3)
    top = corners.max(axis=0) if len(corners) else np.zeros(3)
    dims = (np.floor((top - origin) / cell_m).astype(np.int64) + 1)
    n_cells = int(np.prod(dims))
    starts = np.zeros(n_cells + 1, dtype=np.int64)
    _grid_cells(tris, origin, float(cell_m), dims, True, starts, np.empty(0, dtype=np.int64))
    starts = np.cumsum(starts)
    order = np.empty(int(starts[-1]), dtype=np.int64)
    fill = starts[:-1].copy()
    _grid_cells(tris, origin, float(cell_m), dims, False, fill, order)
    return TriangleGrid(order=order, spheres=np.ascontiguousarray(tris[order, 11:15]), starts=starts, origin=origin,
                        cell_m=float(cell_m), dims=dims)


@njit(cache=True, inline="always")
def _segment_distance2(p0, p1, q0, q1):
    """Squared distance of the origin from the segment p–q (2-D)."""
    e0, e1 = q0 - p0, q1 - p1
    ee = e0 * e0 + e1 * e1
    lam = 0.0 if ee == 0.0 else min(max(-(p0 * e0 + p1 * e1) / ee, 0.0), 1.0)
    x0, x1 = p0 + lam * e0, p1 + lam * e1
    return x0 * x0 + x1 * x1


@njit(cache=True, inline="always")
def _pose(T_ot):
    """T_OT's rotation and translation as scalars (the broad phase's loops keep them in registers)."""
    return (T_ot[0, 0], T_ot[0, 1], T_ot[0, 2], T_ot[1, 0], T_ot[1, 1], T_ot[1, 2], T_ot[2, 0], T_ot[2, 1], T_ot[2, 2],
            T_ot[0, 3], T_ot[1, 3], T_ot[2, 3])


@njit(cache=True, inline="always")
def _in_t(p, x, y, z):
    """The point (x, y, z) (m, in O) in T coordinates, T placed by ``p`` = ``_pose(T_ot)``."""
    d0, d1, d2 = x - p[9], y - p[10], z - p[11]
    return d0 * p[0] + d1 * p[3] + d2 * p[6], d0 * p[1] + d1 * p[4] + d2 * p[7], d0 * p[2] + d1 * p[5] + d2 * p[8]


@njit(cache=True, inline="always")
def _row(tris, f):
    """Triangle f's corners, centroid and bounding radius as a tuple: an array passed into a
    function costs a reference count (two atomic operations) a call."""
    return (tris[f, 0], tris[f, 1], tris[f, 2], tris[f, 3], tris[f, 4], tris[f, 5], tris[f, 6], tris[f, 7],
            tris[f, 8], tris[f, 11], tris[f, 12], tris[f, 13], tris[f, 14])


@njit(cache=True, inline="always")
def _gap_to_roll(t, p, radius, half_length, margin):
    """A lower bound (m, ≥ 0) of the distance of the triangle ``t`` (``_row``: m, in O) from the
    roll's cylinder (T placed by ``p`` = ``_pose(T_ot)``): the larger of how far it lies beyond
    the roll's ends and how far the point of its shadow on the cross-section closest to the axis
    lies outside the roll.  Beyond ``margin``, any bound beyond it (its bounding sphere's, first)."""
    g0, g1, g2 = _in_t(p, t[9], t[10], t[11])
    rho = t[12]
    if abs(g1) - rho - half_length > margin:
        return abs(g1) - rho - half_length
    far = radius + margin + rho
    if g0 * g0 + g2 * g2 > far * far:
        return 2.0 * margin + 1.0
    a0, a1, a2 = _in_t(p, t[0], t[1], t[2])
    b0, b1, b2 = _in_t(p, t[3], t[4], t[5])
    c0, c1, c2 = _in_t(p, t[6], t[7], t[8])
    along = max(min(a1, b1, c1) - half_length, -half_length - max(a1, b1, c1), 0.0)
    R2 = radius * radius
    if along > margin or a0 * a0 + a2 * a2 <= R2 or b0 * b0 + b2 * b2 <= R2 or c0 * c0 + c2 * c2 <= R2:
        return along
    # the axis inside the shadow: the three edge functions have one sign
    s0, s1, s2 = a0 * b2 - a2 * b0, b0 * c2 - b2 * c0, c0 * a2 - c2 * a0
    if (s0 >= 0.0 and s1 >= 0.0 and s2 >= 0.0) or (s0 <= 0.0 and s1 <= 0.0 and s2 <= 0.0):
        return along
    closest = min(_segment_distance2(a0, a2, b0, b2), _segment_distance2(b0, b2, c0, c2),
                  _segment_distance2(c0, c2, a0, a2))
    return max(math.sqrt(closest) - radius, along)


@njit(cache=True)
def near_roll_in_grid(tris, order, spheres, starts, origin, cell_m, dims, T_ot, radius, half_length, margin, stamp,
                      mark, out, gaps):
    """The triangles of ``tris`` (m, in O; bucketed in a ``TriangleGrid``: ``order``, ``spheres``,
    ``starts``, ``origin``, ``cell_m``, ``dims``) within ``margin`` (m) of the roll's cylinder
    (``radius``, ``half_length``, m) placed by ``T_ot`` (T in O): their indices, ascending, to
    ``out`` and lower bounds of their distances from it (m, ``_gap_to_roll``) to ``gaps``;
    returns how many.  Only the cells the grown cylinder can reach are visited, and there
    the triangles whose bounding spheres do; ``stamp`` (one per triangle) marks those looked at
    with ``mark``, which must differ from every earlier call's (a triangle sits in every cell its
    box overlaps)."""
    reach_r, reach_y = radius + margin, half_length + margin
    p = _pose(T_ot)
    half_diagonal = 0.5 * math.sqrt(3.0) * cell_m
    cell_r, cell_y = reach_r + half_diagonal, reach_y + half_diagonal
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
                # the cell's centre within its half-diagonal of the grown cylinder
                x0, x1, x2 = _in_t(p, origin[0] + (i + 0.5) * cell_m, origin[1] + (j + 0.5) * cell_m,
                                   origin[2] + (l + 0.5) * cell_m)
                if abs(x1) > cell_y or x0 * x0 + x2 * x2 > cell_r * cell_r:
                    continue
                c = (i * dims[1] + j) * dims[2] + l
                for m in range(starts[c], starts[c + 1]):
                    g0, g1, g2 = _in_t(p, spheres[m, 0], spheres[m, 1], spheres[m, 2])
                    far = reach_r + spheres[m, 3]
                    if abs(g1) > reach_y + spheres[m, 3] or g0 * g0 + g2 * g2 > far * far:
                        continue
                    f = order[m]
                    if stamp[f] == mark:
                        continue
                    stamp[f] = mark
                    gap = _gap_to_roll(_row(tris, f), p, radius, half_length, margin)
                    if gap <= margin:
                        out[n] = f
                        gaps[n] = gap
                        n += 1
    order_found = np.argsort(out[:n])
    out[:n] = out[:n][order_found]
    gaps[:n] = gaps[:n][order_found]
    return n


@njit(cache=True)
def near_roll_among(tris, gaps_then, moved, T_ot, radius, half_length, margin, out, gaps):
    """The rows of ``tris`` (a triangle table, m in O — the near set's copy) within ``margin``
    (m) of the roll (``radius``, ``half_length``, m; placed by ``T_ot``): their row numbers,
    ascending, to ``out`` and their distances' lower bounds to ``gaps``; returns how many.
    ``gaps_then`` are such bounds from when ``tris`` was chosen and ``moved`` (m) the most the
    part can have come closer since: a triangle farther than ``margin`` + ``moved`` then is not
    looked at."""
    p = _pose(T_ot)
    n = 0
    for m in range(tris.shape[0]):
        if gaps_then[m] > margin + moved:
            continue
        gap = _gap_to_roll(_row(tris, m), p, radius, half_length, margin)
        if gap <= margin:
            out[n] = m
            gaps[n] = gap
            n += 1
    return n

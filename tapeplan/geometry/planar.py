"""The planar tape application path in the tape frame A (paper Sec. III-E1, Fig. 4).

A path is a chain of *pieces* whose curvature is linear in arc length: a line
(k0 = k1 = 0), a circular arc (k0 = k1 ≠ 0) or a clothoid (k0 ≠ k1).  Within a
piece of length L starting at heading θ0

    θ(s) = θ0 + k0 s + ½ c s²,   c = (k1 − k0) / L,            eq. (9)
    x(s) + i y(s) = x0 + i y0 + ∫₀ˢ exp(i θ(u)) du,            eqs. (10), (11)

The position integral is closed-form for lines and arcs and, for clothoids, the
Fresnel integral evaluated with composite 16-point Gauss–Legendre quadrature on
sub-intervals turning at most 0.25 rad, whose truncation error is far below
1e-12 mm (the integrand is entire; the error term scales like 0.25^32 / 32!).

Units: mm, rad, 1/mm.  The path starts at the origin heading +x.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from tapeplan.geometry.arc_length import cumulative_arc_length, parameter_at_arc_length

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)
_MAX_TURN_PER_SUBINTERVAL = 0.25  # rad
#: Gauss–Legendre points per knot interval of the fitted spline's arc length.
ARC_GAUSS_ORDER = 8


@dataclass(frozen=True)
class PlanarPath:
    """Arc-length parametrised planar path, a chain of constant-dκ/ds pieces.

    Attributes (all shape (n,), one entry per piece):
        p_start: arc length at the start of the piece, mm.
        length: piece length, mm (> 0).
        k0, k1: curvature at start and end of the piece, 1/mm (left turn > 0).
        theta0: heading at the start of the piece, rad.
        x0, y0: start point of the piece, mm.
    """

    p_start: np.ndarray
    length: np.ndarray
    k0: np.ndarray
    k1: np.ndarray
    theta0: np.ndarray
    x0: np.ndarray
    y0: np.ndarray

    @property
    def total_length(self) -> float:
        """Total arc length L of the path, mm."""
        return float(self.p_start[-1] + self.length[-1])

    @property
    def n_pieces(self) -> int:
        return int(self.length.shape[0])

    def piece_index(self, p) -> np.ndarray:
        """Index of the piece that contains arc length ``p`` (clipped to the path)."""
        p = np.asarray(p, dtype=float)
        idx = np.searchsorted(self.p_start, p, side="right") - 1
        return np.clip(idx, 0, self.n_pieces - 1)

    def curvature(self, p) -> np.ndarray:
        """Geodesic curvature κg(p) imposed on the mapped path, eq. (8), 1/mm."""
        p = np.asarray(p, dtype=float)
        i = self.piece_index(p)
        s = p - self.p_start[i]
        return self.k0[i] + (self.k1[i] - self.k0[i]) / self.length[i] * s

    def curvature_at(self, p: float) -> float:
        """:meth:`curvature` at one arc length (mm), the same number without numpy's per-call
        cost on 0-d arrays (~30 µs: a smooth trace asks it at every face it crosses)."""
        starts = self.p_start.tolist()
        i = min(max(bisect.bisect_right(starts, p) - 1, 0), len(starts) - 1)  # piece_index
        k0, k1 = float(self.k0[i]), float(self.k1[i])
        return k0 + (k1 - k0) / float(self.length[i]) * (p - starts[i])

    def heading(self, p) -> np.ndarray:
        """Tangent angle φ(p) = ∫ κg dp to the x-axis of A, eq. (9), rad."""
        p = np.asarray(p, dtype=float)
        i = self.piece_index(p)
        s = p - self.p_start[i]
        c = (self.k1[i] - self.k0[i]) / self.length[i]
        return self.theta0[i] + self.k0[i] * s + 0.5 * c * s * s

    def position(self, p) -> np.ndarray:
        """Planar point π_A(p) = (π_g, π_l), eqs. (10)–(11), mm; shape (..., 2)."""
        p = np.asarray(p, dtype=float)
        flat = np.atleast_1d(p).ravel()
        i = self.piece_index(flat)
        out = np.empty((flat.size, 2))
        for j in np.unique(i):
            m = i == j
            out[m] = piece_position(
                self.x0[j], self.y0[j], self.theta0[j], self.k0[j],
                (self.k1[j] - self.k0[j]) / self.length[j], flat[m] - self.p_start[j],
            )
        return out.reshape(p.shape + (2,))

    def lateral(self, p) -> np.ndarray:
        """Lateral position π_l(p), eq. (10), mm."""
        return self.position(p)[..., 1]

    def geodesic(self, p) -> np.ndarray:
        """Geodesic position π_g(p), eq. (11), mm."""
        return self.position(p)[..., 0]

    def breakpoints(self) -> np.ndarray:
        """Arc lengths where pieces meet, including 0 and L."""
        return np.append(self.p_start, self.total_length)


def piece_position(x0, y0, theta0, k0, c, s) -> np.ndarray:
    """Point at arc length ``s`` (array) along one piece, mm, shape (n, 2).

    θ(u) = θ0 + k0 u + ½ c u²; closed form for c = 0, Gauss–Legendre otherwise.
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if c == 0.0:
        if k0 == 0.0:
            return np.column_stack((x0 + s * np.cos(theta0), y0 + s * np.sin(theta0)))
        # Arc: (exp(iθ(s)) − exp(iθ0)) / (i k0), written with half-angle sines to stay
        # accurate for tiny k0 s.
        half = 0.5 * k0 * s
        chord = np.where(half == 0.0, s, np.sin(half) / np.where(half == 0.0, 1.0, 0.5 * k0))
        mid = theta0 + half
        return np.column_stack((x0 + chord * np.cos(mid), y0 + chord * np.sin(mid)))
    # Clothoid: composite Gauss–Legendre on [0, s], sub-intervals turning ≤ 0.25 rad.
    smax = float(np.max(np.abs(s))) if s.size else 0.0
    turn = abs(k0) * smax + 0.5 * abs(c) * smax * smax
    n_sub = max(1, int(np.ceil(turn / _MAX_TURN_PER_SUBINTERVAL)))
    # u-nodes for every s at once: (n, n_sub, 16)
    edges = np.linspace(0.0, 1.0, n_sub + 1)
    a = edges[:-1][None, :, None] * s[:, None, None]
    b = edges[1:][None, :, None] * s[:, None, None]
    u = 0.5 * (a + b) + 0.5 * (b - a) * _GL_NODES[None, None, :]
    w = 0.5 * (b - a) * _GL_WEIGHTS[None, None, :]
    th = theta0 + k0 * u + 0.5 * c * u * u
    return np.column_stack((x0 + np.sum(w * np.cos(th), axis=(1, 2)),
                            y0 + np.sum(w * np.sin(th), axis=(1, 2))))


@dataclass(frozen=True)
class TightestTurn:
    """Where a planar path turns most sharply: piece index, arc length p (mm) and the radius of
    curvature 1/|κ| there (mm; inf on a straight path)."""

    piece: int
    p_mm: float
    radius_mm: float


def tightest_turn(path: PlanarPath) -> TightestTurn:
    """The largest |κ| of a path.  κ is linear within a piece, eq. (9), so its extremes are at
    the pieces' ends: the exact maximum over the path, not a sampled one."""
    ends = np.abs(np.column_stack((path.k0, path.k1)))
    i, j = np.unravel_index(int(np.argmax(ends)), ends.shape)
    k = float(ends[i, j])
    p = float(path.p_start[i] + (path.length[i] if j else 0.0))
    return TightestTurn(int(i), p, 1.0 / k if k > 0 else float("inf"))


def planar_path_from_pieces(lengths, k0s, k1s) -> PlanarPath:
    """Chain pieces (length mm, start and end curvature 1/mm) from the origin heading +x."""
    lengths = np.asarray(lengths, dtype=float)
    k0s = np.asarray(k0s, dtype=float)
    k1s = np.asarray(k1s, dtype=float)
    n = lengths.size
    p_start = np.concatenate(([0.0], np.cumsum(lengths)[:-1]))
    theta0 = np.zeros(n)
    x0 = np.zeros(n)
    y0 = np.zeros(n)
    for j in range(n):
        c = (k1s[j] - k0s[j]) / lengths[j]
        if j + 1 < n:
            end = piece_position(x0[j], y0[j], theta0[j], k0s[j], c, lengths[j])[0]
            x0[j + 1], y0[j + 1] = end
            theta0[j + 1] = theta0[j] + k0s[j] * lengths[j] + 0.5 * c * lengths[j] ** 2
    return PlanarPath(p_start, lengths, k0s, k1s, theta0, x0, y0)


def arc_length_resample(points, spacing: float, end_derivatives=None):
    """Interpolating spline through points (n, d), sampled equidistantly in its arc length.

    The spline (quintic for six or more points, else the highest degree the points
    allow) runs over chord length; its arc length is integrated by Gauss–Legendre
    quadrature per knot interval and inverted by Newton's method
    (:mod:`tapeplan.geometry.arc_length`).  Returns
    (s, t, spline, chord): s (m,) arc lengths 0 … length about ``spacing`` apart (mm),
    t (m,) the spline parameters there, and the chord-length knots of the points.
    Consecutive duplicate points are dropped first.

    ``end_derivatives`` ((r′, r″) at the first point, (r′, r″) at the last; unit speed, so
    r′ is the unit tangent and r″ the curvature vector) clamp the ends where they are
    known.  Without them the ends are not-a-knot, which is blind to a curvature change
    within two samples of an end: the end tangent then tilts by about 0.6 Δκ·h and the
    whole fitted path turns with it.
    """
    from scipy.interpolate import make_interp_spline

    pts = np.asarray(points, dtype=float)
    keep = np.concatenate(([True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9))
    pts = pts[keep]
    if len(pts) < 2:
        raise ValueError("needs at least two distinct points")
    chord = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
    degree = min(5 if len(pts) >= 6 else 3, len(pts) - 1)
    bc = None
    if end_derivatives is not None and degree in (3, 5):
        (d1a, d2a), (d1b, d2b) = end_derivatives
        bc = ([(1, d1a), (2, d2a)], [(1, d1b), (2, d2b)]) if degree == 5 else ([(1, d1a)], [(1, d1b)])
    spline = make_interp_spline(chord, pts, k=degree, bc_type=bc)
    d1 = spline.derivative(1)

    def speed(u):
        return np.linalg.norm(d1(u), axis=1)

    arc = cumulative_arc_length(speed, chord, ARC_GAUSS_ORDER)
    total = float(arc[-1])
    s = np.linspace(0.0, total, max(2, int(np.ceil(total / spacing)) + 1))
    t = parameter_at_arc_length(speed, chord, arc, s, ARC_GAUSS_ORDER)
    return s, np.clip(t, 0.0, chord[-1]), spline, chord


def planar_path_from_points(points, spacing: float = 0.5, ends=None) -> tuple[PlanarPath, dict]:
    """Fit a smooth planar path through a polyline (mm) and express it as clothoid pieces.

    The polyline is moved rigidly so that it starts at the origin heading +x (the tape
    frame A convention).  The interpolating spline of :func:`arc_length_resample` gives
    the curvature; the path is the G² clothoid chain through that curvature sampled
    every ``spacing`` mm of arc length.  ``ends`` ((heading rad, curvature 1/mm) at the first
    point, the same at the last, in the points' frame), where known, clamp the fit's ends.

    Returns the path and a report with the fit's largest distance to the input points.
    """
    end_derivatives = None
    if ends is not None:
        end_derivatives = [(np.array([np.cos(h), np.sin(h)]), k * np.array([-np.sin(h), np.cos(h)]))
                           for h, k in ends]
    s_samples, t_samples, spline, chord = arc_length_resample(points, spacing, end_derivatives)
    if spline.k == 1:
        return planar_path_from_pieces([s_samples[-1]], [0.0], [0.0]), {"fit_max_deviation_mm": 0.0}
    v, a = spline.derivative(1)(t_samples), spline.derivative(2)(t_samples)
    kappa = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.linalg.norm(v, axis=1) ** 3
    path = planar_path_from_pieces(np.diff(s_samples), kappa[:-1], kappa[1:])
    # Rigid placement: start at origin heading +x; measure the fit against the points.
    pts = spline(chord)
    heading0 = np.arctan2(v[0, 1], v[0, 0])
    rot = np.array([[np.cos(heading0), np.sin(heading0)], [-np.sin(heading0), np.cos(heading0)]])
    local_pts = (pts - pts[0]) @ rot.T
    s_at_pts = np.interp(chord, t_samples, s_samples)
    deviation = np.linalg.norm(path.position(s_at_pts) - local_pts, axis=1)
    return path, {"fit_max_deviation_mm": float(deviation.max()), "fit_degree": int(spline.k)}

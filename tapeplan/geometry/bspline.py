"""Rational B-spline surfaces evaluated compiled: a STEP part's free-form B-rep faces, exactly.

A B-rep face that is not analytic (B-spline, Bezier, an extrusion or revolution of a B-spline
curve: OpenCASCADE converts those to a B-spline exactly) is read once with its poles, weights
and knots (:class:`tapeplan.geometry.brep.FreeformSurface`) and evaluated here, so that the
design model follows the surface itself and not its tessellation.  A surface is one row of
floats (:func:`bspline_row`) that the kernels of the design model read:

* :func:`bspline_derivatives`: the point σ and σ_u, σ_v, σ_uu, σ_uv, σ_vv at (u, v) (the
  basis functions and their derivatives of Piegl & Tiller, *The NURBS Book*, A2.3, and the
  quotient rule of the rational surface, eq. (4.20) there);
* :func:`bspline_project`: the parameters of the surface point closest to x (Newton on
  |σ(u, v) − x|², from the last parameters or, without them, from the nearest of a grid of
  surface points the row carries: SAMPLES_PER_POLE per pole and direction, at least
  MIN_SAMPLES; the nearest pole is not enough, on a ruled face Newton from there can end on
  the wrong side of a fold of the distance).

Outside its knot range a surface continues as the polynomial of its end span (a trace may look
a few steps past a B-rep edge before it moves on), up to EXTEND of the range; a periodic
direction wraps round.

Units: mm; the parameters are the file's.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - same results, pure Python speed
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda fn: fn)

#: Floats before the knots in a row: kind, side, degrees (2), pole counts (2), periods (2; 0 if
#: not periodic), the Newton range of u and v (4), the knot range of u and v (4), the sample
#: grid's size (2).  After the knots: the homogeneous poles, then the sample grid (u, v, point).
HEADER = 18
#: The start grid of a projection: this many samples per pole in each direction, at least
#: MIN_SAMPLES and at most MAX_SAMPLES.
SAMPLES_PER_POLE, MIN_SAMPLES, MAX_SAMPLES = 2, 8, 64
#: How far beyond its knot range (a fraction of the range) a surface is continued.
EXTEND = 0.1
#: Newton iterations of the projection.
NEWTON_STEPS = 40
#: The projection has converged when a Newton step moves the point by less than this (mm).
CONVERGED_MM = 1e-11
#: A point projected from the last one's parameters that ends farther than this (mm) is
#: projected again from the grid (a tessellation's nodes lie ~1e-5 mm off: float32 metres).
WARM_START_MM = 1e-4
#: A Newton step that does not bring the point closer is halved unless it is shorter than this (mm).
SMALL_STEP_MM = 1e-4


def bspline_row(kind: int, degree_u: int, degree_v: int, knots_u, knots_v, poles, weights,
                period_u: float = 0.0, period_v: float = 0.0) -> np.ndarray:
    """The row of a (rational) B-spline surface: poles (nu, nv, 3) mm, weights (nu, nv),
    knots with their multiplicities (nu + degree_u + 1, nv + degree_v + 1); a period > 0 for a
    periodic direction (its knots then cover one period, not periodic: OpenCASCADE's
    SetUNotPeriodic)."""
    poles = np.asarray(poles, dtype=float)
    weights = np.asarray(weights, dtype=float)
    ku, kv = np.asarray(knots_u, dtype=float), np.asarray(knots_v, dtype=float)
    nu, nv = weights.shape
    if poles.shape != (nu, nv, 3) or len(ku) != nu + degree_u + 1 or len(kv) != nv + degree_v + 1:
        raise ValueError("inconsistent B-spline surface data")
    gu = int(np.clip(SAMPLES_PER_POLE * nu, MIN_SAMPLES, MAX_SAMPLES))
    gv = int(np.clip(SAMPLES_PER_POLE * nv, MIN_SAMPLES, MAX_SAMPLES))
    row = np.zeros(HEADER + len(ku) + len(kv) + 4 * nu * nv + 5 * gu * gv)
    u0, u1 = ku[degree_u], ku[nu]
    v0, v1 = kv[degree_v], kv[nv]
    row[0], row[1] = kind, 1.0
    row[2:6] = degree_u, degree_v, nu, nv
    row[6:8] = period_u, period_v
    du, dv = (0.0 if period_u else EXTEND * (u1 - u0)), (0.0 if period_v else EXTEND * (v1 - v0))
    row[8:12] = u0 - du, u1 + du, v0 - dv, v1 + dv
    row[12:16] = u0, u1, v0, v1
    row[16:18] = gu, gv
    k = HEADER
    row[k:k + len(ku)] = ku
    k += len(ku)
    row[k:k + len(kv)] = kv
    k += len(kv)
    homogeneous = np.concatenate((poles * weights[..., None], weights[..., None]), axis=2)
    row[k:k + 4 * nu * nv] = homogeneous.ravel()
    _fill_samples(row, np.linspace(u0, u1, gu), np.linspace(v0, v1, gv), k + 4 * nu * nv)
    return row


@njit(cache=True)
def _fill_samples(row, us, vs, start):
    """The start grid: (u, v, σ(u, v)) at us × vs, from ``start`` on in the row."""
    k = start
    for u in us:
        for v in vs:
            row[k], row[k + 1] = u, v
            row[k + 2:k + 5] = bspline_derivatives(row, u, v)[0]
            k += 5


@njit(cache=True)
def _span(knots, n_poles, p, u):
    """The knot span [knots[s], knots[s+1]) of u (clamped into the knot range: outside it the
    end span's polynomial continues), p ≤ s ≤ n_poles − 1."""
    lo, hi = p, n_poles
    if u >= knots[hi]:
        s = hi - 1
        while s > p and knots[s] == knots[s + 1]:
            s -= 1
        return s
    if u <= knots[lo]:
        return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if u < knots[mid]:
            hi = mid
        else:
            lo = mid
    return lo


@njit(cache=True)
def _basis_derivatives(knots, s, u, p, ders):
    """The p + 1 basis functions on span s at u and their first and second derivatives into
    ders (3, p + 1) (The NURBS Book, A2.3)."""
    ndu = np.empty((p + 1, p + 1))
    left = np.empty(p + 1)
    right = np.empty(p + 1)
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = u - knots[s + 1 - j]
        right[j] = knots[s + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(p + 1):
        ders[0, j] = ndu[j, p]
    ders[1:, :] = 0.0
    a = np.empty((2, p + 1))
    n = min(2, p)
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, n + 1):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    factor = float(p)
    for k in range(1, n + 1):
        for j in range(p + 1):
            ders[k, j] *= factor
        factor *= p - k


@njit(cache=True)
def _wrap(row, u, v):
    """(u, v) wrapped into a periodic direction's period, else clamped to the Newton range."""
    if row[6] > 0.0:
        u = row[12] + ((u - row[12]) % row[6])
    else:
        u = min(max(u, row[8]), row[9])
    if row[7] > 0.0:
        v = row[14] + ((v - row[14]) % row[7])
    else:
        v = min(max(v, row[10]), row[11])
    return u, v


@njit(cache=True)
def bspline_derivatives(row, u, v):
    """(6, 3): σ, σ_u, σ_v, σ_uu, σ_uv, σ_vv of the surface row at (u, v) (mm per parameter unit);
    a periodic direction wraps round, the others continue their end spans."""
    if row[6] > 0.0:
        u = row[12] + ((u - row[12]) % row[6])
    if row[7] > 0.0:
        v = row[14] + ((v - row[14]) % row[7])
    p, q, nu, nv = int(row[2]), int(row[3]), int(row[4]), int(row[5])
    ku = row[HEADER:HEADER + nu + p + 1]
    kv = row[HEADER + nu + p + 1:HEADER + nu + p + 1 + nv + q + 1]
    pw = row[HEADER + nu + p + 1 + nv + q + 1:HEADER + nu + p + 1 + nv + q + 1 + 4 * nu * nv]
    su = _span(ku, nu, p, u)
    sv = _span(kv, nv, q, v)
    bu = np.empty((3, p + 1))
    bv = np.empty((3, q + 1))
    _basis_derivatives(ku, su, u, p, bu)
    _basis_derivatives(kv, sv, v, q, bv)
    # Homogeneous derivatives A^(k,l) (4-vectors) for k + l ≤ 2, in the order of the output.
    h = np.zeros((6, 4))
    for i in range(p + 1):
        for j in range(q + 1):
            base = ((su - p + i) * nv + (sv - q + j)) * 4
            for c in range(4):
                w = pw[base + c]
                h[0, c] += bu[0, i] * bv[0, j] * w
                h[1, c] += bu[1, i] * bv[0, j] * w
                h[2, c] += bu[0, i] * bv[1, j] * w
                h[3, c] += bu[2, i] * bv[0, j] * w
                h[4, c] += bu[1, i] * bv[1, j] * w
                h[5, c] += bu[0, i] * bv[2, j] * w
    out = np.empty((6, 3))
    w0, wu, wv, wuu, wuv, wvv = h[0, 3], h[1, 3], h[2, 3], h[3, 3], h[4, 3], h[5, 3]
    s = h[0, :3] / w0
    s_u = (h[1, :3] - wu * s) / w0
    s_v = (h[2, :3] - wv * s) / w0
    out[0] = s
    out[1] = s_u
    out[2] = s_v
    out[3] = (h[3, :3] - 2.0 * wu * s_u - wuu * s) / w0
    out[4] = (h[4, :3] - wu * s_v - wv * s_u - wuv * s) / w0
    out[5] = (h[5, :3] - 2.0 * wv * s_v - wvv * s) / w0
    return out


@njit(cache=True)
def _nearest_sample_start(row, x):
    """Start parameters for a projection of x: those of the nearest point of the row's grid."""
    p, q, nu, nv = int(row[2]), int(row[3]), int(row[4]), int(row[5])
    k = HEADER + nu + p + 1 + nv + q + 1 + 4 * nu * nv
    best, bu, bv = np.inf, row[12], row[14]
    for _ in range(int(row[16]) * int(row[17])):
        d = (row[k + 2] - x[0]) ** 2 + (row[k + 3] - x[1]) ** 2 + (row[k + 4] - x[2]) ** 2
        if d < best:
            best, bu, bv = d, row[k], row[k + 1]
        k += 5
    return bu, bv


@njit(cache=True)
def bspline_project(row, x, uv):
    """Parameters (u, v) of the surface point closest to x (mm): Newton on |σ − x|² from uv
    (NaN: from the nearest point of the row's grid); uv is updated.  Where the Hessian is not
    positive definite (far from the surface, over a strongly curved region) the step is
    Gauss–Newton's; a step that does not bring the point closer is halved (on a wavy face a
    full step can jump into the basin of another, farther, foot point)."""
    u, v = uv[0], uv[1]
    if not (np.isfinite(u) and np.isfinite(v)):
        u, v = _nearest_sample_start(row, x)
    u, v = _wrap(row, u, v)
    max_du = 0.25 * (row[13] - row[12])
    max_dv = 0.25 * (row[15] - row[14])
    d = bspline_derivatives(row, u, v)
    r = d[0] - x
    f = r @ r
    for _ in range(NEWTON_STEPS):
        su, sv = d[1], d[2]
        f1, f2 = r @ su, r @ sv
        g11, g12, g22 = su @ su, su @ sv, sv @ sv
        h11 = g11 + r @ d[3]
        h12 = g12 + r @ d[4]
        h22 = g22 + r @ d[5]
        det = h11 * h22 - h12 * h12
        if not (h11 > 0.0 and det > 0.0):
            h11, h12, h22 = g11, g12, g22
            det = h11 * h22 - h12 * h12
            if not det > 0.0:
                break
        du = (h22 * f1 - h12 * f2) / det
        dv = (h11 * f2 - h12 * f1) / det
        scale = 1.0
        if abs(du) > max_du:
            scale = max_du / abs(du)
        if abs(dv) * scale > max_dv:
            scale = max_dv / abs(dv)
        du *= scale
        dv *= scale
        accepted = False
        moved = 0.0
        for _ in range(30):
            u_new, v_new = _wrap(row, u - du, v - dv)
            d_new = bspline_derivatives(row, u_new, v_new)
            r_new = d_new[0] - x
            f_new = r_new @ r_new
            moved = math.sqrt(max(g11 * du * du + 2.0 * g12 * du * dv + g22 * dv * dv, 0.0))
            # A step shorter than SMALL_STEP_MM cannot leave the basin, and near the foot point
            # the change of |σ − x|² is below its rounding (|σ| ~ 100 mm): take it.
            if f_new <= f or moved < SMALL_STEP_MM:
                accepted = True
                break
            du *= 0.5
            dv *= 0.5
        if not accepted:
            break
        u, v, d, r, f = u_new, v_new, d_new, r_new, f_new
        if moved < CONVERGED_MM:
            break
    uv[0], uv[1] = u, v
    return u, v


@njit(cache=True)
def bspline_normal_curvature(row, n, t, u, v):
    """Normal curvature II(t, t) (1/mm) at (u, v) about the unit normal n for the unit tangent t."""
    d = bspline_derivatives(row, u, v)
    su, sv = d[1], d[2]
    g11, g12, g22 = su @ su, su @ sv, sv @ sv
    det = g11 * g22 - g12 * g12
    r1, r2 = t @ su, t @ sv
    du = (g22 * r1 - g12 * r2) / det
    dv = (g11 * r2 - g12 * r1) / det
    return n @ (d[3] * (du * du) + d[4] * (2.0 * du * dv) + d[5] * (dv * dv))


@njit(cache=True)
def _principal_max(d):
    """The larger absolute principal curvature (1/mm) from σ and its derivatives d (6, 3)."""
    su, sv = d[1], d[2]
    n = np.array([su[1] * sv[2] - su[2] * sv[1], su[2] * sv[0] - su[0] * sv[2], su[0] * sv[1] - su[1] * sv[0]])
    n /= math.sqrt(n @ n)
    e, f, g = su @ su, su @ sv, sv @ sv
    l, m, nn = n @ d[3], n @ d[4], n @ d[5]
    det = e * g - f * f
    mean = (e * nn - 2.0 * f * m + g * l) / (2.0 * det)
    gauss = (l * nn - m * m) / det
    return abs(mean) + math.sqrt(max(mean * mean - gauss, 0.0))


@njit(cache=True)
def bspline_principal_max(row, u, v):
    """The larger absolute principal curvature (1/mm) at (u, v)."""
    return _principal_max(bspline_derivatives(row, u, v))


@njit(cache=True)
def project_points(row, points, uv_out, dist_out, normal_out, curv_out):
    """Project each point (n, 3) onto the surface: parameters into uv_out (n, 2), distance into
    dist_out, the natural unit normal σ_u × σ_v there into normal_out (n, 3) and the larger
    principal curvature into curv_out.  Each starts from the last one's parameters (a face's
    nodes come in order, neighbours mostly) and, where that ends more than WARM_START_MM off,
    again from the grid's nearest point."""
    uv = np.full(2, np.nan)
    for k in range(points.shape[0]):
        for attempt in range(2):
            if attempt == 1:
                uv[0], uv[1] = np.nan, np.nan
            u, v = bspline_project(row, points[k], uv)
            d = bspline_derivatives(row, u, v)
            w = points[k] - d[0]
            dist = math.sqrt(w @ w)
            if dist <= WARM_START_MM:
                break
        uv_out[k, 0], uv_out[k, 1] = u, v
        dist_out[k] = dist
        su, sv = d[1], d[2]
        n = np.array([su[1] * sv[2] - su[2] * sv[1], su[2] * sv[0] - su[0] * sv[2], su[0] * sv[1] - su[1] * sv[0]])
        normal_out[k] = n / math.sqrt(n @ n)
        curv_out[k] = _principal_max(d)

"""A strip-shaped closed outline (drawing plane, mm) → its centre line and width.

:func:`strip_centre_line` casts rays across the outline (:func:`tapeplan.geometry.drawing.sample_contour`
samples it) to find its two long parallel sides and fits the centre line through the rays'
midpoints; :func:`centre_vs_path` measures how far such a centre line lies from a path drawn
beside it.  Every problem is an InputError naming the drawing (``where``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import BSpline

from tapeplan.errors import InputError
from tapeplan.geometry.drawing import (Chain, Curve, Line, cross_2d, from_frame, left_normal, line_or_arc,
                                       sample_contour, unit_rows)
from tapeplan.geometry.planar import PlanarPath

#: A strip's two sides may be this much farther apart or closer than its width (mm).
STRIP_WIDTH_TOLERANCE_MM = 0.1
#: Least knot spacing (mm) and degree of the least-squares spline through a strip's midpoints:
#: it follows a step in curvature (a line meeting an arc) to ~0.002 mm.
CENTRE_KNOT_MM = 2.0
CENTRE_DEGREE = 5


def _hermite(p0, p1, t0, t1, u):
    """Cubic Hermite side from p0 to p1 with unit end tangents (tangent length = chord): point, derivative."""
    h = np.linalg.norm(p1 - p0, axis=1)[:, None]
    u = u[:, None]
    u2, u3 = u * u, u * u * u
    point = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * t0 + (3 * u2 - 2 * u3) * p1 + (u3 - u2) * h * t1
    deriv = (6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * h * t0 + (6 * u - 6 * u2) * p1 + (3 * u2 - 2 * u) * h * t1
    return point, deriv


def _ray_hits(q, n, a, b, chunk: int = 256, t_min: float = 1e-6):
    """First hit of the rays q + t n (t > t_min) on the segments a→b: (t, segment, u); t = inf: none."""
    e = b - a
    t_best = np.full(len(q), np.inf)
    k_best = np.full(len(q), -1)
    u_best = np.zeros(len(q))
    for i0 in range(0, len(q), chunk):
        qq, nn = q[i0:i0 + chunk, None, :], n[i0:i0 + chunk, None, :]
        d = a[None] - qq
        den = cross_2d(nn, e[None])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = cross_2d(d, e[None]) / den
            u = cross_2d(d, nn) / den
        ok = (np.abs(den) > 1e-12) & (t > t_min) & (u >= -1e-9) & (u <= 1 + 1e-9)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(len(k))
        t_best[i0:i0 + chunk] = t[rows, k]
        k_best[i0:i0 + chunk] = k
        u_best[i0:i0 + chunk] = np.clip(u[rows, k], 0.0, 1.0)
    return t_best, k_best, u_best


def _cast(q, n, pts, t_start, t_end, t_min: float = 1e-6):
    """Rays q + t n onto the closed contour through pts, landing on its Hermite sides.

    The polygon hit is refined onto the side's cubic (between the samples of a curve, or the
    vertices of a flattened one, the chord lies up to h²/8R inside it).  Returns t (inf: no
    hit), side index, parameter on the side, the points hit and the inward unit normals there.
    """
    nxt = np.roll(pts, -1, axis=0)
    t, k, u = _ray_hits(q, n, pts, nxt, t_min=t_min)
    hit = np.isfinite(t)
    kh, uh, qh, nh = k[hit], u[hit], q[hit], n[hit]
    for _ in range(4):
        hp, hd = _hermite(pts[kh], nxt[kh], t_start[kh], t_end[kh], uh)
        uh = np.clip(uh - cross_2d(hp - qh, nh) / cross_2d(hd, nh), 0.0, 1.0)
    hp, hd = _hermite(pts[kh], nxt[kh], t_start[kh], t_end[kh], uh)
    t[hit], u[hit] = np.einsum("ij,ij->i", hp - qh, nh), uh
    points, normals = np.full((len(q), 2), np.nan), np.full((len(q), 2), np.nan)
    points[hit], normals[hit] = hp, left_normal(unit_rows(hd))
    return t, k, u, points, normals


def _runs(flag):
    """Runs of True in a (non-cyclic) boolean array as (first, last) index pairs."""
    d = np.diff(np.concatenate(([0], flag.astype(int), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def _not_strip(where: str, why: str) -> InputError:
    return InputError(f"{where}: the outline is not a strip ({why}); an outline must be a closed contour of "
                      "two long sides at the tape width and two short ends")


def _fit_midline(par, mid, where: str, iterations: int = 3):
    """Least-squares quintic spline through midpoints (n, 2) over parameters par (n,), mm.

    The starting parameters (positions along one side) are off along the curve wherever the
    rays were not quite normal (facets of a polygon outline); each pass re-parametrises the
    midpoints by their foot points on the previous fit so that only their distance across
    the curve is fitted.  Returns (spline, parameters, largest distance of a midpoint mm).
    """
    from scipy.interpolate import make_lsq_spline

    deg = CENTRE_DEGREE

    def knots_for(xs):
        """Interior knots CENTRE_KNOT_MM apart, but with at least 4 distinct midpoints per span."""
        xs = np.unique(np.round(xs, 6))  # the two sides' midpoints often coincide
        out, here = [], xs[0]
        while True:
            i = int(np.searchsorted(xs, here, side="right"))
            nxt = max(here + CENTRE_KNOT_MM, xs[min(i + 3, len(xs) - 1)])
            if nxt > xs[-1] - CENTRE_KNOT_MM or i + 3 >= len(xs) - 4:
                return np.array(out)
            out.append(nxt)
            here = nxt

    for it in range(iterations + 1):
        order = np.argsort(par, kind="stable")
        par, mid = par[order], mid[order]
        par, keep = np.unique(par, return_index=True)
        mid = mid[keep]
        x0, x1 = float(par[0]), float(par[-1])
        knots = np.concatenate((np.full(deg + 1, x0), knots_for(par), np.full(deg + 1, x1)))
        try:
            fit = make_lsq_spline(par, mid, knots, k=deg)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise _not_strip(where, f"its midline cannot be fitted ({exc})")
        if not np.all(np.isfinite(fit.c)):
            raise _not_strip(where, "its midline cannot be fitted")
        if it == iterations:
            break
        d1, d2 = fit.derivative(1), fit.derivative(2)
        for _ in range(3):  # Newton on (f(x) − m)·f'(x) = 0; the fit extrapolates past its ends
            r, g, h = fit(par) - mid, d1(par), d2(par)
            step = np.einsum("ij,ij->i", r, g) / (np.einsum("ij,ij->i", g, g) + np.einsum("ij,ij->i", r, h))
            par = par - np.clip(step, -1.0, 1.0)
    return fit, par, float(np.linalg.norm(fit(par) - mid, axis=1).max())


def strip_centre_line(chain: Chain, where: str, width: float | None = None, start: str = "first",
                      h: float | None = None):
    """Centre line and width of a strip-shaped closed outline (drawing plane, mm).

    The outline is sampled about h mm apart (default 0.25 mm; :func:`sample_contour`); from
    every sample a ray along the inward normal meets the other side: on the two long sides it
    hits the opposite side head-on at the width w, and the ray back returns to its start (the
    sides of a strip are offset curves and share normals).  The two longest runs of such
    samples are the sides, the stretches between them the ends.  The midpoints of the rays,
    from both sides, lie on the centre line; a least-squares quintic spline through them
    (:func:`_fit_midline`) is continued along its osculating circle to meet the two end cuts.
    The centre line starts at the end nearer the outline's first point (``start: first``) or
    the other one (``last``).

    Returns (elements of the centre line, width mm, outline polygon (m, 2), report).
    """
    if not chain.closed:
        raise _not_strip(where, "it is not closed")
    # At most ~6000 samples: the ray casting below costs samples² (0.25 mm up to 1.5 m of outline).
    perimeter_drawn = sum(e.length for e in chain.elements)
    pts, tan, t_start, t_end, _ = sample_contour(chain, max(0.25 if h is None else h, perimeter_drawn / 6000))
    m = len(pts)
    seg_len = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    pos = np.concatenate(([0.0], np.cumsum(seg_len)[:-1]))
    perimeter = float(seg_len.sum())
    area = 0.5 * float(np.sum(cross_2d(pts, np.roll(pts, -1, axis=0))))
    # A strip of length L and width w: perimeter 2L + 2w, area L w  →  w from the quadratic.
    disc = perimeter**2 / 16 - area
    if disc <= 0:
        raise _not_strip(where, "it is too compact")
    w0 = perimeter / 4 - math.sqrt(disc)
    normal = left_normal(tan)
    t, k, u, hp, hn = _cast(pts, normal, pts, t_start, t_end)
    hit = np.isfinite(t)
    # Head-on within 3° and mutual: the ray back from where it lands returns to where it
    # started.  Sides of a strip are offset curves with shared normals; a ray from a rounded
    # end near a side passes neither test.
    facing = np.zeros(m, bool)
    facing[hit] = np.einsum("ij,ij->i", normal[hit], hn[hit]) < -math.cos(math.radians(3.0))
    # (From a point on a side's cubic the ray first crosses that side's chord, within the sag.)
    t_back, _, _, back, _ = _cast(hp[facing], hn[facing], pts, t_start, t_end, t_min=0.5 * w0)
    facing[facing] = np.isfinite(t_back) & (np.linalg.norm(back - pts[facing], axis=1) < 0.05 + 1e-3 * w0)
    hit_pos = np.where(hit, pos[np.maximum(k, 0)] + u * seg_len[np.maximum(k, 0)], np.nan)
    flag = facing & (np.abs(t - w0) < 0.3 * w0)
    if flag.sum() < 10:
        raise _not_strip(where, "no two sides run parallel")
    w1 = float(np.median(t[flag]))
    flag = facing & (np.abs(t - w1) < 0.1 * w1)
    # Roll the samples so that the longest stretch without parallel sides straddles the seam;
    # then no side wraps around.
    if flag.all():
        raise _not_strip(where, "it has no ends")
    r0 = int(np.flatnonzero(~flag)[0])
    order = (r0 + np.arange(m)) % m
    gaps = _runs(~flag[order])
    g_len = [(pos[order[b]] - pos[order[a]]) % perimeter for a, b in gaps]
    a, b = gaps[int(np.argmax(g_len))]
    r0 = order[(a + b) // 2]
    order = (r0 + np.arange(m)) % m
    rpos = (pos[order] - pos[r0]) % perimeter
    rflag = flag[order]
    runs = _runs(rflag)
    merged = [list(runs[0])]
    for a, b in runs[1:]:  # close gaps much shorter than the width (facets, noise)
        if rpos[a] - rpos[merged[-1][1]] < 0.25 * w1:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    lengths = [rpos[b] - rpos[a] for a, b in merged]
    if len(merged) < 2:
        raise _not_strip(where, "it does not have two parallel sides")
    i1, i2 = sorted(np.argsort(lengths)[::-1][:2])
    others = [lengths[i] for i in range(len(merged)) if i not in (i1, i2)]
    if others and max(others) > w1:
        raise _not_strip(where, f"it has {len(others) + 2} long parallel stretches, not two")
    (a1, b1), (a2, b2) = merged[i1], merged[i2]
    end_hi = rpos[a2] - rpos[b1]  # between side 1 and side 2
    end_lo = perimeter - (rpos[b2] - rpos[a1])  # between side 2 and side 1, across the seam
    side1, side2 = lengths[i1], lengths[i2]
    if min(side1, side2) < max(end_lo, end_hi):
        raise _not_strip(where, f"its sides ({min(side1, side2):.1f} mm) are shorter than its ends "
                                f"({max(end_lo, end_hi):.1f} mm)")
    # Midpoints of the rays that cross from one side to the other; parameter: position along side 1.
    hit_r = (hit_pos[order] - pos[r0]) % perimeter
    t_r, q_r, n_r = t[order], pts[order], normal[order]
    idx1 = np.arange(a1, b1 + 1)
    idx1 = idx1[rflag[idx1] & (hit_r[idx1] >= rpos[a2] - 0.5) & (hit_r[idx1] <= rpos[b2] + 0.5)]
    idx2 = np.arange(a2, b2 + 1)
    idx2 = idx2[rflag[idx2] & (hit_r[idx2] >= rpos[a1] - 0.5) & (hit_r[idx2] <= rpos[b1] + 0.5)]
    if len(idx1) < 0.9 * np.count_nonzero(rflag[a1:b1 + 1]) or len(idx2) < 0.9 * np.count_nonzero(rflag[a2:b2 + 1]):
        raise _not_strip(where, "its sides do not face each other")
    widths = np.concatenate((t_r[idx1], t_r[idx2]))
    width_mm = float(np.median(widths))
    spread = float(np.max(np.abs(widths - width_mm)))
    if spread > STRIP_WIDTH_TOLERANCE_MM:
        raise _not_strip(where, f"its sides are {widths.min():.3f} … {widths.max():.3f} mm apart, not parallel "
                                f"within {STRIP_WIDTH_TOLERANCE_MM:g} mm")
    if width is not None and abs(width_mm - width) > STRIP_WIDTH_TOLERANCE_MM:
        raise InputError(f"{where}: the outline is {width_mm:.3f} mm wide but width is {width:g} mm "
                         f"(tolerance {STRIP_WIDTH_TOLERANCE_MM:g} mm)")
    mid = np.vstack((q_r[idx1] + 0.5 * t_r[idx1, None] * n_r[idx1], q_r[idx2] + 0.5 * t_r[idx2, None] * n_r[idx2]))
    par = np.concatenate((rpos[idx1], hit_r[idx2])) - rpos[a1]
    fit, par, residual = _fit_midline(par, mid, where)
    x0, x1, deg = float(par[0]), float(par[-1]), fit.k
    spline = BSpline(fit.t, np.column_stack((fit.c, np.ones(len(fit.c)))), deg)
    middle = Curve(spline, x0, x1, "the centre line fitted to the outline")
    # The ends: extend the midline along its osculating circle to the end cuts.
    stretch_hi = q_r[b1:a2 + 1]
    stretch_lo = np.vstack((q_r[b2:], q_r[:a1 + 1]))  # across the seam

    def extension(p, tangent, kappa, stretch, label):
        a, e = stretch[:-1], stretch[1:] - stretch[:-1]
        u = np.clip(np.einsum("ij,ij->i", p - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        if np.linalg.norm(a + u[:, None] * e - p, axis=1).min() < 1e-6:
            return None  # the midline already ends on the cut
        reach = 3.0 * width_mm + 2.0
        s = np.linspace(0.0, reach, max(2, math.ceil(reach / 0.02) + 1))
        probe = line_or_arc(p, tangent, kappa, reach, label)
        if isinstance(probe, Line):
            line = p + s[:, None] * tangent
        else:
            line = probe.centre + probe.radius * np.column_stack(
                (np.cos(probe.a0 + probe.sweep * s / reach), np.sin(probe.a0 + probe.sweep * s / reach)))
        hit_t, _, _ = _ray_hits(line[:-1], line[1:] - line[:-1], stretch[:-1], stretch[1:])
        ok = np.flatnonzero(hit_t <= 1.0 + 1e-6)  # a crossing at a probe vertex counts once
        if not ok.size:
            raise _not_strip(where, "its centre line does not meet an end")
        j = ok[0]
        d = float(s[j] + min(hit_t[j], 1.0) * (s[j + 1] - s[j]))
        return line_or_arc(p, tangent, kappa, d, label) if d > 1e-6 else None

    p_lo, t_lo, k_lo = middle.at(np.array([0.0]))
    p_hi, t_hi, k_hi = middle.at(np.array([middle.length]))
    ext_lo = extension(p_lo[0], -t_lo[0], -k_lo[0], stretch_lo, "the centre line's continuation to an end")
    ext_hi = extension(p_hi[0], t_hi[0], k_hi[0], stretch_hi, "the centre line's continuation to an end")
    els = ([ext_lo.reversed()] if ext_lo is not None else []) + [middle] + ([ext_hi] if ext_hi is not None else [])
    # Which end comes first: the one nearer (along the outline) to the outline's first point.
    seam = (pos[0] - pos[r0]) % perimeter
    mid_lo = (rpos[b2] + 0.5 * end_lo) % perimeter
    mid_hi = rpos[b1] + 0.5 * end_hi

    def cyc(x, y):
        d = abs(x - y) % perimeter
        return min(d, perimeter - d)

    if (cyc(seam, mid_hi) < cyc(seam, mid_lo)) != (start == "last"):
        els = [e.reversed() for e in els[::-1]]
    report = {"width_mm": width_mm, "width_range_mm": [float(widths.min()), float(widths.max())],
              "midline_residual_mm": residual, "side_lengths_mm": [float(side1), float(side2)],
              "end_lengths_mm": [float(end_lo), float(end_hi)], "samples": int(m)}
    return els, width_mm, pts, report



def centre_vs_path(centre: PlanarPath, centre_frame, path: PlanarPath, frame, spacing: float = 0.5) -> float:
    """Largest distance (mm) from an outline's centre line to a drawn path, in the drawing."""
    from scipy.spatial import cKDTree

    def drawn(p, fr, h):
        s = np.linspace(0.0, p.total_length, max(2, math.ceil(p.total_length / h) + 1))
        return from_frame(p.position(s), *fr)

    c = drawn(centre, centre_frame, spacing)
    q = drawn(path, frame, spacing)
    _, i = cKDTree(q).query(c)
    best = np.full(len(c), np.inf)
    for j in (i - 1, i):  # the segments either side of the nearest vertex
        j = np.clip(j, 0, len(q) - 2)
        a, e = q[j], q[j + 1] - q[j]
        u = np.clip(np.einsum("ij,ij->i", c - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * e - c, axis=1))
    return float(best.max())


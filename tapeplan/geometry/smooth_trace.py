"""The smooth surface model's tracer: Algorithm 1 as an ODE on the Phong patches.

On a patch of :mod:`tapeplan.geometry.smooth_surface`, eq. (12) (D π′/dp = κg σ_n × π′)
with (13) gives eq. (14); with
J = [σ_u σ_v] and G = JᵀJ the Christoffel terms Γ^i_jk s′^j s′^k are
G⁻¹ Jᵀ σ_jk s′^j s′^k, so eq. (14) reads

.. math::

    s'' = G^{-1} J^T \\left(\\kappa_g(p)\\, \\sigma_n \\times J s' - \\sigma_{jk} s'^j s'^k\\right).

It is integrated with the 8th-order Dormand–Prince Runge–Kutta formula at fixed
steps that never cross a path breakpoint (κg may jump there) and land on every
requested sample.  Where a barycentric coordinate reaches 0 the exact exit is found
by root-finding over the length of the last step (so the exit is itself an RK step,
accurate to ~1e-13 mm), also when the curve only dips out and back within a step.
Across an edge the 3D tangent keeps its angle to the shared edge (line 10 of
Algorithm 1); at a vertex the fan face whose corner contains the tangent is taken.

The integration on a patch (:func:`_advance`) and the passes over edges and path pieces
around it (:func:`_passes`: crossing an edge, sliding along one) run compiled; a vertex
transition returns to Python (:func:`_through_vertex`).  The tape's edges, one short trace
per row and side, are all taken by those same passes in one compiled call
(:func:`trace_smooth_ends`), the few that reach a vertex by :func:`trace_smooth`.

Units: mm, rad, 1/mm.  The tape lies on the side the face normals point to; κg > 0
turns left seen from there.  The kernels are compiled with numba when it is installed
(cached on disk); without it the same code runs in Python, ~100× slower.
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

from tapeplan.geometry.mesh import NON_MANIFOLD as MESH_NON_MANIFOLD, SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.smooth_surface import STEP_TURN_RAD, SmoothGeometry, patch_frame
from tapeplan.geometry.trace_recorder import TraceRecorder
from tapeplan.geometry.trace_types import (BOUNDARY, ITERATION_CAP, NON_MANIFOLD, OK, ON_EDGE_BARY, SMOOTH_TOLERANCES,
                                           SurfaceStart, TraceResult)

# The kernels read the tolerances (trace_types.SMOOTH_TOLERANCES) as compile-time constants.
#: The curve has left a triangle only once a barycentric coordinate is below −EPS_OUTSIDE.
EPS_OUTSIDE = SMOOTH_TOLERANCES.outside
#: An exit whose nearer corner has barycentric coordinate > 1 − EPS_VERTEX is a vertex transition.
EPS_VERTEX = SMOOTH_TOLERANCES.vertex
#: A start within this barycentric margin of an edge lies on it (as the start search's).
EPS_START = ON_EDGE_BARY
#: Exit location tolerance, arc length (mm).
ROOT_TOL_MM = SMOOTH_TOLERANCES.root_mm
#: A step moves the barycentric coordinates by at most this much.
STEP_BARY = 1.0
#: A vertex fan face is rejected when the tangent leaves its corner by more than this
#: (normalised sector coordinate); only decides BOUNDARY at an open or non-manifold vertex.
SECTOR_TOL = 1e-6
#: An edge attracting the curve from both faces is slid along when the curve's hop into
#: the neighbour would be shorter than this fraction of the edge (see _attracting_edge);
#: while sliding, the decision is revisited after every SLIDE_CHUNK_FRACTION of the edge.
SLIDE_HOP_FRACTION = 0.25
SLIDE_CHUNK_FRACTION = 0.25
MIN_SLIDE_CHUNK_MM = 1e-3
#: Integration steps allowed in one call of the in-face integrator.
MAX_STEPS_PER_FACE = 1_000_000


@functools.cache
def _dop853_tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dormand–Prince 8(5,3) (Hairer, Nørsett & Wanner): (A, B, C) of its 12 stages, used at a fixed step.

    scipy's public DOP853 class carries the 12-stage tableau as class attributes.
    """
    # Imported here: scipy.integrate costs ~0.2 s to import, and only a smooth trace needs it.
    from scipy.integrate import DOP853

    return (np.ascontiguousarray(DOP853.A[:DOP853.n_stages, :DOP853.n_stages], dtype=np.float64),
            np.ascontiguousarray(DOP853.B, dtype=np.float64),
            np.ascontiguousarray(DOP853.C[:DOP853.n_stages], dtype=np.float64))


# Kernel return codes.
_REACHED, _EXITED, _STEP_CAP, _FAILED = 0, 1, 2, 3


# --------------------------------------------------------------------------- kernels


@njit(cache=True)
def _rhs(cf, u, v, du, dv, kappa):
    """Eq. (14) with (13): s″ = G⁻¹ Jᵀ(κg σ_n × J s′ − σ_jk s′^j s′^k)."""
    sux = cf[1, 0] + 2.0 * cf[3, 0] * u + cf[4, 0] * v
    suy = cf[1, 1] + 2.0 * cf[3, 1] * u + cf[4, 1] * v
    suz = cf[1, 2] + 2.0 * cf[3, 2] * u + cf[4, 2] * v
    svx = cf[2, 0] + cf[4, 0] * u + 2.0 * cf[5, 0] * v
    svy = cf[2, 1] + cf[4, 1] * u + 2.0 * cf[5, 1] * v
    svz = cf[2, 2] + cf[4, 2] * u + 2.0 * cf[5, 2] * v
    tx = sux * du + svx * dv
    ty = suy * du + svy * dv
    tz = suz * du + svz * dv
    nx = suy * svz - suz * svy
    ny = suz * svx - sux * svz
    nz = sux * svy - suy * svx
    inv_nn = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    nx *= inv_nn
    ny *= inv_nn
    nz *= inv_nn
    # σ_jk s′^j s′^k with σ_uu = 2d, σ_uv = e, σ_vv = 2g.
    w_uu, w_uv, w_vv = 2.0 * du * du, 2.0 * du * dv, 2.0 * dv * dv
    qx = cf[3, 0] * w_uu + cf[4, 0] * w_uv + cf[5, 0] * w_vv
    qy = cf[3, 1] * w_uu + cf[4, 1] * w_uv + cf[5, 1] * w_vv
    qz = cf[3, 2] * w_uu + cf[4, 2] * w_uv + cf[5, 2] * w_vv
    gx = kappa * (ny * tz - nz * ty) - qx
    gy = kappa * (nz * tx - nx * tz) - qy
    gz = kappa * (nx * ty - ny * tx) - qz
    r1 = sux * gx + suy * gy + suz * gz
    r2 = svx * gx + svy * gy + svz * gz
    g11 = sux * sux + suy * suy + suz * suz
    g12 = sux * svx + suy * svy + suz * svz
    g22 = svx * svx + svy * svy + svz * svz
    inv_det = 1.0 / (g11 * g22 - g12 * g12)
    return (g22 * r1 - g12 * r2) * inv_det, (g11 * r2 - g12 * r1) * inv_det


@njit(cache=True)
def _rk_step(cf, y, p, h, k0, kc, pk, A, B, C, K, out):
    """One explicit Runge–Kutta step of length h (mm) of y = (u, v, u′, v′) from arc length p.

    κg(p) = k0 + kc (p − pk) within the current path piece.  K is (stages, 4) scratch.
    """
    ns = B.shape[0]
    for i in range(ns):
        yu, yv, ydu, ydv = y[0], y[1], y[2], y[3]
        for j in range(i):
            a = A[i, j] * h
            if a != 0.0:
                yu += a * K[j, 0]
                yv += a * K[j, 1]
                ydu += a * K[j, 2]
                ydv += a * K[j, 3]
        kap = k0 + kc * (p + C[i] * h - pk)
        ddu, ddv = _rhs(cf, yu, yv, ydu, ydv, kap)
        K[i, 0] = ydu
        K[i, 1] = ydv
        K[i, 2] = ddu
        K[i, 3] = ddv
    for m in range(4):
        acc = 0.0
        for i in range(ns):
            acc += B[i] * K[i, m]
        out[m] = y[m] + h * acc


@njit(cache=True)
def _bary(y, i):
    """Barycentric coordinate i of the state, b = (1 − u − v, u, v)."""
    if i == 0:
        return 1.0 - y[0] - y[1]
    return y[i - 1]


@njit(cache=True)
def _dbary(y, i):
    """d b_i / dp of the state."""
    if i == 0:
        return -y[2] - y[3]
    return y[i + 1]


@njit(cache=True)
def _locate_exit(cf, y, p, s_hi, i, k0, kc, pk, A, B, C, K, tmp):
    """Step length in (0, s_hi] where b_i of the RK step from y reaches 0 (b_i(y) ≥ 0 > b_i(s_hi)).

    Safeguarded Newton on the step length: the derivative is db_i/dp of the stepped state.
    """
    s_lo, f_lo = 0.0, _bary(y, i)
    _rk_step(cf, y, p, s_hi, k0, kc, pk, A, B, C, K, tmp)
    f_hi = _bary(tmp, i)
    best_s, best_f = s_hi, f_hi
    # First guess by linear interpolation; from an edge (f_lo = 0) the midpoint, so as
    # not to return the trivial root at s = 0 when the curve first comes in and then out.
    s = s_lo + (s_hi - s_lo) * f_lo / (f_lo - f_hi) if f_lo > 0.0 else 0.5 * s_hi
    for _ in range(100):
        _rk_step(cf, y, p, s, k0, kc, pk, A, B, C, K, tmp)
        f = _bary(tmp, i)
        if abs(f) <= abs(best_f):
            best_s, best_f = s, f
        if f >= 0.0:
            s_lo, f_lo = s, f
        else:
            s_hi, f_hi = s, f
        if f == 0.0 or s_hi - s_lo <= ROOT_TOL_MM:
            break
        d = _dbary(tmp, i)
        s_new = s - f / d if d != 0.0 else -1.0
        if not (s_lo < s_new < s_hi):
            s_new = 0.5 * (s_lo + s_hi)
        if abs(s_new - s) <= 0.25 * ROOT_TOL_MM:
            break  # Newton has converged below the tolerance
        s = s_new
    return best_s


@njit(cache=True)
def _dip_minimum(b0, b1, d0, d1, h):
    """Step fraction and value of the minimum of the cubic Hermite interpolant of b over a step.

    Used to catch a curve that leaves a triangle and comes back within one step (grazing).
    Returns (-1, 0) when the minimum is at an end.
    """
    # b(t) = h00 b0 + h10 h d0 + h01 b1 + h11 h d1, t ∈ [0, 1]; b'(t) = α t² + β t + γ.
    m0, m1 = h * d0, h * d1
    alpha = 6.0 * b0 + 3.0 * m0 - 6.0 * b1 + 3.0 * m1
    beta = -6.0 * b0 - 4.0 * m0 + 6.0 * b1 - 2.0 * m1
    gamma = m0
    roots = np.empty(2)
    nr = 0
    if abs(alpha) < 1e-300:
        if beta != 0.0:
            roots[0] = -gamma / beta
            nr = 1
    else:
        disc = beta * beta - 4.0 * alpha * gamma
        if disc >= 0.0:
            sq = math.sqrt(disc)
            roots[0] = (-beta - sq) / (2.0 * alpha)
            roots[1] = (-beta + sq) / (2.0 * alpha)
            nr = 2
    best_t, best_v = -1.0, 0.0
    for r in range(nr):
        t = roots[r]
        if 0.0 < t < 1.0:
            t2, t3 = t * t, t * t * t
            val = ((2 * t3 - 3 * t2 + 1) * b0 + (t3 - 2 * t2 + t) * m0
                   + (-2 * t3 + 3 * t2) * b1 + (t3 - t2) * m1)
            if best_t < 0.0 or val < best_v:
                best_t, best_v = t, val
    return best_t, best_v


@njit(cache=True)
def _snap_to_edge(y, i):
    """Put the state exactly on the edge b_i = 0 (moving it by the residual of b_i only)."""
    if i == 1:
        y[0] = 0.0
    elif i == 2:
        y[1] = 0.0
    else:
        excess = 0.5 * (1.0 - y[0] - y[1])
        y[0] += excess
        y[1] += excess


@njit(cache=True)
def _slide_project(cf, y, i):
    """Constrain the state to the edge b_i = 0: snap the point, turn s′ along the edge.

    The velocity becomes the unit edge tangent in the direction of travel.
    """
    _snap_to_edge(y, i)
    # Edge direction in (u, v): from corner i+1 to corner i+2 (both on the edge).
    ia, ib = (i + 1) % 3, (i + 2) % 3
    du = (1.0 if ib == 1 else 0.0) - (1.0 if ia == 1 else 0.0)
    dv = (1.0 if ib == 2 else 0.0) - (1.0 if ia == 2 else 0.0)
    _, su, sv, _ = patch_frame(cf, y[0], y[1])
    e = su * du + sv * dv
    t = su * y[2] + sv * y[3]
    along = e[0] * t[0] + e[1] * t[1] + e[2] * t[2]
    # Unit speed, in the direction of travel (either way for a tangent across the edge).
    scale = (1.0 if along >= 0.0 else -1.0) / math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    y[2], y[3] = du * scale, dv * scale


@njit(cache=True)
def _emit(cf, y, face, k, out_pts, out_tan, out_nrm, out_face):
    """Write sample k: point, unit tangent J s′ and unit normal of the patch."""
    x, su, sv, nrm = patch_frame(cf, y[0], y[1])
    t = su * y[2] + sv * y[3]
    t /= math.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2)
    out_pts[k] = x
    out_tan[k] = t
    out_nrm[k] = nrm
    out_face[k] = face


@njit(cache=True)
def _advance(cf, y, p, p_stop, h_max, k0, kc, pk, A, B, C, sample_p, k, face,
             out_p, out_pts, out_tan, out_nrm, out_face, max_steps, slide_i):
    """Integrate eq. (14) on one patch from arc length p to p_stop or the first exit.

    Steps end on every sample in sample_p (written to the out arrays from index k) and
    at p_stop.  y is updated in place.  Returns (code, p, k, exit_index) where
    exit_index is the barycentric coordinate that reached 0 (code _EXITED; that
    coordinate is then exactly 0).  With slide_i ≥ 0 the curve may not leave through
    the edge b_slide_i = 0: a step ending beyond it is put back on it and turned along
    it (sliding, see :func:`_attracting_edge`); a step ending inside releases it.
    """
    ns = B.shape[0]
    K = np.empty((ns, 4))
    y1 = np.empty(4)
    tmp = np.empty(4)
    n_samples = sample_p.shape[0]
    while k < n_samples and sample_p[k] <= p:
        out_p[k] = sample_p[k]
        _emit(cf, y, face, k, out_pts, out_tan, out_nrm, out_face)
        k += 1
    for _ in range(max_steps):
        if p >= p_stop:
            return _REACHED, p, k, -1
        target = p_stop
        if k < n_samples and sample_p[k] < target:
            target = sample_p[k]
        h = target - p
        # Neither longer than h_max nor moving more than STEP_BARY in barycentric terms, so
        # the patch is never evaluated far outside its triangle (slivers!).
        speed = max(abs(y[2]), abs(y[3]), abs(y[2] + y[3]))
        h_cap = min(h_max, STEP_BARY / speed) if speed > 0.0 else h_max
        if h > h_cap:
            h = h_cap
            target = p + h
        _rk_step(cf, y, p, h, k0, kc, pk, A, B, C, K, y1)
        if not (np.isfinite(y1[0]) and np.isfinite(y1[1]) and np.isfinite(y1[2]) and np.isfinite(y1[3])):
            return _FAILED, p, k, -1
        best_s, best_i = h + 1.0, -1
        for i in range(3):
            if i == slide_i:
                continue
            b_start, b_end = _bary(y, i), _bary(y1, i)
            s_i = -1.0
            if b_end < -EPS_OUTSIDE:
                # Already (within tolerance) outside and moving out: exit right here.
                if b_start < 0.0 and _dbary(y, i) <= 0.0:
                    s_i = 0.0
                else:
                    s_i = _locate_exit(cf, y, p, h, i, k0, kc, pk, A, B, C, K, tmp)
            elif b_start >= 0.0:
                d0, d1 = _dbary(y, i), _dbary(y1, i)
                if d0 < 0.0 and d1 > 0.0:
                    t_m, v_m = _dip_minimum(b_start, b_end, d0, d1, h)
                    if t_m > 0.0 and v_m < -EPS_OUTSIDE:
                        _rk_step(cf, y, p, t_m * h, k0, kc, pk, A, B, C, K, tmp)
                        if _bary(tmp, i) < -EPS_OUTSIDE:
                            s_i = _locate_exit(cf, y, p, t_m * h, i, k0, kc, pk, A, B, C, K, tmp)
            if s_i >= 0.0 and s_i < best_s:
                best_s, best_i = s_i, i
        if best_i >= 0:
            if best_s > 0.0:
                _rk_step(cf, y, p, best_s, k0, kc, pk, A, B, C, K, tmp)
                y[:] = tmp
            _snap_to_edge(y, best_i)  # moves it by < 1e-12 of the edge
            return _EXITED, p + best_s, k, best_i
        y[:] = y1
        if slide_i >= 0 and _bary(y, slide_i) < 0.0:
            _slide_project(cf, y, slide_i)
        p = target
        while k < n_samples and sample_p[k] <= p:
            out_p[k] = sample_p[k]
            _emit(cf, y, face, k, out_pts, out_tan, out_nrm, out_face)
            k += 1
    return _STEP_CAP, p, k, -1


# --------------------------------------------------------------------------- transitions
#
# Compiled, and called both by the tracer's compiled passes (:func:`_passes`) and, at a vertex,
# from Python.  Their sums run in numpy's order (a 3-vector dot or norm, np.cross), so they give
# the bits the same formulas gave in numpy.


@njit(cache=True)
def _dot(a, b):
    """a · b of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _unit(x):
    return x / math.sqrt(_dot(x, x))


@njit(cache=True)
def _cross(a, b):
    """a × b of two 3-vectors, with np.cross's arithmetic."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


@njit(cache=True)
def _plane_coordinates(a, b, t):
    """(α, β) with α a + β b the projection of t on the plane of a, b (Cramer's rule).

    With N = a × b: α = (t × b)·N / |N|², β = (a × t)·N / |N|², the least-squares
    solution of [a b] (α, β) = t.  Not by the normal equations G (α, β) = [a b]ᵀ t: those
    square the condition number of [a b], which on a sliver triangle (aspect ratio 1e6)
    is ~1e12, and turned the tangent carried into it by ~3e-5 rad, a straight path on a
    plane ending 8e-4 mm off its line (tests/robustness/test_awkward_geometry.py); this
    form errs by ~1e-16 × the aspect ratio.
    """
    N = _cross(a, b)
    nn = _dot(N, N)
    return np.array((_dot(_cross(t, b), N) / nn, _dot(_cross(a, t), N) / nn))


@njit(cache=True)
def _param_velocity(su, sv, t):
    """Parameter velocity s′ = G⁻¹ Jᵀ t of a tangent t, scaled so |J s′| = 1."""
    ds = _plane_coordinates(su, sv, t)
    w = su * ds[0] + sv * ds[1]
    return ds / math.sqrt(_dot(w, w))


#: (u, v) of the triangle's corners 0, 1, 2 (b = (1 − u − v, u, v)).
_CORNER_UV = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


@njit(cache=True)
def _bary_direction(i_from, i_to):
    """(du, dv) of moving from corner i_from towards corner i_to."""
    return _CORNER_UV[i_to] - _CORNER_UV[i_from]


@njit(cache=True)
def _state_bary(y):
    return np.array((1.0 - y[0] - y[1], y[0], y[1]))


@njit(cache=True)
def transfer_tangent(t, edge, n_from, n_to):
    """Carry a tangent across an edge keeping its angle to the edge (Algorithm 1, line 10).

    ``edge`` is the unit edge tangent (common to both patches, which meet C0 there);
    the component across the edge turns from n_from × edge to n_to × edge.
    """
    return _dot(t, edge) * edge + _dot(t, _cross(n_from, edge)) * _cross(n_to, edge)


@njit(cache=True)
def _cross_edge(coef, faces, neighbors, f, y, i_exit):
    """The neighbour across the edge where b_{i_exit} = 0 and the state there.

    Returns (face, y, i_entry) with b_{i_entry} = 0 in the neighbour, or (code, -, -1)
    at a boundary or non-manifold edge (code < 0).
    """
    e = (i_exit + 1) % 3  # edge e = (corner e, corner e+1) is opposite corner i_exit
    g = neighbors[f, e]
    y_g = np.empty(4)
    if g < 0:
        return g, y_g, -1
    ia, ib = e, (e + 1) % 3
    b = _state_bary(y)
    _, su, sv, n_f = patch_frame(coef[f], y[0], y[1])
    t = su * y[2] + sv * y[3]
    d = _bary_direction(ia, ib)
    edge = _unit(su * d[0] + sv * d[1])
    ja, jb = -1, -1
    for q in range(3):
        if ja < 0 and faces[g, q] == faces[f, ia]:
            ja = q
        if jb < 0 and faces[g, q] == faces[f, ib]:
            jb = q
    bg = np.zeros(3)
    bg[ja], bg[jb] = b[ia], b[ib]
    _, su_g, sv_g, n_g = patch_frame(coef[g], bg[1], bg[2])
    ds = _param_velocity(su_g, sv_g, transfer_tangent(t, edge, n_f, n_g))
    y_g[0], y_g[1], y_g[2], y_g[3] = bg[1], bg[2], ds[0], ds[1]
    return g, y_g, 3 - ja - jb


@njit(cache=True)
def _edge_state(coef_f, y, i):
    """The state on edge b_i = 0 with its velocity turned along the edge (the sliding limit)."""
    y_edge = y.copy()
    _slide_project(coef_f, y_edge, i)
    return y_edge


@njit(cache=True)
def _push_out(coef_f, y, i, kappa):
    """d²b_i/dp² (1/mm²) of the curve leaving edge b_i = 0 along it: < 0 pushes it out of the face."""
    ddu, ddv = _rhs(coef_f, y[0], y[1], y[2], y[3], kappa)
    if i == 0:
        return -ddu - ddv
    return ddu if i == 1 else ddv


@njit(cache=True)
def _attracting_edge(coef, f, y, i, g, y_g, i_g, kappa):
    """How the curve at edge b_i = 0 of face f (y_g: the same in neighbour g) would move.

    Patches meet only C0, so an edge can attract the curve from both sides: each patch
    turns a curve tangent to the edge towards the other face.  A curve crossing such
    an edge bounces from face to face in ever shorter hops (a Filippov sliding mode)
    whose limit is the edge itself.  Returns (f pushes out, g pushes out, hop length in
    g, mm: how far the curve would run in g before it is pushed back).
    """
    out_f = _push_out(coef[f], _edge_state(coef[f], y, i), i, kappa) < 0.0
    acc_g = _push_out(coef[g], _edge_state(coef[g], y_g, i_g), i_g, kappa)
    rate_in = _dbary(y_g, i_g)  # db/dp into g
    if 0.0 > rate_in:
        rate_in = 0.0
    hop = 2.0 * rate_in / -acc_g if acc_g < 0.0 else math.inf
    return out_f, acc_g < 0.0, hop


@njit(cache=True)
def _edge_length(vertices, faces, f, i):
    """Length (mm) of the edge b_i = 0 of face f, the one opposite corner i."""
    d = vertices[faces[f, (i + 1) % 3]] - vertices[faces[f, (i + 2) % 3]]
    return math.sqrt(_dot(d, d))


@njit(cache=True)
def _curvature_at(p_start, k0s, slopes, p):
    """κg at arc length p (1/mm): PlanarPath.curvature_at from the kernels' arrays."""
    i = 0
    while i + 1 < p_start.shape[0] and p_start[i + 1] <= p:
        i += 1
    return k0s[i] + slopes[i] * (p - p_start[i])


def _rotate_between(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """t turned by the least rotation that takes unit normal a to unit normal b (about a × b)."""
    k = _cross(a, b)
    s = float(np.linalg.norm(k))
    c = float(a @ b)
    if s == 0.0:
        return t
    k = k / s
    return t * c + _cross(k, t) * s + k * (k @ t) * (1.0 - c)


def _through_vertex(mesh: SurfaceMesh, geo: SmoothGeometry, v: int, t: np.ndarray, n_ref: np.ndarray, f_in: int):
    """Leave vertex v along tangent t into the fan face whose corner contains it.

    In every fan face the tangent is projected on the patch's tangent plane at v and
    written in the two corner edge directions, t = α E_a + β E_b; the face with the
    largest min(α, β)/(|α| + |β|) is taken.  Into a face of another wedge than ``f_in``'s
    (beyond a feature edge, :func:`tapeplan.geometry.smooth_features.corner_wedges`) the
    tangent is first turned with the normal, by the least rotation taking n_ref to that
    patch's normal (for the face across one edge: the rotation about the edge, as an edge
    crossing turns it): projected, a tangent heading into a bore's wall (along the wall's
    normal) would come out as noise.  Returns (face, y) or (None, None) when no face's corner
    contains t (an open or non-manifold vertex).
    """
    coef = geo.coef
    wedge_in = geo.wedge[f_in, int(np.flatnonzero(mesh.faces[f_in] == v)[0])]
    sheets = None  # whether v joins several sheets (a non-manifold edge), found when needed
    best = None
    for h in mesh.vertex_faces(v):
        h = int(h)
        iv = int(np.flatnonzero(mesh.faces[h] == v)[0])
        u0, v0 = _CORNER_UV[iv]
        _, su, sv, n_h = patch_frame(coef[h], u0, v0)
        t_h = t
        same_wedge = geo.wedge[h, iv] == wedge_in
        if n_h @ n_ref <= 0.0:  # another sheet folded over (non-manifold fan), or a sharp feature
            if sheets is None:
                sheets = _on_non_manifold_edge(mesh, v)
            if same_wedge or sheets or n_h @ n_ref <= -1.0 + 1e-12:  # (no turn is defined at -1)
                continue
        if not same_wedge:
            t_h = _rotate_between(t, n_ref, n_h)
        da, db = _bary_direction(iv, (iv + 1) % 3), _bary_direction(iv, (iv + 2) % 3)
        ab = _plane_coordinates(su * da[0] + sv * da[1], su * db[0] + sv * db[1], t_h)
        score = float(ab.min() / np.abs(ab).sum())
        if best is None or score > best[0]:
            best = (score, h, u0, v0, su, sv, da, db, ab)
    if best is None or (best[0] < -SECTOR_TOL and mesh.boundary_vertex[v]):
        return None, None
    _, h, u0, v0, su, sv, da, db, ab = best
    ab = np.maximum(ab, 0.0)  # on the corner's edge at worst, never outside
    ds = ab[0] * da + ab[1] * db
    ds = ds / np.linalg.norm((su * ds[0] + sv * ds[1]))
    return h, np.array([u0, v0, ds[0], ds[1]])


def _on_non_manifold_edge(mesh: SurfaceMesh, v: int) -> bool:
    """Whether vertex v lies on an edge shared by more than two faces."""
    for h in mesh.vertex_faces(v):
        iv = int(np.flatnonzero(mesh.faces[h] == v)[0])
        if mesh.neighbors[h, iv] == MESH_NON_MANIFOLD or mesh.neighbors[h, (iv + 2) % 3] == MESH_NON_MANIFOLD:
            return True
    return False


def _start_states(mesh: SurfaceMesh, coef: np.ndarray, starts) -> np.ndarray:
    """Initial values (n, 4) on the start faces' patches: y = (u, v, u′, v′), one row a start.

    The flat start point is lifted to the patch at the same barycentric coordinates (those of
    :func:`tapeplan.geometry.mesh.barycentric`, vectorised to the same bits); the start direction
    (as requested, if known) is projected on the patch's tangent plane there
    (:func:`_lift_starts`).
    """
    n = len(starts)
    faces = np.array([int(s.face) for s in starts], dtype=np.int64)
    points = np.array([s.point for s in starts], dtype=float).reshape(n, 3)
    directions = np.array([s.direction if s.requested_direction is None else s.requested_direction for s in starts],
                          dtype=float).reshape(n, 3)
    a, b, c = (mesh.vertices[mesh.faces[faces, i]] for i in range(3))
    e1, e2, r = b - a, c - a, points - a
    dot = lambda u, w: np.sum(u * w, axis=1)
    g = np.empty((n, 2, 2))
    g[:, 0, 0], g[:, 0, 1], g[:, 1, 1] = dot(e1, e1), dot(e1, e2), dot(e2, e2)
    g[:, 1, 0] = g[:, 0, 1]
    uv = np.linalg.solve(g, np.column_stack((dot(r, e1), dot(r, e2)))[:, :, None])[:, :, 0]
    ys = np.empty((n, 4))
    _lift_starts(coef, faces, np.column_stack((1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1])), directions, ys)
    return ys


@njit(cache=True)
def _lift_starts(coef, faces, bary, directions, ys):
    """The start states ys (n, 4) from barycentric coordinates in the start faces: within
    EPS_START of an edge on it, of a corner on the corner; the direction projected on the
    patch's tangent plane, the state's velocity of unit speed."""
    b = np.empty(3)
    for q in range(faces.shape[0]):
        for i in range(3):
            b[i] = 0.0 if bary[q, i] < EPS_START else bary[q, i]
        b /= b[0] + b[1] + b[2]
        top = max(b[0], b[1], b[2])
        if top > 1.0 - EPS_START:
            for i in range(3):
                b[i] = 1.0 if b[i] == top else 0.0
        _, su, sv, nrm = patch_frame(coef[faces[q]], b[1], b[2])
        d = directions[q]
        ds = _param_velocity(su, sv, _unit(d - _dot(d, nrm) * nrm))
        ys[q, 0], ys[q, 1], ys[q, 2], ys[q, 3] = b[1], b[2], ds[0], ds[1]


def default_transition_cap(path_length_mm: float, geo: SmoothGeometry) -> int:
    """Generous cap on face transitions (:meth:`TraceTolerances.transition_cap` per shortest edge)."""
    return SMOOTH_TOLERANCES.transition_cap(path_length_mm, geo.min_edge_mm)

# Why _passes returned (its first value).
_RUN_END, _RUN_CAP, _RUN_BOUNDARY, _RUN_NON_MANIFOLD, _RUN_VERTEX, _RUN_NODES = 0, 1, 2, 3, 4, 5
_RUN_STATUS = {_RUN_END: OK, _RUN_CAP: ITERATION_CAP, _RUN_BOUNDARY: BOUNDARY, _RUN_NON_MANIFOLD: NON_MANIFOLD}


@njit(cache=True)
def _passes(coef, step_mm, vertices, faces, neighbors, f, y, p, j, slide_i, transitions, passes, max_passes,
            max_transitions, last_vertex, p_last_vertex, p_start, k0s, k1s, slopes, p_end_piece, A, B, C, sample_p, k,
            out_p, out_pts, out_tan, out_nrm, out_face, node_p, node_x, node_n):
    """The passes of :func:`trace_smooth` from face f, state y (updated in place) at arc length p on
    path piece j: each integrates on one patch (:func:`_advance`, writing the samples it reaches
    from row k) to the piece's end or an exit, then crosses the edge, slides along it or moves on
    to the next piece, as the tracer's loop does; every edge reached is a node (into node_p,
    node_x and node_n, (before, after)).  ``slide_i`` ≥ 0 while sliding along that edge of f.

    Returns (why, f, p, j, slide_i, k, transitions, passes, nodes, v): why _RUN_END at the path's
    end, _RUN_CAP when a cap is used up (passes, transitions, steps) or the integration fails,
    _RUN_BOUNDARY / _RUN_NON_MANIFOLD at such an edge, _RUN_NODES when the node buffer is full,
    _RUN_VERTEX at an exit through vertex v (its transition is the caller's; y is the exit)."""
    n_pieces = p_start.shape[0]
    nodes = 0
    v = -1
    why = _RUN_CAP
    while passes < max_passes:
        if nodes == node_p.shape[0]:
            why = _RUN_NODES
            break
        passes += 1
        h_max = step_mm[f]
        kappa_max = max(abs(k0s[j]), abs(k1s[j]))
        if kappa_max > 0.0:
            h_max = min(h_max, STEP_TURN_RAD / kappa_max)
        p_stop = p_end_piece[j]
        if slide_i >= 0:  # revisit the sliding decision now and then
            p_stop = min(p_stop, p + max(SLIDE_CHUNK_FRACTION * _edge_length(vertices, faces, f, slide_i),
                                         MIN_SLIDE_CHUNK_MM))
        code, p, k, i_exit = _advance(coef[f], y, p, p_stop, h_max, k0s[j], slopes[j], p_start[j], A, B, C, sample_p,
                                      k, f, out_p, out_pts, out_tan, out_nrm, out_face, MAX_STEPS_PER_FACE, slide_i)
        if code == _REACHED:
            if p >= p_end_piece[j]:
                if j + 1 == n_pieces:
                    why = _RUN_END
                    break
                j += 1
            if slide_i >= 0:
                if _bary(y, slide_i) > 0.0:
                    slide_i = -1  # the curve has turned into f by itself
                    continue
                g, y_g, i_g = _cross_edge(coef, faces, neighbors, f, y, slide_i)
                out_f, out_g, _ = _attracting_edge(coef, f, y, slide_i, g, y_g, i_g,
                                                   _curvature_at(p_start, k0s, slopes, p))
                if not out_f:
                    slide_i = -1  # f takes the curve: integrate on freely
                elif not out_g:  # g takes it: cross, along the edge
                    x_f, _, _, n_f = patch_frame(coef[f], y[0], y[1])
                    f, slide_i = g, -1
                    y[:] = y_g
                    node_p[nodes] = p
                    node_x[nodes] = x_f
                    node_n[nodes, 0] = n_f
                    node_n[nodes, 1] = patch_frame(coef[f], y[0], y[1])[3]
                    nodes += 1
                    transitions += 1
                    if transitions > max_transitions:
                        break
            continue
        slide_i = -1
        if code != _EXITED:
            break
        x, _, _, nrm = patch_frame(coef[f], y[0], y[1])
        b = _state_bary(y)
        e = (i_exit + 1) % 3
        corner = e if b[e] >= b[(e + 1) % 3] else (e + 1) % 3
        # A vertex transition, unless the last one left this same vertex without progress
        # (the tangent ran along the chosen corner's edge and curved out): then cross the edge.
        if b[corner] > 1.0 - EPS_VERTEX and not (faces[f, corner] == last_vertex and p - p_last_vertex <= ROOT_TOL_MM):
            why, v = _RUN_VERTEX, faces[f, corner]
            break
        g, y_g, i_g = _cross_edge(coef, faces, neighbors, f, y, i_exit)
        if g >= 0:
            out_f, out_g, hop = _attracting_edge(coef, f, y, i_exit, g, y_g, i_g,
                                                 _curvature_at(p_start, k0s, slopes, p))
            if out_f and out_g and hop < SLIDE_HOP_FRACTION * _edge_length(vertices, faces, f, i_exit):
                _slide_project(coef[f], y, i_exit)  # slide on in f
                slide_i = i_exit
                continue
        # The normal after it once the next face is known.
        node_p[nodes] = p
        node_x[nodes] = x
        node_n[nodes, 0] = nrm
        node_n[nodes, 1] = nrm
        nodes += 1
        transitions += 1
        if transitions > max_transitions:
            break
        if g < 0:
            why = _RUN_NON_MANIFOLD if g == MESH_NON_MANIFOLD else _RUN_BOUNDARY
            break
        f = g
        y[:] = y_g
        node_n[nodes - 1, 1] = patch_frame(coef[f], y[0], y[1])[3]
    return why, f, p, j, slide_i, k, transitions, passes, nodes, v


@njit(cache=True)
def _passes_ends(coef, step_mm, vertices, faces, neighbors, start_faces, start_ys, max_passes, max_transitions,
                 p_start, k0s, k1s, slopes, p_end_piece, A, B, C, L, ends, done):
    """Many traces of one path sampled only at its end L, each from its start face and state, in
    one call: the passes of :func:`trace_smooth` by :func:`_passes`, as that tracer takes them.
    A trace that reaches a vertex is left to the tracer (done[k] False: the vertex transition
    is Python's); the others' end points go to ends[k], NaN where they stop early."""
    sample_p = np.array([L])
    out_p, out_pts, out_tan, out_nrm = np.empty(2), np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3))
    out_face = np.empty(2, dtype=np.int64)
    node_p, node_x, node_n = np.empty(64), np.empty((64, 3)), np.empty((64, 2, 3))
    for q in range(start_faces.shape[0]):
        # The counters start as int64, not as literal constants: a literal argument makes numba
        # compile _passes (and what it calls) once more for it, a minute of the cold start.
        zero = np.int64(0)
        f, y, p, j, slide_i, k, transitions, passes = start_faces[q], start_ys[q].copy(), 0.0, zero, zero - 1, \
            zero, zero, zero
        why = _RUN_NODES
        while why == _RUN_NODES:
            why, f, p, j, slide_i, k, transitions, passes, _, _ = _passes(
                coef, step_mm, vertices, faces, neighbors, f, y, p, j, slide_i, transitions, passes, max_passes,
                max_transitions, zero - 1, np.float64(-1.0), p_start, k0s, k1s, slopes, p_end_piece, A, B, C,
                sample_p, k, out_p, out_pts, out_tan, out_nrm, out_face, node_p, node_x, node_n)
        done[q] = why != _RUN_VERTEX
        if why == _RUN_END:
            ends[q] = out_pts[0]


# --------------------------------------------------------------------------- tracer


def _piece_arrays(path: PlanarPath) -> tuple[np.ndarray, ...]:
    """The planar path's pieces as the kernels read them, contiguous float64: their starts (mm),
    κg at their starts and ends (1/mm), κg's slope (1/mm²) and their ends (mm; the last at L)."""
    p_end = path.p_start + path.length
    p_end[-1] = path.total_length
    return tuple(np.ascontiguousarray(a, dtype=np.float64)
                 for a in (path.p_start, path.k0, path.k1, (path.k1 - path.k0) / path.length, p_end))


def _max_passes(path: PlanarPath, max_transitions: int) -> int:
    """Every pass makes a transition, ends a piece or slides a chunk of at least
    MIN_SLIDE_CHUNK_MM: so many passes can only mean something spins."""
    return 4 * max_transitions + 4 * path.n_pieces + int(path.total_length / MIN_SLIDE_CHUNK_MM) + 100


def trace_smooth(mesh: SurfaceMesh, geo: SmoothGeometry, path: PlanarPath, start: SurfaceStart,
                 sample_p: np.ndarray, max_transitions: int | None = None) -> TraceResult:
    """Map ``path`` onto the smooth (Phong) surface ``geo`` of ``mesh`` from ``start`` (Algorithm 1).

    Solves eq. (14) with the imposed geodesic curvature κg(p) = path.curvature(p)
    (1/mm) from the start point lifted onto the smooth surface, with the start
    direction projected on its tangent plane.  Arc length p (mm) is measured on the
    smooth surface.

    Args:
        geo: the mesh's patches (:func:`tapeplan.geometry.smooth_surface.build_smooth_geometry`).
        sample_p: ascending arc lengths in [0, L] (mm) where the result is sampled.
        max_transitions: cap on face transitions (default :func:`default_transition_cap`).

    Returns:
        TraceResult with samples at every requested p up to end_p; when the trace stops
        early (BOUNDARY, NON_MANIFOLD, ITERATION_CAP) a last sample is added at end_p,
        the stop.  Nodes are the start, every edge or vertex reached (also the one the
        trace stops at) and the end.  As in the flat model, the transition that exceeds
        the cap is counted in faces_crossed.  A degenerate patch (the integration fails)
        also stops with ITERATION_CAP.
    """
    coef = geo.coef
    rec = TraceRecorder(sample_p)
    L = path.total_length
    if max_transitions is None:
        max_transitions = default_transition_cap(L, geo)
    pieces = _piece_arrays(path)
    rk_a, rk_b, rk_c = _dop853_tableau()
    f = int(start.face)
    y = _start_states(mesh, coef, [start])[0]
    x0, _, _, n0 = patch_frame(coef[f], y[0], y[1])
    rec.node(0.0, x0, n0, n0)
    p, j, slide_i, passes = 0.0, 0, -1, 0
    transitions = vertex_hits = 0
    last_vertex, p_last_vertex = -1, -1.0
    max_passes = _max_passes(path, max_transitions)
    node_p, node_x, node_n = np.empty(256), np.empty((256, 3)), np.empty((256, 2, 3))
    while True:
        # The passes over edges and path pieces, compiled (_passes; the kernel writes the samples
        # it reaches into the recorder's rows itself); a vertex here.
        why, f, p, j, slide_i, rec.count, transitions, passes, n_nodes, v = _passes(
            coef, geo.step_mm, mesh.vertices, mesh.faces, mesh.neighbors, f, y, p, j, slide_i, transitions, passes,
            max_passes, max_transitions, last_vertex, p_last_vertex, *pieces, rk_a, rk_b, rk_c, rec.sample_p,
            rec.count, rec.p, rec.points, rec.tangents, rec.normals, rec.faces, node_p, node_x, node_n)
        for k in range(n_nodes):
            rec.node(float(node_p[k]), node_x[k], node_n[k, 0].copy(), node_n[k, 1].copy())
        if why == _RUN_NODES:
            continue
        if why != _RUN_VERTEX:
            status = _RUN_STATUS[why]
            break
        x, su, sv, nrm = patch_frame(coef[f], y[0], y[1])
        rec.node(p, x, nrm, nrm)  # the normal after it once the next face is known
        transitions += 1
        if transitions > max_transitions:
            status = ITERATION_CAP
            break
        g, y_g = _through_vertex(mesh, geo, v, su * y[2] + sv * y[3], nrm, f)
        if g is None:
            status = NON_MANIFOLD if _on_non_manifold_edge(mesh, v) else BOUNDARY
            break
        vertex_hits += 1
        last_vertex, p_last_vertex = v, p
        f, y = g, y_g
        rec.set_after(patch_frame(coef[f], y[0], y[1])[3])

    end_p = L if status == OK else p

    def stop_row():
        row = np.empty((3, 3))
        face = np.empty(1, dtype=np.int64)
        _emit(coef[f], y, f, 0, row[0:1], row[1:2], row[2:3], face)
        return row[0], row[1], row[2], face[0]

    def end_node():
        x_end, _, _, n_end = patch_frame(coef[f], y[0], y[1])
        return x_end, n_end

    return rec.finish(status, end_p, stop_row, end_node, transitions, vertex_hits)


def trace_smooth_ends(mesh: SurfaceMesh, geo: SmoothGeometry, path: PlanarPath, starts) -> np.ndarray:
    """The end points (n, 3) of ``path`` mapped from each of ``starts`` (:func:`trace_smooth`,
    sampled only at the path's end), NaN where a trace stops early.

    One compiled call (:func:`_passes_ends`) takes every trace by the tracer's own passes
    (:func:`_passes`), so their ends are the tracer's to the bit; those that reach a vertex
    (rare: an exit within EPS_VERTEX of a corner) are traced by :func:`trace_smooth`.
    """
    L = path.total_length
    n = len(starts)
    start_faces = np.array([int(s.face) for s in starts], dtype=np.int64)
    start_ys = _start_states(mesh, geo.coef, starts)
    max_transitions = default_transition_cap(L, geo)
    ends, done = np.full((n, 3), np.nan), np.zeros(n, dtype=np.bool_)
    _passes_ends(geo.coef, geo.step_mm, mesh.vertices, mesh.faces, mesh.neighbors, start_faces, start_ys,
                 _max_passes(path, max_transitions), max_transitions, *_piece_arrays(path), *_dop853_tableau(), L,
                 ends, done)
    sample = np.array([L])
    for k in np.flatnonzero(~done):
        res = trace_smooth(mesh, geo, path, starts[k], sample)
        ends[k] = res.points[-1] if res.status == OK else np.nan
    return ends

"""The controller path: C³ position spline, cumulative-quaternion normals, contact frames.

From the mapped samples (C⁰ at triangle edges) to the smooth path the controller
follows (paper Sec. V-B):

* positions: a quintic B-spline (C⁴) interpolating the samples, then re-fitted
  through points equidistant in its own arc length so that ‖π′‖ = 1;
* normals: a unit-quaternion B-spline in the cumulative form of Kim, Kim and Shin
  (1995), q(s) = q₀ ∏ᵢ exp(ωᵢ B̃ᵢ(s)), with ωᵢ the relative rotations between
  consecutive sample orientations and B̃ᵢ the cumulative B-spline basis functions;
  π_n(s) = q(s) ẑ is unit by construction, C⁴ and has analytic derivatives;
* the surface-based orthonormalised frame, eq. (37), and the discrete-time parallel
  contact frame, eq. (38), with e1(0) = π′(0);
* along the path κg (Remark 3), the angle φ between π′ and e1, the lateral and
  geodesic positions and ξ1 (eqs. (10), (11), (26)/(40)).

Units: mm, rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit
from scipy.interpolate import BSpline, make_interp_spline
from scipy.spatial.transform import Rotation

from tapeplan.errors import GeometryError
from tapeplan.geometry.arc_length import cumulative_arc_length, parameter_at_arc_length


#: Degree of the position and quaternion splines (≥ 5 gives C⁴ ⊃ C³).
DEGREE = 5
#: Spacing (mm) of the arc-length re-fit of the position spline.
ARC_LENGTH_REFIT_MM = 0.25
#: Step (mm) of the discrete parallel contact frame, eq. (38), when tabulated.
FRAME_STEP_MM = 0.05
#: Gauss–Legendre points per sample interval of a spline's arc length.
ARC_GAUSS_ORDER = 10
#: Consecutive sample normals turning by more than this (degrees) are the two sides of a rim
#: or an edge thinner than the step, not a surface the roll can follow.  Above it the
#: smallest rotation between them is ill-defined (at 180° its axis is undefined).
MAX_NORMAL_TURN_DEG = 120.0


@dataclass(frozen=True)
class QuaternionSpline:
    """Cumulative-form unit-quaternion B-spline (Kim, Kim and Shin 1995).

    q(s) = q0 · ∏_{i=1..n} exp(ω_i B̃_i(s)), B̃_i(s) = Σ_{j≥i} B_j(s) for the degree-k
    B-spline basis on ``knots`` (n + 1 basis functions).  ``q0`` is (x, y, z, w),
    ``omega`` (n, 3) rotation vectors (rad), ``knots`` in mm of arc length.
    """

    q0: np.ndarray
    omega: np.ndarray
    knots: np.ndarray
    degree: int

    def _cumulative_basis(self, s, nu: int = 0) -> np.ndarray:
        """(m, n) values (or ν-th derivatives) of B̃_1 … B̃_n at s."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        n_basis = len(self.knots) - self.degree - 1
        eye = np.eye(n_basis)
        basis = BSpline(self.knots, eye, self.degree, extrapolate=False)
        b = np.nan_to_num((basis.derivative(nu) if nu else basis)(np.clip(s, self.knots[0], self.knots[-1])))
        cum = np.cumsum(b[:, ::-1], axis=1)[:, ::-1]  # B̃_i = Σ_{j ≥ i} B_j
        return cum[:, 1:]

    @cached_property
    def _controls(self) -> Rotation:
        """Control orientations R_i = q0 ∏_{j ≤ i} exp(ω_j), i = 0 … n (all factors full)."""
        factors = Rotation.from_rotvec(self.omega.reshape(-1, 3)).as_quat()
        chain = _chained_quaternions(Rotation.from_quat(self.q0).as_quat(), factors, False)
        return Rotation(chain, normalize=False, copy=False)

    def _active(self, s):
        """Per s: index i0 of the last full factor and the (m, k+1) active weights and ω."""
        w = self._cumulative_basis(s)
        n = self.omega.shape[0]
        i0 = np.sum(w >= 1.0 - 1e-15, axis=1)  # factors 1..i0 are complete
        offsets = i0[:, None] + np.arange(self.degree + 1)[None, :]  # factor indices i0+1 … (0-based i0 …)
        valid = offsets < n
        idx = np.minimum(offsets, n - 1)
        weights = np.where(valid, np.take_along_axis(w, idx, axis=1), 0.0)
        return i0, idx, weights

    def rotation(self, s) -> Rotation:
        """Orientations at s (a Rotation of length m).

        Only the degree + 1 factors whose cumulative basis is between 0 and 1 at s
        are multiplied in; the full ones are the precomputed control orientation.
        """
        i0, idx, weights = self._active(s)
        r = self._controls[i0]
        for j in range(idx.shape[1]):
            r = r * Rotation.from_rotvec(weights[:, j:j + 1] * self.omega[idx[:, j]])
        return r

    def normal(self, s) -> np.ndarray:
        """π_n(s) = q(s) ẑ, unit (m, 3)."""
        return self.rotation(s).apply([0.0, 0.0, 1.0])

    def normal_derivative(self, s) -> np.ndarray:
        """dπ_n/ds (1/mm), analytic: the angular velocity of the product of factors.

        Spatial angular velocity Σ_i R_{<i} (ω_i B̃_i′) over the active factors, with
        R_{<i} the product up to factor i (exp(ωB̃) commutes with ω).
        """
        i0, idx, weights = self._active(s)
        n = self.omega.shape[0]
        dw_all = self._cumulative_basis(s, 1)
        dweights = np.where(idx < n, np.take_along_axis(dw_all, idx, axis=1), 0.0)
        dweights[(i0[:, None] + np.arange(idx.shape[1])[None, :]) >= n] = 0.0
        prefix = self._controls[i0]
        omega_spatial = np.zeros((len(i0), 3))
        for j in range(idx.shape[1]):
            om = self.omega[idx[:, j]]
            omega_spatial += prefix.apply(dweights[:, j:j + 1] * om)
            prefix = prefix * Rotation.from_rotvec(weights[:, j:j + 1] * om)
        return np.cross(omega_spatial, prefix.apply([0.0, 0.0, 1.0]))


#: Fixed-point iterations that turn the control normals into an interpolating spline.
INTERPOLATION_ITERATIONS = 4


def fit_quaternion_spline(s: np.ndarray, normals: np.ndarray, degree: int = DEGREE) -> QuaternionSpline:
    """Cumulative quaternion spline through sampled unit normals (s ascending, mm).

    Control orientations are chained by the smallest rotation between consecutive
    control normals (no twist about the normal: only ẑ matters); their relative
    rotations ω_i are the cumulative form's control rotations, with knots placing the
    control orientations at the samples' Greville abscissae.  A B-spline only
    approximates its control points, so the control normals are corrected a few
    times by the rotation that takes the spline's normal at each sample onto the
    sample's normal, which makes the spline interpolate them.
    """
    target = normals / np.linalg.norm(normals, axis=1)[:, None]
    control = target.copy()
    spline = _quaternion_spline_from_controls(s, control, degree)
    for _ in range(INTERPOLATION_ITERATIONS):
        got = spline.normal(s)
        control = _rotate_towards(control, got, target)
        spline = _quaternion_spline_from_controls(s, control, degree)
    return spline


def _rotate_towards(v: np.ndarray, frm: np.ndarray, to: np.ndarray) -> np.ndarray:
    """Apply to each v the smallest rotation taking frm onto to (rows)."""
    axis = np.cross(frm, to)
    ang = np.arctan2(np.linalg.norm(axis, axis=1), np.einsum("ij,ij->i", frm, to))
    norm = np.linalg.norm(axis, axis=1)
    rotvec = np.where(norm[:, None] > 1e-15, axis / np.where(norm > 0, norm, 1)[:, None] * ang[:, None], 0.0)
    out = Rotation.from_rotvec(rotvec).apply(v)
    return out / np.linalg.norm(out, axis=1)[:, None]


def _quaternion_spline_from_controls(s: np.ndarray, normals: np.ndarray, degree: int) -> QuaternionSpline:
    """The cumulative spline whose control orientations carry the given normals."""
    z = np.array([0.0, 0.0, 1.0])
    first = Rotation.align_vectors([normals[0]], [z])[0]
    a, b = normals[:-1], normals[1:]
    axis = np.cross(a, b)
    # a @ b of each pair, summed in its order (the BLAS dot of three numbers adds them so)
    dot = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]
    norm = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(norm, dot)
    turned = ang > 1e-15
    rotvec = np.zeros_like(axis)
    rotvec[turned] = axis[turned] / norm[turned, None] * ang[turned, None]
    # Spatial steps, applied on the left: R_i = exp(rotvec_i) R_{i-1}.
    rotations = _chained_quaternions(first.as_quat(), Rotation.from_rotvec(rotvec).as_quat(), True)
    # In the cumulative (body) form q_i = q_{i-1} exp(ω_i): ω_i = R_{i-1}^{-1} rotvec.
    inverse = Rotation(rotations[:-1], normalize=False, copy=False).inv().as_matrix()
    omegas = np.array([m @ v for m, v in zip(inverse, rotvec)]).reshape(-1, 3)
    knots = _greville_knots(s, degree)
    return QuaternionSpline(q0=first.as_quat(), omega=omegas, knots=knots, degree=degree)


@njit(cache=True)
def _chained_quaternions(q0, factors, on_left):
    """(n + 1, 4) unit quaternions (x, y, z, w): q0, then each the last composed with the next of
    ``factors`` (n, 4), on the left (factor · last) or on the right (last · factor), each
    product normalised — scipy's ``Rotation.__mul__``, with its products and normalisation
    written in the same order of operations (the same bits, without its per-call cost)."""
    n = factors.shape[0]
    out = np.empty((n + 1, 4))
    out[0] = q0
    for i in range(n):
        if on_left:
            p, q = factors[i], out[i]
        else:
            p, q = out[i], factors[i]
        cx = p[1] * q[2] - p[2] * q[1]
        cy = p[2] * q[0] - p[0] * q[2]
        cz = p[0] * q[1] - p[1] * q[0]
        x = p[3] * q[0] + q[3] * p[0] + cx
        y = p[3] * q[1] + q[3] * p[1] + cy
        z = p[3] * q[2] + q[3] * p[2] + cz
        w = p[3] * q[3] - p[0] * q[0] - p[1] * q[1] - p[2] * q[2]
        norm = np.sqrt(x * x + y * y + z * z + w * w)
        out[i + 1, 0] = x / norm
        out[i + 1, 1] = y / norm
        out[i + 1, 2] = z / norm
        out[i + 1, 3] = w / norm
    return out


def _greville_knots(s: np.ndarray, degree: int) -> np.ndarray:
    """Clamped knots whose Greville abscissae (control positions) are the samples s."""
    n = len(s)
    if n <= degree:
        raise ValueError(f"needs more than {degree} samples")
    # Averaging in reverse (de Boor): interior knots from moving averages of s.
    inner = np.array([np.mean(s[j:j + degree]) for j in range(1, n - degree)])
    return np.concatenate((np.full(degree + 1, s[0]), inner, np.full(degree + 1, s[-1])))


@dataclass(frozen=True)
class ControllerPath:
    """Smooth, arc-length parametrised path and normal field for the controller.

    ``position`` is a BSpline π(s), s ∈ [0, length] mm, ‖π′‖ = 1; ``normal`` the
    quaternion spline of π_n.
    """

    position: BSpline
    normal: QuaternionSpline
    length_mm: float

    def orthonormal_frame(self, s) -> np.ndarray:
        """Surface-based orthonormalised frame (ẽ1, ẽ2, ẽ3), eq. (37): (m, 3, 3) rows."""
        e1 = self.position.derivative(1)(s)
        e1 = e1 / np.linalg.norm(e1, axis=1)[:, None]
        n = self.normal.normal(s)
        e3 = n - np.einsum("ij,ij->i", n, e1)[:, None] * e1
        e3 /= np.linalg.norm(e3, axis=1)[:, None]
        return np.stack((e1, np.cross(e3, e1), e3), axis=1)


def check_normal_turns(p: np.ndarray, normals: np.ndarray, limit_deg: float = MAX_NORMAL_TURN_DEG) -> None:
    """GeometryError (exit 3, with p) where consecutive sample normals turn by more than
    ``limit_deg``: the path ran over a rim or a thin edge onto the other side of the part.

    A safety net under the tracers' crease stops: without it, two opposite normals made the
    quaternion fit divide by a zero rotation axis ("zero norm quaternions", exit 1)."""
    n = normals / np.linalg.norm(normals, axis=1)[:, None]
    turn = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n[1:], n[:-1]), -1.0, 1.0)))
    bad = np.flatnonzero(turn > limit_deg)
    if bad.size:
        k = int(bad[0])
        raise GeometryError(
            f"the path runs over a rim or an edge onto the other side of the part between p = {p[k]:.3f} "
            f"and {p[k + 1]:.3f} mm (the surface normal turns by {turn[k]:.1f}° from one sample to the next, "
            f"more than {limit_deg:g}°): no roll can follow it; shorten the tape so that it ends before "
            f"p = {p[k]:.3f} mm or move its start", p=float(p[k]))


def controller_path(p: np.ndarray, points: np.ndarray, normals: np.ndarray) -> ControllerPath:
    """Interpolate mapped samples (p equidistant, mm) into the controller path (Sec. V-B).

    Normals turning by more than :data:`MAX_NORMAL_TURN_DEG` between samples are a
    GeometryError (:func:`check_normal_turns`)."""
    check_normal_turns(p, normals)
    first = make_interp_spline(p, points, k=DEGREE)
    arc = _arc_at(first, p)
    # Points equidistant in the first spline's own arc length, re-fitted against it.
    # At least 2·degree + 1 of them: a path shorter than 5 × 0.25 mm would not make a quintic.
    s = np.linspace(0.0, arc[-1], max(int(np.ceil(arc[-1] / ARC_LENGTH_REFIT_MM)) + 1, 2 * DEGREE + 1))
    position = make_interp_spline(s, arc_length_points(first, p, s), k=DEGREE)
    # Normals sit at the samples' arc length.
    normal = fit_quaternion_spline(arc, normals)
    return ControllerPath(position=position, normal=normal, length_mm=float(arc[-1]))


def _speed(spline: BSpline):
    """|dr/dp| of ``spline`` as a function of parameters (n,) → (n,)."""
    d1 = spline.derivative(1)
    return lambda u: np.linalg.norm(d1(u), axis=1)


def _arc_at(spline: BSpline, p: np.ndarray) -> np.ndarray:
    """Arc length of ``spline`` from p[0] to each p (Gauss–Legendre per interval)."""
    return cumulative_arc_length(_speed(spline), p, ARC_GAUSS_ORDER)


def arc_length_points(spline: BSpline, p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points of ``spline`` (over parameter p) at its own arc lengths s
    (:func:`tapeplan.geometry.arc_length.parameter_at_arc_length`)."""
    speed = _speed(spline)
    arc = cumulative_arc_length(speed, p, ARC_GAUSS_ORDER)
    return spline(parameter_at_arc_length(speed, p, arc, s, ARC_GAUSS_ORDER))


def parallel_contact_frame(path: ControllerPath, s: np.ndarray) -> np.ndarray:
    """Discrete-time parallel contact frame, eq. (38), at s (ascending, s[0] = 0).

    e3_k = ẽ3(s_k); e1_k = (e1_{k−1} − (e3_k·e1_{k−1}) e3_k)/√(1 − (e3_k·e1_{k−1})²);
    e2_k = e3_k × e1_k; e1_0 = ẽ1(s_0).  Evaluated on a grid of FRAME_STEP_MM and
    read off at s.  Returns (m, 3, 3): rows e1, e2, e3.
    """
    return _frame_at(_frame_grid(path, s), s)


def _frame_grid(path: ControllerPath, s: np.ndarray):
    """Eq. (38) on the FRAME_STEP_MM grid joined with s and the end: (grid, e1, e3)."""
    grid = np.union1d(np.arange(0.0, path.length_mm, FRAME_STEP_MM), np.append(s, path.length_mm))
    e3 = path.orthonormal_frame(grid)[:, 2]
    e1 = _transported_e1(path.orthonormal_frame(grid[:1])[0, 0], np.ascontiguousarray(e3))
    return grid, e1, e3


def _frame_at(on_grid, s: np.ndarray) -> np.ndarray:
    """The frame of ``_frame_grid`` read off at s (each s a grid point): (m, 3, 3)."""
    grid, e1, e3 = on_grid
    idx = np.searchsorted(grid, s)
    e1s, e3s = e1[idx], e3[idx]
    return np.stack((e1s, np.cross(e3s, e1s), e3s), axis=1)


@njit(cache=True)
def _transported_e1(e1_first, e3):
    """e1 along the grid by eq. (38)'s projection step, from ``e1_first``: each e1 the last one
    less its part along the next e3, normalised.  The dot products and norms are summed in the
    order numpy's of three numbers sum them (the same bits as the step in numpy)."""
    n = e3.shape[0]
    e1 = np.empty((n, 3))
    e1[0] = e1_first
    for k in range(1, n):
        d = e3[k, 0] * e1[k - 1, 0] + e3[k, 1] * e1[k - 1, 1] + e3[k, 2] * e1[k - 1, 2]
        v0 = e1[k - 1, 0] - d * e3[k, 0]
        v1 = e1[k - 1, 1] - d * e3[k, 1]
        v2 = e1[k - 1, 2] - d * e3[k, 2]
        norm = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        e1[k, 0] = v0 / norm
        e1[k, 1] = v1 / norm
        e1[k, 2] = v2 / norm
    return e1


@dataclass(frozen=True)
class PathQuantities:
    """Quantities along a controller path at arc lengths s (mm): κg (1/mm, Remark 3), φ =
    ∠(e1, π′) (rad), and the lateral and geodesic positions (mm, eqs. (10), (11)); ξ1 is the
    geodesic position (eq. (26))."""

    kappa_g: np.ndarray
    phi: np.ndarray
    lateral: np.ndarray
    geodesic: np.ndarray

    @property
    def xi1(self) -> np.ndarray:
        return self.geodesic


def path_quantities(path: ControllerPath, s: np.ndarray, frame: np.ndarray) -> PathQuantities:
    """κg (Remark 3), φ = ∠(e1, π′), lateral/geodesic positions and ξ1 (eqs. (10), (11), (26)).

    ``frame`` is the parallel contact frame at s.  The integrals use the composite
    trapezoidal rule on a FRAME_STEP_MM grid.
    """
    return _quantities(path, s, frame, _frame_grid(path, s))


def contact_frame_and_quantities(path: ControllerPath, s: np.ndarray) -> tuple[np.ndarray, PathQuantities]:
    """``parallel_contact_frame(path, s)`` and ``path_quantities`` at s from one pass of eq. (38)
    along the grid (both walk the same grid: the FRAME_STEP_MM steps joined with s)."""
    on_grid = _frame_grid(path, s)
    frame = _frame_at(on_grid, s)
    return frame, _quantities(path, s, frame, on_grid)


def _quantities(path: ControllerPath, s: np.ndarray, frame: np.ndarray, on_grid) -> PathQuantities:
    d1 = path.position.derivative(1)(s)
    d2 = path.position.derivative(2)(s)
    e3 = path.orthonormal_frame(s)[:, 2]
    kappa_g = np.einsum("ij,ij->i", e3, np.cross(d1, d2))
    e1 = frame[:, 0]
    phi = np.arctan2(np.einsum("ij,ij->i", np.cross(e1, d1), frame[:, 2]), np.einsum("ij,ij->i", e1, d1))
    # Eq. (38)'s grid joined with s is its own grid: the frames at its points are those walked.
    grid = on_grid[0]
    fg = _frame_at(on_grid, grid)
    dg = path.position.derivative(1)(grid)
    cos_phi = np.einsum("ij,ij->i", fg[:, 0], dg)
    sin_phi = np.einsum("ij,ij->i", np.cross(fg[:, 0], dg), fg[:, 2])
    integ = lambda f: np.concatenate(([0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(grid))))
    idx = np.searchsorted(grid, s)
    return PathQuantities(kappa_g=kappa_g, phi=phi, lateral=integ(sin_phi)[idx], geodesic=integ(cos_phi)[idx])


def spline_document(path: ControllerPath) -> dict:
    """Everything a controller needs to evaluate π(s), its derivatives and π_n(s) (JSON-ready).

    Position: scipy/de Boor B-spline, clamped knots (mm), coefficients (mm), degree; the
    parameter is arc length s ∈ [0, length_mm].  Normal: cumulative quaternion spline
    q(s) = q0 ∏ exp(ω_i B̃_i(s)) on its own clamped knots, q0 as (x, y, z, w), ω_i as
    rotation vectors (rad) in the body frame; π_n = q ẑ q*.
    """
    pos = path.position
    return {"parameter": "arc length s, mm", "length_mm": path.length_mm,
            "position": {"degree": int(pos.k), "knots": pos.t, "coefficients": pos.c},
            "normal": {"form": "cumulative quaternion B-spline (Kim, Kim and Shin 1995)",
                       "degree": path.normal.degree, "knots": path.normal.knots,
                       "q0_xyzw": path.normal.q0, "omega_rotvec": path.normal.omega}}


def interpolation_quality(path: ControllerPath, p, points, normals) -> dict:
    """Largest position (mm) and orientation (mrad) error of the controller path against
    mapped samples (p, points, normals), the orientation being that of ẽ3, eq. (37)."""
    s = np.clip(p, 0.0, path.length_mm)
    pos = np.linalg.norm(path.position(s) - points, axis=1)
    e3 = path.orthonormal_frame(s)[:, 2]
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", e3, normals / np.linalg.norm(normals, axis=1)[:, None]), -1, 1))
    return {"max_position_error_mm": float(pos.max()), "max_orientation_error_mrad": float(ang.max() * 1e3)}


def controller_path_from_document(doc: dict) -> ControllerPath:
    """The inverse of ``spline_document``: rebuild the controller path from its JSON form."""
    pos, nrm = doc["position"], doc["normal"]
    position = BSpline(np.asarray(pos["knots"], float), np.asarray(pos["coefficients"], float), int(pos["degree"]))
    normal = QuaternionSpline(q0=np.asarray(nrm["q0_xyzw"], float), omega=np.asarray(nrm["omega_rotvec"], float),
                              knots=np.asarray(nrm["knots"], float), degree=int(nrm["degree"]))
    return ControllerPath(position=position, normal=normal, length_mm=float(doc["length_mm"]))

"""Kinematic path following: the joint motion that keeps the output on desired path coordinates.

A position-level version of the paper's controller for planning: at each sample the
coordinates ξ(q) are measured as in (25)–(32) (projection (39), ξ1 by (26)), and one
Newton step of the task, δq = Ĵ⁺ (ξ^d − ξ) with Ĵ = L J and the right pseudo-inverse
Ĵ⁺ = Ĵᵀ(ĴĴᵀ)⁻¹ of (33), moves q; the one-dimensional nullspace is held near q0 by
the projected PD law (36).  Kinematically (no dynamics) the PD law's slow mode is a
first-order pull with rate K_n/D_n, so the nullspace step is
(I − Ĵ⁺Ĵ)(−(K_n/D_n) Δt (q − q0)).  SI: m, rad, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from tapeplan.robot.kinematics import (ArmChain, Setup, body_jacobian_into, chain_poses_into, frame_pose_into,
                                      tool_in_object_into, tool_jacobian_in_object_into)
from tapeplan.robot.path_coordinates import (PathTable, coordinate_map_into, coordinates_into, evaluate_path_into,
                                             project_into, rotation_matrix_into, rotation_vector)
from tapeplan.small_linalg import cholesky_into, cholesky_substitute_into, mm_into

#: A Newton correction on one sample has converged within these (m, rad).
CORRECTION_TOL_M = 1e-5
CORRECTION_TOL_RAD = 1e-4


def coordinate_error(xi_d: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """ξ^d − ξ with the orientation part as the rotation vector between the two orientations."""
    return _coordinate_error(np.asarray(xi_d, dtype=float), np.asarray(xi, dtype=float))


@njit(cache=True)
def _coordinate_error(xi_d, xi):
    return coordinate_error_into(xi_d, xi, np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(6))


@njit(cache=True)
def coordinate_error_into(xi_d, xi, R_d, R, R_e, out):
    """``coordinate_error`` (ξ^d − ξ, m and rad; the simulation's step calls it with its own
    buffers) into ``out`` (6), with the rotations R(ξ^d_o), R(ξ_o) and
    R(ξ^d_o) R(ξ_o)ᵀ formed in ``R_d``, ``R``, ``R_e`` (3×3)."""
    for i in range(3):
        out[i] = xi_d[i] - xi[i]
    rotation_matrix_into(xi_d[3:], R_d)
    rotation_matrix_into(xi[3:], R)
    out[3:] = rotation_vector(mm_into(R_d, R.T, R_e))
    return out


# -- the whole following of a candidate in one compiled call (the start-pose search) ----------

#: ``follow_path``'s outcomes: followed to the end, a residual it cannot follow, a joint limit.
FOLLOWED, CANNOT_FOLLOW, AT_LIMIT = 0, 1, 2


@dataclass(frozen=True)
class FollowedPath:
    """A candidate followed kinematically along the search's samples (``follow_path``): q at each
    sample (rad; after that sample's corrections, the rows up to ``stopped_at``), the coordinates ξ
    measured first at each sample (m, rad), the outcome (FOLLOWED, CANNOT_FOLLOW, AT_LIMIT), the
    sample it stopped at (the number of samples when followed), the tracking residual there (m;
    CANNOT_FOLLOW) or the joint past its limit (AT_LIMIT), and the smallest manipulability
    √det(ĴĴᵀ) over the traverse's samples (phase 2)."""

    qs: np.ndarray
    xi: np.ndarray
    outcome: int
    stopped_at: int
    residual_m: float
    joint: int
    manipulability: float


def follow_path(chain: ArmChain, setup: Setup, table: PathTable, targets: np.ndarray, phase: np.ndarray,
                q_start: np.ndarray, pulls: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray, margin: float,
                corrections: int, max_residual_m: float) -> FollowedPath:
    """Follow the coordinates ``targets`` (n, 6) from ``q_start`` (rad) as the search does, sample
    by sample: measure ξ; from the second sample on, up to ``corrections`` Newton steps (33)
    towards the previous target while the error exceeds CORRECTION_TOL_M, _RAD (``track``),
    stopping where the residual then exceeds ``max_residual_m``; stop where a joint is past its
    limit − ``margin``; then one Newton step towards the sample's target with the nullspace pulled
    to q_start by ``pulls[k]`` (36).  The kinematics are ``chain``'s (compiled, pinocchio's to
    ~1e-15); the rest is ``measure``, ``task_jacobian`` and ``newton_step`` in one compiled loop."""
    t = table
    qs, xi = np.zeros((len(targets), 7)), np.zeros((len(targets), 6))
    outcome, k, residual, joint, manip = _follow_path(
        chain.joint_rotation, chain.joint_translation, chain.flange_in_joint, setup.object_in_flange,
        setup.tool_in_base, t.s, t.position, t.frame, t.tangent, t.frame_rate, t.omega, t.xi1,
        np.ascontiguousarray(targets, dtype=float), np.ascontiguousarray(phase, dtype=np.int64),
        np.asarray(q_start, dtype=float), np.asarray(pulls, dtype=float), q_lower, q_upper, float(margin),
        int(corrections), CORRECTION_TOL_M, CORRECTION_TOL_RAD, float(max_residual_m), qs, xi)
    return FollowedPath(qs=qs, xi=xi, outcome=int(outcome), stopped_at=int(k), residual_m=float(residual),
                        joint=int(joint), manipulability=float(manip))


@njit(cache=True)
def _norm3(v, start):
    return np.sqrt(v[start] * v[start] + v[start + 1] * v[start + 1] + v[start + 2] * v[start + 2])


@njit(cache=True)
def _follow_path(joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid, position, frame, tangent,
                 rate, omega, xi1_table, targets, phase, q_start, pulls, q_lower, q_upper, margin, corrections,
                 tol_m, tol_rad, max_residual, qs, xi_first):
    n, nq = targets.shape[0], q_start.shape[0]
    (R, p, T_bf, T_bo, T_ot, pi, e, d1, de, om, R3, R_d, R_m, R_e, J_f, J_o, J_y, L, J, A, C, rhs, x, xi, err,
     y) = _follower_buffers(nq)
    ad = _flange_twist_to_object(O_in_F)
    q = q_start.copy()
    s_star = 0.0
    manip = np.inf
    for k in range(n):
        s_star = _measure(q, joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid, position,
                          frame, tangent, rate, omega, xi1_table, s_star, R, p, T_bf, T_bo, T_ot, pi, e, d1, de, om,
                          R3, xi)
        xi_first[k] = xi
        if k > 0:
            converged = False
            for i in range(corrections):
                if i > 0:
                    s_star = _measure(q, joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid,
                                      position, frame, tangent, rate, omega, xi1_table, s_star, R, p, T_bf, T_bo,
                                      T_ot, pi, e, d1, de, om, R3, xi)
                coordinate_error_into(targets[k - 1], xi, R_d, R_m, R_e, err)
                if _norm3(err, 0) < tol_m and _norm3(err, 3) < tol_rad:
                    converged = True
                    break
                _task_jacobian(R, p, T_bf, T_ot, ad, pi, e, d1, de, om, y, J_f, J_o, J_y, L, J)
                _newton_step_into(J, err, q, q_start, 0.0, A, C, rhs, x)
            if not converged:
                s_star = _measure(q, joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid,
                                  position, frame, tangent, rate, omega, xi1_table, s_star, R, p, T_bf, T_bo, T_ot,
                                  pi, e, d1, de, om, R3, xi)
                coordinate_error_into(targets[k - 1], xi, R_d, R_m, R_e, err)
                if _norm3(err, 0) > max_residual:
                    return CANNOT_FOLLOW, k, _norm3(err, 0), -1, manip
        qs[k] = q
        for j in range(nq):
            if q[j] < q_lower[j] + margin or q[j] > q_upper[j] - margin:
                return AT_LIMIT, k, 0.0, j, manip
        _task_jacobian(R, p, T_bf, T_ot, ad, pi, e, d1, de, om, y, J_f, J_o, J_y, L, J)
        coordinate_error_into(targets[k], xi, R_d, R_m, R_e, err)
        det = _newton_step_into(J, err, q, q_start, pulls[k], A, C, rhs, x)
        if phase[k] == 2:
            manip = min(manip, np.sqrt(max(det, 0.0)))
    return FOLLOWED, n, 0.0, -1, manip


@njit(cache=True)
def _follower_buffers(nq):
    """The work arrays of ``_measure``, ``_task_jacobian`` and ``_newton_step_into`` for an arm of
    nq joints: the chain's poses (R, p), the flange, object and tool poses, the path's buffers at
    s*, the rotations of the error, the Jacobians and the 6×6 solve's, ξ, the error and y."""
    return (np.empty((nq + 1, 3, 3)), np.empty((nq + 1, 3)), np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4)),
            np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3),
            np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)),
            np.empty((6, nq)), np.empty((6, nq)), np.empty((6, nq)), np.empty((6, 6)), np.empty((6, nq)),
            np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 1)), np.empty((6, 1)), np.empty(6), np.empty(6), np.empty(3))


@njit(cache=True)
def _flange_twist_to_object(O_in_F):
    """The adjoint (6×6) carrying the flange's body twist to O: T_OF = T_FO⁻¹, [[R, [t]× R], [0, R]]."""
    ad = np.zeros((6, 6))
    Rf, tf = O_in_F[:3, :3].T.copy(), np.empty(3)
    for a in range(3):
        tf[a] = -(Rf[a, 0] * O_in_F[0, 3] + Rf[a, 1] * O_in_F[1, 3] + Rf[a, 2] * O_in_F[2, 3])
    for a in range(3):
        for b in range(3):
            ad[a, b] = Rf[a, b]
            ad[3 + a, 3 + b] = Rf[a, b]
            ad[a, 3 + b] = (tf[(a + 1) % 3] * Rf[(a + 2) % 3, b] - tf[(a + 2) % 3] * Rf[(a + 1) % 3, b])
    return ad


def track_targets(chain: ArmChain, setup: Setup, table: PathTable, targets: np.ndarray, q_start: np.ndarray,
                  pulls, tolerance: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """``track`` towards each row of ``targets`` (n, 6; m, rad) in turn from ``q_start`` (rad),
    in one compiled call: per row, one Newton step (33) per entry of ``pulls`` (each its
    nullspace pull to q_start, (36)), stopping from the second step on once both parts of the
    error are below ``tolerance`` (m, rad; (0, 0): every step).  The kinematics are
    ``chain``'s (pinocchio's to ~1e-15).  Returns q after each row's steps (n, 7) and the
    coordinates ξ measured last on each row, before its last step (n, 6)."""
    t = table
    targets = np.ascontiguousarray(targets, dtype=float)
    qs, xi = np.empty((len(targets), 7)), np.empty((len(targets), 6))
    _track_targets(chain.joint_rotation, chain.joint_translation, chain.flange_in_joint, setup.object_in_flange,
                   setup.tool_in_base, t.s, t.position, t.frame, t.tangent, t.frame_rate, t.omega, t.xi1, targets,
                   np.asarray(q_start, dtype=float), np.asarray(pulls, dtype=float), float(tolerance[0]),
                   float(tolerance[1]), qs, xi)
    return qs, xi


@njit(cache=True)
def _track_targets(joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid, position, frame, tangent,
                   rate, omega, xi1_table, targets, q_start, pulls, tol_m, tol_rad, qs, xi_last):
    nq = q_start.shape[0]
    (R, p, T_bf, T_bo, T_ot, pi, e, d1, de, om, R3, R_d, R_m, R_e, J_f, J_o, J_y, L, J, A, C, rhs, x, xi, err,
     y) = _follower_buffers(nq)
    ad = _flange_twist_to_object(O_in_F)
    q = q_start.copy()
    s_star = 0.0
    for k in range(targets.shape[0]):
        for i in range(pulls.shape[0]):
            s_star = _measure(q, joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid, position,
                              frame, tangent, rate, omega, xi1_table, s_star, R, p, T_bf, T_bo, T_ot, pi, e, d1, de,
                              om, R3, xi)
            coordinate_error_into(targets[k], xi, R_d, R_m, R_e, err)
            if i > 0 and _norm3(err, 0) < tol_m and _norm3(err, 3) < tol_rad:
                break
            _task_jacobian(R, p, T_bf, T_ot, ad, pi, e, d1, de, om, y, J_f, J_o, J_y, L, J)
            _newton_step_into(J, err, q, q_start, pulls[i], A, C, rhs, x)
        qs[k] = q
        xi_last[k] = xi


@njit(cache=True)
def _measure(q, joint_rotation, joint_translation, flange_in_joint, O_in_F, T_in_B, grid, position, frame, tangent,
             rate, omega, xi1_table, s_star, R, p, T_bf, T_bo, T_ot, pi, e, d1, de, om, R3, xi):
    """``measure``: the chain's kinematics at q (R, p; the flange T_bf), T in O (18) in T_ot, the
    projection s* (39) warm-started from ``s_star`` and ξ at it; the path's buffers left at s*."""
    chain_poses_into(q, joint_rotation, joint_translation, R, p)
    frame_pose_into(R, p, q.shape[0], flange_in_joint, T_bf)
    tool_in_object_into(T_bf, O_in_F, T_in_B, T_bo, T_ot)
    y_p = T_ot[:3, 3].copy()
    s_star = project_into(grid, position, frame, tangent, rate, omega, y_p, s_star, pi, e, d1, de, om)
    i, w = evaluate_path_into(grid, position, frame, tangent, rate, omega, s_star, pi, e, d1, de, om)
    coordinates_into(xi1_table, i, w, pi, e, T_ot, R3, xi)
    return s_star


@njit(cache=True)
def _task_jacobian(R, p, T_bf, T_ot, ad, pi, e, d1, de, om, y, J_f, J_o, J_y, L, J):
    """Ĵ = L J (32) into ``J`` at the measured state (``_measure``'s buffers)."""
    body_jacobian_into(R, p, T_bf, J_f)
    mm_into(ad, J_f, J_o)
    for a in range(3):
        y[a] = T_ot[a, 3]
    tool_jacobian_in_object_into(J_o, y, J_y)
    coordinate_map_into(pi, e, d1, de, om, y, L)
    mm_into(L, J_y, J)


@njit(cache=True)
def _newton_step_into(J, err, q, q0, pull, A, C, rhs, x):
    """q += Ĵ⁺ (e − Ĵ z) + z with z = −pull (q − q0) (``newton_step``), ĴĴᵀ solved by Cholesky (by
    LU where it is not positive definite enough); returns det(ĴĴᵀ)."""
    m, nq = J.shape[0], J.shape[1]
    z = np.empty(nq)
    for j in range(nq):
        z[j] = -pull * (q[j] - q0[j])
    for a in range(m):
        acc = err[a]
        for j in range(nq):
            acc -= J[a, j] * z[j]
        rhs[a, 0] = acc
        for b in range(a + 1):
            acc = 0.0
            for j in range(nq):
                acc += J[a, j] * J[b, j]
            A[a, b] = acc
            A[b, a] = acc
    if cholesky_into(A, m, C, 0.0):
        cholesky_substitute_into(C, m, rhs, x)
        det = 1.0
        for a in range(m):
            det *= C[a, a] * C[a, a]
    else:
        x[:, :] = np.linalg.solve(A, rhs)
        det = np.linalg.det(A)
    for j in range(nq):
        acc = z[j]
        for a in range(m):
            acc += J[a, j] * x[a, 0]
        q[j] += acc
    return det

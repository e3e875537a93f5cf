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

from tapeplan.robot.kinematics import Setup, output_jacobian, output_pose
from tapeplan.robot.path_coordinates import (PathTable, coordinate_map, coordinates, project, rotation_matrix_into,
                               rotation_vector)
from tapeplan.small_linalg import mm_into

#: A Newton correction on one sample has converged within these (m, rad).
CORRECTION_TOL_M = 1e-5
CORRECTION_TOL_RAD = 1e-4


@dataclass
class FollowState:
    """Where the follower is: q (rad), s* (m) and the pinocchio data it computed with."""

    q: np.ndarray
    s_star: float
    data: object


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


def measure(setup: Setup, table: PathTable, state: FollowState):
    """FK at state.q, the projection s* (warm-started) and ξ; returns (T_ot, ξ)."""
    T = output_pose(setup, state.data, state.q)
    state.s_star = project(table, T[:3, 3], state.s_star)
    return T, coordinates(table, T, state.s_star)


def task_jacobian(setup: Setup, table: PathTable, state: FollowState, T: np.ndarray) -> np.ndarray:
    """Ĵ = L(q) J(q) of eq. (32) (6×7) at the measured state."""
    return coordinate_map(table, T[:3, 3], state.s_star) @ output_jacobian(setup, state.data, state.q, T)


def newton_step(J: np.ndarray, err: np.ndarray, q: np.ndarray, q0: np.ndarray, pull: float) -> np.ndarray:
    """δq = Ĵ⁺ e + (I − Ĵ⁺Ĵ)(−pull (q − q0)), the right pseudo-inverse of (33), (36)."""
    return _newton_step(np.ascontiguousarray(J), np.asarray(err, dtype=float), np.asarray(q, dtype=float),
                        np.asarray(q0, dtype=float), float(pull))


@njit(cache=True)
def _newton_step(J, err, q, q0, pull):
    z = -pull * (q - q0)
    # Ĵ⁺ (e − Ĵ z) + z: the task step plus the part of z in the nullspace of Ĵ.
    return J.T @ np.linalg.solve(J @ J.T, err - J @ z) + z


def track(setup: Setup, table: PathTable, state: FollowState, target: np.ndarray, q0: np.ndarray, pulls,
          tolerance: tuple[float, float] | None = None, check_first: bool = True, measured=None):
    """Newton steps of (33) that move ``state`` (in place) towards the coordinates ``target``,
    the nullspace pulled to ``q0``: one step per entry of ``pulls`` (each its pull, (36)).

    Before each step ξ is measured (the first time ``measured`` = (T_ot, ξ) is used instead,
    when given) and, with a ``tolerance`` (m, rad), the steps stop once both parts of the
    error are below it (not before the first step unless ``check_first``).  Returns the last
    measured (T_ot, ξ), the error there and whether the tolerance stopped the steps.
    """
    for i, pull in enumerate(pulls):
        T, xi = measured if i == 0 and measured is not None else measure(setup, table, state)
        err = coordinate_error(target, xi)
        if (tolerance is not None and (i or check_first) and np.linalg.norm(err[:3]) < tolerance[0]
                and np.linalg.norm(err[3:]) < tolerance[1]):
            return T, xi, err, True
        J = task_jacobian(setup, table, state, T)
        state.q = state.q + newton_step(J, err, state.q, q0, pull)
    return T, xi, err, False

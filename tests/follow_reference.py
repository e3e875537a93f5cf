"""The path follower in Python over pinocchio's kinematics: the reference the compiled
follower (tapeplan.robot.follow: ``follow_path``, ``track_targets``) is tested against, step by
step the same Newton iteration of (33) with the nullspace pull (36).  SI: m, rad."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tapeplan.robot.follow import coordinate_error
from tapeplan.robot.kinematics import Setup, output_jacobian, output_pose
from tapeplan.robot.path_coordinates import PathTable, coordinate_map, coordinates, project


@dataclass
class FollowState:
    """Where the follower is: q (rad), s* (m) and the pinocchio data it computed with."""

    q: np.ndarray
    s_star: float
    data: object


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

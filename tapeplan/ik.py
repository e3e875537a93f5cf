"""Inverse kinematics of the flange: damped least squares on pinocchio's Jacobian (local).

The numeric fallback of the start-pose search (an analytic arm-angle IK for the SRS
structure is the planned fast path).  Works in SI: poses in m, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import Robot

#: Converged when the pose error (log of the relative transform) is below these.
POSITION_TOL_M = 1e-10
ORIENTATION_TOL_RAD = 1e-10
MAX_ITERATIONS = 200
DAMPING = 1e-6


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray
    converged: bool
    iterations: int
    position_error_m: float
    orientation_error_rad: float


def solve_ik(robot: Robot, target: np.ndarray, q0: np.ndarray, max_iterations: int = MAX_ITERATIONS) -> IKResult:
    """Joint angles putting the flange at ``target`` (4×4, base frame), from q0.

    Newton steps on the local (body) pose error e = log(T(q)⁻¹ T*): the body Jacobian
    J maps dq to it, dq = Jᵀ(J Jᵀ + λI)⁻¹ e, the damping λ keeping steps finite near
    singularities; q is clipped to the joint limits, and joints held at a limit leave
    the step to the others.  The 7th degree of freedom stays
    where the minimum-norm steps leave it (near q0).
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    goal = pin.SE3(np.asarray(target, dtype=float))
    q = np.clip(np.asarray(q0, dtype=float), robot.q_lower, robot.q_upper)
    err = np.full(6, np.inf)
    for it in range(1, max_iterations + 1):
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[robot.flange_frame].inverse() * goal).vector
        if np.linalg.norm(err[:3]) < POSITION_TOL_M and np.linalg.norm(err[3:]) < ORIENTATION_TOL_RAD:
            return IKResult(q, True, it, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])))
        J = pin.computeFrameJacobian(model, data, q, robot.flange_frame, pin.ReferenceFrame.LOCAL)
        J = pin.Jlog6(data.oMf[robot.flange_frame].inverse() * goal) @ J
        # Joints held at a limit that the step would push further out are taken out of
        # the step (active set), so the others do the work instead of stalling.
        free = np.ones(7, dtype=bool)
        for _ in range(7):
            Jf = J * free
            dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + DAMPING * np.eye(6), err)
            blocked = free & (((q <= robot.q_lower) & (dq < 0)) | ((q >= robot.q_upper) & (dq > 0)))
            if not blocked.any():
                break
            free &= ~blocked
        q = np.clip(q + dq, robot.q_lower, robot.q_upper)
    return IKResult(q, False, max_iterations, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])))

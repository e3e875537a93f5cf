"""Inverse kinematics of the flange: damped least squares on pinocchio's Jacobian (local).

The closed-form arm-angle IK of the SRS arm (``srs_ik``) is the start-pose search's fast
path; the damped least squares solver is the numeric fallback (the naive start).
Works in SI: poses in m, angles in rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tapeplan.robot.model import DH_ALPHA, DH_D, Robot, dh_flange_pose, flange_pose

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
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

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


#: The eight IK branches of the SRS arm: signs of the shoulder (A2), elbow (A4) and wrist (A6).
BRANCHES = tuple((s, e, w) for s in (1, -1) for e in (1, -1) for w in (1, -1))


def dh_flange_offset(robot: Robot) -> np.ndarray:
    """Constant rotation from the DH end frame to the URDF flange frame (FK at q = 0)."""
    return dh_flange_pose(np.zeros(7))[:3, :3].T @ flange_pose(robot, np.zeros(7))[:3, :3]


def _spherical(u: np.ndarray, sign: int) -> tuple[float, float]:
    """Angles (a, b) with u = (cos a sin b, sin a sin b, cos b) and sign(b) = sign."""
    b = sign * np.arccos(np.clip(u[2], -1.0, 1.0))
    if abs(np.sin(b)) < 1e-12:  # on the axis: a is free, keep it 0
        return 0.0, float(b)
    return float(np.arctan2(u[1] / np.sin(b), u[0] / np.sin(b))), float(b)


def _wrap_into(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """q shifted by multiples of 2π into [lower, upper] where that is possible."""
    q = (q + np.pi) % (2 * np.pi) - np.pi
    q = np.where(q < lower, q + 2 * np.pi, q)
    return np.where(q > upper, q - 2 * np.pi, q)


def _arm_angle_reference(u: np.ndarray) -> np.ndarray:
    """Unit direction ⟂ u from which the arm angle is measured: the base z axis's part ⟂ u."""
    ref = np.array([0.0, 0.0, 1.0]) - u[2] * u
    if np.linalg.norm(ref) < 1e-9:  # wrist straight above or below the shoulder
        ref = np.array([1.0, 0.0, 0.0]) - u[0] * u
    return ref / np.linalg.norm(ref)


def arm_angle(q: np.ndarray) -> tuple[float, tuple]:
    """The arm angle ψ (rad) and branch (signs of A2, A4, A6) of a configuration: the inverse
    of ``srs_ik``'s parametrisation (srs_ik(FK(q), *arm_angle(q)) = q)."""
    q = np.asarray(q, dtype=float)
    d_bs, d_se, d_wf = DH_D[0], DH_D[2], DH_D[6]

    T = dh_flange_pose(q)
    p_w = T[:3, 3] - d_wf * T[:3, 2]
    x_sw = p_w - np.array([0.0, 0.0, d_bs])
    u = x_sw / np.linalg.norm(x_sw)
    elbow = d_se * np.array([np.cos(q[0]) * np.sin(q[1]), np.sin(q[0]) * np.sin(q[1]), np.cos(q[1])])
    radial = elbow - (elbow @ u) * u
    ref = _arm_angle_reference(u)
    psi = float(np.arctan2(radial @ np.cross(u, ref), radial @ ref))
    sign = lambda x: 1 if x >= 0 else -1
    return psi, (sign(q[1]), sign(q[3]), sign(q[5]))


def reach_excess_m(robot: Robot, target: np.ndarray) -> float:
    """How far (m) the wrist centre of a flange pose ``target`` (4×4, m, base) lies outside
    the shoulder's reach annulus |d_se − d_ew| < |S→W| < d_se + d_ew that ``srs_ik`` needs
    (0 inside it): how far a start pose out of reach is from reachable."""
    d_bs, d_se, d_ew, d_wf = DH_D[0], DH_D[2], DH_D[4], DH_D[6]
    R = np.asarray(target, dtype=float)[:3, :3] @ dh_flange_offset(robot).T
    p_w = np.asarray(target, dtype=float)[:3, 3] - d_wf * R[:, 2]
    dist = float(np.linalg.norm(p_w - np.array([0.0, 0.0, d_bs])))
    return max(dist - (d_se + d_ew), abs(d_se - d_ew) - dist, 0.0)


def srs_ik(robot: Robot, target: np.ndarray, arm_angle: float, branch=(1, 1, 1),
           flange_offset: np.ndarray | None = None) -> np.ndarray | None:
    """Closed-form IK of the iiwa's SRS chain at a given arm angle (after Shimizu et al. 2008).

    ``target`` is the flange pose (4×4, m, base frame).  The elbow lies on the circle
    of points 0.42 m from the shoulder S and 0.40 m from the wrist centre W; the arm
    angle ψ (rad) places it on that circle, measured about S→W from the half-plane that
    contains the base z axis (ψ = 0: elbow up).  ``branch`` picks the signs of A2, A4
    and A6.  Returns the 7 joint angles (rad, wrapped into the limits where a 2π shift
    reaches them), or None where the pose is out of reach.  Not clipped: the caller
    checks the limits.
    """
    d_bs, d_se, d_ew, d_wf = DH_D[0], DH_D[2], DH_D[4], DH_D[6]
    off = dh_flange_offset(robot) if flange_offset is None else flange_offset
    R = np.asarray(target, dtype=float)[:3, :3] @ off.T  # the DH end frame's orientation
    p_w = np.asarray(target, dtype=float)[:3, 3] - d_wf * R[:, 2]
    x_sw = p_w - np.array([0.0, 0.0, d_bs])
    dist = np.linalg.norm(x_sw)
    if not (abs(d_se - d_ew) < dist < d_se + d_ew):
        return None
    u = x_sw / dist
    cos_a = (d_se**2 + dist**2 - d_ew**2) / (2 * d_se * dist)  # angle at the shoulder
    ref = _arm_angle_reference(u)
    radial = np.cos(arm_angle) * ref + np.sin(arm_angle) * np.cross(u, ref)
    elbow = d_se * (cos_a * u + np.sqrt(max(1.0 - cos_a**2, 0.0)) * radial)  # from the shoulder
    shoulder, elbow_sign, wrist = branch
    # A1, A2: the upper arm is z2 = (c1 s2, s1 s2, c2) of the DH chain.
    q1, q2 = _spherical(elbow / d_se, shoulder)
    # A4 from the triangle S–E–W (law of cosines); its sign is the elbow branch.
    c4 = (dist**2 - d_se**2 - d_ew**2) / (2 * d_se * d_ew)
    q4 = elbow_sign * np.arccos(np.clip(c4, -1.0, 1.0))
    # A3: the forearm in frame 2 is (−c3 s4, −s3 s4, c4).
    def rot(q, alpha):
        c, s, ca, sa = np.cos(q), np.sin(q), np.cos(alpha), np.sin(alpha)
        return np.array([[c, -s * ca, s * sa], [s, c * ca, -c * sa], [0.0, sa, ca]])

    R02 = rot(q1, DH_ALPHA[0]) @ rot(q2, DH_ALPHA[1])
    fore = R02.T @ (x_sw - elbow) / d_ew
    s4 = np.sin(q4)
    if abs(s4) < 1e-12:  # arm stretched: A3 is free
        q3 = 0.0
    else:
        q3 = float(np.arctan2(-fore[1] / s4, -fore[0] / s4))
    R04 = R02 @ rot(q3, DH_ALPHA[2]) @ rot(q4, DH_ALPHA[3])
    R47 = R04.T @ R
    # A5, A6: z7 in frame 4 is (c5 s6, s5 s6, c6); A7 from what remains.
    q5, q6 = _spherical(R47[:, 2], wrist)
    R67 = (rot(q5, DH_ALPHA[4]) @ rot(q6, DH_ALPHA[5])).T @ R47
    q7 = float(np.arctan2(R67[1, 0], R67[0, 0]))
    q = np.array([q1, q2, q3, q4, q5, q6, q7])
    return _wrap_into(q, robot.q_lower, robot.q_upper)

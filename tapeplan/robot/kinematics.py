"""Relative kinematics of the cell: the output y = h(q), eq. (18), and its Jacobian (19).

The part is carried by the robot and the roll is fixed, so the output is the pose of
the (fixed) tool frame T seen from the (moving) object frame O.  A ``Setup`` holds what
the start-pose search varies besides q: the roll angle γ (the object turned about the
roll axis, i.e. the contact point moved round the roll) and the mounting rotation δ of
the object about the flange axis.  SI throughout (m, rad), all poses in the robot base B.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from tapeplan.robot.cell import Cell
from tapeplan.robot.model import Robot
from tapeplan.small_linalg import mm_into


def _rot_y(a: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def _rot_z(a: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    return T


@dataclass(frozen=True)
class Setup:
    """One arrangement of the cell: T in B (with the roll angle) and O in the flange (4×4, m)."""

    robot: Robot
    tool_in_base: np.ndarray
    object_in_flange: np.ndarray
    roll_angle: float
    mount_angle: float


def make_setup(robot: Robot, cell: Cell, roll_angle: float = 0.0, mount_angle: float = 0.0) -> Setup:
    """T_BT = B⁻¹ T_WT R_y(γ) (T turned about the roll axis, its y); T_FO = S R_z(δ) M."""
    tool = np.linalg.inv(cell.base_pose) @ cell.tool_pose @ _rot_y(roll_angle)
    sensor = cell.flange_to_object @ np.linalg.inv(cell.mount_pose)  # the sensor stack alone
    return Setup(robot=robot, tool_in_base=tool, object_in_flange=sensor @ _rot_z(mount_angle) @ cell.mount_pose,
                 roll_angle=float(roll_angle), mount_angle=float(mount_angle))


def object_pose(setup: Setup, data, q: np.ndarray) -> np.ndarray:
    """T_BO(q) (4×4, m): forward kinematics to the flange, then the sensor and the mount."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    pin.framesForwardKinematics(setup.robot.model, data, q)
    return data.oMf[setup.robot.flange_frame].homogeneous @ setup.object_in_flange


def output_pose(setup: Setup, data, q: np.ndarray) -> np.ndarray:
    """y = h(q), eq. (18): the pose of T in O (4×4, m)."""
    return rigid_inverse(object_pose(setup, data, q)) @ setup.tool_in_base


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4×4 rigid transform (Rᵀ, −Rᵀt)."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def output_jacobian(setup: Setup, data, q: np.ndarray, T_ot: np.ndarray) -> np.ndarray:
    """J(q), eq. (19): (ẏ_p, ω_y) = J q̇ in O coordinates (6×7), for y = ``T_ot``.

    With the object's body twist (v_O, ω_O), T fixed in B seen from O moves as
    ẏ_p = −(v_O + ω_O × y_p), ω_y = −ω_O.  pinocchio gives the flange's body Jacobian;
    the twist is carried to O by the adjoint of the constant T_FO.
    Call after ``output_pose`` (it uses the kinematics computed there).
    """
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    model = setup.robot.model
    J_f = pin.computeFrameJacobian(model, data, q, setup.robot.flange_frame, pin.ReferenceFrame.LOCAL)
    J_o = pin.SE3(setup.object_in_flange).inverse().action @ J_f
    return tool_jacobian_in_object(J_o, np.ascontiguousarray(T_ot[:3, 3]))


@njit(cache=True)
def tool_jacobian_in_object(J_o, y):
    """(ẏ_p, ω_y) of the fixed T seen from O, from the part's body Jacobian J_o (6×7) and
    T's position y in O: ẏ_p = −(v_O + ω_O × y), ω_y = −ω_O."""
    return tool_jacobian_in_object_into(J_o, y, np.empty((6, J_o.shape[1])))


@njit(cache=True)
def tool_jacobian_in_object_into(J_o, y, out):
    """``tool_jacobian_in_object`` into ``out`` (6×7)."""
    for j in range(J_o.shape[1]):
        w0, w1, w2 = J_o[3, j], J_o[4, j], J_o[5, j]
        out[0, j] = -(J_o[0, j] - (y[1] * w2 - y[2] * w1))
        out[1, j] = -(J_o[1, j] - (y[2] * w0 - y[0] * w2))
        out[2, j] = -(J_o[2, j] - (y[0] * w1 - y[1] * w0))
        out[3, j], out[4, j], out[5, j] = -w0, -w1, -w2
    return out


@njit(cache=True)
def tool_in_object_into(T_bf, O_in_F, T_in_B, T_bo, out):
    """T_OT = (T_BF T_FO)⁻¹ T_BT (4×4): eq. (18) from the flange pose (compiled), into ``out``,
    with T_BO formed in ``T_bo`` (4×4): the rotation R_BOᵀ R_BT and the translation R_BOᵀ (t_BT − t_BO), each as ``mm``/``mv`` sum."""
    mm_into(T_bf, O_in_F, T_bo)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += T_bo[k, i] * T_in_B[k, j]
            out[i, j] = acc
        acc = 0.0
        for k in range(3):
            acc += T_bo[k, i] * (T_in_B[k, 3] - T_bo[k, 3])
        out[i, 3] = acc
        out[3, i] = 0.0
    out[3, 3] = 1.0
    return out


# -- the arm's forward kinematics and Jacobian, compiled (the start-pose search follows each
# candidate through a few hundred samples; pinocchio from Python costs ~10 µs a sample in calls)

@dataclass(frozen=True)
class ArmChain:
    """The arm's serial chain as the compiled kernels read it (m): joint i's placement in joint
    i − 1 (the URDF's joint origins as pinocchio reads them: ``joint_rotation`` (n, 3, 3),
    ``joint_translation`` (n, 3); joint 0's parent is the base), every joint revolving about its
    own z axis; the flange's placement in the last joint (4×4)."""

    joint_rotation: np.ndarray
    joint_translation: np.ndarray
    flange_in_joint: np.ndarray


def arm_chain(robot: Robot) -> ArmChain:
    """The chain of ``robot``'s pinocchio model; ValueError where it is not a serial chain of
    revolute joints about z ending in the flange (what ``chain_poses_into`` computes)."""
    model = robot.model
    n = model.njoints - 1
    if list(model.parents)[1:] != list(range(n)) or any(j.shortname() != "JointModelRZ" for j in model.joints[1:]):
        raise ValueError("arm_chain: the model is not a serial chain of revolute joints about z")
    flange = model.frames[robot.flange_frame]
    if flange.parentJoint != n:
        raise ValueError("arm_chain: the flange is not on the last joint")
    return ArmChain(joint_rotation=np.array([model.jointPlacements[i].rotation for i in range(1, n + 1)]),
                    joint_translation=np.array([model.jointPlacements[i].translation for i in range(1, n + 1)]),
                    flange_in_joint=np.array(flange.placement.homogeneous))


@njit(cache=True)
def chain_poses_into(q, joint_rotation, joint_translation, R, p):
    """Forward kinematics: the pose of every joint frame in the base, R[i] (3×3) and p[i] (3) of
    joint i (R[0], p[0]: the base itself; (n + 1, 3, 3), (n + 1, 3)), as pinocchio's
    forwardKinematics forms it: joint i in its parent is its placement times R_z(q_i)."""
    R[0, :, :] = 0.0
    p[0, :] = 0.0
    for a in range(3):
        R[0, a, a] = 1.0
    L = np.empty((3, 3))
    for i in range(q.shape[0]):
        c, s = np.cos(q[i]), np.sin(q[i])
        A = joint_rotation[i]
        for a in range(3):  # the joint in its parent: A R_z(q_i) (A's x and y turned about its z)
            L[a, 0] = A[a, 0] * c + A[a, 1] * s
            L[a, 1] = A[a, 1] * c - A[a, 0] * s
            L[a, 2] = A[a, 2]
        for a in range(3):  # in the base: the parent's pose times it
            acc = p[i, a]
            for b in range(3):
                acc += R[i, a, b] * joint_translation[i, b]
            p[i + 1, a] = acc
            for col in range(3):
                acc = 0.0
                for b in range(3):
                    acc += R[i, a, b] * L[b, col]
                R[i + 1, a, col] = acc
    return R, p


@njit(cache=True)
def frame_pose_into(R, p, joint, placement, out):
    """The pose (4×4, base) of a frame fixed at ``placement`` (4×4) in joint ``joint`` of the
    poses ``chain_poses_into`` computed."""
    for a in range(3):
        for b in range(4):
            acc = 0.0
            for c in range(3):
                acc += R[joint, a, c] * placement[c, b]
            out[a, b] = acc + (p[joint, a] if b == 3 else 0.0)
        out[3, a] = 0.0
    out[3, 3] = 1.0
    return out


@njit(cache=True)
def body_jacobian_into(R, p, T, out):
    """The body Jacobian (6×n: linear then angular velocity, both in the body's frame) of a body
    at the pose ``T`` (4×4, base) carried by the last joint of the chain poses R, p
    (``chain_poses_into``) — pinocchio's LOCAL frame Jacobian: column j is joint j's axis z_j
    through its origin o_j, (v, ω) = (Rᵀ (z_j × (t − o_j)), Rᵀ z_j) with (R, t) = T."""
    for j in range(out.shape[1]):
        z0, z1, z2 = R[j + 1, 0, 2], R[j + 1, 1, 2], R[j + 1, 2, 2]
        r0, r1, r2 = T[0, 3] - p[j + 1, 0], T[1, 3] - p[j + 1, 1], T[2, 3] - p[j + 1, 2]
        v0, v1, v2 = z1 * r2 - z2 * r1, z2 * r0 - z0 * r2, z0 * r1 - z1 * r0
        for a in range(3):
            out[a, j] = T[0, a] * v0 + T[1, a] * v1 + T[2, a] * v2
            out[3 + a, j] = T[0, a] * z0 + T[1, a] * z1 + T[2, a] * z2
    return out


@dataclass(frozen=True)
class FrameTable:
    """Frames of the model fixed to the chain's joints, for ``frame_poses``: their pinocchio frame
    indices, the joint each is fixed to and its placement there (4×4, m)."""

    frames: np.ndarray      # (m,) int
    joints: np.ndarray      # (m,) int
    placements: np.ndarray  # (m, 4, 4)
    size: int               # the model's number of frames


def frame_table(robot: Robot, frames) -> FrameTable:
    """The FrameTable of pinocchio frame indices ``frames`` of ``robot``'s model."""
    model = robot.model
    frames = sorted(set(int(f) for f in frames))
    return FrameTable(frames=np.array(frames, dtype=np.int64),
                      joints=np.array([model.frames[f].parentJoint for f in frames], dtype=np.int64),
                      placements=np.array([model.frames[f].placement.homogeneous for f in frames]).reshape(-1, 4, 4),
                      size=len(model.frames))


@dataclass(frozen=True)
class FramePoses:
    """Frame poses computed without pinocchio (``frame_poses``): ``poses[f]`` is the pose (4×4, m,
    base) of pinocchio frame f — what ``data.oMf[f].homogeneous`` holds after forward kinematics —
    for the frames of the FrameTable it was computed for (the other rows are zero)."""

    poses: np.ndarray


def frame_poses(chain: ArmChain, table: FrameTable, q: np.ndarray) -> FramePoses:
    """The poses of ``table``'s frames at q (rad) by the compiled chain (pinocchio's to ~1e-15)."""
    out = np.zeros((table.size, 4, 4))
    _frame_poses_into(np.asarray(q, dtype=float), chain.joint_rotation, chain.joint_translation, table.frames,
                      table.joints, table.placements, out)
    return FramePoses(out)


@njit(cache=True)
def _frame_poses_into(q, joint_rotation, joint_translation, frames, joints, placements, out):
    R, p = np.empty((q.shape[0] + 1, 3, 3)), np.empty((q.shape[0] + 1, 3))
    chain_poses_into(q, joint_rotation, joint_translation, R, p)
    for i in range(frames.shape[0]):
        frame_pose_into(R, p, joints[i], placements[i], out[frames[i]])
    return out


def frame_poses_along(chain: ArmChain, table: FrameTable, qs: np.ndarray) -> np.ndarray:
    """``frame_poses`` at each configuration of ``qs`` (m, 7) in one call: (m, frames, 4, 4)."""
    qs = np.ascontiguousarray(qs, dtype=float).reshape(-1, chain.joint_rotation.shape[0])
    out = np.zeros((len(qs), table.size, 4, 4))
    for i in range(len(qs)):  # (a loop of compiled calls: ~1 µs each)
        _frame_poses_into(qs[i], chain.joint_rotation, chain.joint_translation, table.frames, table.joints,
                          table.placements, out[i])
    return out

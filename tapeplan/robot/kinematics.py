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

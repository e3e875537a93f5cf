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
    return model_chain(robot.model, robot.flange_frame)


def model_chain(model, flange_frame: int) -> ArmChain:
    """``arm_chain`` of a pinocchio ``model`` (the robot's, or one with a payload added) whose
    flange is frame ``flange_frame``."""
    n = model.njoints - 1
    if list(model.parents)[1:] != list(range(n)) or any(j.shortname() != "JointModelRZ" for j in model.joints[1:]):
        raise ValueError("arm_chain: the model is not a serial chain of revolute joints about z")
    flange = model.frames[flange_frame]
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


# -- the arm's rigid-body dynamics, compiled (the closed-loop simulation needs M, n and the
# flange's pose and Jacobian every step; pinocchio's computeAllTerms from Python costs ~3 µs of
# calls a step, the compiled terms below ~1 µs)

@dataclass(frozen=True)
class ArmDynamics:
    """The chain's inertial parameters as the compiled dynamics read them (SI): body i (carried
    by joint i) has ``mass`` (n,) kg, its centre of mass ``com`` (n, 3) m and its rotational
    inertia about it ``inertia`` (n, 3, 3) kg·m², both in joint i's frame (pinocchio's
    ``model.inertias[i]``: what the URDF gives, the payload appended); ``armature`` (n,) the rotor
    inertias on M's diagonal (kg·m²); ``gravity`` (3) in the base (m/s²)."""

    chain: ArmChain
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray


def arm_dynamics(model, flange_frame: int) -> ArmDynamics:
    """The ArmDynamics of a pinocchio ``model`` (serial, revolute about z; ``model_chain``)."""
    n = model.njoints - 1
    inertias = [model.inertias[i] for i in range(1, n + 1)]
    return ArmDynamics(chain=model_chain(model, flange_frame), mass=np.array([b.mass for b in inertias], dtype=float),
                       com=np.array([b.lever for b in inertias], dtype=float).reshape(n, 3),
                       inertia=np.array([b.inertia for b in inertias], dtype=float).reshape(n, 3, 3),
                       armature=np.array(model.armature, dtype=float),
                       gravity=np.ascontiguousarray(model.gravity.linear, dtype=float))


def dynamics_scratch(n: int) -> tuple:
    """The scratch arrays of ``arm_dynamics_into`` for a chain of n joints: the joints' poses
    R (n + 1, 3, 3), p (n + 1, 3) and ``work`` (n, 40)."""
    return np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((n, 40))


@njit(cache=True)
def arm_dynamics_into(q, v, joint_rotation, joint_translation, flange_in_joint, mass, com, inertia, armature, gravity,
                      with_gravity, R, p, work, M, nle, g, T_f, J_f, a_last):
    """The arm's dynamics terms at (q, q̇) (rad, rad/s) — what the closed-loop step reads of
    pinocchio's computeAllTerms and getFrameJacobian — to the outputs: the mass matrix M (n×n,
    both triangles, the ``armature`` on its diagonal; CRBA), n(q, q̇) = C q̇ + g (``nle``; RNEA at
    q̈ = 0), the generalised gravity g(q) when ``with_gravity`` (else ``g`` is left as it is), the
    flange's pose ``T_f`` (4×4, base) and its LOCAL Jacobian ``J_f`` (6×n, linear rows first),
    and the last joint's bias spatial acceleration (q̈ = 0, gravity left out) in its own frame,
    linear first (``a_last``, 6: pinocchio's ``data.a[n]``).  R, p, ``work``: ``dynamics_scratch``.

    Featherstone's algorithms (Rigid Body Dynamics Algorithms, 2008: RNEA 5.3, CRBA 6.2) with
    every spatial quantity in the base's frame about its origin: joint i's motion subspace is
    S_i = (o_i × z_i, z_i) for its axis z_i through o_i; body i's velocity v_i = v_{i−1} + S_i q̇_i,
    its bias acceleration a_i = a_{i−1} + v_i × S_i q̇_i (from a_0 = −g for n, 0 for ``a_last``),
    its force f_i = I_i a_i + v_i ×* I_i v_i; n_i = S_iᵀ Σ_{k≥i} f_k and M_ji = S_jᵀ (Σ_{k≥i} I_k) S_i
    (j ≤ i).  A spatial inertia about the origin acts as (m v + ω × h, I_O ω + h × v), h = m c,
    I_O = I_c + m (|c|² 1 − c cᵀ).  Agrees with pinocchio's to rounding (tests/test_kinematics.py)."""
    n = q.shape[0]
    chain_poses_into(q, joint_rotation, joint_translation, R, p)
    frame_pose_into(R, p, n, flange_in_joint, T_f)
    body_jacobian_into(R, p, T_f, J_f)
    # work[i]: S_i (0:6); body i's m, h (6:10), I_O (16:25, row by row), then summed from the tip
    # to the composite inertia of bodies i … n − 1; f_i (10:16), then Σ_{k≥i} f_k; R I_c (25:34)
    vl0, vl1, vl2, va0, va1, va2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    al0, al1, al2, aa0, aa1, aa2 = -gravity[0], -gravity[1], -gravity[2], 0.0, 0.0, 0.0
    bl0, bl1, bl2, ba0, ba1, ba2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        Ri, o, w = R[i + 1], p[i + 1], work[i]
        z0, z1, z2 = Ri[0, 2], Ri[1, 2], Ri[2, 2]
        s0, s1, s2 = o[1] * z2 - o[2] * z1, o[2] * z0 - o[0] * z2, o[0] * z1 - o[1] * z0
        w[0], w[1], w[2], w[3], w[4], w[5] = s0, s1, s2, z0, z1, z2
        qd = v[i]
        # the joint's velocity (u, x) = S q̇ and the body's v = v_prev + S q̇
        u0, u1, u2, x0, x1, x2 = s0 * qd, s1 * qd, s2 * qd, z0 * qd, z1 * qd, z2 * qd
        vl0, vl1, vl2, va0, va1, va2 = vl0 + u0, vl1 + u1, vl2 + u2, va0 + x0, va1 + x1, va2 + x2
        # v × (u, x) = (ω × u + v_lin × x, ω × x)
        cl0 = (va1 * u2 - va2 * u1) + (vl1 * x2 - vl2 * x1)
        cl1 = (va2 * u0 - va0 * u2) + (vl2 * x0 - vl0 * x2)
        cl2 = (va0 * u1 - va1 * u0) + (vl0 * x1 - vl1 * x0)
        ca0, ca1, ca2 = va1 * x2 - va2 * x1, va2 * x0 - va0 * x2, va0 * x1 - va1 * x0
        al0, al1, al2, aa0, aa1, aa2 = al0 + cl0, al1 + cl1, al2 + cl2, aa0 + ca0, aa1 + ca1, aa2 + ca2
        bl0, bl1, bl2, ba0, ba1, ba2 = bl0 + cl0, bl1 + cl1, bl2 + cl2, ba0 + ca0, ba1 + ca1, ba2 + ca2
        # body i about the origin: c = o + R c_local, h = m c, I_O = R I_c Rᵀ + m (|c|² 1 − c cᵀ)
        m = mass[i]
        c0 = o[0] + (Ri[0, 0] * com[i, 0] + Ri[0, 1] * com[i, 1] + Ri[0, 2] * com[i, 2])
        c1 = o[1] + (Ri[1, 0] * com[i, 0] + Ri[1, 1] * com[i, 1] + Ri[1, 2] * com[i, 2])
        c2 = o[2] + (Ri[2, 0] * com[i, 0] + Ri[2, 1] * com[i, 1] + Ri[2, 2] * com[i, 2])
        for a in range(3):
            for b in range(3):
                w[25 + 3 * a + b] = Ri[a, 0] * inertia[i, 0, b] + Ri[a, 1] * inertia[i, 1, b] \
                    + Ri[a, 2] * inertia[i, 2, b]
        cc = c0 * c0 + c1 * c1 + c2 * c2
        for a in range(3):
            ca = c0 if a == 0 else (c1 if a == 1 else c2)
            for b in range(a, 3):
                cb = c0 if b == 0 else (c1 if b == 1 else c2)
                x = (w[25 + 3 * a] * Ri[b, 0] + w[26 + 3 * a] * Ri[b, 1] + w[27 + 3 * a] * Ri[b, 2]) \
                    + m * ((cc if a == b else 0.0) - ca * cb)
                w[16 + 3 * a + b] = x
                w[16 + 3 * b + a] = x
        h0, h1, h2 = m * c0, m * c1, m * c2
        w[6], w[7], w[8], w[9] = m, h0, h1, h2
        I00, I01, I02, I11, I12, I22 = w[16], w[17], w[18], w[20], w[21], w[24]
        # f = I a + v ×* (I v), with (P, L) = I (lin, ang) = (m lin + ang × h, I_O ang + h × lin)
        P0 = m * vl0 + (va1 * h2 - va2 * h1)
        P1 = m * vl1 + (va2 * h0 - va0 * h2)
        P2 = m * vl2 + (va0 * h1 - va1 * h0)
        L0 = (I00 * va0 + I01 * va1 + I02 * va2) + (h1 * vl2 - h2 * vl1)
        L1 = (I01 * va0 + I11 * va1 + I12 * va2) + (h2 * vl0 - h0 * vl2)
        L2 = (I02 * va0 + I12 * va1 + I22 * va2) + (h0 * vl1 - h1 * vl0)
        w[10] = m * al0 + (aa1 * h2 - aa2 * h1) + (va1 * P2 - va2 * P1)
        w[11] = m * al1 + (aa2 * h0 - aa0 * h2) + (va2 * P0 - va0 * P2)
        w[12] = m * al2 + (aa0 * h1 - aa1 * h0) + (va0 * P1 - va1 * P0)
        w[13] = (I00 * aa0 + I01 * aa1 + I02 * aa2) + (h1 * al2 - h2 * al1) + (va1 * L2 - va2 * L1) \
            + (vl1 * P2 - vl2 * P1)
        w[14] = (I01 * aa0 + I11 * aa1 + I12 * aa2) + (h2 * al0 - h0 * al2) + (va2 * L0 - va0 * L2) \
            + (vl2 * P0 - vl0 * P2)
        w[15] = (I02 * aa0 + I12 * aa1 + I22 * aa2) + (h0 * al1 - h1 * al0) + (va0 * L1 - va1 * L0) \
            + (vl0 * P1 - vl1 * P0)
    # the last joint's bias acceleration in its frame: (Rᵀ (a_lin + α × o), Rᵀ α)
    Rn, on = R[n], p[n]
    b0 = bl0 + (ba1 * on[2] - ba2 * on[1])
    b1 = bl1 + (ba2 * on[0] - ba0 * on[2])
    b2 = bl2 + (ba0 * on[1] - ba1 * on[0])
    for a in range(3):
        a_last[a] = Rn[0, a] * b0 + Rn[1, a] * b1 + Rn[2, a] * b2
        a_last[3 + a] = Rn[0, a] * ba0 + Rn[1, a] * ba1 + Rn[2, a] * ba2
    # backward: the forces and the inertias summed from the tip
    for i in range(n - 1, 0, -1):
        for a in range(6, 25):
            work[i - 1, a] += work[i, a]
    gx, gy, gz = -gravity[0], -gravity[1], -gravity[2]
    for i in range(n):
        w = work[i]
        s0, s1, s2, z0, z1, z2 = w[0], w[1], w[2], w[3], w[4], w[5]
        nle[i] = (s0 * w[10] + s1 * w[11] + s2 * w[12]) + (z0 * w[13] + z1 * w[14] + z2 * w[15])
        # the composite inertia on S_i: (P, L), then M_ji = S_j · (P, L)
        m, h0, h1, h2 = w[6], w[7], w[8], w[9]
        P0 = m * s0 + (z1 * h2 - z2 * h1)
        P1 = m * s1 + (z2 * h0 - z0 * h2)
        P2 = m * s2 + (z0 * h1 - z1 * h0)
        L0 = (w[16] * z0 + w[17] * z1 + w[18] * z2) + (h1 * s2 - h2 * s1)
        L1 = (w[19] * z0 + w[20] * z1 + w[21] * z2) + (h2 * s0 - h0 * s2)
        L2 = (w[22] * z0 + w[23] * z1 + w[24] * z2) + (h0 * s1 - h1 * s0)
        for j in range(i + 1):
            u = work[j]
            x = (u[0] * P0 + u[1] * P1 + u[2] * P2) + (u[3] * L0 + u[4] * L1 + u[5] * L2)
            M[j, i] = x
            M[i, j] = x
        M[i, i] += armature[i]
        if with_gravity:  # g_i = S_iᵀ (Σ_{k≥i} I_k)(−g, 0) = S_iᵀ (−m g, h × (−g))
            g[i] = (s0 * (m * gx) + s1 * (m * gy) + s2 * (m * gz)) \
                + (z0 * (h1 * gz - h2 * gy) + z1 * (h2 * gx - h0 * gz) + z2 * (h0 * gy - h1 * gx))
    return M

"""Issue 4: the closed-form SRS IK, the relative kinematics and the path coordinates (22)–(32)."""

import numpy as np
import pytest

from tapeplan.formats.cell_file import load_cell
from tapeplan.robot.ik import BRANCHES, arm_angle, srs_ik
from tapeplan.robot.kinematics import make_setup, output_jacobian, output_pose
from tapeplan.robot.model import flange_pose, load_robot


def test_srs_ik_reproduces_the_pose_on_every_branch_and_arm_angle():
    robot = load_robot()
    rng = np.random.default_rng(11)
    worst, solved = 0.0, 0
    for q in rng.uniform(robot.q_lower, robot.q_upper, size=(60, 7)):
        T = flange_pose(robot, q)
        for psi in np.linspace(-np.pi, np.pi, 9):
            for b in BRANCHES:
                sol = srs_ik(robot, T, psi, b)
                if sol is not None:
                    worst = max(worst, np.abs(flange_pose(robot, sol) - T).max())
                    solved += 1
    assert solved == 60 * 9 * 8  # every pose in reach has a solution on every branch and arm angle
    assert worst < 1e-12


def test_arm_angle_inverts_the_parametrisation():
    robot = load_robot()
    rng = np.random.default_rng(5)
    for q in rng.uniform(robot.q_lower, robot.q_upper, size=(100, 7)):
        psi, branch = arm_angle(q)
        assert np.abs(srs_ik(robot, flange_pose(robot, q), psi, branch) - q).max() < 1e-10


def test_out_of_reach_has_no_solution():
    robot = load_robot()
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.36]
    assert srs_ik(robot, T, 0.0) is None


def test_output_jacobian_matches_finite_differences():
    import pinocchio as pin

    robot = load_robot()
    setup = make_setup(robot, load_cell(), roll_angle=0.3, mount_angle=-0.7)
    data = robot.model.createData()
    rng = np.random.default_rng(2)
    for q in rng.uniform(0.8 * robot.q_lower, 0.8 * robot.q_upper, size=(10, 7)):
        T = output_pose(setup, data, q)
        J = output_jacobian(setup, data, q, T)
        num = np.zeros((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = 1e-7
            Tp = output_pose(setup, data, q + dq)
            Tm = output_pose(setup, data, q - dq)
            num[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / 2e-7
            num[3:, i] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / 2e-7  # spatial ω of T in O
        assert np.abs(J - num).max() < 1e-6


@pytest.fixture(scope="module")
def sphere_table():
    """Controller path of a small circle on a sphere (κg ≠ 0, so the frame twists about e1)."""
    from shapes import sphere_circle

    from tapeplan.path.controller_path import controller_path
    from tapeplan.robot.path_coordinates import path_table

    p = np.linspace(0.0, 150.0, 76)
    pts = sphere_circle(np.array([0.0, 0.0, 100.0]), np.array([1.0, 0.0, 0.0]), 1 / 150, p)
    normals = pts / 100.0
    return path_table(controller_path(p, pts, normals))


def test_coordinates_invert_the_desired_pose(sphere_table):
    from tapeplan.robot.path_coordinates import coordinates, desired_pose, project

    rng = np.random.default_rng(1)
    for _ in range(50):
        xi = np.concatenate(([rng.uniform(0, sphere_table.xi1[-1])], rng.uniform(-0.02, 0.03, 2),
                             rng.uniform(-0.2, 0.2, 3)))
        T, s = desired_pose(sphere_table, xi)
        s_star = project(sphere_table, T[:3, 3], max(s - 0.01, 0.0))  # Newton (39) from 10 mm off
        assert s_star == pytest.approx(s, abs=1e-9)
        assert np.abs(coordinates(sphere_table, T, s_star) - xi).max() < 1e-9


def test_coordinate_map_is_the_derivative_of_the_coordinates(sphere_table):
    """ξ̇ = L ẏ (32): L against central differences of ξ(y) with the projection redone."""
    from scipy.spatial.transform import Rotation

    from tapeplan.robot.path_coordinates import coordinate_map, coordinates, desired_pose, project

    rng = np.random.default_rng(3)
    for _ in range(10):
        xi = np.array([rng.uniform(0.01, 0.12), 0.01, 0.02, 0.0, 0.0, 0.0])
        T, s = desired_pose(sphere_table, xi)
        L = coordinate_map(sphere_table, T[:3, 3], s)
        h = 1e-6
        num = np.zeros((6, 6))
        for i in range(6):
            d = np.zeros(6)
            d[i] = h
            out = []
            for sign in (1, -1):
                Tp = T.copy()
                Tp[:3, 3] += sign * d[:3]
                Tp[:3, :3] = Rotation.from_rotvec(sign * d[3:]).as_matrix() @ T[:3, :3]
                out.append(coordinates(sphere_table, Tp, project(sphere_table, Tp[:3, 3], s)))
            num[:, i] = (out[0] - out[1]) / (2 * h)
        assert np.abs(L - num).max() < 2e-3 * max(1.0, np.abs(L).max())


def test_compiled_chain_is_pinocchios_forward_kinematics_and_jacobian():
    """The compiled chain (the start-pose search's) against pinocchio's own forwardKinematics,
    updateFramePlacements and computeJointJacobians at random configurations: every joint frame,
    the flange, every link frame and the flange's LOCAL Jacobian to 1e-12."""
    import pinocchio as pin

    from tapeplan.robot.kinematics import (arm_chain, body_jacobian_into, chain_poses_into, frame_pose_into,
                                           frame_poses, frame_table)

    robot = load_robot()
    model, data, chain = robot.model, robot.model.createData(), arm_chain(robot)
    links = [model.getFrameId(f"link_{i}") for i in range(8)] + [robot.flange_frame]
    table = frame_table(robot, links)
    R, p, T, J = np.empty((8, 3, 3)), np.empty((8, 3)), np.empty((4, 4)), np.empty((6, 7))
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        chain_poses_into(q, chain.joint_rotation, chain.joint_translation, R, p)
        for i in range(8):
            assert np.abs(data.oMi[i].rotation - R[i]).max() < 1e-12
            assert np.abs(data.oMi[i].translation - p[i]).max() < 1e-12
        frame_pose_into(R, p, 7, chain.flange_in_joint, T)
        assert np.abs(data.oMf[robot.flange_frame].homogeneous - T).max() < 1e-12
        J_ref = pin.getFrameJacobian(model, data, robot.flange_frame, pin.ReferenceFrame.LOCAL)
        assert np.abs(body_jacobian_into(R, p, T, J) - J_ref).max() < 1e-12
        poses = frame_poses(chain, table, q).poses
        for f in links:
            assert np.abs(poses[f] - data.oMf[f].homogeneous).max() < 1e-12


@pytest.mark.parametrize("tolerance", [(1e-7, 1e-6), (0.0, 0.0)])
def test_the_compiled_follower_takes_the_reference_followers_steps(sphere_table, tolerance):
    """``track_targets`` (compiled, the arm's chain) against the Python follower over pinocchio's
    kinematics (tests/follow_reference.py), target by target: the same Newton steps of (33)
    with the nullspace pull (36) on the first, the same stops at the tolerance."""
    from follow_reference import FollowState, measure, track

    from tapeplan.robot.follow import track_targets
    from tapeplan.robot.kinematics import arm_chain

    robot = load_robot()
    setup = make_setup(robot, load_cell(), roll_angle=0.2, mount_angle=-0.4)
    q0 = np.array([0.1, 0.6, -0.2, -1.3, 0.3, 0.9, 0.2])
    state = FollowState(q=q0.copy(), s_star=0.0, data=robot.model.createData())
    _, xi0 = measure(setup, sphere_table, state)
    state.s_star = 0.0
    drift = np.array([1e-3, 2e-4, -2e-4, 1e-3, -5e-4, 8e-4])  # (ξ1 from 102 to 132 mm, within the path)
    targets = xi0 + np.arange(1, 31)[:, None] * drift
    pulls = (0.05, 0.0, 0.0, 0.0)
    qs, xis = track_targets(arm_chain(robot), setup, sphere_table, targets, q0, pulls, tolerance)
    for k, target in enumerate(targets):
        _, xi, _, _ = track(setup, sphere_table, state, target, q0, pulls, tolerance, check_first=False)
        assert np.abs(qs[k] - state.q).max() < 1e-10, k
        assert np.abs(xis[k] - xi).max() < 1e-10, k
    assert np.abs(qs[-1] - q0).max() > 0.01  # (the steps moved the arm)


def test_compiled_dynamics_are_pinocchios_computeAllTerms():
    """The compiled dynamics terms the closed-loop simulation steps with (kinematics.arm_dynamics_into)
    against pinocchio's own computeAllTerms (M with the armature, nle, g, the last joint's bias
    acceleration data.a) and getFrameJacobian (the flange's pose and LOCAL Jacobian) at random
    configurations and velocities, on the robot's model and on one with a payload on the flange
    (offset, with its own rotational inertia): each to 1e-10 of its largest entry."""
    import pinocchio as pin

    from tapeplan.robot.kinematics import arm_dynamics, arm_dynamics_into, dynamics_scratch

    robot = load_robot()
    loaded = robot.model.copy()
    flange = loaded.frames[robot.flange_frame]
    inertia = np.array([[0.02, 0.003, -0.001], [0.003, 0.015, 0.002], [-0.001, 0.002, 0.01]])
    loaded.appendBodyToJoint(flange.parentJoint, pin.Inertia(1.7, np.array([0.01, -0.03, 0.08]), inertia),
                             flange.placement)
    rng = np.random.default_rng(5)
    for model in (robot.model, loaded):
        data, arm = model.createData(), arm_dynamics(model, robot.flange_frame)
        chain = arm.chain
        R, p, work = dynamics_scratch(7)
        M, nle, g, T, J, a = np.empty((7, 7)), np.empty(7), np.empty(7), np.empty((4, 4)), np.empty((6, 7)), np.empty(6)
        for _ in range(50):
            q = rng.uniform(robot.q_lower, robot.q_upper)
            v = rng.uniform(-2.0, 2.0, 7)
            arm_dynamics_into(q, v, chain.joint_rotation, chain.joint_translation, chain.flange_in_joint, arm.mass,
                              arm.com, arm.inertia, arm.armature, arm.gravity, True, R, p, work, M, nle, g, T, J, a)
            pin.computeAllTerms(model, data, q, v)
            J_ref = pin.getFrameJacobian(model, data, robot.flange_frame, pin.ReferenceFrame.LOCAL)  # (places oMf)
            ref = {"M": np.triu(data.M) + np.triu(data.M, 1).T, "nle": data.nle, "g": data.g,
                   "T": data.oMf[robot.flange_frame].homogeneous, "a": data.a[7].vector, "J": J_ref}
            for name, mine in (("M", M), ("nle", nle), ("g", g), ("T", T), ("a", a), ("J", J)):
                assert np.abs(mine - ref[name]).max() <= 1e-10 * np.abs(ref[name]).max(), name
        assert np.abs(M - M.T).max() == 0.0

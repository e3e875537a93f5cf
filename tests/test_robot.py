"""Issue 4 (first part): the iiwa 14 R820 model against its DH chain and the datasheet."""

import math

import numpy as np

from tapeplan.robot.model import dh_flange_pose, flange_pose, load_robot


def test_forward_kinematics_matches_the_dh_chain():
    robot = load_robot()
    rng = np.random.default_rng(4)
    offsets = []
    for q in rng.uniform(robot.q_lower, robot.q_upper, size=(50, 7)):
        T, D = flange_pose(robot, q), dh_flange_pose(q)
        assert np.linalg.norm(T[:3, 3] - D[:3, 3]) < 1e-12
        offsets.append(D[:3, :3].T @ T[:3, :3])
    # The flange axes differ from the DH frame by one constant rotation.
    assert np.abs(np.array(offsets) - offsets[0]).max() < 1e-12


def test_datasheet_numbers():
    robot = load_robot()
    T = flange_pose(robot, np.zeros(7))
    assert np.allclose(T[:3, 3], [0, 0, 1.306], atol=1e-12)  # KUKA: 360 + 420 + 400 + 126 mm
    assert np.allclose(np.degrees(robot.q_upper), [170, 120, 170, 120, 170, 120, 175])
    assert np.allclose(np.degrees(robot.velocity_limit), [85, 85, 100, 75, 130, 135, 135])
    assert np.allclose(robot.torque_limit, [320, 320, 176, 176, 110, 40, 40])
    masses = [inertia.mass for inertia in robot.model.inertias][1:]
    assert math.isclose(sum(masses), 5.76 + 6.35 + 3.5 * 3 + 1.8 + 1.2)


def test_numeric_ik_round_trip():
    from tapeplan.robot.ik import solve_ik

    robot = load_robot()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q_true = rng.uniform(0.6 * robot.q_lower, 0.6 * robot.q_upper)  # a local solver: start nearby
        target = flange_pose(robot, q_true)
        res = solve_ik(robot, target, q_true + rng.normal(scale=0.15, size=7))
        assert res.converged, res
        assert np.linalg.norm(flange_pose(robot, res.q)[:3, 3] - target[:3, 3]) < 1e-9
        assert np.abs(flange_pose(robot, res.q)[:3, :3] - target[:3, :3]).max() < 1e-9
        assert np.all(res.q >= robot.q_lower) and np.all(res.q <= robot.q_upper)


def test_joint_limits_without_pinocchio_are_the_models():
    """map checks a cell's home pose against the URDF's limits read without pinocchio: the same numbers."""
    from tapeplan.robot.model import joint_limits

    lower, upper = joint_limits()
    robot = load_robot()
    assert np.array_equal(lower, robot.q_lower) and np.array_equal(upper, robot.q_upper)

"""From the chosen start pose to the controller-ready plan: joint motion, time limits, approach.

- ``follow_in_time``: the kinematic joint trajectory (``JointTrajectory``) that realises the
  desired path-coordinate trajectory (trajectory.py) at a fixed rate, with its tracking error;
- ``speed_limits``: the fastest constant process speed the joint velocity, acceleration
  and torque limits admit along the path, and toppra's time-optimal traverse (``SpeedLimits``);
- ``approach_motion``: a time-optimal (toppra), collision-checked joint motion from the
  cell's home pose to the start pose (``ApproachMotion``) — straight in joint space, or
  through a retreat pose above the start when the straight line collides;
- ``time_optimal_line``, ``motion_limits``: toppra's timing of one joint-space line under the
  limits every free motion keeps — the approach's legs and the transfers' (robot/transfer.py);
- ``payload_model``: the arm's dynamics with the sensor, adapter and part on the flange;
- ``torque_problem``: whether a sampled joint motion needs more torque than the limits less
  the reserve for the published gravity models' spread (model.GRAVITY_MODEL_RESERVE_NM).
SI: m, rad, s, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tapeplan.robot.cell import Cell
from tapeplan.robot.collision import first_collision
from tapeplan.robot.follow import CORRECTION_TOL_M, CORRECTION_TOL_RAD, track_targets
from tapeplan.robot.kinematics import Setup, arm_chain
from tapeplan.robot.path_coordinates import PathTable
from tapeplan.robot.model import ACCELERATION_LIMIT, GRAVITY_MODEL_RESERVE_NM, Robot
from tapeplan.robot.rejections import Cause
from tapeplan.robot.search import Shortfall
from tapeplan.robot.trajectory import PhasePlan, desired

#: Largest joint step (rad) between collision tests along the approach motion.
APPROACH_CHECK_STEP_RAD = np.radians(0.5)
#: How far the retreat pose lifts the part off the start pose along ξ3 (m).
RETREAT_M = 0.15


@dataclass(frozen=True)
class JointTrajectory:
    """q(t), q̇(t) (rad, rad/s) at times t (s), the phase of each sample, and the
    achieved path coordinates ξ(q(t)) next to the desired ones (m, rad)."""

    t: np.ndarray
    phase: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    xi: np.ndarray
    xi_desired: np.ndarray

    @property
    def max_position_error_m(self) -> float:
        return float(np.max(np.linalg.norm(self.xi[:, :3] - self.xi_desired[:, :3], axis=1)))

    @property
    def max_orientation_error_rad(self) -> float:
        return float(np.max(np.linalg.norm(self.xi[:, 3:] - self.xi_desired[:, 3:], axis=1)))


def follow_in_time(setup: Setup, table: PathTable, plan: PhasePlan, lateral, q_start: np.ndarray,
                   nullspace_pull: float, rate_s: float) -> JointTrajectory:
    """Joint trajectory at ``rate_s`` that keeps ξ(q(t)) on ξ^d(t): Newton steps of (33) on
    the measured coordinates (32), the nullspace pulled to q_start by (36)."""
    t = np.arange(0.0, plan.boundaries[-1] + 0.5 * rate_s, rate_s)
    want = desired(plan, lateral, t)
    phase, xi_d = want.phase, want.xi
    # Up to four steps a sample, the first with the nullspace pull; converged 100× tighter
    # than the search's corrections (checked from the second step on).
    pulls = (nullspace_pull * rate_s, 0.0, 0.0, 0.0)
    tolerance = (CORRECTION_TOL_M * 1e-2, CORRECTION_TOL_RAD * 1e-2)
    qs, xis = track_targets(arm_chain(setup.robot), setup, table, xi_d, q_start, pulls, tolerance)
    return JointTrajectory(t=t, phase=phase, q=qs, dq=np.gradient(qs, t, axis=0), xi=xis, xi_desired=xi_d)


def payload_mass_com(cell: Cell, setup: Setup) -> tuple[float, np.ndarray]:
    """The payload on the flange — the sensor, its adapter and the part — as one point mass:
    its mass (kg) and where it sits in the flange frame (m): at the part's centre of mass (the
    cell's, in O, placed in the flange by ``setup``)."""
    mass_kg = cell.sensor.mass_kg + cell.sensor.adapter_mass_kg + cell.object_mass_kg
    return mass_kg, (setup.object_in_flange @ np.append(cell.object_com_m, 1.0))[:3]


def payload_model(robot: Robot, cell: Cell, setup: Setup):
    """A copy of the arm's model with the payload on the flange (``payload_mass_com``) as a
    point-like body (the part's inertia about its centre is not in the cell file)."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    mass_kg, com_in_flange = payload_mass_com(cell, setup)
    model = pin.Model(robot.model)
    frame = model.frames[robot.flange_frame]
    placement = frame.placement * pin.SE3(np.eye(3), np.asarray(com_in_flange, dtype=float))
    model.appendBodyToJoint(frame.parentJoint, pin.Inertia(mass_kg, np.zeros(3), np.zeros((3, 3))), placement)
    return model


def torque_problem(model, robot: Robot, t: np.ndarray, q: np.ndarray, dq: np.ndarray, press_n: float = 0.0,
                   press_point: np.ndarray | None = None):
    """Why the joint motion q(t), q̇(t) (rad, rad/s at times t, s) needs more torque than the
    arm has, and how far it is from it (text, Shortfall in N·m), or None.

    The torque a sample needs: inverse dynamics on ``model`` (the payload on the flange), q̈ by
    finite differences of q̇, plus — when ``press_n`` > 0 — the largest the roll's press of
    ``press_n`` (N) at ``press_point`` (m, in B) can add in any direction, press_n ‖J_p,j‖.
    It must stay below the limit less GRAVITY_MODEL_RESERVE_NM: the arm's own gravity torque
    differs between the published models by up to that much (scripts/gravity_model_spread.py)."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    # A motion through a via pose repeats the sample where its legs meet (at rest): one is enough.
    keep = np.concatenate(([True], np.diff(t) > 0))
    t, q, dq = t[keep], q[keep], dq[keep]
    data = model.createData()
    ddq = np.gradient(dq, t, axis=0) if len(t) > 1 else np.zeros_like(dq)
    allowed = robot.torque_limit - GRAVITY_MODEL_RESERVE_NM
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    needed = np.empty_like(q)
    for k in range(len(t)):
        needed[k] = np.abs(pin.rnea(model, data, q[k], dq[k], ddq[k]))
        if press_n > 0:
            J = pin.computeFrameJacobian(model, data, q[k], robot.flange_frame, world)
            r = np.asarray(press_point) - data.oMf[robot.flange_frame].translation
            # the point's velocity v + ω × r = v − [r×] ω
            Jp = J[:3] - np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]]) @ J[3:]
            needed[k] += press_n * np.linalg.norm(Jp, axis=0)
    over = needed - allowed
    if np.all(over <= 0):
        return None
    k, j = np.unravel_index(np.argmax(over), over.shape)
    first = int(np.argmax(np.any(over > 0, axis=1)))
    end = float(t[-1]) or 1.0
    limit = f"its {robot.torque_limit[j]:g} N·m limit"
    if needed[k, j] <= robot.torque_limit[j]:  # within the limit, not within the reserve
        limit += f" less the {GRAVITY_MODEL_RESERVE_NM[j]:g} N·m reserve for the published gravity models' spread"
    return (f"A{j + 1} needs more torque than {limit} at t = {t[k]:.3f} s",
            Shortfall("the torque over limit − reserve", float(over[k, j]), "N·m", float(t[first]) / end,
                      Cause.TORQUE, f"A{j + 1} needs more torque than {limit}"))


@dataclass(frozen=True)
class SpeedLimits:
    """The fastest constant process speed the joint limits admit on a part's path (mm/s), the
    limit that binds it, the requested speed (mm/s) and whether it is admissible, and
    toppra's time-optimal traverse (s; None when toppra finds none)."""

    max_constant_speed_mm_s: float
    binding_limit: str
    requested_speed_mm_s: float
    admissible: bool
    time_optimal_traverse_s: float | None


def speed_limits(model, robot: Robot, xi1: np.ndarray, q: np.ndarray, requested_m_s: float) -> SpeedLimits:
    """The fastest constant speed along ξ1 (m/s) that the limits admit on the joint path q(ξ1).

    At constant speed v, q̇ = q′v, q̈ = q″v², τ = (M q″ + C(q, q′)q′) v² + g(q):
    v ≤ q̇_max/|q′|, v² ≤ q̈_max/|q″|, and |a v² + g| ≤ τ_max − r with a = rnea(q, q′, q″) − g
    and r the reserve for the published gravity models' spread (GRAVITY_MODEL_RESERVE_NM).
    Also toppra's time-optimal traverse under the same velocity and acceleration limits.
    """
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)
    import toppra as ta  # (toppra: only startpose needs it, and it is slow to import)
    from scipy.interpolate import make_interp_spline

    # On a uniform 1 mm grid: the time samples crowd at the speed ramps, where a spline
    # through them would amplify the solver's 1e-9 rad residuals into accelerations.
    n = max(int(np.ceil((xi1[-1] - xi1[0]) / 0.001)), 6)
    grid = np.linspace(xi1[0], xi1[-1], n + 1)
    q = np.column_stack([np.interp(grid, xi1, q[:, j]) for j in range(q.shape[1])])
    xi1 = grid
    spline = make_interp_spline(xi1, q, k=5)
    d1, d2 = spline(xi1, 1), spline(xi1, 2)
    with np.errstate(divide="ignore"):
        v_vel = np.min(robot.velocity_limit / np.abs(d1))
        v_acc = np.sqrt(np.min(ACCELERATION_LIMIT / np.abs(d2)))
    data = model.createData()
    v_tau = np.inf
    for qk, a1, a2 in zip(q[::5], d1[::5], d2[::5]):
        g = pin.rnea(model, data, qk, np.zeros(7), np.zeros(7)).copy()
        a = pin.rnea(model, data, qk, a1, a2) - g
        for aj, gj, tj in zip(a, g, robot.torque_limit - GRAVITY_MODEL_RESERVE_NM):
            if abs(gj) >= tj:
                v_tau = 0.0
            elif aj != 0:
                bound = (np.sign(aj) * tj - gj) / aj
                v_tau = min(v_tau, np.sqrt(bound))
    limit = float(min(v_vel, v_acc, v_tau))
    binding = ["joint velocity", "joint acceleration", "joint torque"][int(np.argmin([v_vel, v_acc, v_tau]))]
    traj = _time_optimal(robot, ta.SplineInterpolator(xi1, q))
    return SpeedLimits(max_constant_speed_mm_s=limit * 1000, binding_limit=binding,
                       requested_speed_mm_s=requested_m_s * 1000, admissible=bool(requested_m_s <= limit),
                       time_optimal_traverse_s=float(traj.duration) if traj is not None else None)


@dataclass(frozen=True)
class MotionLimits:
    """The joint limits every free motion of the arm (approach, transfer) is timed under:
    velocity (rad/s) and acceleration (rad/s²) of A1–A7, each (7,)."""

    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray


def motion_limits(robot: Robot) -> MotionLimits:
    """The arm's velocity limits (the URDF's) and ACCELERATION_LIMIT — what toppra times the
    approach and the transfers under."""
    return MotionLimits(velocity_rad_s=robot.velocity_limit, acceleration_rad_s2=ACCELERATION_LIMIT)


def _time_optimal(robot: Robot, path, gridpoints=None):
    """toppra's rest-to-rest time-optimal parametrisation of the joint ``path`` under the arm's
    ``motion_limits`` (None when it finds none); ``gridpoints``: toppra's own when None."""
    import toppra.algorithm as algo  # (toppra: see speed_limits)
    import toppra.constraint as constraint

    limits = motion_limits(robot)
    vlim = np.column_stack((-limits.velocity_rad_s, limits.velocity_rad_s))
    alim = np.column_stack((-limits.acceleration_rad_s2, limits.acceleration_rad_s2))
    instance = algo.TOPPRA([constraint.JointVelocityConstraint(vlim), constraint.JointAccelerationConstraint(alim)],
                           path, gridpoints=gridpoints, parametrizer="ParametrizeConstAccel")
    return instance.compute_trajectory(0, 0)


def time_optimal_line(robot: Robot, q_from: np.ndarray, q_to: np.ndarray):
    """toppra's rest-to-rest time-optimal trajectory (``traj(t)``, ``traj(t, 1)``, ``traj(t, 2)``:
    rad, rad/s, rad/s² at t s; ``traj.duration`` s) along the joint-space line q_from → q_to
    (rad) under ``motion_limits``; None when toppra finds none.  The approach's legs and the
    transfers' (robot/transfer.py) are timed by it."""
    import toppra as ta  # (toppra: see speed_limits)

    ss = np.linspace(0.0, 1.0, 8)
    return _time_optimal(robot, ta.SplineInterpolator(ss, q_from + ss[:, None] * (q_to - q_from)),
                         gridpoints=np.linspace(0, 1, 201))


def _time_optimal_line(robot: Robot, q_from: np.ndarray, q_to: np.ndarray, rate_s: float):
    """Rest-to-rest time-optimal motion along the joint-space line (toppra), sampled at rate_s."""
    if np.allclose(q_from, q_to):
        return np.zeros(1), q_from[None, :], np.zeros((1, 7))
    traj = time_optimal_line(robot, q_from, q_to)
    # Every rate_s up to the first sample at or past the end, which holds the end at rest: the last
    # sample is q_to with q̇ = 0 (a last sample before the end left the motion up to half a sample
    # short of q_to, still moving, and the next motion starting from rest).
    t = np.arange(int(np.ceil(traj.duration / rate_s - 1e-9)) + 1) * rate_s
    held = np.minimum(t, traj.duration)
    return t, traj(held), traj(held, 1)


def line_collides(world, robot: Robot, q_from: np.ndarray, q_to: np.ndarray) -> bool:
    """Does the joint-space line q_from → q_to collide (tested every APPROACH_CHECK_STEP_RAD)?"""
    n = max(int(np.ceil(np.max(np.abs(q_to - q_from)) / APPROACH_CHECK_STEP_RAD)), 1)
    line = (q_from + u * (q_to - q_from) for u in np.linspace(0.0, 1.0, n + 1))
    return first_collision(world, robot, line) is not None


def retreat_pose(setup: Setup, table: PathTable, q_start: np.ndarray, approach_xi3: float) -> np.ndarray:
    """The arm with the part lifted RETREAT_M further off the start along ξ3 (Newton, nullspace at q_start)."""
    y0 = float(table.roll_xi2(0.0))
    goal = np.array([0.0, y0, approach_xi3 + RETREAT_M, 0, 0, 0])
    step = np.linspace(0.0, 1.0, 16)[1:, None]
    targets = goal * step + np.array([0, y0, approach_xi3, 0, 0, 0]) * (1 - step)
    qs, _ = track_targets(arm_chain(setup.robot), setup, table, targets, q_start, (0.0, 0.0, 0.0))
    return qs[-1]


@dataclass(frozen=True)
class ApproachMotion:
    """The joint motion home → start: q(t), q̇(t) (rad, rad/s) at times t (s), and the retreat
    pose it passes through (rad; None on the straight route)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    via: np.ndarray | None


def approach_motion(world, setup: Setup, table: PathTable, home: np.ndarray, q_start: np.ndarray,
                    approach_xi3: float, margin: float, rate_s: float) -> ApproachMotion | None:
    """Home → start, or None when neither route is free of collisions."""
    robot = setup.robot
    routes = [[home, q_start]]
    via = retreat_pose(setup, table, q_start, approach_xi3)
    if np.all(via > robot.q_lower + margin) and np.all(via < robot.q_upper - margin):
        routes.append([home, via, q_start])
    for route in routes:
        if any(line_collides(world, robot, a, b) for a, b in zip(route[:-1], route[1:])):
            continue
        ts, qs, dqs, t0 = [], [], [], 0.0
        for a, b in zip(route[:-1], route[1:]):
            t, q, dq = _time_optimal_line(robot, a, b, rate_s)
            ts.append(t + t0)
            qs.append(q)
            dqs.append(dq)
            t0 += t[-1]
        return ApproachMotion(t=np.concatenate(ts), q=np.concatenate(qs), dq=np.concatenate(dqs),
                              via=route[1] if len(route) == 3 else None)
    return None


def return_motion(world, robot: Robot, q_end: np.ndarray, home: np.ndarray, rate_s: float) -> ApproachMotion | None:
    """The end of the release → home: time-optimal (toppra) along the joint-space line, sampled
    at rate_s (s), or None when that line collides."""
    if line_collides(world, robot, q_end, home):
        return None
    t, q, dq = _time_optimal_line(robot, q_end, home, rate_s)
    return ApproachMotion(t=t, q=q, dq=dq, via=None)

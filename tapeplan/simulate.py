"""Closed-loop check of a plan: the paper's controller on the iiwa's rigid-body dynamics.

Plant, eq. (1): M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + τ_e with pinocchio (mass matrix with the
rotor inertias, the payload on the flange), integrated semi-implicitly at the
controller's Ts; τ clipped to the torque limits.  τ_e = J_Oᵀ w is the roll's wrench w on
the part (contact.py) through the part's body Jacobian.

Controller (Sec. IV, V-B), on the *nominal* kinematics of the plan: ξ(q) by the
projection (39) warm-started and (26)–(32); the impedance law (35)
v = ξ̈^d + M_d⁻¹(f̂_e − D_d ė − K_d e) with f̂_e = Ĵ⁺ᵀ τ_e (the iiwa's joint torque
sensing, as in the paper); the feedback linearisation (33)
τ = M (Ĵ⁺(v − Ĵ̇ q̇) + v_n) + n(q, q̇) − τ_e with the right pseudo-inverse, Ĵ̇ q̇ from the
change of Ĵ over one step; the nullspace PD law (36)
v_n = (I − Ĵ⁺Ĵ)(−D_n q̇ − K_n (q − q0)).  With τ_e compensated, the closed loop in ξ is the
impedance M_d ë + D_d ė + K_d e = f̂_e.  The F/T sensor is sampled every 333 µs, the
part's weight compensated, and transformed into C(p*) at π(p*) like the paper's f̂_e;
it verifies and is not fed back.  SI inside; reports in mm, N, N·m.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from numba import njit

from .cell import NORMAL_FORCE_TOLERANCE
from .contact import RollContact, _contact_in_o, near_roll
from .follow import _coordinate_error
from .kinematics import Setup, tool_in_object, tool_jacobian_in_object
from .path_coordinates import PathTable, _coordinate_map, _coordinates, _evaluate, _project
from .small_linalg import mm, mv

#: Sample time of the F/T sensor (s), as on the paper's ATI sensor.
SENSOR_PERIOD_S = 333e-6
#: How often the set of mesh vertices near the roll is refreshed (steps) and its margin (m):
#: in 64 steps (8 ms) the part moves at most 0.25 mm (30 mm/s along the path, at most 15 mm/s
#: towards the roll), well inside the 1 mm margin.  Every vertex in the set costs ~12 ns a step.
CONTACT_REFRESH_STEPS = 64
CONTACT_MARGIN_M = 0.001
#: Log decimation: every LOG_EVERY-th step goes to sim.csv.
LOG_EVERY = 8
#: Sensor noise: the option gives the force σ (N); torques get 1 % of it per N·m.
SENSOR_NOISE_SCALE = np.array([1, 1, 1, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class SimOptions:
    object_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # true mount error, in O
    object_tilt_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rotation vector, in O
    sensor_noise_n: float = 0.0
    sensor_feedback: bool = False
    seed: int = 0
    controller: bool = True
    contact: bool = True


@dataclass
class SimLog:
    """Every LOG_EVERY-th step (arrays, one row a sample)."""

    t: np.ndarray
    phase: np.ndarray
    e: np.ndarray          # ξ − ξ^d (m, rad)
    xi: np.ndarray
    force_c: np.ndarray    # F/T in C(p*): f (N), m about π(p*) (N·m)
    tau: np.ndarray
    q: np.ndarray
    normal: np.ndarray     # contact F_n (N)


def perturbed_setup(setup: Setup, offset_m: np.ndarray, tilt_rad: np.ndarray) -> Setup:
    """The same setup with the part mounted off by ``offset`` and turned by ``tilt`` (in O)."""
    from dataclasses import replace

    from .path_coordinates import rotation_matrix

    E = np.eye(4)
    E[:3, :3] = rotation_matrix(np.asarray(tilt_rad, dtype=float))
    E[:3, 3] = offset_m
    return replace(setup, object_in_flange=setup.object_in_flange @ E)


@njit(cache=True)
def _controller(T_bf, J_f, q, v, q0, xi_d, dxi_d, ddxi_d, tau_e, J_prev, has_prev, s_prev,
                grid, position, frame, tangent, rate, omega, xi1, O_in_F, T_in_B, ad_nom,
                Md, Dd, Kd, Kn, Dn, Ts, M, nle, use_force):
    """One controller step (33), (35), (36) on the nominal kinematics; returns
    τ (before the torque limits), Ĵ, s*, ξ, e = ξ − ξ^d."""
    T_ot = tool_in_object(T_bf, O_in_F, T_in_B)
    y = T_ot[:3, 3].copy()
    s = _project(grid, position, frame, tangent, rate, omega, y, s_prev)
    xi = _coordinates(grid, position, frame, tangent, rate, omega, xi1, T_ot, s)
    Jy = tool_jacobian_in_object(mm(ad_nom, J_f), y)
    J = mm(_coordinate_map(grid, position, frame, tangent, rate, omega, y, s), Jy)
    e = -_coordinate_error(xi_d, xi)
    de = mv(J, v) - dxi_d
    Jp = mm(J.T, np.linalg.inv(mm(J, J.T)))
    f_hat = mv(Jp.T, tau_e) if use_force else np.zeros(6)  # τ_e: the external torques as the controller knows them
    v_task = ddxi_d + (f_hat - Dd * de - Kd * e) / Md
    Jdot_v = mv(J - J_prev, v) / Ts if has_prev else np.zeros(6)
    v_null = -Dn * v - Kn * (q - q0)
    qdd = mv(Jp, v_task - Jdot_v) + v_null - mv(Jp, mv(J, v_null))
    # computeAllTerms fills the upper triangle of M only
    Ms = np.empty((7, 7))
    for i in range(7):
        for j in range(7):
            Ms[i, j] = M[i, j] if j >= i else M[j, i]
    tau = mv(Ms, qdd) + nle - tau_e
    return tau, J, s, xi, e


@njit(cache=True)
def _contact_torques(T_bf, J_f, v, O_in_F, T_in_B, ad, points, areas, radius, half_length, k, c, mu):
    """The roll's wrench on the part (in O, about O) and τ_e = J_Oᵀ w, the part where it really is."""
    T_ot = tool_in_object(T_bf, O_in_F, T_in_B)
    J_o = mm(ad, J_f)
    twist = mv(J_o, v)
    f, m, fn, _, _ = _contact_in_o(points, areas, T_ot, twist[:3].copy(), twist[3:].copy(), radius, half_length,
                                   k, c, mu)
    w = np.empty(6)
    w[:3] = f
    w[3:] = m
    return f, m, fn, mv(J_o.T, w)


@njit(cache=True)
def _step(T_bf, J_f, M, nle, q, v, q0, xi_d, dxi_d, ddxi_d, J_prev, state,
          grid, position, frame, tangent, rate, omega, xi1, O_in_F, T_in_B, ad_nom, O_in_F_true, T_in_B_true,
          ad_true, points, areas, radius, half_length, k, c, mu, Md, Dd, Kd, Kn, Dn, Ts, torque_limit,
          controller, contact, sensor_value, noise, sample_sensor, log_e, log_xi, log_f, log_tau, log_q, log_fn,
          li, do_log, sensor_feedback, sensor_wrench_o):
    """One step at Ts: the contact (true kinematics), the controller (nominal kinematics), the
    torque limits and the plant (1) — q̈ = M⁻¹(τ + τ_e − n) with pinocchio's M (rotor inertias
    included) and n = C q̇ + g, then semi-implicit Euler.  q, q̇, Ĵ (J_prev), the state
    (s*, whether Ĵ of the previous step exists) and the sensor reading are updated in place;
    with ``do_log`` row ``li`` of the log arrays is written.  Returns the largest |τ|/τ_max."""
    if do_log:
        log_q[li] = q
    if contact:
        f_o, m_o, fn, tau_e = _contact_torques(T_bf, J_f, v, O_in_F_true, T_in_B_true, ad_true, points, areas,
                                               radius, half_length, k, c, mu)
    else:
        f_o, m_o, fn, tau_e = np.zeros(3), np.zeros(3), 0.0, np.zeros(7)
    s = state[0]
    if sample_sensor:
        sensor_wrench_o[:3] = f_o
        sensor_wrench_o[3:] = m_o
        sensor_wrench_o += mv(_wrench_to_o(grid, position, frame, tangent, rate, omega, s), noise)
    # f̂_e from the joint torques (the paper's experiments) or from the F/T sensor's last sample
    tau_known = mv(mm(ad_nom, J_f).T, sensor_wrench_o) if sensor_feedback else tau_e
    if controller:
        tau, J, s, xi, e = _controller(T_bf, J_f, q, v, q0, xi_d, dxi_d, ddxi_d, tau_known, J_prev, state[1] > 0.5,
                                       s, grid, position, frame, tangent, rate, omega, xi1, O_in_F, T_in_B, ad_nom,
                                       Md, Dd, Kd, Kn, Dn, Ts, M, nle, True)
        J_prev[:, :] = J
        state[0] = s
        state[1] = 1.0
    else:
        tau, xi, e = np.zeros(7), np.zeros(6), np.zeros(6)
    if sample_sensor:
        sensor_value[:] = _sensor(grid, position, frame, tangent, rate, omega, s, f_o, m_o) + noise
    frac = np.max(np.abs(tau) / torque_limit)
    for j in range(7):
        tau[j] = min(max(tau[j], -torque_limit[j]), torque_limit[j])
    if do_log:
        log_e[li] = e
        log_xi[li] = xi
        log_f[li] = sensor_value
        log_tau[li] = tau
        log_fn[li] = fn
    Ms = np.empty((7, 7))
    for i in range(7):
        for j in range(7):
            Ms[i, j] = M[i, j] if j >= i else M[j, i]
    a = np.linalg.solve(Ms, tau + tau_e - nle)  # the plant feels the true τ_e
    for j in range(7):
        v[j] += Ts * a[j]
        q[j] += Ts * v[j]
    return frac


@njit(cache=True)
def _wrench_to_o(grid, position, frame, tangent, rate, omega, s):
    """6×6 map of a wrench in C(p*) about π(p*) to O about O's origin (inverse of ``_sensor``)."""
    pi, e, _, _, _ = _evaluate(grid, position, frame, tangent, rate, omega, s)
    A = np.zeros((6, 6))
    R = e.T  # C → O
    A[:3, :3] = R
    A[3:, 3:] = R
    # m_O = m_π + π × f
    P = np.array([[0.0, -pi[2], pi[1]], [pi[2], 0.0, -pi[0]], [-pi[1], pi[0], 0.0]])
    A[3:, :3] = mm(P, R)
    return A


@njit(cache=True)
def _sensor(grid, position, frame, tangent, rate, omega, s, f_o, m_o):
    """The contact wrench in C(p*) about π(p*) (what the compensated F/T sensor reports)."""
    pi, e, _, _, _ = _evaluate(grid, position, frame, tangent, rate, omega, s)
    out = np.empty(6)
    out[:3] = mv(e, f_o)
    out[3:] = mv(e, m_o - np.cross(pi, f_o))
    return out


def run_simulation(model, setup: Setup, true_setup: Setup, table: PathTable, contact: RollContact,
                   points_o: np.ndarray, areas_m2: np.ndarray, traj: dict, q_start: np.ndarray, q0: np.ndarray,
                   impedance, nullspace: tuple[float, float], torque_limit: np.ndarray, options: SimOptions):
    """Simulate the plan's trajectory ``traj`` (t, phase, xi, dxi, ddxi at Ts; SI) from q_start.

    ``model`` is the plant's pinocchio model (payload included); ``setup`` the controller's
    (nominal) kinematics, ``true_setup`` where the part really is.  Per step: pinocchio's
    computeAllTerms (M, nle, Jacobians), the flange Jacobian, the contact (compiled), the
    controller (compiled) and ABA for the plant.
    Returns the log, the largest torque fraction, whether torques saturated, the wall time (s).
    """
    import pinocchio as pin
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(options.seed)
    data = model.createData()
    fid = setup.robot.flange_frame
    t_arr, phase, xi_d, dxi_d, ddxi_d = traj["t"], traj["phase"], traj["xi"], traj["dxi"], traj["ddxi"]
    Ts = float(t_arr[1] - t_arr[0])
    Md, Dd, Kd = (np.asarray(a, dtype=float) for a in (impedance.mass, impedance.damping, impedance.stiffness))
    Kn, Dn = (float(x) for x in nullspace)
    tab = (table.s, table.position, table.frame, table.tangent, table.frame_rate, table.omega, table.xi1)
    tree = cKDTree(points_o)
    q, v = np.array(q_start, dtype=float), np.zeros(7)
    q0 = np.asarray(q0, dtype=float)
    J_prev = np.zeros((6, 7))
    ad_nom = pin.SE3(setup.object_in_flange).inverse().action
    ad_true = pin.SE3(true_setup.object_in_flange).inverse().action
    O_in_F, T_in_B = setup.object_in_flange, setup.tool_in_base
    O_in_F_true, T_in_B_true = true_setup.object_in_flange, true_setup.tool_in_base
    n = len(t_arr)
    n_log = (n + LOG_EVERY - 1) // LOG_EVERY
    log = SimLog(t=t_arr[::LOG_EVERY].copy(), phase=np.asarray(phase[::LOG_EVERY]).copy(), e=np.zeros((n_log, 6)),
                 xi=np.zeros((n_log, 6)), force_c=np.zeros((n_log, 6)), tau=np.zeros((n_log, 7)),
                 q=np.zeros((n_log, 7)), normal=np.zeros(n_log))
    # The sensor's samples: every SENSOR_PERIOD_S, at the first step at or after each.
    sample = np.zeros(n, dtype=bool)
    next_t = 0.0
    for i in range(n):
        if t_arr[i] >= next_t - 1e-12:
            sample[i] = True
            next_t += SENSOR_PERIOD_S
    noise = np.zeros((n, 6))
    if options.sensor_noise_n > 0:
        noise[sample] = rng.normal(0.0, options.sensor_noise_n, (int(sample.sum()), 6)) * SENSOR_NOISE_SCALE
    sensor_value = np.zeros(6)
    sensor_wrench_o = np.zeros(6)  # the last sample in O about O (for --sensor-feedback)
    state = np.zeros(2)  # s*, whether Ĵ of the previous step exists
    max_tau_frac = 0.0
    near_pts, near_areas = np.zeros((0, 3)), np.zeros(0)
    roll = (contact.radius, 0.5 * contact.length, contact.stiffness, contact.damping, contact.rolling_resistance)
    wall = time.perf_counter()
    for k in range(n):
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacement(model, data, fid)
        T_bf = data.oMf[fid].homogeneous
        J_f = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)
        if options.contact and k % CONTACT_REFRESH_STEPS == 0:
            T_ot_true = tool_in_object(T_bf, O_in_F_true, T_in_B_true)
            ball = np.asarray(tree.query_ball_point(T_ot_true[:3, 3], np.hypot(0.5 * contact.length,
                              contact.radius) + CONTACT_MARGIN_M), dtype=int)
            ball.sort()
            sel = ball[near_roll(contact, points_o[ball], T_ot_true, CONTACT_MARGIN_M)]
            near_pts, near_areas = np.ascontiguousarray(points_o[sel]), np.ascontiguousarray(areas_m2[sel])
        frac = _step(T_bf, J_f, data.M, data.nle, q, v, q0, xi_d[k], dxi_d[k], ddxi_d[k], J_prev, state, *tab,
                     O_in_F, T_in_B, ad_nom, O_in_F_true, T_in_B_true, ad_true, near_pts, near_areas, *roll,
                     Md, Dd, Kd, Kn, Dn, Ts, torque_limit, options.controller, options.contact, sensor_value,
                     noise[k], sample[k], log.e, log.xi, log.force_c, log.tau, log.q, log.normal, k // LOG_EVERY,
                     k % LOG_EVERY == 0, options.sensor_feedback, sensor_wrench_o)
        if frac > max_tau_frac:
            max_tau_frac = frac
    saturated = max_tau_frac > 1.0
    return log, max_tau_frac, saturated, time.perf_counter() - wall


#: Pass thresholds (paper Sec. VI): errors in mm, forces in N, torques in N·m.
THRESHOLDS = {"max_abs_e1_mm": 1.2, "max_abs_e2_mm": 1.2, "normal_force_tolerance": NORMAL_FORCE_TOLERANCE,
              "max_tangential_force_n": 1.0, "max_torque_nm": 0.15, "min_clearance_mm": 0.0}
#: The normal force is judged after it settled: from this long into the application (s).
FORCE_SETTLE_S = 0.2


def phase_report(log: SimLog, robot, torque_limit: np.ndarray) -> dict:
    """Per phase: max |e1|, |e2| (mm), normal force mean/min/max (N), max tangential forces
    (N), max torques (N·m) in C(p*), joint-limit reserve (rad) and torque reserve (fraction)."""
    t, ph = np.asarray(log.t), np.asarray(log.phase)
    e, f = np.asarray(log.e), np.asarray(log.force_c)
    q, tau = np.asarray(log.q), np.asarray(log.tau)
    out = {}
    for p, name in ((1, "contact establishment"), (2, "application"), (3, "contact release")):
        m = ph == p
        if not m.any():
            continue
        normal = -f[m, 2]  # the roll pushes the part along −e3
        entry = {"name": name, "t_start_s": float(t[m][0]), "t_end_s": float(t[m][-1]),
                 "max_abs_e1_mm": float(np.abs(e[m, 0]).max() * 1000),
                 "max_abs_e2_mm": float(np.abs(e[m, 1]).max() * 1000),
                 "max_abs_e3_mm": float(np.abs(e[m, 2]).max() * 1000),
                 "normal_force_n": {"mean": float(normal.mean()), "min": float(normal.min()),
                                    "max": float(normal.max())},
                 "max_tangential_force_n": [float(np.abs(f[m, 0]).max()), float(np.abs(f[m, 1]).max())],
                 "max_torque_nm": [float(x) for x in np.abs(f[m, 3:]).max(axis=0)],
                 "joint_limit_reserve_rad": float(np.min(np.minimum(q[m] - robot.q_lower, robot.q_upper - q[m]))),
                 "torque_reserve": float(1.0 - np.max(np.abs(tau[m]) / torque_limit))}
        if p == 2:
            settled = m & (t >= t[m][0] + FORCE_SETTLE_S)
            n2 = -f[settled, 2] if settled.any() else normal
            entry["normal_force_settled_n"] = {"mean": float(n2.mean()), "min": float(n2.min()),
                                               "max": float(n2.max())}
        out[str(p)] = entry
    return out


def failed_criteria(phases: dict, target_n: float, saturated: bool, clearance_mm: float,
                    thresholds: dict = THRESHOLDS) -> list[str]:
    """The criteria the application phase misses (empty: passed)."""
    fails = []
    a = phases.get("2")
    if a is None:
        return ["the plan has no application phase"]
    if a["max_abs_e1_mm"] > thresholds["max_abs_e1_mm"]:
        fails.append(f"|e1| reaches {a['max_abs_e1_mm']:.2f} mm (limit {thresholds['max_abs_e1_mm']} mm)")
    if a["max_abs_e2_mm"] > thresholds["max_abs_e2_mm"]:
        fails.append(f"|e2| reaches {a['max_abs_e2_mm']:.2f} mm (limit {thresholds['max_abs_e2_mm']} mm)")
    nf = a["normal_force_settled_n"]
    lo, hi = (1 - thresholds["normal_force_tolerance"]) * target_n, (1 + thresholds["normal_force_tolerance"]) * target_n
    if nf["min"] < lo:
        fails.append(f"the normal force drops to {max(nf['min'], 0.0):.2f} N (below {lo:.2f} N: the part lifts off)"
                     if nf["min"] < 0.05 * target_n else f"the normal force drops to {nf['min']:.2f} N (below {lo:.2f} N)")
    if nf["max"] > hi:
        fails.append(f"the normal force reaches {nf['max']:.2f} N (above {hi:.2f} N)")
    ft = max(a["max_tangential_force_n"])
    if ft > thresholds["max_tangential_force_n"]:
        fails.append(f"a tangential force reaches {ft:.2f} N (limit {thresholds['max_tangential_force_n']} N)")
    mt = max(a["max_torque_nm"])
    if mt > thresholds["max_torque_nm"]:
        fails.append(f"a contact torque reaches {mt:.3f} N·m (limit {thresholds['max_torque_nm']} N·m)")
    if saturated:
        fails.append("a joint torque hits its limit")
    if clearance_mm <= thresholds["min_clearance_mm"]:
        fails.append("a collision")
    return fails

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

import numba
import numpy as np
from numba import njit, types
from numba.experimental import structref

from .cell import NORMAL_FORCE_TOLERANCE
from .contact import RollContact, _contact_in_o, _near_roll_among, _near_roll_in_grid, vertex_grid
from .follow import _coordinate_error
from .kinematics import Setup, tool_in_object, tool_jacobian_in_object
from .path_coordinates import (PathTable, _coordinate_map_at, _coordinates_at, _evaluate, _evaluate_into,
                               _project_into)
from .small_linalg import cholesky_solve, cross, mm, mv

#: Sample time of the F/T sensor (s), as on the paper's ATI sensor.
SENSOR_PERIOD_S = 333e-6
#: How often the set of mesh vertices near the roll is refreshed (steps) and its margin (m):
#: in 64 steps (8 ms) the part moves at most 0.25 mm (30 mm/s along the path, at most 15 mm/s
#: towards the roll), well inside the 1 mm margin.
CONTACT_REFRESH_STEPS = 64
CONTACT_MARGIN_M = 0.001
#: The vertices the contact sums over: those of that set within a closer margin, refreshed
#: more often — in 8 steps (1 ms) the part moves at most 0.03 mm, well inside 0.125 mm.  Every
#: vertex in it costs a few ns a step, and in the 1 mm set three in four lie outside the roll.
#: Any such set holds every vertex that pushes, in the same order, so the wrench is the same.
CONTACT_CLOSE_STEPS = 8
CONTACT_CLOSE_MARGIN_M = 0.000125
#: Edge of the cells the vertices are bucketed in for the 64-step refresh, in units of the roll's
#: reach (half its diagonal plus CONTACT_MARGIN_M): few cells to visit, few vertices beyond the roll.
CONTACT_GRID_CELL = 0.25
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


# -- the compiled step ---------------------------------------------------------------------
# Everything a simulation's step reads and writes sits in one numba structure (``_Sim``):
# numba unboxes it as one pointer, where ~55 separate arguments cost ~3.7 µs a call.

_F1 = types.Array(types.float64, 1, "C")
_F2 = types.Array(types.float64, 2, "C")
_F3 = types.Array(types.float64, 3, "C")
_F2F = types.Array(types.float64, 2, "F")   # pinocchio's (Eigen's) column-major matrices
_I1 = types.Array(types.int64, 1, "C")
_B1 = types.Array(types.boolean, 1, "C")
_f8 = types.float64


@structref.register
class _SimType(types.StructRef):
    """numba's type of ``_Sim``."""


class _Sim(structref.StructRefProxy):
    """One simulation's state for ``_step`` (built by ``_new_sim``; its arrays are shared with
    the caller, which reads q, q̇, the log and ``state`` from its own references)."""


structref.define_boxing(_SimType, _Sim)

_SIM_FIELDS = [
    # pinocchio's results: views into its data, refreshed in place by computeAllTerms (M, n)
    # and getFrameJacobian (which places the flange frame: R_BF, p_BF)
    ("M", _F2F), ("nle", _F1), ("R_bf", _F2F), ("p_bf", _F1),
    # the plant's state, which pinocchio reads too
    ("q", _F1), ("v", _F1),
    # the trajectory at Ts and the sensor's samples
    ("xi_d", _F2), ("dxi_d", _F2), ("ddxi_d", _F2), ("noise", _F2), ("sample", _B1),
    # the path table (PathTable)
    ("grid", _F1), ("position", _F2), ("frame", _F3), ("tangent", _F2), ("rate", _F3), ("omega", _F2),
    ("xi1", _F1),
    # nominal (controller) and true (plant) kinematics; ad = Ad(T_FO⁻¹)
    ("O_in_F", _F2), ("T_in_B", _F2), ("ad_nom", _F2), ("O_in_F_true", _F2), ("T_in_B_true", _F2),
    ("ad_true", _F2),
    # controller (35), (36) and the torque limits
    ("q0", _F1), ("Md", _F1), ("Dd", _F1), ("Kd", _F1), ("Kn", _f8), ("Dn", _f8), ("Ts", _f8),
    ("torque_limit", _F1), ("controller", types.boolean), ("contact", types.boolean),
    ("sensor_feedback", types.boolean),
    # the roll and the part's vertices (all, in a VertexGrid; those near the roll)
    ("points", _F2), ("areas", _F1), ("order", _I1), ("starts", _I1), ("origin", _F1), ("cell_m", _f8),
    ("dims", _I1), ("radius", _f8), ("half_length", _f8), ("stiffness", _f8), ("damping", _f8), ("mu", _f8),
    ("margin", _f8), ("near_idx", _I1), ("n_near", types.int64), ("close_idx", _I1), ("close_pts", _F2),
    ("close_areas", _F1), ("n_close", types.int64),
    # what carries over from step to step: Ĵ, (s*, whether Ĵ exists, largest |τ|/τ_max),
    # the sensor's reading (in C) and its last sample in O about O (for --sensor-feedback)
    ("J_prev", _F2), ("state", _F1), ("sensor_value", _F1), ("sensor_wrench_o", _F1),
    # the log (SimLog's arrays)
    ("log_e", _F2), ("log_xi", _F2), ("log_f", _F2), ("log_tau", _F2), ("log_q", _F2), ("log_fn", _F1),
    # buffers of _evaluate_into: π, C, π′, C′, π_o′ at s*
    ("pi", _F1), ("e", _F2), ("d1", _F1), ("de", _F2), ("om", _F1),
]
_SIM_TYPE = _SimType(_SIM_FIELDS)


@njit(cache=True)
def _new_sim(pinocchio, plant, trajectory, table, kinematics, control, flags, vertices, roll, carry, log):
    """A ``_Sim`` from the groups of its fields, in ``_SIM_FIELDS``' order (cached machine
    code: the constructor structref generates would compile ~2 s in every process)."""
    sim = structref.new(_SIM_TYPE)
    sim.M, sim.nle, sim.R_bf, sim.p_bf = pinocchio
    sim.q, sim.v = plant
    sim.xi_d, sim.dxi_d, sim.ddxi_d, sim.noise, sim.sample = trajectory
    sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, sim.xi1 = table
    sim.O_in_F, sim.T_in_B, sim.ad_nom, sim.O_in_F_true, sim.T_in_B_true, sim.ad_true = kinematics
    sim.q0, sim.Md, sim.Dd, sim.Kd, sim.Kn, sim.Dn, sim.Ts, sim.torque_limit = control
    sim.controller, sim.contact, sim.sensor_feedback = flags
    sim.points, sim.areas, sim.order, sim.starts, sim.origin, sim.cell_m, sim.dims = vertices
    sim.radius, sim.half_length, sim.stiffness, sim.damping, sim.mu, sim.margin = roll
    sim.J_prev, sim.state, sim.sensor_value, sim.sensor_wrench_o = carry
    sim.log_e, sim.log_xi, sim.log_f, sim.log_tau, sim.log_q, sim.log_fn = log
    n = sim.points.shape[0]
    sim.near_idx, sim.n_near = np.empty(n, dtype=np.int64), 0
    sim.close_idx, sim.close_pts, sim.close_areas, sim.n_close = np.empty(n, dtype=np.int64), np.empty((n, 3)), \
        np.empty(n), 0
    sim.pi, sim.e, sim.d1, sim.de, sim.om = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    return sim


@njit(cache=True)
def _flange_pose(R_bf, p_bf):
    """T_BF (4×4) from pinocchio's rotation and translation (what ``.homogeneous`` builds)."""
    T = np.eye(4)
    T[:3, :3] = R_bf
    T[:3, 3] = p_bf
    return T


@njit(cache=True)
def _full_mass_matrix(M):
    """M with its lower triangle filled: computeAllTerms fills the upper triangle only."""
    Ms = np.empty((7, 7))
    for i in range(7):
        for j in range(7):
            Ms[i, j] = M[i, j] if j >= i else M[j, i]
    return Ms


@njit(cache=True)
def _controller(sim, T_bf, J_f, tau_e, k, Ms):
    """One controller step (33), (35), (36) on the nominal kinematics; returns
    τ (before the torque limits), Ĵ, s*, ξ, e = ξ − ξ^d.  ``tau_e``: the external torques
    as the controller knows them; ``Ms``: the full mass matrix."""
    T_ot = tool_in_object(T_bf, sim.O_in_F, sim.T_in_B)
    y = T_ot[:3, 3].copy()
    s = _project_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, y, sim.state[0],
                      sim.pi, sim.e, sim.d1, sim.de, sim.om)
    # ξ (26)–(30) and L (32) both at s*: one evaluation of the path for the two
    i, w = _evaluate_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, s,
                          sim.pi, sim.e, sim.d1, sim.de, sim.om)
    xi = _coordinates_at(sim.xi1, i, w, sim.pi, sim.e, T_ot)
    Jy = tool_jacobian_in_object(mm(sim.ad_nom, J_f), y)
    J = mm(_coordinate_map_at(sim.pi, sim.e, sim.d1, sim.de, sim.om, y), Jy)
    e = -_coordinate_error(sim.xi_d[k], xi)
    v, q = sim.v, sim.q
    # Ĵ⁺ = Ĵᵀ(ĴĴᵀ)⁻¹, formed as its transpose (ĴĴᵀ)⁻¹Ĵ: ĴĴᵀ is symmetric positive definite
    Jp = cholesky_solve(mm(J, J.T), J).T
    f_hat = mv(Jp.T, tau_e)
    # The vector arithmetic of (35), (36), (33) entry by entry, in the order of the vector
    # expressions in the comments (the same roundings, without a temporary array for each).
    # ė = Ĵ q̇ − ξ̇^d;  v = ξ̈^d + (f̂_e − D_d ė − K_d e) / M_d;  Ĵ̇ q̇ = (Ĵ − Ĵ_prev) q̇ / Ts
    has_prev = sim.state[1] > 0.5
    dxi_d, ddxi_d, Md, Dd, Kd, J_prev, Ts = sim.dxi_d[k], sim.ddxi_d[k], sim.Md, sim.Dd, sim.Kd, sim.J_prev, sim.Ts
    task = np.empty(6)  # v − Ĵ̇ q̇
    for i in range(6):
        acc = 0.0
        for j in range(7):
            acc += J[i, j] * v[j]
        de = acc - dxi_d[i]
        v_task = ddxi_d[i] + (f_hat[i] - Dd[i] * de - Kd[i] * e[i]) / Md[i]
        jdv = 0.0
        if has_prev:
            for j in range(7):
                jdv += (J[i, j] - J_prev[i, j]) * v[j]
            jdv = jdv / Ts
        task[i] = v_task - jdv
    # v_n = −D_n q̇ − K_n (q − q0);  q̈ = Ĵ⁺(v − Ĵ̇ q̇) + v_n − Ĵ⁺(Ĵ v_n)
    Dn, Kn, q0, nle = sim.Dn, sim.Kn, sim.q0, sim.nle  # (a field read per use costs a reference count)
    v_null = np.empty(7)
    for j in range(7):
        v_null[j] = -Dn * v[j] - Kn * (q[j] - q0[j])
    Jv_null = mv(J, v_null)
    qdd = np.empty(7)
    for j in range(7):
        a, b = 0.0, 0.0
        for i in range(6):
            a += Jp[j, i] * task[i]
        for i in range(6):
            b += Jp[j, i] * Jv_null[i]
        qdd[j] = a + v_null[j] - b
    # τ = M q̈ + n − τ_e
    tau = np.empty(7)
    for i in range(7):
        acc = 0.0
        for j in range(7):
            acc += Ms[i, j] * qdd[j]
        tau[i] = acc + nle[i] - tau_e[i]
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
def _refresh_near(sim, T_ot):
    """The vertices within CONTACT_MARGIN_M of the roll (``T_ot``: where the part really is),
    ascending by index, to ``near_idx``."""
    sim.n_near = _near_roll_in_grid(sim.points, sim.order, sim.starts, sim.origin, sim.cell_m, sim.dims, T_ot,
                                    sim.radius, sim.half_length, sim.margin, sim.near_idx)


@njit(cache=True)
def _refresh_close(sim, T_ot):
    """Those of ``near_idx`` within CONTACT_CLOSE_MARGIN_M, in the same (ascending) order — the
    order the contact sums in — copied to ``close_pts``, ``close_areas``."""
    n = _near_roll_among(sim.points, sim.near_idx[:sim.n_near], T_ot, sim.radius, sim.half_length,
                         CONTACT_CLOSE_MARGIN_M, sim.close_idx)
    idx, points, areas, close_pts, close_areas = sim.close_idx, sim.points, sim.areas, sim.close_pts, sim.close_areas
    for m in range(n):
        v = idx[m]
        close_pts[m, 0], close_pts[m, 1], close_pts[m, 2] = points[v, 0], points[v, 1], points[v, 2]
        close_areas[m] = areas[v]
    sim.n_close = n


@njit(cache=True)
def _step(sim, k, J_f):
    """Step k at Ts: the contact (true kinematics), the controller (nominal kinematics), the
    torque limits and the plant (1) — q̈ = M⁻¹(τ + τ_e − n) with pinocchio's M (rotor inertias
    included) and n = C q̇ + g, then semi-implicit Euler.  Call after pinocchio's
    computeAllTerms at (q, q̇) and ``J_f = getFrameJacobian`` (LOCAL) of the flange.  q, q̇,
    Ĵ (J_prev), the state (s*, whether Ĵ of the previous step exists, the largest |τ|/τ_max
    so far) and the sensor reading are updated in place; every LOG_EVERY-th step is logged."""
    T_bf = _flange_pose(sim.R_bf, sim.p_bf)
    do_log, li = k % LOG_EVERY == 0, k // LOG_EVERY
    q, v, state = sim.q, sim.v, sim.state
    if do_log:
        sim.log_q[li] = q
    if sim.contact:
        if k % CONTACT_CLOSE_STEPS == 0:
            T_ot_true = tool_in_object(T_bf, sim.O_in_F_true, sim.T_in_B_true)
            if k % CONTACT_REFRESH_STEPS == 0:
                _refresh_near(sim, T_ot_true)
            _refresh_close(sim, T_ot_true)
        n = sim.n_close
        f_o, m_o, fn, tau_e = _contact_torques(T_bf, J_f, v, sim.O_in_F_true, sim.T_in_B_true, sim.ad_true,
                                               sim.close_pts[:n], sim.close_areas[:n], sim.radius, sim.half_length,
                                               sim.stiffness, sim.damping, sim.mu)
    else:
        f_o, m_o, fn, tau_e = np.zeros(3), np.zeros(3), 0.0, np.zeros(7)
    s = state[0]
    noise = sim.noise[k]
    if sim.sample[k] and sim.sensor_feedback:  # (only --sensor-feedback feeds it back)
        sim.sensor_wrench_o[:3] = f_o
        sim.sensor_wrench_o[3:] = m_o
        sim.sensor_wrench_o += mv(_wrench_to_o(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega,
                                               s), noise)
    # f̂_e from the joint torques (the paper's experiments) or from the F/T sensor's last sample
    tau_known = mv(mm(sim.ad_nom, J_f).T, sim.sensor_wrench_o) if sim.sensor_feedback else tau_e
    Ms = _full_mass_matrix(sim.M)
    if sim.controller:
        tau, J, s, xi, e = _controller(sim, T_bf, J_f, tau_known, k, Ms)
        sim.J_prev[:, :] = J
        state[0] = s
        state[1] = 1.0
    else:
        tau, xi, e = np.zeros(7), np.zeros(6), np.zeros(6)
    if sim.sample[k]:
        if not sim.controller:  # (the controller left π(s*), C(s*) in the buffers)
            _evaluate_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, s,
                           sim.pi, sim.e, sim.d1, sim.de, sim.om)
        sim.sensor_value[:] = _sensor_at(sim.pi, sim.e, f_o, m_o) + noise
    torque_limit = sim.torque_limit
    frac = np.max(np.abs(tau) / torque_limit)
    if frac > state[2]:
        state[2] = frac
    for j in range(7):
        tau[j] = min(max(tau[j], -torque_limit[j]), torque_limit[j])
    if do_log:
        sim.log_e[li] = e
        sim.log_xi[li] = xi
        sim.log_f[li] = sim.sensor_value
        sim.log_tau[li] = tau
        sim.log_fn[li] = fn
    a = cholesky_solve(Ms, (tau + tau_e - sim.nle).reshape(7, 1))  # the plant feels the true τ_e
    Ts = sim.Ts
    for j in range(7):
        v[j] += Ts * a[j, 0]
        q[j] += Ts * v[j]


def _compiled_step(sim: _Sim):
    """``_step``'s machine code for ``sim`` and J_f as getFrameJacobian returns it (C-ordered
    6×7), to call without numba's dispatch: that hashes the type of ``sim`` — all its field
    types — at every call, ~1 µs, a tenth of a step."""
    return _step.compile((numba.typeof(sim), types.int64, _F2))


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
    return _sensor_at(pi, e, f_o, m_o)


@njit(cache=True)
def _sensor_at(pi, e, f_o, m_o):
    """``_sensor`` from π(p*) and C(p*) (rows e1, e2, e3)."""
    out = np.empty(6)
    out[:3] = mv(e, f_o)
    out[3:] = mv(e, m_o - cross(pi, f_o))
    return out


def run_simulation(model, setup: Setup, true_setup: Setup, table: PathTable, contact: RollContact,
                   points_o: np.ndarray, areas_m2: np.ndarray, traj: dict, q_start: np.ndarray, q0: np.ndarray,
                   impedance, nullspace: tuple[float, float], torque_limit: np.ndarray, options: SimOptions):
    """Simulate the plan's trajectory ``traj`` (t, phase, xi, dxi, ddxi at Ts; SI) from q_start.

    ``model`` is the plant's pinocchio model (payload included); ``setup`` the controller's
    (nominal) kinematics, ``true_setup`` where the part really is.  Per step: pinocchio's
    computeAllTerms (M, nle, Jacobians) and the flange Jacobian, then one compiled step
    (``_step``: the contact, the controller, the plant), which reads pinocchio's results in
    place.  Returns the log, the largest torque fraction, whether torques saturated, the wall
    time (s).
    """
    import pinocchio as pin

    rng = np.random.default_rng(options.seed)
    data = model.createData()
    fid = setup.robot.flange_frame
    t_arr, phase = traj["t"], traj["phase"]
    xi_d, dxi_d, ddxi_d = (np.ascontiguousarray(traj[key], dtype=float) for key in ("xi", "dxi", "ddxi"))
    Ts = float(t_arr[1] - t_arr[0])
    Md, Dd, Kd = (np.asarray(a, dtype=float) for a in (impedance.mass, impedance.damping, impedance.stiffness))
    Kn, Dn = (float(x) for x in nullspace)
    tab = tuple(np.ascontiguousarray(a, dtype=float) for a in (table.s, table.position, table.frame, table.tangent,
                                                               table.frame_rate, table.omega, table.xi1))
    q, v = np.array(q_start, dtype=float), np.zeros(7)
    q0 = np.asarray(q0, dtype=float)
    ad_nom = pin.SE3(setup.object_in_flange).inverse().action
    ad_true = pin.SE3(true_setup.object_in_flange).inverse().action
    kinematics = tuple(np.ascontiguousarray(a, dtype=float) for a in (
        setup.object_in_flange, setup.tool_in_base, ad_nom, true_setup.object_in_flange, true_setup.tool_in_base,
        ad_true))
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
    points = np.ascontiguousarray(points_o, dtype=float).reshape(-1, 3)
    reach = np.hypot(0.5 * contact.length, contact.radius) + CONTACT_MARGIN_M
    grid = vertex_grid(points, CONTACT_GRID_CELL * reach)
    state = np.zeros(3)  # s*, whether Ĵ of the previous step exists, the largest |τ|/τ_max
    oMf = data.oMf[fid]
    views = (data.M, data.nle, oMf.rotation, oMf.translation)
    # sim reads these in place each step: they must be views of pinocchio's data (eigenpy gives
    # them so), not copies that would go stale after the first computeAllTerms.
    fresh = (data.M, data.nle, data.oMf[fid].rotation, data.oMf[fid].translation)
    if any(a.ctypes.data != b.ctypes.data for a, b in zip(views, fresh)):
        raise RuntimeError("this pinocchio returns copies of its data, not views; simulate needs views")
    sim = _new_sim(views, (q, v),
                   (xi_d, dxi_d, ddxi_d, noise, sample), tab, kinematics,
                   (q0, Md, Dd, Kd, Kn, Dn, Ts, np.ascontiguousarray(torque_limit, dtype=float)),
                   (bool(options.controller), bool(options.contact), bool(options.sensor_feedback)),
                   (points, np.ascontiguousarray(areas_m2, dtype=float), grid.order, grid.starts, grid.origin,
                    grid.cell_m, grid.dims),
                   (float(contact.radius), 0.5 * contact.length, float(contact.stiffness), float(contact.damping),
                    float(contact.rolling_resistance), CONTACT_MARGIN_M),
                   (np.zeros((6, 7)), state, np.zeros(6), np.zeros(6)),
                   (log.e, log.xi, log.force_c, log.tau, log.q, log.normal))
    step = _compiled_step(sim)
    local = pin.ReferenceFrame.LOCAL
    wall = time.perf_counter()
    for k in range(n):
        pin.computeAllTerms(model, data, q, v)
        # also places the flange frame (data.oMf[fid], which sim reads)
        J_f = pin.getFrameJacobian(model, data, fid, local)
        step(sim, k, J_f)
    wall = time.perf_counter() - wall
    max_tau_frac = float(state[2])
    return log, max_tau_frac, max_tau_frac > 1.0, wall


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

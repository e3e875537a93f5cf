"""Closed-loop check of a plan: the paper's controller on the iiwa's rigid-body dynamics.

Plant, eq. (1): M(q) q̈ + C(q, q̇) q̇ + g(q) = τ + τ_e with pinocchio (mass matrix with the
rotor inertias, the payload on the flange), integrated semi-implicitly at the
controller's Ts; τ clipped to the torque limits.  τ_e = J_Oᵀ w is the roll's wrench w on
the part — its layer's pressure integrated over the part's triangles (contact.py) — through
the part's body Jacobian.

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

That is the ideal plant (``--ideal``: the controller's own model).  The realistic one
(``Plant.errors``, robot/plant_errors.py) adds the joints' friction the torque sensors see
(measured), the drives' friction and rotors behind joint torque feedback, the joint torque sensors on the gearboxes' output side with the τ_e estimate
formed from them, the torque loop's delay (and lag), the payload's error (``_realistic_plant``,
``_estimated_tau_e``).

Where the plan runs (``SimOptions.target``, robot/targets.py): the paper's loop at Ts, or the
controller every 1 ms with its command a cycle late and held and the robot adding its own gravity
compensation and joint impedance (``_overlay_command``, ``_robot_torque``), or the joint path on
that impedance alone; the plant integrates at Ts in every case.

``run_simulation`` takes the ``Plant``, the ``Controller``, the ``PartContact``, the desired
trajectory and ``SimOptions`` and returns a ``SimRun`` (its ``SimLog``); robot/trials.py
runs and judges the trials of a plan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numba
import numpy as np
from numba import njit, types
from numba.core import cgutils, imputils
from numba.core.datamodel import default_manager, models
from numba.core.extending import lower_getattr_generic, lower_setattr_generic
from numba.core.typing.templates import AttributeTemplate, infer_getattr
from numba.experimental import structref

from tapeplan.robot.cell import Impedance
from tapeplan.robot.contact import (GAP_COLUMN, RollContact, contact_in_o_into, contact_scratch, near_roll_among,
                                    near_roll_in_grid, triangle_grid)
from tapeplan.robot.follow import coordinate_error_into
from tapeplan.robot.kinematics import (Setup, arm_dynamics, arm_dynamics_into, dynamics_scratch, tool_in_object_into,
                                       tool_jacobian_in_object_into)
from tapeplan.robot.plant_errors import (IDEAL, PlantErrors, first_order_gain, friction_table_at_rest, friction_torque_into,
                                         payload_difference_into)
from tapeplan.robot.path_coordinates import (PathTable, coordinate_map_into, coordinates_into, evaluate_path,
                                             evaluate_path_into, project_into, rotation_matrix)
from tapeplan.robot.targets import PAPER, ExecutionTarget
from tapeplan.robot.trajectory import DesiredTrajectory
from tapeplan.small_linalg import cholesky_into, cholesky_solve_into, mm, mm_into, mv, mv_into

#: Sample time of the F/T sensor (s), as on the paper's ATI sensor.
SENSOR_PERIOD_S = 333e-6
#: How often the set of the part's triangles near the roll is refreshed (steps) and its margin
#: (m): the closer set below is chosen from it up to 48 steps after a refresh, when a triangle
#: within CONTACT_CLOSE_MARGIN_M of the roll lay at most that plus CONTACT_SPEED_M_S · 48 Ts =
#: 0.125 + 0.36 mm from it at the refresh — inside 0.6 mm (every triangle that can push is in
#: both sets, so the wrench is the same as with a wider margin; the set is ~0.8 times 1 mm's).
CONTACT_REFRESH_STEPS = 64
CONTACT_MARGIN_M = 0.0006
#: The triangles the contact integrates over: those of that set within a closer margin,
#: refreshed more often — in 16 steps (2 ms) the part moves at most 0.06 mm, inside 0.125 mm.
#: Every triangle in it costs 10–30 ns a step, and in the 0.6 mm set most lie outside the roll.
#: Any such set holds every triangle that pushes, in the same order, so the wrench is the same.
CONTACT_CLOSE_STEPS = 16
CONTACT_CLOSE_MARGIN_M = 0.000125
#: Twice the most a point of the part moves relative to the roll (m/s; 30 mm/s along the path, at
#: most 15 mm/s towards the roll): a triangle that lay farther from the roll, at a refresh, than
#: this speed times the time since cannot touch it and is passed over (its integral would be 0).
CONTACT_SPEED_M_S = 0.06
#: Edge of the cells the triangles are bucketed in for the 64-step refresh, in units of the
#: roll's reach (half its diagonal plus CONTACT_MARGIN_M): few cells to visit, few triangles
#: beyond the roll.
CONTACT_GRID_CELL = 0.25
#: Log decimation: every LOG_EVERY-th step goes to sim.csv.
LOG_EVERY = 8
#: Sensor noise: the option gives the force σ (N); torques get 1 % of it per N·m.
SENSOR_NOISE_SCALE = np.array([1, 1, 1, 0.01, 0.01, 0.01])


@dataclass(frozen=True)
class Plant:
    """The simulated arm: ``model`` the pinocchio model the controller uses (the payload on the
    flange included), ``setup`` the true kinematics (where the part really is), the torque
    limits (N·m), and how the real arm differs from ``model`` (``errors``; plant_errors.py):
    ``payload_rows`` the point masses whose dynamics are added to the model's — rows (sign,
    mass kg, centre in the flange frame m), the nominal payload with sign −1, the true one +1
    (``plant_errors.payload_rows``; none for the ideal plant)."""

    model: object
    setup: Setup
    torque_limit: np.ndarray
    errors: PlantErrors = IDEAL
    payload_rows: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))


@dataclass(frozen=True)
class Controller:
    """The paper's controller as the plan sets it: the nominal kinematics ``setup``, the path
    ``table``, the impedance (35), the nullspace PD law (36) — K_n (1/s²), D_n (1/s) — and its
    rest configuration q0 (rad)."""

    setup: Setup
    table: PathTable
    impedance: Impedance
    nullspace_stiffness: float
    nullspace_damping: float
    q0: np.ndarray


@dataclass(frozen=True)
class PartContact:
    """The roll and the part's surface it presses on: the mesh's triangles (m, in O) as
    ``contact.surface_triangles`` tabulates them (corners, area, how each is integrated)."""

    roll: RollContact
    triangles_o: np.ndarray


@dataclass(frozen=True)
class SimOptions:
    object_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # true mount error, in O
    object_tilt_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rotation vector, in O
    sensor_noise_n: float = 0.0
    sensor_feedback: bool = False
    seed: int = 0
    controller: bool = True
    contact: bool = True
    target: ExecutionTarget = PAPER  # where the plan runs (robot/targets.py)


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
    # the realistic plant's (None for the ideal one), N·m: the torques the joints got (the commands
    # through the torque loop's delay and lag), what the joint torque sensors measured over the
    # step (τ_J + offset + noise), τ_e and the controller's estimate τ̂_e of it
    tau_joint: np.ndarray = None
    tau_sensor: np.ndarray = None
    tau_e: np.ndarray = None
    tau_e_hat: np.ndarray = None
    # a target whose robot adds its own torque (robot/targets.py): that torque (gravity
    # compensation and joint impedance), N·m; the joints got tau_joint + tau_robot
    tau_robot: np.ndarray = None


@dataclass(frozen=True)
class SimRun:
    """One simulation: its log, the largest |τ|/τ_max (before the limits clip it) with its joint
    (1–7) and time (s), whether a torque hit its limit, the wall time (s)."""

    log: SimLog
    max_torque_fraction: float
    torque_saturated: bool
    wall_s: float
    max_torque_joint: int = 0
    max_torque_time_s: float = 0.0


def perturbed_setup(setup: Setup, offset_m: np.ndarray, tilt_rad: np.ndarray) -> Setup:
    """The same setup with the part mounted off by ``offset`` and turned by ``tilt`` (in O)."""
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
_I1 = types.Array(types.int64, 1, "C")
_B1 = types.Array(types.boolean, 1, "C")
_f8 = types.float64


class _SimType(types.StructRef):
    """numba's type of ``_Sim``."""


def _register_unowned_array_reads(struct_typeclass) -> None:
    """``structref.register`` for ``struct_typeclass``, but a field read of an array gives it
    without its owner (a NULL meminfo and parent): numba then counts no references to it.

    structref's own read takes a reference to the field's array (and drops it after its last
    use), an atomic add on the array's meminfo each time: the step reads its fields ~600 times,
    so those were about a quarter of its time.  The structure still owns its arrays (a field's
    assignment takes a reference and drops the old one, as structref's), and every read is used
    while the structure is alive (the step's caller holds it).  So a read array must not be
    stored in another field, returned to Python or outlive the structure."""
    default_manager.register(struct_typeclass, models.StructRefModel)

    @infer_getattr
    class _Fields(AttributeTemplate):
        key = struct_typeclass

        def generic_resolve(self, typ, attr):
            return typ.field_dict.get(attr)

    def payload(context, builder, typ, val):
        meminfo = cgutils.create_struct_proxy(typ)(context, builder, value=val).meminfo
        data_type = context.data_model_manager[typ.get_data_type()].get_value_type()
        data = builder.bitcast(context.nrt.meminfo_data(builder, meminfo), data_type.as_pointer())
        return cgutils.create_struct_proxy(typ.get_data_type())(context, builder, ref=data)

    @lower_getattr_generic(struct_typeclass)
    def _read(context, builder, typ, val, attr):
        value, field_type = getattr(payload(context, builder, typ, val), attr), typ.field_dict[attr]
        if not isinstance(field_type, types.Array):
            return imputils.impl_ret_borrowed(context, builder, field_type, value)
        array = cgutils.create_struct_proxy(field_type)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        array.parent = cgutils.get_null_value(array.parent.type)
        return array._getvalue()

    @lower_setattr_generic(struct_typeclass)
    def _write(context, builder, sig, args, attr):
        (typ, value_type), (instance, value) = sig.args, args
        data = payload(context, builder, typ, instance)
        cast = context.cast(builder, value, value_type, typ.field_dict[attr])
        old = getattr(data, attr)
        context.nrt.incref(builder, value_type, cast)
        context.nrt.decref(builder, value_type, old)  # (after the incref: the value may be the old one)
        setattr(data, attr, cast)


_register_unowned_array_reads(_SimType)


class _Sim(structref.StructRefProxy):
    """One simulation's state for ``_step`` (built by ``_new_sim``; its arrays are shared with
    the caller, which reads q, q̇, the log and ``state`` from its own references)."""


structref.define_boxing(_SimType, _Sim)

_SIM_FIELDS = [
    # the arm's dynamics terms at the step's (q, q̇) (kinematics.arm_dynamics_into): M (both
    # triangles), n = C q̇ + g, the flange's LOCAL Jacobian J_f (its pose in ``T_bf``); the model
    # they come from (ArmDynamics: the chain, the bodies' mass, centre, inertia, the armature,
    # gravity) and their scratch (the joints' poses, dynamics_scratch's work)
    ("M", _F2), ("nle", _F1), ("J_f", _F2), ("joint_rotation", _F3), ("joint_translation", _F2),
    ("flange_in_joint", _F2), ("body_mass", _F1), ("body_com", _F2), ("body_inertia", _F3), ("model_armature", _F1),
    ("model_gravity", _F1), ("joint_R", _F3), ("joint_p", _F2), ("dynamics_work", _F2),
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
    # the roll and the part's triangles (all, in a TriangleGrid, with the grid's visit stamps;
    # those near the roll; those close to it, copied), the contact's scratch (contact_scratch)
    ("tris", _F2), ("order", _I1), ("spheres", _F2), ("starts", _I1), ("origin", _F1), ("cell_m", _f8),
    ("dims", _I1), ("radius", _f8), ("half_length", _f8), ("stiffness", _f8), ("damping", _f8), ("mu", _f8),
    ("margin", _f8), ("stamp", _I1), ("near_idx", _I1), ("near_gap", _F1), ("near_tris", _F2),
    ("n_near", types.int64), ("close_idx", _I1), ("close_gap", _F1), ("close_tris", _F2), ("n_close", types.int64),
    ("contact_poly", _F2), ("contact_work", _F1),
    # what carries over from step to step: Ĵ, (s*, whether Ĵ exists, largest |τ|/τ_max, its
    # step and joint),
    # the sensor's reading (in C) and its last sample in O about O (for --sensor-feedback)
    ("J_prev", _F2), ("state", _F1), ("sensor_value", _F1), ("sensor_wrench_o", _F1),
    # the log (SimLog's arrays)
    ("log_e", _F2), ("log_xi", _F2), ("log_f", _F2), ("log_tau", _F2), ("log_q", _F2), ("log_fn", _F1),
    # buffers of evaluate_path_into: π, C, π′, C′, π_o′ at s*
    ("pi", _F1), ("e", _F2), ("d1", _F1), ("de", _F2), ("om", _F1),
    # the step's intermediate results, written anew every step: held here because a numba
    # allocation costs ~30 ns and a step made ~70 of them.  The poses T_BF, T_BO, T_OT (4×4);
    # J_O = Ad J_f (6×7); the contact's scratch (part's twist, R_TO, _wrench's v_lin, ω_T), its
    # wrench (f, m in O about O) and τ_e; the controller's τ_e, ξ, ξ − ξ^d, the rotations of
    # ξ^d_o, ξ_o and of the error (3×3), the map L (32), (ẏ_p, ω_y)'s Jacobian, Ĵ, ĴĴᵀ, Ĵ⁺ᵀ
    # (6×7), f̂_e, v − Ĵ̇q̇, v_n, Ĵ v_n, q̈, τ; the full M, a Cholesky factor, the plant's
    # right-hand side and q̈ (7×1)
    ("T_bf", _F2), ("T_bo", _F2), ("T_ot", _F2), ("J_o", _F2), ("twist", _F1), ("R_to", _F2), ("lin", _F1),
    ("w_t", _F1), ("wrench", _F1), ("tau_e", _F1), ("tau_known", _F1), ("xi", _F1), ("err", _F1),
    ("R_d", _F2), ("R_c", _F2), ("R_e", _F2), ("L", _F2), ("Jy", _F2), ("J", _F2), ("JJt", _F2), ("Jp_t", _F2),
    ("f_hat", _F1), ("task", _F1), ("v_null", _F1), ("Jv_null", _F1), ("qdd", _F1), ("tau", _F1),
    ("Ms", _F2), ("chol", _F2), ("rhs", _F2), ("acc", _F2),
    # the realistic plant (plant_errors.py; unused when ``realistic`` is false): whether τ_e is
    # estimated from the joint torque sensors, the torque delay (steps) and its line of commands
    # (one row per step of delay and one), the torque loop's lag α and its output (the torque
    # the joints got), the link side's torque τ_J over the last step; the drives' friction law
    # (5×7: plant_errors.friction_table_at_rest, as the friction tables below) and the share of
    # it the links feel, (1 + error)/(1 + K_T); K_T/(1 + K_T) (the share of the sensors' offset
    # and noise the torque loop passes on); the model's armature B̂, what of it torque feedback
    # takes off the controller's M (B̂ K_T/(1 + K_T)), the arm's rotor inertias less the
    # controller's; the payload rows; the bias acceleration of the flange's joint (from the
    # dynamics terms), the flange in that joint's frame, gravity; the sensors' noise (a row per
    # step) and offset; q̇ of the previous step, the estimate τ̂_e (tared, then
    # low-passed with α_e) and its tare; ΔM, Δn, the friction law's τ_f and scratch
    ("realistic", types.boolean), ("estimate_tau_e", types.boolean), ("delay", types.int64), ("tau_line", _F2),
    ("torque_alpha", _f8), ("tau_joint", _F1), ("tau_link", _F1), ("fric", _F2), ("friction_felt", _f8),
    ("loop_share", _f8), ("armature", _F1), ("b_reduce", _F1), ("d_armature", _F1), ("payloads", _F2),
    ("a_joint", _F1), ("R_jf", _F2), ("p_jf", _F1), ("gravity", _F1), ("tau_noise", _F2), ("tau_offset", _F1),
    ("estimate_alpha", _f8), ("v_prev", _F1), ("tau_hat", _F1), ("tau_tare", _F1), ("dM", _F2), ("dn", _F1),
    ("tau_f", _F1), ("Jc", _F2), ("pe_work", _F1), ("log_real", _F3),
    # the link friction the joint torque sensors see (plant_errors.STURZ_2017_FRICTION; 4×7 as
    # ``fric``), whether there is one, and its torque
    ("link_fric", _F2), ("has_link_friction", types.boolean), ("tau_fl", _F1),
    # the controller's model of that friction, which its τ_e estimate adds back (4×7; whether
    # there is one), and its torque
    ("fric_model", _F2), ("has_friction_model", types.boolean), ("tau_fm", _F1),
    # whether the drives have friction (``fric``; none: τ_f stays 0)
    ("has_friction", types.boolean),
    # the execution target (robot/targets.py; the paper's: every step, nothing added): the
    # controller's cycle in steps and its period (s); whether the robot adds its own gravity
    # compensation g (the model's, from the dynamics terms) and joint impedance K_j, ζ_j; whether the
    # controller's torque is replaced by the joint path's (the position target) and that path
    # (a row per step); the joint position sent and the one acting (one cycle late); the robot's
    # own torque
    ("period", types.int64), ("Tc", _f8), ("robot_gravity", types.boolean), ("position_mode", types.boolean),
    ("g", _F1), ("Kj", _F1), ("zeta", _F1), ("q_path", _F2), ("q_sent", _F1), ("q_cmd", _F1), ("tau_robot", _F1),
]
_SIM_TYPE = _SimType(_SIM_FIELDS)


@njit(cache=True)
def _new_sim(dynamics, plant, trajectory, table, kinematics, control, flags, triangles, roll, carry, log, real,
             target):
    """A ``_Sim`` from the groups of its fields, in ``_SIM_FIELDS``' order, with its buffers
    allocated (cached machine code: the constructor structref generates would compile ~2 s in
    every process)."""
    sim = structref.new(_SIM_TYPE)
    (sim.joint_rotation, sim.joint_translation, sim.flange_in_joint, sim.body_mass, sim.body_com, sim.body_inertia,
     sim.model_armature, sim.model_gravity, sim.joint_R, sim.joint_p, sim.dynamics_work) = dynamics
    n_joints = sim.joint_rotation.shape[0]
    sim.M, sim.nle, sim.J_f = np.empty((n_joints, n_joints)), np.empty(n_joints), np.empty((6, n_joints))
    sim.q, sim.v = plant
    sim.xi_d, sim.dxi_d, sim.ddxi_d, sim.noise, sim.sample = trajectory
    sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, sim.xi1 = table
    sim.O_in_F, sim.T_in_B, sim.ad_nom, sim.O_in_F_true, sim.T_in_B_true, sim.ad_true = kinematics
    sim.q0, sim.Md, sim.Dd, sim.Kd, sim.Kn, sim.Dn, sim.Ts, sim.torque_limit = control
    sim.controller, sim.contact, sim.sensor_feedback = flags
    sim.tris, sim.order, sim.spheres, sim.starts, sim.origin, sim.cell_m, sim.dims, sim.contact_poly, \
        sim.contact_work = triangles
    sim.radius, sim.half_length, sim.stiffness, sim.damping, sim.mu, sim.margin = roll
    sim.J_prev, sim.state, sim.sensor_value, sim.sensor_wrench_o = carry
    sim.log_e, sim.log_xi, sim.log_f, sim.log_tau, sim.log_q, sim.log_fn = log
    (sim.realistic, sim.estimate_tau_e, sim.delay, sim.torque_alpha, sim.fric, sim.friction_felt, sim.loop_share,
     sim.armature, sim.b_reduce, sim.d_armature, sim.payloads, sim.a_joint, sim.R_jf, sim.p_jf, sim.gravity,
     sim.tau_noise, sim.tau_offset, sim.estimate_alpha, sim.log_real, sim.link_fric, sim.has_link_friction,
     sim.fric_model, sim.has_friction_model, sim.has_friction) = real
    sim.tau_fl, sim.tau_fm = np.zeros(7), np.zeros(7)
    sim.period, sim.Tc, sim.robot_gravity, sim.position_mode, sim.g, sim.Kj, sim.zeta, sim.q_path = target
    sim.q_sent, sim.q_cmd, sim.tau_robot = np.zeros(7), np.zeros(7), np.zeros(7)
    sim.tau_line, sim.tau_joint, sim.tau_link = np.zeros((sim.delay + 1, 7)), np.zeros(7), np.zeros(7)
    sim.v_prev, sim.tau_hat, sim.tau_tare = np.zeros(7), np.zeros(7), np.zeros(7)
    sim.dM, sim.dn, sim.tau_f = np.empty((7, 7)), np.zeros(7), np.zeros(7)
    sim.Jc, sim.pe_work = np.empty((3, 7)), np.empty(15)
    n = sim.tris.shape[0]
    sim.stamp = np.zeros(n, dtype=np.int64)
    sim.near_idx, sim.near_gap, sim.near_tris, sim.n_near = np.empty(n, dtype=np.int64), np.empty(n), \
        np.empty((n, sim.tris.shape[1])), 0
    sim.close_idx, sim.close_gap, sim.close_tris, sim.n_close = np.empty(n, dtype=np.int64), np.empty(n), \
        np.empty((n, sim.tris.shape[1])), 0
    sim.pi, sim.e, sim.d1, sim.de, sim.om = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    sim.T_bf, sim.T_bo, sim.T_ot = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    sim.J_o, sim.twist, sim.R_to, sim.lin, sim.w_t = np.empty((6, 7)), np.empty(6), np.empty((3, 3)), np.empty(6), \
        np.empty(3)
    sim.wrench, sim.tau_e, sim.tau_known, sim.xi, sim.err = np.zeros(6), np.zeros(7), np.empty(7), np.zeros(6), \
        np.zeros(6)
    sim.R_d, sim.R_c, sim.R_e = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    sim.L, sim.Jy, sim.J, sim.JJt, sim.Jp_t = np.empty((6, 6)), np.empty((6, 7)), np.empty((6, 7)), \
        np.empty((6, 6)), np.empty((6, 7))
    sim.f_hat, sim.task, sim.v_null, sim.Jv_null = np.empty(6), np.empty(6), np.empty(7), np.empty(6)
    sim.qdd, sim.tau = np.empty(7), np.zeros(7)
    sim.Ms, sim.chol, sim.rhs, sim.acc = np.empty((7, 7)), np.empty((7, 7)), np.empty((7, 1)), np.empty((7, 1))
    return sim


@njit(cache=True)
def _dynamics(sim):
    """The arm's dynamics terms at (q, q̇) to ``sim.M``, ``nle``, ``J_f``, ``T_bf``, ``a_joint``
    (and ``g`` on a target whose robot adds its gravity compensation)."""
    arm_dynamics_into(sim.q, sim.v, sim.joint_rotation, sim.joint_translation, sim.flange_in_joint, sim.body_mass,
                      sim.body_com, sim.body_inertia, sim.model_armature, sim.model_gravity, sim.robot_gravity,
                      sim.joint_R, sim.joint_p, sim.dynamics_work, sim.M, sim.nle, sim.g, sim.T_bf, sim.J_f,
                      sim.a_joint)


@njit(cache=True)
def _full_mass_matrix_into(M, Ms):
    """M copied to ``Ms`` (which the realistic plant changes in place)."""
    for i in range(7):
        for j in range(7):
            Ms[i, j] = M[i, j]


@njit(cache=True)
def _task_jacobian(sim, J_f, y):
    """Ĵ = L(s*) J(q) (32), (19) on the nominal kinematics, to ``sim.J``; ``y``: T's position
    in O.  Needs π … π_o′ at s* in the buffers (``evaluate_path_into``)."""
    tool_jacobian_in_object_into(mm_into(sim.ad_nom, J_f, sim.J_o), y, sim.Jy)
    mm_into(coordinate_map_into(sim.pi, sim.e, sim.d1, sim.de, sim.om, y, sim.L), sim.Jy, sim.J)


@njit(cache=True)
def _pseudo_inverse_t_into(J, JJt, L, X):
    """Ĵ⁺ᵀ = (ĴĴᵀ)⁻¹Ĵ (6×7) to ``X`` with ĴĴᵀ and its Cholesky factor formed in ``JJt``, ``L``:
    ``cholesky_solve_into(mm_into(J, J.T, JJt), J, L, X)`` entry by entry, the same roundings —
    ĴĴᵀ's lower triangle only (the factorisation reads no more), and the triangular solves
    of the seven right-hand sides side by side, where one after another each division waited
    for the last (~0.5 µs of a step)."""
    n, m = J.shape[0], J.shape[1]
    for i in range(n):
        for j in range(i + 1):
            acc = 0.0
            for k in range(m):
                acc += J[i, k] * J[j, k]
            JJt[i, j] = acc
    if not cholesky_into(JJt, n, L, 0.0):
        raise np.linalg.LinAlgError("Matrix is not positive definite.")
    for i in range(n):  # L y = b
        d = L[i, i]
        for c in range(m):
            acc = J[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / d
    for i in range(n - 1, -1, -1):  # Lᵀ x = y
        d = L[i, i]
        for c in range(m):
            acc = X[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / d
    return X


@njit(cache=True)
def _controller(sim, J_f, tau_e, k):
    """One controller step (33), (35), (36) on the nominal kinematics; ``tau_e``: the external
    torques as the controller knows them.  Needs T_BF and the full M (``sim.Ms``); leaves τ
    (before the torque limits), Ĵ, ξ, e = ξ − ξ^d in ``sim.tau``, ``sim.J``, ``sim.xi``,
    ``sim.err``; returns s*."""
    T_ot = tool_in_object_into(sim.T_bf, sim.O_in_F, sim.T_in_B, sim.T_bo, sim.T_ot)
    y = T_ot[:3, 3]
    s = project_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, y, sim.state[0],
                      sim.pi, sim.e, sim.d1, sim.de, sim.om)
    # ξ (26)–(30) and L (32) both at s*: one evaluation of the path for the two
    i, w = evaluate_path_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, s,
                          sim.pi, sim.e, sim.d1, sim.de, sim.om)
    xi = coordinates_into(sim.xi1, i, w, sim.pi, sim.e, T_ot, sim.R_e, sim.xi)
    _task_jacobian(sim, J_f, y)
    J = sim.J
    e = coordinate_error_into(sim.xi_d[k], xi, sim.R_d, sim.R_c, sim.R_e, sim.err)
    for j in range(6):
        e[j] = -e[j]
    v, q = sim.v, sim.q
    # Ĵ⁺ = Ĵᵀ(ĴĴᵀ)⁻¹, formed as its transpose (ĴĴᵀ)⁻¹Ĵ: ĴĴᵀ is symmetric positive definite
    Jp = _pseudo_inverse_t_into(J, sim.JJt, sim.chol, sim.Jp_t).T
    f_hat = mv_into(Jp.T, tau_e, sim.f_hat)
    # The vector arithmetic of (35), (36), (33) entry by entry, in the order of the vector
    # expressions in the comments (the same roundings, without a temporary array for each).
    # ė = Ĵ q̇ − ξ̇^d;  v = ξ̈^d + (f̂_e − D_d ė − K_d e) / M_d;  Ĵ̇ q̇ = (Ĵ − Ĵ_prev) q̇ / Ts
    has_prev = sim.state[1] > 0.5
    dxi_d, ddxi_d, Md, Dd, Kd, J_prev, Ts = sim.dxi_d[k], sim.ddxi_d[k], sim.Md, sim.Dd, sim.Kd, sim.J_prev, sim.Tc
    task = sim.task  # v − Ĵ̇ q̇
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
    v_null = sim.v_null
    for j in range(7):
        v_null[j] = -Dn * v[j] - Kn * (q[j] - q0[j])
    Jv_null = mv_into(J, v_null, sim.Jv_null)
    qdd = sim.qdd
    for j in range(7):
        a, b = 0.0, 0.0
        for i in range(6):
            a += Jp[j, i] * task[i]
        for i in range(6):
            b += Jp[j, i] * Jv_null[i]
        qdd[j] = a + v_null[j] - b
    # τ = M q̈ + n − τ_e
    tau, Ms = sim.tau, sim.Ms
    for i in range(7):
        acc = 0.0
        for j in range(7):
            acc += Ms[i, j] * qdd[j]
        tau[i] = acc + nle[i] - tau_e[i]
    return s


@njit(cache=True)
def _contact_torques(sim, J_f, k):
    """The roll's wrench on the part (in O, about O) to ``sim.wrench`` and τ_e = J_Oᵀ w to
    ``sim.tau_e`` at step k, the part where it really is (``sim.T_ot``: its T_OT); returns F_n."""
    J_o = mm_into(sim.ad_true, J_f, sim.J_o)
    twist = mv_into(J_o, sim.v, sim.twist)
    moved = CONTACT_SPEED_M_S * sim.Ts * (k % CONTACT_CLOSE_STEPS)  # since the close set was chosen
    fn, _ = contact_in_o_into(sim.close_tris[:sim.n_close], sim.T_ot, twist[:3], twist[3:], sim.radius,
                              sim.half_length, sim.stiffness, sim.damping, sim.mu, moved, sim.R_to, sim.lin,
                              sim.w_t, sim.contact_poly, sim.contact_work, sim.wrench)
    mv_into(J_o.T, sim.wrench, sim.tau_e)
    return fn


@njit(cache=True)
def _refresh_near(sim, T_ot, k):
    """The triangles within CONTACT_MARGIN_M of the roll (``T_ot``: where the part really is),
    ascending by index, to ``near_idx``, their distances' bounds to ``near_gap``, their rows
    copied to ``near_tris`` (at step k: its grid visits stamped k + 1)."""
    n = near_roll_in_grid(sim.tris, sim.order, sim.spheres, sim.starts, sim.origin, sim.cell_m, sim.dims, T_ot,
                          sim.radius, sim.half_length, sim.margin, sim.stamp, k + 1, sim.near_idx, sim.near_gap)
    idx, tris, near = sim.near_idx, sim.tris, sim.near_tris
    for m in range(n):
        for j in range(tris.shape[1]):
            near[m, j] = tris[idx[m], j]
    sim.n_near = n


@njit(cache=True)
def _refresh_close(sim, T_ot, k):
    """Those of ``near_idx`` within CONTACT_CLOSE_MARGIN_M at step k, in the same (ascending)
    order — the order the contact sums in — copied to ``close_tris`` with their distances'
    bounds (those farther at the near set's refresh than the margin and what the part can have
    moved since are not looked at)."""
    moved = CONTACT_SPEED_M_S * sim.Ts * (k % CONTACT_REFRESH_STEPS)
    n = near_roll_among(sim.near_tris[:sim.n_near], sim.near_gap[:sim.n_near], moved, T_ot, sim.radius,
                         sim.half_length, CONTACT_CLOSE_MARGIN_M, sim.close_idx, sim.close_gap)
    idx, gap, near, close = sim.close_idx, sim.close_gap, sim.near_tris, sim.close_tris
    for m in range(n):
        for j in range(near.shape[1]):
            close[m, j] = near[idx[m], j]
        close[m, GAP_COLUMN] = gap[m]
    sim.n_close = n


@njit(cache=True)
def _contact(sim, k, J_f):
    """The contact at step k where the part really is (its triangle sets refreshed when due);
    returns F_n, the wrench and τ_e in ``sim.wrench``, ``sim.tau_e``."""
    T_ot = tool_in_object_into(sim.T_bf, sim.O_in_F_true, sim.T_in_B_true, sim.T_bo, sim.T_ot)
    if k % CONTACT_CLOSE_STEPS == 0:
        if k % CONTACT_REFRESH_STEPS == 0:
            _refresh_near(sim, T_ot, k)
        _refresh_close(sim, T_ot, k)
    return _contact_torques(sim, J_f, k)


@njit(cache=True)
def _clip_torques(sim, k):
    """The torque limits on the command ``sim.tau`` at step k, in place; records the largest
    |τ|/τ_max before them in ``state[2]``, its step k and joint in ``state[3]``, ``state[4]``."""
    tau, torque_limit, state = sim.tau, sim.torque_limit, sim.state
    for j in range(7):
        frac = abs(tau[j]) / torque_limit[j]
        if frac > state[2]:
            state[2], state[3], state[4] = frac, k, j
        tau[j] = min(max(tau[j], -torque_limit[j]), torque_limit[j])


@njit(cache=True)
def _plant(sim, k):
    """The torque limits and the plant (1): q̈ = M⁻¹(τ + τ_e − n), semi-implicit Euler; records
    the largest |τ|/τ_max in ``state[2]``, its step k and joint in ``state[3]``, ``state[4]``."""
    _clip_torques(sim, k)
    tau, tau_e, nle = sim.tau, sim.tau_e, sim.nle
    rhs = sim.rhs
    for j in range(7):
        rhs[j, 0] = tau[j] + tau_e[j] - nle[j]  # the plant feels the true τ_e
    a = cholesky_solve_into(sim.Ms, rhs, sim.chol, sim.acc)
    q, v, Ts = sim.q, sim.v, sim.Ts
    for j in range(7):
        v[j] += Ts * a[j, 0]
        q[j] += Ts * v[j]


@njit(cache=True)
def _true_dynamics(sim, J_f):
    """The true arm's M − M̂ and n − n̂ at this step's (q, q̇) to ``sim.dM``, ``sim.dn`` (the
    rotor inertias' change and the payload's; plant_errors.payload_difference_into) and the
    drives' friction law's torque to ``sim.tau_f`` (the links feel ``friction_felt`` of it)."""
    payload_difference_into(J_f, sim.v, sim.T_bf, sim.a_joint, sim.R_jf, sim.p_jf, sim.gravity, sim.payloads,
                            sim.d_armature, sim.dM, sim.dn, sim.Jc, sim.pe_work)
    if sim.has_friction:  # (else τ_f stays 0)
        friction_torque_into(sim.fric, sim.v, sim.tau_f)
    if sim.has_link_friction:
        friction_torque_into(sim.link_fric, sim.v, sim.tau_fl)


@njit(cache=True)
def _estimated_tau_e(sim, k):
    """τ̂_e from the joint torque sensors (plant_errors.py), to ``sim.tau_hat``: the raw
    estimate M̂_l q̈ + n̂ − τ_J,meas with the controller's link model — M̂_l = pinocchio's M less
    the armature B̂ (``sim.Ms`` before torque feedback's share is taken off), n̂ at this step,
    q̈ = (q̇ − q̇_prev)/Ts — and τ_J,meas = τ_J + o + w what the sensors, on the gearboxes' output
    side, measured over the last step: the links' torque, without the drives' friction and
    rotors.  Tared, then low-passed (α_e; 1: not).  At step 0 the arm was at rest, held:
    τ_J = n̂ + Δn − τ_e, so the raw estimate is τ_e − Δn − o; there, out of contact, it is tared
    (its value at rest, noise averaged out, is taken off every later one), as one zeroes a
    joint-torque estimate before a contact task: the sensors' offsets and the payload's weight
    error at the start pose cancel, their change along the path does not."""
    hat, Ms, nle, v, v_prev, Ts, armature = sim.tau_hat, sim.Ms, sim.nle, sim.v, sim.v_prev, sim.Ts, sim.armature
    alpha = sim.estimate_alpha
    if sim.has_friction_model and k > 0:  # (the friction the sensors saw over the last step, modelled)
        friction_torque_into(sim.fric_model, v_prev, sim.tau_fm)
    for i in range(7):
        if k == 0:
            sim.tau_tare[i] = -sim.dn[i] - sim.tau_offset[i]
            hat[i] = sim.tau_e[i]
        else:
            acc = -armature[i] * (v[i] - v_prev[i])
            for j in range(7):
                acc += Ms[i, j] * (v[j] - v_prev[j])
            raw = acc / Ts + nle[i] - (sim.tau_link[i] + sim.tau_offset[i] + sim.tau_noise[k - 1, i])
            if sim.has_friction_model:
                raw += sim.tau_fm[i]
            if alpha == 1.0:
                hat[i] = raw - sim.tau_tare[i]
            else:
                hat[i] += alpha * (raw - sim.tau_tare[i] - hat[i])
    return hat


@njit(cache=True)
def _torque_feedback_mass(sim):
    """The controller's M as torque feedback leaves it (the paper's (1)): pinocchio's M with
    B̂ K_T/(1 + K_T) off its diagonal, in place in ``sim.Ms``."""
    for i in range(7):
        sim.Ms[i, i] -= sim.b_reduce[i]


@njit(cache=True)
def _overlay_command(sim, k):
    """What the client sends KUKA at a cycle (robot/targets.py): the fri target's torque is the
    controller's (33) less g(q) of the model at this q, which the robot adds itself; the position
    target's none (the controller only measured ξ and e).  The joint position sent — the arm's
    measured q (fri) or the joint path at this step (position) — acts from the next cycle, as
    the torque does through the delay line."""
    tau, g, q = sim.tau, sim.g, sim.q
    if k == 0:
        sim.q_sent[:] = sim.q_path[0] if sim.position_mode else q
    sim.q_cmd[:] = sim.q_sent
    for j in range(7):
        if sim.position_mode:
            tau[j] = 0.0
            sim.q_sent[j] = sim.q_path[k, j]
        else:
            tau[j] -= g[j]
            sim.q_sent[j] = q[j]


@njit(cache=True)
def _robot_torque(sim, k):
    """The robot's own torque under the client's command (robot/targets.py), to ``sim.tau_robot``:
    its gravity compensation g(q) (the controller's model with the cell's payload as load data)
    and its joint impedance K_j (q_c − q) − D_j q̇, D_j = 2 ζ_j sqrt(K_j M̂_jj); then the torque
    limits on the total the joints get (``tau_joint`` + it, in place; the largest |τ|/τ_max
    recorded in ``state[2]``, its step and joint in ``state[3]``, ``state[4]``)."""
    robot, g, q, v, q_cmd, Kj, zeta, Ms = sim.tau_robot, sim.g, sim.q, sim.v, sim.q_cmd, sim.Kj, sim.zeta, sim.Ms
    tau_joint, limit, state = sim.tau_joint, sim.torque_limit, sim.state
    for j in range(7):
        damping = 2.0 * zeta[j] * np.sqrt(Kj[j] * Ms[j, j])
        robot[j] = g[j] + Kj[j] * (q_cmd[j] - q[j]) - damping * v[j]
        total = tau_joint[j] + robot[j]
        frac = abs(total) / limit[j]
        if frac > state[2]:
            state[2], state[3], state[4] = frac, k, j
        total = min(max(total, -limit[j]), limit[j])
        robot[j] = total - tau_joint[j]


@njit(cache=True)
def _realistic_plant(sim, k):
    """The torque limits, the torque loop and the true arm (plant_errors.py): the command of
    ``delay`` steps ago (the first before that) through the loop's lag to τ_c, then
    (M̂ + ΔM) q̈ = τ_c + τ_e − n̂ − Δn − φ τ_f − κ (o + w) with φ = (1 + error)/(1 + K_T),
    κ = K_T/(1 + K_T); semi-implicit Euler.  The links' torque over the step, what the
    sensors measure, from the drives' side: τ_J = τ_c − B_θ q̈ − φ τ_f − κ (o + w), B_θ the
    arm's rotor inertias as torque feedback leaves them.  Records the largest |τ|/τ_max of the
    commands in ``state[2]`` (its step and joint in ``state[3]``, ``state[4]``) and keeps q̇ for the next step's estimate.
    On a target where the robot adds its own torque (``_robot_torque``) the joints get the
    command and that, the limits on their sum."""
    if not sim.robot_gravity:
        _clip_torques(sim, k)
    tau, tau_e, nle = sim.tau, sim.tau_e, sim.nle
    line, rows, tau_joint, alpha = sim.tau_line, sim.delay + 1, sim.tau_joint, sim.torque_alpha
    if k == 0:
        for r in range(rows):
            line[r] = tau
        tau_joint[:] = tau
    line[k % rows] = tau
    oldest = line[(k + 1) % rows]  # the command of k − delay
    if alpha == 1.0:  # (no lag: the command itself, bit for bit)
        tau_joint[:] = oldest
    else:
        for j in range(7):
            tau_joint[j] += alpha * (oldest[j] - tau_joint[j])
    robot = sim.tau_robot
    if sim.robot_gravity:
        _robot_torque(sim, k)
    rhs, dM, Ms, dn, tau_f, link = sim.rhs, sim.dM, sim.Ms, sim.dn, sim.tau_f, sim.tau_link
    felt, share, offset, noise = sim.friction_felt, sim.loop_share, sim.tau_offset, sim.tau_noise[k]
    for j in range(7):
        applied = tau_joint[j] + robot[j] if sim.robot_gravity else tau_joint[j]
        link[j] = applied - felt * tau_f[j] - share * (offset[j] + noise[j])  # (less B_θ q̈, below)
        rhs[j, 0] = link[j] + tau_e[j] - nle[j] - dn[j]
        if sim.has_link_friction:  # (between the sensors and the links: not in τ_J, felt in full)
            rhs[j, 0] -= sim.tau_fl[j]
        for i in range(7):
            dM[i, j] += Ms[i, j]  # the true M
    a = cholesky_solve_into(dM, rhs, sim.chol, sim.acc)
    armature, b_reduce, d_armature = sim.armature, sim.b_reduce, sim.d_armature
    for j in range(7):
        link[j] -= (armature[j] - b_reduce[j] + d_armature[j]) * a[j, 0]
    q, v, Ts = sim.q, sim.v, sim.Ts
    sim.v_prev[:] = v
    for j in range(7):
        v[j] += Ts * a[j, 0]
        q[j] += Ts * v[j]


@njit(cache=True)
def _step(sim, k):
    """Step k at Ts: the contact (true kinematics), the controller (nominal kinematics), the
    torque limits and the plant (1) — q̈ = M⁻¹(τ + τ_e − n) with the model's M (rotor inertias
    included) and n = C q̇ + g, then semi-implicit Euler.  Call after ``_dynamics`` at (q, q̇).
    q, q̇, Ĵ (J_prev), the state (s*, whether Ĵ of the previous step exists, the largest
    |τ|/τ_max so far) and the sensor reading are updated in place; every LOG_EVERY-th step is
    logged."""
    J_f = sim.J_f
    do_log, li = k % LOG_EVERY == 0, k // LOG_EVERY
    state, wrench = sim.state, sim.wrench
    if do_log:
        sim.log_q[li] = sim.q
    fn = _contact(sim, k, J_f) if sim.contact else 0.0  # (else wrench and τ_e stay 0)
    s = state[0]
    noise = sim.noise[k]
    if sim.sample[k] and sim.sensor_feedback:  # (only --sensor-feedback feeds it back)
        sim.sensor_wrench_o[:] = wrench
        sim.sensor_wrench_o += mv(_wrench_to_o(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega,
                                               s), noise)
    # f̂_e from the joint torques (the paper's experiments) or from the F/T sensor's last sample
    if sim.sensor_feedback:
        tau_known = mv_into(mm_into(sim.ad_nom, J_f, sim.J_o).T, sim.sensor_wrench_o, sim.tau_known)
    else:
        tau_known = sim.tau_e
    _full_mass_matrix_into(sim.M, sim.Ms)
    if sim.realistic:
        _true_dynamics(sim, J_f)
        if sim.estimate_tau_e and not sim.sensor_feedback:
            tau_known = _estimated_tau_e(sim, k)
        _torque_feedback_mass(sim)
    cycle = k % sim.period == 0  # (the paper's target: every step)
    if sim.controller and cycle:  # (else τ, ξ and e stay 0, or held from the last cycle)
        state[0] = s = _controller(sim, J_f, tau_known, k)
        sim.J_prev[:, :] = sim.J
        state[1] = 1.0
    if sim.robot_gravity and cycle:
        _overlay_command(sim, k)
    if sim.sample[k]:
        if not sim.controller:  # (the controller left π(s*), C(s*) in the buffers)
            evaluate_path_into(sim.grid, sim.position, sim.frame, sim.tangent, sim.rate, sim.omega, s,
                           sim.pi, sim.e, sim.d1, sim.de, sim.om)
        _sensor_into(sim.pi, sim.e, wrench[:3], wrench[3:], sim.sensor_value)
        for j in range(6):
            sim.sensor_value[j] += noise[j]
    if sim.realistic:
        _realistic_plant(sim, k)
    else:
        _plant(sim, k)
    if do_log:
        sim.log_e[li] = sim.err
        sim.log_xi[li] = sim.xi
        sim.log_f[li] = sim.sensor_value
        sim.log_tau[li] = sim.tau
        sim.log_fn[li] = fn
        if sim.realistic:
            row, noise = sim.log_real[li], sim.tau_noise[k]
            for j in range(7):
                row[0, j], row[2, j], row[3, j] = sim.tau_joint[j], sim.tau_e[j], sim.tau_hat[j]
                row[1, j] = sim.tau_link[j] + sim.tau_offset[j] + noise[j]
                if sim.robot_gravity:
                    row[4, j] = sim.tau_robot[j]


@njit(cache=True)
def _advance(sim, k):
    """Step k at the current (q, q̇): the dynamics terms, then ``_step``."""
    _dynamics(sim)
    _step(sim, k)


@njit(cache=True)
def _run_steps(sim, n):
    """Steps 0 … n − 1, each ``_advance``: the whole loop in machine code."""
    for k in range(n):
        _dynamics(sim)
        _step(sim, k)


def _compiled_advance(sim: _Sim):
    """``_advance``'s machine code for ``sim``, to call without numba's dispatch: that hashes
    the type of ``sim`` — all its field types — at every call, ~1 µs, a tenth of a step."""
    return _advance.compile((numba.typeof(sim), types.int64))


@njit(cache=True)
def _wrench_to_o(grid, position, frame, tangent, rate, omega, s):
    """6×6 map of a wrench in C(p*) about π(p*) to O about O's origin (inverse of ``_sensor_into``)."""
    pi, e, _, _, _ = evaluate_path(grid, position, frame, tangent, rate, omega, s)
    A = np.zeros((6, 6))
    R = e.T  # C → O
    A[:3, :3] = R
    A[3:, 3:] = R
    # m_O = m_π + π × f
    P = np.array([[0.0, -pi[2], pi[1]], [pi[2], 0.0, -pi[0]], [-pi[1], pi[0], 0.0]])
    A[3:, :3] = mm(P, R)
    return A


@njit(cache=True)
def _sensor_into(pi, e, f_o, m_o, out):
    """The contact wrench in C(p*) about π(p*) — what the compensated F/T sensor reports — from
    π(p*), C(p*) (rows e1, e2, e3) and the wrench in O about O, into ``out`` (6):
    f_C = C f_O, m_C = C (m_O − π × f_O), summed as ``mv`` and ``cross`` form them."""
    m0 = m_o[0] - (pi[1] * f_o[2] - pi[2] * f_o[1])
    m1 = m_o[1] - (pi[2] * f_o[0] - pi[0] * f_o[2])
    m2 = m_o[2] - (pi[0] * f_o[1] - pi[1] * f_o[0])
    for a in range(3):
        out[a] = ((0.0 + e[a, 0] * f_o[0]) + e[a, 1] * f_o[1]) + e[a, 2] * f_o[2]
        out[3 + a] = ((0.0 + e[a, 0] * m0) + e[a, 1] * m1) + e[a, 2] * m2
    return out


def _realistic_fields(plant: Plant, fid: int, n: int, Ts: float, rng: np.random.Generator,
                      log: SimLog, target: ExecutionTarget = PAPER) -> tuple:
    """``_Sim``'s fields of the realistic plant (``_SIM_FIELDS``' realistic group) for ``plant.errors``
    over ``n`` steps of ``Ts`` (s); the sensors' noise drawn from ``rng`` (after the F/T
    sensor's); its torques logged to ``log.tau_joint``, ``tau_sensor``, ``tau_e``, ``tau_e_hat``
    (and ``tau_robot``).  A target other than the paper's runs on this code path also with the
    ideal errors (its delay, its robot's torque), the torque delay then one cycle of it."""
    errors, model = plant.errors, plant.model
    realistic = not errors.ideal or not target.is_paper
    if not target.is_paper:
        errors = replace(errors, torque_delay_steps=target.delay_cycles * target.steps_per_cycle(Ts))
    frame = model.frames[fid]
    a_joint = np.zeros(6)  # (the step's dynamics terms write it)
    fric = errors.friction.table() if errors.friction is not None else np.zeros((4, 7))
    link_fric = errors.link_friction.table() if errors.link_friction is not None else np.ones((4, 7))
    model_fric = errors.friction_model.table() if errors.friction_model is not None else np.ones((4, 7))
    if errors.friction is None:
        fric[1] = 1.0  # (ε: any positive value; F_c = F_v = 0)
    fric, link_fric, model_fric = (friction_table_at_rest(t) for t in (fric, link_fric, model_fric))
    if errors.torque_delay_steps < 0:
        raise ValueError(f"torque_delay_steps must be 0 or more (got {errors.torque_delay_steps})")
    gain = float(errors.torque_feedback_gain)
    if gain < 0:
        raise ValueError(f"torque_feedback_gain must be 0 or more (got {gain})")
    real_log = np.zeros((len(log.t) if realistic else 1, 5, 7))
    if realistic:
        log.tau_joint, log.tau_sensor, log.tau_e, log.tau_e_hat = (real_log[:, i] for i in range(4))
        if target.robot_gravity:
            log.tau_robot = real_log[:, 4]
    noise = np.zeros((n if realistic else 1, 7))
    if realistic and errors.torque_noise_nm > 0:
        noise[:] = rng.normal(0.0, errors.torque_noise_nm, (n, 7))
    rows = np.ascontiguousarray(plant.payload_rows, dtype=float).reshape(-1, 5)
    armature = np.array(model.armature, dtype=float)
    felt = armature / (1.0 + gain)  # the rotor inertias the controller's M has (the paper's (1))
    return (realistic, bool(errors.estimated_tau_e), int(errors.torque_delay_steps),
            first_order_gain(errors.torque_bandwidth_hz, Ts), fric,
            (1.0 + float(errors.friction_error)) / (1.0 + gain), gain / (1.0 + gain), armature, armature - felt,
            felt * np.asarray(errors.rotor_inertia_error, dtype=float), rows, a_joint,
            np.ascontiguousarray(frame.placement.rotation), np.ascontiguousarray(frame.placement.translation),
            np.ascontiguousarray(model.gravity.linear), noise, np.ascontiguousarray(errors.torque_offset_nm, dtype=float),
            first_order_gain(errors.estimate_bandwidth_hz, Ts), real_log, link_fric, errors.link_friction is not None,
            model_fric, errors.friction_model is not None, errors.friction is not None)


@dataclass
class SimSteps:
    """A simulation ready to step (``prepare_simulation``): ``q``, ``v`` (rad, rad/s) the arm's
    state the steps read and integrate in place, ``log`` and ``state`` (s*, whether Ĵ of the
    previous step exists, the largest |τ|/τ_max, its step and joint) filled as they run, ``t``
    the steps' times (s).  ``advance(k)`` runs step k at the current ``q``, ``v``; ``outputs()``
    its command and the roll's wrench, ``flange_pose()`` the flange's pose it worked at.  Not
    frozen: it is the running simulation's state."""

    sim: object
    step: object
    q: np.ndarray
    v: np.ndarray
    log: SimLog
    state: np.ndarray
    t: np.ndarray

    def advance(self, k: int) -> None:
        self.step(self.sim, k)

    def outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The last step's command τ after the torque limits (N·m) and the roll's wrench on the
        part (f N, m N·m; in O, about O's origin) — copies."""
        out = np.empty(29)
        _outputs_into(self.sim, out)
        return out[:7], out[7:13]

    def flange_pose(self) -> np.ndarray:
        """T_BF (4×4, m) of the last step: the flange's pose at the q it started from — a copy."""
        out = np.empty(29)
        _outputs_into(self.sim, out)
        return out[13:].reshape(4, 4)


@njit(cache=True)
def _outputs_into(sim, out):
    """``SimSteps.outputs`` and ``flange_pose``: τ, the wrench and T_BF (row by row) to ``out``
    (29): the proxy has no field access."""
    out[:7] = sim.tau
    out[7:13] = sim.wrench
    for i in range(4):
        for j in range(4):
            out[13 + 4 * i + j] = sim.T_bf[i, j]


def run_simulation(plant: Plant, controller: Controller, part: PartContact, trajectory: DesiredTrajectory,
                   q_start: np.ndarray, options: SimOptions) -> SimRun:
    """Simulate the plan's ``trajectory`` (at Ts; SI) in closed loop from q_start (rad).

    The ``plant`` moves the part where it really is, the ``controller`` works on the nominal
    kinematics.  Per step: the arm's dynamics terms (M, n, the flange's pose and Jacobian;
    kinematics.arm_dynamics_into, pinocchio's to rounding), then the step (``_step``: the
    contact, the controller, the plant) — all steps in one compiled loop.
    """
    steps = prepare_simulation(plant, controller, part, trajectory, q_start, options)
    n, t_arr, state, log = len(steps.t), steps.t, steps.state, steps.log
    wall = time.perf_counter()
    _run_steps(steps.sim, n)
    wall = time.perf_counter() - wall
    max_tau_frac = float(state[2])
    return SimRun(log=log, max_torque_fraction=max_tau_frac, torque_saturated=max_tau_frac > 1.0, wall_s=wall,
                  max_torque_joint=int(state[4]) + 1, max_torque_time_s=float(t_arr[int(state[3])]))


def prepare_simulation(plant: Plant, controller: Controller, part: PartContact, trajectory: DesiredTrajectory,
                       q_start: np.ndarray, options: SimOptions) -> SimSteps:
    """``run_simulation``'s simulation before its first step (its arguments the same), to step
    by ``SimSteps.advance`` — run_simulation's loop, or another integrator's that sets q, q̇
    before each step (scripts/drake_closed_loop.py)."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    model, setup, true_setup, table = plant.model, controller.setup, plant.setup, controller.table
    contact, impedance, torque_limit = part.roll, controller.impedance, plant.torque_limit
    rng = np.random.default_rng(options.seed)
    fid = setup.robot.flange_frame
    arm = arm_dynamics(model, fid)
    dynamics = (arm.chain.joint_rotation, arm.chain.joint_translation, arm.chain.flange_in_joint, arm.mass, arm.com,
                arm.inertia, arm.armature, arm.gravity, *dynamics_scratch(len(arm.mass)))
    t_arr, phase = trajectory.t, trajectory.phase
    xi_d, dxi_d, ddxi_d = (np.ascontiguousarray(a, dtype=float) for a in (trajectory.xi, trajectory.dxi,
                                                                           trajectory.ddxi))
    Ts = float(t_arr[1] - t_arr[0])
    Md, Dd, Kd = (np.asarray(a, dtype=float) for a in (impedance.mass, impedance.damping, impedance.stiffness))
    Kn, Dn = (float(x) for x in (controller.nullspace_stiffness, controller.nullspace_damping))
    tab = tuple(np.ascontiguousarray(a, dtype=float) for a in (table.s, table.position, table.frame, table.tangent,
                                                               table.frame_rate, table.omega, table.xi1))
    q, v = np.array(q_start, dtype=float), np.zeros(7)
    q0 = np.asarray(controller.q0, dtype=float)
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
    tris = np.ascontiguousarray(part.triangles_o, dtype=float)
    reach = np.hypot(0.5 * contact.length, contact.radius) + CONTACT_MARGIN_M
    grid = triangle_grid(tris, CONTACT_GRID_CELL * reach)
    state = np.zeros(5)  # s*, whether Ĵ of the previous step exists, the largest |τ|/τ_max, its step, joint
    target = options.target
    real = _realistic_fields(plant, fid, n, Ts, rng, log, target)
    period = target.steps_per_cycle(Ts)
    impedance = target.joint_impedance
    path = target.joint_path_rad
    if path is not None and len(path) != n:
        raise ValueError(f"the joint path has {len(path)} rows for {n} steps")
    target_fields = (period, Ts * period, bool(target.robot_gravity), path is not None,
                     np.zeros(7),  # (g: the step's dynamics terms write it)
                     np.zeros(7) if impedance is None else np.ascontiguousarray(impedance.stiffness_nm_rad, dtype=float),
                     np.zeros(7) if impedance is None else np.ascontiguousarray(impedance.damping_ratio, dtype=float),
                     np.zeros((1, 7)) if path is None else np.ascontiguousarray(path, dtype=float))
    sim = _new_sim(dynamics, (q, v),
                   (xi_d, dxi_d, ddxi_d, noise, sample), tab, kinematics,
                   (q0, Md, Dd, Kd, Kn, Dn, Ts, np.ascontiguousarray(torque_limit, dtype=float)),
                   (bool(options.controller), bool(options.contact), bool(options.sensor_feedback)),
                   (tris, grid.order, grid.spheres, grid.starts, grid.origin, grid.cell_m, grid.dims,
                    *contact_scratch()),
                   (float(contact.radius), 0.5 * contact.length, float(contact.stiffness), float(contact.damping),
                    float(contact.rolling_resistance), CONTACT_MARGIN_M),
                   (np.zeros((6, 7)), state, np.zeros(6), np.zeros(6)),
                   (log.e, log.xi, log.force_c, log.tau, log.q, log.normal), real, target_fields)
    return SimSteps(sim=sim, step=_compiled_advance(sim), q=q, v=v, log=log, state=state, t=t_arr)

"""What the real arm has that the controller's model does not (the realistic plant of ``simulate``).

The paper's feedback linearisation (33) cancels M(q), n(q, q̇) and τ_e exactly only if the
controller knows them exactly and its torque reaches the joints at once.  The real arm differs.
Its joints are elastic with a joint torque sensor on the output side of each gearbox (the
iiwa's, like the DLR lightweight robot it derives from), and the paper's (1) is the rigid model
the singular perturbation leaves with a static feedback of those torques ([24]; Albu-Schäffer,
Ott, Hirzinger, "A unified passivity-based control framework for position, torque and impedance
control of flexible joint robots", IJRR 26(1), 2007): per joint, the motor side
B θ̈ + τ_J + τ_fm = τ_m with τ_m = τ_c + K_T (τ_c − τ_J,meas), the link side
M_l(q) q̈ + n_l = τ_J + τ_e, so with θ ≈ q

    (M_l + B/(1 + K_T)) q̈ + n_l = τ_c + τ_e − τ_fm/(1 + K_T) − K_T/(1 + K_T) (o + w)

— torque feedback scales the rotors' inertia and their friction by 1/(1 + K_T), and the sensor's
offset o and noise w enter through it.  So:

- **the joints' friction the sensors see** (``link_friction``, Stürz et al. 2017's table, measured
  with the iiwa's link-side torque sensors): between the sensor and the link, M_l q̈ + n_l + τ_f =
  τ_J + τ_e — felt in full, in τ_J,meas, so in the τ_e estimate unless the controller's model of
  it (``friction_model``) adds it back;
- **the drives' friction** τ_fm (gear and motor, before the sensor; none in the default, no value
  being published): not in (1) nor (33); the link feels ``(1 + friction_error) /
  (1 + torque_feedback_gain)`` times the ``friction`` law;
- **the rotor inertias**: the controller's M includes them as torque feedback leaves them
  (the paper's "modified mass matrix", (1)): B̂/(1 + K_T), B̂ the model's armature; the arm's
  are ``rotor_inertia_error`` off;
- **the torque loop**: the command computed from step k's measurement acts from step
  k + ``torque_delay_steps``, through a first-order lag of ``torque_bandwidth_hz`` (None: none);
- **the τ_e estimate** (35) from the joint torque sensors with the controller's link model,
  τ̂_e = M̂_l(q) q̈ + n̂(q, q̇) − τ_J,meas (q̈ from the change of q̇ over the last step, τ_J,meas =
  τ_J + o + w what the sensors measured over it), low-passed at ``estimate_bandwidth_hz`` (None:
  not): friction and the rotors are on the other side of the sensor and not in it; the
  payload's error is, and the sensors' offset and noise;
- **the payload** (sensor, adapter and part on the flange) heavier and its centre of mass
  elsewhere than the cell file says;
- **the part's mount**: ``--object-offset`` / ``--object-tilt`` (robot/simulation.perturbed_setup).

``PlantErrors`` holds one such plant; ``REALISTIC`` is the default of ``tapeplan simulate``,
``IDEAL`` the exact-model check (``--ideal``).  The values and where they come from are in
``REALISTIC``'s comments and docs/method.md.  Monte-Carlo trials draw the uncertain ones
(``drawn``) uniformly within ± the default.

The plant's dynamics are the controller's pinocchio model (the nominal) plus the difference
computed here in compiled code (``payload_difference_into``): the rotor inertias' change on
the diagonal of M and the payload as point masses, the nominal one taken off and the true
one put on — exact for a point-mass payload, which is how ``plan.payload_model`` models it.
SI throughout: kg, m, rad, s, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np
from numba import njit


@dataclass(frozen=True)
class JointFriction:
    """τ_f = F_v q̇ + F_c (tanh((q̇ + q̇_o)/ε) − tanh(q̇_o/ε)) per joint (N·m).

    ``coulomb_nm`` F_c (N·m), ``smoothing_rad_s`` ε (rad/s), ``offset_rad_s`` q̇_o (rad/s),
    ``viscous_nms`` F_v (N·m·s/rad).  The tanh form is the logistic model
    φ1 / (1 + exp(−φ2 (q̇ + φ3))) − φ1 / (1 + exp(−φ2 φ3)) exactly, with F_c = φ1/2,
    ε = 2/φ2, q̇_o = φ3 (since 1/(1 + e^−x) = (1 + tanh(x/2))/2); zero at rest."""

    coulomb_nm: np.ndarray
    smoothing_rad_s: np.ndarray
    offset_rad_s: np.ndarray
    viscous_nms: np.ndarray

    def table(self) -> np.ndarray:
        """4×7 rows F_c, ε, q̇_o, F_v: what the compiled plant reads."""
        return np.ascontiguousarray(np.vstack([self.coulomb_nm, self.smoothing_rad_s, self.offset_rad_s,
                                               self.viscous_nms]), dtype=float)

    def scaled(self, factor: float) -> "JointFriction":
        """The same friction with its torques (F_c, F_v) times ``factor``."""
        return replace(self, coulomb_nm=self.coulomb_nm * factor, viscous_nms=self.viscous_nms * factor)


# J. Stürz, P. Affolter, S. Smith, "Parameter identification of the KUKA LBR iiwa robot including
# constraints on physical feasibility", IFAC-PapersOnLine 50-1, 2017, 6863–6868: τ_f = F_v q̇ +
# F_s sign(q̇) per joint of an iiwa 14 R820, identified from its link-side joint torque sensors
# while KUKA's joint position control ran through FRI at 1 kHz — the friction between those
# sensors and the links' motion, which the sensors see and the torque loop does not take off.
# Table 2 (the unconstrained fit: the data's; Table 3's feasible fit holds F_v at its imposed
# bound 0.1 on joints 4, 5, 7).  Their relative standard deviations are 0.7–6.8 % (F_v of joint 7
# 31 %); the per-parameter values are not transcribed here, so every parameter is given the
# largest, 6.8 % (31 % for F_v7), and ``drawn`` takes each within ±2σ.
_STURZ_FV = np.array([0.181, 0.356, 0.144, 0.070, 0.040, 0.137, 0.008])
_STURZ_FS = np.array([0.336, 0.161, 0.083, 0.207, 0.085, 0.102, 0.166])
#: σ of the table's parameters, as fractions: rows F_s (Coulomb), F_v (viscous).
STURZ_2017_RELATIVE_SIGMA = np.array([np.full(7, 0.068), [0.068] * 6 + [0.31]])
#: How many σ a Monte-Carlo draw of the table may stray (uniformly within ±).
FRICTION_DRAW_SIGMAS = 2.0
#: The sign function regularised as tanh(q̇/ε): below 0.01 rad/s (0.57 °/s) the Coulomb torque
#: fades to zero at rest, which keeps the step's integration smooth (an assumption; the
#: published law is sign(q̇)).
FRICTION_SMOOTHING_RAD_S = 0.01
#: Where ``STURZ_2017_FRICTION`` comes from (sim.json's model section says it).
LINK_FRICTION_SOURCE = ("Stuerz, Affolter, Smith, 'Parameter identification of the KUKA LBR iiwa robot including "
                        "constraints on physical feasibility', IFAC-PapersOnLine 50-1, 2017, Table 2: F_v, F_s per "
                        "joint of an iiwa 14 R820 from its link-side joint torque sensors; sign(qd) as tanh(qd/eps)")
STURZ_2017_FRICTION = JointFriction(coulomb_nm=_STURZ_FS, smoothing_rad_s=np.full(7, FRICTION_SMOOTHING_RAD_S),
                                    offset_rad_s=np.zeros(7), viscous_nms=_STURZ_FV)
# C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic Identification of the
# Franka Emika Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based
# Optimization", IEEE Robotics and Automation Letters 4(4), 2019: the friction table (φ1, φ2, φ3
# of their logistic model), as published with the paper's model code (get_FrictionTorque.m).
# The realistic plant's drives' friction before the iiwa's own table (above) was found; no longer
# in the default, kept for the sensitivity check of a drives' friction behind the torque loop
# (docs/accuracy.md) and the tests of that code path.
# A 7-axis torque-controlled arm with harmonic drives and a torque sensor in every joint.
_GAZ_PHI1 = np.array([0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489])
_GAZ_PHI2 = np.array([5.1181, 9.0657, 10.136, 5.5903, 8.3469, 17.133, 10.336])
_GAZ_PHI3 = np.array([0.039533, 0.025882, -0.04607, 0.036194, 0.026226, -0.021047, 0.0035526])
#: Where ``GAZ_2019_FRICTION`` comes from (sim.json's model section says it).
FRICTION_SOURCE = ("Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, 'Dynamic Identification of the Franka Emika "
                   "Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based Optimization', IEEE RA-L "
                   "4(4), 2019, friction table (phi1, phi2, phi3); the Panda's, a stand-in for the drives' friction")
GAZ_2019_FRICTION = JointFriction(coulomb_nm=_GAZ_PHI1 / 2, smoothing_rad_s=2 / _GAZ_PHI2, offset_rad_s=_GAZ_PHI3,
                                  viscous_nms=np.zeros(7))

#: Where the torque loop's structure comes from (sim.json's model section says it).
TORQUE_LOOP_SOURCE = ("Albu-Schaeffer, Ott, Hirzinger, 'A unified passivity-based control framework for position, "
                      "torque and impedance control of flexible joint robots', IJRR 26(1), 2007: torque feedback "
                      "K_T scales the rotor inertia and the motor-side friction by 1/(1 + K_T)")


@dataclass(frozen=True)
class PlantErrors:
    """How the simulated arm differs from the controller's model (all zero: ``IDEAL``).

    ``friction`` (None: none) the drives' friction law before torque feedback, the arm's
    ``1 + friction_error`` times it; ``link_friction`` (None: none) the friction the joint torque
    sensors see, between them and the links (felt in full, and in the τ_e estimate), and
    ``friction_model`` (None: none) the controller's model of it, which its τ_e estimate adds
    back, τ̂_e = M̂ q̈ + n̂ + τ̂_f(q̇) − τ_J,meas (trials draw the arm's, not the model); ``torque_feedback_gain`` K_T (the link feels 1/(1 + K_T)
    of the drives' friction and rotor inertia, and K_T/(1 + K_T) of the sensors' offset and
    noise); ``torque_delay_steps`` (controller steps, ≥ 0) and ``torque_bandwidth_hz`` (a
    first-order lag of the torque loop, Hz; None: none); the τ_e estimate from the joint torque
    sensors (``estimated_tau_e``: False uses the true τ_e, as the ideal check), low-passed at
    ``estimate_bandwidth_hz`` (Hz; None: not), with ``torque_noise_nm`` σ of white noise per
    joint and step and ``torque_offset_nm`` per joint (N·m); ``payload_mass_error`` (fraction
    of the cell's payload mass), ``payload_com_error_m`` (3, in O), ``rotor_inertia_error``
    (7, fractions of the rotor inertias).  The mount's error is SimOptions' (``object_offset_m``,
    ``object_tilt_rad``)."""

    friction: JointFriction | None = None
    friction_error: float = 0.0
    link_friction: JointFriction | None = None
    friction_model: JointFriction | None = None
    torque_feedback_gain: float = 0.0
    torque_delay_steps: int = 0
    torque_bandwidth_hz: float | None = None
    estimated_tau_e: bool = False
    estimate_bandwidth_hz: float | None = None
    torque_noise_nm: float = 0.0
    torque_offset_nm: np.ndarray = field(default_factory=lambda: np.zeros(7))
    payload_mass_error: float = 0.0
    payload_com_error_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotor_inertia_error: np.ndarray = field(default_factory=lambda: np.zeros(7))

    @property
    def ideal(self) -> bool:
        """Whether this is the controller's own model (nothing differs, nothing delayed): every
        field as ``IDEAL`` has it."""
        return all(np.array_equal(getattr(self, f.name), getattr(IDEAL, f.name))
                   if f.name not in ("friction", "link_friction", "friction_model") else getattr(self, f.name) is None
                   for f in fields(self))


IDEAL = PlantErrors()

#: The realistic default (every value an assumption where no source is named; docs/method.md):
REALISTIC = PlantErrors(
    # The friction the iiwa 14's link-side torque sensors see, as measured (Stürz et al. 2017):
    # outside the torque loop, so felt in full and in the τ_e estimate.  The drives' own friction
    # upstream of the sensors, which the torque loop takes down by 1 + K_T, has no published
    # value: none (docs/accuracy.md gives the check with the former stand-in, a Panda's table).
    link_friction=STURZ_2017_FRICTION,
    # What the sensors see of it the τ_e estimate would read as a contact force (Ĵ⁺ᵀ τ_f in (35):
    # |e1| 4.3 mm on dome-straight); the controller knows the published table and adds it back
    # (the nominal table: what a user of the paper's controller on an iiwa would have).
    friction_model=STURZ_2017_FRICTION,
    # The joint torque feedback's gain: the structure is Albu-Schäffer et al. 2007's; no value
    # for the iiwa's own loop was found, so K_T = 4 (the rotors' inertia and friction felt at
    # one fifth) is assumed; docs/accuracy.md gives the check with K_T = 1 and 10.
    torque_feedback_gain=4.0,
    # One controller step (125 µs): the paper's sensors, actuators and controller share
    # Ts = 125 µs (Sec. VI), so a torque computed from step k's measurement acts from step k + 1.
    # The loop itself is the paper's singular-perturbation model (1): no lag beyond the step
    # (docs/accuracy.md gives the check with a 50 Hz and a 20 Hz first-order lag).
    torque_delay_steps=1,
    torque_bandwidth_hz=None,
    estimated_tau_e=True,
    # The estimate low-passed at 100 Hz (a momentum observer's gain K_O = 2π·100 s⁻¹ is the same
    # first-order filter: De Luca, Albu-Schäffer, Haddadin, Hirzinger, IROS 2006, on the DLR arm;
    # the gain is an assumption).  Unfiltered,
    # the sensors' white noise reaches (33) amplified by the arm's inertia over M^d (~12 on the
    # wrist) and drives A7 to its torque limit with drake's rotor inertias; 20 Hz changes e1 by
    # < 0.1 mm (docs/accuracy.md).
    estimate_bandwidth_hz=100.0,
    # Joint torque sensing: no figure of KUKA's for the iiwa's sensors was found; 0.05 N·m of
    # noise per 125 µs sample and an offset of 0.05 % of each axis's rated torque (320, 320,
    # 176, 176, 110, 40, 40 N·m: the strain gauges' zero error scales with their range) are
    # assumed.  The estimate is tared at rest before contact (robot/simulation._estimated_tau_e),
    # which takes the offsets off it; in the torque loop they stay (K_T/(1 + K_T) of them).
    torque_noise_nm=0.05,
    torque_offset_nm=0.0005 * np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]),
    # The payload as entered in the cell file (a weighed part, the sensor and adapter from
    # their data sheets, cables not at all): 5 % heavier, its centre of mass 2 mm off per axis.
    payload_mass_error=0.05,
    payload_com_error_m=np.full(3, 0.002),
    # Rotor inertias are not published (robot/model.py): 10 % off.
    rotor_inertia_error=np.full(7, 0.10),
)
#: The realistic default's mounting error of the part (mm per axis, degrees per axis of the
#: rotation vector, in O): a part on dowel pins, made to a few tenths of a millimetre.
REALISTIC_OBJECT_OFFSET_MM = (0.3, 0.3, 0.3)
REALISTIC_OBJECT_TILT_DEG = (0.2, 0.2, 0.2)


def drawn(errors: PlantErrors, rng: np.random.Generator) -> PlantErrors:
    """One Monte-Carlo draw of the uncertain values of ``errors`` — the friction's error,
    payload mass and centre of mass, rotor inertias, torque offsets — each uniformly within ±
    its value (per component), and the link friction's F_s, F_v each within ±FRICTION_DRAW_SIGMAS
    of its published σ (``STURZ_2017_RELATIVE_SIGMA``); the friction law, the torque loop and the
    noise level stay."""
    def within(x):
        x = np.asarray(x, dtype=float)
        return rng.uniform(-1.0, 1.0, x.shape) * np.abs(x)

    return replace(errors, friction_error=float(within(errors.friction_error)),
                   payload_mass_error=float(within(errors.payload_mass_error)),
                   payload_com_error_m=within(errors.payload_com_error_m),
                   rotor_inertia_error=within(errors.rotor_inertia_error),
                   torque_offset_nm=within(errors.torque_offset_nm),
                   link_friction=None if errors.link_friction is None else drawn_friction(errors.link_friction, rng))


def drawn_friction(friction: JointFriction, rng: np.random.Generator) -> JointFriction:
    """The link friction with F_s and F_v each times 1 + u·FRICTION_DRAW_SIGMAS·σ, u uniform in
    [−1, 1] per joint (σ: ``STURZ_2017_RELATIVE_SIGMA``)."""
    u = rng.uniform(-1.0, 1.0, (2, 7)) * FRICTION_DRAW_SIGMAS * STURZ_2017_RELATIVE_SIGMA
    return replace(friction, coulomb_nm=friction.coulomb_nm * (1.0 + u[0]),
                   viscous_nms=friction.viscous_nms * (1.0 + u[1]))


def first_order_gain(bandwidth_hz: float | None, Ts: float) -> float:
    """α of the discrete first-order lag y ← y + α (u − y) at Ts (s) with the corner
    ``bandwidth_hz`` (the exact step response of 1/(1 + s/ω)): 1 − exp(−2π f Ts); 1 (no lag)
    for None."""
    if bandwidth_hz is None:
        return 1.0
    if not bandwidth_hz > 0:
        raise ValueError(f"a bandwidth must be positive (got {bandwidth_hz})")
    return float(-np.expm1(-2.0 * np.pi * bandwidth_hz * Ts))


# -- compiled kernels (the plant's step in robot/simulation.py) ------------------------------


@njit(cache=True)
def friction_torque_into(table, v, out):
    """τ_f (N·m) of ``JointFriction.table()`` at joint velocities ``v`` (rad/s), to ``out``; a
    table with a fifth row (``friction_table_at_rest``) gives its tanh(q̇_o/ε), the same number,
    not computed again (a tanh costs ~10 ns, and the plant's step evaluates three laws)."""
    at_rest = table.shape[0] > 4
    for j in range(v.shape[0]):
        fc, eps, vo, fv = table[0, j], table[1, j], table[2, j], table[3, j]
        rest = table[4, j] if at_rest else np.tanh(vo / eps)
        out[j] = fv * v[j] + fc * (np.tanh((v[j] + vo) / eps) - rest)
    return out


@njit(cache=True)
def friction_table_at_rest(table):
    """``JointFriction.table()`` (4×n) with a fifth row tanh(q̇_o/ε), for ``friction_torque_into``."""
    out = np.empty((5, table.shape[1]))
    out[:4] = table
    for j in range(table.shape[1]):
        out[4, j] = np.tanh(table[2, j] / table[1, j])
    return out


@njit(cache=True)
def payload_difference_into(J_f, v, R_bf, a_joint, R_jf, p_jf, gravity, payloads, d_armature, dM, dn, Jc, work):
    """ΔM (7×7) and Δn (7) of the true arm against the nominal model, to ``dM``, ``dn``.

    ``J_f``: the flange's LOCAL Jacobian (6×7, linear rows first); ``v`` = q̇; ``R_bf``: the
    flange's rotation in the base (its top-left 3×3 is read: the pose T_BF will do);
    ``a_joint``: the bias acceleration (q̈ = 0) of the flange's parent joint in its frame (6,
    linear first: pinocchio's ``data.a[j].vector`` after computeAllTerms,
    kinematics.arm_dynamics_into's ``a_last``); ``R_jf``, ``p_jf``: the flange in that joint's frame; ``gravity`` (3, in
    the base); ``payloads``: rows (sign, mass kg, c_x, c_y, c_z m in the flange frame) — each
    a point mass whose M and n are added with its sign (−1 the nominal, +1 the true);
    ``d_armature``: the rotor inertias' change (kg·m², on M's diagonal).  ``Jc`` (3×7) and
    ``work`` (≥ 15) are scratch.

    A point mass m at c on the flange: J_c = J_v + J_ω × c (columnwise), M_c = m J_cᵀ J_c,
    n_c = m J_cᵀ (a_c − g), a_c = a_F + α_F × c + ω_F × (v_F + ω_F × c) its acceleration at
    q̈ = 0, all in the flange's frame (Featherstone, Rigid Body Dynamics Algorithms, 2.9).
    """
    n = J_f.shape[1]
    vF, wF, aF, alF, g = work[0:3], work[3:6], work[6:9], work[9:12], work[12:15]
    for i in range(3):
        s_v, s_w = 0.0, 0.0
        for j in range(n):
            s_v += J_f[i, j] * v[j]
            s_w += J_f[3 + i, j] * v[j]
        vF[i], wF[i] = s_v, s_w
    # the joint's bias acceleration (a motion vector) in the flange frame: R_jfᵀ (a + α × p), R_jfᵀ α
    a0, a1, a2 = a_joint[0], a_joint[1], a_joint[2]
    l0, l1, l2 = a_joint[3], a_joint[4], a_joint[5]
    b0 = a0 + (l1 * p_jf[2] - l2 * p_jf[1])
    b1 = a1 + (l2 * p_jf[0] - l0 * p_jf[2])
    b2 = a2 + (l0 * p_jf[1] - l1 * p_jf[0])
    for i in range(3):
        aF[i] = R_jf[0, i] * b0 + R_jf[1, i] * b1 + R_jf[2, i] * b2
        alF[i] = R_jf[0, i] * l0 + R_jf[1, i] * l1 + R_jf[2, i] * l2
        g[i] = R_bf[0, i] * gravity[0] + R_bf[1, i] * gravity[1] + R_bf[2, i] * gravity[2]
    for i in range(n):
        for j in range(n):
            dM[i, j] = 0.0
        dM[i, i] = d_armature[i]
        dn[i] = 0.0
    for p in range(payloads.shape[0]):
        sm = payloads[p, 0] * payloads[p, 1]
        c0, c1, c2 = payloads[p, 2], payloads[p, 3], payloads[p, 4]
        for j in range(n):
            w0, w1, w2 = J_f[3, j], J_f[4, j], J_f[5, j]
            Jc[0, j] = J_f[0, j] + (w1 * c2 - w2 * c1)
            Jc[1, j] = J_f[1, j] + (w2 * c0 - w0 * c2)
            Jc[2, j] = J_f[2, j] + (w0 * c1 - w1 * c0)
        # u = v_F + ω_F × c, then a_c = a_F + α_F × c + ω_F × u
        u0 = vF[0] + (wF[1] * c2 - wF[2] * c1)
        u1 = vF[1] + (wF[2] * c0 - wF[0] * c2)
        u2 = vF[2] + (wF[0] * c1 - wF[1] * c0)
        h0 = aF[0] + (alF[1] * c2 - alF[2] * c1) + (wF[1] * u2 - wF[2] * u1) - g[0]
        h1 = aF[1] + (alF[2] * c0 - alF[0] * c2) + (wF[2] * u0 - wF[0] * u2) - g[1]
        h2 = aF[2] + (alF[0] * c1 - alF[1] * c0) + (wF[0] * u1 - wF[1] * u0) - g[2]
        for i in range(n):
            x0, x1, x2 = Jc[0, i], Jc[1, i], Jc[2, i]
            dn[i] += sm * (x0 * h0 + x1 * h1 + x2 * h2)
            for j in range(n):
                dM[i, j] += sm * (x0 * Jc[0, j] + x1 * Jc[1, j] + x2 * Jc[2, j])
    return dM, dn


def payload_rows(mass_kg: float, com_in_flange_m: np.ndarray, object_rotation_in_flange: np.ndarray,
                 errors: PlantErrors) -> np.ndarray:
    """The point masses ``payload_difference_into`` adds (rows: sign, mass kg, centre in the
    flange frame m): the nominal payload (``mass_kg`` at ``com_in_flange_m``, as the
    controller's model has it) taken off, the true one — ``errors``' mass and centre-of-mass
    errors, the latter in O (``object_rotation_in_flange``: R_FO) — put on; none when the
    payload is exact."""
    com_error = np.asarray(errors.payload_com_error_m, dtype=float)
    if errors.payload_mass_error == 0.0 and not np.any(com_error):
        return np.zeros((0, 5))
    com = np.asarray(com_in_flange_m, dtype=float)
    true_com = com + np.asarray(object_rotation_in_flange, dtype=float) @ com_error
    return np.array([[-1.0, mass_kg, *com], [1.0, mass_kg * (1.0 + errors.payload_mass_error), *true_com]])

"""Issue 15.3/15.5: the realistic plant (robot/plant_errors) — its dynamics against pinocchio (the
drives' friction felt at 1/(1 + K_T), the rotor inertias as torque feedback leaves them), the joint
torque sensors against the links' inverse dynamics (the drives' friction and rotors not in them),
the τ_e estimate against the true τ_e, the friction against the published law, the torque delay,
the seeded noise, sim.json's model section and margins, and ``--ideal`` against the realistic
code path with every error zero."""

import json

import numpy as np
import pytest

from tapeplan.cli import main



def _bench():
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.plan import payload_mass_com, payload_model

    robot, cell = load_robot(), load_cell()
    setup = make_setup(robot, cell)
    return robot, cell, setup, payload_model(robot, cell, setup), payload_mass_com(cell, setup)


def _true_model(robot, mass, com, errors, rotation, rotors=1.0):
    """The arm as pinocchio builds it with the true payload and rotor inertias (the reference),
    its rotor inertias ``rotors`` times the model's (1/(1 + K_T): as torque feedback leaves them;
    0: the links alone)."""
    import pinocchio as pin

    model = pin.Model(robot.model)
    frame = model.frames[robot.flange_frame]
    true_com = com + rotation @ errors.payload_com_error_m
    model.appendBodyToJoint(frame.parentJoint, pin.Inertia(mass * (1 + errors.payload_mass_error), np.zeros(3),
                                                           np.zeros((3, 3))), frame.placement * pin.SE3(np.eye(3), true_com))
    model.armature = robot.model.armature * (1 + errors.rotor_inertia_error) * rotors
    return model


ERRORS = dict(payload_mass_error=0.07, payload_com_error_m=np.array([0.003, -0.002, 0.004]),
              rotor_inertia_error=np.array([0.1, -0.1, 0.05, 0.2, -0.05, 0.1, -0.2]))


def test_the_plants_mass_matrix_and_bias_are_pinocchios_of_the_true_arm():
    """ΔM, Δn of the compiled plant (the rotor inertias' change and the payload as point masses)
    against pinocchio's M and n of the arm built with the true payload and rotor inertias."""
    import pinocchio as pin

    from tapeplan.robot.plant_errors import PlantErrors, payload_difference_into, payload_rows

    robot, cell, setup, nominal, (mass, com) = _bench()
    errors = PlantErrors(**ERRORS)
    R = setup.object_in_flange[:3, :3]
    true = _true_model(robot, mass, com, errors, R)
    rows = payload_rows(mass, com, R, errors)
    frame = nominal.frames[robot.flange_frame]
    dn_, dt_ = nominal.createData(), true.createData()
    rng = np.random.default_rng(3)
    worst, scale = 0.0, 0.0
    for _ in range(25):
        q, v = rng.uniform(-2, 2, 7), rng.uniform(-1.5, 1.5, 7)
        pin.computeAllTerms(nominal, dn_, q, v)
        pin.computeAllTerms(true, dt_, q, v)
        J = pin.getFrameJacobian(nominal, dn_, robot.flange_frame, pin.ReferenceFrame.LOCAL)
        dM, dn = np.zeros((7, 7)), np.zeros(7)
        payload_difference_into(J, v, dn_.oMf[robot.flange_frame].rotation, dn_.a[frame.parentJoint].vector,
                                np.ascontiguousarray(frame.placement.rotation), frame.placement.translation,
                                nominal.gravity.linear, rows, nominal.armature * errors.rotor_inertia_error, dM, dn,
                                np.zeros((3, 7)), np.zeros(15))
        full = [np.triu(d.M) + np.triu(d.M, 1).T for d in (dn_, dt_)]
        worst = max(worst, np.abs(full[1] - full[0] - dM).max(), np.abs(dt_.nle - dn_.nle - dn).max())
        scale = max(scale, np.abs(dn).max())
    assert scale > 0.05 and worst < 1e-10


def test_friction_is_the_published_logistic_law():
    """The tanh form against Gaz et al.'s φ1/(1 + e^(−φ2(q̇ + φ3))) − φ1/(1 + e^(−φ2 φ3)), on
    their table, and zero at rest."""
    from tapeplan.robot.plant_errors import GAZ_2019_FRICTION, friction_torque_into

    f = GAZ_2019_FRICTION
    phi1, phi2, phi3 = 2 * f.coulomb_nm, 2 / f.smoothing_rad_s, f.offset_rad_s
    table = f.table()
    for speed in (-0.5, -0.05, 0.0, 0.01, 0.2, 1.0):
        v = np.full(7, speed)
        got = friction_torque_into(table, v, np.empty(7))
        want = phi1 / (1 + np.exp(-phi2 * (v + phi3))) - phi1 / (1 + np.exp(-phi2 * phi3))
        assert np.abs(got - want).max() < 1e-12
    assert np.all(friction_torque_into(table, np.zeros(7), np.empty(7)) == 0.0)


def _free_fall(plant_errors, steps=2400):
    """The realistic plant falling freely (controller off, no contact) from a bent pose."""
    from tapeplan.path.controller_path import controller_path
    from tapeplan.robot.contact import TRIANGLE_COLUMNS, roll_contact
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.simulation import Controller, PartContact, SimOptions, run_simulation
    from tapeplan.robot.trajectory import DesiredTrajectory
    from tapeplan.robot.trials import TrialBench, trial_plant

    robot, cell, setup, nominal, _ = _bench()
    p = np.linspace(0, 50, 26)
    table = path_table(controller_path(p, np.column_stack((p, 0 * p, 0 * p)), np.tile([0, 0, 1.0], (26, 1))))
    Ts = 125e-6
    traj = DesiredTrajectory(t=np.arange(steps) * Ts, phase=np.ones(steps, dtype=int), xi=np.zeros((steps, 6)),
                             dxi=np.zeros((steps, 6)), ddxi=np.zeros((steps, 6)))
    q0 = np.radians([10, 40, -20, -60, 30, 50, 0])
    controller = Controller(setup, table, cell.impedance, 1.0, 1.0, q0)
    bench = TrialBench(robot=robot, cell=cell, setup=setup, model=nominal, controller=controller, contact=None,
                       world=None, trajectory=traj, q_start=q0)
    log = run_simulation(trial_plant(bench, setup, plant_errors), controller,
                         PartContact(roll_contact(cell), np.zeros((0, TRIANGLE_COLUMNS))), traj, q0,
                         SimOptions(controller=False, contact=False)).log
    return robot, cell, setup, nominal, log, q0, Ts


def _falling_reference(robot, cell, setup, errors, q0, Ts, steps):
    """pinocchio's ABA on the true arm — rotor inertias at 1/(1 + K_T), τ = −(1 + error)/(1 + K_T) τ_f(q̇)
    − K_T/(1 + K_T) o (the drives' friction and the sensors' offset through the torque loop) —
    with the same semi-implicit Euler at Ts: q, q̇, q̈ at every step; and the links alone (no rotors)."""
    import pinocchio as pin

    from tapeplan.robot.plan import payload_mass_com

    mass, com = payload_mass_com(cell, setup)
    gain = errors.torque_feedback_gain
    R = setup.object_in_flange[:3, :3]
    true, links = (_true_model(robot, mass, com, errors, R, rotors) for rotors in (1 / (1 + gain), 0.0))
    data, table = true.createData(), errors.friction.table()
    felt, share = (1 + errors.friction_error) / (1 + gain), gain / (1 + gain)
    q, v = q0.copy(), np.zeros(7)
    qs, vs, accs, frictions = [], [], [], []
    for _ in range(steps):
        tau_f = felt * friction_torque(table, v)
        a = pin.aba(true, data, q, v, -tau_f - share * errors.torque_offset_nm)
        qs.append(q.copy()), vs.append(v.copy()), accs.append(a.copy()), frictions.append(tau_f)
        v = v + Ts * a
        q = q + Ts * v
    return np.array(qs), np.array(vs), np.array(accs), np.array(frictions), links


def friction_torque(table, v):
    from tapeplan.robot.plant_errors import friction_torque_into

    return friction_torque_into(table, v, np.empty(7))


FRICTION_ERRORS = dict(friction_error=0.3, torque_offset_nm=np.array([0.1, -0.1, 0.05, 0.08, -0.03, 0.02, 0.01]),
                       **ERRORS)


@pytest.mark.parametrize("gain", [0.0, 4.0])
def test_the_realistic_plant_falls_like_pinocchios_true_arm_with_the_felt_friction(gain):
    """Controller off, no contact: the plant with the drives' friction (the published law times
    five, to be seen), torque feedback K_T, payload and rotor-inertia errors and the sensors'
    offsets is pinocchio's ABA on the true arm with the rotors at 1/(1 + K_T) and
    τ = −(1 + error)/(1 + K_T) τ_f(q̇) − K_T/(1 + K_T) o — and differs from it with the friction
    felt in full."""
    from tapeplan.robot.plant_errors import GAZ_2019_FRICTION, PlantErrors

    errors = PlantErrors(friction=GAZ_2019_FRICTION.scaled(5.0), torque_feedback_gain=gain, **FRICTION_ERRORS)
    robot, cell, setup, nominal, log, q0, Ts = _free_fall(errors)
    steps = len(log.t) * 8
    ref = _falling_reference(robot, cell, setup, errors, q0, Ts, steps)[0][::8][:len(log.q)]
    moved = np.abs(np.asarray(log.q) - q0).max()
    assert moved > 0.1 and np.abs(np.asarray(log.q) - ref).max() < 1e-9
    # the link feels 1/(1 + K_T) of the drives' friction: felt in full (K_T's share taken off
    # the friction only), the fall differs
    if gain:
        full = PlantErrors(friction=GAZ_2019_FRICTION.scaled(5.0 * (1 + gain)), torque_feedback_gain=gain,
                           **FRICTION_ERRORS)
        _, _, _, _, rubbing, _, _ = _free_fall(full)
        assert np.abs(np.asarray(log.q) - np.asarray(rubbing.q)).max() > 1e-3
    # and friction made a difference the check can see
    _, _, _, _, frictionless, _, _ = _free_fall(PlantErrors(torque_feedback_gain=gain, **FRICTION_ERRORS))
    assert np.abs(np.asarray(log.q) - np.asarray(frictionless.q)).max() > 1e-3


def test_the_joint_torque_sensors_measure_the_links_not_the_drives_friction():
    """The sensors sit on the gearboxes' output side: what they measure is the links' inverse
    dynamics M_l q̈ + n_l (pinocchio's RNEA on the true links, no rotors) plus their offset,
    though the drives' friction acts — which the motor side's balance
    τ_c − τ_J = B_θ q̈ + τ_f/(1 + K_T) + K_T/(1 + K_T) o carries instead (τ_c = 0 here)."""
    import pinocchio as pin

    from tapeplan.robot.plant_errors import GAZ_2019_FRICTION, PlantErrors

    errors = PlantErrors(friction=GAZ_2019_FRICTION.scaled(5.0), torque_feedback_gain=4.0, estimated_tau_e=True,
                         **FRICTION_ERRORS)
    robot, cell, setup, nominal, log, q0, Ts = _free_fall(errors)
    qs, vs, accs, frictions, links = _falling_reference(robot, cell, setup, errors, q0, Ts, len(log.t) * 8)
    data = links.createData()
    rows = range(0, len(log.t) * 8, 8)
    link_side = np.array([pin.rnea(links, data, qs[k], vs[k], accs[k]) for k in rows])
    sensed = np.asarray(log.tau_sensor)
    assert np.abs(sensed - (link_side + errors.torque_offset_nm)).max() < 1e-8
    # the check could fail: the friction the drives felt is far above that tolerance
    assert np.abs(frictions[list(rows)]).max() > 0.5
    assert np.array_equal(np.asarray(log.tau_joint), np.zeros_like(sensed))


@pytest.fixture(scope="module")
def plan_dir(dome_straight_planned):
    return dome_straight_planned / "t.plan"


@pytest.fixture(scope="module")
def ideal_trial(plan_dir):
    """The plan's trial on the ideal model (no mount error, no noise), run once for the tests
    that hold the realistic plant's figures against it: (its log, its result)."""
    from tapeplan.robot.plant_errors import IDEAL
    from tapeplan.robot.trials import run_trial

    return run_trial(_bench_of(plan_dir), np.zeros(3), np.zeros(3), 0, 0.0, False, IDEAL)


@pytest.fixture(scope="module")
def realistic_run(plan_dir, tmp_path_factory):
    """``tapeplan simulate PLAN --json`` with the defaults (the realistic plant, seed 0), run
    once for the module: (its output directory, the JSON summary it printed)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("realistic")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        main(["simulate", str(plan_dir), "--out", str(out), "--json"])
    return out, json.loads(printed.getvalue())


def _bench_of(plan_dir):
    from tapeplan.formats.mesh_file import load_mesh
    from tapeplan.formats.path_document import resolve_mesh
    from tapeplan.formats.plan_document import read_plan, read_trajectory
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.trials import trial_bench

    plan = read_plan(plan_dir)
    mesh = load_mesh(resolve_mesh(plan.object, plan_dir), units=plan.object.units,
                     flip_normals=plan.object.flip_normals)
    return trial_bench(load_robot(), plan.cell, plan.roll_angle_rad, plan.mount_angle_rad,
                       path_table(plan.controller_path), mesh, read_trajectory(plan_dir / "trajectory.csv", plan.Ts_s),
                       plan.q_start_rad, plan.q0_nullspace_rad)


def test_the_joints_get_the_command_of_the_delay_ago(plan_dir):
    """With a delay of 8 steps (one log row) the joints' torque is the command one row before
    — the phase lag of the torque loop — and the closed loop still tracks."""
    from tapeplan.robot.plant_errors import PlantErrors
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    log, result = run_trial(bench, np.zeros(3), np.zeros(3), 0, 0.0, False, PlantErrors(torque_delay_steps=8))
    tau, joint = np.asarray(log.tau), np.asarray(log.tau_joint)
    assert np.array_equal(joint[1:], tau[:-1]) and np.array_equal(joint[0], tau[0])
    assert np.abs(tau[1:] - tau[:-1]).max() > 1e-3  # (the command changes: the shift is seen)
    assert result.passed


def test_every_error_zero_on_the_realistic_path_is_the_ideal_check(plan_dir, ideal_trial):
    """The realistic code path (τ_e estimated from the joint torque sensors, one step old;
    torque feedback K_T = 4, which the controller's M and the plant's share) with every error
    zero gives the ideal check's figures within what a step's lag of τ_e explains."""
    from tapeplan.robot.plant_errors import PlantErrors
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    _, ideal = ideal_trial
    _, zero = run_trial(bench, np.zeros(3), np.zeros(3), 0, 0.0, False,
                        PlantErrors(estimated_tau_e=True, torque_feedback_gain=4.0))
    a, b = ideal.phases["2"], zero.phases["2"]
    assert abs(a["max_abs_e1_mm"] - b["max_abs_e1_mm"]) < 0.01
    assert abs(a["max_abs_e2_mm"] - b["max_abs_e2_mm"]) < 0.01
    for key in ("mean", "min", "max"):
        assert abs(a["normal_force_settled_n"][key] - b["normal_force_settled_n"][key]) < 0.02


def test_what_acts_before_the_sensors_is_not_in_the_tau_e_estimate(plan_dir, ideal_trial):
    """In closed loop with the drives' friction ten times the law and felt in full (K_T = 0)
    and the rotor inertias 50 % off, the estimate τ̂_e still follows the true τ_e to a few
    hundredths of a N·m (its step's lag): both act on the drives' side of the sensors.  They do
    act on the motion: e1 is not the ideal check's."""
    from tapeplan.robot.plant_errors import GAZ_2019_FRICTION, PlantErrors
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    errors = PlantErrors(friction=GAZ_2019_FRICTION.scaled(10.0), estimated_tau_e=True,
                         rotor_inertia_error=np.full(7, 0.5))
    log, rubbing = run_trial(bench, np.zeros(3), np.zeros(3), 0, 0.0, False, errors)
    in_contact = np.abs(np.asarray(log.tau_e)).max(axis=1) > 0.05
    gap = np.abs(np.asarray(log.tau_e_hat) - np.asarray(log.tau_e))[in_contact]
    assert in_contact.sum() > 1000 and gap.max() < 0.03
    _, ideal = ideal_trial
    assert abs(rubbing.phases["2"]["max_abs_e1_mm"] - ideal.phases["2"]["max_abs_e1_mm"]) > 0.05


def test_the_payloads_weight_error_is_in_the_estimate(plan_dir):
    """The payload's weight is on the links' side: 50 % of it more than the model's shows in
    τ̂_e − τ_e as the change of its gravity torques since the tare, −(Δg(q) − Δg(q_start))
    (pinocchio's gravity of the true arm less the model's), in the application once its speed
    is reached (its inertial part, Δm times the payload's acceleration, is small there; at the
    contact's onset and the ramp it is not)."""
    import pinocchio as pin

    from tapeplan.robot.plan import payload_mass_com
    from tapeplan.robot.plant_errors import PlantErrors
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    errors = PlantErrors(estimated_tau_e=True, payload_mass_error=0.5)
    log, _ = run_trial(bench, np.zeros(3), np.zeros(3), 0, 0.0, False, errors)
    mass, com = payload_mass_com(bench.cell, bench.setup)
    true = _true_model(bench.robot, mass, com, errors, bench.setup.object_in_flange[:3, :3])
    nominal = bench.model
    dt, dn = true.createData(), nominal.createData()
    qs = np.asarray(log.q)
    dg = np.array([pin.computeGeneralizedGravity(true, dt, q) - pin.computeGeneralizedGravity(nominal, dn, q)
                   for q in qs])
    want = -(dg - dg[0])
    got = np.asarray(log.tau_e_hat) - np.asarray(log.tau_e)
    phase, t = np.asarray(log.phase), np.asarray(log.t)
    cruising = (phase == 2) & (t >= t[phase == 2][0] + bench.cell.process.ramp_time_s)
    assert np.abs(want[cruising]).max() > 0.1
    assert np.abs(got - want)[cruising].max() < 0.1 * np.abs(want[cruising]).max()


def test_the_default_is_realistic_with_its_model_and_margins_beside_the_ideal(plan_dir, realistic_run, tmp_path,
                                                                             capsys):
    out, s = realistic_run
    doc = json.loads((out / "sim.json").read_text())
    assert doc["format_version"] == 1 and s["model"] == "realistic"
    model = doc["model"]
    loop = model["torque_loop"]
    assert model["ideal"] is False and loop["delay_steps"] >= 1 and model["object_offset_mm"] == [0.3] * 3
    assert loop["feedback_gain"] > 0 and loop["source"].startswith("Albu")
    link = model["link_friction"]
    assert model["friction"] is None and link["source"].startswith("Stuerz") and len(link["coulomb_nm"]) == 7
    assert link["coulomb_nm"][0] == 0.336 and link["viscous_nms"][1] == 0.356  # Table 2's A1 F_s, A2 F_v
    assert model["tau_e"].startswith("estimated") and model["torque_sensor_noise_nm"] > 0
    a, m = doc["phases"]["2"], doc["margins"]
    assert m["e1"] == pytest.approx(a["max_abs_e1_mm"] / 1.2) and m["joint_torque"] == doc["max_torque_fraction"]
    nf = a["normal_force_settled_n"]
    assert m["normal_force_band"] == pytest.approx(max(3 - nf["min"], nf["max"] - 3) / 0.9)
    assert set(s["margins"]) == {"realistic", "ideal"} and doc["ideal_check"]["margins"] == s["margins"]["ideal"]
    # the realistic plant moves the figures off the ideal ones, and not by orders of magnitude.
    # How far depends on the start: dome-straight's two mirror-image starts (q1 + π, −q2, −q4,
    # q5 + π; every score equal) have the same ideal |e2| 0.017 mm and realistic 0.048 or 0.086
    # mm, the joints' offsets and friction acting with other signs.
    ideal = doc["ideal_check"]["phases"]["2"]
    assert a["max_abs_e2_mm"] > max(2 * ideal["max_abs_e2_mm"], ideal["max_abs_e2_mm"] + 0.02)
    assert a["max_abs_e1_mm"] < 5.0
    # --ideal: today's exact-model check, the same as the ideal run beside the realistic one
    assert main(["simulate", str(plan_dir), "--out", str(tmp_path / "i"), "--ideal", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    doc_i = json.loads((tmp_path / "i" / "sim.json").read_text())
    assert s["model"] == "ideal" and doc_i["model"]["ideal"] is True and doc_i["ideal_check"] is None
    assert doc_i["model"]["friction"] is None and doc_i["model"]["tau_e"] == "exact"
    assert "link_friction" not in doc_i["model"]  # (--ideal's sim.json as before)
    assert doc_i["phases"] == doc["ideal_check"]["phases"] and set(s["margins"]) == {"ideal"}


def test_the_estimates_noise_is_seeded(plan_dir, realistic_run, tmp_path):
    """The same seed gives the same files byte for byte; another seed other numbers (the first
    run is the module's default one, seed 0)."""
    a = realistic_run[0]
    for name, seed in (("b", "0"), ("c", "2")):
        main(["simulate", str(plan_dir), "--out", str(tmp_path / name), "--seed", seed])
    same = [(d / "sim.csv").read_bytes() for d in (a, tmp_path / "b", tmp_path / "c")]
    assert same[0] == same[1] and same[0] != same[2]
    docs = [json.loads((d / "sim.json").read_text()) for d in (a, tmp_path / "c")]
    assert docs[0]["phases"]["2"] != docs[1]["phases"]["2"]


def test_trials_draw_the_uncertain_plant_values_within_the_defaults(plan_dir, tmp_path):
    from tapeplan.robot.plant_errors import REALISTIC

    main(["simulate", str(plan_dir), "--out", str(tmp_path), "--trials", "2", "--seed", "4"])
    trials = json.loads((tmp_path / "sim.json").read_text())["trials"]
    assert len(trials) == 2
    for t in trials:
        m = t["model"]
        assert abs(m["payload_mass_error"]) <= REALISTIC.payload_mass_error
        drawn_fs = np.array(m["link_friction"]["coulomb_nm"]) / REALISTIC.link_friction.coulomb_nm - 1
        assert np.all(np.abs(drawn_fs) <= 2 * 0.068 + 1e-9) and np.abs(drawn_fs).max() > 0
        assert np.all(np.abs(m["payload_com_error_mm"]) <= 1000 * REALISTIC.payload_com_error_m + 1e-9)
        assert np.all(np.abs(m["rotor_inertia_error"]) <= REALISTIC.rotor_inertia_error)
        assert set(t["margins"]) >= {"e1", "e2", "normal_force_band"}
    assert trials[0]["model"]["rotor_inertia_error"] != trials[1]["model"]["rotor_inertia_error"]


# -- issue 23.1: the link friction from the iiwa's own table ---------------------------------

def test_link_friction_is_stuerz_2017_table_2():
    """τ_f = F_v q̇ + F_s sign(q̇) with Stürz et al.'s Table 2 (copied here from the paper, not
    from the code), outside the smoothing's band; zero at rest."""
    from tapeplan.robot.plant_errors import REALISTIC, STURZ_2017_FRICTION, friction_torque_into

    fv = np.array([0.181, 0.356, 0.144, 0.070, 0.040, 0.137, 0.008])
    fs = np.array([0.336, 0.161, 0.083, 0.207, 0.085, 0.102, 0.166])
    table = STURZ_2017_FRICTION.table()
    for speed in (-0.8, -0.3, 0.25, 1.0):  # ≥ 25 ε: tanh within 1e-21 of sign
        v = np.full(7, speed)
        assert np.abs(friction_torque_into(table, v, np.empty(7)) - (fv * v + fs * np.sign(v))).max() < 1e-12
    assert np.all(friction_torque_into(table, np.zeros(7), np.empty(7)) == 0.0)
    # the default realistic plant has it on the link side and no drives' stand-in any more
    assert REALISTIC.link_friction is STURZ_2017_FRICTION and REALISTIC.friction is None
    assert REALISTIC.friction_error == 0.0


def test_link_friction_is_felt_in_full_not_through_the_torque_loop():
    """Falling freely with the link friction (twenty times Table 2, to be seen) and K_T = 4: the
    motion is pinocchio's ABA on the arm (rotors at 1/(1 + K_T)) with the whole −τ_f(q̇) — not the
    1/(1 + K_T) of it a drives' friction of the same law gives, which falls otherwise."""
    import pinocchio as pin
    from tapeplan.robot.plan import payload_mass_com
    from tapeplan.robot.plant_errors import STURZ_2017_FRICTION, PlantErrors

    law = STURZ_2017_FRICTION.scaled(20.0)
    errors = PlantErrors(link_friction=law, torque_feedback_gain=4.0)
    robot, cell, setup, _, log, q0, Ts = _free_fall(errors)
    true = _true_model(robot, *payload_mass_com(cell, setup), errors, setup.object_in_flange[:3, :3], rotors=1 / 5)
    data, table = true.createData(), law.table()
    q, v, qs = q0.copy(), np.zeros(7), []
    for _ in range(len(log.t) * 8):
        qs.append(q.copy())
        a = pin.aba(true, data, q, v, -friction_torque(table, v))
        v = v + Ts * a
        q = q + Ts * v
    got = np.asarray(log.q)
    assert np.abs(got - q0).max() > 0.1 and np.abs(got - np.array(qs[::8])).max() < 1e-9
    _, _, _, _, drives, _, _ = _free_fall(PlantErrors(friction=law, torque_feedback_gain=4.0))
    assert np.abs(np.asarray(drives.q) - got).max() > 1e-3


def test_trials_draw_the_link_friction_within_its_uncertainty():
    from tapeplan.robot.plant_errors import (FRICTION_DRAW_SIGMAS, REALISTIC, STURZ_2017_FRICTION,
                                             STURZ_2017_RELATIVE_SIGMA, drawn)

    rng = np.random.default_rng(3)
    draws = [drawn(REALISTIC, rng).link_friction for _ in range(200)]
    fs = np.array([d.coulomb_nm for d in draws]) / STURZ_2017_FRICTION.coulomb_nm - 1
    fv = np.array([d.viscous_nms for d in draws]) / STURZ_2017_FRICTION.viscous_nms - 1
    bound_s, bound_v = FRICTION_DRAW_SIGMAS * STURZ_2017_RELATIVE_SIGMA
    assert np.all(np.abs(fs) <= bound_s + 1e-12) and np.all(np.abs(fv) <= bound_v + 1e-12)
    # the draws fill the band (uniform: the largest of 200 within 5 % of its edge) and differ per joint
    assert np.all(np.abs(fs).max(axis=0) > 0.95 * bound_s) and np.all(np.abs(fv).max(axis=0) > 0.95 * bound_v)
    assert np.abs(fs[:, 0] - fs[:, 1]).max() > 0.01


# -- issue 21.2: execution targets --------------------------------------------------------------

def test_fri_command_is_held_a_cycle_late_and_carries_no_gravity(plan_dir):
    """The fri target at a 2 ms period (two log rows a cycle): the command is held over its
    cycle and reaches the joints one cycle later; the robot adds g(q) of the controller's model
    (pinocchio's, computed here) at every step, and at the start, at rest out of contact, the
    command is small against g: the controller did not send gravity."""
    from dataclasses import replace

    import pinocchio as pin
    from tapeplan.robot.plant_errors import REALISTIC
    from tapeplan.robot.targets import JointImpedance, fri_target
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    target = replace(fri_target(), period_s=0.002, joint_impedance=JointImpedance(np.zeros(7), np.full(7, 0.7)))
    n = 8 * 400  # 0.4 s: the approach only
    short = replace(bench, trajectory=replace(bench.trajectory, **{f: getattr(bench.trajectory, f)[:n] for f in
                                                                   ("t", "phase", "xi", "dxi", "ddxi")}))
    log, _ = run_trial(short, np.zeros(3), np.zeros(3), 0, 0.0, False, REALISTIC, target)
    tau, joint, robot, q = (np.asarray(a) for a in (log.tau, log.tau_joint, log.tau_robot, log.q))
    assert np.array_equal(tau[0::2], tau[1::2])                    # held over its 2 ms
    assert np.array_equal(joint[2::2], tau[0:-2:2]) and np.array_equal(joint[3::2], tau[0:-2:2])  # a cycle late
    data = bench.model.createData()
    g = np.array([pin.computeGeneralizedGravity(bench.model, data, qi) for qi in q])
    assert np.abs(robot - g).max() < 1e-9                          # the robot's own gravity compensation
    assert np.abs(g[0]).max() > 10 and np.abs(tau[0]).max() < 0.05 * np.abs(g[0]).max()


def test_fri_target_runs_and_is_recorded(plan_dir, tmp_path, capsys):
    """``--target fri`` on the realistic plant: recorded in sim.json with lbr_fri_ros2_stack's
    joint impedance, its torques in sim.csv, and the default's files unchanged by the option's
    existence (no target key)."""
    code = main(["simulate", str(plan_dir), "--out", str(tmp_path / "f"), "--json", "--target", "fri"])
    s = json.loads(capsys.readouterr().out)
    doc = json.loads((tmp_path / "f" / "sim.json").read_text())
    assert s["target"] == "fri" and doc["options"]["target"] == "fri" and doc["target"]["period_s"] == 0.001
    assert doc["target"]["joint_impedance"]["stiffness_nm_rad"] == [50.0] * 7
    assert "lbr_fri_ros2_stack" in doc["target"]["source"]
    header = [ln for ln in (tmp_path / "f" / "sim.csv").read_text().splitlines() if not ln.startswith("#")][0]
    assert "tau_robot7" in header
    a = doc["phases"]["2"]
    assert code in (0, 4) and a["max_abs_e1_mm"] < 5.0


def test_position_target_follows_the_joint_path_and_presses_as_springs_in_series(plan_dir):
    """``position`` on the ideal plant: before contact the arm follows joints.csv within what its
    joint springs give to the arm's dynamics; held at a joint pose commanding the part 2 mm into
    the roll, it settles where the roll's force F and the joint springs balance: the part's
    contact point gives F·nᵀ J K_j⁻¹ Jᵀ n along n (robot/targets.cartesian_compliance, J the
    point's Jacobian from pinocchio), the closed form of two springs in series."""
    from dataclasses import replace

    import pinocchio as pin
    from tapeplan.formats.plan_document import read_joint_path
    from tapeplan.robot.plant_errors import IDEAL
    from tapeplan.robot.targets import DEFAULT_JOINT_IMPEDANCE, cartesian_compliance, position_target
    from tapeplan.robot.trials import run_trial

    bench = _bench_of(plan_dir)
    t_path, q_path = read_joint_path(plan_dir / "joints.csv")
    stiff = DEFAULT_JOINT_IMPEDANCE
    n = 8 * 1500  # the approach's first 1.5 s
    traj = bench.trajectory
    short = replace(bench, trajectory=replace(traj, **{f: getattr(traj, f)[:n] for f in ("t", "phase", "xi", "dxi",
                                                                                        "ddxi")}))
    log, _ = run_trial(short, np.zeros(3), np.zeros(3), 0, 0.0, False, IDEAL,
                       position_target(stiff, t_path, q_path, short.trajectory.t))
    t, q, fn = np.asarray(log.t), np.asarray(log.q), np.asarray(log.normal)
    want = np.column_stack([np.interp(t, t_path, q_path[:, j]) for j in range(7)])
    moved = np.abs(want - want[0]).max()
    assert np.all(fn == 0) and moved > 0.01 and np.abs(q - want).max() < 0.3 * moved
    # the static case: the joint pose of the application's middle, pushed 2 mm further along n
    phase = np.interp(t_path, traj.t, traj.phase)
    q_mid = q_path[np.flatnonzero(phase == 2)[np.count_nonzero(phase == 2) // 2]]
    model, data, fid = bench.model, bench.model.createData(), bench.setup.robot.flange_frame
    normal = bench.setup.tool_in_base[:3, 2]  # from the part into the roll

    def point_and_jacobian(qq, local=None):
        pin.framesForwardKinematics(model, data, qq)
        pin.computeJointJacobians(model, data, qq)
        M = data.oMf[fid]
        if local is None:  # the part's point that touches the roll: on the roll's surface, below its axis
            local = M.actInv(bench.setup.tool_in_base[:3, 3] - bench.cell.roll.radius_mm / 1000 * normal)
        J_f = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        r = M.rotation @ local
        J = J_f.copy()
        J[:3] = J_f[:3] + np.cross(J_f[3:].T, r).T  # v_p = v_f + ω × r
        return M.act(local), J, local

    _, J, local = point_and_jacobian(q_mid)
    q_cmd = q_mid + np.linalg.pinv(J[:3]) @ (0.002 * normal)
    m = 8 * 1500
    hold = replace(bench, q_start=q_mid, trajectory=replace(traj, **{f: getattr(traj, f)[:m] for f in
                                                                   ("t", "phase", "xi", "dxi", "ddxi")}))
    log, _ = run_trial(hold, np.zeros(3), np.zeros(3), 0, 0.0, False, IDEAL,
                       position_target(stiff, [0.0, 1.0], [q_cmd, q_cmd], hold.trajectory.t))
    q_end, f_end = np.asarray(log.q)[-1], float(np.asarray(log.normal)[-1])
    p_cmd, J_cmd, _ = point_and_jacobian(q_cmd, local)
    p_end, _, _ = point_and_jacobian(q_end, local)
    c = float(normal @ cartesian_compliance(J_cmd, stiff.stiffness_nm_rad)[:3, :3] @ normal)
    give = float(normal @ (p_cmd - p_end))  # how far the joint springs gave along n
    assert f_end > 1.0 and abs(np.asarray(log.normal)[-80:].std()) < 0.01 * f_end  # settled
    assert abs(f_end - give / c) < 0.05 * f_end, (f_end, give / c)


def test_bad_targets_are_refused_in_one_line(plan_dir, tmp_path, capsys):
    """An unknown target and a joints.csv edited since the plan: exit 2, one line, nothing written."""
    import shutil

    assert main(["simulate", str(plan_dir), "--out", str(tmp_path / "a"), "--target", "kuka"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --target must be one of paper, fri, position") and "\n" not in err
    edited = tmp_path / "t.plan"
    shutil.copytree(plan_dir, edited)
    shutil.copy(plan_dir.parent / "dome.stl", tmp_path / "dome.stl")
    with open(edited / "joints.csv", "a") as f:
        f.write("\n")
    assert main(["simulate", str(edited), "--out", str(tmp_path / "b"), "--target", "position"]) == 2
    err = capsys.readouterr().err.strip()
    assert "joints.csv: changed since the plan was made (sha256 mismatch)" in err and "\n" not in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()

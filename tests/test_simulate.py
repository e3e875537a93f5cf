"""Issue 5: the closed-loop simulation — physics against pinocchio and the check's verdicts (on the
ideal model, ``--ideal``, where a test asserts the exact-model check's figures; the realistic
plant's tests are in test_plant.py)."""

import json
import shutil

import numpy as np
import pytest

from tapeplan.cli import main



def test_free_motion_conserves_energy_and_matches_pinocchio_aba():
    """Controller off, no contact: the plant falls under gravity; its energy stays constant
    (semi-implicit Euler is symplectic) and the motion is pinocchio's ABA integrated finely."""
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    from tapeplan.formats.cell_file import load_cell
    from tapeplan.robot.contact import TRIANGLE_COLUMNS, roll_contact
    from tapeplan.path.controller_path import controller_path
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.simulation import Controller, PartContact, Plant, SimOptions, run_simulation
    from tapeplan.robot.trajectory import DesiredTrajectory

    robot, cell = load_robot(), load_cell()
    model = robot.model
    setup = make_setup(robot, cell)
    p = np.linspace(0, 50, 26)
    table = path_table(controller_path(p, np.column_stack((p, 0 * p, 0 * p)), np.tile([0, 0, 1.0], (26, 1))))
    Ts, n = 125e-6, 2400  # 0.3 s
    traj = DesiredTrajectory(t=np.arange(n) * Ts, phase=np.ones(n, dtype=int), xi=np.zeros((n, 6)),
                             dxi=np.zeros((n, 6)), ddxi=np.zeros((n, 6)))
    q0 = np.radians([10, 40, -20, -60, 30, 50, 0])
    log = run_simulation(Plant(model, setup, robot.torque_limit),
                         Controller(setup, table, cell.impedance, 1.0, 1.0, q0),
                         PartContact(roll_contact(cell), np.zeros((0, TRIANGLE_COLUMNS))), traj, q0,
                         SimOptions(controller=False, contact=False)).log
    data = model.createData()

    def energy(q, v):
        return pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q)

    qs = np.array(log.q)
    vs = np.gradient(qs, np.array(log.t), axis=0)
    e0 = energy(qs[0], np.zeros(7))
    drift = max(abs(energy(q, v) - e0) for q, v in zip(qs[5:-5], vs[5:-5]))
    scale = max(pin.computeKineticEnergy(model, data, q, v) for q, v in zip(qs, vs))
    assert drift < 0.01 * scale  # (finite-difference velocities in the check itself limit this)

    def rhs(_, y):
        return np.concatenate((y[7:], pin.aba(model, data, y[:7], y[7:], np.zeros(7))))

    ref = solve_ivp(rhs, (0, log.t[-1]), np.concatenate((q0, np.zeros(7))), method="DOP853", rtol=1e-10,
                    atol=1e-12, t_eval=np.array(log.t))
    assert np.abs(ref.y[:7].T - qs).max() < 2e-3  # first-order integrator at Ts: error ~ Ts · |q̇|


@pytest.fixture(scope="module")
def plan_dir(dome_straight_planned):
    return dome_straight_planned / "t.plan"


def test_the_example_passes_with_the_papers_figures(plan_dir, tmp_path, capsys):
    code = main(["simulate", str(plan_dir), "--out", str(tmp_path), "--json", "--plot", "--ideal"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["passed"]
    a = s["application"]
    assert a["max_abs_e1_mm"] < 1.2 and a["max_abs_e2_mm"] < 1.2
    nf = a["normal_force_settled_n"]
    assert 0.7 * 3 <= nf["min"] and nf["max"] <= 1.3 * 3
    assert max(a["max_tangential_force_n"]) < 1.0 and max(a["max_torque_nm"]) < 0.15
    report = json.loads((tmp_path / "sim.json").read_text())
    assert report["format_version"] == 1 and report["passed"] and (tmp_path / "sim.png").is_file()


def test_a_part_mounted_3_mm_off_fails_with_exit_4(plan_dir, tmp_path, capsys):
    code = main(["simulate", str(plan_dir), "--out", str(tmp_path), "--object-offset", "0,0,3"])
    err = capsys.readouterr().err
    assert code == 4 and err.startswith("error: ") and "normal force" in err


def test_a_path_that_lifts_off_fails_with_exit_4(plan_dir, tmp_path, capsys):
    """The part 6 mm short of where the plan has it: the roll never reaches it."""
    code = main(["simulate", str(plan_dir), "--out", str(tmp_path), "--object-offset", "0,0,-6"])
    err = capsys.readouterr().err
    assert code == 4 and "lifts off" in err


@pytest.mark.parametrize("args", [["--object-offset", "0,0,1"], ["--object-offset", "0,0,-1"],
                                  ["--object-tilt", "0.5,0.5,0"]])
def test_one_mm_and_half_a_degree_are_absorbed(plan_dir, tmp_path, args):
    assert main(["simulate", str(plan_dir), "--out", str(tmp_path), "--ideal", *args]) == 0


def test_an_edited_plan_is_refused(plan_dir, tmp_path, capsys):
    bad = tmp_path / "bad.plan"
    shutil.copytree(plan_dir, bad)
    plan = json.loads((bad / "plan.json").read_text())
    del plan["impedance"]
    (bad / "plan.json").write_text(json.dumps(plan))
    code = main(["simulate", str(bad), "--out", str(tmp_path / "o")])
    assert code == 2 and "impedance" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_seeded_trials_pass(plan_dir, tmp_path):
    """Two seeded trials (mount errors drawn about the given offset and tilt, F/T noise) pass.
    That the same seed repeats them byte for byte is robustness/test_determinism.py's (seeded
    trials with a mount offset and F/T noise on the realistic plant, run twice)."""
    args = ["--object-offset", "0.7,0.7,0.7", "--object-tilt", "0.3,0.3,0.3", "--trials", "2", "--seed", "5",
            "--sensor-noise", "0.02", "--ideal"]
    assert main(["simulate", str(plan_dir), "--out", str(tmp_path / "a"), *args]) == 0
    report = json.loads((tmp_path / "a" / "sim.json").read_text())
    assert len(report["trials"]) == 2 and all(t["passed"] for t in report["trials"])


def test_sensor_feedback_with_noise_passes(plan_dir, tmp_path):
    """The option that feeds the (noisy, 333 µs) F/T sensor into (35) instead of the joint torques."""
    assert main(["simulate", str(plan_dir), "--out", str(tmp_path), "--sensor-feedback", "--sensor-noise",
                 "0.05", "--ideal"]) == 0
    report = json.loads((tmp_path / "sim.json").read_text())
    assert report["options"]["force_feedback"].startswith("F/T sensor")
    assert 2.1 <= report["phases"]["2"]["normal_force_settled_n"]["mean"] <= 3.9


def test_a_roll_resting_beside_the_tape_is_flagged_by_map_and_fails_the_check(tmp_path, capsys):
    """Next to the dome's dip the 60 mm roll rests on the dip's rim beside a 20 mm tape: map
    finds it 3.2 mm deep (limit 1.5 mm, the depth at which (35)'s K3 = 600 N/m adds 30 % to
    the 3 N), startpose warns, and the closed loop presses harder than the tolerance."""
    from planning import GRID, ROOT

    shutil.copy(ROOT / "objects" / "dome.stl", tmp_path / "dome.stl")
    tape = {"name": "dip", "width": 20, "path": {"segments": [{"line": 40}]},
            "placement": {"object": "dome.stl", "start": [-45, -53, 31.883], "direction": [1, 0.05, 0]}}
    (tmp_path / "dip.yaml").write_text(json.dumps(tape))
    assert main(["map", str(tmp_path / "dip.yaml"), "--out", str(tmp_path), "--json"]) == 0
    out, err = capsys.readouterr()
    bridging = json.loads(out)["roll_reach"]["bridging"]
    assert not bridging["ok"] and bridging["max_depth_mm"] > 3.0 and "rests on the part beside the tape" in err
    assert main(["startpose", str(tmp_path / "dip.path.json"), *GRID]) == 0
    assert "rests on the part beside the tape" in capsys.readouterr().err
    assert main(["simulate", str(tmp_path / "dip.plan"), "--ideal"]) == 4
    err = capsys.readouterr().err
    assert "the normal force reaches" in err and "above" in err


def test_prepared_steps_run_as_run_simulation_and_on_another_integrators_state():
    """prepare_simulation + SimSteps.advance (what scripts/drake_closed_loop.py drives from
    Drake's integrator) is run_simulation's loop: the same log bit for bit, ``outputs()`` the
    logged command; a state set from outside before a step is the one the step works on."""
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.robot.contact import TRIANGLE_COLUMNS, roll_contact
    from tapeplan.path.controller_path import controller_path
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.simulation import (LOG_EVERY, Controller, PartContact, Plant, SimOptions, prepare_simulation,
                                           run_simulation)
    from tapeplan.robot.trajectory import DesiredTrajectory

    robot, cell = load_robot(), load_cell()
    setup = make_setup(robot, cell)
    p = np.linspace(0, 50, 26)
    table = path_table(controller_path(p, np.column_stack((p, 0 * p, 0 * p)), np.tile([0, 0, 1.0], (26, 1))))
    Ts, n = 125e-6, 400
    traj = DesiredTrajectory(t=np.arange(n) * Ts, phase=np.ones(n, dtype=int), xi=np.zeros((n, 6)),
                             dxi=np.zeros((n, 6)), ddxi=np.zeros((n, 6)))
    q0 = np.radians([10, 40, -20, -60, 30, 50, 0])
    args = (Plant(robot.model, setup, robot.torque_limit), Controller(setup, table, cell.impedance, 1.0, 1.0, q0),
            PartContact(roll_contact(cell), np.zeros((0, TRIANGLE_COLUMNS))), traj, q0, SimOptions(contact=False))
    log = run_simulation(*args).log
    steps = prepare_simulation(*args)
    commands = []
    for k in range(n):
        steps.advance(k)
        if k % LOG_EVERY == 0:
            commands.append(steps.outputs()[0])
    for name in ("e", "xi", "tau", "q"):
        assert np.array_equal(getattr(steps.log, name), getattr(log, name)), name
    assert np.array_equal(np.array(commands), log.tau) and np.abs(log.tau).max() > 1.0
    outside = prepare_simulation(*args)
    q_other = q0 + np.radians(1.0)
    outside.q[:], outside.v[:] = q_other, 0.0
    outside.advance(0)
    assert np.array_equal(outside.log.q[0], q_other) and not np.array_equal(outside.log.tau[0], log.tau[0])

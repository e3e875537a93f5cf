"""Issue 4 acceptance: the start-pose search and the controller-ready plan."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from planning import GRID, ROOT, assert_at_least_as_good_as_naive, coarse_grid

from tapeplan.cli import main
from tapeplan.formats.cell_file import DEFAULT_CELL, load_cell
from tapeplan.formats.files import read_csv_columns


def _cli(capsys, *args):
    code = main(list(map(str, args)))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def planned(dome_straight_planned):
    """dome-straight (200 mm, one part) mapped and planned, with one worker (tests/conftest.py)."""
    return dome_straight_planned, "t"


def _plan(planned):
    out, name = planned
    d = out / f"{name}.plan"
    return d, json.loads((d / "plan.json").read_text())


def _setup_and_table(plan):
    from tapeplan.path.controller_path import controller_path_from_document
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.path_coordinates import path_table

    robot = load_robot()
    setup = make_setup(robot, load_cell(), plan["setup"]["roll_angle_rad"], plan["setup"]["mount_angle_rad"])
    return robot, setup, path_table(controller_path_from_document(plan["controller_path"]))


def test_q_start_puts_the_path_start_on_the_roll_at_the_approach_distance(planned):
    from tapeplan.robot.kinematics import output_pose
    from tapeplan.robot.path_coordinates import desired_pose

    _, plan = _plan(planned)
    robot, setup, table = _setup_and_table(plan)
    T = output_pose(setup, robot.model.createData(), np.array(plan["q_start_rad"]))
    c = plan["phases"][1]["lateral_centre_mm"] / 1000
    goal, _ = desired_pose(table, np.array([0.0, c, 0.030, 0, 0, 0]))
    # The path start π(0) seen from T: 30 mm along −z_T (T's origin is on the roll axis),
    # c along the axis (the tape centred on the roll).
    start_in_T = np.linalg.inv(T) @ np.append(table.position[0], 1.0)
    assert np.linalg.norm(start_in_T[:3] - [0, -c, -0.030]) < 1e-5  # 0.01 mm
    assert np.abs(T - goal).max() < 1e-8


def test_joints_keep_the_contact_frame_on_the_plan_without_collision_inside_the_limits(planned):
    from tapeplan.formats.mesh_file import load_mesh
    from tapeplan.robot.collision import collision_world
    from follow_reference import FollowState, measure

    d, plan = _plan(planned)
    robot, setup, table = _setup_and_table(plan)
    j = read_csv_columns(d / "joints.csv")
    tr = read_csv_columns(d / "trajectory.csv")
    q = np.column_stack([j[f"q{i}"] for i in range(1, 8)])
    assert len(q) == int(round(plan["duration_s"] / 0.001)) + 1
    state = FollowState(q=q[0], s_star=0.0, data=robot.model.createData())
    world = collision_world(load_cell(), load_mesh(d.parent / "dome.stl"), setup)
    worst = 0.0
    for k in range(len(q)):
        state.q = q[k]
        _, xi = measure(setup, table, state)
        # ξ1, ξ2 as in trajectory.csv; ξ3 where the roll stops the part (joints.csv's own
        # columns; trajectory.csv's ξ3 is the impedance set point inside the roll).
        want = np.array([np.interp(j["t"][k], tr["t"], tr["xi1"]), np.interp(j["t"][k], tr["t"], tr["xi2"]),
                         j["xi3"][k]]) / 1000
        assert abs(j["xi1"][k] - 1000 * want[0]) < 1e-3 and abs(j["xi2"][k] - 1000 * want[1]) < 1e-3
        worst = max(worst, np.linalg.norm(xi[:3] - want))
        if k % 5 == 0:
            assert not world.collides(state.data), f"collision at t = {j['t'][k]}"
    assert worst < 1e-4  # 0.1 mm
    from tapeplan.robot.trajectory import kinematic_contact_distance

    assert j["xi3"][j["phase"] == 2] == pytest.approx(kinematic_contact_distance(load_cell()) * 1000)
    margin = np.radians(5)
    assert np.all(q > robot.q_lower + margin) and np.all(q < robot.q_upper - margin)
    a = read_csv_columns(d / "approach.csv")
    qa = np.column_stack([a[f"q{i}"] for i in range(1, 8)])
    assert np.allclose(qa[0], load_cell().home_q) and np.allclose(qa[-1], plan["q_start_rad"], atol=1e-9)
    dqa = np.column_stack([a[f"dq{i}"] for i in range(1, 8)])
    assert np.all(np.abs(dqa) <= robot.velocity_limit * (1 + 1e-6))


def test_trajectory_is_c2_at_ts_and_follows_the_phases(planned):
    d, plan = _plan(planned)
    tr = read_csv_columns(d / "trajectory.csv")
    assert np.allclose(np.diff(tr["t"]), plan["Ts_s"], atol=1e-6)
    for i in (1, 2, 3):
        x, v, a = tr[f"xi{i}"], tr[f"dxi{i}"], tr[f"ddxi{i}"]
        assert np.abs(np.gradient(x, tr["t"]) - v)[1:-1].max() < 1e-3 * max(1, np.abs(v).max())
        assert np.abs(np.diff(a)).max() < 1e-2 * max(1, np.abs(a).max())  # no jumps in acceleration
    ph = tr["phase"]
    assert tr["xi3"][0] == pytest.approx(30) and tr["xi3"][ph == 2] == pytest.approx(14)
    assert tr["xi1"][-1] == pytest.approx(plan["phases"][1]["xi1_to_mm"], abs=1e-6)
    assert [p["phase"] for p in plan["phases"]] == [1, 2, 3]


def test_plan_is_self_contained_and_scored(planned):
    _, plan = _plan(planned)
    assert plan["format_version"] == 1 and plan["object"]["sha256"]
    assert len(plan["q_start_rad"]) == 7 and len(plan["impedance"]["stiffness"]) == 6
    assert plan["search"]["candidates"] == len(plan["candidates"])
    assert all(("scores" in c) != ("rejected" in c) for c in plan["candidates"])
    chosen, naive = plan["chosen"]["scores"], plan["naive"]["scores"]
    from tapeplan.robot.search import SCORE_RESOLUTION, SCORE_SENSE

    for key, sense in SCORE_SENSE.items():
        assert sense * (chosen[key] - naive[key]) >= -SCORE_RESOLUTION[key], key
    assert chosen["overall"] > naive["overall"]


# The same plan with two workers as with one: robustness/test_determinism.py (every output of
# startpose, byte for byte) and test_workers.py (a STEP part).


def test_infeasible_cell_exits_3_with_the_reasons(planned, tmp_path, capsys):
    """The part mounted upside down: the path faces the flange ('behind the flange')."""
    out, name = planned
    cell = yaml.safe_load(DEFAULT_CELL.read_text())
    cell["mount"]["rpy"] = [180, 0, 0]
    (tmp_path / "cell.yaml").write_text(yaml.safe_dump(cell))
    code, stdout, err = _cli(capsys, "startpose", out / f"{name}.path.json", "--cell", tmp_path / "cell.yaml",
                             "--out", tmp_path / "o", *GRID)
    assert code == 3
    errors = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "no feasible start pose among" in errors[0] and "×" in errors[0]
    # the mount check said why first (issue 14, point 4), and the advice names the mount that fixes it
    warnings = [ln for ln in err.splitlines() if ln.startswith("warning: ")]
    # turned half a turn about x, the start normal n points arccos(−n_z) from +z
    n = json.loads((out / f"{name}.path.json").read_text())["start"]["normal"]
    angle = np.degrees(np.arccos(-n[2] / np.linalg.norm(n)))
    assert len(warnings) == 1 and f"start normal points {angle:.0f}° away" in warnings[0]
    assert len(err.splitlines()) == 2
    assert "it faces along the axis and gives" in errors[0]
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("*"))


def test_changed_mesh_is_refused(planned, tmp_path, capsys):
    out, name = planned
    manifest = json.loads((out / f"{name}.path.json").read_text())
    manifest["object"]["sha256"] = "0" * 64
    (tmp_path / "m.path.json").write_text(json.dumps(manifest))
    shutil.copy(out / "dome.stl", tmp_path / "dome.stl")
    code, _, err = _cli(capsys, "startpose", tmp_path / "m.path.json", "--out", tmp_path / "o")
    assert code == 2 and "sha256 mismatch" in err


# The demo tape (dome-mixed) is tests/test_inputs.py's demo test (on the default grid).
@pytest.mark.parametrize("tape", sorted(p.name for p in (ROOT / "tapes").glob("*.yaml") if p.name != "dome-mixed.yaml"))
def test_every_example_tape_gets_a_plan_at_least_as_good_as_the_naive_start(tape, tmp_path, request):
    """Acceptance 2: a plan for every part of every example tape; the chosen start is at least
    as good as the naive single-IK start on every score and better overall (or the naive one
    is infeasible).  And (issue 5) every part passes the closed-loop check — where the roll
    rests nowhere beside the tape, as map reports for every example.

    On the coarse grid (planning.GRID): the property holds on any grid, since the naive start is
    one of its candidates; the default grid's search is the demo's (tests/test_inputs.py).
    dome-straight is the session's shared plan (conftest.dome_straight_planned: the same grid,
    one worker), so map and startpose only read it back (their outputs are up to date)."""
    from tapeplan.verbs.map import run_map
    from tapeplan.verbs.simulate import run_simulate
    from tapeplan.verbs.startpose import run_startpose

    if tape == "dome-straight.yaml":
        where = request.getfixturevalue("dome_straight_planned")
        mapped = run_map(where / "t.yaml", out_dir=where)
        assert mapped["skipped"]
    else:
        where = tmp_path
        mapped = run_map(ROOT / "tapes" / tape, out_dir=where)
    assert mapped["roll_reach"]["ok"], mapped["roll_reach"]
    name = next(where.glob("*.path.json"))
    summary = run_startpose(name, out_dir=where, grid=coarse_grid(), workers=1)
    assert summary["skipped"] == (where != tmp_path)
    assert_at_least_as_good_as_naive(summary)
    for part in summary["parts"]:  # (the realistic plant's verdicts per part: docs/accuracy.md)
        sim = run_simulate(Path(part["plan_dir"]), out_dir=tmp_path / part["part"], ideal=True)
        assert sim["passed"], (part["part"], sim["failed"])


def test_rejections_group_by_their_kind_and_are_advised_by_their_cause():
    """The causes come with each rejection (robot/rejections.Cause), not from its words: the
    same kind at other places groups as one; A7 at the start is advised the turn on the mount,
    another joint not; no approach free of collisions the changes of a collision."""
    from tapeplan.robot.rejections import Cause, rank_rejections
    from tapeplan.robot.search import Candidate, CandidateResult, Shortfall

    def rejected(i, cause, kind, reason, amount, progress=0.0):
        return CandidateResult(Candidate(i, 0.0, (1, 1, 1), 0.0, 0.0), reason=reason,
                               shortfall=Shortfall("m", amount, "rad", progress, cause, kind))

    results = [CandidateResult(Candidate(0, 0.0, (1, 1, 1), 0.0, 0.0), scores=None),  # feasible
               rejected(1, Cause.A7_AT_START, "A7 outside its limits minus the margin",
                        "A7 outside its limits minus the margin at the start", 0.2),
               rejected(2, Cause.A7_AT_START, "A7 outside its limits minus the margin",
                        "A7 outside its limits minus the margin at the start", 0.1),
               rejected(3, Cause.LIMIT_AT_START, "A2 outside its limits minus the margin",
                        "A2 outside its limits minus the margin at the start", 0.3),
               rejected(4, Cause.NO_APPROACH, "rejected when planned in time: no collision-free motion from the "
                        "home pose", "rejected when planned in time: no collision-free motion from the home pose",
                        None)]
    a7, a2, approach = rank_rejections(results)
    assert (a7.kind, a7.count, a7.closest, a7.closest_candidate) == ("A7 outside its limits minus the margin", 2,
                                                                      0.1, 2)
    assert a7.cause is Cause.A7_AT_START and a7.hint == ("turn", "roll")
    assert a2.hint == ("roll", "tilt", "move") and approach.hint == ("tilt", "roll", "turn")

"""tapeplan export of a part program: the three-tape plate program (tests/conftest.py, planned
once per session) exported once for the module and read back with rosbags' AnyReader, pinocchio
for the URDF; its bad inputs (an edited file, an incomplete program)."""

import json
import shutil

import numpy as np
import pytest
import yaml

from tapeplan.cli import main
from tapeplan.formats.files import read_csv_columns

pytest.importorskip("mcap_ros2")
pytest.importorskip("rosbags")

TRAJECTORY_TOPIC = "/lbr/joint_trajectory_controller/joint_trajectory"


@pytest.fixture(scope="module")
def exported(plate_program_planned, tmp_path_factory):
    where, _, _ = plate_program_planned
    out = tmp_path_factory.mktemp("export-program") / "ros"
    assert main(["export", str(where / "out"), "--out", str(out)]) == 0
    return where / "out", out, json.loads((out / "panel.export.json").read_text())


@pytest.fixture(scope="module")
def bag(exported):
    """topic → [(log time ns, message)], deserialised by rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    topics = {}
    with AnyReader([exported[1] / "panel.mcap"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, log_ns, raw in reader.messages():
            topics.setdefault(conn.topic, []).append((log_ns, reader.deserialize(raw, conn.msgtype)))
    return topics


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _q(cols: dict, prefix: str = "q", n: int = 7) -> np.ndarray:
    return np.column_stack([cols[f"{prefix}{i}"] for i in range(1, n + 1)])


def test_joint_states_are_the_program_joints_every_1_ms(exported, bag):
    program_dir, _, manifest = exported
    joints = read_csv_columns(program_dir / "program.joints.csv")
    states = bag["/joint_states"]
    stamps = np.array([_stamp(m) for _, m in states])
    assert stamps[0] == 0 and np.all(np.diff(stamps) > 0)
    assert len(states) == len(joints["t"]) and np.abs(stamps * 1e-9 - joints["t"]).max() < 1e-9
    assert np.abs(np.array([m.position for _, m in states]) - _q(joints)).max() < 1e-9
    # q̇ too, but at the seams: there the bag takes the later segment's first sample (a transfer
    # starts at rest), program.joints.csv the earlier one's last (a plan ends within 1e-4 rad/s of rest)
    seams = np.rint(np.array([s["from_s"] for s in
                              json.loads((program_dir / "program.json").read_text())["timeline"][1:]]) / 1e-3).astype(int)
    off = np.abs(np.array([m.velocity for _, m in states]) - _q(joints, "dq")).max(axis=1)
    assert off[np.setdiff1d(np.arange(len(off)), seams)].max() < 1e-9 and off[seams].max() < 1e-4
    # the segments are program.json's timeline, on the same clock
    timeline = json.loads((program_dir / "program.json").read_text())["timeline"]
    assert [s["name"] for s in manifest["segments"]] == ["approach"] + [s["label"] for s in timeline[1:]]
    assert [s["start_s"] for s in manifest["segments"]] == pytest.approx([s["from_s"] for s in timeline], abs=1e-9)
    assert max(manifest["joint_gaps_rad"]) < 1e-9


def test_every_transfer_is_a_joint_trajectory_with_its_goal(exported, bag):
    """The approach and every transfer (the last one home) as JointTrajectory, sent at its
    segment's start; its points are the transfer CSV's (cubic Hermite within the tolerance)."""
    from scipy.interpolate import CubicHermiteSpline

    program_dir, out, manifest = exported
    doc = json.loads((program_dir / "program.json").read_text())
    sent = bag[TRAJECTORY_TOPIC]
    starts = {s["name"]: s["start_s"] for s in manifest["segments"]}
    names = ["approach"] + [f"{m['from']}--{m['to']}" for m in doc["transfers"]]
    assert [round(ns * 1e-9, 6) for ns, _ in sent] == [round(starts[n], 6) for n in names]
    assert names[-1].endswith("--home")
    for (_, msg), name, m in zip(sent[1:], names[1:], doc["transfers"]):
        csv = read_csv_columns(program_dir / m["file"])
        t = np.r_[0.0, [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]]
        q = np.vstack([_q(csv)[0], [p.positions for p in msg.points]])
        dq = np.vstack([_q(csv, "dq")[0], [p.velocities for p in msg.points]])
        assert t[-1] == pytest.approx(m["duration_s"], abs=1e-6)
        dev = np.abs(CubicHermiteSpline(t, q, dq)(csv["t"]) - _q(csv)).max()
        assert dev <= 1e-5 + 1e-9
        goal = yaml.safe_load((out / f"panel.{name}.goal.yaml").read_text())
        assert len(goal["trajectory"]["points"]) == len(msg.points)


def test_every_application_labelled_in_its_part_frame(exported, bag):
    """ξ^d of each application is its plan's trajectory.csv (SI), labelled with the plan; its
    contact frames are in part_LABEL, which the URDF places at the plan's mount."""
    import pinocchio as pin

    program_dir, out, manifest = exported
    xi, frames = bag["/tapeplan/desired_path_coordinates"], bag["/tapeplan/contact_frame"]
    starts = {s["name"]: s["start_s"] for s in manifest["segments"]}
    model = pin.buildModelFromUrdf(str(out / "panel.urdf"))
    data = model.createData()
    for plan in manifest["plans"]:
        label = plan["label"]
        mine = np.array([m.data for _, m in xi if m.layout.dim[0].label.endswith(f" {label}")])
        traj = read_csv_columns(program_dir / plan["plan"] / "trajectory.csv")
        k = np.rint(mine[:, 0] / traj["t"][1]).astype(int)
        assert np.allclose(traj["t"][k], mine[:, 0], atol=1e-9) and len(mine) == int(round(traj["t"][-1] / 1e-3)) + 1
        assert np.abs(mine[:, 2:5] - _q(traj, "xi", 6)[k][:, :3] * 1e-3).max() < 1e-12
        times = [ns for ns, m in xi if m.layout.dim[0].label.endswith(f" {label}")]
        assert times[0] == pytest.approx(starts[label] * 1e9, abs=1)
        assert sum(m.header.frame_id == plan["part_frame"] for _, m in frames) == len(mine)
        # part_LABEL in the flange: the plan's mount angle about the flange's z
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        part = data.oMf[model.getFrameId(plan["part_frame"])]
        assert np.allclose(part.homogeneous, data.oMf[model.getFrameId("part")].homogeneous, atol=1e-12) == \
            (plan["label"] not in manifest["remount"])
    assert sum(len(p["label"]) > 0 for p in manifest["plans"]) == 3 and manifest["remount"] == []


def test_joint_states_within_the_limits(exported, bag):
    """Velocities within the URDF's limits, accelerations (central differences) within those the
    transfers were planned to, with 2 % for the differences across toppra's switching instants."""
    import pinocchio as pin

    from tapeplan.robot.model import ACCELERATION_LIMIT

    _, out, _ = exported
    model = pin.buildModelFromUrdf(str(out / "panel.urdf"))
    q = np.array([m.position for _, m in bag["/joint_states"]])
    dq = np.array([m.velocity for _, m in bag["/joint_states"]])
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    # toppra's solver tolerance: the approach's peak is 1 + 2e-8 times A6's limit
    assert np.all(np.abs(dq) <= model.velocityLimit * (1 + 1e-7))
    assert np.all(np.abs(np.gradient(dq, 1e-3, axis=0)) <= ACCELERATION_LIMIT * 1.02)


def test_a_rerun_skips_and_writes_the_same_bytes(exported, capsys):
    program_dir, out, _ = exported
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert main(["export", str(program_dir), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["skipped"] is True
    assert main(["export", str(program_dir), "--out", str(out), "--force"]) == 0
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


@pytest.mark.parametrize("edit", ["transfers/edge-a--cover.csv", "tapes/cover/cover.plan/joints.csv"])
def test_an_edited_program_file_exits_2_naming_it(exported, tmp_path, capsys, edit):
    program_dir, _, _ = exported
    copy = tmp_path / "edited"
    shutil.copytree(program_dir, copy)
    target = copy / edit
    text = target.read_text()
    target.write_text(text[:-2] + ("1" if text[-2] != "1" else "2") + "\n")  # the last digit
    out = tmp_path / "out"
    assert main(["export", str(copy), "--out", str(out)]) == 2
    line = _one_error_line(capsys)
    assert edit.split("/")[-1] in line and "sha256" in line and not out.exists()


def test_an_incomplete_program_exits_3_naming_the_failed_tape(plate_program_planned, tmp_path, capsys):
    """A program with a tape that cannot be mapped (off the plate's rim) is written but not
    exported: exit 3 naming the tape, nothing written."""
    where, program, _ = plate_program_planned
    doc = yaml.safe_load(program.read_text())
    doc["tapes"].append({"name": "over-rim", "width": 20, "path": {"segments": [{"line": 150}]},
                         "placement": {"start": [20, 0, 10], "direction": [1, 0, 0]}})
    path = where / "incomplete.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    shutil.copytree(where / "out", tmp_path / "program")
    assert main(["program", str(path), "--out", str(tmp_path / "program")]) == 3
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["export", str(tmp_path / "program"), "--out", str(out)]) == 3
    line = _one_error_line(capsys)
    assert "over-rim" in line and "incomplete" in line and not out.exists()

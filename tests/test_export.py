"""tapeplan export, read back by the clients robot people run: rosbags' AnyReader and
mcap-ros2-support's reader for the bag, pinocchio and trimesh for the URDF and its mesh, PyYAML
for the action goal, scipy's spline for the SplineJP points.  One dome-straight plan on the coarse
grid, exported once for the module."""

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from planning import ROOT
from tapeplan.cli import main

pytest.importorskip("mcap_ros2")
pytest.importorskip("rosbags")

LBR_JOINTS = [f"lbr_A{i}" for i in range(1, 8)]


def _csv(path: Path) -> dict:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    names = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {n: rows[:, i] for i, n in enumerate(names)}


def _joints(cols: dict, prefix: str = "q") -> np.ndarray:
    return np.column_stack([cols[f"{prefix}{i}"] for i in range(1, 8)])


def _cubic(t):
    """A closed-form joint motion: q = a + b t + c t² + d t³ per joint (rad), and q̇."""
    a, b, c, d = (np.linspace(-1, 1, 7) * k for k in (0.3, 0.5, -0.2, 0.05))
    return a + b * t[:, None] + c * t[:, None] ** 2 + d * t[:, None] ** 3, b + 2 * c * t[:, None] + 3 * d * t[:, None] ** 2


def test_resampling_is_exact_at_plan_samples_and_cubic_between():
    """Segments sampled every 3 ms (one with a repeated instant, like an approach through a via
    pose): at 1 ms, the plan's own samples where the instants coincide, and between them the cubic
    Hermite interpolant — exact for a cubic motion, so the closed form is the reference."""
    from tapeplan.robot.playback import motion_segment, resample, timeline

    t1 = np.r_[np.arange(0, 0.3001, 0.003), 0.3]  # 0.3 twice: the repeat is dropped
    q1, dq1 = _cubic(t1)
    first = motion_segment("approach", "position", t1, q1, dq1)
    assert len(first.t) == len(t1) - 1
    t2 = np.arange(0, 0.2001, 0.003)
    q2, dq2 = _cubic(t2 + 0.3)  # the motion goes on from where the first ends
    line = timeline([first, motion_segment("application", "application", t2, q2, dq2)])
    r = resample(line, 1e-3)
    assert len(r.t) == int(round(line.duration_s / 1e-3)) + 1
    want, dwant = _cubic(r.t)
    assert np.abs(r.q - want).max() < 1e-12 and np.abs(r.dq - dwant).max() < 1e-12
    assert np.array_equal(r.exact, np.isclose(np.mod(r.t + 1e-9, 0.003), 1e-9, atol=2e-9))
    assert r.segment[r.t >= 0.3 - 1e-9].min() == 1 and r.segment[r.t < 0.3 - 1e-9].max() == 0


@pytest.mark.parametrize("hermite", [False, True])
def test_thinning_keeps_the_stated_deviation(hermite):
    """Thinned points of a smooth motion: the interpolant through them, rebuilt with scipy, strays
    from every sample by the stated largest deviation, within the tolerance, with far fewer points."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    from tapeplan.robot.playback import thin

    t = np.arange(0, 4.0001, 1e-3)
    q = np.column_stack([np.sin((k + 1) * t) * 0.5 for k in range(7)])
    dq = np.column_stack([np.cos((k + 1) * t) * 0.5 * (k + 1) for k in range(7)])
    th = thin(t, q, 1e-5, 1000, dq=dq if hermite else None)
    i = th.index
    rebuilt = CubicHermiteSpline(t[i], q[i], dq[i], axis=0)(t) if hermite else CubicSpline(t[i], q[i], axis=0)(t)
    deviation = np.abs(rebuilt - q).max()
    assert deviation == pytest.approx(th.max_deviation_rad, rel=1e-9) and deviation <= 1e-5
    assert i[0] == 0 and i[-1] == len(t) - 1 and len(i) < len(t) / 10


@pytest.fixture(scope="module")
def exported(dome_straight_planned):
    work = dome_straight_planned  # (tests/conftest.py: this module's copy)
    out = work / "ros"
    assert main(["export", str(work / "t.plan"), "--out", str(out)]) == 0
    return work, out


@pytest.fixture(scope="module")
def summary(exported):
    work, out = exported
    return json.loads((out / "t.export.json").read_text())


@pytest.fixture(scope="module")
def bag(exported):
    """Every message of the bag, deserialised by rosbags: topic → [(log time ns, message)]."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    _, out = exported
    topics, types = {}, {}
    with AnyReader([out / "t.mcap"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
        for conn, log_ns, raw in reader.messages():
            topics.setdefault(conn.topic, []).append((log_ns, reader.deserialize(raw, conn.msgtype)))
    return types, topics


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_bag_topics_types_and_stamps(bag, summary):
    types, topics = bag
    assert types == {"/lbr/joint_trajectory_controller/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
                     "/joint_states": "sensor_msgs/msg/JointState",
                     "/tapeplan/desired_path_coordinates": "std_msgs/msg/Float64MultiArray",
                     "/tapeplan/contact_frame": "geometry_msgs/msg/PoseStamped"}
    states = topics["/joint_states"]
    stamps = np.array([_stamp(m) for _, m in states])
    assert stamps[0] == 0 and np.all(np.diff(stamps) > 0)
    assert np.array_equal(np.diff(stamps), np.full(len(stamps) - 1, 1_000_000))  # every 1 ms
    assert np.array_equal(stamps, [ns for ns, _ in states])
    assert all(list(m.name) == LBR_JOINTS for _, m in states)
    frames = topics["/tapeplan/contact_frame"]
    assert np.all(np.diff([_stamp(m) for _, m in frames]) > 0)
    assert all(m.header.frame_id == "part" for _, m in frames)
    xi_times = np.array([ns for ns, _ in topics["/tapeplan/desired_path_coordinates"]])
    assert np.all(np.diff(xi_times) > 0)
    for _, m in topics["/lbr/joint_trajectory_controller/joint_trajectory"]:
        assert list(m.joint_names) == LBR_JOINTS
        t = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in m.points]
        assert t[0] > 0 and np.all(np.diff(t) > 0)
    assert summary["bag"]["messages"] == {k: len(v) for k, v in topics.items()}


def test_joint_states_are_the_plan(exported, bag, summary):
    """At every sample the plan has, the bag's JointState is the plan's to 1e-9 rad: approach.csv
    from t = 0, joints.csv from the approach's end (its first sample wins the shared instant)."""
    work, _ = exported
    states = bag[1]["/joint_states"]
    q = np.array([m.position for _, m in states])
    approach, joints = _csv(work / "t.plan" / "approach.csv"), _csv(work / "t.plan" / "joints.csv")
    t_app = approach["t"][-1]
    for plan_t, plan_q in ((approach["t"][:-1], _joints(approach)[:-1]), (t_app + joints["t"], _joints(joints))):
        k = np.rint(plan_t / 1e-3).astype(int)
        assert np.allclose(k * 1e-3, plan_t, atol=1e-9, rtol=0)  # both at 1 ms: all coincide
        assert np.abs(q[k] - plan_q).max() < 1e-9
    assert summary["segments"][1]["start_s"] == pytest.approx(t_app, abs=1e-12)
    # the return ends at the cell's home pose, at rest
    home = json.loads((work / "t.plan" / "plan.json").read_text())["approach"]["home_rad"]
    assert np.abs(q[-1] - home).max() < 1e-9
    assert np.abs(states[-1][1].velocity).max() < 1e-9


def test_joint_states_within_the_limits(exported, bag):
    """Velocities within the exported URDF's limits; accelerations (central differences of the
    velocities) within the limits the plan was made to (robot/model.ACCELERATION_LIMIT; a URDF
    has none), with 2 % for the differences across toppra's switching instants."""
    import pinocchio as pin

    from tapeplan.robot.model import ACCELERATION_LIMIT

    _, out = exported
    model = pin.buildModelFromUrdf(str(out / "t.urdf"))
    states = bag[1]["/joint_states"]
    dq = np.array([m.velocity for _, m in states])
    assert np.all(np.abs(dq) <= model.velocityLimit * (1 + 1e-9))
    q = np.array([m.position for _, m in states])
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    ddq = np.gradient(dq, 1e-3, axis=0)
    assert np.all(np.abs(ddq) <= ACCELERATION_LIMIT * 1.02)


def test_desired_path_coordinates_and_contact_frame(exported, bag):
    """ξ^d every 1 ms is trajectory.csv's rows in SI (every 8th at Ts = 125 µs); C(p*) at the
    application's start sits on the path's first point (path.csv) with orthonormal axes."""
    from scipy.spatial.transform import Rotation

    work, _ = exported
    topics = bag[1]
    xi = topics["/tapeplan/desired_path_coordinates"]
    m0 = xi[0][1]
    assert [d.label for d in m0.layout.dim] == ["t_phase_xi1-6_dxi1-6_ddxi1-6"] and m0.layout.dim[0].size == 20
    data = np.array([m.data for _, m in xi])
    traj = _csv(work / "t.plan" / "trajectory.csv")
    k = np.rint(data[:, 0] / traj["t"][1]).astype(int)
    assert np.allclose(traj["t"][k], data[:, 0], atol=1e-9)
    scale = np.array([1e-3, 1e-3, 1e-3, 1, 1, 1])
    for j, pre in enumerate(("xi", "dxi", "ddxi")):
        plan = np.column_stack([traj[f"{pre}{i}"] for i in range(1, 7)])[k] * scale
        assert np.abs(data[:, 2 + 6 * j:8 + 6 * j] - plan).max() <= 1e-9 * max(1.0, np.abs(plan).max())
    assert np.array_equal(data[:, 1], traj["phase"][k])
    path = _csv(work / "t.path.csv")
    p0 = np.array([path["x"][0], path["y"][0], path["z"][0]]) / 1000
    start = topics["/tapeplan/contact_frame"][0][1].pose
    assert np.abs(np.array([start.position.x, start.position.y, start.position.z]) - p0).max() < 1e-6
    quat = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
                     for _, m in topics["/tapeplan/contact_frame"]])
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    n0 = np.array([path["nx"][0], path["ny"][0], path["nz"][0]])
    e3 = Rotation.from_quat(quat[0]).as_matrix()[:, 2]
    assert abs(abs(e3 @ n0) - 1.0) < 1e-3  # e3 is the surface normal (up to its sense)


def test_mcap_ros2_reader_reads_the_same(exported, bag):
    from mcap_ros2.reader import read_ros2_messages

    _, out = exported
    counts, first = {}, {}
    for m in read_ros2_messages(str(out / "t.mcap")):
        counts[m.channel.topic] = counts.get(m.channel.topic, 0) + 1
        first.setdefault(m.channel.topic, m.ros_msg)
    assert counts == {k: len(v) for k, v in bag[1].items()}
    assert list(first["/joint_states"].position) == list(bag[1]["/joint_states"][0][1].position)
    assert first["/lbr/joint_trajectory_controller/joint_trajectory"].joint_names == LBR_JOINTS
    from mcap.reader import make_reader

    with open(out / "t.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert "m, rad, s" in meta["tapeplan"]["units"] and meta["tapeplan"]["part_frame"] == "part"


def test_goal_yaml_is_the_approach(exported, summary):
    """The goal parses, names the joints, and its points with the start, interpolated as the
    controller does (cubic Hermite of positions and velocities), stay within the stated deviation
    of approach.csv and end at the start pose."""
    from scipy.interpolate import CubicHermiteSpline

    work, out = exported
    goal = yaml.safe_load((out / "t.goal.yaml").read_text())
    traj = goal["trajectory"]
    assert traj["joint_names"] == LBR_JOINTS
    t = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in traj["points"]])
    q = np.array([p["positions"] for p in traj["points"]])
    dq = np.array([p["velocities"] for p in traj["points"]])
    approach = _csv(work / "t.plan" / "approach.csv")
    qa, dqa = _joints(approach), _joints(approach, "dq")
    assert t[0] > 0 and np.all(np.diff(t) > 0) and t[-1] == pytest.approx(approach["t"][-1], abs=1e-9)
    assert np.abs(q[-1] - qa[-1]).max() < 1e-9
    spline = CubicHermiteSpline(np.r_[0.0, t], np.vstack([qa[0], q]), np.vstack([dqa[0], dq]), axis=0)
    deviation = np.abs(spline(approach["t"]) - qa).max()
    stated = summary["trajectories"][0]
    assert stated["segment"] == "approach" and stated["points"] == len(t)
    assert deviation <= stated["max_deviation_rad"] * (1 + 1e-6) + 1e-11
    assert deviation <= stated["tolerance_rad"]
    ret = yaml.safe_load((out / "t.return.goal.yaml").read_text())["trajectory"]["points"]
    home = json.loads((work / "t.plan" / "plan.json").read_text())["approach"]["home_rad"]
    assert np.abs(np.array(ret[-1]["positions"]) - home).max() < 1e-9


def test_splinejp_deviation_as_stated(exported, bag, summary):
    """The not-a-knot cubic spline through the points (in their times) stays within the stated
    largest deviation of the bag's 1 ms joint states, which is the header's and the summary's."""
    from scipy.interpolate import CubicSpline

    _, out = exported
    text = (out / "t.splinejp.csv").read_text()
    cols = _csv(out / "t.splinejp.csv")
    states = bag[1]["/joint_states"]
    t = np.array([_stamp(m) for _, m in states]) * 1e-9
    q = np.array([m.position for _, m in states])
    deviation = np.abs(CubicSpline(cols["t"], _joints(cols), axis=0)(t) - q).max()
    stated = summary["splinejp"]
    assert stated["points"] == len(cols["t"]) < len(t) / 20
    assert deviation == pytest.approx(stated["max_deviation_rad"], rel=1e-4)
    assert deviation <= stated["tolerance_rad"]
    assert f"{stated['max_deviation_rad']:.3g} rad" in text.splitlines()[0]
    assert "units:" in text.splitlines()[0]


def test_urdf_robot_matches_and_part_touches_the_roll(exported, summary):
    """The exported URDF in pinocchio: its arm is tapeplan/data/iiwa14.urdf's to 1e-9 m at random
    joint angles; at the application's start (joints.csv, phase 2) the path's first point of the
    part's exported mesh lies on the mesh and ξ3 from the roll's axis, ξ2 along it (0.01 mm)."""
    import pinocchio as pin
    import trimesh

    work, out = exported
    model = pin.buildModelFromUrdf(str(out / "t.urdf"))
    ref = pin.buildModelFromUrdf(str(ROOT / "tapeplan" / "data" / "iiwa14.urdf"))
    data, rdata = model.createData(), ref.createData()
    assert [model.names[i] for i in range(1, model.njoints)] == LBR_JOINTS
    pairs = [(f"link_{i}", f"lbr_link_{i}") for i in range(8)] + [("flange", "lbr_link_ee")]
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(ref.lowerPositionLimit, ref.upperPositionLimit)
        pin.framesForwardKinematics(ref, rdata, q)
        pin.framesForwardKinematics(model, data, q)
        for a, b in pairs:
            assert np.abs(rdata.oMf[ref.getFrameId(a)].homogeneous
                          - data.oMf[model.getFrameId(b)].homogeneous).max() < 1e-9
    joints = _csv(work / "t.plan" / "joints.csv")
    i = int(np.flatnonzero(joints["phase"] == 2)[0])
    pin.framesForwardKinematics(model, data, _joints(joints)[i])
    path = _csv(work / "t.path.csv")
    p0 = np.array([path["x"][0], path["y"][0], path["z"][0]]) / 1000
    mesh_el = ET.parse(out / "t.urdf").getroot().find("link[@name='part']/collision/geometry/mesh")
    part = trimesh.load(out / mesh_el.get("filename"), force="mesh")
    assert abs(trimesh.proximity.closest_point(part, p0[None])[1][0]) < 1e-5
    P = data.oMf[model.getFrameId("part")].act(p0)
    roll = data.oMf[model.getFrameId("roll")]
    d = P - roll.translation
    axis = roll.rotation[:, 2]
    radial, axial = np.linalg.norm(d - (d @ axis) * axis), d @ axis
    assert radial * 1000 == pytest.approx(joints["xi3"][i], abs=0.01)
    assert abs(axial * 1000) == pytest.approx(abs(joints["xi2"][i]), abs=0.01)
    radius = float(ET.parse(out / "t.urdf").getroot().find("link[@name='roll']/visual/geometry/cylinder").get("radius"))
    assert radial < radius  # pressed into the compliant layer


def test_srdf_disables_every_adjacent_pair(exported):
    _, out = exported
    urdf = ET.parse(out / "t.urdf").getroot()
    srdf = ET.parse(out / "t.srdf").getroot()
    disabled = {frozenset((d.get("link1"), d.get("link2"))): d.get("reason") for d in srdf.iter("disable_collisions")}
    shaped = {link.get("name") for link in urdf.iter("link") if link.find("collision") is not None}
    for joint in urdf.iter("joint"):
        pair = frozenset((joint.find("parent").get("link"), joint.find("child").get("link")))
        if pair <= shaped:
            assert disabled.get(pair) == "Adjacent", pair
    assert srdf.find("group/chain").get("tip_link") == "lbr_link_ee"


def test_identical_bytes_and_skip(exported, capsys):
    work, out = exported
    again = work / "again"
    assert main(["export", str(work / "t.plan"), "--out", str(again), "--joints", "lbr"]) == 0
    for f in ("t.mcap", "t.goal.yaml", "t.return.goal.yaml", "t.urdf", "t.srdf", "t.splinejp.csv",
              "meshes/t.part.stl", "t.export.json"):
        assert (again / f).read_bytes() == (out / f).read_bytes(), f
    capsys.readouterr()
    assert main(["export", str(work / "t.plan"), "--out", str(again), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["skipped"] is True


def test_other_presets_name_the_joints(exported, capsys):
    from mcap_ros2.reader import read_ros2_messages

    work, _ = exported
    out = work / "kuka"
    assert main(["export", str(work / "t.plan"), "--out", str(out), "--joints", "kuka", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["joints"] == [f"joint_{i}" for i in range(1, 8)]
    first = next(m for m in read_ros2_messages(str(out / "t.mcap"), topics=["/joint_states"]))
    assert list(first.ros_msg.name) == s["joints"]
    assert "/joint_trajectory_controller/joint_trajectory" in s["bag"]["messages"]


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    return err[0]


def test_unknown_preset(exported, capsys):
    work, _ = exported
    out = work / "bad-preset"
    assert main(["export", str(work / "t.plan"), "--out", str(out), "--joints", "ur5"]) == 2
    assert "--joints" in _one_error_line(capsys) and not out.exists()


def test_edited_plan_file(exported, capsys):
    work, _ = exported
    edited = work / "edited.plan"
    shutil.copytree(work / "t.plan", edited)
    lines = (edited / "joints.csv").read_text().splitlines(keepends=True)
    last = lines[3][-2]
    lines[3] = lines[3][:-2] + ("2" if last == "1" else "1") + "\n"  # xi3's last digit
    (edited / "joints.csv").write_text("".join(lines))
    out = work / "edited-out"
    assert main(["export", str(edited), "--out", str(out)]) == 2
    line = _one_error_line(capsys)
    assert "joints.csv" in line and "sha256" in line and not out.exists()


def test_output_directory_not_writable(exported, capsys):
    work, _ = exported
    blocker = work / "a-file"
    blocker.write_text("not a directory\n")
    assert main(["export", str(work / "t.plan"), "--out", str(blocker / "out")]) == 2
    assert str(blocker) in _one_error_line(capsys)
    assert blocker.read_text() == "not a directory\n"

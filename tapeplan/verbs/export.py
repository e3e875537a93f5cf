"""``tapeplan export``: a plan directory as files the iiwa's robot software reads — a ROS 2 bag
(NAME.mcap), FollowJointTrajectory goals (NAME.goal.yaml, NAME.return.goal.yaml), the cell as
URDF and SRDF with the part's mesh (NAME.urdf, NAME.srdf, meshes/NAME.part.stl), Sunrise SplineJP
points (NAME.splinejp.csv) and the manifest NAME.export.json.

``export_motion`` does the work over records: a list of robot/playback.MotionSegment (with the
desired path coordinates of each application) in, the files out.  A program of several tapes
calls it with its segments (approach, application, transfer, application, …, return) and the
applications' path tables and trajectories in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION
from tapeplan.errors import GeometryError, InputError
from tapeplan.formats.files import AtomicOutputs, check_writable, read_csv_columns, read_json_document, write_json
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import resolve_mesh
from tapeplan.formats.plan_document import check_plan_files, read_joint_samples, read_plan, read_trajectory
from tapeplan.formats.ros_bag import (CONTACT_FRAME_TOPIC, JOINT_STATES_TOPIC, TYPES, XI_LAYOUT, XI_TOPIC,
                                      Application, TrajectoryPoints, goal_document, ros_libraries, to_ns,
                                      write_bag, write_goal_yaml)
from tapeplan.formats.splinejp import splinejp_comment, write_splinejp
from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
from tapeplan.formats.urdf_cell import cell_srdf, cell_urdf, write_part_stl, write_text
from tapeplan.robot.cell_description import PART, cell_links, plan_frames
from tapeplan.robot.path_coordinates import PathTable, path_table
from tapeplan.robot.playback import (FRI_PERIOD_S, JOINT_PRESETS, JointNaming, MotionSegment, joint_gaps,
                                     motion_segment, resample,
                                     resample_rows, thin, timeline)
from tapeplan.robot.trajectory import DesiredTrajectory

#: Joint trajectory controller points: the cubic Hermite interpolant of their q, q̇ within this of the plan (rad).
TRAJECTORY_TOLERANCE_RAD = 1e-5
#: At most this many points a JointTrajectory (``ros2 action send_goal`` takes the goal as one
#: argument, and Linux caps one argument at 128 KiB).
TRAJECTORY_MAX_POINTS = 400
#: SplineJP points: the cubic spline through them within this of the plan (rad; 1e-4 rad moves
#: the part ≤ 0.1 mm at the iiwa's 1 m reach).
SPLINEJP_TOLERANCE_RAD = 1e-4
SPLINEJP_MAX_POINTS = 2000
#: How late the controller may finish a goal (s): control_msgs' goal_time_tolerance.
GOAL_TIME_TOLERANCE_S = 0.5
#: What an export's files depend on besides its inputs: in its inputs digest.
EXPORT_TOLERANCES = [TRAJECTORY_TOLERANCE_RAD, SPLINEJP_TOLERANCE_RAD, GOAL_TIME_TOLERANCE_S]


@dataclass(frozen=True)
class ApplicationMotion:
    """What an application segment follows: the part's path table (SI) and its desired
    trajectory (trajectory.csv, every Ts); a program's plan ``label`` and the link of its part
    frame ``frame_id`` (None: the single plan's ``part``)."""

    table: PathTable
    desired: DesiredTrajectory
    label: str | None = None
    frame_id: str | None = None


def export_files(name: str) -> dict:
    """The files ``export`` writes for a plan or program NAME, by role (the return's goal added
    per segment by ``export_motion``)."""
    return {"bag": f"{name}.mcap", "goal": f"{name}.goal.yaml", "urdf": f"{name}.urdf", "srdf": f"{name}.srdf",
            "mesh": f"meshes/{name}.part.stl", "splinejp": f"{name}.splinejp.csv", "manifest": f"{name}.export.json"}


def run_export(plan_dir: Path, out_dir: Path, joints: str = "lbr", force: bool = False) -> dict:
    """``tapeplan export``: read and check the plan, add the return home, write the files.  A
    program directory (program.json) goes to verbs/export_program.run_export_program."""
    if (Path(plan_dir) / "program.json").is_file():
        return run_export_program(Path(plan_dir), Path(out_dir), joints, force)
    naming = JOINT_PRESETS.get(joints)
    if naming is None:
        raise InputError(f"--joints: unknown preset {joints!r} (use one of {', '.join(JOINT_PRESETS)})")
    ros_libraries()
    plan_dir, out_dir = Path(plan_dir), Path(out_dir)
    plan = read_plan(plan_dir)
    check_plan_files(plan)
    mesh_file = resolve_mesh(plan.object, plan_dir)
    name = plan.tape_part
    files = export_files(name)
    digest = inputs_digest("tapeplan.export", plan=file_sha256(plan.path), files=plan.files_sha256,
                           object=plan.object.sha256, joints=joints,
                           tolerances=EXPORT_TOLERANCES)
    done = _already_exported(out_dir, files, digest, force)
    if done is not None:
        return done
    t_app, q_app, dq_app = read_joint_samples(plan_dir / "joints.csv")
    t_in, q_in, dq_in = read_joint_samples(plan_dir / "approach.csv")
    desired = read_trajectory(plan_dir / "trajectory.csv", plan.Ts_s)
    mesh = load_mesh(mesh_file, units=plan.object.units, flip_normals=plan.object.flip_normals,
                     step_tolerance_mm=plan.object.step_tolerance_mm)
    back = _return_home(plan, mesh, q_app[-1], float(np.median(np.diff(t_app))))
    segments = [motion_segment("approach", "position", t_in, q_in, dq_in),
                motion_segment("application", "application", t_app, q_app, dq_app),
                motion_segment("return", "position", back.t, back.q, back.dq)]
    links = cell_links(plan.cell, plan.roll_angle_rad, plan.mount_angle_rad, naming, "part")
    doc = export_motion(out_dir, name, naming, segments, [ApplicationMotion(path_table(plan.controller_path), desired)],
                        links, mesh.vertices / 1000.0, mesh.faces, digest,
                        source={"plan": plan_dir.as_posix(), "tape": plan.tape_name, "part": name})
    return _summary(doc, out_dir, sorted([*doc["files"].values(), files["manifest"]]), skipped=False)



def _return_home(plan, mesh, q_end: np.ndarray, rate_s: float):
    """The end of the release → home (robot/plan.return_motion) at joints.csv's rate, collision-
    checked against the cell with the part as planned; GeometryError (exit 3) when it collides."""
    from tapeplan.robot.collision import collision_world
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.plan import return_motion

    robot = load_robot()
    setup = make_setup(robot, plan.cell, plan.roll_angle_rad, plan.mount_angle_rad)
    back = return_motion(collision_world(plan.cell, mesh, setup), robot, q_end, plan.cell.home_q, rate_s)
    if back is None:
        raise GeometryError(f"{plan.path}: the straight joint motion from the end of the release to the cell's home "
                            "pose collides (move home in the cell file, or plan the return yourself)")
    return back


def export_motion(out_dir: Path, name: str, naming: JointNaming, segments: list[MotionSegment],
                  applications: list[ApplicationMotion], links, part_vertices_m: np.ndarray, part_faces: np.ndarray,
                  digest: str, source: dict) -> dict:
    """Write NAME's files (module docstring) for ``segments`` in order, the k-th application
    segment following ``applications[k]``; ``links`` the cell (robot/cell_description.cell_links,
    the part's mesh named "part": ``part_vertices_m``, ``part_faces``).  Returns the manifest."""
    files = export_files(name)
    if len({s.name for s in segments}) != len(segments):
        raise ValueError("segment names must be unique (they name the goal files): transfer1, transfer2, …")
    line = timeline(segments)
    states = resample(line, FRI_PERIOD_S)
    # a position segment of one sample (the arm already where it should go) sends nothing
    position = [k for k, s in enumerate(segments) if s.kind == "position" and len(s.t) > 1]
    trajectories, thinned = [], []
    for k in position:
        s = segments[k]
        th = thin(s.t, s.q, TRAJECTORY_TOLERANCE_RAD, TRAJECTORY_MAX_POINTS, dq=s.dq)
        kept = th.index[1:]  # the first point is the segment's start: where the robot already is
        trajectories.append(TrajectoryPoints(name=s.name, log_ns=int(to_ns(line.start_s[k])), t=s.t[kept] - s.t[0],
                                             q=s.q[kept], dq=s.dq[kept]))
        thinned.append(th)
    app_segments = [k for k, s in enumerate(segments) if s.kind == "application"]
    if len(app_segments) != len(applications):
        raise ValueError("one ApplicationMotion per application segment")
    bag_apps = [_application(line.start_s[k], a) for k, a in zip(app_segments, applications)]
    spline = thin(states.t, states.q, SPLINEJP_TOLERANCE_RAD, SPLINEJP_MAX_POINTS)
    goal_files = {}
    for p in trajectories:
        goal_files[p.name] = files["goal"] if p.name == "approach" else f"{name}.{p.name}.goal.yaml"
    with AtomicOutputs(out_dir) as out:
        counts = write_bag(out.path(files["bag"]), naming.joints, naming.trajectory_topic, trajectories,
                           to_ns(states.t), states.q, states.dq, bag_apps, PART)
        for k, p in zip(position, trajectories):
            write_goal_yaml(out.path(goal_files[p.name]), goal_document(naming.joints, p, GOAL_TIME_TOLERANCE_S),
                            naming.action, f"the {p.name} ({len(p.t)} points)", goal_files[p.name],
                            segments[k].q[0])
        write_part_stl(out.path(out_dir / files["mesh"]), part_vertices_m, part_faces)
        write_text(out.path(files["urdf"]), cell_urdf(naming, links, {"part": files["mesh"]}, name))
        write_text(out.path(files["srdf"]), cell_srdf(naming, links, name))
        write_splinejp(out.path(files["splinejp"]), states.t[spline.index], states.q[spline.index],
                       splinejp_comment(len(spline.index), len(states.t), spline.tolerance_rad,
                                        spline.max_deviation_rad, spline.worst_joint, spline.worst_time_s))
        doc = {"kind": "tapeplan.export", **source, "joints": {"names": list(naming.joints),
                                                               "links": list(naming.links), "flange": naming.flange,
                                                               "source": naming.source},
               "units": {"length": "m", "angle": "rad", "time": "s"},
               "segments": [{"name": s.name, "kind": s.kind, "start_s": float(line.start_s[k]),
                             "duration_s": s.duration_s} for k, s in enumerate(segments)],
               "duration_s": line.duration_s, "joint_gaps_rad": joint_gaps(line),
               "bag": {"topics": {naming.trajectory_topic: TYPES["trajectory"], JOINT_STATES_TOPIC: TYPES["joint_state"],
                                  XI_TOPIC: TYPES["xi"], CONTACT_FRAME_TOPIC: TYPES["frame"]},
                       "messages": counts, "period_s": FRI_PERIOD_S, "xi_layout": XI_LAYOUT,
                       "joint_states_from_plan": int(states.exact.sum()), "joint_states": len(states.t)},
               "trajectories": [{"segment": p.name, "points": len(p.t), "goal": goal_files[p.name],
                                 "tolerance_rad": th.tolerance_rad, "max_deviation_rad": th.max_deviation_rad,
                                 "interpolation": "cubic Hermite of positions and velocities"}
                                for p, th in zip(trajectories, thinned)],
               "action": naming.action,
               "splinejp": {"points": len(spline.index), "samples": len(states.t), "tolerance_rad": spline.tolerance_rad,
                            "max_deviation_rad": spline.max_deviation_rad, "worst_joint": spline.worst_joint,
                            "worst_time_s": spline.worst_time_s,
                            "interpolation": "not-a-knot cubic spline through the points in time"},
               "files": {k: v for k, v in files.items() if k != "manifest"} | {
                   f"goal_{p.name}": goal_files[p.name] for p in trajectories if p.name != "approach"},
               "inputs_sha256": digest}
        write_json(out.path(files["manifest"]), doc)
    return {"format_version": FORMAT_VERSION, **doc}


def _application(start_s: float, app: ApplicationMotion) -> Application:
    """ξ^d every 1 ms (robot/playback.resample_rows) and the desired contact frame C at s(ξ1^d) in O."""
    from scipy.spatial.transform import Rotation

    d = app.desired
    t, rows = resample_rows(d.t, np.column_stack([d.t, d.phase, d.xi, d.dxi, d.ddxi]), FRI_PERIOD_S)
    position, frames = np.empty((len(t), 3)), np.empty((len(t), 3, 3))
    s_of = np.interp(rows[:, 2], app.table.xi1, app.table.s)  # PathTable.s_at_xi1, all rows at once
    for i, s in enumerate(s_of):
        pi, e, *_ = app.table.evaluate(s)
        position[i], frames[i] = pi, e.T  # columns e1, e2, e3: C's axes in O
    return Application(t_ns=to_ns(start_s + t), rows=rows, position=position,
                       quaternion=Rotation.from_matrix(frames).as_quat(), frame_id=app.frame_id, label=app.label)


def _already_exported(out_dir: Path, files: dict, digest: str, force: bool) -> dict | None:
    """The skipped summary when ``out_dir`` holds this export already (its manifest's digest is
    ``digest``) and not ``force``; else None, once ``out_dir`` is known to be writable."""
    done = None if force else up_to_date(out_dir / files["manifest"], digest)
    if done is not None:
        return _summary(done, out_dir, [], skipped=True)
    check_writable(out_dir)
    return None


def _summary(doc: dict, out_dir: Path, written: list[str], skipped: bool) -> dict:
    """The ``--json`` summary, from the manifest (the bag's size read from the file)."""
    bag = Path(out_dir) / doc["files"]["bag"]
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.export", "plan": doc.get("plan", doc.get("program")),
            "out_dir": Path(out_dir).as_posix(), "joints": doc["joints"]["names"], "duration_s": doc["duration_s"],
            "segments": doc["segments"], "bag": {"file": doc["files"]["bag"], "bytes": bag.stat().st_size,
                                                 "messages": doc["bag"]["messages"]},
            "trajectories": doc["trajectories"], "action": doc["action"], "splinejp": doc["splinejp"],
            "joint_gaps_rad": doc["joint_gaps_rad"], "written": written, "skipped": skipped}


#: Two plans' mount angles closer than this (rad) are the same mount.
SAME_MOUNT_RAD = 1e-9


def _plan_label(plan: str) -> str:
    """A plan's label from its directory (tapes/NAME/NAME.part2.plan → NAME.part2), as program.json's timeline."""
    return Path(plan).name[:-len(".plan")]


def read_program_motion(program_dir: Path):
    """program.json, its plans in order (directories relative to ``program_dir``) and its
    transfers' documents, checked: complete (else GeometryError naming the failures), the
    timeline's tape labels those of the ordered plans, every file's sha256 as recorded."""
    path = program_dir / "program.json"
    doc = read_json_document(path, "tapeplan.program", ("name", "order", "tapes", "transfers", "timeline", "failed"),
                             "not a program.json (not JSON)", "not a program.json written by tapeplan program")
    if doc["failed"] or doc.get("cycle_time_s") is None:
        failed = "; ".join(doc["failed"]) or "no motion"
        raise GeometryError(f"{path}: the program is incomplete, not exported ({failed}); fix it and run "
                            "tapeplan program again")
    by_name = {t["name"]: t for t in doc["tapes"]}
    plans = [p for name in doc["order"] for p in by_name[name]["plans"]]
    tape_labels = [s["label"] for s in doc["timeline"] if s["what"] == "tape"]
    if tape_labels != [_plan_label(p) for p in plans]:
        raise InputError(f"{path}: the timeline's tapes {tape_labels} are not the plans of the order {doc['order']}")
    transfers = {}
    for entry in doc["transfers"]:
        csv = program_dir / entry["file"]
        tdoc = read_json_document(csv.with_suffix(".json"), "tapeplan.transfer", ("files", "files_sha256"),
                                  "not a transfer document (not JSON)", "not a transfer document")
        if file_sha256(csv) != tdoc["files_sha256"].get("csv"):
            raise InputError(f"{csv}: changed since the program was made (sha256 mismatch)")
        transfers[f"{entry['from']}--{entry['to']}"] = csv
    return doc, plans, transfers


def run_export_program(program_dir: Path, out_dir: Path, joints: str = "lbr", force: bool = False) -> dict:
    """``tapeplan export PROGRAM_DIR``: read and check the program, write its files (module docstring)."""
    naming = JOINT_PRESETS.get(joints)
    if naming is None:
        raise InputError(f"--joints: unknown preset {joints!r} (use one of {', '.join(JOINT_PRESETS)})")
    ros_libraries()
    doc, plans, transfers = read_program_motion(program_dir)
    documents = [read_plan(program_dir / p) for p in plans]
    for plan in documents:
        check_plan_files(plan)
    first = documents[0]
    mesh_file = resolve_mesh(first.object, first.plan_dir)
    name = doc["name"]
    files = export_files(name)
    digest = inputs_digest("tapeplan.export.program", program=file_sha256(program_dir / "program.json"),
                           plans={p: [file_sha256(d.path), d.files_sha256] for p, d in zip(plans, documents)},
                           transfers={k: file_sha256(v) for k, v in transfers.items()},
                           object=first.object.sha256, joints=joints,
                           tolerances=EXPORT_TOLERANCES)
    done = _already_exported(out_dir, files, digest, force)
    if done is not None:
        return done
    by_label = {_plan_label(p): d for p, d in zip(plans, documents)}
    segments, applications, frames = [], [], []
    for entry in doc["timeline"]:
        label = entry["label"]
        if entry["what"] == "approach":
            segments.append(motion_segment("approach", "position", *read_joint_samples(first.plan_dir / "approach.csv")))
        elif entry["what"] == "tape":
            plan = by_label[label]
            segments.append(motion_segment(label, "application", *read_joint_samples(plan.plan_dir / "joints.csv")))
            part, tool = plan_frames(plan.cell, plan.roll_angle_rad, plan.mount_angle_rad, label)
            frames += [part, tool]
            applications.append(ApplicationMotion(path_table(plan.controller_path),
                                                  read_trajectory(plan.plan_dir / "trajectory.csv", plan.Ts_s),
                                                  label=label, frame_id=part.name))
        elif entry["what"] == "transfer":
            cols = read_csv_columns(transfers[label])
            segments.append(motion_segment(label, "position", cols["t"],
                                           np.column_stack([cols[f"q{i}"] for i in range(1, 8)]),
                                           np.column_stack([cols[f"dq{i}"] for i in range(1, 8)])))
        else:
            raise InputError(f"{program_dir / 'program.json'}: timeline entry {entry['what']!r} is unknown")
    mount = first.mount_angle_rad
    remount = [_plan_label(p) for p, d in zip(plans, documents) if abs(d.mount_angle_rad - mount) > SAME_MOUNT_RAD]
    mesh = load_mesh(mesh_file, units=first.object.units, flip_normals=first.object.flip_normals,
                     step_tolerance_mm=first.object.step_tolerance_mm)
    links = (*cell_links(first.cell, first.roll_angle_rad, mount, naming, "part"), *frames)
    source = {"program": program_dir.as_posix(), "name": name, "tapes": list(doc["order"]),
              "plans": [{"label": _plan_label(p), "plan": p, "part_frame": f.name,
                         "mount_angle_rad": d.mount_angle_rad, "roll_angle_rad": d.roll_angle_rad}
                        for p, d, f in zip(plans, documents, frames[::2])],
              "remount": remount}
    out = export_motion(out_dir, name, naming, segments, applications, links, mesh.vertices / 1000.0, mesh.faces,
                        digest, source=source)
    return _summary(out, out_dir, sorted([*out["files"].values(), files["manifest"]]), skipped=False)

"""The verbs as functions: load inputs, call the stages, write the files, return a summary.

The CLI (:mod:`tapeplan.cli`) only parses options and prints what these return.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION, __version__
from tapeplan.errors import GeometryError, InputError
from tapeplan.geometry.mesh import load_mesh
from tapeplan.formats.documents import (APPROACH_CSV_COMMENT, JOINTS_CSV_COMMENT,
                                        SIM_CSV_COMMENT, TRAJECTORY_CSV_COMMENT,
                                        read_path_manifest, read_plan, read_trajectory,
                                        resolve_object, sim_columns)
from tapeplan.formats.files import AtomicOutputs, write_csv, write_json
from tapeplan.robot.cell import with_mount


# -- tapeplan startpose -------------------------------------------------------------------

#: The chosen plan's joint trajectory must keep the contact frame this close to the plan (m).
PLAN_TRACKING_TOL_M = 1e-4
#: The chosen plan is tested for collisions at every n-th joints.csv sample.
PLAN_COLLISION_EVERY = 10



def _plan_parts(manifest: dict, name: str) -> list[tuple[str, dict, dict | None]]:
    parts = manifest["splitting"]["parts"]
    if len(parts) <= 1:
        return [(name, manifest["controller_path"], parts[0].get("roll_bridging") if parts else None)]
    return [(f"{name}.part{k}", p["controller_path"], p.get("roll_bridging")) for k, p in enumerate(parts, start=1)]


def bridging_warning(bridging: dict | None) -> list[str]:
    """The plan's warning where ``map`` found the roll resting on the part beside the tape."""
    if not bridging or bridging["ok"]:
        return []
    return [f"the roll rests on the part beside the tape, {bridging['max_depth_mm']:.2f} mm deep at p = "
            f"{bridging['at_p_mm']:.0f} mm (limit {bridging['limit_mm']:.2f} mm): the normal force will stray "
            f"beyond its tolerance (check with tapeplan simulate)"]



def rejection_summary(results: list[dict]) -> str:
    """'N× reason, …' over the rejected candidates, most frequent first (positions dropped)."""
    from collections import Counter

    kinds = Counter(r["reason"].split(" at ξ1")[0].split(" at the start")[0] for r in results if not r["feasible"])
    return "; ".join(f"{n}× {k}" for k, n in kinds.most_common())


def run_startpose(path_json: Path, cell_file: Path | None = None, out_dir: Path | None = None,
                  grid=None, workers: int = 1, joints_rate_s: float = 0.001, progress=None,
                  force: bool = False) -> dict:
    """``tapeplan startpose``: search the start pose of each part and write NAME[.partK].plan/.

    Nothing is redone when every part's plan.json records the same inputs (the path
    manifest and the cell by content, the grid and rate; not the workers, which do not
    change the result) and its files are there, unless ``force``."""
    from dataclasses import asdict

    from tapeplan.robot import search as sp
    from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
    from tapeplan.robot.cell import load_cell
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.plan import approach_motion, follow_in_time, payload_model, speed_limits
    from tapeplan.robot.trajectory import desired, kinematic_contact_distance, lateral_spline, phase_plan

    t0 = time.perf_counter()
    path_json = Path(path_json)
    manifest = read_path_manifest(path_json)
    cell = with_mount(load_cell(cell_file), manifest["tape"].get("mount"))
    if not (joints_rate_s > 0 and np.isfinite(joints_rate_s)):
        raise InputError(f"--rate must be a positive number of ms (got {joints_rate_s * 1000})")
    if workers < 1:
        raise InputError(f"--workers must be at least 1 (got {workers})")
    grid = grid or sp.SearchGrid()
    mesh_file = resolve_object(manifest, path_json)
    obj = manifest["object"]
    name = manifest["tape"]["name"]
    out_dir = Path(out_dir) if out_dir is not None else path_json.parent
    manifest_sha = file_sha256(path_json)

    def digest_of(label):
        return inputs_digest("tapeplan.plan", path_manifest=manifest_sha, cell=cell.document, grid=asdict(grid),
                             joints_rate_s=joints_rate_s, part=label)

    parts = _plan_parts(manifest, name)
    done = [None if force else up_to_date(out_dir / f"{label}.plan" / "plan.json", digest_of(label))
            for label, _, _ in parts]
    if all(d is not None for d in done):
        return _startpose_summary(name, [_plan_summary(label, out_dir / f"{label}.plan", d, len(d["candidates"]), {})
                                         for (label, _, _), d in zip(parts, done)], out_dir, skipped=True)
    summaries, writes = [], []
    for label, doc, bridging in parts:
        build_args = (doc, mesh_file.as_posix(), obj.get("units", "mm"), bool(obj.get("flip_normals", False)),
                      cell_file, manifest["tape"].get("mount"))
        ctx = sp.build_context(*build_args)
        t1 = time.perf_counter()
        results = sp.search(ctx, grid, workers, build_args, progress=(lambda d, n, lb=label: progress(f"searching {lb}", d, n))
                            if progress else None)
        t2 = time.perf_counter()
        feasible = [r for r in results if r["feasible"]]
        naive = results[0]
        chosen, motion, joints, setup = None, None, None, None
        robot, table = ctx.robot, ctx.table
        margin = cell.joint_limit_margin_rad
        # The joint motion follows the part where the roll stops it; trajectory.csv holds the
        # impedance's set point (deeper in the roll) for the controller.
        plan = phase_plan(cell.process, float(table.xi1[-1]), contact_xi3_m=kinematic_contact_distance(cell))
        setpoint_plan = phase_plan(cell.process, float(table.xi1[-1]))
        lateral = lateral_spline(table)
        pull = cell.nullspace_stiffness / cell.nullspace_damping
        while True:
            pick = sp.choose([r for r in feasible if r["feasible"]])  # those rejected below drop out
            if pick is None:
                break
            c = pick["candidate"]
            setup = make_setup(robot, cell, c["roll_angle_rad"], c["mount_angle_rad"])
            world = ctx.world(setup)
            jt = follow_in_time(setup, table, plan, lateral, pick["q_start"], pull, joints_rate_s)
            problem = _verify_joint_trajectory(jt, robot, world, margin)
            if problem is None:
                motion = approach_motion(world, setup, table, cell.home_q, pick["q_start"], plan.approach_xi3,
                                         margin, joints_rate_s)
                problem = None if motion is not None else "no collision-free motion from the home pose"
            if problem is None:
                chosen, joints = pick, jt
                break
            pick["feasible"], pick["reason"] = False, f"rejected when planned in time: {problem}"
        if chosen is None:
            raise GeometryError(f"{path_json}: {label}: no feasible start pose among {len(results)} candidates — "
                                f"{rejection_summary(results)}")
        t3 = time.perf_counter()
        payload = payload_model(robot, cell.sensor.mass_kg + cell.sensor.adapter_mass_kg + cell.object_mass_kg,
                                (setup.object_in_flange @ np.append(cell.object_com_m, 1.0))[:3])
        # The cruise only: during the speed ramps the nullspace pull moves q while ξ1 barely
        # does, so q is a function of ξ1 alone only at constant speed.
        b = plan.boundaries
        trav = (joints.t >= b[1] + plan.ramp_time) & (joints.t <= b[2] - plan.ramp_time)
        if trav.sum() < 8:
            trav = joints.phase == 2
        x1 = joints.xi_desired[trav, 0]
        keep = np.concatenate(([True], np.diff(x1) > 1e-6))
        speed = speed_limits(payload, robot, x1[keep], joints.q[trav][keep], plan.speed)
        Ts = cell.process.sample_time_s
        t_ts = np.arange(0.0, plan.boundaries[-1] + 0.5 * Ts, Ts)
        phase_ts, xi, dxi, ddxi = desired(setpoint_plan, lateral, t_ts)
        t4 = time.perf_counter()
        plan_dir = out_dir / f"{label}.plan"
        files = {"plan": "plan.json", "trajectory": "trajectory.csv", "joints": "joints.csv",
                 "approach": "approach.csv"}
        warnings = bridging_warning(bridging)
        if not speed["admissible"]:
            warnings.append(f"the process speed {plan.speed * 1000:g} mm/s is not admissible on this path: the "
                            f"{speed['binding_limit']} limit allows {speed['max_constant_speed_mm_s']:.1f} mm/s")
        doc_out = _plan_document(manifest, mesh_file, cell, label, doc, chosen, naive, results, plan, speed,
                                 joints, motion, warnings, Ts, joints_rate_s, grid, workers,
                                 lateral_centre_mm=table.lateral_centre * 1000)
        doc_out["inputs_sha256"] = digest_of(label)
        # Timings go to the summary only: the plan's files are the same for the same inputs.
        timings = {"prepare_s": round(t1 - t0, 3), "search_s": round(t2 - t1, 3), "plan_s": round(t3 - t2, 3),
                   "limits_s": round(t4 - t3, 3)}
        writes.append((plan_dir, files, doc_out, (t_ts, phase_ts, xi, dxi, ddxi), joints, motion))
        summaries.append(_plan_summary(label, plan_dir, doc_out, len(results), timings))
        t0 = time.perf_counter()
    # All parts planned: only now write (a failure above leaves nothing behind).
    for plan_dir, files, doc_out, traj, joints, motion in writes:
        with AtomicOutputs(plan_dir) as out:
            _write_plan_files(out, files, doc_out, traj, joints, motion)
    return _startpose_summary(name, summaries, out_dir, skipped=False)


def _startpose_summary(name: str, summaries: list[dict], out_dir: Path, skipped: bool) -> dict:
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.startpose", "tape": name, "parts": summaries,
            "warnings": [w for s in summaries for w in s["warnings"]], "out_dir": Path(out_dir).as_posix(),
            "skipped": skipped}


def _verify_joint_trajectory(jt, robot, world, margin) -> str | None:
    """Why the time-sampled joint trajectory is not acceptable, or None."""
    import pinocchio as pin

    err = np.linalg.norm(jt.xi[:, :3] - jt.xi_desired[:, :3], axis=1)
    if err.max() > PLAN_TRACKING_TOL_M:
        k = int(np.argmax(err))
        return f"the contact frame leaves the plan by {err[k] * 1000:.3f} mm at t = {jt.t[k]:.3f} s"
    low = jt.q < robot.q_lower + margin
    high = jt.q > robot.q_upper - margin
    if np.any(low | high):
        k, j = np.argwhere(low | high)[0]
        return f"A{j + 1} reaches its limit minus the margin at t = {jt.t[k]:.3f} s"
    over = np.abs(jt.dq) > robot.velocity_limit
    if np.any(over):
        k, j = np.argwhere(over)[0]
        return f"A{j + 1} exceeds its velocity limit at t = {jt.t[k]:.3f} s"
    data = robot.model.createData()
    idx = list(range(0, len(jt.t), PLAN_COLLISION_EVERY)) + [len(jt.t) - 1]
    for k in idx:
        pin.framesForwardKinematics(robot.model, data, jt.q[k])
        if world.collides(data):
            return f"collision {world.collisions(data)[0]} at t = {jt.t[k]:.3f} s"
    return None


def _plan_document(manifest, mesh_file, cell, label, path_doc, chosen, naive, results, plan, speed, joints,
                   motion, warnings, Ts, rate, grid, workers, lateral_centre_mm=0.0) -> dict:
    from dataclasses import asdict

    from tapeplan.robot.trajectory import PHASE_NAMES

    b = plan.boundaries
    imp = cell.impedance
    t_app, q_app, _, via = motion
    phases = [{"phase": k, "name": PHASE_NAMES[k], "t_start_s": float(b[k - 1]), "t_end_s": float(b[k])}
              for k in (1, 2, 3)]
    phases[0].update(xi3_from_mm=plan.approach_xi3 * 1000, xi3_to_mm=cell.process.contact_distance_mm,
                     xi3_pressed_mm=plan.contact_xi3 * 1000)
    phases[1].update(xi1_from_mm=0.0, xi1_to_mm=plan.length * 1000, speed_mm_s=plan.speed * 1000,
                     ramp_time_s=plan.ramp_time,
                     xi2="-(pi_l(xi1) - c): the path's lateral position (Sec. IV-E), centred on the roll",
                     lateral_centre_mm=lateral_centre_mm)
    phases[2].update(xi3_from_mm=cell.process.contact_distance_mm, xi3_to_mm=plan.approach_xi3 * 1000)
    cands = []
    for r in results:
        entry = dict(r["candidate"])
        if r["feasible"]:
            entry["scores"] = r["scores"]
            entry["q_start_rad"] = r["q_start"]
        else:
            entry["rejected"] = r["reason"]
        cands.append(entry)
    return {
        "kind": "tapeplan.plan",
        "tool": {"name": "tapeplan", "version": __version__},
        "units": {"length": "mm", "angle": "rad", "time": "s", "force": "N", "torque": "N·m",
                  "joint": "rad", "robot_poses": "m"},
        "tape": {"name": manifest["tape"]["name"], "part": label, "sha256": manifest["tape"]["sha256"],
                 "width_mm": manifest["tape"]["width_mm"]},
        # absolute: `simulate` runs from any directory (and falls back to the plan's parent)
        "object": {"source": mesh_file.resolve().as_posix(), "sha256": manifest["object"]["sha256"],
                   "units": manifest["object"].get("units", "mm"),
                   "flip_normals": bool(manifest["object"].get("flip_normals", False))},
        "surface": manifest["surface"],  # the surface model the tape was mapped on (for view)
        "cell": {"source": cell.source, "resolved": cell.document},
        "robot": {"model": "KUKA LBR iiwa 14 R820", "urdf": "tapeplan/data/iiwa14.urdf"},
        "Ts_s": Ts,
        "q_start_rad": chosen["q_start"],
        "q0_nullspace_rad": chosen["q_start"],
        "setup": {"roll_angle_rad": chosen["candidate"]["roll_angle_rad"],
                  "mount_angle_rad": chosen["candidate"]["mount_angle_rad"],
                  "arm_angle_rad": chosen["candidate"]["arm_angle_rad"], "branch": chosen["candidate"]["branch"]},
        "impedance": {"coordinates": ["xi1", "xi2", "xi3", "xi4", "xi5", "xi6"],
                      "mass": imp.mass, "damping": imp.damping, "stiffness": imp.stiffness,
                      "units": "SI: kg, N·s/m, N/m for xi1-xi3; kg·m², N·m·s/rad, N·m/rad for xi4-xi6"},
        "nullspace": {"stiffness_1_s2": cell.nullspace_stiffness, "damping_1_s": cell.nullspace_damping},
        "phases": phases,
        "duration_s": float(b[-1]),
        "controller_path": path_doc,
        "speed_limits": speed,
        "approach": {"duration_s": float(t_app[-1]), "via_rad": via, "home_rad": cell.home_q},
        "tracking": {"max_position_error_mm": joints.max_position_error_m * 1000,
                     "max_orientation_error_rad": joints.max_orientation_error_rad},
        "search": {"grid": asdict(grid), "candidates": len(results),
                   "feasible": int(sum(r["feasible"] for r in results))},
        "naive": {"candidate": naive["candidate"], "scores": naive["scores"] if naive["feasible"] else {},
                  "rejected": None if naive["feasible"] else naive["reason"]},
        "chosen": {"candidate": chosen["candidate"], "scores": chosen["scores"]},
        "candidates": cands,
        "warnings": warnings,
    }


def _plan_summary(label, plan_dir, doc, n, timings) -> dict:
    return {"part": label, "plan_dir": plan_dir.as_posix(), "candidates": n, "feasible": doc["search"]["feasible"],
            "search_s": timings.get("search_s", 0.0), "timings": timings, "chosen": doc["chosen"], "naive": doc["naive"],
            "q_start_rad": doc["q_start_rad"], "duration_s": doc["duration_s"], "speed_limits": doc["speed_limits"],
            "tracking": doc["tracking"], "warnings": doc["warnings"]}


def _write_plan_files(out, files, doc, traj, joints, motion) -> None:
    from tapeplan.formats.stamp import file_sha256

    t, phase, xi, dxi, ddxi = traj
    scale = np.array([1000.0, 1000.0, 1000.0, 1.0, 1.0, 1.0])  # m → mm for ξ1–ξ3
    cols = [("t", t, "%.6f"), ("phase", phase, "%d")]
    for pre, arr in (("xi", xi), ("dxi", dxi), ("ddxi", ddxi)):
        cols += [(f"{pre}{i + 1}", arr[:, i] * scale[i], "%.9g") for i in range(6)]
    write_csv(out.path(files["trajectory"]), cols, TRAJECTORY_CSV_COMMENT)
    jcols = [("t", joints.t, "%.6f"), ("phase", joints.phase, "%d")]
    jcols += [(f"q{i + 1}", joints.q[:, i], "%.10f") for i in range(7)]
    jcols += [(f"dq{i + 1}", joints.dq[:, i], "%.10f") for i in range(7)]
    jcols += [(f"xi{i + 1}", joints.xi_desired[:, i] * 1000, "%.9g") for i in range(3)]
    write_csv(out.path(files["joints"]), jcols, JOINTS_CSV_COMMENT)
    t_app, q_app, dq_app, _ = motion
    acols = [("t", t_app, "%.6f")] + [(f"q{i + 1}", q_app[:, i], "%.10f") for i in range(7)]
    acols += [(f"dq{i + 1}", dq_app[:, i], "%.10f") for i in range(7)]
    approach_tmp = out.path(files["approach"])
    write_csv(approach_tmp, acols, APPROACH_CSV_COMMENT)
    doc["files"] = files
    # What a controller (and simulate) runs is checked against these: an edited or truncated
    # CSV is refused instead of executed.
    doc["files_sha256"] = {name: file_sha256(tmp) for name, tmp in out.pending_for(files, exclude=("plan",))}
    write_json(out.path(files["plan"]), doc)


# -- tapeplan simulate ----------------------------------------------------------------------


def run_simulate(plan_dir: Path, out_dir: Path | None = None, object_offset_mm=(0.0, 0.0, 0.0),
                 object_tilt_deg=(0.0, 0.0, 0.0), trials: int = 0, seed: int = 0, sensor_noise_n: float = 0.0,
                 plot: bool = False, sensor_feedback: bool = False, force: bool = False) -> dict:
    """``tapeplan simulate``: the plan in closed loop; writes sim.json, sim.csv (and sim.png).

    Nothing is redone when sim.json records the same inputs (plan.json, trajectory.csv and
    the mesh by content, the options) and its files are there, unless ``force``."""
    from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date

    from tapeplan.robot.cell import parse_cell
    from tapeplan.robot.collision import collision_world
    from tapeplan.robot.contact import roll_contact, vertex_areas
    from tapeplan.path.controller_path import controller_path_from_document
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.plan import payload_model
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.simulation import (THRESHOLDS, SimOptions, failed_criteria, perturbed_setup, phase_report,
                           run_simulation)

    plan_dir = Path(plan_dir)
    plan = read_plan(plan_dir)
    where = f"{plan_dir / 'plan.json'}"
    cell = parse_cell(plan["cell"]["resolved"], f"{where}: cell.resolved")
    recorded = (plan.get("files_sha256") or {}).get("trajectory")
    if recorded is None:
        raise InputError(f"{where}: files_sha256.trajectory is missing (plan it again with tapeplan startpose)")
    if file_sha256(plan_dir / "trajectory.csv") != recorded:
        raise InputError(f"{plan_dir / 'trajectory.csv'}: changed since the plan was made (sha256 mismatch)")
    traj = read_trajectory(plan_dir / "trajectory.csv", float(plan["Ts_s"]))
    mesh_file = resolve_object(plan, plan_dir)
    offset = np.asarray(object_offset_mm, dtype=float) / 1000
    tilt = np.radians(np.asarray(object_tilt_deg, dtype=float))
    if offset.shape != (3,) or tilt.shape != (3,) or not (np.all(np.isfinite(offset)) and np.all(np.isfinite(tilt))):
        raise InputError("--object-offset and --object-tilt take three finite numbers (mm, degrees)")
    if trials < 0:
        raise InputError(f"--trials must be 0 or more (got {trials})")
    out_dir = Path(out_dir) if out_dir is not None else plan_dir
    digest = inputs_digest("tapeplan.sim", plan=file_sha256(plan_dir / "plan.json"),
                           trajectory=file_sha256(plan_dir / "trajectory.csv"), object=plan["object"]["sha256"],
                           object_offset_mm=offset, object_tilt_rad=tilt, trials=trials, seed=seed,
                           sensor_noise_n=sensor_noise_n, plot=plot, sensor_feedback=sensor_feedback)
    done = None if force else up_to_date(out_dir / "sim.json", digest)
    if done is not None:
        return _sim_summary(done, plan_dir, out_dir, None, [], skipped=True)
    mesh = load_mesh(mesh_file, units=plan["object"].get("units", "mm"),
                     flip_normals=bool(plan["object"].get("flip_normals", False)))
    robot = load_robot()
    setup = make_setup(robot, cell, plan["setup"]["roll_angle_rad"], plan["setup"]["mount_angle_rad"])
    table = path_table(controller_path_from_document(plan["controller_path"]))
    mass = cell.sensor.mass_kg + cell.sensor.adapter_mass_kg + cell.object_mass_kg
    model = payload_model(robot, mass, (setup.object_in_flange @ np.append(cell.object_com_m, 1.0))[:3])
    points, areas = mesh.vertices / 1000.0, vertex_areas(mesh) * 1e-6
    contact = roll_contact(cell)
    world = collision_world(cell, mesh, setup)

    def one(off, til, trial_seed):
        true_setup = perturbed_setup(setup, off, til)
        opts = SimOptions(object_offset_m=off, object_tilt_rad=til, sensor_noise_n=sensor_noise_n, seed=trial_seed,
                          sensor_feedback=sensor_feedback)
        log, frac, saturated, wall = run_simulation(
            model, setup, true_setup, table, contact, points, areas, traj, np.array(plan["q_start_rad"]),
            np.array(plan["q0_nullspace_rad"]), cell.impedance, (cell.nullspace_stiffness, cell.nullspace_damping),
            robot.torque_limit, opts)
        clearance = _log_clearance(world, robot, true_setup, log)
        phases = phase_report(log, robot, robot.torque_limit)
        fails = failed_criteria(phases, cell.process.normal_force_n, saturated, clearance)
        duration = float(traj["t"][-1])
        return log, {"passed": not fails, "failed": fails, "phases": phases, "min_clearance_mm": clearance,
                     "max_torque_fraction": frac, "torque_saturated": saturated,
                     "object_offset_mm": off * 1000, "object_tilt_deg": np.degrees(til),
                     "wall_s": wall, "real_time_factor": duration / wall}

    log, main_result = one(offset, tilt, seed)
    trial_results = []
    if trials:
        rng = np.random.default_rng(seed)
        for i in range(trials):
            off = rng.uniform(-1, 1, 3) * np.abs(offset)
            til = rng.uniform(-1, 1, 3) * np.abs(tilt)
            _, res = one(off, til, seed + 1 + i)
            trial_results.append({k: res[k] for k in ("passed", "failed", "object_offset_mm", "object_tilt_deg")}
                                 | {"application": res["phases"].get("2")})
    passed = main_result["passed"] and all(r["passed"] for r in trial_results)
    doc = {"kind": "tapeplan.sim", "tool": {"name": "tapeplan", "version": __version__},
           "plan": plan_dir.as_posix(), "passed": passed, "failed": main_result["failed"],
           "thresholds": THRESHOLDS | {"normal_force_target_n": cell.process.normal_force_n},
           "units": {"length": "mm", "force": "N", "torque": "N·m", "angle": "rad", "time": "s"},
           "options": {"object_offset_mm": np.asarray(object_offset_mm, float), "object_tilt_deg":
                       np.asarray(object_tilt_deg, float), "trials": trials, "seed": seed,
                       "sensor_noise_n": sensor_noise_n,
                       "force_feedback": ("F/T sensor (f_e = J^+T J_O^T w_sensor)" if sensor_feedback
                                          else "joint torques (f_e = J^+T tau_e)"),
                       "Ts_s": float(plan["Ts_s"])},
           "phases": main_result["phases"], "min_clearance_mm": main_result["min_clearance_mm"],
           "max_torque_fraction": main_result["max_torque_fraction"],
           "torque_saturated": main_result["torque_saturated"], "trials": trial_results,
           "inputs_sha256": digest}
    files = {"report": "sim.json", "csv": "sim.csv"}
    with AtomicOutputs(out_dir) as out:
        write_csv(out.path(files["csv"]), sim_columns(log), SIM_CSV_COMMENT)
        if plot:
            from tapeplan.render.plots import plot_simulation

            files["plot"] = "sim.png"
            plot_simulation(out.path(files["plot"]), log, float(cell.process.normal_force_n))
        doc["files"] = files
        write_json(out.path(files["report"]), doc)
    return _sim_summary(doc, plan_dir, out_dir, main_result["real_time_factor"], [f.name for f in out.finals],
                        skipped=False)


def _sim_summary(doc: dict, plan_dir: Path, out_dir: Path, real_time_factor, written: list[str],
                 skipped: bool) -> dict:
    """The ``--json`` summary of a simulation from its sim.json (the real-time factor only
    when it ran: it is not an output, as it differs from run to run)."""
    trials = doc["trials"]
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.simulate", "plan": Path(plan_dir).as_posix(),
            "passed": doc["passed"], "failed": doc["failed"] + [f"trial {i + 1}: {f}" for i, r in enumerate(trials)
                                                              for f in r["failed"]],
            "application": doc["phases"].get("2"), "min_clearance_mm": doc["min_clearance_mm"],
            "real_time_factor": real_time_factor, "trials": len(trials), "out_dir": Path(out_dir).as_posix(),
            "written": written, "skipped": skipped}


def _log_clearance(world, robot, true_setup, log, every: int = 50) -> float:
    """Smallest clearance (mm) at every ``every``-th logged sample (0 on a collision)."""
    import pinocchio as pin

    world.setup = true_setup
    data = robot.model.createData()
    best = np.inf
    for q in list(log.q[::every]) + [log.q[-1]]:
        pin.framesForwardKinematics(robot.model, data, q)
        if world.collides(data):
            return 0.0
        best = min(best, world.clearance(data)[0] * 1000)
    return float(best)



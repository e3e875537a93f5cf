"""``tapeplan view``: a 3D scene (GLB) and a picture (PNG) of a mapped tape or of a plan.

A map manifest ``NAME.path.json`` gives ``NAME.view.glb`` / ``NAME.view.png`` next to it: the part
and the tape in the part's frame O.  A plan directory ``NAME[.partK].plan/`` gives
``view.glb`` / ``view.png`` inside it (like ``sim.json``): the cell at the start pose
q_start in the robot base frame B — the part where the robot holds it, the roll, the
arm's links, the F/T sensor and the cell's obstacles.  Everything is in mm.

This file reads the manifest or plan and the part, builds the nodes (:mod:`tapeplan.render.scene`,
:mod:`tapeplan.render.ribbon`), writes the GLB and the picture (:mod:`tapeplan.render.raster`)
and the record ``view.json``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION, __version__
from tapeplan.errors import InputError
from tapeplan.formats.files import AtomicOutputs, write_bytes, write_json
from tapeplan.formats.path_document import (
    manifest_tape_name,
    MeshReference,
    read_frames,
    read_path_document,
    resolve_mesh,
)
from tapeplan.formats.plan_document import PlanDocument, read_plan
from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.surface_models import surface_model
from tapeplan.render.raster import PNG_SIZE_PX, render_png
from tapeplan.render.ribbon import frames_of_path, tape_nodes
from tapeplan.render.scene import (
    MOUNT_AXIS_FRACTION,
    Node,
    fixed_nodes,
    mm_pose,
    mount_node,
    part_node,
    robot_nodes,
    scene_of,
)
from tapeplan.formats.cell_file import load_cell
from tapeplan.robot.model import load_robot
from tapeplan.robot.mounting import mount_frame_in_object


def manifest_nodes(path_json: Path) -> tuple[list[Node], dict]:
    """Part and tape nodes of a map manifest, in the part's frame O (mm)."""
    doc = read_path_document(path_json)
    mesh = load_part(doc.object, resolve_mesh(doc.object, path_json))
    csvs = [p.frames_csv for p in doc.parts]
    if any(name is None for name in csvs):
        raise InputError(f"{path_json}: the frames.csv files are not listed (files.frames_csv, "
                         "splitting.parts[].frames_csv)")
    rows = []
    for k, name in enumerate(csvs, start=1):
        x, frame, phi = read_frames(Path(path_json).parent / name)
        rows.append((f".part{k}" if len(csvs) > 1 else "", x, frame, phi))
    eye = np.eye(4)
    # the mount map checked (path.json's mounting), else the tape's or the default cell's mount
    mount = doc.mount_used or doc.mount or load_cell(None).mount
    nodes = ([part_node(mesh, eye)] + tape_nodes(surface_model(mesh, doc.surface), rows, doc.tape_width_mm, eye)
             + [mount_node(mount_frame_in_object(mount.xyz_mm, mount.rpy_deg), mount_axis_mm(mesh))])
    return nodes, {"frame": "part (object frame O)", "tape": doc.tape_name, "parts": len(rows),
                   "stem": doc.tape_name + ".view"}


def plan_nodes(plan_dir: Path, plan: PlanDocument | None = None) -> tuple[list[Node], dict]:
    """The cell at q_start in the robot base frame B (mm): part, tape, roll, robot, sensor, obstacles.

    ``plan``: the PlanDocument ``read_plan`` returned, if it has been read already."""
    # numba (the kinematics' compiled kernels) only for a plan's cell, not for a manifest's view
    from tapeplan.robot.collision import cell_bodies
    from tapeplan.robot.kinematics import make_setup, object_pose

    plan = read_plan(plan_dir) if plan is None else plan
    cell = plan.cell
    # resolve_mesh looks next to the given path: for the plan directory that is where
    # the manifest and the mesh copy are (as simulate does)
    mesh = load_part(plan.object, resolve_mesh(plan.object, plan_dir))
    robot = load_robot()
    setup = make_setup(robot, cell, plan.roll_angle_rad, plan.mount_angle_rad)
    data = robot.model.createData()
    q = np.asarray(plan.q_start_rad, dtype=float)
    T_bo = mm_pose(object_pose(setup, data, q))  # also leaves the FK of q in data
    # the cell without the part: its bodies' poses are all the picture needs (the part's BVH
    # and hull, which collision_world builds, took most of a second on an 85k-face part)
    world = cell_bodies(cell, setup)
    x, frame, phi = frames_of_path(plan.controller_path)
    nodes = ([part_node(mesh, T_bo)]
             + tape_nodes(surface_model(mesh, plan.surface), [("", x, frame, phi)], plan.tape_width_mm, T_bo)
             + fixed_nodes(world) + robot_nodes(world, data)
             # the mount frame, at the sensor's face: O's pose times M⁻¹
             + [mount_node(T_bo @ mm_pose(np.linalg.inv(cell.mount_pose)), mount_axis_mm(mesh))])
    return nodes, {"frame": "robot base B", "tape": plan.tape_part, "q_start_rad": q.tolist(), "stem": "view"}


def mount_axis_mm(mesh) -> float:
    """The mount frame's axis length: ``MOUNT_AXIS_FRACTION`` of the part's diagonal (mm)."""
    return MOUNT_AXIS_FRACTION * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))


def load_part(ref: MeshReference, mesh_file: Path):
    """The part's mesh (mm) read as the document's ``object`` says (units, flipped normals, STEP tolerance)."""
    return load_mesh(mesh_file, units=ref.units, flip_normals=ref.flip_normals,
                     step_tolerance_mm=ref.step_tolerance_mm)


def run_view(target: Path, out_dir: Path | None = None, png: bool = True, size_px=PNG_SIZE_PX,
             force: bool = False) -> dict:
    """``tapeplan view``: NAME.path.json → NAME.view.glb (+ .png, .json); a plan directory →
    view.glb (+ view.png, view.json); the JSON records what was drawn from what.

    ``out_dir`` defaults to the manifest's directory or the plan directory.  Lengths in
    the scene are mm; a manifest's scene is in the part's frame, a plan's in the robot
    base frame at q_start.  Nothing is redrawn when the record names the same inputs (the
    manifest or plan.json by content, the options) and its files are there, unless ``force``.
    """
    t0 = time.perf_counter()
    target = Path(target)
    if not target.exists():
        raise InputError(f"{target}: no such file or directory")
    w, h = (int(v) for v in size_px)
    if not (16 <= w <= 8000 and 16 <= h <= 8000):
        raise InputError(f"the picture size must be 16 … 8000 pixels each way (got {w}×{h})")
    is_plan = target.is_dir() or target.name == "plan.json"
    plan_dir = (target if target.is_dir() else target.parent) if is_plan else None
    out_dir = Path(out_dir) if out_dir is not None else (plan_dir if is_plan else target.parent)
    plan = None
    if is_plan:
        plan = read_plan(plan_dir)  # says what is missing before anything is hashed
    source = plan_dir / "plan.json" if is_plan else target
    digest = inputs_digest("tapeplan.view", source=file_sha256(source), png=png, size_px=[w, h])
    if not is_plan:
        name = manifest_tape_name(source)  # None: manifest_nodes says what is wrong with it
    # NAME.view.*: NAME.png is map --plot's picture
    record = out_dir / ("view.json" if is_plan else f"{name}.view.json")
    done = None if force or (not is_plan and name is None) else up_to_date(record, digest)
    if done is not None:
        return done | {"written": [], "out_dir": out_dir.as_posix(), "skipped": True}
    nodes, info = plan_nodes(plan_dir, plan) if is_plan else manifest_nodes(target)
    t1 = time.perf_counter()
    stem = info.pop("stem")
    meta = {"generator": f"tapeplan {__version__} view", "units": "mm", **info}
    scene = scene_of(nodes, meta)
    files = {"glb": f"{stem}.glb"}
    with AtomicOutputs(out_dir) as out:
        write_bytes(out.path(files["glb"]), scene.export(file_type="glb"))
        t2 = time.perf_counter()
        if png:
            files["png"] = f"{stem}.png"
            render_png(out.path(files["png"]), nodes, str(info["tape"]), (w, h), plan=is_plan)
        doc = {"format_version": FORMAT_VERSION, "kind": "tapeplan.view", "source": target.as_posix(),
               "frame": info["frame"], "units": "mm",
               "glb": (out_dir / files["glb"]).as_posix(),
               "png": (out_dir / files["png"]).as_posix() if png else None,
               "nodes": [n.name for n in nodes], "files": files, "inputs_sha256": digest}
        write_json(out.path(record.name), doc)
    t3 = time.perf_counter()
    return doc | {"written": [f.name for f in out.finals], "out_dir": out_dir.as_posix(), "skipped": False,
                  "timings": {"build_s": round(t1 - t0, 3), "glb_s": round(t2 - t1, 3), "png_s": round(t3 - t2, 3)}}


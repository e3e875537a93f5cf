"""The verbs as functions: load inputs, call the stages, write the files, return a summary.

The CLI (:mod:`tapeplan.cli`) only parses options and prints what these return.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from tapeplan import FORMAT_VERSION, __version__
from tapeplan.errors import GeometryError, InputError
from tapeplan.geometry.mapping import MappedPath, find_start, map_path, sample_positions
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.surface_models import DEFAULT_SURFACE, surface_model
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.documents import (APPROACH_CSV_COMMENT, FRAMES_CSV_COMMENT, JOINTS_CSV_COMMENT,
                                        PATH_CSV_COMMENT, SIM_CSV_COMMENT, TRAJECTORY_CSV_COMMENT,
                                        path_csv_columns, read_path_manifest, read_plan, read_trajectory,
                                        resolve_object, sim_columns)
from tapeplan.formats.files import AtomicOutputs, read_csv_columns, write_csv, write_json
from tapeplan.formats.outline import write_outline_dxf, write_outline_svg
from tapeplan.robot.cell import with_mount
from tapeplan.formats.tape import Tape, load_tape, tape_document
from tapeplan.geometry.unroll import DEFAULT_TOLERANCE_MM as UNROLL_TOLERANCE_MM


#: Width written to an unrolled tape file when --width is not given (the file needs one), mm.
DEFAULT_UNROLL_WIDTH_MM = 20.0


def _rel(path: Path | None) -> str | None:
    return None if path is None else Path(path).as_posix()



def tape_edges(surface: SurfaceModel, s: np.ndarray, x: np.ndarray, frame: np.ndarray,
               phi: np.ndarray, half_width_mm: float, hints=None):
    """The tape's edge points (left, right: n×3, mm) and their strain along a controller path
    sampled at arc lengths ``s`` (mm), points ``x``, with its parallel contact frame and φ.

    The edges are w/2 from the centre line along b = e3 × π′, perpendicular to the path on the
    surface (not along e2, which turns away from b by φ and at |φ| = 90° runs along the path),
    and their strain is against the planar cut edges: an edge of the cut tape is (1 ∓ κg w/2)
    times as long as its centre line (Remark 3: κg is the planar curvature).
    """
    from tapeplan.path.strain import edge_points, edge_strain

    ph = np.asarray(phi)[:, None]
    across = np.cos(ph) * frame[:, 1] - np.sin(ph) * frame[:, 0]  # b = e3 × π′, π′ = cos φ e1 + sin φ e2
    left, right = edge_points(surface, x, across, half_width_mm, hints)
    # The cut edges' own arc length: ∫ (1 ∓ κg w/2) ds = s ∓ (w/2) Δφ, as φ = ∫ κg ds (the
    # path turns by φ against the parallel frame).  The controller path's own κg, not the
    # design's: the C³ spline rounds a curvature jump over a few mm, and the design's edges
    # would show that rounding as a strain of several % on a plane.
    turn = np.asarray(phi) - phi[0]
    eps_left = edge_strain(s - half_width_mm * turn, left, left)[0]
    eps_right = edge_strain(s + half_width_mm * turn, right, right)[0]
    return left, right, eps_left, eps_right


def frames_table(surface: SurfaceModel, tape: Tape, cpath, mp: MappedPath) -> tuple[list, dict, dict]:
    """frames.csv columns (1 mm rows), path quantities and the strain summary of a controller path.

    The mapped path ``mp`` gives each row a nearby face, so surface look-ups stay local.
    """
    from scipy.spatial import cKDTree

    from tapeplan.path.controller_path import parallel_contact_frame, path_quantities
    from tapeplan.path.strain import strain_summary

    s = sample_positions(cpath.length_mm, 1.0)
    frame = parallel_contact_frame(cpath, s)
    q = path_quantities(cpath, s, frame)
    x = cpath.position(s)
    f9, f12 = "%.9f", "%.12f"
    cols = [("p", s, f9), ("x", x[:, 0], f9), ("y", x[:, 1], f9), ("z", x[:, 2], f9)]
    for i, e in enumerate(("e1", "e2", "e3")):
        cols += [(f"{e}{c}", frame[:, i, k], f12) for k, c in enumerate("xyz")]
    cols += [("kappa_g", q["kappa_g"], "%.12e"), ("phi", q["phi"], f12), ("lateral", q["lateral"], f9),
             ("geodesic", q["geodesic"], f9)]
    hints = mp.faces[cKDTree(mp.points).query(x)[1]]
    left, right, eps_left, eps_right = tape_edges(surface, s, x, frame, q["phi"], 0.5 * tape.width_mm,
                                                  hints)
    cols += [("strain_left", eps_left, "%.9e"), ("strain_right", eps_right, "%.9e")]
    q["s"], q["points"], q["frame"] = s, x, frame
    q["edges"] = (left, right, eps_left, eps_right)
    return cols, q, strain_summary(eps_left, eps_right, s, tape.strain_limit)


def controller_stage(mesh: SurfaceMesh, tape: Tape, start, mp: MappedPath, cell, max_phi_rad: float):
    """Controller path of a mapped tape (Sec. V-B), its frames, strain and parts.

    The quality is measured against the same tape mapped with four times finer samples,
    i.e. between the samples the spline interpolates.  Where the roll cannot apply the
    tape in one go (Remarks 1, 5) it is split; each part is a controller path of its
    own, re-fitted to the whole path's spline sampled every millimetre.
    """
    from tapeplan.path.controller_path import controller_path, interpolation_quality, spline_document
    from tapeplan.path.splitting import split_path

    cpath = controller_path(mp.p, mp.points, mp.normals)
    cols, q, strain = frames_table(mp.surface, tape, cpath, mp)
    fine = map_path(mp.surface, tape.path, start, step_mm=mp.step_mm / 4)
    quality = interpolation_quality(cpath, fine.p, fine.points, fine.normals)
    from tapeplan.robot.cell import NORMAL_FORCE_TOLERANCE
    from tapeplan.path.roll_reach import bridging_limit_mm, core_collisions, reach_summary

    roll = cell.roll
    hits = core_collisions(mesh, roll.radius_mm, roll.length_mm, roll.layer_thickness_mm, q["points"],
                           q["frame"][:, 1], q["frame"][:, 2])
    reach = reach_summary(q["s"], hits, roll)
    bridging_limit = bridging_limit_mm(cell, NORMAL_FORCE_TOLERANCE)
    usable = cell.roll.length_mm - tape.width_mm
    if usable <= 0:
        raise GeometryError(f"the tape ({tape.width_mm:g} mm) is wider than the roll ({cell.roll.length_mm:g} mm)")
    parts = split_path(q["s"], q["phi"], usable, max_phi_rad)
    part_tables = []
    if len(parts) > 1:
        for part in parts:
            a, b = part["from_mm"], part["to_mm"]
            # Resampled at ≤ 1 mm (the whole path's spline is the better source than the
            # coarse mapped samples) and at least 2·degree samples for a short part.
            ps = np.linspace(a, b, max(int(np.ceil((b - a) / min(mp.step_mm, 1.0))) + 1, 11))
            sub = controller_path(ps - a, cpath.position(ps), cpath.normal.normal(ps))
            pcols, pq, pstrain = frames_table(mp.surface, tape, sub, mp)
            part.update({"length_mm": sub.length_mm,
                         "lateral_range_mm": [float(pq["lateral"].min()), float(pq["lateral"].max())],
                         "max_abs_phi_rad": float(np.abs(pq["phi"]).max()), "strain": pstrain,
                         "roll_bridging": _bridging(mesh, roll, pq, bridging_limit),
                         "controller_path": spline_document(sub)})
            part_tables.append(pcols)
    else:
        parts[0]["roll_bridging"] = _bridging(mesh, roll, q, bridging_limit)
    for part in parts:
        part.pop("rows")
    bridged = [dict(r, part=k + 1) for k, part in enumerate(parts) for r in part["roll_bridging"]["bridged"]]
    reach["bridging"] = {"ok": not bridged, "limit_mm": bridging_limit,
                         "max_depth_mm": max(p["roll_bridging"]["max_depth_mm"] for p in parts), "bridged": bridged}
    reach["ok"] = reach["ok"] and not bridged
    extra = {"controller_path": spline_document(cpath), "quality": quality, "strain": strain,
             "roll_reach": reach,
             "lateral_range_mm": [float(q["lateral"].min()), float(q["lateral"].max())],
             "max_abs_phi_rad": float(np.abs(q["phi"]).max()),
             "splitting": {"roll": {"length_mm": cell.roll.length_mm, "radius_mm": cell.roll.radius_mm},
                           "cell": cell.source, "usable_lateral_mm": usable,
                           "max_phi_rad": max_phi_rad, "parts": parts}}
    return cpath, cols, part_tables, extra, q


def _bridging(mesh: SurfaceMesh, roll, q: dict, limit_mm: float) -> dict:
    """How deep the roll rests on the part beside the tape along one part, with the roll's
    middle where the plan puts it: ξ2 = −(π_l − c), c the middle of the part's π_l range."""
    from tapeplan.path.roll_reach import bridging_depths, bridging_summary

    lateral = q["lateral"]
    offset = -(lateral - 0.5 * (lateral.min() + lateral.max()))
    depth, where = bridging_depths(mesh, roll.radius_mm, roll.length_mm, q["points"], q["frame"][:, 1],
                                   q["frame"][:, 2], offset)
    return bridging_summary(q["s"], depth, where, limit_mm)


def map_manifest(tape: Tape, mesh: SurfaceMesh, mp: MappedPath, files: dict) -> dict:
    """The ``NAME.path.json`` manifest of a mapped tape."""
    st = mp.start
    return {
        "kind": "tapeplan.path",
        "tool": {"name": "tapeplan", "version": __version__},
        "units": {"length": "mm", "angle": "rad", "curvature": "1/mm", "time": "s"},
        "tape": {"name": tape.name, "source": _rel(tape.source), "sha256": tape.sha256,
                 "width_mm": tape.width_mm, "planar_length_mm": tape.path.total_length,
                 "path": tape.path_report, "strain_limit": tape.strain_limit,
                 "mount": tape.placement.mount},
        # absolute, as in plan.json: startpose and view run from any directory (and still
        # look next to the manifest when the mesh has moved with it)
        "object": {"source": Path(mesh.source).resolve().as_posix(), "sha256": mesh.sha256, "units": mesh.units,
                   "vertices": int(len(mesh.vertices)), "faces": mesh.n_faces, "repairs": mesh.repairs},
        "surface": mp.surface.name,
        # the smooth model's offset from the triangles (limit SMOOTH_LIFT_LIMIT_MM)
        "max_surface_lift_mm": mp.max_surface_lift_mm,
        "step_mm": mp.step_mm,
        "length_mm": mp.length_mm,
        "samples": int(len(mp.p)),
        "start": {"requested_mm": tape.placement.start_mm, "point_mm": st.point, "face": st.face,
                  "on": st.on, "distance_mm": st.distance_mm, "direction": st.direction,
                  "normal": mp.normals[0]},
        "end": {"point_mm": mp.points[-1], "face": int(mp.faces[-1]), "normal": mp.normals[-1]},
        "faces_crossed": mp.trace.faces_crossed,
        "vertex_hits": mp.trace.vertex_hits,
        "files": files,
    }


def summary_of(manifest: dict, keys=("tape", "surface", "length_mm", "faces_crossed", "files")) -> dict:
    out = {"format_version": FORMAT_VERSION, "kind": manifest["kind"]}
    for k in keys:
        v = manifest[k]
        out[k] = v["name"] if k == "tape" else v
    out["start_mm"] = manifest["start"]["point_mm"]
    if "splitting" in manifest:
        out["parts"] = len(manifest["splitting"]["parts"])
    for key in ("quality", "strain", "roll_reach"):
        if key in manifest:
            out[key] = manifest[key]
    out["end_mm"] = manifest["end"]["point_mm"]
    out["repairs"] = manifest["object"]["repairs"]
    return out


def run_map(tape_file: Path, object_file: Path | None = None, surface: str = DEFAULT_SURFACE,
            step_mm: float = 4.0, out_dir: Path | None = None, units: str = "mm",
            flip_normals: bool = False, step_tolerance_mm: float = 0.01, cell_file: Path | None = None,
            max_phi_deg: float = 60.0, plot: bool = False, force: bool = False) -> dict:
    """``tapeplan map``: tape + mesh → NAME.path.csv and NAME.path.json in out_dir.

    Nothing is redone when NAME.path.json records the same inputs (tape, mesh and cell by
    content, the options) and its files are there, unless ``force``."""
    t0 = time.perf_counter()
    from tapeplan.robot.cell import load_cell
    from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date

    tape = load_tape(Path(tape_file))
    cell = load_cell(cell_file)
    if not (0 < max_phi_deg < 90):
        raise InputError(f"--max-phi must be between 0 and 90 degrees (got {max_phi_deg})")
    mesh_file = Path(object_file) if object_file is not None else tape.placement.object_path
    if mesh_file is None:
        raise InputError(f"{tape_file}: placement.object is missing and no --object was given")
    if not step_mm > 0 or not np.isfinite(step_mm):
        raise InputError(f"--step must be a positive number of mm (got {step_mm})")
    if not step_tolerance_mm > 0 or not np.isfinite(step_tolerance_mm):
        raise InputError(f"--step-tolerance must be a positive number of mm (got {step_tolerance_mm})")
    out_dir = Path(out_dir) if out_dir is not None else Path(".")
    # tape.path_report names the DXF/SVG files the tape reads, by sha256
    digest = inputs_digest("tapeplan.path", tape=tape.sha256, tape_path=tape.path_report,
                           object=file_sha256(mesh_file), cell=cell.document,
                           surface=surface, step_mm=step_mm, units=units, flip_normals=flip_normals,
                           step_tolerance_mm=step_tolerance_mm, max_phi_deg=max_phi_deg, plot=plot)
    done = None if force else up_to_date(out_dir / f"{tape.name}.path.json", digest, _map_outputs)
    if done is not None:
        return summary_of(done) | {"out_dir": out_dir.as_posix(), "written": [], "skipped": True, "timings": {}}
    t1 = time.perf_counter()
    mesh = load_mesh(mesh_file, units=units, flip_normals=flip_normals, step_tolerance_mm=step_tolerance_mm)
    t2 = time.perf_counter()
    start = find_start(mesh, tape.placement.start_mm, tape.placement.direction,
                       tape.placement.tolerance_mm, where=f"{tape_file}: placement")
    t3 = time.perf_counter()
    model = surface_model(mesh, surface)  # once: the fine map and the tape edges use it too (mp.surface)
    mp = map_path(model, tape.path, start, step_mm=step_mm)
    t4 = time.perf_counter()
    cpath, frames_cols, part_tables, extra, q = controller_stage(mesh, tape, start, mp, cell,
                                                                  np.radians(max_phi_deg))
    t5 = time.perf_counter()
    files = {"path_csv": f"{tape.name}.path.csv", "frames_csv": f"{tape.name}.frames.csv",
             "manifest": f"{tape.name}.path.json"}
    timings = {"read_tape_s": t1 - t0, "load_s": t2 - t1, "prepare_s": t3 - t2, "map_s": t4 - t3,
               "controller_path_s": t5 - t4}
    with AtomicOutputs(out_dir) as out:
        write_csv(out.path(files["path_csv"]), path_csv_columns(mp), PATH_CSV_COMMENT)
        write_csv(out.path(files["frames_csv"]), frames_cols, FRAMES_CSV_COMMENT)
        for k, (part, cols) in enumerate(zip(extra["splitting"]["parts"], part_tables), start=1):
            part["frames_csv"] = f"{tape.name}.part{k}.frames.csv"
            write_csv(out.path(part["frames_csv"]), cols, FRAMES_CSV_COMMENT)
        if plot:
            from tapeplan.render.plots import plot_tape

            files["plot_png"] = f"{tape.name}.png"
            plot_tape(out.path(files["plot_png"]), mesh, tape.name, tape.width_mm, q, *q["edges"],
                      [p["from_mm"] for p in extra["splitting"]["parts"][1:]], tape.strain_limit)
        manifest = map_manifest(tape, mesh, mp, files)
        manifest.update(extra)
        manifest["object"].update(flip_normals=flip_normals, step_tolerance_mm=step_tolerance_mm)
        manifest["inputs_sha256"] = digest
        write_json(out.path(files["manifest"]), manifest)
    timings["write_s"] = time.perf_counter() - t5
    # Timings go to the summary only: the files are the same for the same inputs.
    return summary_of(manifest) | {"out_dir": out_dir.as_posix(), "written": [f.name for f in out.finals],
                                   "skipped": False, "timings": {k: round(v, 6) for k, v in timings.items()}}


def _map_outputs(manifest: dict) -> list[str]:
    """The files a map manifest names (for skipping unchanged work)."""
    return list(manifest["files"].values()) + [p["frames_csv"] for p in manifest["splitting"]["parts"]
                                               if "frames_csv" in p]


def run_unroll(path_csv: Path, object_file: Path, out_yaml: Path, dxf: Path | None = None,
               width_mm: float | None = None, name: str | None = None, units: str = "mm",
               flip_normals: bool = False, spacing_mm: float = 1.0, surface: str = DEFAULT_SURFACE,
               tolerance_mm: float = UNROLL_TOLERANCE_MM, svg: Path | None = None) -> dict:
    """``tapeplan unroll``: 3D path CSV (x, y, z) on a mesh → planar tape YAML (+ DXF / SVG
    cut outline for the plotter)."""
    from tapeplan.geometry.unroll import outline_polygon, path_ends

    path_csv = Path(path_csv)
    cols = read_csv_columns(path_csv)
    missing = [c for c in ("x", "y", "z") if c not in cols]
    if missing:
        raise InputError(f"{path_csv}: column {missing[0]} is missing (needs x, y, z)")
    if width_mm is not None and not (width_mm > 0 and np.isfinite(width_mm)):
        raise InputError(f"--width must be a positive number of mm (got {width_mm})")
    if not (tolerance_mm > 0 and np.isfinite(tolerance_mm)):
        raise InputError(f"--tolerance must be a positive number of mm (got {tolerance_mm})")
    for option, given in (("--dxf", dxf), ("--svg", svg)):
        if given is not None and width_mm is None:
            raise InputError(f"{option} needs --width (the tape width in mm) for the cut outline")
    mesh = load_mesh(object_file, units=units, flip_normals=flip_normals)
    model = surface_model(mesh, surface)
    pts = np.column_stack((cols["x"], cols["y"], cols["z"]))
    try:
        ends = path_ends(mesh, cols)  # map's path.csv: exact end tangents and curvatures
        planar, report = model.unroll(pts, tolerance_mm=tolerance_mm, ends=ends)
    except (InputError, GeometryError) as exc:
        raise type(exc)(f"{path_csv}: {exc}")
    L = planar.total_length
    p = np.linspace(0.0, L, max(2, int(np.ceil(L / spacing_mm)) + 1))
    centre = planar.position(p)
    name = name or Path(out_yaml).name.split(".")[0]
    planar_ends = [(float(planar.heading(x)), float(planar.curvature(np.array([x]))[0])) for x in (0.0, L)]
    doc = tape_document(name, width_mm if width_mm is not None else DEFAULT_UNROLL_WIDTH_MM, centre,
                        ends=planar_ends)
    doc["unrolled"] = {"from": path_csv.as_posix(), "object": Path(object_file).as_posix(),
                       "object_sha256": mesh.sha256, "surface": surface, "format_version": FORMAT_VERSION}
    out_yaml = Path(out_yaml)
    with AtomicOutputs(out_yaml.parent) as out:
        tmp = out.path(out_yaml.name)
        tmp.write_text("# tapeplan unroll: planar tape path (mm) from " + path_csv.as_posix() + "\n"
                       + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        for given, write in ((dxf, write_outline_dxf), (svg, write_outline_svg)):
            if given is not None:
                write(out.path(Path(given)), outline_polygon(planar, width_mm), centre, name)
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.unroll", "tape": name, "surface": surface,
            "length_mm": L, "points": int(len(p)), "max_abs_kappa_g": report["max_abs_kappa_g"],
            "ends_from_file": ends is not None, "files": [f.as_posix() for f in out.finals]}


def bundled_example() -> Path:
    """The demo tape (the repository's tapes/dome-mixed.yaml)."""
    root = Path(__file__).resolve().parents[2]
    tape = root / "tapes" / "dome-mixed.yaml"
    if not tape.exists():
        raise InputError(f"{tape}: the bundled example is missing (run from a source checkout)")
    return tape


def run_demo(out_dir: Path | None = None, workers: int | None = None, force: bool = False,
             progress=None) -> dict:
    """``tapeplan demo``: the whole pipeline on the bundled example — map (with the split,
    strain and roll-reach report and its picture), startpose for every part, the closed-loop
    check of every plan (with its Fig. 9 picture), and the 3D scenes (GLB + PNG) of the
    mapped tape and of each plan at its start pose — into ``out_dir``.

    ``progress(label, done, total)`` is told what runs; ``workers`` (default: the cores, at
    most 4) only changes how fast the search is, not its result.
    """
    import json
    import os

    out_dir = Path(out_dir) if out_dir is not None else Path("tapeplan-demo")
    if workers is None:
        workers = max(1, min(os.cpu_count() or 1, 4))
    if workers < 1:  # before map writes anything
        raise InputError(f"--workers must be at least 1 (got {workers})")
    tell = progress or (lambda label, done, total: None)
    tell("mapping the tape", 0, 1)
    mapped = run_map(bundled_example(), out_dir=out_dir, plot=True, force=force)
    tell("mapping the tape", 1, 1)
    manifest_path = out_dir / f"{mapped['tape']}.path.json"
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    plans = run_startpose(manifest_path, out_dir=out_dir, workers=workers, progress=progress, force=force)
    sims = []
    for k, part in enumerate(plans["parts"]):
        tell("simulating the plans", k, len(plans["parts"]))
        sims.append(run_simulate(Path(part["plan_dir"]), plot=True, force=force))
    tell("simulating the plans", len(plans["parts"]), len(plans["parts"]))
    from tapeplan.render.view import run_view

    views = []
    targets = [manifest_path] + [Path(p["plan_dir"]) for p in plans["parts"]]
    for k, target in enumerate(targets):
        tell("drawing the scenes", k, len(targets))
        views.append(run_view(target, force=force))
    tell("drawing the scenes", len(targets), len(targets))
    parts = []
    for split, plan, sim in zip(manifest["splitting"]["parts"], plans["parts"], sims):
        parts.append({"part": plan["part"], "length_mm": split.get("length_mm", manifest["length_mm"]),
                      "plan_dir": plan["plan_dir"], "scores": plan["chosen"]["scores"],
                      "duration_s": plan["duration_s"], "passed": sim["passed"], "failed": sim["failed"],
                      "application": sim["application"]})
    pictures = [(out_dir / mapped["files"]["plot_png"]).as_posix()]
    pictures += [(Path(p["plan_dir"]) / "sim.png").as_posix() for p in plans["parts"]]
    pictures += [p for v in views for p in (v["glb"], v["png"])]
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.demo", "out_dir": out_dir.as_posix(),
            "passed": all(s["passed"] for s in sims), "tape": mapped["tape"], "length_mm": mapped["length_mm"],
            "max_abs_strain": mapped["strain"]["max_abs_strain"], "strain_limit": mapped["strain"]["limit"],
            "roll_reach_ok": mapped["roll_reach"]["ok"], "parts": parts, "pictures": pictures,
            "files": [(out_dir / f).as_posix() for f in _map_outputs(manifest)]
            + [p["plan_dir"] for p in plans["parts"]],
            "map": mapped, "startpose": plans, "simulate": sims}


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



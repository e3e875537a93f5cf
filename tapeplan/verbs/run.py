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
from tapeplan.geometry.mapping import DEFAULT_SURFACE, MappedPath, find_start, map_path, sample_positions
from tapeplan.geometry.mesh import SurfaceMesh, load_mesh
from tapeplan.formats.documents import FRAMES_CSV_COMMENT, PATH_CSV_COMMENT, path_csv_columns
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.files import AtomicOutputs, read_csv_columns, write_csv, write_json
from tapeplan.formats.tape import Tape, load_tape, tape_document
from tapeplan.geometry.unroll import DEFAULT_TOLERANCE_MM as UNROLL_TOLERANCE_MM
from tapeplan.verbs.simulate import run_simulate
from tapeplan.verbs.startpose import run_startpose


#: Width written to an unrolled tape file when --width is not given (the file needs one), mm.
DEFAULT_UNROLL_WIDTH_MM = 20.0


def _rel(path: Path | None) -> str | None:
    return None if path is None else Path(path).as_posix()



def tape_edges(mesh: SurfaceMesh, surface: str, s: np.ndarray, x: np.ndarray, frame: np.ndarray,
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
    left, right = edge_points(mesh, surface, x, across, half_width_mm, hints)
    # The cut edges' own arc length: ∫ (1 ∓ κg w/2) ds = s ∓ (w/2) Δφ, as φ = ∫ κg ds (the
    # path turns by φ against the parallel frame).  The controller path's own κg, not the
    # design's: the C³ spline rounds a curvature jump over a few mm, and the design's edges
    # would show that rounding as a strain of several % on a plane.
    turn = np.asarray(phi) - phi[0]
    eps_left = edge_strain(s - half_width_mm * turn, left, left)[0]
    eps_right = edge_strain(s + half_width_mm * turn, right, right)[0]
    return left, right, eps_left, eps_right


def frames_table(mesh: SurfaceMesh, surface: str, tape: Tape, cpath, mp: MappedPath) -> tuple[list, dict, dict]:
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
    left, right, eps_left, eps_right = tape_edges(mesh, surface, s, x, frame, q["phi"], 0.5 * tape.width_mm,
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
    cols, q, strain = frames_table(mesh, mp.surface, tape, cpath, mp)
    fine = map_path(mesh, tape.path, start, step_mm=mp.step_mm / 4, surface=mp.surface)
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
            pcols, pq, pstrain = frames_table(mesh, mp.surface, tape, sub, mp)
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
        "surface": mp.surface,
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
    mp = map_path(mesh, tape.path, start, step_mm=step_mm, surface=surface)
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
    from tapeplan.geometry.unroll import (outline_polygon, path_ends, unroll_points, unroll_points_flat, write_outline_dxf,
                         write_outline_svg)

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
    pts = np.column_stack((cols["x"], cols["y"], cols["z"]))
    try:
        ends = path_ends(mesh, cols)  # map's path.csv: exact end tangents and curvatures
        planar, report = (unroll_points_flat if surface == "flat" else unroll_points)(
            mesh, pts, tolerance_mm=tolerance_mm, ends=ends)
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

"""The verbs as functions: load inputs, call the stages, write the files, return a summary.

The CLI (:mod:`tapeplan.cli`) only parses options and prints what these return.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml

from . import FORMAT_VERSION, __version__
from .errors import GeometryError, InputError
from .mapping import DEFAULT_SURFACE, MappedPath, find_start, map_path
from .mesh import SurfaceMesh, load_mesh
from .fileio import AtomicOutputs, read_csv_columns, write_csv, write_json
from .tape import Tape, load_tape, tape_document

FRAMES_CSV_COMMENT = (f"tapeplan frames.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,geodesic "
                      "in mm; e1,e2,e3 (parallel contact frame, eq. (16)/(38)) unit; kappa_g in 1/mm; phi in rad; "
                      "strain_left/right (tape edges at +e2/-e2) dimensionless")
PATH_CSV_COMMENT = (f"tapeplan path.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,"
                    "geodesic in mm; kappa_g in 1/mm; n (surface normal), t (tangent) unit; face index")


#: Width written to an unrolled tape file when --width is not given (the file needs one), mm.
DEFAULT_UNROLL_WIDTH_MM = 20.0


def _rel(path: Path | None) -> str | None:
    return None if path is None else Path(path).as_posix()


def path_csv_columns(mp: MappedPath) -> list:
    f9, f12 = "%.9f", "%.12f"
    return [("p", mp.p, f9), ("x", mp.points[:, 0], f9), ("y", mp.points[:, 1], f9),
            ("z", mp.points[:, 2], f9), ("nx", mp.normals[:, 0], f12), ("ny", mp.normals[:, 1], f12),
            ("nz", mp.normals[:, 2], f12), ("tx", mp.tangents[:, 0], f12),
            ("ty", mp.tangents[:, 1], f12), ("tz", mp.tangents[:, 2], f12),
            ("kappa_g", mp.kappa_g, "%.12e"), ("lateral", mp.lateral, f9),
            ("geodesic", mp.geodesic, f9), ("face", mp.faces, "%d")]


def frames_table(mesh: SurfaceMesh, surface: str, tape: Tape, cpath, mp: MappedPath) -> tuple[list, dict, dict]:
    """frames.csv columns (1 mm rows), path quantities and the strain summary of a controller path.

    The mapped path ``mp`` gives each row a nearby face, so surface look-ups stay local.
    """
    from scipy.spatial import cKDTree

    from .controller_path import parallel_contact_frame, path_quantities
    from .strain import edge_points, edge_strain, strain_summary

    s = np.append(np.arange(0.0, cpath.length_mm, 1.0), cpath.length_mm)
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
    left, right = edge_points(mesh, surface, x, frame[:, 1], 0.5 * tape.width_mm, hints)
    eps_left, eps_right = edge_strain(s, left, right)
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
    from .controller_path import controller_path, interpolation_quality, spline_document
    from .splitting import split_path

    cpath = controller_path(mp.p, mp.points, mp.normals)
    cols, q, strain = frames_table(mesh, mp.surface, tape, cpath, mp)
    fine = map_path(mesh, tape.path, start, step_mm=mp.step_mm / 4, surface=mp.surface)
    quality = interpolation_quality(cpath, fine.p, fine.points, fine.normals)
    from .roll_reach import core_collisions, reach_summary

    roll = cell.roll
    hits = core_collisions(mesh, roll.radius_mm, roll.length_mm, roll.layer_thickness_mm, q["points"],
                           q["frame"][:, 1], q["frame"][:, 2])
    reach = reach_summary(q["s"], hits, roll)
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
                         "controller_path": spline_document(sub)})
            part_tables.append(pcols)
    for part in parts:
        part.pop("rows")
    extra = {"controller_path": spline_document(cpath), "quality": quality, "strain": strain,
             "roll_reach": reach,
             "lateral_range_mm": [float(q["lateral"].min()), float(q["lateral"].max())],
             "max_abs_phi_rad": float(np.abs(q["phi"]).max()),
             "splitting": {"roll": {"length_mm": cell.roll.length_mm, "radius_mm": cell.roll.radius_mm},
                           "cell": cell.source, "usable_lateral_mm": usable,
                           "max_phi_rad": max_phi_rad, "parts": parts}}
    return cpath, cols, part_tables, extra, q


def map_manifest(tape: Tape, mesh: SurfaceMesh, mp: MappedPath, timings: dict, files: dict) -> dict:
    """The ``NAME.path.json`` manifest of a mapped tape."""
    st = mp.start
    return {
        "kind": "tapeplan.path",
        "tool": {"name": "tapeplan", "version": __version__},
        "units": {"length": "mm", "angle": "rad", "curvature": "1/mm", "time": "s"},
        "tape": {"name": tape.name, "source": _rel(tape.source), "sha256": tape.sha256,
                 "width_mm": tape.width_mm, "planar_length_mm": tape.path.total_length,
                 "path": tape.path_report, "strain_limit": tape.strain_limit},
        "object": {"source": mesh.source, "sha256": mesh.sha256, "units": mesh.units,
                   "vertices": int(len(mesh.vertices)), "faces": mesh.n_faces, "repairs": mesh.repairs},
        "surface": mp.surface,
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
        "timings": timings,
    }


def summary_of(manifest: dict, keys=("tape", "surface", "length_mm", "faces_crossed", "files", "timings")) -> dict:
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
            max_phi_deg: float = 60.0, plot: bool = False) -> dict:
    """``tapeplan map``: tape + mesh → NAME.path.csv and NAME.path.json in out_dir."""
    t0 = time.perf_counter()
    from .cell import load_cell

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
    out_dir = Path(out_dir) if out_dir is not None else Path(".")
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
            from .plot import plot_tape

            files["plot_png"] = f"{tape.name}.png"
            plot_tape(out.path(files["plot_png"]), mesh, tape.name, tape.width_mm, q, *q["edges"],
                      [p["from_mm"] for p in extra["splitting"]["parts"][1:]], tape.strain_limit)
        timings["write_s"] = time.perf_counter() - t5
        manifest = map_manifest(tape, mesh, mp, {k: round(v, 6) for k, v in timings.items()}, files)
        manifest.update(extra)
        write_json(out.path(files["manifest"]), manifest)
    summary = summary_of(manifest)
    summary["out_dir"] = out_dir.as_posix()
    summary["written"] = [f.name for f in out.finals]
    return summary


def run_unroll(path_csv: Path, object_file: Path, out_yaml: Path, dxf: Path | None = None,
               width_mm: float | None = None, name: str | None = None, units: str = "mm",
               flip_normals: bool = False, spacing_mm: float = 1.0, surface: str = DEFAULT_SURFACE,
               tolerance_mm: float = 0.5) -> dict:
    """``tapeplan unroll``: 3D path CSV (x, y, z) on a mesh → planar tape YAML (+ DXF outline)."""
    from .unroll import outline_polygon, unroll_points, unroll_points_flat, write_outline_dxf

    path_csv = Path(path_csv)
    cols = read_csv_columns(path_csv)
    missing = [c for c in ("x", "y", "z") if c not in cols]
    if missing:
        raise InputError(f"{path_csv}: column {missing[0]} is missing (needs x, y, z)")
    if width_mm is not None and not (width_mm > 0 and np.isfinite(width_mm)):
        raise InputError(f"--width must be a positive number of mm (got {width_mm})")
    if not (tolerance_mm > 0 and np.isfinite(tolerance_mm)):
        raise InputError(f"--tolerance must be a positive number of mm (got {tolerance_mm})")
    if dxf is not None and width_mm is None:
        raise InputError("--dxf needs --width (the tape width in mm) for the cut outline")
    mesh = load_mesh(object_file, units=units, flip_normals=flip_normals)
    pts = np.column_stack((cols["x"], cols["y"], cols["z"]))
    try:
        planar, report = (unroll_points_flat if surface == "flat" else unroll_points)(
            mesh, pts, tolerance_mm=tolerance_mm)
    except (InputError, GeometryError) as exc:
        raise type(exc)(f"{path_csv}: {exc}")
    L = planar.total_length
    p = np.linspace(0.0, L, max(2, int(np.ceil(L / spacing_mm)) + 1))
    centre = planar.position(p)
    name = name or Path(out_yaml).name.split(".")[0]
    doc = tape_document(name, width_mm if width_mm is not None else DEFAULT_UNROLL_WIDTH_MM, centre)
    doc["unrolled"] = {"from": path_csv.as_posix(), "object": Path(object_file).as_posix(),
                       "object_sha256": mesh.sha256, "surface": surface, "format_version": FORMAT_VERSION}
    out_yaml = Path(out_yaml)
    with AtomicOutputs(out_yaml.parent) as out:
        tmp = out.path(out_yaml.name)
        tmp.write_text("# tapeplan unroll: planar tape path (mm) from " + path_csv.as_posix() + "\n"
                       + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
        if dxf is not None:
            write_outline_dxf(out.path(Path(dxf)), outline_polygon(planar, width_mm), centre, name)
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.unroll", "tape": name, "surface": surface,
            "length_mm": L, "points": int(len(p)), "max_abs_kappa_g": report["max_abs_kappa_g"],
            "files": [f.as_posix() for f in out.finals]}


def bundled_example() -> Path:
    """The demo tape (the repository's tapes/dome-mixed.yaml)."""
    root = Path(__file__).resolve().parent.parent
    tape = root / "tapes" / "dome-mixed.yaml"
    if not tape.exists():
        raise InputError(f"{tape}: the bundled example is missing (run from a source checkout)")
    return tape


def run_demo(out_dir: Path | None = None) -> dict:
    """``tapeplan demo``: the pipeline on the bundled example (so far: map, with its picture)."""
    out_dir = Path(out_dir) if out_dir is not None else Path("tapeplan-demo")
    summary = run_map(bundled_example(), out_dir=out_dir, plot=True)
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.demo", "map": summary,
            "out_dir": out_dir.as_posix()}

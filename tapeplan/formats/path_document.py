"""The files ``map`` writes: NAME.path.csv, NAME[.partK].frames.csv and the NAME.path.json
manifest — each layout written here and read back here (one column / key spec for both).

Units: mm, rad, 1/mm (as the CSV header comments and the manifest's ``units`` say).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tapeplan import FORMAT_VERSION, __version__
from tapeplan.errors import InputError
from tapeplan.formats.cell_file import mount_document, parse_mount
from tapeplan.formats.files import read_csv_columns, read_json_document, to_jsonable
from tapeplan.formats.stamp import file_sha256
from tapeplan.geometry.surface_models import DEFAULT_SURFACE
from tapeplan.path.roll_reach import bridging_warning
from tapeplan.robot.cell import Mount

if TYPE_CHECKING:  # (records only named in signatures: reading a manifest needs no tracer, no spline)
    from tapeplan.formats.tape import Tape
    from tapeplan.geometry.mapping import MappedPath
    from tapeplan.geometry.mesh import SurfaceMesh
    from tapeplan.path.stage import ControllerStage, PathRows

FRAMES_CSV_COMMENT = (f"tapeplan frames.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,geodesic "
                      "in mm; e1,e2,e3 (parallel contact frame, eq. (16)/(38)) unit; kappa_g in 1/mm; phi in rad; "
                      "strain_left/right (tape edges at +e2/-e2) dimensionless")
PATH_CSV_COMMENT = (f"tapeplan path.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,"
                    "geodesic in mm; kappa_g in 1/mm; n (surface normal), t (tangent) unit; face index")
#: frames.csv: the parallel contact frame's columns, rows e1, e2, e3 of each (3, 3) frame.
FRAME_COLUMNS = [[f"{e}{c}" for c in "xyz"] for e in ("e1", "e2", "e3")]

_F9, _F12 = "%.9f", "%.12f"


def path_csv_columns(mp: MappedPath) -> list:
    """path.csv: the mapped samples (name, values, printf format)."""
    return [("p", mp.p, _F9), ("x", mp.points[:, 0], _F9), ("y", mp.points[:, 1], _F9),
            ("z", mp.points[:, 2], _F9), ("nx", mp.normals[:, 0], _F12), ("ny", mp.normals[:, 1], _F12),
            ("nz", mp.normals[:, 2], _F12), ("tx", mp.tangents[:, 0], _F12),
            ("ty", mp.tangents[:, 1], _F12), ("tz", mp.tangents[:, 2], _F12),
            ("kappa_g", mp.kappa_g, "%.12e"), ("lateral", mp.lateral, _F9),
            ("geodesic", mp.geodesic, _F9), ("face", mp.faces, "%d")]


def frames_csv_columns(rows: PathRows) -> list:
    """frames.csv: the controller path every millimetre (name, values, printf format)."""
    q, x, frame = rows.quantities, rows.points, rows.frame
    cols = [("p", rows.s, _F9), ("x", x[:, 0], _F9), ("y", x[:, 1], _F9), ("z", x[:, 2], _F9)]
    for i, names in enumerate(FRAME_COLUMNS):
        cols += [(name, frame[:, i, k], _F12) for k, name in enumerate(names)]
    cols += [("kappa_g", q.kappa_g, "%.12e"), ("phi", q.phi, _F12), ("lateral", q.lateral, _F9),
             ("geodesic", q.geodesic, _F9)]
    cols += [("strain_left", rows.edges.strain_left, "%.9e"), ("strain_right", rows.edges.strain_right, "%.9e")]
    return cols


def read_frames(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre points (n, 3) mm, parallel contact frames (n, 3, 3) and φ (n,) rad of a frames.csv
    (whose edge strains are NaN where a tape edge left the part: map writes them so)."""
    cols = read_csv_columns(path, unknown_allowed={"strain_left", "strain_right"})
    need = ["x", "y", "z"] + [c for names in FRAME_COLUMNS for c in names] + ["phi"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputError(f"{path}: columns {', '.join(missing)} are missing (not a frames.csv of tapeplan map)")
    x = np.column_stack([cols[c] for c in "xyz"])
    frame = np.stack([np.column_stack([cols[c] for c in names]) for names in FRAME_COLUMNS], axis=1)
    if len(x) < 2:
        raise InputError(f"{path}: needs at least two rows")
    return x, frame, cols["phi"]


def part_frames_csv(tape_name: str, k: int) -> str:
    """The frames.csv of part k (from 1) of a split tape."""
    return f"{tape_name}.part{k}.frames.csv"


def _range(values: np.ndarray) -> list[float]:
    return [float(values.min()), float(values.max())]


def _part_entries(stage: ControllerStage, tape_name: str) -> list[dict]:
    from tapeplan.path.controller_path import spline_document

    entries = []
    split = len(stage.parts) > 1
    for k, part in enumerate(stage.parts, start=1):
        p = part.part
        entry = {"from_mm": p.from_mm, "to_mm": p.to_mm, "ends_because": p.ends_because}
        if split:
            q = part.rows.quantities
            entry.update(length_mm=part.path.length_mm, lateral_range_mm=_range(q.lateral),
                         max_abs_phi_rad=float(np.abs(q.phi).max()), strain=part.rows.strain)
        entry["roll_bridging"] = part.bridging
        if split:
            entry.update(controller_path=spline_document(part.path), frames_csv=part_frames_csv(tape_name, k))
        entries.append(entry)
    return entries


def path_document(tape: Tape, mesh: SurfaceMesh, mp: MappedPath, stage: ControllerStage, files: dict,
                  roll, cell_source: str, max_phi_rad: float, flip_normals: bool, step_tolerance_mm: float,
                  inputs_sha256: str, mounting: dict | None = None) -> dict:
    """The ``NAME.path.json`` manifest of a mapped tape (JSON-ready; ``roll`` is the cell's;
    ``mounting``: :func:`mounting_entry` of the mount check)."""
    from tapeplan.path.controller_path import spline_document

    st = mp.start
    q = stage.rows.quantities
    return {
        "kind": "tapeplan.path",
        "tool": {"name": "tapeplan", "version": __version__},
        "units": {"length": "mm", "angle": "rad", "curvature": "1/mm", "time": "s"},
        "tape": {"name": tape.name, "source": None if tape.source is None else Path(tape.source).as_posix(),
                 "sha256": tape.sha256, "width_mm": tape.width_mm, "planar_length_mm": tape.path.total_length,
                 "path": tape.path_report, "strain_limit": tape.strain_limit,
                 "mount": mount_document(tape.placement.mount)},
        # absolute, as in plan.json: startpose and view run from any directory (and still
        # look next to the manifest when the mesh has moved with it)
        "object": {"source": Path(mesh.source).resolve().as_posix(), "sha256": mesh.sha256, "units": mesh.units,
                   "vertices": int(len(mesh.vertices)), "faces": mesh.n_faces, "repairs": mesh.repairs,
                   "flip_normals": flip_normals, "step_tolerance_mm": step_tolerance_mm},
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
        "controller_path": spline_document(stage.path),
        "quality": stage.quality,
        "strain": stage.rows.strain,
        "roll_reach": stage.roll_reach,
        "lateral_range_mm": _range(q.lateral),
        "max_abs_phi_rad": float(np.abs(q.phi).max()),
        "splitting": {"roll": {"length_mm": roll.length_mm, "radius_mm": roll.radius_mm},
                      "cell": cell_source, "usable_lateral_mm": stage.usable_lateral_mm,
                      "max_phi_rad": max_phi_rad, "parts": _part_entries(stage, tape.name)},
        **({"mounting": mounting} if mounting is not None else {}),
        "inputs_sha256": inputs_sha256,
    }


def mounting_entry(check) -> dict:
    """The manifest's ``mounting``: the mount used (xyz mm, rpy deg, from the tape or the cell),
    the mount point and frame in O, and the checks' numbers and warnings (robot.mounting)."""
    return {"xyz_mm": list(check.xyz_mm), "rpy_deg": list(check.rpy_deg), "from": check.source,
            "point_mm": check.point_mm.tolist(), "axes_in_object": check.axes.T.tolist(),
            "outside_part_mm": check.outside_mm, "start_normal_angle_deg": check.start_normal_angle_deg,
            "warnings": list(check.warnings)}


def path_outputs(doc: dict) -> list[str]:
    """The files a path manifest names (for skipping unchanged work)."""
    return list(doc["files"].values()) + [p["frames_csv"] for p in doc["splitting"]["parts"] if "frames_csv" in p]


def path_summary(doc: dict) -> dict:
    """The ``--json`` summary of ``map`` from its manifest (fresh or up to date)."""
    out = {"format_version": FORMAT_VERSION, "kind": doc["kind"]}
    for k in ("tape", "surface", "length_mm", "faces_crossed", "files"):
        v = doc[k]
        out[k] = v["name"] if k == "tape" else v
    out["start_mm"] = doc["start"]["point_mm"]
    if "splitting" in doc:
        out["parts"] = len(doc["splitting"]["parts"])
    for key in ("quality", "strain", "roll_reach"):
        if key in doc:
            out[key] = doc[key]
    out["end_mm"] = doc["end"]["point_mm"]
    out["repairs"] = doc["object"]["repairs"]
    if "mounting" in doc:
        out["mounting"] = doc["mounting"]
    parts = doc.get("splitting", {}).get("parts", [])
    out["warnings"] = list(doc.get("mounting", {}).get("warnings", [])) + [
        (f"part {k}: " if len(parts) > 1 else "") + w
        for k, p in enumerate(parts, start=1) for w in bridging_warning(p.get("roll_bridging"))]
    return out


# -- reading it back -----------------------------------------------------------------------------

@dataclass(frozen=True)
class MeshReference:
    """The part's mesh a manifest or plan names: its file as written (``source``; absolute, as
    map and startpose write it), its sha256, and how it is read (units, flip_normals,
    step_tolerance_mm)."""

    source: str
    sha256: str
    units: str = "mm"
    flip_normals: bool = False
    step_tolerance_mm: float = 0.01


@dataclass(frozen=True)
class DocumentPart:
    """One part of a mapped tape as the manifest has it: its label (NAME or NAME.partK), the
    controller path's spline document, the roll-bridging report, its length (mm) and frames.csv."""

    label: str
    controller_path: dict
    roll_bridging: dict | None
    length_mm: float
    frames_csv: str | None


@dataclass(frozen=True)
class PathDocument:
    """A NAME.path.json as the later verbs need it."""

    file: Path
    tape_name: str
    tape_sha256: str
    tape_width_mm: float  # as written (plan.json copies it)
    mount: Mount | None  # the tape's placement.mount
    object: MeshReference
    surface: str
    length_mm: float
    parts: tuple[DocumentPart, ...]
    #: the files the manifest names, relative to its directory
    outputs: tuple[str, ...]
    #: the mount map used and checked (xyz_mm, rpy_deg, point_mm, …; None in older manifests)
    mounting: dict | None = None
    #: the mount map used (the tape's, else the cell's; None in older manifests)
    mount_used: Mount | None = None
    #: the tape's start normal on the part (unit, in O; None in older manifests)
    start_normal: tuple | None = None
    #: sha256 of the manifest file (what a plan's inputs digest names; None: not from a file)
    sha256: str | None = None


def mesh_reference(doc: dict, where: Path) -> MeshReference:
    """The ``object`` entry of a path or plan document."""
    try:
        obj = doc["object"]
        return MeshReference(source=str(obj["source"]), sha256=str(obj["sha256"]), units=obj.get("units", "mm"),
                             flip_normals=bool(obj.get("flip_normals", False)),
                             step_tolerance_mm=float(obj.get("step_tolerance_mm", 0.01)))
    except (KeyError, TypeError, AttributeError, ValueError):
        raise InputError(f"{where}: object.source or object.sha256 is missing")


def resolve_mesh(ref: MeshReference, near: Path) -> Path:
    """The mesh file of ``ref``: as written, else next to ``near`` (the manifest, or the plan
    directory); sha256 checked."""
    src = Path(ref.source)
    for cand in (src, Path(near).parent / src, Path(near).parent / src.name):
        if cand.is_file():
            if file_sha256(cand) != ref.sha256:
                raise InputError(f"{cand}: the part's mesh changed since {Path(near).name} was made "
                                 "(sha256 mismatch); run the verb that made it again")
            return cand
    raise InputError(f"{near}: the part's mesh {src} is not found")


def _mount_used(mounting, path_json) -> Mount | None:
    if mounting is None:
        return None
    return parse_mount({"xyz": mounting.get("xyz_mm"), "rpy": mounting.get("rpy_deg")}, f"{path_json}: mounting")


def _start_normal(doc: dict):
    n = (doc.get("start") or {}).get("normal")
    try:
        v = tuple(float(a) for a in n)
    except (TypeError, ValueError):
        return None
    return v if len(v) == 3 and all(np.isfinite(v)) and any(v) else None


def manifest_tape_name(path_json: Path) -> str | None:
    """The tape name a path manifest gives, or None when it is not one (read_path_document
    then says what is wrong with it)."""
    try:
        return json.loads(Path(path_json).read_text(encoding="utf-8"))["tape"]["name"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        return None


def read_path_document(path_json: Path) -> PathDocument:
    """A NAME.path.json written by ``tapeplan map``, checked for what startpose and view need."""
    path_json = Path(path_json)
    doc = read_json_document(path_json, "tapeplan.path", ("tape", "object", "controller_path", "splitting"),
                             "not a JSON file written by tapeplan map",
                             "not a path manifest (kind must be 'tapeplan.path'); run tapeplan map first")
    return path_record(doc, path_json, file_sha256(path_json))


def path_record(doc: dict, path_json: Path, sha256: str | None = None) -> PathDocument:
    """The record of a path manifest document as read from ``path_json``, or as ``map`` made it
    to be written there (taken as the file will hold it: numbers rounded as written, so that
    what is planned from it is what is planned from the file); ``sha256``: the file's
    (``formats/stamp.document_sha256`` of a document not yet written)."""
    doc = to_jsonable(doc)
    try:
        tape, entries = doc["tape"], doc["splitting"]["parts"]
        name = tape["name"]
        if len(entries) <= 1:
            parts = (DocumentPart(label=name, controller_path=doc["controller_path"],
                                  roll_bridging=entries[0].get("roll_bridging") if entries else None,
                                  length_mm=entries[0].get("length_mm", doc["length_mm"]) if entries
                                  else doc["length_mm"],
                                  frames_csv=(doc.get("files") or {}).get("frames_csv")),)
        else:
            parts = tuple(DocumentPart(label=f"{name}.part{k}", controller_path=p["controller_path"],
                                       roll_bridging=p.get("roll_bridging"), length_mm=p["length_mm"],
                                       frames_csv=p.get("frames_csv")) for k, p in enumerate(entries, start=1))
        return PathDocument(file=path_json, tape_name=name, tape_sha256=tape["sha256"],
                            tape_width_mm=tape["width_mm"],
                            mount=parse_mount(tape.get("mount"), f"{path_json}: tape.mount"),
                            object=mesh_reference(doc, path_json), surface=doc.get("surface", DEFAULT_SURFACE),
                            length_mm=float(doc["length_mm"]), parts=parts, outputs=tuple(path_outputs(doc)),
                            mounting=doc.get("mounting"), mount_used=_mount_used(doc.get("mounting"), path_json),
                            start_normal=_start_normal(doc), sha256=sha256)
    except (KeyError, TypeError, AttributeError, ValueError):
        raise InputError(f"{path_json}: the tape, splitting or length fields are malformed")

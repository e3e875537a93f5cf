"""The files tapeplan writes and reads back: CSV layouts (columns, formats, header comments)
and the JSON documents (path.json, plan.json), each with one reader that checks what the next
verb needs.

Units as the headers say: mm, rad, N, N·m, s.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION
from tapeplan.errors import InputError
from tapeplan.formats.files import read_csv_columns, read_input_bytes
from tapeplan.formats.stamp import file_sha256
from tapeplan.geometry.mapping import MappedPath


FRAMES_CSV_COMMENT = (f"tapeplan frames.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,geodesic "
                      "in mm; e1,e2,e3 (parallel contact frame, eq. (16)/(38)) unit; kappa_g in 1/mm; phi in rad; "
                      "strain_left/right (tape edges at +e2/-e2) dimensionless")


PATH_CSV_COMMENT = (f"tapeplan path.csv format_version={FORMAT_VERSION}; units: p,x,y,z,lateral,"
                    "geodesic in mm; kappa_g in 1/mm; n (surface normal), t (tangent) unit; face index")


def path_csv_columns(mp: MappedPath) -> list:
    f9, f12 = "%.9f", "%.12f"
    return [("p", mp.p, f9), ("x", mp.points[:, 0], f9), ("y", mp.points[:, 1], f9),
            ("z", mp.points[:, 2], f9), ("nx", mp.normals[:, 0], f12), ("ny", mp.normals[:, 1], f12),
            ("nz", mp.normals[:, 2], f12), ("tx", mp.tangents[:, 0], f12),
            ("ty", mp.tangents[:, 1], f12), ("tz", mp.tangents[:, 2], f12),
            ("kappa_g", mp.kappa_g, "%.12e"), ("lateral", mp.lateral, f9),
            ("geodesic", mp.geodesic, f9), ("face", mp.faces, "%d")]


TRAJECTORY_CSV_COMMENT = (f"tapeplan trajectory.csv format_version={FORMAT_VERSION}; desired path coordinates at "
                          "Ts; units: t s, phase 1 contact establishment / 2 application / 3 release, "
                          "xi1..xi3 mm, xi4..xi6 rad, dxi mm/s and rad/s, ddxi mm/s^2 and rad/s^2")


JOINTS_CSV_COMMENT = (f"tapeplan joints.csv format_version={FORMAT_VERSION}; kinematically simulated joint "
                      "trajectory; units: t s, phase 1/2/3, q rad, dq rad/s, xi1..xi3 mm (the path coordinates "
                      "it follows: the part pressed onto the roll)")


APPROACH_CSV_COMMENT = (f"tapeplan approach.csv format_version={FORMAT_VERSION}; time-optimal motion from the "
                        "cell's home pose to q_start; units: t s, q rad, dq rad/s")


def read_path_manifest(path_json: Path) -> dict:
    """A NAME.path.json written by ``tapeplan map``, checked for what startpose needs."""
    path_json = Path(path_json)
    try:
        doc = json.loads(read_input_bytes(path_json).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise InputError(f"{path_json}: not a JSON file written by tapeplan map")
    if not isinstance(doc, dict) or doc.get("kind") != "tapeplan.path":
        raise InputError(f"{path_json}: not a path manifest (kind must be 'tapeplan.path'); run tapeplan map first")
    if doc.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path_json}: format_version {doc.get('format_version')!r} is not {FORMAT_VERSION}")
    for key in ("tape", "object", "controller_path", "splitting"):
        if key not in doc:
            raise InputError(f"{path_json}: the field {key!r} is missing")
    return doc


def resolve_object(manifest: dict, path_json: Path) -> Path:
    """The mesh a map manifest or a plan names: as written, else next to ``path_json`` (the
    manifest, or the plan directory); sha256 checked."""
    src = Path(manifest["object"]["source"])
    for cand in (src, Path(path_json).parent / src, Path(path_json).parent / src.name):
        if cand.is_file():
            if file_sha256(cand) != manifest["object"]["sha256"]:
                raise InputError(f"{cand}: the part's mesh changed since {Path(path_json).name} was made "
                                 "(sha256 mismatch); run the verb that made it again")
            return cand
    raise InputError(f"{path_json}: the part's mesh {src} is not found")


SIM_CSV_COMMENT = (f"tapeplan sim.csv format_version={FORMAT_VERSION}; closed-loop simulation every 1 ms; units: "
                   "t s, phase 1/2/3, e1..e3 mm and e4..e6 rad (xi - xi_d), f1..f3 N and m1..m3 N·m "
                   "(F/T sensor in C(p*), about pi(p*)), fn N (contact normal force), tau1..tau7 N·m")


PLAN_FILES = ("plan.json", "trajectory.csv")


def read_plan(plan_dir: Path) -> dict:
    """plan.json of a plan directory, checked for what a controller needs."""
    plan_dir = Path(plan_dir)
    if not plan_dir.is_dir():
        raise InputError(f"{plan_dir}: not a plan directory (run tapeplan startpose first)")
    for name in PLAN_FILES:
        if not (plan_dir / name).is_file():
            raise InputError(f"{plan_dir}: {name} is missing")
    try:
        plan = json.loads(read_input_bytes(plan_dir / "plan.json").decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise InputError(f"{plan_dir / 'plan.json'}: not valid JSON")
    if not isinstance(plan, dict) or plan.get("kind") != "tapeplan.plan":
        raise InputError(f"{plan_dir / 'plan.json'}: not a plan (kind must be 'tapeplan.plan')")
    if plan.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{plan_dir / 'plan.json'}: format_version {plan.get('format_version')!r} is not "
                         f"{FORMAT_VERSION}")
    for key in ("object", "cell", "q_start_rad", "q0_nullspace_rad", "setup", "impedance", "nullspace",
                "controller_path", "Ts_s", "phases"):
        if key not in plan:
            raise InputError(f"{plan_dir / 'plan.json'}: the field {key!r} is missing")
    for key in ("q_start_rad", "q0_nullspace_rad"):
        v = plan[key]
        if not (isinstance(v, list) and len(v) == 7 and all(isinstance(x, (int, float)) for x in v)):
            raise InputError(f"{plan_dir / 'plan.json'}: {key} must be a list of 7 numbers")
    return plan


def read_trajectory(path: Path, Ts: float) -> dict:
    cols = read_csv_columns(path)
    need = ["t", "phase"] + [f"{p}{i}" for p in ("xi", "dxi", "ddxi") for i in range(1, 7)]
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputError(f"{path}: columns {', '.join(missing)} are missing")
    t = cols["t"]
    if len(t) < 2 or np.abs(np.diff(t) - Ts).max() > 1e-6:
        raise InputError(f"{path}: rows are not every Ts = {Ts} s")
    scale = np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0])  # mm → m for ξ1–ξ3
    out = {"t": t, "phase": cols["phase"].astype(int)}
    for pre in ("xi", "dxi", "ddxi"):
        out[pre] = np.column_stack([cols[f"{pre}{i}"] for i in range(1, 7)]) * scale
    return out


def sim_columns(log) -> list:
    e, f, tau = np.asarray(log.e), np.asarray(log.force_c), np.asarray(log.tau)
    scale = np.array([1000.0, 1000.0, 1000.0, 1.0, 1.0, 1.0])
    cols = [("t", np.asarray(log.t), "%.6f"), ("phase", np.asarray(log.phase), "%d")]
    cols += [(f"e{i + 1}", e[:, i] * scale[i], "%.6g") for i in range(6)]
    cols += [(n, f[:, i], "%.6g") for i, n in enumerate(("f1", "f2", "f3", "m1", "m2", "m3"))]
    cols += [("fn", np.asarray(log.normal), "%.6g")]
    cols += [(f"tau{i + 1}", tau[:, i], "%.6g") for i in range(7)]
    return cols


def read_frames(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Centre points x (n, 3, mm) and parallel contact frames (n, 3, 3; rows e1, e2, e3) of a frames.csv."""
    cols = read_csv_columns(path)
    need = ["x", "y", "z"] + [f"e{i}{c}" for i in (1, 2, 3) for c in "xyz"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputError(f"{path}: columns {', '.join(missing)} are missing (not a frames.csv of tapeplan map)")
    x = np.column_stack([cols[c] for c in "xyz"])
    frame = np.stack([np.column_stack([cols[f"e{i}{c}"] for c in "xyz"]) for i in (1, 2, 3)], axis=1)
    if len(x) < 2:
        raise InputError(f"{path}: needs at least two rows")
    return x, frame


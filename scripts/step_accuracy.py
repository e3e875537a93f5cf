"""Re-measure docs/accuracy.md's STEP tables: the flat, smooth and design models on closed forms
written as STEP (tests/data/make_step.py) at --step-tolerance 0.01 and 0.5 mm, and the shared
featuretype part; then the design model on free-form parts (a 320 × 220 mm B-spline panel and
its NURBS sibling written with OpenCASCADE, tests/data/realparts/hood.stp) on the faces' own
B-splines and on the patch fallback (the B-splines left out, as without OpenCASCADE's
bindings), against OpenCASCADE's own surface (tests/bspline_reference.py); printed as markdown.

    python scripts/step_accuracy.py [OUT_DIR]

Takes about two minutes on two cores.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tapeplan.errors import TapeplanError  # noqa: E402
from tapeplan.formats.mesh_file import load_mesh  # noqa: E402
from tapeplan.geometry.creases import CreaseRule, first_crease  # noqa: E402
from tapeplan.geometry.mapping import find_start  # noqa: E402
from tapeplan.geometry.planar import planar_path_from_pieces  # noqa: E402
from tapeplan.geometry.surface_models import surface_model  # noqa: E402
from tapeplan.verbs.map import run_map  # noqa: E402
from tapeplan.verbs.unroll import run_unroll  # noqa: E402

_spec = importlib.util.spec_from_file_location("make_step", ROOT / "tests" / "data" / "make_step.py")
make_step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_step)

R, BETA = 30.0, math.radians(50.0)
CONE = [((0, 0), None), ((20, 0), None), ((10, 40), None), ((0, 40), None)]
SPHERE = [((0, -15), None), ((20, -15), (0, 0)), ((15, 20), None), ((0, 20), None)]
CREASE = [((0, 0), None), ((R, 0), None), ((R, 40), None), ((20, 60), None), ((0, 60), None)]
RULE = CreaseRule(math.radians(23.3), 1.68)
MODELS, TOLERANCES = ("flat", "smooth", "design"), (0.01, 0.5)


def trace(mesh, surface, start, direction, path, n=81):
    m = surface_model(mesh, surface)
    st = find_start(mesh, np.asarray(start, float), np.asarray(direction, float), 1.0)
    return m.trace(path, st, np.linspace(0.0, path.total_length, n))


def helix(mesh, surface):
    res = trace(mesh, surface, (R, 0, 10), (0, math.sin(BETA), math.cos(BETA)), planar_path_from_pieces([80.0], [0.0], [0.0]))
    s = res.p
    ref = np.column_stack((R * np.cos(s * math.sin(BETA) / R), R * np.sin(s * math.sin(BETA) / R), 10 + s * math.cos(BETA)))
    return np.abs(np.hypot(res.points[:, 0], res.points[:, 1]) - R).max(), np.linalg.norm(res.points - ref, axis=1).max()


def develop_helix(mesh, surface):
    """Unroll (Remark 3 / development) of the exact 80 mm helix sampled every 2 mm: how far the
    planar path is from the straight line it is (lateral and length, mm)."""
    s = np.linspace(0.0, 80.0, 41)
    pts = np.column_stack((R * np.cos(s * math.sin(BETA) / R), R * np.sin(s * math.sin(BETA) / R), 10 + s * math.cos(BETA)))
    try:
        path, _ = surface_model(mesh, surface).unroll(pts, tolerance_mm=1.0)
    except TapeplanError as exc:
        return f"refused: {str(exc)[:30]}…"
    xy = path.position(np.linspace(0.0, path.total_length, 401))
    return f"{max(np.abs(xy[:, 1]).max(), abs(path.total_length - 80.0)):.1e}"


def cone_line(mesh, surface):
    """Distance from the cone and the path's deviation from a straight line in the development."""
    res = trace(mesh, surface, (15, 0, 20), (0, 1, 0.3), planar_path_from_pieces([40.0], [0.0], [0.0]))
    alpha, apex = math.atan(0.25), np.array([0.0, 0.0, 80.0])
    w = res.points - apex
    rho = np.hypot(w[:, 0], w[:, 1])
    off = np.abs(rho * math.cos(alpha) + w[:, 2] * math.sin(alpha))
    slant = np.linalg.norm(w, axis=1)
    psi = np.unwrap(np.arctan2(res.points[:, 1], res.points[:, 0])) * math.sin(alpha)
    d = np.column_stack((slant * np.cos(psi), slant * np.sin(psi)))
    chord = d - d[0]
    u = chord[-1] / np.linalg.norm(chord[-1])
    dev = np.abs(chord[:, 0] * u[1] - chord[:, 1] * u[0]).max()
    return off.max(), max(dev, abs(np.linalg.norm(chord[-1]) - res.p[-1]))


def great_circle(mesh, surface):
    d = np.array([0.0, math.cos(0.3), math.sin(0.3)])
    res = trace(mesh, surface, (25.0, 0, 0), d, planar_path_from_pieces([60.0], [0.0], [0.0]))
    s = res.p[:, None]
    ref = 25.0 * (np.cos(s / 25.0) * [1.0, 0.0, 0.0] + np.sin(s / 25.0) * d)
    return np.abs(np.linalg.norm(res.points, axis=1) - 25.0).max(), np.linalg.norm(res.points - ref, axis=1).max()


def crease_p(mesh, surface):
    b = math.radians(30.0)
    res = trace(mesh, surface, (R, 0, 20), (0, math.sin(b), math.cos(b)), planar_path_from_pieces([50.0], [0.0], [0.0]))
    c = first_crease(res, RULE)
    return math.nan if c is None else abs(c.p_mm - 20.0 / math.cos(b))


def map_and_unroll(part: Path, tol: float, surface: str, work: Path):
    """Largest edge strain of a 60 mm tape round the cylinder at 50°, and the map → unroll error."""
    tape = work / "helix.yaml"
    tape.write_text(yaml.safe_dump({"name": "helix", "width": 20, "path": {"segments": [{"line": 60}]},
                                    "placement": {"object": str(part), "start": [R, 0, 10],
                                                  "direction": [0, math.sin(BETA), math.cos(BETA)]}}))
    out = work / f"{surface}-{tol}"
    try:
        s = run_map(tape, surface=surface, out_dir=out, step_tolerance_mm=tol, force=True)
    except TapeplanError as exc:
        return f"refused: {str(exc)[:40]}…", "—"
    run_unroll(out / "helix.path.csv", part, out / "back.yaml", surface=surface, step_tolerance_mm=tol)
    xy = np.array(yaml.safe_load((out / "back.yaml").read_text())["path"]["points"])  # every 1 mm
    err = max(np.abs(xy[:, 1]).max(), abs(xy[-1, 0] - 60.0))
    return f"{s['strain']['max_abs_strain']:.1e}", f"{err:.1e}"


def freeform_table(out: Path) -> None:
    """Straight and curved tapes on free-form parts: (largest distance from OpenCASCADE's
    surface / from eq. (14) integrated on it) for the B-spline pieces and the patches."""
    from dataclasses import replace

    sys.path.insert(0, str(ROOT / "tests"))
    from bspline_reference import OccSurface, reference_trace, step_faces

    panel, nurbs = out / "panel-320.step", out / "nurbs-panel-320.step"
    make_step.panel_step(panel, size=(320.0, 220.0), crown=20.0, saddle=10.0, thickness=40.0, grid=(9, 7))
    make_step.panel_step(nurbs, size=(320.0, 220.0), crown=20.0, saddle=10.0, thickness=40.0, grid=(9, 7),
                         rational=True)
    hood = ROOT / "tests" / "data" / "realparts" / "hood.stp"
    straight = planar_path_from_pieces([240.0], [0.0], [0.0])
    curved = planar_path_from_pieces([40.0, 300.0 * math.radians(30.0), 40.0], [0.0, 1 / 300, 0.0], [0.0, 1 / 300, 0.0])
    parts = [("320 × 220 B-spline panel", panel, (-120.0, 20.0, 40.0), (1.0, -0.1, 0.0)),
             ("its NURBS sibling", nurbs, (-120.0, 20.0, 40.0), (1.0, -0.1, 0.0)),
             ("hood.stp", hood, (-120.0, 10.0, 60.0), (1.0, -0.1, 0.0))]
    print()
    print("| part | tolerance | triangles | model | straight 240 mm: off / error | line 40, R 300 arc 30°, line 40: "
          "off / error |")
    print("|---|---|---|---|---|---|")
    for label, part, start, direction in parts:
        surfaces = [OccSurface(f) for f in step_faces(part)]
        references = {}
        for tol in TOLERANCES:
            mesh = load_mesh(part, step_tolerance_mm=tol)
            for model_name, m in (("design (B-splines)", mesh),
                                  ("design (patches)", replace(mesh, brep=replace(mesh.brep, freeform=())))):
                cells = []
                for name, path in (("straight", straight), ("curved", curved)):
                    st = find_start(m, np.asarray(start), np.asarray(direction), 60.0)
                    res = surface_model(m, "design").trace(path, st, np.linspace(0.0, path.total_length, 81))
                    top = min(surfaces, key=lambda s: s.project(res.points[len(res.p) // 2])[1])
                    off = max(top.project(x)[1] for x in res.points)
                    if name not in references:  # the B-spline run's start: on the exact surface
                        references[name] = reference_trace(top, path, res.points[0], res.tangents[0],
                                                           res.normals[0], res.p)
                    err = np.linalg.norm(references[name] - res.points, axis=1).max()
                    cells.append(f"{off:.1e} / {err:.1e}")
                print(f"| {label} | {tol} | {mesh.n_faces:,} | {model_name} | " + " | ".join(cells) + " |")


def main(out: Path) -> None:
    files = {"cylinder": make_step.cylinder_step(R, 80.0), "cone": make_step.revolution_step(CONE),
             "sphere": make_step.revolution_step(SPHERE), "crease": make_step.revolution_step(CREASE)}
    paths = {}
    for name, text in files.items():
        paths[name] = out / f"{name}.step"
        paths[name].write_text(text)
    rows = {}
    for tol in TOLERANCES:
        meshes = {name: load_mesh(p, step_tolerance_mm=tol) for name, p in paths.items()}
        for surface in MODELS:
            h, c, g = helix(meshes["cylinder"], surface), cone_line(meshes["cone"], surface), great_circle(meshes["sphere"], surface)
            strain, unroll = map_and_unroll(paths["cylinder"], tol, surface, out)
            rows[(tol, surface)] = [f"{h[0]:.1e} / {h[1]:.1e}", develop_helix(meshes["cylinder"], surface),
                                    f"{c[0]:.1e} / {c[1]:.1e}", f"{g[0]:.1e} / {g[1]:.1e}",
                                    f"{crease_p(meshes['crease'], surface):.1e}", strain, unroll]
    print("| tolerance | model | helix on R 30: off / error | its unroll | cone line: off / development | great "
          "circle: off / error | crease p error | edge strain | map → unroll |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (tol, surface), cells in rows.items():
        print(f"| {tol} | {surface} | " + " | ".join(cells) + " |")
    freeform_table(out)


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            main(Path(tmp))

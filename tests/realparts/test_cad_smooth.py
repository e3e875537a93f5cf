"""The default (smooth) surface model on CAD tessellations (issue 13, point 1).

CAD exports have planes of two triangles or of fans round holes, cylinders of rim-to-rim
slivers, creases between faces.  The smooth model keeps creases sharp (feature edges,
tapeplan/geometry/smooth_features.py): no normal is averaged across one, so planes are their
own triangles and a sliver cylinder's side is a cylinder.  References: the planes, the
cylinder and the planar tape path in closed form; the strain of a tape on a cylinder is 0
(developable).  Before (feature-blind normals) the same meshes were refused: a box's top
10.40 mm, a 64-gon CAD cylinder 6.25 mm "off the mesh"; the numbers are measured here too.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from tapeplan.errors import GeometryError
from tapeplan.formats.files import read_csv_columns
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.mapping import SMOOTH_LIFT_LIMIT_MM, find_start, map_path
from tapeplan.geometry.mesh import prepare_mesh
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.smooth_features import plane_regions
from tapeplan.geometry.smooth_surface import (FEATURE_LIFT_MM, SmoothGeometry, build_smooth_geometry,
                                              face_step_lengths, fitted_vertex_normals, patch_lifts,
                                              phong_coefficients, smooth_corner_normals)
from tapeplan.geometry.surface_models import SmoothSurface, surface_model

from test_creases import DATA, FEATURETYPE_RIM_P, crease_of, plate_with_bore, run_map, write_tape


def prepared(tm: trimesh.Trimesh):
    return prepare_mesh(np.asarray(tm.vertices, float), np.asarray(tm.faces))


def path_points(out: Path, name: str) -> np.ndarray:
    c = read_csv_columns(out / f"{name}.path.csv")
    return np.column_stack((c["x"], c["y"], c["z"]))


def manifest(out: Path, name: str) -> dict:
    return json.loads((out / f"{name}.path.json").read_text())


def sliver_cylinder(radius=40.0, height=100.0, n_top=48, n_bottom=32, phase=0.37):
    """A CATIA-like cylinder: rims of different counts (48 and 32 vertices, the bottom turned by
    0.37 of a step), the side one strip of rim-to-rim slivers (aspect up to 31, a rim vertex
    fanning to several on the other rim), each cap a fan from one of its rim vertices."""
    at = 2 * math.pi * np.arange(n_top) / n_top
    ab = 2 * math.pi * (np.arange(n_bottom) + phase) / n_bottom
    top = np.column_stack((radius * np.cos(at), radius * np.sin(at), np.full(n_top, height)))
    bottom = np.column_stack((radius * np.cos(ab), radius * np.sin(ab), np.zeros(n_bottom)))
    T, B = 0, n_top
    F, i, j = [], 0, 0
    while i < n_top or j < n_bottom:  # advance the rim whose next vertex comes first round the axis
        next_top = at[(i + 1) % n_top] + (2 * math.pi if i + 1 >= n_top else 0.0)
        next_bottom = ab[(j + 1) % n_bottom] + (2 * math.pi if j + 1 >= n_bottom else 0.0)
        if j >= n_bottom or (i < n_top and next_top <= next_bottom):
            F.append((B + j % n_bottom, T + (i + 1) % n_top, T + i % n_top))
            i += 1
        else:
            F.append((B + j % n_bottom, B + (j + 1) % n_bottom, T + i % n_top))
            j += 1
    F += [(T, T + k, T + k + 1) for k in range(1, n_top - 1)]
    F += [(B, B + k + 1, B + k) for k in range(1, n_bottom - 1)]
    mesh = trimesh.Trimesh(np.vstack((top, bottom)), np.array(F), process=True)
    mesh.fix_normals()
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def feature_blind_surface(mesh) -> SmoothSurface:
    """The smooth model as it was before issue 13 point 1: one fitted normal per vertex."""
    P = mesh.vertices[mesh.faces]
    n = fitted_vertex_normals(mesh)[mesh.faces]
    edge = np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2)
    geo = SmoothGeometry(coef=phong_coefficients(P, n), step_mm=face_step_lengths(P, n),
                         min_edge_mm=float(edge.min()), wedge=mesh.faces.copy())
    return SmoothSurface(mesh, geo)


# --------------------------------------------------------------------------- a box of 12 triangles


def test_a_box_of_12_triangles_is_its_own_faces(tmp_path, capsys):
    """Every corner normal is its face's normal, every patch its triangle (lift 0, was up to
    10.40 mm: each corner's normal averaged three faces); a 70 mm tape on the top face maps on
    the plane z = 20 along the closed-form line, with zero lift and zero strain."""
    box = trimesh.creation.box(extents=(100.0, 60.0, 40.0))
    assert len(box.faces) == 12
    mesh = prepared(box)
    n, _, feature = smooth_corner_normals(mesh)
    assert np.abs(n - mesh.face_normals[:, None, :]).max() <= 1e-12
    assert int(feature.sum()) // 2 == 12  # the 12 edges of the box; the 6 face diagonals are not
    assert patch_lifts(mesh.vertices[mesh.faces], n).max() <= 1e-12
    before = patch_lifts(mesh.vertices[mesh.faces], fitted_vertex_normals(mesh)[mesh.faces]).max()
    assert before > 10.0  # measured 10.40 mm
    stl = tmp_path / "box.stl"
    box.export(stl)
    tape = write_tape(tmp_path / "box-top.yaml", stl, (-30.0, 7.0, 20.0), (1, 0, 0), 70.0)
    code, summary, err = run_map(capsys, tape, tmp_path / "out")
    assert code == 0, err
    assert summary["surface"] == "smooth"
    P = path_points(tmp_path / "out", "box-top")
    p = read_csv_columns(tmp_path / "out" / "box-top.path.csv")["p"]
    assert np.abs(P - np.column_stack((-30.0 + p, np.full_like(p, 7.0), np.full_like(p, 20.0)))).max() <= 1e-9
    assert manifest(tmp_path / "out", "box-top")["max_surface_lift_mm"] <= 1e-9
    assert summary["strain"]["max_abs_strain"] <= 1e-9


# --------------------------------------------------------------------------- CAD cylinders


#: trimesh's CAD-style cylinder: r 40, 100 mm, a 64-gon whose side is 128 rim-to-rim triangles
#: (two per quad) and whose caps are fans round a centre vertex.
R_CYL = 40.0


@pytest.fixture(scope="module")
def cad_cylinder():
    return trimesh.creation.cylinder(radius=R_CYL, height=100.0, sections=64)


def radial_error_rad(mesh, n) -> np.ndarray:
    """Angle (rad) between the corner normals of the side faces and the radial direction there."""
    side = np.abs(mesh.face_normals[:, 2]) < 0.5
    P = mesh.vertices[mesh.faces][side]
    radial = np.concatenate((P[..., :2], np.zeros(P.shape[:2] + (1,))), axis=2)
    radial /= np.linalg.norm(radial, axis=2, keepdims=True)
    c = n[side]
    return np.arctan2(np.linalg.norm(np.cross(c, radial), axis=2), np.einsum("fcx,fcx->fc", c, radial))


def test_a_cad_cylinders_slivers_carry_radial_normals(cad_cylinder):
    """The side's corner normals are radial (measured 2e-8 rad: angle weights, each quad a
    quarter turn at its corner; area weights would tilt them by a sixth of the facet angle,
    0.94°), the caps' are the axis; the side's patches lie within the polygon's sagitta of
    the true cylinder (inside by at most 1e-4 mm, where the triangles are 0.048 mm inside it).
    Before, the rim normals averaged the side and the cap: the side lifted 6.25 mm off its
    triangles."""
    mesh = prepared(cad_cylinder)
    n, _, _ = smooth_corner_normals(mesh)
    assert radial_error_rad(mesh, n).max() < 1e-6
    cap = np.abs(mesh.face_normals[:, 2]) > 0.5
    assert np.abs(n[cap] - mesh.face_normals[cap][:, None, :]).max() <= 1e-12
    geo = build_smooth_geometry(mesh)
    side = np.flatnonzero(~cap)
    uv = [(u, v) for u in np.linspace(0, 1, 9) for v in np.linspace(0, 1, 9) if u + v <= 1]
    r = np.array([np.hypot(*(geo.coef[f, 0] + geo.coef[f, 1] * u + geo.coef[f, 2] * v + geo.coef[f, 3] * u * u
                             + geo.coef[f, 4] * u * v + geo.coef[f, 5] * v * v)[:2]) for f in side for u, v in uv])
    sag = R_CYL * (1 - math.cos(math.pi / 64))
    assert r.max() <= R_CYL + 1e-9 and r.min() >= R_CYL - 1e-4 and sag > 0.048
    before = patch_lifts(mesh.vertices[mesh.faces], fitted_vertex_normals(mesh)[mesh.faces])[side].max()
    assert before > 6.0  # measured 6.25 mm


@pytest.mark.parametrize("label, start, direction, length", [
    ("around", (R_CYL, 0.0, 0.0), (0.0, 1.0, 0.0), 200.0),
    ("helix", (R_CYL, 0.0, -30.0), (0.0, 0.8, 0.6), 100.0),
])
def test_a_tape_on_a_cad_cylinders_side_maps_on_the_cylinder(tmp_path, capsys, cad_cylinder, label, start,
                                                              direction, length):
    """Round the side (a circle) and as a helix: exit 0, every point within 1e-4 mm of the true
    cylinder (the triangles lie up to 0.048 mm inside it), edge strain ≤ 2e-4 (closed form 0:
    the cylinder is developable; measured 2.9e-5 round it, 7.9e-5 on the helix)."""
    stl = tmp_path / "cyl.stl"
    cad_cylinder.export(stl)
    tape = write_tape(tmp_path / f"{label}.yaml", stl, start, direction, length)
    code, summary, err = run_map(capsys, tape, tmp_path / "out")
    assert code == 0, err
    assert summary["length_mm"] == pytest.approx(length)
    P = path_points(tmp_path / "out", label)
    assert np.abs(np.hypot(P[:, 0], P[:, 1]) - R_CYL).max() <= 1e-4
    assert summary["strain"]["max_abs_strain"] <= 2e-4


def test_the_lift_limit_refuses_what_the_feature_blind_model_made_of_it(cad_cylinder):
    """The 1 mm lift refusal stays as the safety net: on the smooth model as it was (one normal
    per vertex, averaged across the rims) the same tape round the side is refused, "lies up to
    6.25 mm off the mesh", with the p where it starts; the model now keeps every patch within
    FEATURE_LIFT_MM = 0.5 mm, half of the limit."""
    mesh = prepared(cad_cylinder)
    start = find_start(mesh, (R_CYL, 0.0, 0.0), (0.0, 1.0, 0.0), 1.0)
    line = planar_path_from_pieces([200.0], [0.0], [0.0])
    with pytest.raises(GeometryError, match=r"lies up to 6\.2\d mm off the mesh, beyond 1 mm from p = ") as err:
        map_path(feature_blind_surface(mesh), line, start)
    assert 0.0 <= err.value.p < 200.0
    assert FEATURE_LIFT_MM < SMOOTH_LIFT_LIMIT_MM
    mapped = map_path(surface_model(mesh), line, start)
    assert mapped.max_surface_lift_mm <= 0.05  # the 64-gon's sagitta, 0.048 mm


def test_catia_like_slivers_do_not_pollute_the_strain(tmp_path, capsys):
    """Rims of 48 and 32 vertices joined by one strip of slivers (fans where a rim vertex meets
    several): a tape round the side maps within 0.02 mm of the true cylinder (the triangles lie
    up to 0.19 mm inside it) with edge strain 0.33 % (closed form 0; ≤ 1 % asserted); the flat
    model, exact on the polyhedron, strains the tape 3.8 % on its oblique facets.  Before, the
    smooth model refused the part (lift 10.7 mm), and on such slivers where it ran it reported
    59.6 %."""
    stl = tmp_path / "slivers.stl"
    sliver_cylinder().export(stl)
    tape = write_tape(tmp_path / "round.yaml", stl, (R_CYL, 0.0, 50.0), (0.0, 1.0, 0.0), 200.0)
    code, smooth, err = run_map(capsys, tape, tmp_path / "smooth")
    assert code == 0, err
    r = np.hypot(*path_points(tmp_path / "smooth", "round")[:, :2].T)
    assert np.abs(r - R_CYL).max() <= 0.02
    code, flat, err = run_map(capsys, tape, tmp_path / "flat", "--surface", "flat")
    assert code == 0, err
    assert smooth["strain"]["max_abs_strain"] <= 0.01
    assert flat["strain"]["max_abs_strain"] > 5 * smooth["strain"]["max_abs_strain"]


# --------------------------------------------------------------------------- a plate with a bore


def test_a_plate_with_a_bore_is_planar_on_its_fans(tmp_path, capsys):
    """The top annulus (64 fans between the bore's polygon and the square) is its own triangles:
    lift 0 on every top face (was up to 2.03 mm); a 25 mm tape on it, ending 5.5 mm before the
    bore, maps on the plane z = 10 along the closed-form line."""
    plate, _ = plate_with_bore()
    mesh = prepared(plate)
    n, _, _ = smooth_corner_normals(mesh)
    top = mesh.face_normals[:, 2] > 0.999
    assert patch_lifts(mesh.vertices[mesh.faces], n)[top].max() <= 1e-12
    assert patch_lifts(mesh.vertices[mesh.faces], fitted_vertex_normals(mesh)[mesh.faces])[top].max() > 1.0
    stl = tmp_path / "plate.stl"
    plate.export(stl)
    tape = write_tape(tmp_path / "plate-top.yaml", stl, (-40.0, 3.0, 10.0), (1, 0, 0), 25.0)
    code, summary, err = run_map(capsys, tape, tmp_path / "out")
    assert code == 0, err
    P = path_points(tmp_path / "out", "plate-top")
    p = read_csv_columns(tmp_path / "out" / "plate-top.path.csv")["p"]
    assert np.abs(P - np.column_stack((-40.0 + p, np.full_like(p, 3.0), np.full_like(p, 10.0)))).max() <= 1e-9
    assert manifest(tmp_path / "out", "plate-top")["max_surface_lift_mm"] <= 1e-9


# --------------------------------------------------------------------------- the shared parts


@pytest.mark.parametrize("name, extra, model", [("featuretype.STL", ("--units", "in"), "smooth"),
                                                ("featuretype.STEP", (), "design"),
                                                ("featuretype.STEP", ("--surface", "smooth"), "smooth")])
def test_featuretype_side_face_maps_on_its_plane_with_the_default_model(tmp_path, capsys, name, extra, model):
    """The side face y = −31.75 of the SolidWorks part (was refused: "lies up to 8.76 mm / 4.06 mm
    off the mesh … from p = 0.000 mm"): a 35 mm tape ending before the bore maps on the plane
    along the closed-form line, lift and strain 0 (the 105 mm tape stops at the bore:
    test_creases.py).  A STEP part's default is the design model (its B-rep's plane); the
    smooth model on its tessellation gives the same line."""
    part = tmp_path / name
    shutil.copy(DATA / name, part)
    tape = write_tape(tmp_path / "side35.yaml", part, (-58.0, -31.75, 12.7), (1, 0, 0), 35.0, 20.0)
    code, summary, err = run_map(capsys, tape, tmp_path / "out", *extra)
    assert code == 0, err
    assert summary["surface"] == model and 35.0 < FEATURETYPE_RIM_P
    P = path_points(tmp_path / "out", "side35")
    p = read_csv_columns(tmp_path / "out" / "side35.path.csv")["p"]
    # cascadio's GLB stores a STEP part's nodes as float32 metres: y = −31.75 mm reads −31.750001.
    exact = 1e-6 if name.endswith(".STL") else 2e-6
    assert np.abs(P - np.column_stack((-58.0 + p, np.full_like(p, -31.75), np.full_like(p, 12.7)))).max() <= exact
    assert manifest(tmp_path / "out", "side35")["max_surface_lift_mm"] <= (1e-9 if name.endswith(".STL") else 2e-6)
    assert summary["strain"]["max_abs_strain"] <= 1e-9


def test_featuretypes_planes_stay_planar_beside_small_angle_edges():
    """Walls of featuretype.STL meet curved faces at 5° edges (below the 30° dihedral rule): with
    one normal per wedge a wall's corners there took half the turn and its patches bulged up
    to 0.31 mm; the bulging-plane rule keeps them flat: every plane of more than 100 mm² (the
    20 planes, 73 % of the part's area: walls, top, bottom, fans round the bores) has lift 0.  What lifts is the part's curved
    faces, by their facets' sagitta: 0.048 mm at most (a 15° facet of 6.2 mm: 0.041 mm)."""
    mesh = load_mesh(DATA / "featuretype.STL", units="in")
    n, _, _ = smooth_corner_normals(mesh)
    lift = patch_lifts(mesh.vertices[mesh.faces], n)
    region = plane_regions(mesh)
    P = mesh.vertices[mesh.faces]
    face_area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    plane = np.bincount(region, weights=face_area)[region] > 100.0
    assert len(np.unique(region[plane])) == 20 and face_area[plane].sum() > 0.7 * face_area.sum()  # 73 %
    assert lift[plane].max() <= 1e-9
    assert lift.max() <= 0.05


@pytest.fixture(scope="module")
def counter(tmp_path_factory):
    where = tmp_path_factory.mktemp("counter")
    for name in ("counter.unitsmm.STL", "counter-top-mounted.yaml"):
        shutil.copy(DATA / name, where / name)
    return where


def test_the_counter_tape_maps_with_the_default_model(counter, capsys):
    """counter-top-mounted.yaml (line 60, arc R 100 over 60°, line 20 on the 84k-face part's flat
    top, z = 281.698 in the file's float32): exit 0 with the default model, on the plane along the
    planar path itself (closed form) to 1e-6 mm, lift 0."""
    code, summary, err = run_map(capsys, counter / "counter-top-mounted.yaml", counter / "out")
    assert code == 0, err
    assert summary["surface"] == "smooth"
    c = read_csv_columns(counter / "out" / "counter-top-mounted.path.csv")
    p = c["p"]
    # the planar path from (−40, 158) along +x, turning left (seen from +z) on the arc
    a = np.clip((p - 60.0) / 100.0, 0.0, math.radians(60.0))
    arc_end = np.array([-40.0 + 60.0 + 100.0 * math.sin(math.radians(60.0)), 158.0 + 100.0 * (1 - math.cos(math.radians(60.0)))])
    x = np.where(p <= 60.0, -40.0 + p, -40.0 + 60.0 + 100.0 * np.sin(a))
    y = np.where(p <= 60.0, 158.0, 158.0 + 100.0 * (1 - np.cos(a)))
    beyond = p > 60.0 + 100.0 * math.radians(60.0)
    tail = p - (60.0 + 100.0 * math.radians(60.0))
    x = np.where(beyond, arc_end[0] + tail * math.cos(math.radians(60.0)), x)
    y = np.where(beyond, arc_end[1] + tail * math.sin(math.radians(60.0)), y)
    assert np.abs(c["x"] - x).max() <= 1e-6 and np.abs(c["y"] - y).max() <= 1e-6
    top = load_mesh(counter / "counter.unitsmm.STL").vertices[:, 2].max()
    assert np.abs(c["z"] - top).max() <= 1e-6
    assert manifest(counter / "out", "counter-top-mounted")["max_surface_lift_mm"] <= 1e-9


def test_a_line_off_the_counters_top_stops_at_its_rim_with_the_default_model(counter, capsys):
    """A 400 mm line from the same start runs off the top over the rim's 45° chamfer: exit 3 at
    the flat model's p, 212.039 mm (was 35.1° at p = 203.866 mm on the feature-blind model, its
    normals turning over the long faces next to the rim); the chamfer (0.9 mm, 45° each side)
    and the wall lie within one window: 99.3°, not onto the part's other side."""
    doc = yaml.safe_load((counter / "counter-top-mounted.yaml").read_text())
    doc["name"], doc["path"] = "counter-400", {"segments": [{"line": 400}]}
    tape = counter / "counter-400.yaml"
    tape.write_text(yaml.safe_dump(doc))
    code, _, err = run_map(capsys, tape, counter / "out400")
    assert code == 3, err
    angle, p = crease_of(err)
    assert abs(p - 212.039) <= 0.01
    assert 90.0 < angle < 120.0 and "other side" not in err

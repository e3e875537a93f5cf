"""The design surface model on STEP parts (issue 13, point 2): closed forms written as STEP.

The parts are written by tests/data/make_step.py into a temporary directory and read at
``--step-tolerance`` 0.01 and 0.5 mm: a cylinder R 30 (with its caps: 90° rims), a cone
frustum, a sphere zone, a cylinder meeting a cone at a 26.6° crease, a cylinder rounded into
its top by a torus fillet (tangent edges), a box.  The references are closed forms: a path on
a cylinder or a cone is its planar path wrapped onto the surface's development (both
developable), a straight tape on a sphere a great circle, a meridian over the fillet the
profile's arc length; a crease lies where the path meets the B-rep edge.  The issue's bounds:
points on the design surface within 0.001 mm, development and closed-form errors within
0.005 mm, the edge strain of a straight tape on a cylinder below 1e-4, whatever the tolerance.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from tapeplan.cli import main
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.brep import BrepFaces
from tapeplan.geometry.creases import first_crease
from tapeplan.geometry.mapping import find_start
from tapeplan.geometry.mesh import repair_arrays
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface_models import default_surface, surface_model
from tapeplan.path.roll_reach import crease_rule
from tapeplan.formats.cell_file import load_cell

_spec = importlib.util.spec_from_file_location("make_step", Path(__file__).parent / "data" / "make_step.py")
make_step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_step)

DATA = Path(__file__).resolve().parent / "data" / "realparts"
TOLERANCES = (0.01, 0.5)
R = 30.0  # cylinder, crease and fillet parts
#: Cone frustum: r 20 at z 0 to r 10 at z 40; apex (0, 0, 80), axis −z.
CONE = [((0, 0), None), ((20, 0), None), ((10, 40), None), ((0, 40), None)]
CONE_APEX, CONE_SEMI = np.array([0.0, 0.0, 80.0]), math.atan(10.0 / 40.0)
#: Sphere R 25 about the origin, between z = −15 and z = 20.
SPHERE_R = 25.0
SPHERE = [((0, -15), None), ((20, -15), (0, 0)), ((15, 20), None), ((0, 20), None)]
#: Cylinder up to z 40, a cone on it up to r 20 at z 60: a crease of atan(10/20) = 26.57°.
CREASE = [((0, 0), None), ((R, 0), None), ((R, 40), None), ((20, 60), None), ((0, 60), None)]
#: Cylinder up to z 40, a torus fillet of radius 10 (tube centre r 20, z 40), the top at z 50.
FILLET = [((0, 0), None), ((R, 0), None), ((R, 40), (20, 40)), ((20, 50), None), ((0, 50), None)]
#: A mixed planar path: line, arc, clothoid, arc the other way (mm, 1/mm).
MIXED = planar_path_from_pieces([20.0, 30.0, 25.0, 15.0], [0.0, -0.02, -0.02, 0.03], [0.0, -0.02, 0.03, 0.03])


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    pytest.importorskip("cascadio")
    out = tmp_path_factory.mktemp("step")
    texts = {"cylinder": make_step.cylinder_step(R, 80.0), "cone": make_step.revolution_step(CONE, name="cone"),
             "sphere": make_step.revolution_step(SPHERE, name="sphere"),
             "crease": make_step.revolution_step(CREASE, name="crease"),
             "fillet": make_step.revolution_step(FILLET, name="fillet"),
             "box": make_step.box_step((100.0, 60.0, 40.0), (-50.0, -30.0, 0.0))}
    files = {}
    for name, text in texts.items():
        files[name] = out / f"{name}.step"
        files[name].write_text(text)
    return files


_MODELS = {}


def model(parts, name, tol, surface="design"):
    """The surface model of part ``name`` read at ``tol`` (read and built once per test module)."""
    key = (name, tol, surface)
    if key not in _MODELS:
        _MODELS[key] = surface_model(load_mesh(parts[name], step_tolerance_mm=tol), surface)
    return _MODELS[key]


def trace(m, start, direction, path, n=81):
    st = find_start(m.mesh, np.asarray(start, float), np.asarray(direction, float), 1.0)
    return m.trace(path, st, np.linspace(0.0, path.total_length, n))


def wrapped(path, p, origin2d, heading):
    """Planar points of ``path`` at p, placed in a development with its start at origin2d, heading along ``heading`` (rad)."""
    xy = path.position(p)
    c, s = math.cos(heading), math.sin(heading)
    return origin2d + xy @ np.array([[c, s], [-s, c]])


def on_cylinder(uv):
    """Development (u = R φ, v = z) → cylinder R about z: right-handed with the outward normal."""
    return np.column_stack((R * np.cos(uv[:, 0] / R), R * np.sin(uv[:, 0] / R), uv[:, 1]))


def on_cone(xy):
    """Development of the cone (apex at the origin, the generator at azimuth θ = 0 along +x,
    polar angle ψ = θ sin α: the generator and the azimuth's direction are right-handed about
    the outward normal, as +x and +y are about +z) → the cone of CONE."""
    slant, psi = np.hypot(xy[:, 0], xy[:, 1]), np.arctan2(xy[:, 1], xy[:, 0])
    theta = psi / math.sin(CONE_SEMI)
    radial = slant * math.sin(CONE_SEMI)
    return CONE_APEX + np.column_stack((radial * np.cos(theta), radial * np.sin(theta), -slant * math.cos(CONE_SEMI)))


# --------------------------------------------------------------------------- the B-rep as read


def test_primitives_are_the_written_surfaces_and_every_triangle_lies_on_its_own(parts):
    """cascadio's TM_brep_faces conventions, checked against what make_step wrote: the cone's
    apex is its apex (not the placement), its axis runs from the apex into the cone, the
    semi-angle is the half-angle; the torus's radii are major (to the tube centre) and minor.
    Every vertex of every triangle lies on its own face's surface (float32 tessellation)."""
    found = {}
    for name in ("cone", "sphere", "fillet"):
        mesh = load_mesh(parts[name], step_tolerance_mm=0.5)
        for prim in mesh.brep.primitives:
            found.setdefault((name, prim.kind), []).append(prim)
        m = model(parts, name, 0.5)
        for f in range(mesh.n_faces):
            row = m.geometry.row(m.geometry.piece_of_face[f])
            for v in mesh.vertices[mesh.faces[f]]:
                from tapeplan.geometry.design_surface import surface_point

                assert abs(surface_point(row, v, np.full(2, np.nan))[2]) < 1e-5
    (cone,) = found[("cone", "cone")]
    np.testing.assert_allclose(cone.origin, CONE_APEX, atol=1e-9)
    np.testing.assert_allclose(cone.axis, [0, 0, -1], atol=1e-12)
    assert cone.semi_angle == pytest.approx(CONE_SEMI, abs=1e-12)
    (sphere,) = found[("sphere", "sphere")]
    np.testing.assert_allclose(sphere.origin, 0.0, atol=1e-9)
    assert sphere.radius == pytest.approx(SPHERE_R, abs=1e-9)
    (torus,) = found[("fillet", "torus")]
    np.testing.assert_allclose(torus.origin, [0, 0, 40], atol=1e-9)
    assert (torus.radius, torus.minor_radius) == pytest.approx((20.0, 10.0), abs=1e-9)
    assert sorted(p.origin[2] for p in found[("fillet", "plane")]) == pytest.approx([0.0, 50.0], abs=1e-9)


@pytest.mark.parametrize("flip", [False, True])
def test_the_design_normals_are_on_the_tape_side(parts, flip):
    """Each piece is turned to the side the mesh's faces point to: outward, or inward with
    --flip-normals (the sphere zone: normal ±x/|x| on the sphere, ±z on the caps)."""
    mesh = load_mesh(parts["sphere"], step_tolerance_mm=0.5, flip_normals=flip)
    m = surface_model(mesh, "design")
    c = mesh.vertices[mesh.faces].mean(axis=1)
    normals = m.exact_normals(c)
    on_sphere = np.array([mesh.brep.primitives[b].kind == "sphere" for b in mesh.brep.face_ids])
    assert 0 < on_sphere.sum() < len(on_sphere)
    expected = np.where(on_sphere[:, None], c / np.linalg.norm(c, axis=1)[:, None], np.sign(c[:, 2])[:, None] * [0, 0, 1])
    sign = -1.0 if flip else 1.0
    assert np.einsum("ij,ij->i", normals, expected).min() * sign > 0.999


def test_repairs_keep_each_triangles_origin():
    """repair_arrays says which input triangle each output one comes from: through merged
    vertices, a dropped zero-area cap whose T-junction splits the triangle across it in two,
    and a dropped duplicate."""
    V = np.array([[0, 0, 0], [2, 0, 0], [1, 1, 0], [1, 0, 0], [1, -1, 0], [0, 0, 0.0]])
    F = np.array([[0, 1, 2],      # above the cap's long edge 0–1: split at its middle corner 3
                  [0, 4, 3],      # below it, two triangles meeting at 3
                  [3, 4, 1],
                  [0, 3, 1],      # the zero-area cap: dropped
                  [5, 4, 3]])     # the second again, through vertex 5 (= 0): dropped
    v, f, report, _, origin = repair_arrays(V, F)
    assert report["degenerate_faces_removed"] == 1 and report["t_junctions_split"] == 1
    assert report["duplicate_faces_removed"] == 1 and report["merged_vertices"] == 1
    assert len(f) == 4 and sorted(origin.tolist()) in ([0, 0, 1, 2], [0, 0, 2, 4])
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area[origin == 0].sum() == pytest.approx(1.0) and area[origin == 2].sum() == pytest.approx(0.5)
    ids = BrepFaces(np.array([7, 8, 9, 6, 8]), (None,) * 10, np.zeros((5, 3, 3))).select(origin).face_ids
    assert sorted(ids.tolist()) == [7, 7, 8, 9]


# --------------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("tol", TOLERANCES)
def test_mixed_path_on_the_cylinder_is_its_development(parts, tol):
    """The mixed path (line, arcs, clothoid) from (R, 0, 10) heading 50° from the axis is the
    planar path wrapped onto the cylinder's development."""
    m = model(parts, "cylinder", tol)
    beta = math.radians(50.0)
    res = trace(m, (R, 0, 10), (0, math.sin(beta), math.cos(beta)), MIXED)
    assert res.status == "ok"
    ref = on_cylinder(wrapped(MIXED, res.p, np.array([0.0, 10.0]), math.pi / 2 - beta))
    assert np.abs(np.hypot(res.points[:, 0], res.points[:, 1]) - R).max() < 1e-9
    assert np.linalg.norm(res.points - ref, axis=1).max() < 1e-8
    # the exact normal, and the tangent of the development
    np.testing.assert_allclose(res.normals[:, :2], res.points[:, :2] / R, atol=1e-12)


@pytest.mark.parametrize("tol", TOLERANCES)
def test_path_on_the_cone_is_its_development(parts, tol):
    """A line and an arc from (15, 0, 20) on the cone, heading 73° from the generator, are the
    planar path wrapped onto the cone's development (a sector of angle 2π sin α)."""
    m = model(parts, "cone", tol)
    path = planar_path_from_pieces([25.0, 20.0], [0.0, -0.03], [0.0, -0.03])
    g = np.array([0.0, 0.0, -1.0]) * math.cos(CONE_SEMI) + np.array([1.0, 0.0, 0.0]) * math.sin(CONE_SEMI)
    start = CONE_APEX + (80.0 - 20.0) / math.cos(CONE_SEMI) * g  # z 20, r 15
    gamma = math.radians(73.0)
    direction = math.cos(gamma) * (-g) + math.sin(gamma) * np.array([0.0, 1.0, 0.0])
    res = trace(m, start, direction, path)
    assert res.status == "ok"
    slant0 = float(np.linalg.norm(start - CONE_APEX))
    # Up the cone is −g: in the development towards the apex, −x; +y (azimuth +θ) is +ψ: +y.
    heading = math.atan2(math.sin(gamma), -math.cos(gamma))
    ref = on_cone(wrapped(path, res.p, np.array([slant0, 0.0]), heading))
    w = res.points - CONE_APEX
    rho = np.hypot(w[:, 0], w[:, 1])
    assert np.abs(rho * math.cos(CONE_SEMI) + w[:, 2] * math.sin(CONE_SEMI)).max() < 1e-9  # on the cone
    assert np.linalg.norm(res.points - ref, axis=1).max() < 1e-8


@pytest.mark.parametrize("tol", TOLERANCES)
def test_straight_tape_on_the_sphere_is_a_great_circle(parts, tol):
    m = model(parts, "sphere", tol)
    d = np.array([0.0, math.cos(0.3), math.sin(0.3)])
    path = planar_path_from_pieces([70.0], [0.0], [0.0])
    res = trace(m, (SPHERE_R, 0, 0), d, path)
    assert res.status == "ok"
    s = res.p[:, None]
    ref = SPHERE_R * (np.cos(s / SPHERE_R) * [1.0, 0.0, 0.0] + np.sin(s / SPHERE_R) * d)
    assert np.abs(np.linalg.norm(res.points, axis=1) - SPHERE_R).max() < 1e-9
    assert np.linalg.norm(res.points - ref, axis=1).max() < 1e-8


@pytest.mark.parametrize("tol", TOLERANCES)
def test_unroll_develops_the_exact_helix(parts, tol):
    """Remark 3 on the design surface's normals: the exact 80 mm helix (50° from the axis),
    sampled every 2 mm, unrolls to the straight 80 mm line it is (the flat model at 0.5 mm:
    0.26 mm off, docs/accuracy.md)."""
    s = np.linspace(0.0, 80.0, 41)
    beta = math.radians(50.0)
    points = on_cylinder(np.column_stack((s * math.sin(beta), 10.0 + s * math.cos(beta))))
    path, report = model(parts, "cylinder", tol).unroll(points, tolerance_mm=1.0)
    xy = path.position(np.linspace(0.0, path.total_length, 401))
    assert np.abs(xy[:, 1]).max() < 1e-5 and abs(path.total_length - 80.0) < 1e-5
    assert report["max_abs_kappa_g"] < 1e-5


@pytest.mark.parametrize("name, start, direction, path", [
    ("cylinder", (R, 0, 10), (0, 0.766, 0.643), MIXED),
    ("cone", (15, 0, 20), (0, 1, 0.3), planar_path_from_pieces([40.0], [0.0], [0.0])),
    ("sphere", (SPHERE_R, 0, 0), (0, 1, 0.2), planar_path_from_pieces([60.0], [0.01], [0.01])),
])
def test_the_path_does_not_depend_on_the_tolerance(parts, name, start, direction, path):
    """0.01 and 0.5 mm tessellations (3000 and 100 triangles on the cylinder) give one path."""
    a, b = (trace(model(parts, name, tol), start, direction, path) for tol in TOLERANCES)
    assert a.faces_crossed > 3 * b.faces_crossed
    assert np.linalg.norm(a.points - b.points, axis=1).max() < 1e-9


def test_flat_and_smooth_are_tessellation_bound_where_design_is_not(parts):
    """What the design model is for: at 0.5 mm the flat model's helix is 0.2 mm off the
    cylinder (the issue's 0.23 mm), the design one's 1e-15 mm."""
    beta = math.radians(50.0)
    path = planar_path_from_pieces([80.0], [0.0], [0.0])
    off = {}
    for surface in ("flat", "design"):
        res = trace(model(parts, "cylinder", 0.5, surface), (R, 0, 10), (0, math.sin(beta), math.cos(beta)), path)
        off[surface] = np.abs(np.hypot(res.points[:, 0], res.points[:, 1]) - R).max()
    assert off["flat"] > 0.1 and off["design"] < 1e-9


# --------------------------------------------------------------------------- B-rep edges


def test_a_crease_between_two_b_rep_faces_is_found_where_the_path_meets_it(parts):
    """The helix at 30° from (R, 0, 20) meets the cylinder–cone edge (z = 40) at p = 20/cos 30°;
    the normal turns there by the dihedral, 26.57°, at once."""
    rule = crease_rule(load_cell(None).roll, load_cell(None).process.normal_force_n)
    beta = math.radians(30.0)
    for tol in TOLERANCES:
        res = trace(model(parts, "crease", tol), (R, 0, 20), (0, math.sin(beta), math.cos(beta)),
                    planar_path_from_pieces([50.0], [0.0], [0.0]))
        crease = first_crease(res, rule)
        assert crease.p_mm == pytest.approx(20.0 / math.cos(beta), abs=1e-9)
        jumps = np.arccos(np.clip(np.einsum("ij,ij->i", res.node_normals[:, 0], res.node_normals[:, 1]), -1, 1))
        assert np.degrees(jumps.max()) == pytest.approx(math.degrees(math.atan(0.5)), abs=1e-7)


def test_a_fillet_is_no_crease_and_its_tangent_edges_no_jump(parts):
    """A meridian from (R, 0, 20) up the cylinder, over the 10 mm fillet and 14.29 mm in on the
    top ends at r = 20 − (50 − 20 − 5π) (the profile's arc length): the normal does not jump
    at the two tangent edges, and the fillet turns it by 9.6° within the window, no crease."""
    rule = crease_rule(load_cell(None).roll, load_cell(None).process.normal_force_n)
    for tol in TOLERANCES:
        res = trace(model(parts, "fillet", tol), (R, 0, 20), (0, 0, 1), planar_path_from_pieces([50.0], [0.0], [0.0]))
        assert res.status == "ok" and first_crease(res, rule) is None
        np.testing.assert_allclose(res.points[-1], [20.0 - (30.0 - 5.0 * math.pi), 0.0, 50.0], atol=1e-9)
        jumps = np.arccos(np.clip(np.einsum("ij,ij->i", res.node_normals[:, 0], res.node_normals[:, 1]), -1, 1))
        assert jumps.max() < 1e-6


def test_a_path_along_a_b_rep_edge_gets_on(parts):
    """Along the tangent edge between cylinder and fillet (the circle r = R, z = 40, a geodesic
    of both) and along the box's top edge (a 90° crease, named at p = 0): the footprint runs
    along the edge's chords, to and fro between the faces' triangles, and the path goes on."""
    rule = crease_rule(load_cell(None).roll, load_cell(None).process.normal_force_n)
    for tol in TOLERANCES:
        res = trace(model(parts, "fillet", tol), (R, 0, 40), (0, 1, 0), planar_path_from_pieces([150.0], [0.0], [0.0]))
        assert res.status == "ok" and first_crease(res, rule) is None
        s = res.p[:, None]
        np.testing.assert_allclose(res.points, np.column_stack((R * np.cos(s / R), R * np.sin(s / R), 40 + 0 * s)),
                                   atol=1e-9)
        res = trace(model(parts, "box", tol), (-40, 30, 40), (1, 0, 0), planar_path_from_pieces([80.0], [0.0], [0.0]))
        assert res.status == "ok" and res.faces_crossed < 100
        np.testing.assert_allclose(res.points[-1], [40, 30, 40], atol=1e-9)
        assert first_crease(res, rule).p_mm == 0.0



def test_many_short_traces_at_once_end_where_the_tracer_ends_them(parts, monkeypatch):
    """``trace_ends`` (the tape's edges: every row's short trace in one compiled call) gives each
    trace's end to the bit.  10 mm up and down the crease part's cylinder from z = 5 ... 38: up
    from below z = 30 (and down from above 10) the meridian stays on the cylinder, a geodesic,
    so the end is the start ± 10 mm along z; the others run over the creases onto the cone or
    the bottom disc (there: 10 − z mm in from the rim) and only those are left to the tracer."""
    from tapeplan.geometry import design_trace

    m = model(parts, "crease", TOLERANCES[0])
    line = planar_path_from_pieces([10.0], [0.0], [0.0])
    angle, z = np.linspace(0.0, 2.0, 12), np.linspace(5.0, 38.0, 12)
    points = np.column_stack((R * np.cos(angle), R * np.sin(angle), z))
    up, down = (np.tile([0.0, 0.0, sign], (len(z), 1)) for sign in (1.0, -1.0))
    starts = [find_start(m.mesh, x, d, 1.0) for x, d in zip(np.vstack((points, points)), np.vstack((up, down)))]
    traced = []
    inner = design_trace.trace_design
    monkeypatch.setattr(design_trace, "trace_design", lambda *a, **k: traced.append(1) or inner(*a, **k))
    ends = m.trace_ends(line, starts)
    on_cylinder = np.concatenate((z + 10.0 < 40.0, z - 10.0 > 0.0))
    assert len(traced) == np.sum(~on_cylinder) > 0
    one_by_one = np.array([m.trace(line, st, np.array([10.0])).points[-1] for st in starts])
    assert np.array_equal(ends, one_by_one)
    expected = np.vstack((points + [0, 0, 10], points - [0, 0, 10]))
    np.testing.assert_allclose(ends[on_cylinder], expected[on_cylinder], atol=1e-9)
    disc = np.flatnonzero(~on_cylinder[len(z):]) + len(z)
    radius = R - (10.0 - z[disc - len(z)])
    np.testing.assert_allclose(ends[disc], np.column_stack((radius * np.cos(angle[disc - len(z)]),
                                                            radius * np.sin(angle[disc - len(z)]), 0 * radius)),
                               atol=1e-9)


def test_the_design_normals_search_the_triangles_as_the_mesh_does(parts):
    """``exact_normals`` with hints finds each point's triangle in one compiled search: the same
    triangle as the mesh's own local search from that hint (SurfaceMesh.closest_point), so the
    same normal, on points up to 0.5 mm off the crease part's cylinder, cone and discs."""
    from tapeplan.geometry.design_surface import nearest_piece

    m = model(parts, "crease", TOLERANCES[1])
    mesh, rng = m.mesh, np.random.default_rng(3)
    faces = rng.integers(mesh.n_faces, size=200)
    points = np.einsum("ij,ijk->ik", rng.dirichlet([1, 1, 1], size=200), mesh.vertices[mesh.faces[faces]])
    points += rng.uniform(-0.5, 0.5, size=(200, 3))
    hints = np.where(mesh.neighbors[faces, 0] >= 0, mesh.neighbors[faces, 0], faces)
    expected = []
    for x, h in zip(points, hints):
        piece, _, n, _, _ = nearest_piece(m.geometry, mesh, mesh.closest_point(x, int(h))[0], x)
        expected.append(m.geometry.side(piece) * n)
    assert np.array_equal(m.exact_normals(points, hints), np.array(expected))

def write_tape(path: Path, part: Path, start, direction, segments, width=20.0) -> Path:
    doc = {"name": path.stem, "width": width, "path": {"segments": segments},
           "placement": {"object": str(part), "start": list(map(float, start)), "direction": list(map(float, direction))}}
    path.write_text(yaml.safe_dump(doc))
    return path


def run(capsys, *args):
    code = main([*map(str, args)])
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def crease_p(err: str) -> float:
    assert err.startswith("error: the path crosses a ") and err.count("\n") == 1, err
    words = err.split()
    return float(words[words.index("p") + 2])


@pytest.mark.parametrize("tol", TOLERANCES)
def test_map_stops_at_the_creases_with_exit_3(parts, tmp_path, capsys, tol):
    """Through the CLI: the helix into the cylinder–cone crease, an axial tape over the
    cylinder's top rim (90°, at p = 80 − 30) and a tape crossing the box's top edge at 30°
    (at p = 20 / cos 30°) stop with exit 3 at the closed-form p."""
    beta = math.radians(30.0)
    cases = [("crease", (R, 0, 20), (0, math.sin(beta), math.cos(beta)), 20.0 / math.cos(beta)),
             ("cylinder", (R, 0, 30), (0, 0, 1), 50.0),
             ("box", (0.0, 10.0, 40.0), (math.sin(beta), math.cos(beta), 0.0), 20.0 / math.cos(beta))]
    for name, start, direction, p in cases:
        tape = write_tape(tmp_path / f"{name}.yaml", parts[name], start, direction, [{"line": 70}])
        code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--step-tolerance", tol)
        assert code == 3 and abs(crease_p(err) - p) <= 6e-4, (name, err)


# --------------------------------------------------------------------------- the whole map


def frames(path: Path) -> dict:
    rows = list(csv.reader(line for line in path.read_text().splitlines() if not line.startswith("#")))
    return {k: np.array([float(r[i]) for r in rows[1:]]) for i, k in enumerate(rows[0])}


@pytest.mark.parametrize("tol", TOLERANCES)
def test_map_and_unroll_a_straight_tape_on_the_cylinder(parts, tmp_path, capsys, tol):
    """map (default model: design) a 60 mm tape round the cylinder at 50° from its axis:
    path.json says "design", the samples are the helix, the tape edges' strain is below 1e-4
    (the flat model gave 2.3 % and 13 % here); unroll of its path.csv is the straight tape
    again, to 0.005 mm; view draws the ribbon on the cylinder."""
    beta = math.radians(50.0)
    tape = write_tape(tmp_path / "helix.yaml", parts["cylinder"], (R, 0, 10), (0, math.sin(beta), math.cos(beta)),
                      [{"line": 60}])
    out = tmp_path / "out"
    code, stdout, err = run(capsys, "map", tape, "--out", out, "--step-tolerance", tol, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    doc = json.loads((out / "helix.path.json").read_text())
    assert summary["surface"] == doc["surface"] == "design" and not summary["strain"]["warnings"]
    f = frames(out / "helix.frames.csv")
    assert max(np.abs(f["strain_left"]).max(), np.abs(f["strain_right"]).max()) < 1e-4
    path_csv = frames(out / "helix.path.csv")
    p = path_csv["p"]
    ref = on_cylinder(np.array([0.0, 10.0]) + p[:, None] * [math.sin(beta), math.cos(beta)])
    assert np.linalg.norm(np.column_stack((path_csv["x"], path_csv["y"], path_csv["z"])) - ref, axis=1).max() < 1e-8
    code, stdout, err = run(capsys, "unroll", out / "helix.path.csv", "--object", parts["cylinder"], "-o",
                            tmp_path / "back.yaml", "--step-tolerance", tol, "--json")
    assert code == 0 and json.loads(stdout)["surface"] == "design", err
    points = np.array(yaml.safe_load((tmp_path / "back.yaml").read_text())["path"]["points"])
    assert np.abs(points[:, 1]).max() < 5e-3 and points[-1, 0] == pytest.approx(60.0, abs=5e-3)
    code, stdout, err = run(capsys, "view", out / "helix.path.json", "--no-png", "--json")
    assert code == 0, err
    import trimesh

    ribbon = np.asarray(trimesh.load(json.loads(stdout)["glb"], force="scene").geometry["tape"].vertices)
    lift = np.hypot(ribbon[:, 0], ribbon[:, 1]) - R
    assert np.ptp(lift) < 2e-3  # the ribbon's constant lift over the design surface, not the facets' sag


def test_flat_and_smooth_stay_selectable_and_design_needs_a_step_part(parts, tmp_path, capsys):
    tape = write_tape(tmp_path / "t.yaml", parts["cylinder"], (R, 0, 10), (0, 0.766, 0.643), [{"line": 40}])
    code, stdout, err = run(capsys, "map", tape, "--out", tmp_path / "o", "--surface", "flat", "--json")
    assert code == 0 and json.loads(stdout)["surface"] == "flat", err
    stl = tmp_path / "cyl.stl"
    import trimesh

    mesh = load_mesh(parts["cylinder"])
    trimesh.Trimesh(mesh.vertices, mesh.faces).export(stl)
    tape = write_tape(tmp_path / "s.yaml", stl, (R, 0, 10), (0, 0.766, 0.643), [{"line": 40}])
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "o2", "--surface", "design")
    assert code == 2 and "--surface design needs a STEP part" in err and err.count("\n") == 1, err
    assert default_surface(load_mesh(stl)) == "smooth" and default_surface(mesh) == "design"


def test_featuretype_side_tape_stops_at_the_bores_rim_on_the_design_surface(tmp_path, capsys):
    """The shared SolidWorks part, default model: exit 3 at the bore's rim, where the line
    z = 12.7 on the side face meets the bore's cylinder (x = centre − radius, from the B-rep:
    −14.2113 − 4.94584 mm; the tape starts at x = −58), at 0.01 and at 0.5 mm."""
    part = tmp_path / "featuretype.STEP"
    shutil.copy(DATA / "featuretype.STEP", part)
    mesh = load_mesh(part, step_tolerance_mm=0.5)
    # the bore's two half-cylinder faces
    (bore,) = {(p.origin[0], p.radius) for p in mesh.brep.primitives if p is not None and p.kind == "cylinder"
               and abs(p.origin[2] - 12.7) < 1e-6 and abs(abs(p.axis[1]) - 1) < 1e-12 and p.origin[0] < -10}
    rim_p = 58.0 + bore[0] - bore[1]
    tape = write_tape(tmp_path / "side.yaml", part, (-58.0, -31.75, 12.7), (1, 0, 0), [{"line": 105}])
    for tol in TOLERANCES:
        code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--step-tolerance", tol)
        assert code == 3 and "90.0° crease" in err and abs(crease_p(err) - rim_p) <= 6e-4, err

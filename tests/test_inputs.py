"""Inputs: the planar path (eqs. (8)–(11)), mesh formats, units, repairs, determinism."""

import json
from pathlib import Path
import math

import numpy as np
import pytest
import trimesh
from scipy.integrate import quad

from tapeplan.cli import main
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.planar import planar_path_from_pieces, planar_path_from_points


def test_planar_path_closed_forms_and_fresnel():
    path = planar_path_from_pieces([60, 150 * math.radians(40), 50], [0, 1 / 150, 0.004], [0, 1 / 150, -0.01])
    # Line then arc: closed form.
    x, y = path.position(60 + 150 * math.radians(40))
    assert x == pytest.approx(60 + 150 * math.sin(math.radians(40)), abs=1e-12)
    assert y == pytest.approx(150 * (1 - math.cos(math.radians(40))), abs=1e-12)
    # Clothoid against adaptive quadrature of the Fresnel integrals.
    j = 2
    th0, k0, c = path.theta0[j], path.k0[j], (path.k1[j] - path.k0[j]) / path.length[j]
    for s in (7.3, 25.0, 50.0):
        th = lambda u: th0 + k0 * u + 0.5 * c * u * u
        ref = (path.x0[j] + quad(lambda u: math.cos(th(u)), 0, s, epsabs=1e-13, epsrel=1e-13)[0],
               path.y0[j] + quad(lambda u: math.sin(th(u)), 0, s, epsabs=1e-13, epsrel=1e-13)[0])
        assert np.abs(path.position(path.p_start[j] + s) - ref).max() < 1e-10
    # Eq. (9): the heading is the integral of the curvature; lateral/geodesic are y/x.
    p = np.linspace(0, path.total_length, 50)
    assert path.heading(p[-1]) == pytest.approx(math.radians(40) + 50 * (0.004 - 0.01) / 2, abs=1e-12)
    assert np.allclose(path.lateral(p), path.position(p)[:, 1])
    # Eq. (8) from finite differences of the position.
    h = 1e-3
    d1 = (path.position(p[5:-5] + h) - path.position(p[5:-5] - h)) / (2 * h)
    d2 = (path.position(p[5:-5] + h) - 2 * path.position(p[5:-5]) + path.position(p[5:-5] - h)) / h**2
    kappa = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    assert np.abs(kappa - path.curvature(p[5:-5])).max() < 1e-5
    # One arc length at a time (the smooth tracer's form): the same numbers, at the pieces' ends
    # and beyond the path's too.
    for q in [*p, *path.p_start, -1.0, path.total_length + 1.0]:
        assert path.curvature_at(float(q)) == float(path.curvature(q))


def test_points_fit_reproduces_a_curve():
    ref = planar_path_from_pieces([50, 80, 40], [0, 0.01, 0.01], [0, 0.01, -0.02])
    pts = ref.position(np.linspace(0, ref.total_length, 120))
    path, report = planar_path_from_points(pts + [10, -3])  # any placement: moved to the origin
    p = np.linspace(0, ref.total_length, 300)
    assert path.total_length == pytest.approx(ref.total_length, abs=1e-3)
    assert np.abs(path.position(p) - ref.position(p)).max() < 5e-3
    assert report["fit_max_deviation_mm"] < 5e-3


@pytest.fixture(scope="module")
def sphere_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("formats")
    m = trimesh.creation.icosphere(4, radius=60)
    for ext in ("stl", "obj", "ply", "glb", "off"):
        m.export(d / f"s.{ext}")
    trimesh.Trimesh(m.vertices / 1000.0, m.faces).export(d / "s_m.stl")
    trimesh.Trimesh(m.vertices, m.faces[:, ::-1]).export(d / "s_inverted.stl")
    return d


@pytest.mark.parametrize("ext", ["obj", "ply", "glb", "off"])
def test_formats_load_the_same_surface(sphere_files, ext):
    ref = load_mesh(sphere_files / "s.stl")
    other = load_mesh(sphere_files / f"s.{ext}")
    assert other.n_faces == ref.n_faces
    assert np.allclose(np.sort(other.vertices, axis=0), np.sort(ref.vertices, axis=0), atol=1e-4)


def test_units_and_repairs(sphere_files):
    ref = load_mesh(sphere_files / "s.stl")
    assert ref.repairs["merged_vertices"] == 3 * ref.n_faces - len(ref.vertices)  # STL stores corners
    metres = load_mesh(sphere_files / "s_m.stl", units="m")
    assert np.abs(np.linalg.norm(metres.vertices, axis=1) - 60).max() < 1e-3
    inverted = load_mesh(sphere_files / "s_inverted.stl")
    assert inverted.repairs["inverted_to_outward"]
    centre = inverted.vertices[inverted.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", inverted.face_normals, centre) > 0)
    flipped = load_mesh(sphere_files / "s.stl", flip_normals=True)
    assert np.all(np.einsum("ij,ij->i", flipped.face_normals, centre) < 0)


def test_repairs_of_a_messy_mesh(tmp_path):
    m = trimesh.creation.icosphere(3, radius=50)
    faces = m.faces.copy()
    faces[::7] = faces[::7, ::-1]  # inconsistent winding
    faces = np.vstack((faces, faces[:5], [[0, 0, 1]]))  # duplicates and a degenerate face
    trimesh.Trimesh(m.vertices, faces, process=False).export(tmp_path / "messy.ply")
    mesh = load_mesh(tmp_path / "messy.ply")
    r = mesh.repairs
    assert r["degenerate_faces_removed"] == 1 and r["duplicate_faces_removed"] == 5 and r["winding_fixed"]
    assert mesh.n_faces == len(m.faces) and r["boundary_edges"] == 0
    centre = mesh.vertices[mesh.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", mesh.face_normals, centre) > 0)


def test_demo_runs_the_pipeline_and_passes(tmp_path, capsys):
    """The README's first command: map, startpose and simulate of the bundled example (it is
    the dome-mixed case of tests/test_startpose.py's every-example acceptance, asserted here).
    One worker: the suite runs on every core already, and the workers change only the speed."""
    from planning import assert_at_least_as_good_as_naive

    code = main(["demo", "--out", str(tmp_path), "--workers", "1", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["map"]["length_mm"] == pytest.approx(322.0, abs=0.01)
    assert summary["roll_reach_ok"] and len(summary["parts"]) == 4
    # the bundled example keeps the tool's own limits: no strain warning (the 12 mm tape's edges
    # strain 0.30 %, limit 0.50 %), and it passes the realistic plant's check, which sets the code
    assert summary["map"]["strain"]["warnings"] == [] and summary["max_abs_strain"] < summary["strain_limit"]
    assert summary["passed"] and code == 0
    assert_at_least_as_good_as_naive(summary["startpose"])
    for part, sim in zip(summary["parts"], summary["simulate"]):
        # the ideal model beside it passes with the paper's figures: every bound used below 1
        a = sim["ideal_check"]["application"]
        assert sim["ideal_check"]["passed"] and max(part["margins"]["ideal"].values()) < 1
        assert a["max_abs_e1_mm"] < 1.2 and a["max_abs_e2_mm"] < 1.2
        assert 2.1 <= a["normal_force_settled_n"]["min"] and a["normal_force_settled_n"]["max"] <= 3.9
        assert set(part["margins"]) == {"realistic", "ideal"}
    for f in summary["pictures"] + summary["files"]:
        assert Path(f).exists(), f


def test_closest_points_on_triangles_match_trimesh():
    from tapeplan.geometry.mesh import closest_points_on_triangles

    rng = np.random.default_rng(3)
    tri = rng.normal(size=(2000, 3, 3)) * [1, 1, 0.2]
    for p in rng.normal(size=(20, 3)) * 2:
        ours = closest_points_on_triangles(tri, p)
        ref = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        assert np.abs(ours - ref).max() < 1e-9

"""Issue 3, acceptance 1–3: the controller path's spline, normals and parallel contact frame."""

import math
import pathlib

import numpy as np
import pytest

from tapeplan.path.controller_path import (controller_path, interpolation_quality, parallel_contact_frame,
                                      path_quantities)
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.mapping import find_start, map_path
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface_models import surface_model
from tapeplan.formats.tape import load_tape
from shapes import prism_cylinder

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _mapped(tape_name, step):
    tape = load_tape(ROOT / "tapes" / tape_name)
    mesh = load_mesh(tape.placement.object_path)
    start = find_start(mesh, tape.placement.start_mm, tape.placement.direction, 2.0)
    return mesh, tape, start, map_path(surface_model(mesh, "smooth"), tape.path, start, step_mm=step)


@pytest.mark.parametrize("tape_name", ["dome-mixed.yaml", "sphere-arc.yaml"])
def test_interpolation_errors(tape_name):
    errors = {}
    for step in (4.0, 1.0):
        mesh, tape, start, mp = _mapped(tape_name, step)
        cp = controller_path(mp.p, mp.points, mp.normals)
        fine = map_path(mp.surface, tape.path, start, step_mm=0.5)  # between the samples
        errors[step] = interpolation_quality(cp, fine.p, fine.points, fine.normals)
        speed = np.linalg.norm(cp.position.derivative(1)(np.linspace(0, cp.length_mm, 4001)), axis=1)
        assert np.abs(speed - 1).max() < 1e-9  # arc-length parametrised
    # The paper's figures are 0.1 mm and 50 mrad; the goal is 10x better.
    assert errors[4.0]["max_position_error_mm"] < 0.01
    assert errors[4.0]["max_orientation_error_mrad"] < 5.0
    # Smaller steps do not make it worse (10 % slack for the mapped normals' own C0 jumps).
    assert errors[1.0]["max_position_error_mm"] <= 1.1 * errors[4.0]["max_position_error_mm"]
    assert errors[1.0]["max_orientation_error_mrad"] <= 1.1 * errors[4.0]["max_orientation_error_mrad"]


@pytest.mark.parametrize("tape_name", sorted(p.name for p in (ROOT / "tapes").glob("*.yaml")))
def test_frame_is_parallel(tape_name):
    _, _, _, mp = _mapped(tape_name, 4.0)
    cp = controller_path(mp.p, mp.points, mp.normals)
    h = 0.05
    s = np.arange(0.0, cp.length_mm - h, h)
    f = parallel_contact_frame(cp, s)
    de1 = np.diff(f[:, 0], axis=0) / h
    assert np.abs(np.einsum("ij,ij->i", de1, f[:-1, 1])).max() < 1e-3  # rad/mm
    e1, e2, e3 = f[:, 0], f[:, 1], f[:, 2]
    assert np.abs(np.linalg.norm(e3, axis=1) - 1).max() < 1e-9
    assert np.abs(np.einsum("ij,ij->i", e3, e1)).max() < 1e-9
    assert np.abs(np.einsum("ij,ij->i", e3, e2)).max() < 1e-9
    # A Frenet-like tangent frame turns about e3 with κg: it would fail where κg ≠ 0.
    q = path_quantities(cp, s, f)
    if np.abs(q.kappa_g).max() > 2e-3:
        t = cp.position.derivative(1)(s)
        dt = np.diff(t, axis=0) / h
        assert np.abs(np.einsum("ij,ij->i", dt, f[:-1, 1])).max() > 1e-3


def test_parallel_frame_matches_the_continuous_transport_eq15():
    """Eq. (38) against eq. (15) integrated as de1/ds = −(e1 · ẽ3′) ẽ3 with RK4."""
    _, _, _, mp = _mapped("dome-mixed.yaml", 4.0)
    cp = controller_path(mp.p, mp.points, mp.normals)
    h = 0.1
    s = np.arange(0.0, cp.length_mm - 1.0, h)
    e3 = lambda x: cp.orthonormal_frame(x)[:, 2]
    # ẽ3 and ẽ3′ (central differences) where RK4 asks for them — each step's start, middle and
    # end — evaluated at once (the splines take arrays; the steps only combine them)
    at = np.column_stack((s[:-1], s[:-1] + h / 2, s[:-1] + h)).ravel()
    n3 = e3(at).reshape(-1, 3, 3)
    dn3 = ((e3(at + 1e-5) - e3(at - 1e-5)) / 2e-5).reshape(-1, 3, 3)
    rhs = lambda k, j, e1: -(e1 @ dn3[k, j]) * n3[k, j]
    e1 = cp.orthonormal_frame(s[:1])[0, 0]
    out = [e1]
    for k in range(len(s) - 1):
        k1 = rhs(k, 0, e1)
        k2 = rhs(k, 1, e1 + h / 2 * k1)
        k3 = rhs(k, 1, e1 + h / 2 * k2)
        k4 = rhs(k, 2, e1 + h * k3)
        e1 = e1 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(e1)
    discrete = parallel_contact_frame(cp, s)[:, 0]
    assert np.abs(np.array(out) - discrete).max() < 1e-3


def test_constant_kappa_on_a_prism_cylinder():
    """Lateral position R(1 − cos(p/R)) and ξ1 = R sin(p/R) of a constant-κg arc."""
    mesh = prism_cylinder(80.0, 200, height=400, rings=41)
    Ra = 150.0
    path = planar_path_from_pieces([200.0], [1 / Ra], [1 / Ra])
    start = find_start(mesh, [80.0, 0.5, 100.0], [0, 1, 0.2], 1.0)
    mp = map_path(surface_model(mesh, "smooth"), path, start, step_mm=4.0)
    cp = controller_path(mp.p, mp.points, mp.normals)
    s = np.arange(0.0, cp.length_mm, 1.0)
    q = path_quantities(cp, s, parallel_contact_frame(cp, s))
    assert np.abs(q.lateral - Ra * (1 - np.cos(s / Ra))).max() < 0.01
    assert np.abs(q.xi1 - Ra * np.sin(s / Ra)).max() < 0.01
    assert np.abs(q.phi - s / Ra).max() < 1e-3


def _strain(mesh, path, point, direction, width):
    from tapeplan.path.controller_path import path_quantities
    from tapeplan.path.stage import tape_edges

    start = find_start(mesh, point, direction, 2.0)
    mp = map_path(surface_model(mesh, "smooth"), path, start, step_mm=4.0)
    cp = controller_path(mp.p, mp.points, mp.normals)
    s = np.append(np.arange(0.0, cp.length_mm, 1.0), cp.length_mm)
    frame = parallel_contact_frame(cp, s)
    phi = path_quantities(cp, s, frame).phi
    edges = tape_edges(mp.surface, s, cp.position(s), frame, phi, phi - phi[0], width / 2)
    return edges.strain_left, edges.strain_right


MIXED = planar_path_from_pieces([60, 100, 80, 100], [0, 1 / 150, 1 / 150, 0], [0, 1 / 150, -0.01, -0.005])


def test_strain_is_zero_on_developable_parts():
    from shapes import prism_cone

    for mesh, point, direction in [(prism_cylinder(80.0, 200, 400, 41), [80, 0.5, 60], [0, 1, 0.35]),
                                   (prism_cone(120, 40, 240, 200, 41), [106.6, 1, 40], [0, 1, 0.4])]:
        left, right = _strain(mesh, MIXED, point, direction, 20.0)
        assert np.abs(left).max() < 1e-4 and np.abs(right).max() < 1e-4


def test_strain_of_a_small_circle_on_a_sphere():
    """A tape along a small circle of geodesic curvature κ on a sphere: its edges are the
    neighbouring latitude circles (polar angles α ∓ w/2R, cot α = κR), the cut edges arcs of
    (1 ∓ κw/2) times the centre's length: ε = sin(α ∓ w/2R) / (sin α (1 ∓ κw/2)) − 1."""
    import trimesh

    from tapeplan.geometry.mesh import prepare_mesh

    R, w, k = 100.0, 15.0, 1 / 150.0
    m = trimesh.creation.icosphere(subdivisions=6, radius=R)
    alpha, d = math.atan(1 / (k * R)), w / (2 * R)
    left, right = _strain(prepare_mesh(m.vertices, m.faces), planar_path_from_pieces([200.0], [k], [k]),
                          [R, 0, 0], [0, 1, 0], w)
    for eps, sign in ((left, 1), (right, -1)):
        exact = math.sin(alpha - sign * d) / (math.sin(alpha) * (1 - sign * k * w / 2)) - 1
        assert abs(np.mean(eps[5:-5]) - exact) < 0.02 * abs(exact), (np.mean(eps), exact)


def test_strain_on_a_sphere_is_that_of_geodesic_parallels():
    import trimesh

    from tapeplan.geometry.mesh import prepare_mesh

    R, w = 100.0, 20.0
    m = trimesh.creation.icosphere(subdivisions=6, radius=R)
    left, right = _strain(prepare_mesh(m.vertices, m.faces), planar_path_from_pieces([200.0], [0.0], [0.0]),
                          [31, 62, 71], [1, 0.2, -0.3], w)
    exact = math.cos(w / (2 * R)) - 1.0  # edges are geodesic parallels of the great circle
    for eps in (left, right):
        assert abs(np.mean(eps) - exact) < 0.05 * abs(exact)
        assert np.abs(eps - exact).max() < 0.05 * abs(exact)


def test_plot_writes_a_png(tmp_path, capsys):
    from tapeplan.cli import main

    assert main(["map", str(ROOT / "tapes" / "sphere-arc.yaml"), "--out", str(tmp_path), "--plot"]) == 0
    capsys.readouterr()
    data = (tmp_path / "sphere-arc.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_normal_derivative_is_analytic_and_the_json_spline_evaluates_the_same(tmp_path, capsys):
    import json

    from scipy.interpolate import BSpline
    from scipy.spatial.transform import Rotation

    from tapeplan.cli import main

    _, _, _, mp = _mapped("dome-mixed.yaml", 4.0)
    cp = controller_path(mp.p, mp.points, mp.normals)
    s = np.linspace(1.0, cp.length_mm - 1.0, 200)
    h = 1e-4
    fd = (cp.normal.normal(s + h) - cp.normal.normal(s - h)) / (2 * h)
    assert np.abs(cp.normal.normal_derivative(s) - fd).max() < 1e-7
    # A controller rebuilding both splines from the manifest gets the same path and normals.
    assert main(["map", str(ROOT / "tapes" / "dome-mixed.yaml"), "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    doc = json.loads((tmp_path / "demo.path.json").read_text())["controller_path"]
    pos = BSpline(np.array(doc["position"]["knots"]), np.array(doc["position"]["coefficients"]),
                  doc["position"]["degree"])
    assert np.abs(pos(s) - cp.position(s)).max() < 1e-8
    for nu in (1, 2, 3):  # π′, π″, π‴
        assert np.abs(pos.derivative(nu)(s) - cp.position.derivative(nu)(s)).max() < 1e-6
    nd = doc["normal"]
    knots, k = np.array(nd["knots"]), nd["degree"]
    basis = BSpline(knots, np.eye(len(knots) - k - 1), k)(s)
    cumulative = np.cumsum(basis[:, ::-1], axis=1)[:, ::-1][:, 1:]
    r = Rotation.from_quat(np.repeat([nd["q0_xyzw"]], len(s), axis=0))
    for i, w in enumerate(np.array(nd["omega_rotvec"])):
        r = r * Rotation.from_rotvec(cumulative[:, i:i + 1] * w)
    assert np.abs(r.apply([0, 0, 1]) - cp.normal.normal(s)).max() < 1e-9

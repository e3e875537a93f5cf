"""Free-form STEP faces on the design model (issue 22, point 1): B-spline and NURBS faces exact.

The compiled rational B-spline (tapeplan/geometry/bspline.py) is checked against OpenCASCADE's
own evaluation (``Geom_BSplineSurface.D2``, ``GeomAPI_ProjectPointOnSurf``) and, polynomial,
against scipy's NdBSpline.  Then tapes are mapped on free-form parts written with OpenCASCADE
(tests/data/make_step.py ``panel_step``: an 80 × 60 mm slab whose top is a bicubic B-spline,
polynomial or rational; tests/data/realparts/hood.stp) at ``--step-tolerance`` 0.5 and at the
default, and compared with an independent reference (tests/bspline_reference.py): every point
on OpenCASCADE's surface, and the whole path against eq. (14) integrated on that surface from
OpenCASCADE's derivatives.  The issue's bound is 1e-3 mm; the per-triangle patches of the
fallback were 6e-4 mm off at 0.01 and 9e-3 mm at 0.5 on hood.stp.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("cascadio")
pytest.importorskip("OCP")

from bspline_reference import OccSurface, reference_trace, step_faces  # noqa: E402

from tapeplan.cli import main  # noqa: E402
from tapeplan.formats.mesh_file import load_mesh  # noqa: E402
from tapeplan.formats.step_surfaces import bspline_data  # noqa: E402
from tapeplan.geometry.bspline import bspline_derivatives, bspline_project  # noqa: E402
from tapeplan.geometry.design_surface import (BSPLINE, PATCH, freeform_piece, freeform_row,  # noqa: E402
                                              build_design_geometry)
from tapeplan.geometry.mapping import find_start  # noqa: E402
from tapeplan.geometry.planar import planar_path_from_pieces  # noqa: E402
from tapeplan.geometry.surface_models import surface_model  # noqa: E402

_spec = importlib.util.spec_from_file_location("make_step", Path(__file__).parent / "data" / "make_step.py")
make_step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_step)

DATA = Path(__file__).resolve().parent / "data" / "realparts"
#: --step-tolerance 0.5 and the default (load_mesh's, the CLI's).
TOLERANCES = (0.5, 0.01)
#: The issue's bound and what the traces reach here (their own error is ~1e-6 mm).
BOUND_MM = 1e-3
STRAIGHT = planar_path_from_pieces([60.0], [0.0], [0.0])
CURVED = planar_path_from_pieces([10.0, 100.0 * math.radians(20.0), 10.0], [0.0, 0.01, 0.0], [0.0, 0.01, 0.0])
START, DIRECTION = (-30.0, 5.0, 10.0), (1.0, -0.1, 0.0)


@pytest.fixture(scope="module")
def panels(tmp_path_factory):
    out = tmp_path_factory.mktemp("freeform")
    files = {"bspline": out / "panel.step", "nurbs": out / "nurbs-panel.step"}
    make_step.panel_step(files["bspline"])
    make_step.panel_step(files["nurbs"], rational=True)
    return files


_MODELS, _REFERENCES = {}, {}


def model(part: Path, tol: float):
    if (part, tol) not in _MODELS:
        _MODELS[(part, tol)] = surface_model(load_mesh(part, step_tolerance_mm=tol), "design")
    return _MODELS[(part, tol)]


def _array1(values, kind):
    from OCP.OCP.collections import Array1_double, Array1_int

    out = (Array1_double if kind is float else Array1_int)(1, len(values))
    for k, x in enumerate(values):
        out.SetValue(k + 1, kind(x))
    return out


def random_nurbs(seed=1, periodic=False):
    """An OCP rational B-spline surface, degrees 3 × 2, non-uniform knots, weights 0.5 … 1.5
    (periodic in u: 6 poles, knots 0 … 3 each once)."""
    from OCP.Geom import Geom_BSplineSurface
    from OCP.gp import gp_Pnt
    from OCP.OCP.collections import Array2_double, Array2_gp_Pnt

    rng = np.random.default_rng(seed)
    nu, nv = 6, 5
    poles, weights = Array2_gp_Pnt(1, nu, 1, nv), Array2_double(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            if periodic:
                a = 2 * math.pi * i / nu
                x, y = 50 * math.cos(a), 50 * math.sin(a)
            else:
                x, y = 40.0 * i, 30.0 * j
            poles.SetValue(i + 1, j + 1, gp_Pnt(x, y if not periodic else y, 10 * math.sin(i + j) + 3 * rng.normal()
                                                 + (25.0 * j if periodic else 0.0)))
            weights.SetValue(i + 1, j + 1, 0.5 + rng.random())
    if periodic:
        ku, mu = [0.0, 0.4, 1.0, 1.7, 2.2, 2.6, 3.0], [1, 1, 1, 1, 1, 1, 1]
    else:
        ku, mu = [0.0, 0.3, 1.0, 2.0], [4, 1, 1, 4]
    kv, mv = [0.0, 0.5, 0.7, 1.5], [3, 1, 1, 3]
    return Geom_BSplineSurface(poles, weights, _array1(ku, float), _array1(kv, float), _array1(mu, int),
                               _array1(mv, int), 3, 2, periodic, False)


def occ_d2(surface, u, v):
    """σ, σ_u, σ_v, σ_uu, σ_uv, σ_vv from OCP's D2 (rows, in bspline_derivatives' order)."""
    from OCP.gp import gp_Pnt, gp_Vec

    p, w = gp_Pnt(), [gp_Vec() for _ in range(5)]
    surface.D2(u, v, p, *w)
    d1u, d1v, d2u, d2v, d2uv = ([c.X(), c.Y(), c.Z()] for c in w)
    return np.array([[p.X(), p.Y(), p.Z()], d1u, d1v, d2u, d2uv, d2v])


@pytest.mark.parametrize("periodic", [False, True])
def test_rational_b_spline_is_opencascades_to_1e_9(periodic):
    """Point and derivatives to 2nd order at 200 random (u, v), past the knot range too (the end
    span's polynomial; a periodic direction wraps round), against Geom_BSplineSurface.D2; and
    the closest point of points up to 3 mm off the surface against GeomAPI_ProjectPointOnSurf."""
    from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
    from OCP.gp import gp_Pnt

    surface = random_nurbs(periodic=periodic)
    data = bspline_data(surface)
    assert data.weights.min() < 0.9 and (data.period_u == 3.0) == periodic
    row = freeform_row(data)
    rng = np.random.default_rng(2)
    u0, u1, v0, v1 = surface.Bounds()
    for _ in range(200):
        u = rng.uniform(u0 - 0.05 * (u1 - u0), u1 + 0.05 * (u1 - u0))
        v = rng.uniform(v0 - 0.05 * (v1 - v0), v1 + 0.05 * (v1 - v0))
        mine, ref = bspline_derivatives(row, u, v), occ_d2(surface, u, v)
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    for _ in range(100):
        d = bspline_derivatives(row, rng.uniform(u0 + 0.1, u1 - 0.1), rng.uniform(v0 + 0.1, v1 - 0.1))
        n = np.cross(d[1], d[2])
        x = d[0] + rng.uniform(-3.0, 3.0) * n / np.linalg.norm(n)
        uv = np.full(2, np.nan)
        q = bspline_derivatives(row, *bspline_project(row, x, uv))[0]
        near = GeomAPI_ProjectPointOnSurf(gp_Pnt(*x), surface).NearestPoint()
        assert np.linalg.norm(q - [near.X(), near.Y(), near.Z()]) < 1e-9


def test_polynomial_b_spline_is_scipys():
    """A polynomial surface (all weights 1): point and derivatives against scipy's NdBSpline."""
    from scipy.interpolate import NdBSpline

    rng = np.random.default_rng(3)
    nu, nv, p, q = 7, 5, 3, 2
    ku = np.concatenate(([0.0] * 4, [0.5, 0.9, 2.0], [3.0] * 4))
    kv = np.concatenate(([0.0] * 3, [0.2, 0.8], [1.0] * 3))
    poles = rng.normal(size=(nu, nv, 3)) * 20
    from tapeplan.geometry.bspline import bspline_row

    row = bspline_row(BSPLINE, p, q, ku, kv, poles, np.ones((nu, nv)))
    spline = NdBSpline((ku, kv), poles, (p, q))
    uv = np.column_stack((rng.uniform(0, 3, 100), rng.uniform(0, 1, 100)))
    mine = np.array([bspline_derivatives(row, u, v) for u, v in uv])
    for k, nu_ in enumerate([(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]):
        np.testing.assert_allclose(mine[:, k], spline(uv, nu=nu_), rtol=0, atol=1e-9)


def test_freeform_faces_are_read_matched_and_checked(panels, monkeypatch):
    """All six faces of the panel (a B-spline top and bottom, four extrusions of B-spline
    edges) are B-spline pieces, none falls back; a surface that is not the face's (moved by
    0.1 mm) does not hold its triangles and is refused; without OCP every face falls back to
    the per-triangle patches, as before."""
    m = model(panels["nurbs"], 0.5)
    geo, mesh = m.geometry, m.mesh
    assert (geo.analytic_faces, geo.freeform_faces, geo.fallback_faces) == (0, 6, 0)
    assert {geo.kind(c) for c in range(geo.n_pieces)} == {BSPLINE}
    assert sorted(s.source for s in mesh.brep.freeform) == ["SurfaceOfLinearExtrusion"] * 4 + ["bspline"] * 2
    top = int(mesh.brep.face_ids[mesh.closest_point(np.array(START))[0]])
    tri = np.flatnonzero(mesh.brep.face_ids == top)
    surface = mesh.brep.freeform[top]
    assert freeform_piece(surface, mesh.vertices, mesh.faces[tri], mesh.face_normals[tri], np.ones(len(tri)))
    moved = replace(surface, poles=surface.poles + [0.0, 0.0, 0.1])
    assert freeform_piece(moved, mesh.vertices, mesh.faces[tri], mesh.face_normals[tri], np.ones(len(tri))) is None
    import tapeplan.formats.step_surfaces as step_surfaces

    monkeypatch.setattr(step_surfaces, "ocp_available", lambda: False)
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", "off")  # a fresh read without OCP, not the entry read above
    bare = load_mesh(panels["nurbs"], step_tolerance_mm=0.5)
    assert bare.brep.freeform == () and bare.n_faces == mesh.n_faces
    old = build_design_geometry(bare)
    assert (old.freeform_faces, old.fallback_faces) == (0, 6)
    assert {old.kind(c) for c in range(old.n_pieces)} == {PATCH}


def _compare(part: Path, tol: float, path, start, direction, reference_key):
    """Trace ``path`` on the design model of ``part`` at ``tol``; (largest distance to
    OpenCASCADE's surface, largest distance to the reference trace) in mm."""
    m = model(part, tol)
    st = find_start(m.mesh, np.asarray(start, float), np.asarray(direction, float), 60.0)
    res = m.trace(path, st, np.linspace(0.0, path.total_length, 41))
    assert res.status == "ok"
    surfaces = _REFERENCES.setdefault(part, [OccSurface(f) for f in step_faces(part)])
    top = min(surfaces, key=lambda s: s.project(res.points[len(res.p) // 2])[1])
    off = max(top.project(x)[1] for x in res.points)
    if reference_key not in _REFERENCES:  # the same start on the exact surface at every tolerance
        _REFERENCES[reference_key] = reference_trace(top, path, res.points[0], res.tangents[0], res.normals[0], res.p)
    return off, float(np.linalg.norm(_REFERENCES[reference_key] - res.points, axis=1).max())


@pytest.mark.parametrize("tol", TOLERANCES)
@pytest.mark.parametrize("kind", ["bspline", "nurbs"])
def test_straight_and_curved_tapes_follow_the_exact_surface(panels, kind, tol):
    """A straight 60 mm tape and a curved one (line, R 100 arc of 20°, line) across the top of
    the polynomial and the rational panel: on OpenCASCADE's surface to 1e-9 mm and along
    OpenCASCADE's eq. (14) path to 1e-4 mm (the issue's bound is 1e-3), at both tolerances."""
    for name, path in (("straight", STRAIGHT), ("curved", CURVED)):
        off, along = _compare(panels[kind], tol, path, START, DIRECTION, (kind, name))
        assert off < 1e-9 and along < 0.1 * BOUND_MM, (name, off, along)


def test_hood_arc_follows_the_exact_surface():
    """The hood's tape (line 40, R 300 arc of 30°, line 40 across the crown) at --step-tolerance
    0.5: on the exact surface and its eq. (14) path (the fallback was 9e-3 mm off here)."""
    tape = yaml.safe_load((DATA / "hood-arc.yaml").read_text())
    path = planar_path_from_pieces([40.0, 300.0 * math.radians(30.0), 40.0], [0.0, 1 / 300, 0.0],
                                   [0.0, 1 / 300, 0.0])
    off, along = _compare(DATA / "hood.stp", 0.5, path, tape["placement"]["start"], tape["placement"]["direction"],
                          "hood")
    assert off < 1e-9 and along < 0.1 * BOUND_MM, (off, along)


def test_map_on_the_nurbs_panel_writes_the_exact_path(panels, tmp_path, capsys):
    """Through the CLI (--surface design, --step-tolerance 0.5): path.csv's points are the
    reference's eq. (14) path on OpenCASCADE's surface."""
    import csv

    tape = tmp_path / "arc.yaml"
    tape.write_text(yaml.safe_dump({
        "name": "arc", "width": 20.0, "path": {"segments": [{"line": 10}, {"arc": {"radius": 100, "angle": 20}},
                                                            {"line": 10}]},
        "placement": {"object": str(panels["nurbs"]), "start": list(START), "direction": list(DIRECTION),
                      "tolerance": 30}}))
    code = main(["map", str(tape), "--out", str(tmp_path / "out"), "--surface", "design", "--step-tolerance", "0.5"])
    _, err = capsys.readouterr()
    assert code == 0, err
    rows = list(csv.reader(line for line in (tmp_path / "out" / "arc.path.csv").read_text().splitlines()
                           if not line.startswith("#")))
    col = {k: i for i, k in enumerate(rows[0])}
    data = np.array([[float(r[col[k]]) for k in ("p", "x", "y", "z")] for r in rows[1:]])
    surface = min((OccSurface(f) for f in step_faces(panels["nurbs"])), key=lambda s: s.project(data[0, 1:])[1])
    res = model(panels["nurbs"], 0.5).trace(CURVED, find_start(model(panels["nurbs"], 0.5).mesh, np.array(START),
                                                               np.array(DIRECTION), 30.0), [0.0])
    ref = reference_trace(surface, CURVED, data[0, 1:], res.tangents[0], res.normals[0], data[:, 0])
    assert np.linalg.norm(ref - data[:, 1:], axis=1).max() < 0.1 * BOUND_MM

"""The tape edges' many short traces at once (``SurfaceModel.trace_ends``).

The smooth and the flat model take every trace in one compiled call by their tracers' own
kernels; each end must be what the single trace gives, to the bit, NaN where it stops early
(the mesh's boundary, a non-manifold edge).  On a CAD-style panel (a fan of slivers round a
vertex, long slivers out to the boundary) and on the prism cylinder, where the ends are also
the closed-form geodesics'.
"""

import math

import numpy as np
import pytest

from tapeplan.geometry import smooth_trace
from tapeplan.geometry.mapping import find_start
from tapeplan.geometry.mesh import barycentric, prepare_mesh
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.surface_models import surface_model
from shapes import develop_cylinder, prism_cylinder

MODELS = ("smooth", "flat")


def _zip(inner, outer, ang_in, ang_out):
    """Triangles between two loops of vertices round the origin (ids, ascending angles), zipped
    by angle as a CAD exporter joins two rings: long thin triangles where their spacings differ."""
    faces, i, o = [], 0, 0
    ni, no = len(inner), len(outer)
    while i < ni or o < no:
        a_i = ang_in[(i + 1) % ni] + (2 * math.pi if i + 1 >= ni else 0.0)
        a_o = ang_out[(o + 1) % no] + (2 * math.pi if o + 1 >= no else 0.0)
        if o >= no or (i < ni and a_i <= a_o):
            faces.append((inner[i], outer[o % no], inner[(i + 1) % ni]))
            i += 1
        else:
            faces.append((inner[i % ni], outer[o], outer[(o + 1) % no]))
            o += 1
    return faces


@pytest.fixture(scope="module")
def panel():
    """A 100 mm square panel, flat within r = 36 mm and curving up beyond (z = 0.004 (r − 36)²),
    open: a fan of 50 triangles round the centre vertex (two of them slivers 2e-3 and 4e-4 mm
    wide, aspect ratio up to 5e4), zipped to a ring of 40 and that to the square's 8 boundary
    vertices by long slivers."""
    ring = np.sort(np.concatenate((2 * math.pi * np.arange(48) / 48, [1e-4, 2 * math.pi * 17 / 48 + 2e-5])))
    mid = 2 * math.pi * (np.arange(40) + 0.5) / 40
    square = 50.0 * np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], float)
    square_angle = np.arctan2(square[:, 1], square[:, 0]) % (2 * math.pi)
    order = np.argsort(square_angle)
    xy = np.vstack(([[0.0, 0.0]], 20.0 * np.column_stack((np.cos(ring), np.sin(ring))),
                    35.0 * np.column_stack((np.cos(mid), np.sin(mid))), square[order]))
    V = np.column_stack((xy, 0.004 * np.maximum(np.hypot(xy[:, 0], xy[:, 1]) - 36.0, 0.0) ** 2))
    ring_ids = list(1 + np.arange(len(ring)))
    mid_ids = list(ring_ids[-1] + 1 + np.arange(len(mid)))
    square_ids = list(mid_ids[-1] + 1 + np.arange(len(square)))
    F = [(0, ring_ids[k], ring_ids[(k + 1) % len(ring)]) for k in range(len(ring))]
    F = np.array(F + _zip(ring_ids, mid_ids, ring, mid) + _zip(mid_ids, square_ids, mid, square_angle[order]))
    P = V[F]
    down = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 2] < 0
    F[down] = F[down][:, [0, 2, 1]]  # all facing +z
    return prepare_mesh(V, F)


@pytest.fixture(scope="module")
def cylinder():
    return prism_cylinder(80.0, 200, height=400, rings=41)


def panel_starts(mesh, n=150, seed=4):
    """Random points and directions on the panel; the fan's centre and ring vertices in several
    directions; and 12 starts aimed at the centre (8 of them 3 mm from it, between the fan's
    edges, 4 on ring vertices, along them): their traces leave through the centre vertex."""
    rng = np.random.default_rng(seed)
    faces = rng.integers(mesh.n_faces, size=n)
    points = np.einsum("ij,ijk->ik", rng.dirichlet([1, 1, 1], size=n), mesh.vertices[mesh.faces[faces]])
    directions = np.cross(mesh.face_normals[faces], rng.normal(size=(n, 3)))
    angles = np.linspace(0.1, 2 * math.pi + 0.1, 12, endpoint=False)
    for v in (0, 1, 2, 18):
        points = np.vstack((points, np.repeat(mesh.vertices[v:v + 1], len(angles), axis=0)))
        directions = np.vstack((directions, np.column_stack((np.cos(angles), np.sin(angles), 0 * angles))))
    rays = 0.3 + 0.77 * np.arange(8)
    aimed = np.vstack((3.0 * np.column_stack((np.cos(rays), np.sin(rays), 0 * rays)), mesh.vertices[[1, 5, 20, 33]]))
    points, directions = np.vstack((points, aimed)), np.vstack((directions, -aimed))
    return [find_start(mesh, x, d, math.inf) for x, d in zip(points, directions)]


def one_by_one(model, path, starts):
    """The ends by one trace each (the base class's loop)."""
    return SurfaceModel.trace_ends(model, path, starts)


@pytest.mark.parametrize("surface", MODELS)
@pytest.mark.parametrize("length", [6.0, 30.0])
def test_ends_on_a_cad_panel_are_the_single_traces(panel, surface, length, monkeypatch):
    """Every end to the bit; the traces that run off the panel NaN.  The smooth model leaves
    only the traces through a vertex to its single tracer (here those aimed at the centre); on
    the flat one a trace within the flat disc is the straight line, through the centre too."""
    model = surface_model(panel, surface)
    path = planar_path_from_pieces([length], [0.0], [0.0])
    starts = panel_starts(panel)
    traced = []
    inner = smooth_trace.trace_smooth
    monkeypatch.setattr(smooth_trace, "trace_smooth", lambda *a, **k: traced.append(1) or inner(*a, **k))
    ends = model.trace_ends(path, starts)
    monkeypatch.undo()
    assert np.array_equal(ends, one_by_one(model, path, starts), equal_nan=True)
    off = np.isnan(ends[:, 0])
    assert np.all(np.isnan(ends[off])) and 0 < np.sum(off) < len(starts) / 2
    if surface == "smooth":
        assert 0 < len(traced) <= 12
    else:  # the polyhedron is flat within r = 36 mm: there a trace is the straight line
        inside = np.array([np.hypot(*s.point[:2]) + length < 35.0 for s in starts])
        straight = np.array([s.point + length * s.direction for s in starts])
        assert np.sum(inside) > 20
        np.testing.assert_allclose(ends[inside], straight[inside], atol=1e-9)


def test_a_non_manifold_edge_ends_the_traces_as_one_by_one():
    """Two squares and a fin on their shared edge x = 10: the traces across it stop there (NaN),
    those heading away from it end on the plane."""
    V = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [20, 0, 0], [20, 10, 0],
                  [10, 0, 10], [10, 10, 10]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2], [1, 2, 7], [1, 7, 6]])
    mesh = prepare_mesh(V, F)
    path = planar_path_from_pieces([6.0], [0.0], [0.0])
    y = np.linspace(2.0, 8.0, 7)
    points = np.column_stack((np.full(14, 6.0), np.tile(y, 2), np.zeros(14)))
    directions = np.repeat([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], 7, axis=0)
    starts = [find_start(mesh, x, d, 1.0) for x, d in zip(points, directions)]
    for surface in MODELS:
        model = surface_model(mesh, surface)
        ends = model.trace_ends(path, starts)
        assert np.array_equal(ends, one_by_one(model, path, starts), equal_nan=True)
        assert np.all(np.isnan(ends[:7])) and not np.any(np.isnan(ends[7:]))


#: The smooth model's cylinder: its Phong surface is the true cylinder to ~2e-6 mm
#: (test_smooth.CYL_TOL_MM); measured end errors over 10 mm ≤ 1.8e-6 mm.
SMOOTH_CYLINDER_TOL_MM = 2e-5
#: The flat model is exact on the prism: measured ≤ 2.6e-10 mm off the developed line.
FLAT_CYLINDER_TOL_MM = 1e-8


@pytest.mark.parametrize("surface", MODELS)
def test_ends_on_a_cylinder_are_its_geodesics(cylinder, surface):
    """10 mm from 120 points of the 200-section prism cylinder (R = 80 mm) at headings all
    round: the same ends as one by one; on the smooth model the helix of the true cylinder from
    the lifted start, on the flat one the straight line of the prism's isometric development."""
    R, N, L = 80.0, 200, 10.0
    rng = np.random.default_rng(8)
    a, z, heading = rng.uniform(0, 2 * math.pi, 120), rng.uniform(30, 370, 120), rng.uniform(0, 2 * math.pi, 120)
    around = np.column_stack((-np.sin(a), np.cos(a), 0 * a))
    directions = np.cos(heading)[:, None] * around + np.sin(heading)[:, None] * [0, 0, 1.0]
    points = np.column_stack((R * np.cos(a), R * np.sin(a), z))
    starts = [find_start(cylinder, x, d, 0.1) for x, d in zip(points, directions)]
    model = surface_model(cylinder, surface)
    path = planar_path_from_pieces([L], [0.0], [0.0])
    ends = model.trace_ends(path, starts)
    assert np.array_equal(ends, one_by_one(model, path, starts))
    if surface == "smooth":  # from the start lifted onto the patch
        lifted = np.array([model.point_normal(s.face, barycentric(cylinder, s.face, s.point))[0] for s in starts])
        a0 = np.arctan2(lifted[:, 1], lifted[:, 0])
        helix = np.column_stack((R * np.cos(a0 + L * np.cos(heading) / R), R * np.sin(a0 + L * np.cos(heading) / R),
                                 lifted[:, 2] + L * np.sin(heading)))
        err = np.linalg.norm(ends - helix, axis=1).max()
        assert err < SMOOTH_CYLINDER_TOL_MM, err
    else:
        err = 0.0
        for s, end in zip(starts, ends):  # (each start, a point just ahead of it, its end)
            dev = develop_cylinder(np.vstack((s.point, s.point + 1e-3 * s.direction, end)), R, N)
            ahead = (dev[1] - dev[0]) / np.linalg.norm(dev[1] - dev[0])
            err = max(err, np.abs(dev[2] - dev[0] - L * ahead).max())
        assert err < FLAT_CYLINDER_TOL_MM, err

"""Acceptance 1: on developable prisms the flat model is the planar path, to 1e-6 mm."""

import math

import numpy as np
import pytest

from tapeplan.geometry.mapping import find_start, map_path
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface_models import surface_model
from shapes import develop_cone, develop_cylinder, prism_cone, prism_cylinder

# Mixed line / arc / clothoid tape, 340 mm, turning both ways.
MIXED = planar_path_from_pieces([60, 100, 80, 100], [0, 1 / 150, 1 / 150, 0], [0, 1 / 150, -0.01, -0.005])


def _aligned(dev, mp, develop):
    """Development moved so that its start is the origin and its start tangent is +x."""
    eps = 1e-3
    ahead = develop(np.vstack((mp.points[0], mp.points[0] + eps * mp.tangents[0])))
    t = ahead[1] - ahead[0]
    th = math.atan2(t[1], t[0])
    rot = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    return (dev - dev[0]) @ rot.T


def test_prism_cylinder_development_is_the_planar_path():
    R, N = 80.0, 200
    mesh = prism_cylinder(R, N, height=400, rings=41)
    apothem = R * math.cos(math.pi / N)
    start = find_start(mesh, [apothem * math.cos(0.3 * math.pi / N), apothem * math.sin(0.3 * math.pi / N), 60],
                       [0, 1, 0.35], 1.0)
    mp = map_path(surface_model(mesh, "flat"), MIXED, start, step_mm=1.0)
    assert mp.length_mm >= 300
    develop = lambda x: develop_cylinder(x, R, N)
    dev = _aligned(develop(mp.points), mp, develop)
    err = np.abs(dev - MIXED.position(mp.p)).max()
    assert err < 1e-6, err
    assert mp.trace.faces_crossed > 150


def test_prism_cone_development_is_the_planar_path():
    r0, r1, H, N = 120.0, 40.0, 240.0, 200
    mesh = prism_cone(r0, r1, H, N, rings=41)
    z = 40.0
    r = (r0 + (r1 - r0) * z / H) * math.cos(math.pi / N)
    a = 0.37 * 2 * math.pi / N
    start = find_start(mesh, [r * math.cos(a), r * math.sin(a), z], [0, 1, 0.4], 1.0)
    mp = map_path(surface_model(mesh, "flat"), MIXED, start, step_mm=1.0)
    assert mp.points[:, 2].max() < H and mp.points[:, 2].min() > 0
    develop = lambda x: develop_cone(x, r0, r1, H, N)
    dev = _aligned(develop(mp.points), mp, develop)
    err = np.abs(dev - MIXED.position(mp.p)).max()
    assert err < 1e-6, err


@pytest.mark.parametrize("direction", [[0, 0, 1], [0, 1, 0]])
def test_path_along_edges_and_through_vertices(direction):
    """Start on a vertex and run exactly along an edge line (axial) or a ring (around)."""
    R, N = 80.0, 200
    mesh = prism_cylinder(R, N, height=400, rings=41)
    v = 5 * N + 3  # a vertex on ring 5
    start = find_start(mesh, mesh.vertices[v], direction, 1e-6)
    assert start.on == "vertex"
    path = planar_path_from_pieces([200.0], [0.0], [0.0])
    mp = map_path(surface_model(mesh, "flat"), path, start, step_mm=2.0)
    dev = develop_cylinder(mp.points, R, N)
    dist = np.linalg.norm(dev - dev[0], axis=1)
    assert np.abs(dist - mp.p).max() < 1e-9
    assert mp.trace.vertex_hits > 0

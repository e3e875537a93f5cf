"""Acceptance 2: κg = 0 on an irregular freeform mesh is potpourri3d's straightest geodesic."""

import numpy as np
import pytest

pp3d = pytest.importorskip("potpourri3d")

from tapeplan.geometry.flat import trace_flat
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.trace_types import OK, SurfaceStart
from shapes import height_field


@pytest.fixture(scope="module")
def freeform():
    mesh = height_field(nx=90, ny=70, jitter=0.35, seed=11)
    return mesh, pp3d.GeodesicTracer(mesh.vertices, mesh.faces)


@pytest.mark.parametrize("seed", range(8))
def test_geodesic_matches_potpourri3d(freeform, seed):
    mesh, tracer = freeform
    rng = np.random.default_rng(seed)
    # Start faces away from the boundary so both tracers run the full length.
    centre = mesh.vertices[mesh.faces].mean(axis=1)
    inner = np.flatnonzero((np.abs(centre[:, 0]) < 40) & (np.abs(centre[:, 1]) < 30))
    face = int(rng.choice(inner))
    bary = rng.dirichlet([2.0, 2.0, 2.0])
    point = bary @ mesh.vertices[mesh.faces[face]]
    n = mesh.face_normals[face]
    d = np.cross(n, rng.normal(size=3))
    d /= np.linalg.norm(d)
    length = 70.0
    ref = tracer.trace_geodesic_from_face(face, bary, d * length)
    result = trace_flat(mesh, planar_path_from_pieces([length], [0.0], [0.0]),
                        SurfaceStart(face, point, d), np.array([0.0, length]))
    assert result.status == OK
    # Same polyline: one node per edge crossing, at the same places.
    assert len(result.node_points) == len(ref)
    assert np.abs(result.node_points - ref).max() < 1e-4
    assert np.linalg.norm(result.points[-1] - ref[-1]) < 1e-4
    assert result.faces_crossed > 30

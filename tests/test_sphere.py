"""Acceptance 3: constant κg on a sphere is the small circle κg = cot(ρ)/R; flat vs smooth.

The reference numbers are potpourri3d's straightest geodesics (exact on the polyhedron):
a 250 mm geodesic on icospheres of R = 100 mm ends 0.49 / 0.25 / 0.12 mm off the great
circle at 5k / 20k / 82k faces.  The smooth model must be at least 5× better.
"""

import math

import numpy as np
import pytest
import trimesh

from tapeplan.geometry.mapping import find_start, map_path
from tapeplan.geometry.mesh import prepare_mesh
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface_models import surface_model
from shapes import sphere_circle

R = 100.0
POLYHEDRAL_REFERENCE_MM = {4: 0.49, 5: 0.25, 6: 0.12}
LENGTH = 250.0


@pytest.fixture(scope="module", params=[4, 5, 6])
def icosphere(request):
    m = trimesh.creation.icosphere(subdivisions=request.param, radius=R)
    return request.param, prepare_mesh(m.vertices, m.faces)


def end_errors(mesh, rho, starts):
    kappa = 0.0 if rho == math.pi / 2 else 1.0 / (R * math.tan(rho))
    path = planar_path_from_pieces([LENGTH], [kappa], [kappa])
    out = {}
    for surface in ("flat", "smooth"):
        model = surface_model(mesh, surface)
        errs = []
        for point, direction in starts:
            start = find_start(mesh, point, direction, 1.0)
            mp = map_path(model, path, start, step_mm=LENGTH)
            # Exact curve from the surface start on the true sphere, with the tangent there.
            x0 = start.point / np.linalg.norm(start.point) * R
            n0 = x0 / R
            t0 = mp.tangents[0] - (mp.tangents[0] @ n0) * n0
            t0 /= np.linalg.norm(t0)
            errs.append(float(np.linalg.norm(mp.points[-1] - sphere_circle(x0, t0, kappa, LENGTH, R))))
        out[surface] = max(errs)
    return out


STARTS = [(np.array([31.0, 62.0, 71.0]), np.array([1.0, 0.2, -0.3])),
          (np.array([-80.0, 20.0, -55.0]), np.array([0.1, 1.0, 0.25])),
          (np.array([10.0, -95.0, 30.0]), np.array([0.7, 0.1, 0.4]))]


@pytest.mark.parametrize("rho_deg", [90.0, 60.0])
def test_small_circle_end_error(icosphere, rho_deg, record_property):
    subdiv, mesh = icosphere
    errs = end_errors(mesh, math.radians(rho_deg), STARTS)
    record_property("end_error_mm", errs)
    print(f"\nicosphere {mesh.n_faces} faces, rho {rho_deg:g} deg: flat {errs['flat']:.4f} mm, "
          f"smooth {errs['smooth']:.5f} mm")
    ref = POLYHEDRAL_REFERENCE_MM[subdiv]
    # The flat model is the polyhedral one: of the order of the reference, no better.
    assert 0.2 * ref < errs["flat"] < 4 * ref
    # The smooth model: at least 5x better than the polyhedral reference.
    assert errs["smooth"] < ref / 5

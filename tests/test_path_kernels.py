"""The controller path's compiled loops against the library code they stand for, to the bit, and
the roll-reach check's face prefilter against python-fcl on every face within reach."""

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from tapeplan.geometry.mesh import prepare_mesh
from tapeplan.path.controller_path import _chained_quaternions, _transported_e1
from tapeplan.path.roll_reach import core_collisions, part_bvh


def test_quaternion_chains_are_scipys_products():
    rng = np.random.default_rng(11)
    q0 = Rotation.random(random_state=1)
    # small and large turns, as between samples 4 mm apart and across a crease
    factors = Rotation.from_rotvec(rng.normal(size=(300, 3)) * rng.choice([1e-6, 1e-2, 1.0], size=(300, 1)))
    for on_left in (True, False):
        chain = _chained_quaternions(q0.as_quat(), factors.as_quat(), on_left)
        r = q0
        expected = [r.as_quat()]
        for f in factors:
            r = f * r if on_left else r * f
            expected.append(r.as_quat())
        assert np.array_equal(chain, np.array(expected))


def test_frame_walk_is_numpys_projection_step():
    rng = np.random.default_rng(12)
    e3 = np.cumsum(rng.normal(size=(2000, 3)) * 0.01, axis=0) + [0.0, 0.0, 1.0]
    e3 /= np.linalg.norm(e3, axis=1)[:, None]
    e1 = np.empty_like(e3)
    e1[0] = np.cross([0.0, 1.0, 0.0], e3[0])
    e1[0] /= np.linalg.norm(e1[0])
    for k in range(1, len(e3)):
        v = e1[k - 1] - (e3[k] @ e1[k - 1]) * e3[k]
        e1[k] = v / np.linalg.norm(v)
    assert np.array_equal(_transported_e1(e1[0], e3), e1)


def test_core_collisions_are_fcls_on_every_face_within_reach():
    import fcl

    # inside a tube of radius 30 mm (the core of a 19 mm roll hits it where the roll lies
    # across the tube) and outside it (convex: nothing comes near the core)
    tube = trimesh.creation.cylinder(radius=30.0, height=200.0, sections=48)
    mesh = prepare_mesh(tube.vertices, tube.faces)
    rng = np.random.default_rng(13)
    rows = []
    for inside in (True, False):
        a = rng.uniform(0, 2 * np.pi, 40)
        z = rng.uniform(-60, 60, 40)
        points = np.column_stack((30 * np.cos(a), 30 * np.sin(a), z))
        out = np.column_stack((np.cos(a), np.sin(a), np.zeros(40)))
        e3 = -out if inside else out
        tilt = rng.uniform(0, np.pi, 40)  # the roll's axis from along the tube to across it
        tangent = np.column_stack((-np.sin(a), np.cos(a), np.zeros(40)))
        e2 = np.cos(tilt)[:, None] * [0.0, 0.0, 1.0] + np.sin(tilt)[:, None] * tangent
        rows.append((points, e2, e3))
    part = part_bvh(mesh)
    core = fcl.Cylinder(19.0 - 3.0, 60.0)
    for points, e2, e3 in rows:
        hits = core_collisions(mesh, 19.0, 60.0, 3.0, points, e2, e3)
        expected = []
        for x, z, n in zip(points, e2, e3):
            xaxis = n - (n @ z) * z
            xaxis /= np.linalg.norm(xaxis)
            obj = fcl.CollisionObject(core, fcl.Transform(np.column_stack((xaxis, np.cross(z, xaxis), z)),
                                                          x + 19.0 * n))
            expected.append(fcl.collide(obj, part, fcl.CollisionRequest(), fcl.CollisionResult()) > 0)
        assert np.array_equal(hits, expected)
    assert core_collisions(mesh, 19.0, 60.0, 3.0, *rows[0]).any()
    assert not core_collisions(mesh, 19.0, 60.0, 3.0, *rows[1]).any()

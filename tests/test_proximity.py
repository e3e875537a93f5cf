"""The conservative mesh distance bounds (geometry/proximity) and their use in the collision world.

References: python-fcl's exact distances on BVHs of the whole mesh (built here, not by tapeplan),
and the closed-form distance from a point to a sphere.  Meshes: a CAD-style plate with a hole
(a fan of rim-to-corner slivers around it) and a jittered freeform height field.
"""

from __future__ import annotations

import numpy as np
import pytest

from tapeplan.geometry.proximity import ConvexSolid, mesh_clusters, mesh_proximity, signed_distance

from shapes import height_field


def fan_plate(hole_sections: int = 24):
    """A 200 × 120 × 10 mm plate (m) with a 20 mm-radius bore: top and bottom each a fan from the
    bore's rim to the four corners (long slivers), the bore's wall in rim-to-rim slivers."""
    ring = [(0.02 * np.cos(a), 0.02 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, hole_sections, endpoint=False)]
    corners = [(0.1, 0.06), (-0.1, 0.06), (-0.1, -0.06), (0.1, -0.06)]
    verts, faces = [], []
    for z in (0.0, 0.01):
        base = len(verts)
        verts += [(x, y, z) for x, y in ring] + [(x, y, z) for x, y in corners]
        n = len(ring)
        for i in range(n):
            j = (i + 1) % n
            ang = np.arctan2(ring[i][1], ring[i][0]) % (2 * np.pi)
            c = base + n + int(((ang + np.pi / 4) % (2 * np.pi)) // (np.pi / 2))
            tri = (base + i, base + j, c)
            faces.append(tri if z else tri[::-1])
        for k in range(4):  # the corner triangles between consecutive corners and the rim
            a = np.pi / 4 + k * np.pi / 2
            i = int(np.argmin([abs((np.arctan2(y, x) - a + np.pi) % (2 * np.pi) - np.pi) for x, y in ring]))
            tri = (base + n + k, base + n + (k + 1) % 4, base + i)
            faces.append(tri if z else tri[::-1])
    n = len(ring) + 4
    for i in range(len(ring)):
        j = (i + 1) % len(ring)
        faces += [(i, n + j, j), (i, n + i, n + j)]
    return np.array(verts), np.array(faces)


def freeform():
    mesh = height_field(nx=30, ny=22)
    return mesh.vertices / 1000.0, mesh.faces


#: python-fcl's GJK distances are off by up to ~1e-7 m here: the bounds are widened as the world's are.
GJK_MARGIN = 1e-5

SOLIDS = [ConvexSolid("cylinder", (0.07, 0.145)), ConvexSolid("sphere", (0.0634,)),
          ConvexSolid("capsule", (0.03, 0.05)), ConvexSolid("box", (0.2, 0.04, 0.3))]


def _fcl_shape(solid: ConvexSolid):
    import fcl

    if solid.kind == "cylinder":
        return fcl.Cylinder(solid.size[0], 2 * solid.size[1])
    if solid.kind == "capsule":
        return fcl.Capsule(solid.size[0], 2 * solid.size[1])
    if solid.kind == "sphere":
        return fcl.Sphere(solid.size[0])
    return fcl.Box(*(2 * np.asarray(solid.size)))


def _fcl_distance(vertices, faces, solid, pose) -> float:
    import fcl

    bvh = fcl.BVHModel()
    bvh.beginModel(len(vertices), len(faces))
    bvh.addSubModel(np.ascontiguousarray(vertices, float), np.ascontiguousarray(faces, np.int32))
    bvh.endModel()
    mesh = fcl.CollisionObject(bvh, fcl.Transform())
    other = fcl.CollisionObject(_fcl_shape(solid), fcl.Transform(pose[:3, :3], pose[:3, 3]))
    return fcl.distance(mesh, other, fcl.DistanceRequest(), fcl.DistanceResult())


def _random_pose(rng, centre, reach):
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = centre + rng.uniform(-reach, reach, 3)
    return T


def test_signed_distance_of_a_sphere_and_the_solids_subgradients():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(200, 3)) * 0.2
    assert np.allclose(signed_distance(p, ConvexSolid("sphere", (0.05,))), np.linalg.norm(p, axis=1) - 0.05)
    # a subgradient: d(q) ≥ d(p) + g·(q − p) for every pair (the distance is convex)
    for solid in SOLIDS:
        d, g = signed_distance(p, solid, gradient=True)
        q = rng.normal(size=(200, 3)) * 0.2
        assert np.all(signed_distance(q, solid) >= d + np.einsum("ij,ij->i", g, q - p) - 1e-12)
        outside = d > 0
        assert np.allclose(np.linalg.norm(g[outside], axis=1), 1.0)


@pytest.mark.parametrize("make", [fan_plate, freeform], ids=["fan-plate", "freeform"])
def test_bounds_hold_python_fcl_distance_and_the_near_triangles_give_it(make):
    """lower ≤ fcl's distance ≤ upper at random poses of each solid near the part, and fcl on
    the near triangles alone gives the whole mesh's distance to the bit."""
    vertices, faces = make()
    mesh = mesh_clusters(vertices, faces, size=8)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    rng = np.random.default_rng(11)
    gaps, bounds = [], []
    for solid in SOLIDS:
        for _ in range(20):
            pose = _random_pose(rng, centre, 0.2)
            exact = _fcl_distance(vertices, faces, solid, pose)
            b = mesh_proximity(mesh, [(solid, pose)], margin=GJK_MARGIN)
            if exact < 1e-9:  # touching (fcl: 0, or -1 in collision): not a clearance, the
                assert b.lower <= 1e-9  # world asks the whole mesh where the bound sees it
                continue
            assert b.lower <= exact <= b.upper
            near = b.near[0]
            assert 0 < len(near)
            used, local = np.unique(faces[near], return_inverse=True)
            assert _fcl_distance(vertices[used], local.reshape(-1, 3), solid, pose) == exact
            gaps.append(exact - b.lower)
            bounds.append(b.upper - b.lower)
    assert len(gaps) > 30
    # the bound is tight where the triangles are small against the gap (the freeform mesh's
    # 8 mm cells), loose over the plate's slivers — which are then measured exactly
    assert np.median(bounds) < 0.05


def test_a_sliver_is_measured_exactly_where_the_bound_cannot_decide():
    """Over the plate's fan a sphere above the middle of a sliver: no vertex is near, the bound
    is wide (ρ ≈ 40 mm) and the near set must hold the sliver, whose interior is nearest."""
    vertices, faces = fan_plate()
    mesh = mesh_clusters(vertices, faces, size=8)
    solid = ConvexSolid("sphere", (0.01,))
    pose = np.eye(4)
    pose[:3, 3] = (0.07, 0.0, 0.03)
    exact = _fcl_distance(vertices, faces, solid, pose)
    assert exact == pytest.approx(0.03 - 0.01 - 0.01, abs=1e-6)  # 10 mm over the top face
    b = mesh_proximity(mesh, [(solid, pose)], margin=GJK_MARGIN)
    assert b.lower <= exact <= b.upper
    assert b.upper - exact > 0.005  # the nearest vertex is far: the bound alone cannot decide
    used, local = np.unique(faces[b.near[0]], return_inverse=True)
    assert _fcl_distance(vertices[used], local.reshape(-1, 3), solid, pose) == exact


def test_smallest_clearance_with_bounds_is_the_scan_with_the_mesh_everywhere():
    """With mesh bounds (any lower ≤ mesh ≤ upper) the search gives what measuring the mesh at
    every sample gives, value and pair, ties to the earlier sample; no more mesh queries."""
    from tapeplan.robot.search import smallest_clearance

    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        robot = rng.uniform(0.0, 0.1, n).round(3)
        mesh = rng.uniform(0.0, 0.1, (n, 2)).round(3)
        hull = mesh - rng.uniform(0.0, 0.05, (n, 2)).round(3)
        lower = mesh - rng.uniform(0.0, 0.01, (n, 2)).round(3)
        upper = mesh + rng.uniform(0.0, 0.01, (n, 2)).round(3)
        scan, pair = np.inf, ""
        for k in range(n):
            for d, p in [(robot[k], f"r{k}"), (mesh[k, 0], f"b{k}"), (mesh[k, 1], f"a{k}")]:
                if d < scan:
                    scan, pair = d, p
        asked, plain = [], []

        def mesh_distance(k, g, log):
            log.append((k, g))
            return mesh[k, g], f"{'ba'[g]}{k}"

        exact = [(robot[k], k, -1, f"r{k}") for k in range(n)]
        hulls = [(hull[k, g], k, g) for k in range(n) for g in (0, 1) if hull[k, g] < robot[k]]
        with_bounds = smallest_clearance(exact, hulls, lambda k, g: mesh_distance(k, g, asked),
                                         lambda k, g, stop_at: (lower[k, g], upper[k, g]))
        assert with_bounds == (max(scan, 0.0), pair)
        assert smallest_clearance(exact, hulls, lambda k, g: mesh_distance(k, g, plain)) == with_bounds
        assert len(asked) <= len(plain)


@pytest.fixture(scope="module")
def freeform_world():
    """The collision world of the default cell with the freeform height field as the part."""
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.robot.collision import collision_world
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.model import load_robot

    robot, cell = load_robot(), load_cell()
    setup = make_setup(robot, cell)
    mesh = height_field(nx=30, ny=22, closed=True)
    return robot, collision_world(cell, mesh, setup)


def test_world_mesh_distance_is_the_whole_mesh_query(freeform_world):
    """At random arm configurations: the world's mesh distance (bound, then fcl on the near
    triangles; the whole mesh where the bound sees contact) equals fcl's query on the whole
    mesh against each group, value and pair, and the bounds hold it."""
    import pinocchio as pin

    from tapeplan.robot.collision import _group_distance

    robot, world = freeform_world
    rng = np.random.default_rng(2)
    data = robot.model.createData()
    seen = 0
    for _ in range(25):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        pin.framesForwardKinematics(robot.model, data, q)
        world.clearance_bounds(data)  # places the bodies, builds the distance groups
        for group in (0, 1):
            for hull in (False, True):  # the mesh, and its convex hull (clearance_bounds measures it so)
                whole = _group_distance(*world._distance["part"][group][0 if hull else 1], world._distance["names"])
                b = world.mesh_bounds(data, group, hull=hull)
                assert world.mesh_distance(data, group, placed=True, hull=hull) == whole
                if whole[0] > 0:
                    assert b.lower <= whole[0] <= b.upper
                    seen += 1
    assert seen > 20


def test_compiled_mesh_proximity_is_the_numpy_form():
    """The compiled bound gives the numpy form's bounds (to rounding) and the same near triangles,
    in the same order, against several solids at once, with and without ``stop_at``."""
    from tapeplan.geometry.proximity import mesh_proximity_numpy

    vertices, faces = freeform()
    clusters = mesh_clusters(vertices, faces)
    rng = np.random.default_rng(7)
    centre = vertices.mean(axis=0)
    stopped = 0
    for _ in range(40):
        solids = [(s, _random_pose(rng, centre, 0.3)) for s in SOLIDS]
        for stop in (np.inf, 0.005):
            a, b = mesh_proximity(clusters, solids, 1e-5, stop), mesh_proximity_numpy(clusters, solids, 1e-5, stop)
            assert abs(a.lower - b.lower) < 1e-14 and abs(a.upper - b.upper) < 1e-14
            assert (a.near is None) == (b.near is None)
            stopped += a.near is None
            if a.near is not None:
                assert all(np.array_equal(x, y) for x, y in zip(a.near, b.near))
    assert 0 < stopped < 80


def test_search_results_are_the_exact_only_paths(dome_straight_planned, monkeypatch):
    """On the dome (not convex, 67k faces) the candidates' results — scores and clearance pairs
    included — are those of the search that measures the mesh on the whole mesh only where its
    hull is nearer, and the hull on the whole hull (no bound: the path before the bounds), to the bit."""
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.formats.mesh_file import load_mesh
    from tapeplan.formats.path_document import read_path_document, resolve_mesh
    from tapeplan.robot.collision import CollisionWorld
    from tapeplan.robot.search import SearchGrid, candidates, evaluate
    from tapeplan.verbs.startpose import search_context

    path_json = dome_straight_planned / "t.path.json"
    manifest = read_path_document(path_json)
    mesh = load_mesh(resolve_mesh(manifest.object, path_json))
    ctx = search_context(manifest.parts[0].controller_path, mesh, load_cell())
    picks = candidates(SearchGrid(arm_angle_step_deg=60.0, roll_angle_max_deg=0.0))[1:]
    measured, mesh_distance = [], CollisionWorld.mesh_distance
    monkeypatch.setattr(CollisionWorld, "mesh_distance",
                        lambda self, *a, **k: measured.append(1) or mesh_distance(self, *a, **k))
    bounded = [evaluate(ctx, c) for c in picks]
    monkeypatch.setattr(CollisionWorld, "mesh_bounds", lambda self, data, group, stop_at=np.inf, hull=False: None)
    exact_only = [evaluate(ctx, c) for c in picks]
    assert sum(r.feasible for r in bounded) >= 3 and measured  # the mesh was measured, not only its hull
    for a, b in zip(bounded, exact_only):
        assert (a.reason, a.scores) == (b.reason, b.scores)


def test_sphere_covers_contain_their_solids():
    """Points sampled in a cylinder, capsule, sphere and box lie in the union of their covers."""
    from tapeplan.geometry.proximity import sphere_cover

    rng = np.random.default_rng(5)
    for solid in [ConvexSolid("cylinder", (0.1, 0.145)), ConvexSolid("capsule", (0.03, 0.05)),
                  ConvexSolid("sphere", (0.06,)), ConvexSolid("box", (0.2, 0.04, 0.3))]:
        extent = np.array(solid.size if solid.kind == "box" else
                          (solid.size[0], solid.size[0], solid.size[0] + (solid.size[1] if len(solid.size) > 1 else 0)))
        p = rng.uniform(-extent, extent, (20000, 3))
        p = p[signed_distance(p, solid) <= 0]
        centres, radii = sphere_cover(solid, 0.005)
        gap = np.min(np.linalg.norm(p[:, None, :] - centres[None], axis=2) - radii, axis=1)
        assert len(p) > 100 and np.all(gap <= 1e-12)
        if solid.kind in ("cylinder", "capsule"):
            assert np.all(radii <= solid.size[0] + 0.005 + 1e-12)


def test_world_may_collide_is_false_only_where_python_fcl_sees_the_bodies_apart(freeform_world):
    """At random arm configurations the spheres' bound says "apart" only where python-fcl's
    collision test (without the roll's core) finds no collision and every pair it tests is
    further apart than the bound's margin; and it does say so at some (it decides)."""
    import fcl

    from tapeplan.robot.collision import COLLISION_BOUND_MARGIN_M, PART_NEIGHBOURS
    from tapeplan.robot.kinematics import FramePoses, arm_chain, frame_poses_along, frame_table

    robot, world = freeform_world
    chain, table = arm_chain(robot), frame_table(robot, world.frames)
    rng = np.random.default_rng(4)
    qs = rng.uniform(robot.q_lower, robot.q_upper, (60, 7))
    poses = frame_poses_along(chain, table, qs)
    flags = world.may_collide(poses)
    boxes = [f for f in world.fixed_for_part if f.name != "roll core"]
    arm = [b for b in world.robot_bodies if b.name not in PART_NEIGHBOURS | {"link_6"}]
    link_6 = [b for b in world.robot_bodies if b.name == "link_6"]
    pairs = ([(m, f) for m in world._movers for f in world.fixed_for_robot] + [(world.part, f) for f in boxes]
             + [(a, b) for a in (world.part, world.sensor) for b in arm] + [(world.part, b) for b in link_6]
             + list(world.link_pairs))
    for pose, near in zip(poses, flags):
        if near:
            continue
        world.place(FramePoses(pose))
        assert not world.collides(FramePoses(pose), with_roll_core=False)
        for a, b in pairs:
            d = fcl.distance(a.obj, b.obj, fcl.DistanceRequest(), fcl.DistanceResult())
            assert d > COLLISION_BOUND_MARGIN_M, (a.name, b.name, d)
    assert 0 < np.sum(~flags) < len(flags)

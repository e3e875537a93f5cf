"""Issue 14, point 2: the part is judged by its real shape, not its convex hull.

An L-shaped part (a CAD-style extrusion of few big triangles): a 40 mm plate with the tape
on its top, and a wall along the plate's edge that stands 80 mm past the tape side, 25 mm
beside a post under the roll (the default cell's roll stand, 40 mm wide about the roll's
middle, named "post": the part's clearance leaves out the bodies named "roll…" — the roll,
its core and, so far, the default stand; the wall's inner face 45 mm from the tape's centre
line).  Pressed onto the roll, the part's convex hull swallows the top of the post, the
part itself stays 45 − 20 = 25 mm from it.
References: that closed-form gap, and python-fcl distances computed here on a fresh BVH of
the mesh (and of its hull) placed at the plan's q_start by pinocchio.
"""

import json
from pathlib import Path

import numpy as np
import trimesh
import yaml

from tapeplan.cli import main

#: The L profile in the part's (y, z) plane (mm), extruded along x over [-110, 110].
PROFILE = [(-100, 0), (55, 0), (55, 120), (45, 120), (45, 40), (-100, 40)]
#: The wall's inner face (y, mm) and the roll stand's half width (default cell, 40 mm wide).
WALL_Y, STAND_HALF_WIDTH = 45.0, 20.0


def l_part() -> trimesh.Trimesh:
    """The extruded L: two caps of four triangles each, six sides of two (20 faces)."""
    prof = np.array(PROFILE, float)
    n = len(prof)
    vertices = np.array([(x, y, z) for x in (-110.0, 110.0) for y, z in prof])
    faces = []
    for a, b, c in [(0, 1, 4), (0, 4, 5), (1, 2, 3), (1, 3, 4)]:
        faces += [(a, c, b), (n + a, n + b, n + c)]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, n + j), (i, n + j, n + i)]
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    mesh.fix_normals()
    return mesh


def post_cell(where: Path) -> Path:
    """The default cell with its roll stand named "post" (so the part's clearance counts it)."""
    from tapeplan.formats.cell_file import DEFAULT_CELL

    cell = where / "cell.yaml"
    cell.write_text(Path(DEFAULT_CELL).read_text().replace("name: roll stand", "name: post"))
    return cell


def part_distances(plan: dict, mesh: trimesh.Trimesh, cell_file: Path) -> dict:
    """{(body, box name): distance mm} of the mesh and its hull to each cell box at q_start
    (independent of tapeplan.robot.collision: own fcl objects; ≤ 0 where they collide)."""
    import fcl
    import pinocchio as pin

    from tapeplan.formats.cell_file import load_cell
    from tapeplan.robot.kinematics import make_setup
    from tapeplan.robot.model import load_robot

    cell, robot = load_cell(cell_file), load_robot()
    setup = make_setup(robot, cell, plan["setup"]["roll_angle_rad"], plan["setup"]["mount_angle_rad"])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.array(plan["q_start_rad"]))
    T = data.oMf[robot.flange_frame].homogeneous @ setup.object_in_flange
    out = {}
    for body, tm in (("mesh", mesh), ("hull", mesh.convex_hull)):
        bvh = fcl.BVHModel()
        bvh.beginModel(len(tm.vertices), len(tm.faces))
        bvh.addSubModel(np.asarray(tm.vertices) / 1000.0, np.asarray(tm.faces, dtype=np.int32))
        bvh.endModel()
        part = fcl.CollisionObject(bvh, fcl.Transform(T[:3, :3], T[:3, 3]))
        for box in cell.obstacles:
            P = np.linalg.inv(cell.base_pose) @ box.pose
            other = fcl.CollisionObject(fcl.Box(*box.size_m), fcl.Transform(P[:3, :3], P[:3, 3]))
            if fcl.collide(part, other, fcl.CollisionRequest(), fcl.CollisionResult()):
                out[body, box.name] = 0.0
            else:
                out[body, box.name] = fcl.distance(part, other, fcl.DistanceRequest(), fcl.DistanceResult()) * 1000
    return out


def test_overhang_part_plans_with_its_mesh_clearance(tmp_path: Path, capsys):
    mesh = l_part()
    mesh.export(tmp_path / "lpart.stl")
    doc = {"name": "lpart", "width": 20, "path": {"segments": [{"line": 100}]},
           "placement": {"object": "lpart.stl", "start": [-50, 0, 40], "direction": [1, 0, 0]}}
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(tmp_path / "t.yaml"), "--surface", "flat", "--out", str(tmp_path / "out")]) == 0
    cell = post_cell(tmp_path)
    code = main(["startpose", str(tmp_path / "out" / "lpart.path.json"), "--cell", str(cell), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 0, err
    plan = json.loads((tmp_path / "out" / "lpart.plan" / "plan.json").read_text())
    scores = plan["chosen"]["scores"]
    dist = part_distances(plan, mesh, cell)
    # The pair that limits the chosen start is the part against the stand, at the part's real gap.
    assert scores["clearance_pair"] == "part / post"
    assert abs(dist["mesh", "post"] - (WALL_Y - STAND_HALF_WIDTH)) < 0.5
    assert abs(scores["clearance_mm"] - dist["mesh", "post"]) < 0.5
    # Measured on the hull, the same pose touches the post: clearance 0 (simulate's check fails).
    assert dist["hull", "post"] <= 0.0


def test_smallest_clearance_is_the_scan_with_the_mesh_everywhere():
    """The nearest-hull-first search gives what measuring the mesh at every sample gives
    (value and pair, ties to the earlier sample), with fewer mesh queries."""
    from tapeplan.robot.search import smallest_clearance

    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        robot = rng.uniform(0.0, 0.1, n).round(3)
        mesh = rng.uniform(0.0, 0.1, (n, 2)).round(3)
        hull = mesh - rng.uniform(0.0, 0.05, (n, 2)).round(3)  # the hull is never farther
        scan, pair = np.inf, ""
        for k in range(n):
            for d, p in [(robot[k], f"r{k}"), (mesh[k, 0], f"b{k}"), (mesh[k, 1], f"a{k}")]:
                if d < scan:
                    scan, pair = d, p
        asked = []

        def mesh_distance(k, g):
            asked.append((k, g))
            return mesh[k, g], f"{'ba'[g]}{k}"

        exact = [(robot[k], k, -1, f"r{k}") for k in range(n)]
        hulls = [(hull[k, g], k, g) for k in range(n) for g in (0, 1) if hull[k, g] < robot[k]]
        assert smallest_clearance(exact, hulls, mesh_distance) == (max(scan, 0.0), pair)
        assert len(asked) <= len(hulls)

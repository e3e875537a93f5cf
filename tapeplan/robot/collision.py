"""Collision and clearance in the cell with python-fcl (SI, robot base frame).

Moving bodies: the arm's links (the URDF's cylinders and spheres), the F/T sensor with
its adapters (a cylinder on the flange) and the part (a BVH of its whole mesh, for the
exact collision test).  Fixed bodies: the obstacle boxes (table, wall, the roll's
stand), the roll itself for the robot and sensor, and the roll's rigid core for the part
— the compliant layer is where the part is meant to be.

Collision is tested against the part's mesh.  Clearance is the distance to the mesh too,
but a distance query against the mesh costs ~1000× a collision test, so it is asked
only where it can decide: the part's convex hull contains the part, so the distance to
the hull is a lower bound of the distance to the mesh (cheap: the hull has few faces);
where the hull is at least as far as the smallest distance found so far, the mesh cannot
be closer and is not asked.  A convex part is its own hull and is measured on the hull.

Where the mesh is asked, a conservative bound comes first (geometry/proximity: the mesh's
triangle clusters and triangles against the links' cylinders and spheres and the boxes, off by
at most a triangle's radius about its centroid): ``mesh_bounds`` brackets the distance, and the
exact distance (``mesh_distance``, python-fcl) is asked of the few triangles the bound cannot
rule out — the same triangle-against-solid queries as on the whole mesh, so the same number.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from tapeplan.robot.cell import Cell, pose_from_mm_deg
from tapeplan.robot.kinematics import FramePoses, Setup, rigid_inverse
from tapeplan.geometry.bvh import bvh_model
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.proximity import (SOLID_CODES, ConvexSolid, MeshClusters, MeshProximity, mesh_clusters,
                                        mesh_proximity, sphere_cover, spheres_may_touch)
from tapeplan.robot.model import URDF

#: Links the part and the sensor may touch (they are next to or part of the wrist).
PART_NEIGHBOURS = {"link_7", "flange"}
#: Links bolted to the table: their contact with it is the mounting, not a collision.
BASE_LINKS = {"link_0"}
#: Widening (m) of the mesh bounds and of the near triangles' selection (``mesh_bounds``): python-fcl's
#: GJK distances are exact to ~1e-6 m, not to the bit, so a bound decides only with this to spare.
BOUND_MARGIN_M = 1e-5
#: How many BVHs of near-triangle sets a world keeps (the same set recurs at the next sample and
#: candidate about half the time on the bench parts; a BVH of a hundred triangles takes ~0.1 ms).
NEAR_PIECES_KEPT = 512
#: A near set above this fraction of the mesh's triangles is measured on the whole mesh (no gain).
NEAR_FRACTION_MAX = 0.5
#: A sample whose bodies the spheres' bound (``may_collide``) keeps further apart than this (m) is
#: free without python-fcl: its collision answers are exact to ~1e-6 m, far below it.
COLLISION_BOUND_MARGIN_M = 1e-3
#: How much wider (m) than a link's cylinder the spheres covering it may be (more: fewer spheres).
COVER_EXCESS_M = 0.005
#: Triangle clusters per piece of the part's cover in ``may_collide`` (each piece has its own ball).
PART_COVER_PIECE = 16
#: Self-collision pairs among the links (the rest are neighbours or cannot meet).
LINK_PAIRS = [("link_7", "link_0"), ("link_7", "link_1"), ("link_7", "link_2"), ("link_7", "link_3"),
              ("link_6", "link_0"), ("link_6", "link_1"), ("link_6", "link_2"), ("link_5", "link_0"),
              ("link_5", "link_1")]


def frame_pose(data, frame: int) -> np.ndarray:
    """The pose (4×4, m, base) of pinocchio frame ``frame`` in ``data``: a pinocchio data after
    forward kinematics, or kinematics.FramePoses (the compiled chain's)."""
    return data.poses[frame] if isinstance(data, FramePoses) else data.oMf[frame].homogeneous


def _transform(T: np.ndarray):
    import fcl  # (python-fcl: heavy to import, not needed by map)

    return fcl.Transform(T[:3, :3], T[:3, 3])


def _origin(el) -> np.ndarray:
    o = el.find("origin")
    xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0, 0, 0]
    rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0, 0, 0]
    return pose_from_mm_deg(np.array(xyz) * 1000, np.degrees(rpy))


def link_shapes(urdf=URDF) -> list[tuple[str, object, np.ndarray]]:
    """(link name, fcl geometry, pose in the link frame) for every URDF collision element."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    shapes = []
    for link in ET.parse(urdf).getroot().iter("link"):
        for col in link.iter("collision"):
            g = col.find("geometry")[0]
            if g.tag == "cylinder":
                geom = fcl.Cylinder(float(g.get("radius")), float(g.get("length")))
            elif g.tag == "sphere":
                geom = fcl.Sphere(float(g.get("radius")))
            elif g.tag == "capsule":
                geom = fcl.Capsule(float(g.get("radius")), float(g.get("length")))
            elif g.tag == "box":
                geom = fcl.Box(*[float(v) for v in g.get("size").split()])
            else:
                continue
            shapes.append((link.get("name"), geom, _origin(col)))
    return shapes


def _manager(bodies: list):
    """A python-fcl broad-phase manager over the bodies' collision objects."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    m = fcl.DynamicAABBTreeCollisionManager()
    m.registerObjects([b.obj for b in bodies])
    m.setup()
    return m


@dataclass
class Body:
    name: str
    obj: object            # fcl.CollisionObject
    frame: int | None      # pinocchio frame it rides on (None: fixed, or the part)
    offset: np.ndarray     # its pose in that frame
    geom: object = None    # the fcl geometry (distance results name it)


@dataclass
class CollisionWorld:
    """The cell's bodies; ``check`` and ``clearance`` place the moving ones at q."""

    robot_bodies: list
    sensor: Body
    part: Body
    part_hull: Body
    convex: bool  # is the part its own hull (the hull's distances are the part's)
    fixed_for_robot: list
    fixed_for_part: list
    setup: Setup
    link_pairs: list = field(default_factory=list)
    #: the part's mesh vertices (m, in O): what bounds the part's motion (robot/transfer.motion_bounds)
    part_vertices_m: np.ndarray | None = None
    #: its faces (vertex indices), for the distance bounds
    part_faces: np.ndarray | None = None
    _managers: dict | None = None
    _direct: list = field(default_factory=list)
    _distance: dict | None = None
    #: the part's mesh (m, in O) clustered for the distance bounds (built on first use)
    _clusters: MeshClusters | None = None
    _cover: dict | None = None
    #: the part's convex hull (m, in O: vertices, faces) and its clusters, for the hull's bounds
    hull_vertices_m: np.ndarray | None = None
    hull_faces: np.ndarray | None = None
    _hull_clusters: MeshClusters | None = None
    #: the BVHs of recent near-triangle sets (``_near_distance``), by the set
    _pieces: dict = field(default_factory=dict)

    def may_collide(self, poses: np.ndarray) -> np.ndarray:
        """Per sample, may ``collides(·, with_roll_core=False)`` find a collision there?  ``poses``
        (S, frames, 4, 4): the pinocchio frames' poses at each sample (kinematics.frame_poses_along).
        False where every pair that test asks of python-fcl is provably further apart than
        COLLISION_BOUND_MARGIN_M: the arm's bodies covered by spheres, the part's mesh by the
        balls of its triangle clusters (geometry/proximity), the fixed bodies exact."""
        if self._cover is None:
            self._cover = self._build_cover()
        c = self._cover
        rows = np.empty((len(poses), poses.shape[1] + 1, 4, 4))
        rows[:, :-1] = poses
        rows[:, -1] = poses[:, self.setup.robot.flange_frame] @ self.setup.object_in_flange  # O
        out = np.empty(len(poses), dtype=np.bool_)
        m = self._clustered(hull=False)
        return spheres_may_touch(rows, c["row"], c["centre"], c["radius"], c["start"], c["ball_row"], c["ball_centre"],
                                 c["ball_radius"], c["kind"], c["size"], c["inverse"], c["body_solid"],
                                 c["body_body"], COLLISION_BOUND_MARGIN_M, out, c["cluster"], poses.shape[1], m.order,
                                 m.starts, m.vertices, m.faces, m.centroids, m.radii)

    def _build_cover(self) -> dict:
        """The spheres and tests of ``may_collide``: the pairs of ``collides`` without the roll's core."""
        clusters = self._clustered(hull=False)
        o_row = len(self.setup.robot.model.frames)
        bodies = {}  # name → (row, centres in the row's frame, radii)
        for b in self.robot_bodies + [self.sensor]:
            centres, radii = sphere_cover(_solid(b.geom), COVER_EXCESS_M)
            centres = centres @ b.offset[:3, :3].T + b.offset[:3, 3]
            bodies.setdefault(b.name, []).append((b.frame, centres, radii))
        bodies = {name: (parts[0][0], np.vstack([p[1] for p in parts]), np.concatenate([p[2] for p in parts]))
                  for name, parts in bodies.items()}
        # the part in pieces of PART_COVER_PIECE clusters (neighbours in the clusters' order), each
        # with its ball: a piece far from a body is passed over whole
        pieces = [f"part {i}" for i in range(0, len(clusters.centres), PART_COVER_PIECE)]
        for i, name in zip(range(0, len(clusters.centres), PART_COVER_PIECE), pieces):
            bodies[name] = (o_row, clusters.centres[i:i + PART_COVER_PIECE],
                            clusters.cluster_radii[i:i + PART_COVER_PIECE])
        names = list(bodies)
        row, centre, radius, start, ball_row, ball_centre, ball_radius = [], [], [], [0], [], [], []
        cluster = []  # the mesh cluster each sphere is the ball of (-1: a link's or the sensor's)
        for name in names:
            r, cs, rs = bodies[name]
            row += [r] * len(rs)
            cluster += list(range(int(name.split()[1]), int(name.split()[1]) + len(rs))) if name.startswith("part ") \
                else [-1] * len(rs)
            centre.append(cs)
            radius.append(rs)
            start.append(start[-1] + len(rs))
            mid = 0.5 * (cs.min(axis=0) + cs.max(axis=0))
            ball_row.append(r)
            ball_centre.append(mid)
            ball_radius.append(float(np.max(np.linalg.norm(cs - mid, axis=1) + rs)))
        boxes = [f for f in self.fixed_for_part if f.name != "roll core"]
        fixed = list({id(f): f for f in self.fixed_for_robot + boxes}.values())
        solids = [_solid(f.geom) for f in fixed]
        index = {name: i for i, name in enumerate(names)}
        fixed_index = {id(f): i for i, f in enumerate(fixed)}
        movers = [b.name for b in self._movers]
        arm = [b.name for b in self.robot_bodies if b.name not in PART_NEIGHBOURS | {"link_6"}]
        body_solid = [(index[m], fixed_index[id(f)]) for m in movers for f in self.fixed_for_robot]
        body_solid += [(index[p], fixed_index[id(f)]) for p in pieces for f in boxes]
        body_body = [(index[a], index[b]) for a in pieces + ["sensor"] for b in arm]
        body_body += [(index[p], index[b.name]) for p in pieces for b in self.robot_bodies if b.name == "link_6"]
        body_body += [(index[a.name], index[b.name]) for a, b in self.link_pairs]
        return {"row": np.array(row, dtype=np.int64), "centre": np.vstack(centre), "radius": np.concatenate(radius),
                "cluster": np.array(cluster, dtype=np.int64),
                "start": np.array(start, dtype=np.int64), "ball_row": np.array(ball_row, dtype=np.int64),
                "ball_centre": np.array(ball_centre), "ball_radius": np.array(ball_radius),
                "kind": np.array([SOLID_CODES[s.kind] for s in solids], dtype=np.int64),
                "size": np.array([list(s.size) + [0.0] * (3 - len(s.size)) for s in solids]),
                "inverse": np.array([rigid_inverse(fcl_pose(f.obj)) for f in fixed]),
                "body_solid": np.array(body_solid, dtype=np.int64).reshape(-1, 2),
                "body_body": np.array(body_body, dtype=np.int64).reshape(-1, 2)}

    def place(self, data) -> None:
        """Move every moving body to the kinematics already computed in ``data`` (``frame_pose``)."""
        for b in self.robot_bodies + [self.sensor]:
            b.obj.setTransform(_transform(frame_pose(data, b.frame) @ b.offset))
        T_bo = frame_pose(data, self.setup.robot.flange_frame) @ self.setup.object_in_flange
        self.part.obj.setTransform(_transform(T_bo))
        self.part_hull.obj.setTransform(_transform(T_bo))

    def collides(self, data, with_roll_core: bool = True) -> bool:
        """Is any pair in collision?  One broad-phase query per group (python-fcl managers).

        ``with_roll_core=False`` leaves out the part against the roll's rigid core: along
        the application that relation is fixed by the path coordinates alone, the same for
        every start pose (``tapeplan map`` checks it, Remark 2), so the search skips it.
        """
        import fcl  # (python-fcl: heavy to import, not needed by map)

        self.place(data)
        if self._managers is None:
            self._managers = self._build_managers()
        for m in self._managers["moving"]:
            m.update()
        pairs = self._managers["pairs"] if with_roll_core else self._managers["pairs_without_core"]
        for a, b in pairs:
            cdata = fcl.CollisionData(request=fcl.CollisionRequest())
            a.collide(b, cdata, fcl.defaultCollisionCallback)
            if cdata.result.is_collision:
                return True
        req = fcl.CollisionRequest()
        return any(fcl.collide(a.obj, b.obj, req, fcl.CollisionResult()) for a, b in self._direct)

    def part_touches_roll(self, T_bo: np.ndarray) -> bool:
        """Does the part, placed at ``T_bo`` (its frame O in B, 4×4, m), touch the roll's outer
        surface — the compliant layer included (python-fcl: its mesh against the cylinder)?"""
        import fcl  # (python-fcl: heavy to import, not needed by map)

        roll = next(b for b in self.fixed_for_robot if b.name == "roll")
        self.part.obj.setTransform(_transform(T_bo))
        return bool(fcl.collide(self.part.obj, roll.obj, fcl.CollisionRequest(), fcl.CollisionResult()))

    @property
    def frames(self) -> list[int]:
        """The pinocchio frames the world reads (``place``): the moving bodies' and the flange."""
        return sorted({b.frame for b in self.robot_bodies + [self.sensor]} | {self.setup.robot.flange_frame})

    @property
    def _movers(self) -> list:
        """The bodies moving with the arm that can meet the fixed ones."""
        return [b for b in self.robot_bodies + [self.sensor] if b.name not in BASE_LINKS]

    def _build_managers(self) -> dict:
        manager = _manager
        movers = self._movers
        arm = [b for b in self.robot_bodies if b.name not in PART_NEIGHBOURS | {"link_6"}]
        m_movers, m_part, m_arm = manager(movers), manager([self.part, self.sensor]), manager(arm)
        m_part_alone = manager([self.part])
        boxes = [f for f in self.fixed_for_part if f.name != "roll core"]
        pairs = [(m_movers, manager(self.fixed_for_robot)), (m_part_alone, manager(self.fixed_for_part)),
                 (m_part, m_arm)]
        self._direct = [(self.part, b) for b in self.robot_bodies if b.name == "link_6"] + list(self.link_pairs)
        return {"moving": [m_movers, m_part, m_arm, m_part_alone], "pairs": pairs,
                "pairs_without_core": [pairs[0], (m_part_alone, manager(boxes)), pairs[2]]}

    def collisions(self, data) -> list[str]:
        """Names of the colliding pairs (empty if free) at the placed configuration."""
        import fcl  # (python-fcl: heavy to import, not needed by map)

        if not self.collides(data):
            return []
        req, hits = fcl.CollisionRequest(), []
        moving_vs_fixed = [(b, self.fixed_for_robot) for b in self.robot_bodies + [self.sensor]
                           if b.name not in BASE_LINKS]
        moving_vs_fixed.append((self.part, self.fixed_for_part))
        for body, fixed in moving_vs_fixed:
            for f in fixed:
                if fcl.collide(body.obj, f.obj, req, fcl.CollisionResult()):
                    hits.append(f"{body.name} / {f.name}")
        for b in self.robot_bodies:
            if b.name in PART_NEIGHBOURS:
                continue
            for mover in (self.part, self.sensor):
                if mover is self.sensor and b.name == "link_6":
                    continue
                if fcl.collide(mover.obj, b.obj, req, fcl.CollisionResult()):
                    hits.append(f"{mover.name} / {b.name}")
        for a, b in self.link_pairs:
            if fcl.collide(a.obj, b.obj, req, fcl.CollisionResult()):
                hits.append(f"{a.name} / {b.name}")
        return hits

    def clearance(self, data, bound: float = np.inf) -> tuple[float, str]:
        """Smallest distance (m) between bodies that must not touch, and the pair.

        The part counts with its mesh; the part against the roll and its core is not
        counted — touching it is the process.  One broad-phase distance query per group
        (python-fcl managers); the pair is named by the bodies' geometry ids.  The mesh is
        asked only where its hull (a lower bound) is nearer than the rest and than
        ``bound`` (m) — and where the mesh's own bound (``mesh_bounds``) is too: the result is
        exact when below ``bound``, else some number ≥ it.
        """
        best, pair, pending = self.clearance_bounds(data)
        for hull_d, group in pending:
            if hull_d < min(best, bound):
                near = self.mesh_bounds(data, group, stop_at=min(best, bound))
                if near is not None and near.lower >= min(best, bound):
                    continue  # the mesh is no nearer than the best, or than ``bound``
                d, p = self.mesh_distance(data, group, placed=True, bounds=near)
                if d < best:
                    best, pair = d, p
        return float(max(best, 0.0)), pair

    def clearance_bounds(self, data) -> tuple[float, str, list]:
        """At the placed configuration: the smallest exact distance (m) and its pair — the
        arm and sensor against the cell, and the part where it is convex (its own hull) —
        and, for a part that is not, [(hull distance m, group)] of the part's groups whose
        hull is nearer than that (the mesh, ``mesh_distance``, is at least as far)."""
        self.place(data)
        if self._distance is None:
            self._distance = self._build_distance_managers()
        dist = self._distance
        for m in dist["moving"]:
            m.update()
        best, pair = _group_distance(*dist["robot"], dist["names"])
        pending = []
        for group, (hull_group, mesh_group) in enumerate(dist["part"]):
            # the hull as the mesh is measured (a bound first, python-fcl on its near triangles:
            # the whole hull's number); a hull no nearer than the best is neither pending nor the best
            near = self.mesh_bounds(data, group, stop_at=best, hull=True)
            if near is not None and near.lower >= best:
                continue
            d, p = self.mesh_distance(data, group, placed=True, bounds=near, hull=True)
            if mesh_group is not None:
                if d < best:
                    pending.append((d, group))
            elif d < best:
                best, pair = d, p
        return best, pair, pending

    def mesh_bounds(self, data, group: int, stop_at: float = np.inf, hull: bool = False) -> MeshProximity | None:
        """Conservative bounds of ``mesh_distance(data, group)`` (m; ``lower`` ≤ it ≤ ``upper``)
        and the mesh's triangles that can be nearest, at the kinematics of ``data`` (the bodies are
        not moved) — only the clusters' bounds where they are at least ``stop_at`` (m) already.
        None where the group has a body the bound does not know (or the world has no faces).
        ``hull``: of the part's convex hull's distance instead (``mesh_distance(…, hull=True)``)."""
        if (self.hull_faces if hull else self.part_faces) is None:
            return None
        if self._distance is None:
            self._distance = self._build_distance_managers()
        solids = self._distance["solids"][group]
        if solids is None:
            return None
        T_bo = frame_pose(data, self.setup.robot.flange_frame) @ self.setup.object_in_flange
        T_ob = rigid_inverse(T_bo)
        poses = [(solid, T_ob @ (body_pose if body.frame is None else frame_pose(data, body.frame) @ body.offset))
                 for body, solid, body_pose in solids]
        return mesh_proximity(self._clustered(hull), poses, BOUND_MARGIN_M, stop_at)

    def _clustered(self, hull: bool) -> MeshClusters:
        """The part's mesh (or its hull) clustered for the bounds, built on first use."""
        if hull:
            if self._hull_clusters is None:
                self._hull_clusters = mesh_clusters(self.hull_vertices_m, self.hull_faces)
            return self._hull_clusters
        if self._clusters is None:
            self._clusters = mesh_clusters(self.part_vertices_m, self.part_faces)
        return self._clusters

    def mesh_distance(self, data, group: int, placed: bool = False,
                      bounds: MeshProximity | None = None, hull: bool = False) -> tuple[float, str]:
        """Distance (m) and pair of the part's mesh to one of its groups (0: the obstacle
        boxes, 1: the arm) at the configuration of ``data``; ``hull``: of the part's convex hull.

        python-fcl measures only the triangles ``mesh_bounds`` (or ``bounds``, its answer at
        this ``data``) leaves near each body: the same triangle-against-body distances as a
        query on the whole mesh, of which the others cannot be the smallest.  The whole mesh is
        asked where the bound sees the part touch or reach into a body, or leaves most of it near.
        """
        if not placed:
            self.place(data)
            for m in self._distance["moving"]:
                m.update()
        if bounds is None or bounds.near is None:
            bounds = self.mesh_bounds(data, group, hull=hull)
        if bounds is not None and bounds.upper > BOUND_MARGIN_M \
                and sum(map(len, bounds.near)) <= NEAR_FRACTION_MAX * len(self._clustered(hull).faces):
            found = self._near_distance(group, bounds, hull)
            if found[0] > 0:
                return found
        return _group_distance(*self._distance["part"][group][0 if hull else 1], self._distance["names"])

    def _near_distance(self, group: int, bounds: MeshProximity, hull: bool = False) -> tuple[float, str]:
        """The smallest python-fcl distance (m) of the near triangles to their body, and the pair."""
        import fcl  # (python-fcl: heavy to import, not needed by map)

        request = fcl.DistanceRequest()
        best, pair = np.inf, "?"
        transform = self.part.obj.getTransform()
        faces_of, vertices = self._clustered(hull).faces, self.hull_vertices_m if hull else self.part_vertices_m
        for (body, _, _), near in zip(self._distance["solids"][group], bounds.near):
            if not len(near):
                continue
            key = (hull, near.tobytes())
            geometry = self._pieces.pop(key, None)
            if geometry is None:
                used, faces = np.unique(faces_of[near], return_inverse=True)
                geometry = bvh_model(vertices[used], faces.reshape(-1, 3))
            self._pieces[key] = geometry  # (the most recent last: the first one is dropped when full)
            if len(self._pieces) > NEAR_PIECES_KEPT:
                del self._pieces[next(iter(self._pieces))]
            piece = fcl.CollisionObject(geometry, transform)
            result = fcl.DistanceResult()
            fcl.distance(piece, body.obj, request, result)
            if result.min_distance < best:
                best, pair = result.min_distance, f"{self.part.name} / {body.name}"
        return best, pair

    def _build_distance_managers(self) -> dict:
        manager = _manager
        movers = self._movers
        arm = [b for b in self.robot_bodies if b.name not in PART_NEIGHBOURS]
        m_movers, m_hull, m_arm = manager(movers), manager([self.part_hull]), manager(arm)
        boxes = [f for f in self.fixed_for_part if not f.name.startswith("roll")]
        m_boxes = manager(boxes)
        bodies = movers + [self.part_hull, self.part] + self.fixed_for_robot + boxes + arm
        names = {id(b.geom): b.name for b in bodies}
        moving = [m_movers, m_hull, m_arm]
        if self.convex:
            part = [((m_hull, m_boxes), None), ((m_hull, m_arm), None)]
        else:
            m_mesh = manager([self.part])
            moving.append(m_mesh)
            part = [((m_hull, m_boxes), (m_mesh, m_boxes)), ((m_hull, m_arm), (m_mesh, m_arm))]
        # the bodies of each part group as solids for the bounds, with their fixed poses (B)
        solids = [[(b, _solid(b.geom), fcl_pose(b.obj)) for b in boxes], [(b, _solid(b.geom), None) for b in arm]]
        solids = [None if any(s is None for _, s, _ in group) else group for group in solids]
        return {"moving": moving, "robot": (m_movers, manager(self.fixed_for_robot)), "part": part,
                "names": names, "solids": solids}


def _solid(geom) -> ConvexSolid | None:
    """The python-fcl primitive as a ConvexSolid (None: one the bounds do not know)."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    if isinstance(geom, fcl.Cylinder):
        return ConvexSolid("cylinder", (geom.radius, 0.5 * geom.lz))
    if isinstance(geom, fcl.Capsule):
        return ConvexSolid("capsule", (geom.radius, 0.5 * geom.lz))
    if isinstance(geom, fcl.Sphere):
        return ConvexSolid("sphere", (geom.radius,))
    if isinstance(geom, fcl.Box):
        return ConvexSolid("box", tuple(0.5 * np.asarray(geom.side, dtype=float)))
    return None


def fcl_pose(obj) -> np.ndarray:
    """The 4×4 pose (m) a python-fcl collision object is placed at."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = obj.getRotation(), obj.getTranslation()
    return T


def _group_distance(a, b, names: dict) -> tuple[float, str]:
    """Smallest distance (m) between two python-fcl managers' objects and the pair's names."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    ddata = fcl.DistanceData(request=fcl.DistanceRequest())
    a.distance(b, ddata, fcl.defaultDistanceCallback)
    r = ddata.result
    return r.min_distance, f"{names.get(id(r.o1), '?')} / {names.get(id(r.o2), '?')}"


@dataclass(frozen=True)
class CellBodies:
    """The cell's bodies without the part: the arm's links, the sensor, the obstacle boxes, the
    roll and its rigid core (fixed ones placed in B, m; moving ones on their frames)."""

    robot_bodies: list
    sensor: Body
    boxes: list
    roll: Body
    roll_core: Body

    @property
    def fixed_for_robot(self) -> list:
        """What the arm must clear: the boxes and the roll (as :class:`CollisionWorld` has them)."""
        return self.boxes + [self.roll]


def cell_bodies(cell: Cell, setup: Setup) -> CellBodies:
    """The cell's bodies (:class:`CellBodies`): what :func:`collision_world` adds the part to,
    and all that a picture of the cell needs (no BVH of the part's mesh)."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    model = setup.robot.model
    robot_bodies = []
    for name, geom, offset in link_shapes():
        robot_bodies.append(Body(name, fcl.CollisionObject(geom, fcl.Transform()), model.getFrameId(name), offset,
                                 geom))
    stack = cell.sensor.height_m + cell.sensor.adapter_thickness_m
    sensor_offset = np.eye(4)
    sensor_offset[2, 3] = 0.5 * stack
    sensor_geom = fcl.Cylinder(0.5 * cell.sensor.diameter_m, stack)
    sensor = Body("sensor", fcl.CollisionObject(sensor_geom, fcl.Transform()), setup.robot.flange_frame,
                  sensor_offset, sensor_geom)
    base_inv = np.linalg.inv(cell.base_pose)
    boxes = []
    for b in cell.obstacles:
        g = fcl.Box(*b.size_m)
        boxes.append(Body(b.name, fcl.CollisionObject(g, _transform(base_inv @ b.pose)), None, b.pose, g))
    # The roll: a cylinder along T's y axis through T's origin (fcl cylinders run along z).
    axis = np.eye(4)
    axis[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # z of the cylinder = y of T
    roll_pose = base_inv @ cell.tool_pose @ axis
    r, length, core = cell.roll.radius_m, cell.roll.length_m, cell.roll.core_radius_m
    roll_geom = fcl.Cylinder(r, length)
    roll = Body("roll", fcl.CollisionObject(roll_geom, _transform(roll_pose)), None, roll_pose, roll_geom)
    roll_core = Body("roll core", fcl.CollisionObject(fcl.Cylinder(core, length), _transform(roll_pose)), None,
                     roll_pose)
    return CellBodies(robot_bodies, sensor, boxes, roll, roll_core)


@dataclass(frozen=True)
class PartGeometry:
    """What a collision world holds of the part besides python-fcl's objects, in plain arrays (m,
    in O), so that it can be built once and sent to other processes (the start-pose search's
    workers rebuild only the BVHs from it): the part's convex hull, whether the part is its own
    hull, and the triangle clusters of the mesh and of the hull (``mesh_clusters``; None: built
    on first use)."""

    hull_vertices_m: np.ndarray
    hull_faces: np.ndarray
    convex: bool
    clusters: MeshClusters | None = None
    hull_clusters: MeshClusters | None = None


def part_geometry(mesh: SurfaceMesh, clustered: bool = False, hull=None) -> PartGeometry:
    """The ``PartGeometry`` of a mesh (mm): its convex hull (trimesh's), or ``hull`` = (vertices
    in m, faces) of a part known to be convex (its own hull); ``clustered``: with the clusters."""
    vertices = mesh.vertices / 1000.0
    if hull is None:
        import trimesh  # (trimesh: heavy to import, not needed by map)

        solid = trimesh.Trimesh(vertices, mesh.faces, process=False)
        found = solid.convex_hull
        hull_v, hull_f, convex = np.asarray(found.vertices, dtype=float), np.asarray(found.faces), bool(solid.is_convex)
    else:
        hull_v, hull_f, convex = np.asarray(hull[0], dtype=float), np.asarray(hull[1]), True
    if not clustered:
        return PartGeometry(hull_v, hull_f, convex)
    return PartGeometry(hull_v, hull_f, convex, mesh_clusters(vertices, np.asarray(mesh.faces)),
                        mesh_clusters(hull_v, hull_f))


def collision_world(cell: Cell, mesh: SurfaceMesh, setup: Setup, geometry: PartGeometry | None = None) \
        -> CollisionWorld:
    """Build the cell's bodies (the part's mesh converted from mm to m); ``geometry``: the
    mesh's ``part_geometry`` if known (else it is formed here, its clusters on first use)."""
    import fcl  # (python-fcl: heavy to import, not needed by map)

    if geometry is None:
        geometry = part_geometry(mesh)
    bodies = cell_bodies(cell, setup)
    vertices = mesh.vertices / 1000.0
    part_geom = bvh_model(vertices, mesh.faces)
    part = Body("part", fcl.CollisionObject(part_geom, fcl.Transform()), None, np.eye(4), part_geom)
    hull_geom = bvh_model(geometry.hull_vertices_m, geometry.hull_faces)
    part_hull = Body("part", fcl.CollisionObject(hull_geom, fcl.Transform()), None, np.eye(4), hull_geom)
    by_name = {b.name: b for b in bodies.robot_bodies}
    pairs = [(by_name[a], by_name[b]) for a, b in LINK_PAIRS if a in by_name and b in by_name]
    return CollisionWorld(robot_bodies=bodies.robot_bodies, sensor=bodies.sensor, part=part, part_hull=part_hull,
                          convex=geometry.convex,
                          fixed_for_robot=bodies.fixed_for_robot, fixed_for_part=bodies.boxes + [bodies.roll_core],
                          setup=setup,
                          link_pairs=pairs, part_vertices_m=vertices,
                          part_faces=np.asarray(mesh.faces), hull_vertices_m=geometry.hull_vertices_m,
                          hull_faces=geometry.hull_faces, _clusters=geometry.clusters,
                          _hull_clusters=geometry.hull_clusters)


def placed_along(robot, qs):
    """The arm's pinocchio data with its frames placed (forward kinematics) at each joint
    configuration of ``qs`` (rad) in turn — one data object, refreshed before each yield."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    data = robot.model.createData()
    for q in qs:
        pin.framesForwardKinematics(robot.model, data, q)
        yield data


def first_collision(world: CollisionWorld, robot, qs):
    """(i, data) of the first configuration of ``qs`` at which ``world`` collides (data placed
    there, for ``world.collisions``), or None."""
    for i, data in enumerate(placed_along(robot, qs)):
        if world.collides(data):
            return i, data
    return None

"""Can the roll reach the contact point? Laterally concave regions (paper Remark 2).

The roll touches the part at the contact point π(p) with its axis along e2.  Where
the part is laterally concave with a radius below the roll's, the roll meets the part
beside the contact point first; its compliant layer absorbs up to its thickness.  So
the check places the roll's rigid core — a cylinder of radius R − t_layer and the
roll's length, its axis through π + R e3 along e2 — and asks python-fcl whether it
collides with the part (a BVH of the whole mesh).  Where it does, the valley is
deeper than the roll can reach and the tape would not be pressed on there.
"""

from __future__ import annotations

import numpy as np

from .mesh import SurfaceMesh


def part_bvh(mesh: SurfaceMesh, near: np.ndarray | None = None, reach_mm: float = np.inf):
    """python-fcl collision object of the part (mm): the faces within ``reach_mm`` of the
    points ``near`` (all faces if None) — building the BVH costs ~4 µs a face."""
    import fcl
    from scipy.spatial import cKDTree

    from .collision import bvh_model

    faces = mesh.faces
    if near is not None and np.isfinite(reach_mm):
        centres = mesh.vertices[faces].mean(axis=1)
        d, _ = cKDTree(near).query(centres, distance_upper_bound=reach_mm)
        faces = faces[np.isfinite(d)]
    used, inverse = np.unique(faces, return_inverse=True)
    return fcl.CollisionObject(bvh_model(mesh.vertices[used], inverse.reshape(-1, 3)), fcl.Transform())


def core_collisions(mesh: SurfaceMesh, radius_mm: float, length_mm: float, layer_mm: float,
                    points: np.ndarray, e2: np.ndarray, e3: np.ndarray) -> np.ndarray:
    """Per contact point: does the roll's rigid core hit the part? (bool array)."""
    import fcl

    # Faces the core can touch: within its farthest point from the contact point (plus a
    # face's size, as faces are selected by their centres).
    reach = float(np.hypot(0.5 * length_mm, 2.0 * radius_mm)) + mesh.max_edge_length + 1.0
    part = part_bvh(mesh, points, reach)
    core = fcl.Cylinder(radius_mm - layer_mm, length_mm)  # fcl cylinders run along their z axis
    hits = np.zeros(len(points), dtype=bool)
    request = fcl.CollisionRequest()
    for k, (x, a, n) in enumerate(zip(points, e2, e3)):
        z = a / np.linalg.norm(a)
        xaxis = n - (n @ z) * z
        xaxis /= np.linalg.norm(xaxis)
        rot = np.column_stack((xaxis, np.cross(z, xaxis), z))
        obj = fcl.CollisionObject(core, fcl.Transform(rot, x + radius_mm * n))
        hits[k] = fcl.collide(obj, part, request, fcl.CollisionResult()) > 0
    return hits


def reach_summary(s: np.ndarray, hits: np.ndarray, roll) -> dict:
    """Where along the path (mm) the roll cannot reach, as ranges."""
    ranges = []
    if np.any(hits):
        edges = np.flatnonzero(np.diff(np.concatenate(([0], hits.astype(int), [0]))))
        ranges = [{"from_mm": float(s[a]), "to_mm": float(s[b - 1])} for a, b in zip(edges[::2], edges[1::2])]
    return {"ok": not ranges, "unreachable": ranges, "checked_rows": int(len(s)),
            "roll_radius_mm": roll.radius_mm, "layer_thickness_mm": roll.layer_thickness_mm}

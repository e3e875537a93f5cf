"""Can the roll reach the contact point? Laterally concave regions (paper Remark 2).

The roll touches the part at the contact point π(p) with its axis along e2.  Where
the part is laterally concave with a radius below the roll's, the roll meets the part
beside the contact point first; its compliant layer absorbs up to its thickness.  So
the check places the roll's rigid core — a cylinder of radius R − t_layer and the
roll's length, its axis through π + R e3 along e2 — and asks python-fcl whether it
collides with the part (a BVH of the faces that can reach it).  Where it does, the valley is
deeper than the roll can reach and the tape would not be pressed on there.

The roll can also rest on the part beside the tape (it bridges a dip the tape runs
along or across: the roll is longer than the tape is wide).  Then the part is held that
much farther from the roll than planned and the impedance law (35) presses harder by
K^d_3 times it, while the tape itself gets less of the force.  ``bridging_depths``
measures it — how deep the part's vertices reach into the undeformed roll placed
tangent at the contact point — and ``bridging_limit_mm`` turns the normal force's
tolerance into the depth at which the check in ``tapeplan simulate`` would fail.
"""

from __future__ import annotations

import numpy as np

from tapeplan.geometry.bvh import bvh_model
from tapeplan.geometry.creases import CreaseRule
from tapeplan.geometry.mesh import SurfaceMesh


def contact_half_length_mm(roll, normal_force_n: float) -> float:
    """Half-length a (mm) of the roll's pressed patch on a flat part as wide as the roll.

    Winkler layer (pressure k·d) under a roll of radius R and length L pressed δ deep: the depth
    at x from the contact line is δ − x²/2R, so a = √(2Rδ) and F = 2kL∫₀ᵃ(δ − x²/2R)dx = 2kLa³/3R,
    a = (3RF / 2kL)^(1/3).  The default cell: (3·19·3 / (2·0.3·60))^(1/3) = 1.68 mm (δ = 0.074 mm).
    A narrower part is pressed deeper and over a longer patch: the roll's length is the shortest.
    """
    return (3.0 * roll.radius_mm * normal_force_n / (2.0 * roll.layer_stiffness_n_per_mm3 * roll.length_mm)) ** (1 / 3)


def crease_rule(roll, normal_force_n: float, max_crease_deg: float | None = None) -> CreaseRule:
    """The creases the roll follows (:mod:`tapeplan.geometry.creases`, docs/method.md "Creases").

    Window: the patch's half-length a (:func:`contact_half_length_mm`), the stretch the roll presses
    on either side of its contact line.  Limit (unless ``max_crease_deg`` is given): the dihedral θ
    at which the roll, centred on a convex crease, still presses each face over half the length a
    it presses on a flat.  With the faces falling away by x·tan(θ/2) the depth is δ′ − x tan(θ/2)
    − x²/2R; pressed to x₀ = a/2 with the same force 2kLa³/3R this gives tan(θ/2) = 7a / 3R.
    The default cell: 2·atan(7·1.68 / 57) = 23.3°.
    """
    a = contact_half_length_mm(roll, normal_force_n)
    if max_crease_deg is None:
        limit = 2.0 * float(np.arctan(7.0 * a / (3.0 * roll.radius_mm)))
    else:
        limit = float(np.radians(max_crease_deg))
    return CreaseRule(max_turn_rad=limit, window_mm=a)


def part_bvh(mesh: SurfaceMesh, near: np.ndarray | None = None, reach_mm: float = np.inf,
             faces: np.ndarray | None = None):
    """python-fcl collision object of the part (mm): the faces within ``reach_mm`` of the
    points ``near`` (all faces if None; :func:`faces_within`), or the faces of the indices
    ``faces`` — building the BVH costs ~4 µs a face."""
    import fcl

    if faces is None:
        faces = faces_within(mesh, near, reach_mm) if near is not None and np.isfinite(reach_mm) else None
    chosen = mesh.faces if faces is None else mesh.faces[faces]
    used, inverse = np.unique(chosen, return_inverse=True)
    return fcl.CollisionObject(bvh_model(mesh.vertices[used], inverse.reshape(-1, 3)), fcl.Transform())


def faces_within(mesh: SurfaceMesh, near: np.ndarray, reach_mm: float) -> np.ndarray:
    """Ascending indices of the faces whose centres lie within ``reach_mm`` of one of the
    points ``near`` (n, 3)."""
    from scipy.spatial import cKDTree

    # the centres of the faces that can be near at all (mesh.faces_near, a superset), not of all
    candidates = mesh.faces_near(near, reach_mm)
    centres = mesh.vertices[mesh.faces[candidates]].mean(axis=1)
    d, _ = cKDTree(near).query(centres, distance_upper_bound=reach_mm)
    return candidates[np.isfinite(d)]


#: Margin (mm) of the faces' prefilter in core_collisions (far above its rounding errors).
CORE_MARGIN_MM = 0.5


def core_collisions(mesh: SurfaceMesh, radius_mm: float, length_mm: float, layer_mm: float,
                    points: np.ndarray, e2: np.ndarray, e3: np.ndarray) -> np.ndarray:
    """Per contact point: does the roll's rigid core hit the part? (bool array).

    Only the faces that can touch a core are given to python-fcl, and only the cores such a
    face can touch are tested.  Cut a core (radius r) across its axis into m slices of length
    ≤ r/2: each slice lies in the sphere of radius ρ_s = √(r² + (L/2m)²) about its middle, and a
    face whose centre is farther than ρ_s, the face's own radius (centre to its farthest corner)
    and CORE_MARGIN_MM from every such sphere's middle has no point in the core: python-fcl's
    test of it would be negative.  So the answers are python-fcl's on all the faces within
    reach; on a convex stretch the part stays ~R from the axis and no face comes near (ρ_s
    is within r/30 of r, the rigid core is the layer's thickness t above the part).
    """
    import fcl

    n = len(points)
    hits = np.zeros(n, dtype=bool)
    if n == 0:
        return hits
    # Faces the core can touch: within its farthest point from the contact point (plus a
    # face's size, as faces are selected by their centres).
    reach = float(np.hypot(0.5 * length_mm, 2.0 * radius_mm)) + mesh.max_edge_length + 1.0
    within = faces_within(mesh, points, reach)
    core_radius = radius_mm - layer_mm
    near_face, near_row = _faces_near_cores(mesh, within, points + radius_mm * e3,
                                            e2 / np.linalg.norm(e2, axis=1)[:, None], core_radius, length_mm)
    if not near_face.any():
        return hits
    part = part_bvh(mesh, faces=within[near_face])
    core = fcl.Cylinder(core_radius, length_mm)  # fcl cylinders run along their z axis
    request = fcl.CollisionRequest()
    for k in np.flatnonzero(near_row):
        x, a, nrm = points[k], e2[k], e3[k]
        z = a / np.linalg.norm(a)
        xaxis = nrm - (nrm @ z) * z
        xaxis /= np.linalg.norm(xaxis)
        rot = np.column_stack((xaxis, np.cross(z, xaxis), z))
        obj = fcl.CollisionObject(core, fcl.Transform(rot, x + radius_mm * nrm))
        hits[k] = fcl.collide(obj, part, request, fcl.CollisionResult()) > 0
    return hits


def _faces_near_cores(mesh: SurfaceMesh, faces: np.ndarray, centres: np.ndarray, axes: np.ndarray,
                      radius_mm: float, length_mm: float):
    """Which of the faces (indices) may touch a cylinder (radius, length; centres and unit axes
    (n, 3)), and which cylinders such a face may touch: (bool per face, bool per cylinder), by
    the cover of core_collisions.  Faces are taken in classes of their radius (up to 0.5 mm,
    1 mm, 2 mm, …) so that a CAD part's long slivers do not widen the search of the others."""
    from scipy.spatial import cKDTree

    slices = max(int(np.ceil(length_mm / (0.5 * radius_mm))), 1)
    t = (np.arange(slices) + 0.5) * (length_mm / slices) - 0.5 * length_mm
    cover = float(np.hypot(radius_mm, 0.5 * length_mm / slices)) + CORE_MARGIN_MM
    spheres = cKDTree((centres[:, None, :] + t[None, :, None] * axes[:, None, :]).reshape(-1, 3))
    corners = mesh.vertices[mesh.faces[faces]]
    face_centres = corners.mean(axis=1)
    face_radius = np.linalg.norm(corners - face_centres[:, None, :], axis=2).max(axis=1)
    size = np.maximum(np.ceil(np.log2(np.maximum(face_radius, 1e-12) / 0.5)), 0.0)
    near_face = np.zeros(len(faces), dtype=bool)
    near_row = np.zeros(len(centres), dtype=bool)
    for c in np.unique(size):
        members = np.flatnonzero(size == c)
        pairs = spheres.sparse_distance_matrix(cKDTree(face_centres[members]), cover + 0.5 * 2.0 ** c,
                                               output_type="ndarray")
        ok = pairs["v"] <= cover + face_radius[members[pairs["j"]]]
        near_face[members[pairs["j"][ok]]] = True
        near_row[pairs["i"][ok] // slices] = True
    return near_face, near_row


def bridging_depths(mesh: SurfaceMesh, radius_mm: float, length_mm: float, points: np.ndarray,
                    e2: np.ndarray, e3: np.ndarray, roll_offset_mm: np.ndarray):
    """Per contact point: the deepest any vertex of the part reaches into the undeformed
    roll (mm, ≤ 0 where nothing does) when the roll touches the contact point π, and the
    lateral position of that vertex (mm along e2 from π).

    The roll's axis runs along e2 through π + ξ2 e2 + R e3, ξ2 = ``roll_offset_mm`` (the
    lateral coordinate of the roll's middle, Sec. IV-E).  Vertices, not faces, as the
    contact model of ``tapeplan simulate`` presses vertices into the layer.
    """
    from scipy.spatial import cKDTree

    from tapeplan.geometry.mesh_sorts import deepest_vertices

    half = 0.5 * length_mm
    n = len(points)
    depth = np.full(n, -np.inf)
    where = np.zeros(n)
    if n == 0:
        return depth, where
    centres = points + roll_offset_mm[:, None] * e2 + radius_mm * e3
    reach = float(np.hypot(half, radius_mm))
    # a tree of only the vertices the roll can reach (mesh.vertices_near, a superset): the roll
    # stays within ~R of a tape that crosses a few thousand of a large part's faces
    near = mesh.vertices_near(centres, reach)
    vertices = np.asarray(mesh.vertices, dtype=float)[near]
    tree = cKDTree(vertices)
    # (contact point, vertex) pairs within the roll's reach as arrays, a chunk of contact
    # points at a time: a dense mesh has ~10^4 vertices in reach of each point, and Python
    # lists of them (query_ball_point) made this the slowest stage on large meshes.
    chunk = 64
    deepest = np.full(n, -np.inf)
    best = np.full(n, -1, dtype=np.int64)
    lateral = np.zeros(n)
    e2c = np.ascontiguousarray(e2, dtype=float)
    for a in range(0, n, chunk):
        pairs = cKDTree(centres[a:a + chunk]).sparse_distance_matrix(tree, reach, output_type="ndarray")
        if len(pairs) == 0:
            continue
        # the deepest vertex per contact point (of equally deep ones the highest-numbered: not
        # the tree's order of pairs), compiled: numpy's passes over the pairs cost ~0.2 s on a
        # 1.3M-face part
        deepest_vertices(vertices, centres, e2c, float(radius_mm), float(half), pairs["i"].astype(np.int64) + a,
                         pairs["j"].astype(np.int64), deepest, best, lateral)
    keep = np.isfinite(deepest)
    depth[keep] = deepest[keep]
    where[keep] = lateral[keep] + roll_offset_mm[keep]
    return depth, where


def bridging_limit_mm(cell, normal_force_tolerance: float) -> float:
    """The bridging depth (mm) that moves the normal force by its tolerance: the part held
    Δ farther out is pressed K^d_3 Δ harder by (35), so Δ = tol · F_n / K^d_3."""
    return 1000.0 * normal_force_tolerance * cell.process.normal_force_n / float(cell.impedance.stiffness[2])


def _ranges(s: np.ndarray, flags: np.ndarray) -> list[dict]:
    edges = np.flatnonzero(np.diff(np.concatenate(([0], flags.astype(int), [0]))))
    return [{"from_mm": float(s[a]), "to_mm": float(s[b - 1])} for a, b in zip(edges[::2], edges[1::2])]


def bridging_summary(s: np.ndarray, depth: np.ndarray, where: np.ndarray, limit_mm: float) -> dict:
    """Where along the path (mm) the roll rests beside the tape deeper than ``limit_mm``."""
    k = int(np.argmax(depth))
    return {"ok": not np.any(depth > limit_mm), "limit_mm": limit_mm,
            "max_depth_mm": max(float(depth[k]), 0.0), "at_p_mm": float(s[k]), "at_lateral_mm": float(where[k]),
            "bridged": _ranges(s, depth > limit_mm)}


def reach_summary(s: np.ndarray, hits: np.ndarray, roll) -> dict:
    """Where along the path (mm) the roll cannot reach, as ranges."""
    ranges = _ranges(s, hits)
    return {"ok": not ranges, "unreachable": ranges, "checked_rows": int(len(s)),
            "roll_radius_mm": roll.radius_mm, "layer_thickness_mm": roll.layer_thickness_mm}


def bridging_warning(bridging: dict | None) -> list[str]:
    """The warning where the roll rests on the part beside the tape along a part (its bridging
    report): said by ``map`` for each part and kept in that part's plan.json."""
    if not bridging or bridging["ok"]:
        return []
    return [f"the roll rests on the part beside the tape, {bridging['max_depth_mm']:.2f} mm deep at p = "
            f"{bridging['at_p_mm']:.0f} mm (limit {bridging['limit_mm']:.2f} mm): the normal force will stray "
            f"beyond its tolerance (check with tapeplan simulate)"]

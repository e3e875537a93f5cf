"""Conservative bounds of the distance from a triangle mesh to convex solids (cylinders, spheres,
capsules, boxes), cheap enough to decide most clearance questions without an exact query.

The bound rests on two facts.  The signed distance d(·, S) to a convex solid S is 1-Lipschitz;
and a triangle T contains its centroid c and lies within ρ = max_v |v − c| of it (T is the hull
of its vertices v, and |x − c| is convex).  So for every triangle

    d(c, S) − ρ  ≤  d(T, S)  ≤  d(c, S),

i.e. the bound is off by at most ρ, the triangle's radius about its centroid (a sliver's ρ is
half its length: such a triangle is rarely decided by the bound and is measured exactly).  The
same holds for a cluster of triangles with the centre and radius of a ball around them, and any
mesh vertex's distance is an upper bound of the mesh's.  ``mesh_proximity`` bounds the mesh
cluster by cluster, then looks at the triangles of the clusters the bound cannot rule out: the
mesh's distance lies in [lower, upper], and only the ``near`` triangles (their bound at most
``upper``) can hold its nearest point — an exact distance query needs only them.

Lengths in the mesh's units (the collision world uses m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

#: Triangles per cluster of ``mesh_clusters`` (at most).
CLUSTER_SIZE = 64


@dataclass(frozen=True)
class MeshClusters:
    """A triangle mesh prepared for the bounds: per triangle its centroid and radius ρ about it;
    the triangles grouped into spatially compact clusters (``order[starts[i]:starts[i + 1]]`` are
    cluster i's triangles) with a ball around each (centre, radius)."""

    vertices: np.ndarray      # (n, 3)
    faces: np.ndarray         # (m, 3)
    centroids: np.ndarray     # (m, 3)
    radii: np.ndarray         # (m,)
    order: np.ndarray         # (m,) triangle indices, cluster by cluster
    starts: np.ndarray        # (k + 1,)
    centres: np.ndarray       # (k, 3)
    cluster_radii: np.ndarray  # (k,)
    #: each cluster's vertices (k, m, 3), padded with its first one
    cluster_vertices: np.ndarray


def mesh_clusters(vertices: np.ndarray, faces: np.ndarray, size: int = CLUSTER_SIZE) -> MeshClusters:
    """Centroids and radii of the triangles, and clusters of at most ``size`` triangles (halved
    along the longest side of their centroids' box until small enough)."""
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    corners = vertices[faces]
    centroids = corners.mean(axis=1)
    radii = np.max(np.linalg.norm(corners - centroids[:, None, :], axis=2), axis=1)
    leaves, todo = [], [np.arange(len(faces))]
    while todo:
        idx = todo.pop()
        if len(idx) <= size:
            leaves.append(idx)
            continue
        c = centroids[idx]
        axis = int(np.argmax(np.ptp(c, axis=0)))
        by = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(by) // 2
        todo += [by[half:], by[:half]]
    order = np.concatenate(leaves) if leaves else np.zeros(0, dtype=np.int64)
    starts = np.concatenate(([0], np.cumsum([len(leaf) for leaf in leaves]))).astype(np.int64)
    centres = np.empty((len(leaves), 3))
    cluster_radii = np.empty(len(leaves))
    used = [np.unique(faces[leaf]) for leaf in leaves]
    cluster_vertices = np.empty((len(leaves), max((len(u) for u in used), default=1), 3))
    for i, u in enumerate(used):
        pts = vertices[u]
        centres[i] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        cluster_radii[i] = np.max(np.linalg.norm(pts - centres[i], axis=1))
        cluster_vertices[i] = pts[0]
        cluster_vertices[i, :len(u)] = pts
    return MeshClusters(vertices, faces, centroids, radii, order, starts, centres, cluster_radii, cluster_vertices)


@dataclass(frozen=True)
class ConvexSolid:
    """A convex solid in its own frame: "cylinder" (size = radius, half length; axis z, centred),
    "capsule" (radius, half length of its segment on z), "sphere" (radius,), "box" (half sides)."""

    kind: str
    size: tuple


def signed_distance(points: np.ndarray, solid: ConvexSolid, gradient: bool = False):
    """Signed distance (≤ 0 inside) of points (n, 3) in the solid's frame to it — exact, so a
    convex and 1-Lipschitz function — and with ``gradient`` also a subgradient (n, 3) of it at each
    point (a unit vector outside; what ``mesh_proximity``'s linear bound needs)."""
    p = np.asarray(points, dtype=float)
    if solid.kind in ("sphere", "capsule"):
        r = solid.size[0]
        q = p.copy()
        if solid.kind == "capsule":
            q[:, 2] -= np.clip(p[:, 2], -solid.size[1], solid.size[1])
        n = np.linalg.norm(q, axis=1)
        d = n - r
        return (d, q / np.maximum(n, 1e-300)[:, None]) if gradient else d
    if solid.kind == "cylinder":
        r, h = solid.size
        rho = np.hypot(p[:, 0], p[:, 1])
        dr, dz = rho - r, np.abs(p[:, 2]) - h
        corner = (dr > 0) & (dz > 0)
        d = np.where(corner, np.hypot(dr, dz), np.maximum(dr, dz))
        if not gradient:
            return d
        # radial part (x, y)/ρ and axial part sign(z), weighted by the active piece (the corner:
        # both, by (dr, dz)/d); on the axis the radial part is 0 (a subgradient there)
        radial = p[:, :2] / np.maximum(rho, 1e-300)[:, None]
        wr = np.where(corner, dr / np.maximum(d, 1e-300), (dr >= dz).astype(float))
        wz = np.where(corner, dz / np.maximum(d, 1e-300), (dr < dz).astype(float))
        g = np.column_stack((radial * wr[:, None], np.sign(p[:, 2]) * wz))
        return d, g
    if solid.kind == "box":
        q = np.abs(p) - np.asarray(solid.size, dtype=float)
        out = np.maximum(q, 0.0)
        n = np.linalg.norm(out, axis=1)
        inside = np.all(q <= 0, axis=1)
        d = np.where(inside, np.max(q, axis=1), n)
        if not gradient:
            return d
        face = np.zeros_like(q)
        face[np.arange(len(q)), np.argmax(q, axis=1)] = 1.0
        g = np.sign(p) * np.where(inside[:, None], face, out / np.maximum(n, 1e-300)[:, None])
        return d, g
    raise ValueError(f"no distance for a {solid.kind!r}")


def triangle_lower_bounds(mesh: MeshClusters, triangles: np.ndarray, points_to_solid, solid: ConvexSolid):
    """Lower bounds of the distance of ``triangles`` (indices) to ``solid``: the signed distance is
    convex, so it lies above its linearisation at the centroid c with a subgradient g, whose
    smallest value on the triangle is at a vertex: d(T) ≥ d(c) + min_v g·(v − c) — never below
    the 1-Lipschitz bound d(c) − ρ, and off by ~ρ²/(2d) only (the distance field's curvature is
    at most 1/d).  ``points_to_solid`` maps points (n, 3) of the mesh to the solid's frame."""
    c = points_to_solid(mesh.centroids[triangles])
    d, g = signed_distance(c, solid, gradient=True)
    corners = points_to_solid(mesh.vertices[mesh.faces[triangles].ravel()]).reshape(-1, 3, 3)
    reach = np.einsum("tvk,tk->tv", corners - c[:, None, :], g).min(axis=1)
    return np.maximum(d + reach, d - mesh.radii[triangles]) - 1e-12 * (1.0 + np.abs(d))


@dataclass(frozen=True)
class MeshProximity:
    """Bounds of the distance from a mesh to a group of solids: ``lower`` ≤ distance ≤ ``upper``
    (each widened by the caller's ``margin``), and per solid (in the group's order) the
    triangles whose bound is at most ``upper`` (the others cannot hold the nearest point) — None
    where the bound stopped at the clusters (``mesh_proximity``'s ``stop_at``)."""

    lower: float
    upper: float
    near: tuple[np.ndarray, ...] | None


def mesh_proximity(mesh: MeshClusters, solids: list[tuple[ConvexSolid, np.ndarray]], margin: float = 0.0,
                   stop_at: float = np.inf) -> MeshProximity:
    """``mesh_proximity_numpy`` compiled: the same bounds (to rounding) and near triangles."""
    kinds = np.array([SOLID_CODES[solid.kind] for solid, _ in solids], dtype=np.int64)
    sizes = np.array([list(solid.size) + [0.0] * (3 - len(solid.size)) for solid, _ in solids], dtype=float)
    poses = np.array([pose for _, pose in solids], dtype=float).reshape(-1, 4, 4)
    near = np.empty((len(solids) * len(mesh.faces), 2), dtype=np.int64)
    lower, upper, n = _mesh_proximity(mesh.centres, mesh.cluster_radii, mesh.cluster_vertices, mesh.order,
                                      mesh.starts, mesh.centroids, mesh.radii, mesh.vertices, mesh.faces, kinds, sizes,
                                      np.ascontiguousarray(poses[:, :3, :3]), np.ascontiguousarray(poses[:, :3, 3]),
                                      float(margin), float(stop_at), near)
    if n < 0:
        return MeshProximity(lower=float(lower), upper=float(upper), near=None)
    near = near[:n]  # (solid, triangle) in the numpy form's order: cluster by cluster
    return MeshProximity(lower=float(lower), upper=float(upper),
                         near=tuple(near[near[:, 0] == s, 1] for s in range(len(solids))))


def mesh_proximity_numpy(mesh: MeshClusters, solids: list[tuple[ConvexSolid, np.ndarray]], margin: float = 0.0,
                         stop_at: float = np.inf) -> MeshProximity:
    """Bound the distance from ``mesh`` to the nearest of ``solids`` — (solid, its pose in the
    mesh's frame, 4×4) — clusters first, then the triangles of the clusters not ruled out.

    ``margin`` widens both bounds and the selection of the near triangles (an exact query's own
    tolerance: python-fcl's GJK is exact to ~1e-6 m, not to the last bit).  Where the clusters'
    bound is at least ``stop_at`` already, the triangles are not looked at: ``near`` is None.
    """
    local = []
    for solid, pose in solids:
        R, o = pose[:3, :3], pose[:3, 3]
        d_cluster = signed_distance((mesh.centres - o) @ R, solid) - mesh.cluster_radii
        local.append((solid, R, o, d_cluster))
    # a first upper bound: the vertices of the cluster with the lowest bound
    solid, R, o, d_cluster = min(local, key=lambda s: float(np.min(s[3])))
    i = int(np.argmin(d_cluster))
    tri = mesh.order[mesh.starts[i]:mesh.starts[i + 1]]
    upper = float(np.min(signed_distance((mesh.vertices[mesh.faces[tri].ravel()] - o) @ R, solid)))
    opened = []
    for solid, R, o, d_cluster in local:
        open_ = np.flatnonzero(d_cluster <= upper + margin)
        lin = np.zeros(0)
        if len(open_):
            # the Lipschitz bound could not rule these out: the linear one over their vertices
            # (a cluster of long slivers has a large ball but may lie flat away from the solid)
            c = (mesh.centres[open_] - o) @ R
            d, g = signed_distance(c, solid, gradient=True)
            reach = np.einsum("cvk,ck->cv", (mesh.cluster_vertices[open_] - o) @ R - c[:, None, :], g).min(axis=1)
            lin = d + reach - 1e-12 * (1.0 + np.abs(d))
            keep = lin <= upper + margin
            open_, lin = open_[keep], lin[keep]
        opened.append((solid, R, o, open_, lin))
    # every cluster not opened is bounded below by more than upper (≥ the distance)
    lower = min([float(np.min(lin)) for *_, lin in opened if len(lin)] + [upper])
    if lower - margin >= stop_at:
        return MeshProximity(lower=lower - margin, upper=upper + margin, near=None)
    candidates = []
    empty = np.zeros(0, dtype=np.int64)
    for solid, R, o, open_, _ in opened:
        if not len(open_):
            candidates.append((empty, np.zeros(0)))
            continue
        tri = np.concatenate([mesh.order[mesh.starts[i]:mesh.starts[i + 1]] for i in open_])
        bound = triangle_lower_bounds(mesh, tri, lambda x, R=R, o=o: (x - o) @ R, solid)
        upper = min(upper, float(np.min(signed_distance((mesh.vertices[mesh.faces[tri].ravel()] - o) @ R, solid))))
        candidates.append((tri, bound))
    near = tuple(tri[bound <= upper + margin] for tri, bound in candidates)
    lower = min([float(np.min(b)) for _, b in candidates if len(b)] + [upper])
    return MeshProximity(lower=lower - margin, upper=upper + margin, near=near)


# -- a conservative "apart or not" test of bodies covered by spheres (the search's collision
# samples: most are far from any contact, and python-fcl is asked only where this cannot tell)

#: ``ConvexSolid.kind`` as the compiled test reads it.
SOLID_CODES = {"sphere": 0, "capsule": 1, "cylinder": 2, "box": 3}


def sphere_cover(solid: ConvexSolid, excess: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (n, 3) in the solid's frame, radii (n,)) whose union contains ``solid``,
    each at most ``excess`` wider than the solid's own radius where the solid is round.  A
    cylinder (r, h) is cut into m slices of height 2h/m along z, each inside the sphere about its
    centre of radius √(r² + (h/m)²); a capsule's segment into m pieces, each piece's points
    within h/m of its midpoint, so r + h/m covers; a box: the sphere of its half diagonal."""
    if solid.kind == "sphere":
        return np.zeros((1, 3)), np.array([float(solid.size[0])])
    if solid.kind == "box":
        return np.zeros((1, 3)), np.array([float(np.linalg.norm(solid.size))])
    r, h = (float(v) for v in solid.size)
    if solid.kind == "cylinder":
        m = max(int(np.ceil(h / np.sqrt((r + excess) ** 2 - r**2))), 1)
        radius = np.sqrt(r**2 + (h / m) ** 2)
    elif solid.kind == "capsule":
        m = max(int(np.ceil(h / excess)), 1)
        radius = r + h / m
    else:
        raise ValueError(f"no cover for a {solid.kind!r}")
    z = -h + (2 * np.arange(m) + 1) * h / m
    return np.column_stack((np.zeros(m), np.zeros(m), z)), np.full(m, radius)


@njit(cache=True)
def solid_distance(kind, size, x, y, z):
    """Signed distance (≤ 0 inside) of the point (x, y, z) in a solid's frame to it (kind: the
    SOLID_CODES; size as ``ConvexSolid``'s) — ``signed_distance``, compiled."""
    if kind == 0:
        return np.sqrt(x * x + y * y + z * z) - size[0]
    if kind == 1:
        zc = z - min(max(z, -size[1]), size[1])
        return np.sqrt(x * x + y * y + zc * zc) - size[0]
    if kind == 2:
        dr, dz = np.sqrt(x * x + y * y) - size[0], abs(z) - size[1]
        if dr > 0.0 and dz > 0.0:
            return np.sqrt(dr * dr + dz * dz)
        return max(dr, dz)
    qx, qy, qz = abs(x) - size[0], abs(y) - size[1], abs(z) - size[2]
    if qx <= 0.0 and qy <= 0.0 and qz <= 0.0:
        return max(qx, max(qy, qz))
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    return np.sqrt(ox * ox + oy * oy + oz * oz)


@njit(cache=True)
def spheres_may_touch(poses, sphere_row, sphere_centre, sphere_radius, body_start, ball_row, ball_centre, ball_radius,
                      solid_kind, solid_size, solid_inverse, body_solid_tests, body_body_tests, margin, out,
                      sphere_cluster, mesh_row, order, starts, vertices, faces, centroids, radii):
    """For each sample s (``poses[s]``: the 4×4 poses of the rows the spheres ride on): may any
    tested pair be nearer than ``margin``?  False only where every pair is provably apart by more.

    Body b is the union of spheres ``body_start[b]:body_start[b + 1]`` (centre in the frame of
    pose row ``sphere_row``, radius), inside the ball ``ball_*[b]`` (tested first: where the balls
    are apart, so are the spheres).  ``body_solid_tests`` (t, 2): body against fixed solid (kind,
    size, the inverse of its pose); ``body_body_tests`` (u, 2): body against body.  Two spheres are
    apart by |c₁ − c₂| − r₁ − r₂, a sphere and a convex solid by the solid's signed distance at
    its centre − r (1-Lipschitz): both at most the distance of what they contain.  ``out`` (S,).

    A sphere with ``sphere_cluster`` ≥ 0 is the ball of that cluster of a mesh (``order``,
    ``starts``, ``vertices``, ``faces``, ``centroids``, ``radii`` of MeshClusters, in the frame of pose
    row ``mesh_row``): where its ball is not apart, its triangles are (each triangle's ball, then a
    sphere by its exact distance to the triangle, a solid by the linearised bound at the centroid,
    ``triangle_lower_bounds``) — a long sliver's ball reaches far, the triangle itself not."""
    n = sphere_centre.shape[0]
    world = np.empty((n, 3))
    balls = np.empty((ball_centre.shape[0], 3))
    in_mesh, to_solid = np.empty(3), np.empty((4, 4))  # scratch: one allocation, not one a test
    for s in range(poses.shape[0]):
        P = poses[s]
        for i in range(n):
            T, c = P[sphere_row[i]], sphere_centre[i]
            for a in range(3):
                world[i, a] = T[a, 0] * c[0] + T[a, 1] * c[1] + T[a, 2] * c[2] + T[a, 3]
        for b in range(ball_centre.shape[0]):
            T, c = P[ball_row[b]], ball_centre[b]
            for a in range(3):
                balls[b, a] = T[a, 0] * c[0] + T[a, 1] * c[1] + T[a, 2] * c[2] + T[a, 3]
        near = False
        for t in range(body_solid_tests.shape[0]):
            b, f = body_solid_tests[t, 0], body_solid_tests[t, 1]
            if _solid_gap(solid_kind[f], solid_size[f], solid_inverse[f], balls[b]) - ball_radius[b] > margin:
                continue
            for i in range(body_start[b], body_start[b + 1]):
                if _solid_gap(solid_kind[f], solid_size[f], solid_inverse[f], world[i]) - sphere_radius[i] <= margin:
                    if sphere_cluster[i] < 0 or _cluster_near_solid(
                            sphere_cluster[i], _compose(solid_inverse[f], P[mesh_row], to_solid), solid_kind[f],
                            solid_size[f], order,
                            starts, vertices, faces, centroids, radii, margin):
                        near = True
                        break
            if near:
                break
        if not near:
            for t in range(body_body_tests.shape[0]):
                b, c = body_body_tests[t, 0], body_body_tests[t, 1]
                if _apart(balls[b], balls[c], ball_radius[b] + ball_radius[c] + margin):
                    continue
                for i in range(body_start[b], body_start[b + 1]):
                    # the sphere against the other body's ball first
                    if _apart(world[i], balls[c], sphere_radius[i] + ball_radius[c] + margin):
                        continue
                    for j in range(body_start[c], body_start[c + 1]):
                        if not _apart(world[i], world[j], sphere_radius[i] + sphere_radius[j] + margin):
                            if sphere_cluster[i] < 0 or _cluster_near_sphere(
                                    sphere_cluster[i], _to_frame(P[mesh_row], world[j], in_mesh), sphere_radius[j], order,
                                    starts, vertices, faces, centroids, radii, margin):
                                near = True
                                break
                    if near:
                        break
                if near:
                    break
        out[s] = near
    return out


@njit(cache=True)
def _compose(A, B, out):
    """A B of two 4×4 rigid poses into ``out`` (4×4), returned."""
    for r in range(4):
        for c in range(4):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c] + A[r, 3] * B[3, c]
    return out


@njit(cache=True)
def _to_frame(T, p, out):
    """The point p (base) in the frame of the pose T (4×4): Tᵀ's rotation times (p − T's origin),
    into ``out`` (3,), returned."""
    for a in range(3):
        out[a] = T[0, a] * (p[0] - T[0, 3]) + T[1, a] * (p[1] - T[1, 3]) + T[2, a] * (p[2] - T[2, 3])
    return out


@njit(cache=True)
def _cluster_near_sphere(cluster, centre, radius, order, starts, vertices, faces, centroids, radii, margin):
    """May a triangle of the cluster be within ``margin`` of the sphere (centre in the mesh's frame)?"""
    for t in range(starts[cluster], starts[cluster + 1]):
        f = order[t]
        if _apart(centroids[f], centre, radii[f] + radius + margin):
            continue
        if _point_triangle_distance(centre, vertices[faces[f, 0]], vertices[faces[f, 1]],
                                    vertices[faces[f, 2]]) - radius <= margin:
            return True
    return False


@njit(cache=True)
def _cluster_near_solid(cluster, to_solid, kind, size, order, starts, vertices, faces, centroids, radii, margin):
    """May a triangle of the cluster be within ``margin`` of the solid (``to_solid``: the mesh's
    frame to the solid's, 4×4)?  The linearised lower bound, as ``triangle_lower_bounds``."""
    g, c, v = np.empty(3), np.empty(3), np.empty(3)
    for t in range(starts[cluster], starts[cluster + 1]):
        f = order[t]
        _apply(to_solid, centroids[f], c)
        d = _distance_gradient(kind, size, c[0], c[1], c[2], g)
        if d - radii[f] > margin:
            continue
        reach = np.inf
        for a in range(3):
            _apply(to_solid, vertices[faces[f, a]], v)
            reach = min(reach, g[0] * (v[0] - c[0]) + g[1] * (v[1] - c[1]) + g[2] * (v[2] - c[2]))
        if max(d + reach, d - radii[f]) - 1e-12 * (1.0 + abs(d)) <= margin:
            return True
    return False


@njit(cache=True)
def _apply(T, p, out):
    for a in range(3):
        out[a] = T[a, 0] * p[0] + T[a, 1] * p[1] + T[a, 2] * p[2] + T[a, 3]
    return out


@njit(cache=True)
def _point_triangle_distance(p, a, b, c):
    """|p − the triangle abc's closest point to p| (Ericson, Real-Time Collision Detection, 5.1.5).
    In scalars: the search asks it millions of times, and 3-vectors would each be an allocation."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = a[0], a[1], a[2]
    else:
        bpx, bpy, bpz = p[0] - b[0], p[1] - b[1], p[2] - b[2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = b[0], b[1], b[2]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = c[0], c[1], c[2]
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
        else:
            denom = 1.0 / (va + vb + vc)
            v, w = vb * denom, vc * denom
            qx, qy, qz = a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w
    return np.sqrt((p[0] - qx) ** 2 + (p[1] - qy) ** 2 + (p[2] - qz) ** 2)


@njit(cache=True, inline="always")
def _apart(a, b, reach):
    """|a − b| > reach (≥ 0), without the square root."""
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return dx * dx + dy * dy + dz * dz > reach * reach


@njit(cache=True)
def _solid_gap(kind, size, inverse, p):
    x = inverse[0, 0] * p[0] + inverse[0, 1] * p[1] + inverse[0, 2] * p[2] + inverse[0, 3]
    y = inverse[1, 0] * p[0] + inverse[1, 1] * p[1] + inverse[1, 2] * p[2] + inverse[1, 3]
    z = inverse[2, 0] * p[0] + inverse[2, 1] * p[1] + inverse[2, 2] * p[2] + inverse[2, 3]
    return solid_distance(kind, size, x, y, z)


# -- ``mesh_proximity`` compiled (the search bounds the part's hull and mesh a few times a
# candidate; the numpy form costs ~100 µs a solid in calls alone)

@njit(cache=True)
def _distance_gradient(kind, size, x, y, z, g):
    """``signed_distance`` with its subgradient (into ``g``, 3) at the point (x, y, z) of the
    solid's frame — the same pieces as the numpy form."""
    if kind <= 1:
        qz = z
        if kind == 1:
            qz = z - min(max(z, -size[1]), size[1])
        n = np.sqrt(x * x + y * y + qz * qz)
        m = max(n, 1e-300)
        g[0], g[1], g[2] = x / m, y / m, qz / m
        return n - size[0]
    if kind == 2:
        rho = np.sqrt(x * x + y * y)
        dr, dz = rho - size[0], abs(z) - size[1]
        corner = dr > 0.0 and dz > 0.0
        d = np.sqrt(dr * dr + dz * dz) if corner else max(dr, dz)
        if corner:
            wr, wz = dr / max(d, 1e-300), dz / max(d, 1e-300)
        else:
            wr, wz = (1.0, 0.0) if dr >= dz else (0.0, 1.0)
        m = max(rho, 1e-300)
        g[0], g[1], g[2] = x / m * wr, y / m * wr, np.sign(z) * wz
        return d
    qx, qy, qz = abs(x) - size[0], abs(y) - size[1], abs(z) - size[2]
    if qx <= 0.0 and qy <= 0.0 and qz <= 0.0:
        g[0], g[1], g[2] = 0.0, 0.0, 0.0
        if qx >= qy and qx >= qz:
            g[0] = np.sign(x)
            return qx
        if qy >= qz:
            g[1] = np.sign(y)
            return qy
        g[2] = np.sign(z)
        return qz
    ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
    n = np.sqrt(ox * ox + oy * oy + oz * oz)
    m = max(n, 1e-300)
    g[0], g[1], g[2] = np.sign(x) * ox / m, np.sign(y) * oy / m, np.sign(z) * oz / m
    return n


@njit(cache=True)
def _local(R, o, p, out):
    """Rᵀ (p − o) into ``out``: a point of the mesh in a solid's frame."""
    for a in range(3):
        out[a] = R[0, a] * (p[0] - o[0]) + R[1, a] * (p[1] - o[1]) + R[2, a] * (p[2] - o[2])
    return out


@njit(cache=True)
def _linear_bound(kind, size, R, o, centre, points, count, g, c, v):
    """d(c) + min over the points of g·(v − c) (the linearised lower bound, ``triangle_lower_bounds``)
    and d(c), for the first ``count`` points."""
    _local(R, o, centre, c)
    d = _distance_gradient(kind, size, c[0], c[1], c[2], g)
    reach = np.inf
    for i in range(count):
        _local(R, o, points[i], v)
        reach = min(reach, g[0] * (v[0] - c[0]) + g[1] * (v[1] - c[1]) + g[2] * (v[2] - c[2]))
    return d + reach, d


@njit(cache=True)
def _mesh_proximity(centres, cluster_radii, cluster_vertices, order, starts, centroids, radii, vertices, faces, kinds,
                    sizes, Rs, os, margin, stop_at, near_out):
    ns, nc = kinds.shape[0], centres.shape[0]
    g, c, v = np.empty(3), np.empty(3), np.empty(3)
    d_cluster = np.empty((ns, nc))
    best, best_s, best_i = np.inf, 0, 0
    for s in range(ns):
        for i in range(nc):
            _local(Rs[s], os[s], centres[i], c)
            d_cluster[s, i] = solid_distance(kinds[s], sizes[s], c[0], c[1], c[2]) - cluster_radii[i]
            if d_cluster[s, i] < best:
                best, best_s, best_i = d_cluster[s, i], s, i
    # a first upper bound: the vertices of the cluster with the lowest bound
    upper = np.inf
    for t in range(starts[best_i], starts[best_i + 1]):
        for a in range(3):
            _local(Rs[best_s], os[best_s], vertices[faces[order[t], a]], v)
            upper = min(upper, solid_distance(kinds[best_s], sizes[best_s], v[0], v[1], v[2]))
    opened = np.zeros((ns, nc), dtype=np.bool_)
    lower = upper
    for s in range(ns):
        for i in range(nc):
            if d_cluster[s, i] <= upper + margin:
                lin, d = _linear_bound(kinds[s], sizes[s], Rs[s], os[s], centres[i], cluster_vertices[i],
                                       cluster_vertices.shape[1], g, c, v)
                lin -= 1e-12 * (1.0 + abs(d))
                if lin <= upper + margin:
                    opened[s, i] = True
                    lower = min(lower, lin)
    if lower - margin >= stop_at:
        return lower - margin, upper + margin, -1  # the triangles not looked at
    corners = np.empty((3, 3))
    for s in range(ns):
        for i in range(nc):
            if not opened[s, i]:
                continue
            for t in range(starts[i], starts[i + 1]):
                f = order[t]
                for a in range(3):
                    corners[a] = vertices[faces[f, a]]
                    _local(Rs[s], os[s], corners[a], v)
                    upper = min(upper, solid_distance(kinds[s], sizes[s], v[0], v[1], v[2]))
    lower = upper
    n_near = 0
    for s in range(ns):
        for i in range(nc):
            if not opened[s, i]:
                continue
            for t in range(starts[i], starts[i + 1]):
                f = order[t]
                for a in range(3):
                    corners[a] = vertices[faces[f, a]]
                lin, d = _linear_bound(kinds[s], sizes[s], Rs[s], os[s], centroids[f], corners, 3, g, c, v)
                b = max(lin, d - radii[f]) - 1e-12 * (1.0 + abs(d))
                lower = min(lower, b)
                if b <= upper + margin:
                    near_out[n_near, 0], near_out[n_near, 1] = s, f
                    n_near += 1
    return lower - margin, upper + margin, n_near

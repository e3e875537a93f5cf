"""Surface meshes: repair and the connectivity the path tracers walk.

A mesh read from a file (:mod:`tapeplan.formats.mesh_file`, in mm) or made in memory is
repaired (duplicate vertices merged, degenerate and duplicate faces dropped, winding made
consistent, closed solids turned outward: :func:`repair_arrays`) and prepared into a
:class:`SurfaceMesh` of plain arrays (:func:`prepare_mesh`).  The tape lies on the side
the face normals point to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from tapeplan.geometry.brep import BrepFaces

BOUNDARY = -1      # no face across this edge
NON_MANIFOLD = -2  # more than two faces share this edge
#: Grid cells per search reach in SurfaceMesh.faces_near and vertices_near.
CELLS_PER_REACH = 3


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """A prepared triangle mesh in mm.

    Attributes:
        vertices: (V, 3) float, mm.
        faces: (F, 3) int, counter-clockwise seen from the side the normal points to.
        face_normals: (F, 3) unit normals (the tape side).
        vertex_normals: (V, 3) angle-weighted unit normals.
        neighbors: (F, 3) face across edge i = (faces[f, i], faces[f, (i+1) % 3]);
            ``BOUNDARY`` or ``NON_MANIFOLD`` where there is no single neighbour.
        neighbor_edge: (F, 3) index of the same edge in the neighbouring face.
        corner_angles: (F, 3) interior angle at each corner, rad.
        vertex_angle_sum: (V,) total angle around each vertex, rad (2π − angle defect).
        boundary_vertex: (V,) True for vertices on a boundary or non-manifold edge.
        vertex_face_ptr, vertex_face_list: CSR incidence vertex → faces.
        max_edge_length: the longest edge, mm; area_mm2: the surface area, mm² (both known
            while the mesh is prepared: another pass over a million faces' corners costs ~0.3 s).
        brep: the B-rep face of each triangle and its analytic surface (a STEP part read with
            its B-rep, :mod:`tapeplan.geometry.brep`), None for other meshes.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_normals: np.ndarray
    vertex_normals: np.ndarray
    neighbors: np.ndarray
    neighbor_edge: np.ndarray
    corner_angles: np.ndarray
    vertex_angle_sum: np.ndarray
    boundary_vertex: np.ndarray
    vertex_face_ptr: np.ndarray
    vertex_face_list: np.ndarray
    max_edge_length: float
    area_mm2: float
    repairs: dict = field(default_factory=dict)
    source: str | None = None
    sha256: str | None = None
    units: str = "mm"
    brep: BrepFaces | None = None

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @cached_property
    def mean_edge_length(self) -> float:
        """Mean edge length, mm (from at most ~20k faces: it only sets scales and caps)."""
        v = self.vertices[self.faces[:: max(1, self.n_faces // 20000)]]
        return float(np.mean(np.linalg.norm(v - np.roll(v, 1, axis=1), axis=2)))

    def faces_near(self, points, reach_mm: float) -> np.ndarray:
        """Ascending indices of the faces that may come within ``reach_mm`` of one of the
        ``points`` (n, 3): every face that does, and some more (a superset for an exact test).

        Without touching the faces' corners as (F, 3, 3) arrays or a tree of the whole mesh: a
        face within ``reach_mm`` of a point has every corner within ``reach_mm`` + the longest
        edge of it, so only the faces with a corner among :meth:`vertices_near` those points at
        that reach are kept.  Linear in the mesh's vertices and faces with small constants
        (~30 ms on 1.3M faces).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros(0, dtype=np.int64)
        near_vertex = self._vertices_in_cells_near(points, float(reach_mm) + self.max_edge_length)
        if near_vertex is None:
            return np.arange(self.n_faces)
        f = self.faces
        return np.flatnonzero(near_vertex[f[:, 0]] | near_vertex[f[:, 1]] | near_vertex[f[:, 2]])

    def vertices_near(self, points, reach_mm: float) -> np.ndarray:
        """Ascending indices of the vertices that may lie within ``reach_mm`` of one of the
        ``points`` (n, 3): every vertex that does, and some more (a superset for an exact test),
        by the grid of :meth:`faces_near` (~10 ms on 650k vertices, against ~0.3 s for a tree
        of them all)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros(0, dtype=np.int64)
        near_vertex = self._vertices_in_cells_near(points, float(reach_mm))
        return np.arange(len(self.vertices)) if near_vertex is None else np.flatnonzero(near_vertex)

    def _vertices_in_cells_near(self, points: np.ndarray, reach_mm: float) -> np.ndarray | None:
        """(V,) bool: the vertices in the grid cells that can hold a point within ``reach_mm`` of
        one of the ``points`` (all such vertices, and some more).  None for an infinite reach.

        Cells of a third of the reach (or more): a vertex within reach of a point lies at most
        three cells from the point's in each axis, and only the offsets whose cell comes within
        reach of the point's cell at all are marked (a ball of cells, ~1/3 of the volume of
        the cube of one-reach cells round each point that a coarser grid kept)."""
        # (a hair larger than needed, so that rounding cannot move a vertex a cell farther; and
        # at least 1/200 of the points' extent, so that the grid stays small)
        extent = float(np.max(np.ptp(points, axis=0)))
        cell = max((reach_mm * (1 + 1e-9) + 1e-9) / CELLS_PER_REACH, extent / 200)
        if not np.isfinite(cell):
            return None
        k = int(np.ceil(reach_mm * (1 + 1e-9) / cell))  # the farthest cell offset in one axis
        d = np.arange(-k, k + 1)
        off = np.stack(np.meshgrid(d, d, d, indexing="ij"), axis=-1).reshape(-1, 3)
        gap = np.maximum(np.abs(off) - 1, 0) * cell  # the least distance between the cells along each axis
        off = off[np.einsum("ij,ij->i", gap, gap) <= (reach_mm * (1 + 1e-9) + 1e-9) ** 2]
        origin = points.min(axis=0) - (k + 0.5) * cell
        pc = np.unique(np.floor((points - origin) / cell).astype(np.int64), axis=0)
        shape = pc.max(axis=0) + k + 1
        marked = np.zeros(tuple(shape), dtype=bool)
        for dx, dy, dz in off:
            marked[pc[:, 0] + dx, pc[:, 1] + dy, pc[:, 2] + dz] = True
        # a column at a time (whole-row reductions over (V, 3) arrays step three values at a time)
        cells = [np.floor((self.vertices[:, k] - origin[k]) / cell) for k in range(3)]
        inside = (cells[0] >= 0) & (cells[0] < shape[0])
        for k in (1, 2):
            inside &= (cells[k] >= 0) & (cells[k] < shape[k])
        near_vertex = np.zeros(len(self.vertices), dtype=bool)
        near_vertex[inside] = marked[tuple(c[inside].astype(np.int64) for c in cells)]
        return near_vertex

    def vertex_faces(self, v: int) -> np.ndarray:
        return self.vertex_face_list[self.vertex_face_ptr[v]:self.vertex_face_ptr[v + 1]]

    def closest_point(self, point, hint_face: int | None = None) -> tuple[int, np.ndarray, float]:
        """Closest surface point to ``point`` (mm): (face, point, distance).

        Without a hint, exact by brute force: the nearest vertex bounds the distance,
        and every face whose bounding box comes within that bound is tested (a few ms
        on a million faces; cheaper than building an index for the one query a map
        needs).  With ``hint_face`` (a face near the point, e.g. from the path), a
        local search walks the face neighbourhood outward while faces come within the
        best distance so far: the closest point of a connected patch around the hint.
        """
        point = np.asarray(point, dtype=float)
        if hint_face is not None:
            found = self._closest_near(point, int(hint_face))
            if found is not None:
                return found
        d2 = np.einsum("ij,ij->i", self.vertices - point, self.vertices - point)
        reach = math.sqrt(float(d2.min())) * (1 + 1e-12) + 1e-12
        # The faces whose bounding box comes within reach: those without all three corners
        # beyond it on one side in one axis.  Per vertex, one bit for each side and axis it lies
        # beyond; a face's corners share a bit exactly when its box misses (a (F, 3, 3) array of
        # the corners' boxes cost ~15× as much on a million faces).
        beyond = np.zeros(len(self.vertices), dtype=np.uint8)
        for axis in range(3):
            beyond |= (self.vertices[:, axis] > point[axis] + reach).astype(np.uint8) << np.uint8(2 * axis)
            beyond |= (self.vertices[:, axis] < point[axis] - reach).astype(np.uint8) << np.uint8(2 * axis + 1)
        f = self.faces
        cand = np.flatnonzero((beyond[f[:, 0]] & beyond[f[:, 1]] & beyond[f[:, 2]]) == 0)
        cp = closest_points_on_triangles(self.vertices[self.faces[cand]], point)
        dist = np.linalg.norm(cp - point, axis=1)
        k = int(np.argmin(dist))
        return int(cand[k]), cp[k], float(dist[k])

    def _closest_near(self, point, hint: int, max_faces: int = 4096):
        """Local closest-point search from a hint face (None if it grew too large): from the
        hint outward, growing only from the faces that come within the best distance so far
        (plus 1e-9 mm); compiled (:func:`tapeplan.geometry.mesh_sorts.closest_near`, the bits of
        :func:`closest_points_on_triangles`)."""
        from tapeplan.geometry.mesh_sorts import closest_near

        face, q, dist = closest_near(self.vertices, self.faces, self.neighbors, np.asarray(point, dtype=np.float64),
                                     int(hint), int(max_faces))
        return None if face < 0 else (int(face), q, float(dist))


def closest_points_on_triangles(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Closest point to ``p`` (3,) on each triangle (n, 3, 3), by Voronoi regions.

    Ericson, Real-Time Collision Detection, Sec. 5.1.5, vectorised; written here
    because importing trimesh for it costs a second on every start.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp, cp = p - b, p - c
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        out = a + ab * v_in[:, None] + ac * w_in[:, None]  # interior
        # Edge regions (later assignments take precedence over the interior).
        t_ab = d1 / (d1 - d3)
        on_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[on_ab] = (a + ab * t_ab[:, None])[on_ab]
        t_ac = d2 / (d2 - d6)
        on_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[on_ac] = (a + ac * t_ac[:, None])[on_ac]
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        on_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out[on_bc] = (b + (c - b) * t_bc[:, None])[on_bc]
    # Vertex regions.
    out[(d1 <= 0) & (d2 <= 0)] = a[(d1 <= 0) & (d2 <= 0)]
    out[(d3 >= 0) & (d4 <= d3)] = b[(d3 >= 0) & (d4 <= d3)]
    out[(d6 >= 0) & (d5 <= d6)] = c[(d6 >= 0) & (d5 <= d6)]
    return out


def column_extent(a: np.ndarray) -> np.ndarray:
    """``np.ptp(a, axis=0)`` of an (n, k) array, a column at a time (numpy's reduction over the
    rows of an (n, 3) array steps through them three values at a time: ~60x as slow)."""
    return np.array([a[:, k].max() - a[:, k].min() for k in range(a.shape[1])])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (several times faster than np.cross)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def barycentric(mesh: SurfaceMesh, face: int, point) -> np.ndarray:
    """Barycentric coordinates of a point in the plane of ``face``."""
    a, b, c = mesh.vertices[mesh.faces[face]]
    e1, e2, r = b - a, c - a, np.asarray(point) - a
    g = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    l1, l2 = np.linalg.solve(g, [r @ e1, r @ e2])
    return np.array([1.0 - l1 - l2, l1, l2])


def prepare_mesh(vertices, faces, *, repairs: dict | None = None, source=None, sha256=None,
                 units="mm", adjacency=None, brep: BrepFaces | None = None) -> SurfaceMesh:
    """Build connectivity, normals and angles from (already repaired) arrays in mm.

    ``adjacency`` may pass in :func:`edge_adjacency` of these faces if already known;
    ``brep``: the B-rep faces of these triangles (row for row), if known.
    """
    from tapeplan.geometry.mesh_sorts import face_geometry, vertex_sums

    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    n_v = len(vertices)
    # Normals, twice the areas, the corners' edge dots: one compiled pass (numpy's expressions
    # for them made a dozen (F, 3) temporaries, ~0.5 s on 1.3M faces).
    # (in the faces' first-use numbering of the vertices: the values do not depend on it)
    label, relabelled, vertex_of = local = local_numbering(faces, n_v)
    near_in_order = vertices[vertex_of]
    face_normals, double_area, dots, longest_sq = face_geometry(near_in_order, relabelled)
    # Corner angles: |e_a × e_b| is twice the area at every corner, only the dot differs.
    corner_angles = np.arctan2(double_area[:, None], dots)
    angle_sum, vn = vertex_sums(relabelled, corner_angles, face_normals, n_v)
    vertex_angle_sum, vn = angle_sum[label], vn[label]
    # np.linalg.norm(vn, axis=1)'s sum (x² + y²) + z², by columns (its rows of three are slow)
    norm = np.sqrt((vn[:, 0] * vn[:, 0] + vn[:, 1] * vn[:, 1]) + vn[:, 2] * vn[:, 2])
    vertex_normals = vn / np.where(norm > 0, norm, 1.0)[:, None]

    if adjacency is None or len(adjacency) < 6:  # (edge_adjacency's four, or connectivity's six)
        adjacency = connectivity(faces, n_v, local)
    neighbors, neighbor_edge, _, boundary_vertex, vertex_face_ptr, corners = adjacency
    vertex_face_list = corners // 3
    return SurfaceMesh(vertices, faces, face_normals, vertex_normals, neighbors, neighbor_edge,
                       corner_angles, vertex_angle_sum, boundary_vertex, vertex_face_ptr,
                       vertex_face_list, math.sqrt(longest_sq), 0.5 * float(double_area.sum()),
                       repairs=dict(repairs or {}), source=source, sha256=sha256,
                       units=units, brep=brep)


def connectivity(faces: np.ndarray, n_vertices: int, local=None):
    """:func:`edge_adjacency`'s four and the vertex → faces incidence's CSR: (..., ptr (V + 1,),
    corners (3F,)), the corners (3 f + i) of each vertex ascending, from one counting sort
    (:func:`tapeplan.geometry.mesh_sorts.connectivity`).

    Computed in the numbering :func:`local_numbering` gives (``local``, if known): the pairs
    do not depend on the vertices' names, only the vertex arrays are renamed back."""
    from tapeplan.geometry.mesh_sorts import connectivity as compiled
    from tapeplan.geometry.mesh_sorts import renumbered_incidence

    label, relabelled, _ = local_numbering(faces, n_vertices) if local is None else local
    neighbours, neighbour_edge, consistent, boundary_fo, ptr_fo, corners_fo = compiled(
        relabelled, int(n_vertices), BOUNDARY, NON_MANIFOLD)
    ptr, corners = renumbered_incidence(ptr_fo, corners_fo, label)
    return neighbours, neighbour_edge, consistent, boundary_fo[label], ptr, corners


def local_numbering(faces: np.ndarray, n_vertices: int):
    """The vertices renumbered in the order the faces first use them: (label (V,), the faces in
    labels, the vertex of each label) (:func:`tapeplan.geometry.mesh_sorts.first_use_numbering`).
    A pass over the faces reads their vertices nearly in order in it; in a merged STL's own
    numbering (the vertex hashes' order), at random."""
    from tapeplan.geometry.mesh_sorts import first_use_numbering

    return first_use_numbering(np.ascontiguousarray(faces, dtype=np.int64), int(n_vertices))


def edge_adjacency(faces: np.ndarray, n_vertices: int):
    """Face neighbours across each edge, and whether the winding is consistent.

    Returns (neighbors (F,3), neighbor_edge (F,3), consistent (F,3) bool, boundary_vertex (V,)):
    the faces sharing an edge are those of equal (lower, higher) vertex; an edge of two faces
    pairs them (consistent when they run it in opposite directions), of one is a BOUNDARY, of
    more NON_MANIFOLD in all of them; boundary_vertex marks the ends of the open edges (both
    kinds).  Compiled (:func:`connectivity`): one counting sort and one pass instead of a dozen
    numpy passes over the 3F edges.
    """
    return connectivity(faces, n_vertices)[:4]


def _group_rows(keys: np.ndarray, rows: np.ndarray):
    """Unique rows via a 64-bit key per row: (one index per group, inverse).

    ``keys`` must be equal for equal rows; if two different rows share a key (a hash
    collision) an exact row-wise unique is used instead.  Groups come in key order.
    """
    from tapeplan.geometry.mesh_sorts import groups_of_packed, groups_of_sorted

    rows = np.ascontiguousarray(rows)
    bits = max(1, int(len(keys) - 1).bit_length())
    if bits <= 32:
        # A plain sort of the keys with the row index in their low bits (~1/6 of an argsort's
        # time): runs of one key prefix are split by the full key where they hold several.
        low = np.uint64((1 << bits) - 1)
        packed = np.sort((keys & ~low) | np.arange(len(keys), dtype=np.uint64))
        first, inverse, collision = groups_of_packed(packed, bits, keys, rows)
    else:
        order = np.argsort(keys)
        # along the order: a new group where the key changes, a collision where it does not and the rows differ
        first, inverse, collision = groups_of_sorted(keys, order, rows)
    if collision:  # fall back to exact
        _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        return first, inverse.ravel()
    return first, inverse


def _row_hash(rows: np.ndarray) -> np.ndarray:
    """A 64-bit mixing hash of each row's bytes (rows of 64-bit values)."""
    bits = np.ascontiguousarray(rows).view(np.uint64)
    h = np.full(len(bits), np.uint64(0x9E3779B97F4A7C15))
    with np.errstate(over="ignore"):
        for k in range(bits.shape[1]):
            h = (h ^ bits[:, k]) * np.uint64(0xBF58476D1CE4E5B9)
            h ^= h >> np.uint64(31)
    return h


def repair_arrays(vertices, faces):
    """Merge duplicate vertices, drop degenerate/duplicate faces, make winding consistent.

    Returns (vertices, faces, report, adjacency, origin) with adjacency the result of
    :func:`connectivity` on the returned faces (None if it must be recomputed) and origin
    (F,) the input face each returned face comes from (a face split at a T-junction gives
    two), so that what is known per input triangle (its B-rep face) follows the repairs.
    """
    from tapeplan.geometry.mesh_sorts import degenerate_faces

    report = {}
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0 or len(v) < 3:
        raise ValueError("the mesh has no triangles")
    if not np.all(np.isfinite(v)):
        raise ValueError("the mesh has non-finite vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("a face references a vertex that does not exist")
    # Merge vertices with identical coordinates (+0.0 and -0.0 alike).
    v = v + 0.0
    first, inverse = _group_rows(_row_hash(v), v)
    report["merged_vertices"] = int(len(v) - len(first))
    v = v[first]
    f = inverse[f]
    # Degenerate: repeated index or (near) zero area.
    scale = max(float(column_extent(v).max()), 1e-12)
    local = local_numbering(f, len(v))  # (the test's values do not depend on the vertices' names)
    bad = degenerate_faces(v[local[2]], local[1], 1e-14 * scale * scale)
    report["degenerate_faces_removed"] = int(bad.sum())
    f, report["t_junctions_split"], origin = _drop_degenerate(v, f, bad)
    if report["t_junctions_split"] or bad.any():
        local = None
    if len(f) == 0:
        raise ValueError("every triangle is degenerate")
    # Duplicate faces share all three edges, so they show up as non-manifold edges or
    # as a neighbour with the same three vertices; only then is the full search needed.
    adjacency = connectivity(f, len(v), local)
    report["duplicate_faces_removed"] = 0
    if np.any(adjacency[0] == NON_MANIFOLD) or _has_twin_neighbour(f, adjacency[0]):
        fs = np.sort(f, axis=1)
        keep, _ = _group_rows(_row_hash(fs), fs)
        report["duplicate_faces_removed"] = int(len(f) - len(keep))
        if len(keep) != len(f):
            f, origin = f[np.sort(keep)], origin[np.sort(keep)]
            adjacency = None
    # Unreferenced vertices.
    used = np.zeros(len(v), dtype=bool)
    used[f.ravel()] = True
    report["unreferenced_vertices_removed"] = int((~used).sum())
    if not used.all():
        remap = np.cumsum(used) - 1
        v, f = v[used], remap[f]
        adjacency = None
    # Winding: fix only when an interior edge is traversed twice in the same direction.
    if adjacency is None:
        adjacency = connectivity(f, len(v))
    report["winding_fixed"] = False
    if not adjacency[2].all():
        import trimesh

        tm = trimesh.Trimesh(v, f, process=False)
        trimesh.repair.fix_winding(tm)
        report["winding_fixed"] = True
        fixed = np.asarray(tm.faces, dtype=np.int64)
        reversed_ = np.any(fixed != f, axis=1)
        # trimesh keeps the side of whichever face its walk of each connected piece starts
        # from, so an open surface with a third of its faces reversed could end up on that
        # third's side, and a curved tape turned the other way (tests/robustness/
        # test_awkward_geometry.py).  Keep, per piece, the side most of the file's area
        # faces (a closed solid is turned outward below anyway).
        n_parts, part = _face_components(edge_adjacency(fixed, len(v))[0])
        tri = v[f]
        area = np.linalg.norm(cross3(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        against = np.bincount(part, weights=area * reversed_, minlength=n_parts)
        back = (2 * against > np.bincount(part, weights=area, minlength=n_parts))[part]
        fixed[back] = fixed[back, ::-1]
        report["faces_reversed"] = int(np.sum(reversed_ ^ back))
        f = fixed
        adjacency = connectivity(f, len(v))
    neighbors = adjacency[0]
    report["boundary_edges"] = int(np.sum(neighbors == BOUNDARY))
    report["non_manifold_edges"] = int(np.sum(neighbors == NON_MANIFOLD))
    report["inverted_to_outward"] = False
    if report["boundary_edges"] == 0 and report["non_manifold_edges"] == 0:
        # Closed solid: normals outward (positive signed volume).
        tri = v[f]
        volume = np.einsum("ij,ij->i", tri[:, 0], cross3(tri[:, 1], tri[:, 2])).sum() / 6.0
        if volume < 0:
            f = f[:, ::-1].copy()
            report["inverted_to_outward"] = True
            adjacency = None
    return v, f, report, adjacency, origin


def _face_components(neighbors: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected pieces of faces joined across edges shared by two faces: (count, label per face)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f, _ = np.nonzero(neighbors >= 0)
    g = neighbors[neighbors >= 0]
    n = len(neighbors)
    return connected_components(coo_matrix((np.ones(len(f)), (f, g)), shape=(n, n)), directed=False)


def _drop_degenerate(v: np.ndarray, f: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """The faces without the degenerate ones, T-junctions closed; how many faces were split; and
    the input face each output face comes from.

    A zero-area face with three distinct corners is a cap: its middle corner m lies on its
    long edge a–c, and the face across a–c (which does not have m) meets it in a
    T-junction.  Dropping the cap alone leaves a–m, m–c and a–c open, a zero-width slit
    that a path cannot cross: a plane with one such face gave exit 3 "the path reaches a
    mesh boundary (hole or open edge)" (tests/robustness/test_awkward_geometry.py).  So the
    face across a–c is split at m into two, which close the slit.
    """
    if not bad.any():
        return f, 0, np.arange(len(f))
    keep = f[~bad]
    kept = np.flatnonzero(~bad)
    caps = []
    for tri in f[bad]:
        if len(set(tri.tolist())) < 3:
            continue  # repeated corner: nothing is left open when it goes
        P = v[tri]
        opposite = np.linalg.norm(P[[1, 2, 0]] - P[[2, 0, 1]], axis=1)  # edge opposite each corner
        k = int(np.argmax(opposite))
        caps.append((int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3]), int(tri[k])))
    if not caps:
        return keep, 0, kept
    n_v = np.int64(len(v))
    key = lambda a, b: int(min(a, b) * n_v + max(a, b))
    wanted = {key(a, c) for a, c, _ in caps}
    edge_keys = np.minimum(keep, np.roll(keep, -1, axis=1)) * n_v + np.maximum(keep, np.roll(keep, -1, axis=1))
    on_edge: dict[int, set] = {}
    for fi, e in zip(*np.nonzero(np.isin(edge_keys, list(wanted)))):
        on_edge.setdefault(int(edge_keys[fi, e]), set()).add(int(fi))
    rows = {}  # face index -> its corners, for the faces changed or added
    added = []
    split_from = []  # per added face: the kept face it was split from
    split = 0

    def corners(g):
        return rows[g] if g in rows else keep[g].tolist()

    def register(g, tri):
        rows[g] = tri
        for i in range(3):
            kk = key(tri[i], tri[(i + 1) % 3])
            if kk in wanted:
                on_edge.setdefault(kk, set()).add(g)

    for a, c, m in caps:
        across = on_edge.get(key(a, c), set())
        if len(across) != 1:
            continue  # a boundary (nothing to close) or a non-manifold edge (left as it is)
        g = across.pop()
        tri = corners(g)
        i = next(i for i in range(3) if {tri[i], tri[(i + 1) % 3]} == {a, c})
        x, y, z = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
        for kk in (key(x, y), key(y, z), key(z, x)):
            on_edge.get(kk, set()).discard(g)
        register(g, [x, m, z])  # x → m → y is the edge x → y, so both keep g's winding
        g2 = len(keep) + len(added)
        added.append(g2)
        split_from.append(g if g < len(keep) else split_from[g - len(keep)])
        register(g2, [m, y, z])
        split += 1
    out = np.concatenate((keep, np.zeros((len(added), 3), dtype=keep.dtype)))
    for g, tri in rows.items():
        out[g] = tri
    return out, split, np.concatenate((kept, kept[np.array(split_from, dtype=np.int64)]))


def _has_twin_neighbour(faces: np.ndarray, neighbors: np.ndarray) -> bool:
    """Whether some face has a neighbour made of the same three vertices (across its first edge:
    a twin shares all three)."""
    from tapeplan.geometry.mesh_sorts import has_twin_neighbour

    return bool(has_twin_neighbour(np.ascontiguousarray(faces, dtype=np.int64), np.ascontiguousarray(neighbors)))

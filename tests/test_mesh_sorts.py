"""The compiled sorts, rings and components of a mesh's preparation (geometry/mesh_sorts) and the
searches that skip most of a large mesh (SurfaceMesh.faces_near, closest_point's box test),
against what numpy and scipy give, on a CAD-style mesh: featuretype.STL (inches, planes of few
large triangles, fans round bores, rim-to-rim slivers).  Small meshes: cheap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.mesh import (BOUNDARY, NON_MANIFOLD, closest_points_on_triangles, connectivity, edge_adjacency,
                                    local_numbering, prepare_mesh)
from tapeplan.geometry.mesh import _row_hash
from tapeplan.geometry.mesh_sorts import (groups_of_packed, groups_of_sorted, has_twin_neighbour, lowest_of_component,
                                          pair_argsort, stable_argsort_small, vertex_rings)
from tapeplan.geometry.sizes import part_size
from tapeplan.geometry.smooth_features import corner_wedges, feature_edges

from shapes import prism_cylinder

DATA = Path(__file__).parent / "data" / "realparts"


@pytest.fixture(scope="module")
def cad():
    return load_mesh(DATA / "featuretype.STL", units="in")


def test_counting_sorts_are_numpys_stable_argsorts(cad):
    rng = np.random.default_rng(3)
    keys = rng.integers(0, 50, 5000)  # many ties: the order among them is what stable means
    assert np.array_equal(stable_argsort_small(keys, 50), np.argsort(keys, kind="stable"))
    a = cad.faces.ravel()
    b = np.roll(cad.faces, -1, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = len(cad.vertices)
    assert np.array_equal(pair_argsort(lo, hi, n), np.argsort(lo * np.int64(n) + hi, kind="stable"))
    assert np.array_equal(stable_argsort_small(a, n), np.argsort(a, kind="stable"))


def test_groups_along_the_hash_order_are_numpys(cad):
    """The vertex merge's groups: STL-style corners (every triangle its own three) of the CAD
    part grouped as np.unique groups the rows; a hash collision is reported."""
    rows = cad.vertices[cad.faces].reshape(-1, 3) + 0.0
    keys = _row_hash(rows)
    order = np.argsort(keys)
    first, inverse, collision = groups_of_sorted(keys, order, rows)
    assert not collision
    _, ref_inverse = np.unique(keys, return_inverse=True)
    assert np.array_equal(inverse, ref_inverse.ravel())
    assert np.array_equal(rows[first][inverse], rows) and len(first) == len(cad.vertices)
    keys[1] = keys[0]  # two different rows under one key
    assert groups_of_sorted(keys, np.argsort(keys), rows)[2] or np.array_equal(rows[0], rows[1])


def _adjacency_by_dict(faces, n):
    """edge_adjacency written out with a dict of the edges (the reference)."""
    edges = {}
    for f, tri in enumerate(faces.tolist()):
        for i in range(3):
            a, b = tri[i], tri[(i + 1) % 3]
            edges.setdefault((min(a, b), max(a, b)), []).append((f, i, a))
    neighbors = np.full(faces.shape, BOUNDARY)
    neighbor_edge = np.full(faces.shape, -1)
    consistent = np.ones(faces.shape, dtype=bool)
    boundary = np.zeros(n, dtype=bool)
    for (a, b), uses in edges.items():
        if len(uses) == 2:
            (f, i, sa), (g, k, sb) = uses
            neighbors[f, i], neighbors[g, k], neighbor_edge[f, i], neighbor_edge[g, k] = g, f, k, i
            consistent[f, i] = consistent[g, k] = sa != sb
        else:
            boundary[[a, b]] = True
            for f, i, _ in uses:
                neighbors[f, i] = BOUNDARY if len(uses) == 1 else NON_MANIFOLD
    return neighbors, neighbor_edge, consistent, boundary


def test_edge_adjacency_of_a_messy_mesh_and_the_cad_part(cad):
    """A fin (three faces on one edge), a face wound the other way, open edges; and featuretype."""
    messy = np.array([[0, 1, 2], [1, 3, 2], [2, 1, 4], [1, 2, 5], [3, 4, 6], [6, 4, 3], [3, 6, 7]])
    for faces, n in ((messy, 8), (cad.faces, len(cad.vertices))):
        for got, ref in zip(edge_adjacency(faces, n), _adjacency_by_dict(faces, n)):
            assert np.array_equal(got, ref)
    assert NON_MANIFOLD in edge_adjacency(messy, 8)[0]


def test_twin_neighbours_are_found(cad):
    assert not has_twin_neighbour(cad.faces, cad.neighbors)
    faces = np.array([[0, 1, 2], [2, 1, 0], [1, 3, 2]])
    assert has_twin_neighbour(faces, np.array([[1, -1, -1], [-1, -1, -1], [-1, -1, -1]]))
    assert not has_twin_neighbour(faces, np.array([[2, -1, -1], [-1, -1, -1], [-1, -1, -1]]))


def _rings_by_sparse_products(faces, n, rings):
    a, b = faces.ravel(), np.roll(faces, -1, axis=1).ravel()
    adj = sp.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n, n)) + sp.identity(n, format="csr")
    reach = adj
    for _ in range(rings - 1):
        reach = reach @ adj
    reach = reach.tocsr()
    reach.sort_indices()
    return reach.indptr, reach.indices


@pytest.mark.parametrize("rings", [1, 2, 3])
def test_vertex_rings_are_the_pattern_of_the_adjacency_powers(cad, rings):
    ptr, idx = vertex_rings(cad.faces, len(cad.vertices), rings)
    ref_ptr, ref_idx = _rings_by_sparse_products(cad.faces, len(cad.vertices), rings)
    assert np.array_equal(ptr, ref_ptr) and np.array_equal(idx, ref_idx)
    # a vertex no face uses has itself as its ring
    ptr, idx = vertex_rings(np.array([[0, 1, 2], [2, 1, 3]]), 5, rings)
    assert list(idx[ptr[4]:ptr[5]]) == [4]


def test_components_by_lowest_node_are_scipys(cad):
    rng = np.random.default_rng(5)
    n = 3000
    src, dst = rng.integers(0, n, 2000), rng.integers(0, n, 2000)
    lowest = lowest_of_component(n, src, dst)
    _, label = connected_components(sp.csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n)), directed=False)
    # the same partition, each part named by its lowest node
    first = np.unique(label, return_index=True)[1]
    assert np.array_equal(lowest, first[np.unique(label, return_inverse=True)[1]])


def test_wedges_split_at_the_cad_parts_features(cad):
    """On featuretype (rule-1 features along its edges and bores) the wedges are the fans round
    each vertex between feature edges: every wedge's corners are of one vertex, and two corners
    of a vertex joined across a smooth edge are in one wedge."""
    feature = feature_edges(cad)
    assert feature.any()
    wedge, wedge_vertex = corner_wedges(cad, feature)
    assert np.array_equal(wedge_vertex[wedge], cad.faces)
    assert len(wedge_vertex) > len(cad.vertices)  # vertices on features have several wedges
    f, e = np.nonzero((cad.neighbors >= 0) & ~feature)
    g = cad.neighbors[f, e]
    for v_at in (e, (e + 1) % 3):
        v = cad.faces[f, v_at]
        k = np.argmax(cad.faces[g] == v[:, None], axis=1)
        assert np.array_equal(wedge[f, v_at], wedge[g, k])


def test_prepared_sizes_are_the_part_size(cad):
    size = part_size(cad.vertices, cad.faces)
    assert cad.area_mm2 == pytest.approx(size.area_mm2, rel=1e-12)
    v = cad.vertices[cad.faces]
    assert cad.max_edge_length == pytest.approx(np.linalg.norm(v - np.roll(v, 1, axis=1), axis=2).max(), rel=1e-15)
    again = prepare_mesh(cad.vertices, cad.faces)
    assert np.array_equal(again.vertex_face_list, np.argsort(cad.faces.ravel(), kind="stable") // 3)
    assert not np.any(again.neighbors == NON_MANIFOLD)


@pytest.mark.parametrize("part", ["cad", "tube"])
def test_faces_near_holds_every_face_within_reach(cad, part):
    """A superset of the faces within reach of the points, exactly (closest point of each face);
    on a fine mesh (the tube) far fewer than all near a few points.  (On the CAD part its
    rim-to-rim slivers, as long as the part, make the grid's cells as large as the part.)"""
    mesh = cad if part == "cad" else prism_cylinder(sections=120, rings=61)
    rng = np.random.default_rng(11)
    points = mesh.vertices[rng.integers(0, len(mesh.vertices), 3)] + rng.normal(0, 2.0, (3, 3))
    tri = mesh.vertices[mesh.faces]
    for reach in (0.5, 5.0, 40.0):
        near = np.zeros(mesh.n_faces, dtype=bool)
        for p in points:
            near |= np.linalg.norm(closest_points_on_triangles(tri, p) - p, axis=1) <= reach
        found = mesh.faces_near(points, reach)
        assert np.all(np.diff(found) > 0)
        assert np.all(np.isin(np.flatnonzero(near), found))
    if part == "tube":
        assert len(mesh.faces_near(points, 5.0)) < mesh.n_faces / 4
    # the roll-reach selection it serves: the faces whose centres are within reach
    d, _ = cKDTree(points).query(tri.mean(axis=1), distance_upper_bound=5.0)
    assert np.all(np.isin(np.flatnonzero(np.isfinite(d)), mesh.faces_near(points, 5.0)))


def test_closest_point_brute_force_is_exact(cad):
    """Without a hint: the closest point over all faces (as every face tested), points off the
    part's large planar faces and beside its bores."""
    rng = np.random.default_rng(2)
    tri = cad.vertices[cad.faces]
    for p in cad.vertices[rng.integers(0, len(cad.vertices), 6)] + rng.normal(0, 3.0, (6, 3)):
        face, q, dist = cad.closest_point(p)
        all_d = np.linalg.norm(closest_points_on_triangles(tri, p) - p, axis=1)
        assert dist == pytest.approx(all_d.min(), abs=1e-12)


def test_groups_of_the_packed_sort_are_numpys(cad):
    """The vertex merge by a plain sort of index-packed hashes: np.unique's groups, in key order,
    also where keys share their high bits (a prefix of 8 bits: many runs hold several keys)."""
    rows = cad.vertices[cad.faces].reshape(-1, 3) + 0.0
    keys = _row_hash(rows)
    for bits in (int(len(keys) - 1).bit_length(), 56):
        low = np.uint64((1 << bits) - 1)
        packed = np.sort((keys & ~low) | np.arange(len(keys), dtype=np.uint64))
        first, inverse, collision = groups_of_packed(packed, bits, keys, rows)
        assert not collision
        _, ref_inverse = np.unique(keys, return_inverse=True)
        assert np.array_equal(inverse, ref_inverse.ravel())
        assert np.array_equal(rows[first][inverse], rows)
    keys[1] = keys[0]  # two different rows under one key
    bits = int(len(keys) - 1).bit_length()
    packed = np.sort((keys & ~np.uint64((1 << bits) - 1)) | np.arange(len(keys), dtype=np.uint64))
    assert groups_of_packed(packed, bits, keys, rows)[2] or np.array_equal(rows[0], rows[1])


def test_incidence_and_first_use_numbering(cad):
    """connectivity's vertex → corners CSR is numpy's stable argsort of the corners' vertices;
    the first-use numbering names every vertex once, in the faces' order of first use."""
    n = len(cad.vertices)
    ptr, corners = connectivity(cad.faces, n)[4:]
    assert np.array_equal(corners, np.argsort(cad.faces.ravel(), kind="stable"))
    assert np.array_equal(ptr, np.r_[0, np.cumsum(np.bincount(cad.faces.ravel(), minlength=n))])
    label, relabelled, vertex = local_numbering(cad.faces, n)
    assert np.array_equal(np.sort(label), np.arange(n)) and np.array_equal(label[vertex], np.arange(n))
    assert np.array_equal(relabelled, label[cad.faces])
    first_use = np.unique(cad.faces.ravel(), return_index=True)[1]
    assert np.array_equal(vertex[:len(first_use)], np.argsort(first_use))


def _closest_near_by_numpy(mesh, point, hint, max_faces):
    """SurfaceMesh.closest_point's hinted walk written with numpy (the reference)."""
    seen, frontier, best = {hint}, [hint], (None, None, np.inf)
    while frontier:
        faces = np.array(frontier)
        cp = closest_points_on_triangles(mesh.vertices[mesh.faces[faces]], point)
        dist = np.linalg.norm(cp - point, axis=1)
        k = int(np.argmin(dist))
        if dist[k] < best[2]:
            best = (int(faces[k]), cp[k], float(dist[k]))
        grow = faces[dist <= best[2] + 1e-9] if len(seen) > 1 else faces
        nxt = []
        for f in grow:
            for g in mesh.neighbors[f]:
                if g >= 0 and g not in seen:
                    seen.add(int(g))
                    nxt.append(int(g))
        if len(seen) > max_faces:
            return None
        frontier = nxt
    return best


@pytest.mark.parametrize("part", ["cad", "tube"])
def test_hinted_closest_point_is_the_numpy_walks(cad, part):
    """The compiled walk gives the numpy walk's face, point and distance to the bit (or gives up
    where it does), near the surface and far off it, with the default and a small face limit."""
    mesh = cad if part == "cad" else prism_cylinder(sections=120, rings=61)
    rng = np.random.default_rng(7)
    for k in range(200):
        hint = int(rng.integers(mesh.n_faces))
        p = mesh.vertices[mesh.faces[hint]].mean(axis=0) + rng.normal(0, [0.1, 1.0, 10.0][k % 3], 3)
        for limit in (4096, 40):
            ref = _closest_near_by_numpy(mesh, p, hint, limit)
            got = mesh._closest_near(p, hint, limit)
            assert (got is None) == (ref is None)
            if ref is not None:
                assert got[0] == ref[0] and got[1].tobytes() == ref[1].tobytes() and got[2] == ref[2]


def test_vertices_near_holds_every_vertex_within_reach():
    mesh = prism_cylinder(sections=120, rings=61)
    rng = np.random.default_rng(13)
    points = mesh.vertices[rng.integers(0, len(mesh.vertices), 4)] + rng.normal(0, 2.0, (4, 3))
    for reach in (0.5, 5.0, 40.0):
        d, _ = cKDTree(points).query(mesh.vertices, distance_upper_bound=reach)
        found = mesh.vertices_near(points, reach)
        assert np.all(np.diff(found) > 0) and np.all(np.isin(np.flatnonzero(np.isfinite(d)), found))
    assert len(mesh.vertices_near(points, 5.0)) < len(mesh.vertices) / 4

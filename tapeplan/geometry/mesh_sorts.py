"""The sorts that preparing a mesh does over every face corner, compiled (numba, cached on disk).

Preparing a 1.3M-face STL sorts its 3.9M corners by small integer keys twice: the edge keys
that pair the faces across each edge (:func:`tapeplan.geometry.mesh.edge_adjacency`) and the
corners by vertex (the vertex → faces incidence, :func:`tapeplan.geometry.mesh.prepare_mesh`).
numpy's stable argsort of 64-bit integers is a comparison sort (timsort); these are counting
sorts, linear in the corners and the vertices.  Both are stable argsorts, so they give the one
order numpy's ``kind="stable"`` gives.  (A radix sort of the 64-bit vertex hashes was slower
than numpy's unstable argsort: its passes scatter over 65,536 buckets.)
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def stable_argsort_small(keys, n_values):
    """``np.argsort(keys, kind="stable")`` of integers in [0, n_values) by one counting sort."""
    count = np.zeros(n_values + 1, dtype=np.int64)
    for k in keys:
        count[k + 1] += 1
    for i in range(n_values):
        count[i + 1] += count[i]
    order = np.empty(len(keys), dtype=np.int64)
    for i in range(len(keys)):
        k = keys[i]
        order[count[k]] = i
        count[k] += 1
    return order


@njit(cache=True)
def pair_argsort(first, second, n_values):
    """Stable argsort by (first, second), both integers in [0, n_values): the order of
    ``np.argsort(first * n_values + second, kind="stable")``, by two counting passes."""
    # Least significant key first: a stable sort by ``first`` of the order by ``second``.
    by_second = stable_argsort_small(second, n_values)
    return by_second[stable_argsort_small(first[by_second], n_values)]


@njit(cache=True)
def vertex_rings(faces, n_vertices, rings):
    """CSR (ptr, idx) of the vertices within ``rings`` edges of each vertex, itself included, each
    row ascending: the pattern of (A + I)^rings for the edge adjacency A, as scipy.sparse gives it
    after ``sort_indices`` (its products cost ~2 s on a 650k-vertex mesh, this ~0.3 s)."""
    n_f = faces.shape[0]
    # the one-ring, both directions of every face edge (duplicates removed below)
    src = np.empty(6 * n_f, dtype=np.int64)
    dst = np.empty(6 * n_f, dtype=np.int64)
    for f in range(n_f):
        for i in range(3):
            a, b = faces[f, i], faces[f, (i + 1) % 3]
            src[6 * f + 2 * i], dst[6 * f + 2 * i] = a, b
            src[6 * f + 2 * i + 1], dst[6 * f + 2 * i + 1] = b, a
    order = stable_argsort_small(src, n_vertices)
    ring_ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    for k in src:
        ring_ptr[k + 1] += 1
    for v in range(n_vertices):
        ring_ptr[v + 1] += ring_ptr[v]
    ring = dst[order]
    stamp = np.full(n_vertices, -1, dtype=np.int64)
    ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    frontier = np.empty(n_vertices, dtype=np.int64)
    idx = np.empty(max(16, 20 * n_vertices), dtype=np.int64)
    for v in range(n_vertices):
        m = _reach(v, ring_ptr, ring, rings, stamp, frontier)
        base = ptr[v]
        ptr[v + 1] = base + m
        if ptr[v + 1] > len(idx):
            grown = np.empty(2 * ptr[v + 1], dtype=np.int64)
            grown[:base] = idx[:base]
            idx = grown
        for q in range(m):  # insertion sort: a row holds a few dozen vertices
            u = frontier[q]
            j = base + q
            while j > base and idx[j - 1] > u:
                idx[j] = idx[j - 1]
                j -= 1
            idx[j] = u
    return ptr, idx[:ptr[n_vertices]].copy()


@njit(cache=True)
def _reach(v, ring_ptr, ring, rings, stamp, found):
    """How many vertices lie within ``rings`` edges of v; they are found[:count] (unordered).
    ``stamp`` marks the vertices seen for v (any value but v before)."""
    found[0] = v
    stamp[v] = v
    count, start = 1, 0
    for _ in range(rings):
        end = count
        for q in range(start, end):
            w = found[q]
            for k in range(ring_ptr[w], ring_ptr[w + 1]):
                u = ring[k]
                if stamp[u] != v:
                    stamp[u] = v
                    found[count] = u
                    count += 1
        start = end
    return count


@njit(cache=True)
def lowest_of_component(n, src, dst):
    """(n,) the lowest node of each node's connected component in the graph of edges src[k]–dst[k]
    (union–find, the lower root kept): the components scipy's ``connected_components`` finds,
    each named by its lowest node, in ~1/10 of its time on a graph of 4M nodes."""
    root = np.arange(n)
    for k in range(len(src)):
        a, b = src[k], dst[k]
        while root[a] != a:
            root[a] = root[root[a]]
            a = root[a]
        while root[b] != b:
            root[b] = root[root[b]]
            b = root[b]
        if a < b:
            root[b] = a
        elif b < a:
            root[a] = b
    for i in range(n):  # roots are lower than their nodes: one pass in order resolves all
        root[i] = root[root[i]]
    return root


@njit(cache=True)
def groups_of_sorted(keys, order, rows):
    """Groups of equal keys along ``order`` (an argsort of ``keys``): (one index per group, the
    group of each row, whether two different rows share a key).  Rows of one key must be equal
    (``==`` in every column); the groups come in key order."""
    n = len(order)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    g = -1
    for q in range(n):
        i = order[q]
        if q == 0 or keys[i] != keys[order[q - 1]]:
            g += 1
            first[g] = i
        else:
            j = order[q - 1]
            for c in range(rows.shape[1]):
                if rows[i, c] != rows[j, c]:
                    return first[:0], inverse, True
        inverse[i] = g
    return first[:g + 1].copy(), inverse, False


@njit(cache=True)
def has_twin_neighbour(faces, neighbours):
    """Whether some face's neighbour across its first edge is made of the same three vertices."""
    for f in range(faces.shape[0]):
        g = neighbours[f, 0]
        if g < 0:
            continue
        a0, a1, a2 = faces[f, 0], faces[f, 1], faces[f, 2]
        same = 0
        for c in range(3):
            w = faces[g, c]
            if w == a0 or w == a1 or w == a2:
                same += 1
        if same == 3:
            return True
    return False


@njit(cache=True)
def edge_pairs(faces, n_vertices, boundary, non_manifold):
    """The faces across every edge, from one sort of the edges by their (lower, higher) vertex:
    (neighbours, the edge's index in the neighbour, whether the two faces run the edge in opposite
    directions, the vertices on open edges), as :func:`tapeplan.geometry.mesh.edge_adjacency`
    documents them (``boundary``, ``non_manifold``: its codes for edges without a single neighbour)."""
    n_f = faces.shape[0]
    n = 3 * n_f
    lo = np.empty(n, dtype=np.int64)
    hi = np.empty(n, dtype=np.int64)
    for f in range(n_f):
        for i in range(3):
            a, b = faces[f, i], faces[f, (i + 1) % 3]
            lo[3 * f + i], hi[3 * f + i] = min(a, b), max(a, b)
    order = pair_argsort(lo, hi, n_vertices)
    neighbours = np.full(n, boundary, dtype=np.int64)
    neighbour_edge = np.full(n, -1, dtype=np.int64)
    consistent = np.ones(n, dtype=np.bool_)
    q = 0
    while q < n:
        r = q + 1
        while r < n and lo[order[r]] == lo[order[q]] and hi[order[r]] == hi[order[q]]:
            r += 1
        if r - q == 2:
            ea, eb = order[q], order[q + 1]
            neighbours[ea], neighbours[eb] = eb // 3, ea // 3
            neighbour_edge[ea], neighbour_edge[eb] = eb % 3, ea % 3
            if faces[ea // 3, ea % 3] == faces[eb // 3, eb % 3]:  # both start at the same vertex
                consistent[ea] = consistent[eb] = False
        elif r - q > 2:
            for s in range(q, r):
                neighbours[order[s]] = non_manifold
        q = r
    boundary_vertex = np.zeros(n_vertices, dtype=np.bool_)
    for e in range(n):
        if neighbours[e] < 0:
            boundary_vertex[lo[e]] = True
            boundary_vertex[hi[e]] = True
    return (neighbours.reshape(n_f, 3), neighbour_edge.reshape(n_f, 3), consistent.reshape(n_f, 3),
            boundary_vertex)

"""The passes that preparing and searching a mesh make over its faces, compiled (numba, cached on disk).

Preparing a 1.3M-face STL groups its 3.9M corners into vertices (a plain sort of the hashes with
the row index in their low bits, :func:`groups_of_packed`), tests its faces for degeneracy, pairs
the faces across each edge and lists the corners of each vertex from one counting sort of the
corners by vertex (:func:`connectivity`: a stable sort, the order numpy's ``kind="stable"``
gives), and computes the normals, corner angles' dots and vertex sums (:func:`face_geometry`,
:func:`vertex_sums`).  The face passes run in the faces' first-use numbering of the vertices
(:func:`first_use_numbering`), where they read the vertices nearly in order.  Every value is the
one numpy's expressions give, to the bit (their summation orders are kept: np.einsum adds a row's
three products as (x + z) + y).  (A radix sort of the 64-bit vertex hashes was slower than
numpy's unstable argsort: its passes scatter over 65,536 buckets.)  Searches: the hinted
closest-point walk (:func:`closest_near`) and the bridging check's deepest vertices
(:func:`deepest_vertices`).
"""

from __future__ import annotations

import math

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
def groups_of_packed(packed, bits, keys, rows):
    """:func:`groups_of_sorted` from a plain sort instead of an argsort: ``packed`` is the sorted
    (keys with their low ``bits`` bits cleared) | row index, and row indices are below 2**bits.
    Runs of one key prefix are groups unless their full keys differ (then they are split by key,
    in key order: the groups still come in key order); the lowest row of a group stands for it."""
    n = len(packed)
    mask = (np.uint64(1) << np.uint64(bits)) - np.uint64(1)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    g = -1
    q = 0
    while q < n:
        prefix = packed[q] >> np.uint64(bits)
        i0 = np.int64(packed[q] & mask)
        r = q + 1
        mixed = False
        while r < n and (packed[r] >> np.uint64(bits)) == prefix:
            if keys[np.int64(packed[r] & mask)] != keys[i0]:
                mixed = True
            r += 1
        if not mixed:  # one group, its rows ascending
            g += 1
            first[g] = i0
            for s in range(q, r):
                i = np.int64(packed[s] & mask)
                for c in range(rows.shape[1]):
                    if rows[i, c] != rows[i0, c]:
                        return first[:0], inverse, True
                inverse[i] = g
            q = r
            continue
        # different keys under one prefix: by key (stable, so each group's rows ascend)
        members = np.empty(r - q, dtype=np.int64)
        for s in range(q, r):
            members[s - q] = np.int64(packed[s] & mask)
        members = members[np.argsort(keys[members], kind="mergesort")]
        for s in range(len(members)):
            i = members[s]
            if s == 0 or keys[i] != keys[members[s - 1]]:
                g += 1
                first[g] = i
            else:
                j = first[g]
                for c in range(rows.shape[1]):
                    if rows[i, c] != rows[j, c]:
                        return first[:0], inverse, True
            inverse[i] = g
        q = r
    return first[:g + 1].copy(), inverse, False


@njit(cache=True)
def degenerate_faces(v, f, min_double_area):
    """(F,) bool: faces with a repeated corner or with |(b − a) × (c − a)| ≤ ``min_double_area``
    (the arithmetic of ``np.linalg.norm(cross3(...), axis=1)``, without its (F, 3, 3) corners)."""
    n_f = f.shape[0]
    bad = np.empty(n_f, dtype=np.bool_)
    for i in range(n_f):
        a, b, c = f[i, 0], f[i, 1], f[i, 2]
        ux, uy, uz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        wx, wy, wz = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        cx = uy * wz - uz * wy
        cy = uz * wx - ux * wz
        cz = ux * wy - uy * wx
        area2 = np.sqrt(cx * cx + cy * cy + cz * cz)
        bad[i] = a == b or b == c or c == a or area2 <= min_double_area
    return bad


@njit(cache=True)
def face_geometry(vertices, faces):
    """Per face: unit normal (F, 3), twice the area (F,), and at each corner the dot of the two
    edges leaving it (F, 3); and the longest edge's squared length — the arithmetic of
    :func:`tapeplan.geometry.mesh.prepare_mesh`'s numpy expressions, in one pass without their
    (F, 3) temporaries."""
    n_f = faces.shape[0]
    normals = np.empty((n_f, 3))
    double_area = np.empty(n_f)
    dots = np.empty((n_f, 3))
    longest = 0.0
    for f in range(n_f):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = vertices[i1, 0] - vertices[i0, 0], vertices[i1, 1] - vertices[i0, 1], vertices[i1, 2] - vertices[i0, 2]
        bx, by, bz = vertices[i2, 0] - vertices[i1, 0], vertices[i2, 1] - vertices[i1, 1], vertices[i2, 2] - vertices[i1, 2]
        cx, cy, cz = vertices[i0, 0] - vertices[i2, 0], vertices[i0, 1] - vertices[i2, 1], vertices[i0, 2] - vertices[i2, 2]
        # e01 × (−e20)
        nx = ay * -cz - az * -cy
        ny = az * -cx - ax * -cz
        nz = ax * -cy - ay * -cx
        # (np.einsum's "ij,ij->i" adds a row's three products as (x + z) + y: so here, to the bit)
        da = np.sqrt((nx * nx + nz * nz) + ny * ny)
        double_area[f] = da
        normals[f, 0], normals[f, 1], normals[f, 2] = nx / da, ny / da, nz / da
        dots[f, 0] = -((ax * cx + az * cz) + ay * cy)
        dots[f, 1] = -((bx * ax + bz * az) + by * ay)
        dots[f, 2] = -((cx * bx + cz * bz) + cy * by)
        for sq in ((ax * ax + az * az) + ay * ay, (bx * bx + bz * bz) + by * by, (cx * cx + cz * cz) + cy * cy):
            if sq > longest:
                longest = sq
    return normals, double_area, dots, longest


@njit(cache=True)
def vertex_sums(faces, corner_angles, face_normals, n_vertices):
    """Per vertex: the sum of its corner angles (V,) and of the face normals weighted by them
    (V, 3), each summed over the corners in order (``np.bincount``'s sums)."""
    angle_sum = np.zeros(n_vertices)
    weighted = np.zeros((n_vertices, 3))
    for f in range(faces.shape[0]):
        for j in range(3):
            v = faces[f, j]
            w = corner_angles[f, j]
            angle_sum[v] += w
            for k in range(3):
                weighted[v, k] += w * face_normals[f, k]
    return angle_sum, weighted


@njit(cache=True)
def connectivity(faces, n_vertices, boundary, non_manifold):
    """The edge adjacency and the vertex → corners incidence from one counting sort of the corners
    by vertex: (neighbours, neighbour edges, consistent, boundary vertices, ptr (V + 1,), corners
    (3F,) ascending per vertex: ``np.argsort(faces.ravel(), kind="stable")``).

    The edges of lower vertex v start or end at v's corners: each vertex's few are sorted by
    (higher vertex, edge) there, which is the order of :func:`pair_argsort` among them."""
    n_f = faces.shape[0]
    n = 3 * n_f
    ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    for f in range(n_f):
        for j in range(3):
            ptr[faces[f, j] + 1] += 1
    for v in range(n_vertices):
        ptr[v + 1] += ptr[v]
    # The corners by vertex, each with the next and the previous corner's vertex: the faces are
    # read once in order here, not once per corner in the vertices' (random) order below.
    fill = ptr[:-1].copy()
    corners = np.empty(n, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    prv = np.empty(n, dtype=np.int64)
    for f in range(n_f):
        for j in range(3):
            v = faces[f, j]
            q = fill[v]
            corners[q], nxt[q], prv[q] = 3 * f + j, faces[f, (j + 1) % 3], faces[f, (j + 2) % 3]
            fill[v] = q + 1
    neighbours = np.full(n, boundary, dtype=np.int64)
    neighbour_edge = np.full(n, -1, dtype=np.int64)
    consistent = np.ones(n, dtype=np.bool_)
    boundary_vertex = np.zeros(n_vertices, dtype=np.bool_)
    most = 0
    for v in range(n_vertices):
        most = max(most, ptr[v + 1] - ptr[v])
    edge = np.empty(2 * most, dtype=np.int64)
    other = np.empty(2 * most, dtype=np.int64)
    starts = np.empty(2 * most, dtype=np.bool_)  # whether the edge starts at v (else at other)
    for v in range(n_vertices):
        m = 0
        for q in range(ptr[v], ptr[v + 1]):
            c = corners[q]
            if nxt[q] >= v:  # the edge starting here (once, also when it ends at v too)
                edge[m], other[m], starts[m] = c, nxt[q], True
                m += 1
            if prv[q] > v:  # the edge ending here
                edge[m], other[m], starts[m] = c - c % 3 + (c + 2) % 3, prv[q], False
                m += 1
        if m > 24:
            key = other[:m] * np.int64(2 * n) + 2 * edge[:m] + starts[:m]  # unique: a plain sort
            key = np.sort(key)
            for s in range(m):
                other[s], edge[s], starts[s] = key[s] // (2 * n), (key[s] % (2 * n)) // 2, key[s] % 2 == 1
        else:
            for s in range(1, m):  # insertion sort by (other, edge)
                e, o, st = edge[s], other[s], starts[s]
                t = s
                while t > 0 and (other[t - 1] > o or (other[t - 1] == o and edge[t - 1] > e)):
                    edge[t], other[t], starts[t] = edge[t - 1], other[t - 1], starts[t - 1]
                    t -= 1
                edge[t], other[t], starts[t] = e, o, st
        q = 0
        while q < m:
            r = q + 1
            while r < m and other[r] == other[q]:
                r += 1
            if r - q == 2:
                ea, eb = edge[q], edge[q + 1]
                neighbours[ea], neighbours[eb] = eb // 3, ea // 3
                neighbour_edge[ea], neighbour_edge[eb] = eb % 3, ea % 3
                if starts[q] == starts[q + 1]:  # both start at the same vertex
                    consistent[ea] = consistent[eb] = False
            else:
                if r - q > 2:
                    for s in range(q, r):
                        neighbours[edge[s]] = non_manifold
                boundary_vertex[v] = True
                boundary_vertex[other[q]] = True
            q = r
    return (neighbours.reshape(n_f, 3), neighbour_edge.reshape(n_f, 3), consistent.reshape(n_f, 3),
            boundary_vertex, ptr, corners)


@njit(cache=True, error_model="numpy")
def closest_on_triangle(V, tri, p, out):
    """The closest point ``out`` (3,) to p on triangle ``tri`` of V, and its distance: the
    operations of :func:`tapeplan.geometry.mesh.closest_points_on_triangles` and the norm after
    it in their order, to the bit (np.einsum adds a row's three products as (x + z) + y)."""
    a, b, c = V[tri[0]], V[tri[1]], V[tri[2]]
    ab, ac, ap = b - a, c - a, p - a
    bp, cp = p - b, p - c
    d1 = (ab[0] * ap[0] + ab[2] * ap[2]) + ab[1] * ap[1]
    d2 = (ac[0] * ap[0] + ac[2] * ap[2]) + ac[1] * ap[1]
    d3 = (ab[0] * bp[0] + ab[2] * bp[2]) + ab[1] * bp[1]
    d4 = (ac[0] * bp[0] + ac[2] * bp[2]) + ac[1] * bp[1]
    d5 = (ab[0] * cp[0] + ab[2] * cp[2]) + ab[1] * cp[1]
    d6 = (ac[0] * cp[0] + ac[2] * cp[2]) + ac[1] * cp[1]
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = 1.0 / (va + vb + vc)  # IEEE (error_model="numpy"): ±inf on a degenerate triangle, as numpy's
    v_in, w_in = vb * denom, vc * denom
    for i in range(3):
        out[i] = a[i] + ab[i] * v_in + ac[i] * w_in
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        for i in range(3):
            out[i] = a[i] + ab[i] * t
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        for i in range(3):
            out[i] = a[i] + ac[i] * t
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        for i in range(3):
            out[i] = b[i] + (c[i] - b[i]) * t
    if d1 <= 0.0 and d2 <= 0.0:
        out[:] = a
    if d3 >= 0.0 and d4 <= d3:
        out[:] = b
    if d6 >= 0.0 and d5 <= d6:
        out[:] = c
    r0, r1, r2 = out[0] - p[0], out[1] - p[1], out[2] - p[2]
    return math.sqrt((r0 * r0 + r1 * r1) + r2 * r2)


@njit(cache=True)
def _seen_add(table, g):
    """Add face g to the open-addressing set ``table`` (-1: empty; its size a power of 2, under
    half full): whether it was new."""
    mask = len(table) - 1
    h = (g * 0x9E3779B1) & mask
    while table[h] != -1:
        if table[h] == g:
            return False
        h = (h + 1) & mask
    table[h] = g
    return True


@njit(cache=True)
def _seen_grown(table):
    """The set ``table`` in one twice as large."""
    grown = np.full(2 * len(table), -1, dtype=np.int64)
    for g in table:
        if g != -1:
            _seen_add(grown, g)
    return grown


@njit(cache=True, error_model="numpy")
def closest_near(V, F, NB, p, hint, max_faces):
    """:meth:`tapeplan.geometry.mesh.SurfaceMesh.closest_point`'s local search from a hint face,
    compiled (the same walk outward, the same comparisons and bits): (face, point (3,), distance),
    face -1 where the search grew beyond ``max_faces``."""
    table = np.full(256, -1, dtype=np.int64)
    _seen_add(table, hint)
    n_seen = 1
    frontier = np.empty(1, dtype=np.int64)
    frontier[0] = hint
    n_front = 1
    best, best_d = -1, math.inf
    best_x = np.zeros(3)
    x = np.empty(3)
    dist = np.empty(16)
    while n_front > 0:
        if len(dist) < n_front:
            dist = np.empty(2 * n_front)
        i_min = 0
        for i in range(n_front):
            dist[i] = closest_on_triangle(V, F[frontier[i]], p, x)
        for i in range(n_front):  # np.argmin: the first NaN, else the first smallest
            if np.isnan(dist[i]):
                i_min = i
                break
            if dist[i] < dist[i_min]:
                i_min = i
        if dist[i_min] < best_d:
            best, best_d = frontier[i_min], dist[i_min]
            closest_on_triangle(V, F[best], p, best_x)
        grow_all = n_seen <= 1
        nxt = np.empty(3 * n_front, dtype=np.int64)
        n_next = 0
        for i in range(n_front):
            if not (grow_all or dist[i] <= best_d + 1e-9):
                continue
            for e in range(3):
                g = NB[frontier[i], e]
                if g >= 0 and _seen_add(table, g):
                    n_seen += 1
                    nxt[n_next] = g
                    n_next += 1
                    if 2 * n_seen >= len(table):
                        table = _seen_grown(table)
        if n_seen > max_faces:
            return -1, best_x, best_d
        frontier = nxt
        n_front = n_next
    return best, best_x, best_d


@njit(cache=True)
def deepest_vertices(vertices, centres, e2, radius, half, pair_point, pair_vertex, depth, best_vertex, lateral):
    """For pairs (contact point k, vertex i): the vertex reaching deepest into the roll of
    axis e2[k] through centres[k] (radius, half its length), per point — depth (R − the
    vertex's distance from the axis; −inf beyond the roll's ends), the vertex (the
    highest-numbered of equally deep ones) and its position along e2 — kept in ``depth``,
    ``best_vertex`` and ``lateral`` where deeper than what they hold.  The arithmetic of
    numpy's ``einsum``/``norm`` expressions in :func:`tapeplan.path.roll_reach.bridging_depths`,
    to the bit (a row's three products added as (x + z) + y in ``einsum``, in order in ``norm``)."""
    for q in range(len(pair_point)):
        k, i = pair_point[q], pair_vertex[q]
        vx, vy, vz = vertices[i, 0] - centres[k, 0], vertices[i, 1] - centres[k, 1], vertices[i, 2] - centres[k, 2]
        ax, ay, az = e2[k, 0], e2[k, 1], e2[k, 2]
        y = (vx * ax + vz * az) + vy * ay
        rx, ry, rz = vx - y * ax, vy - y * ay, vz - y * az
        d = radius - math.sqrt((rx * rx + ry * ry) + rz * rz)
        if abs(y) > half:
            d = -math.inf
        if d > depth[k] or (d == depth[k] and i > best_vertex[k]):
            depth[k], best_vertex[k], lateral[k] = d, i, y


@njit(cache=True)
def first_use_numbering(faces, n_vertices):
    """The vertices numbered in the order the faces first use them (unused ones last, in order):
    (label (V,) of each vertex, the faces in those labels, the vertex of each label).  The
    passes over the faces below read their corners' vertices at random in a numbering from a
    hash (the vertex merge's order); in this one, nearly in order (~5x as fast on 1.3M faces)."""
    label = np.full(n_vertices, -1, dtype=np.int64)
    relabelled = np.empty_like(faces)
    vertex = np.empty(n_vertices, dtype=np.int64)
    n = 0
    for f in range(faces.shape[0]):
        for j in range(3):
            v = faces[f, j]
            if label[v] < 0:
                label[v] = n
                vertex[n] = v
                n += 1
            relabelled[f, j] = label[v]
    for v in range(n_vertices):
        if label[v] < 0:
            label[v] = n
            vertex[n] = v
            n += 1
    return label, relabelled, vertex


@njit(cache=True)
def renumbered_incidence(ptr, corners, label):
    """The vertex → corners CSR (ptr, corners) of a numbering ``label`` (old → new) back in the
    old numbering: vertex v's row is row label[v] (its corners ascending, whatever the names)."""
    n_vertices = len(label)
    out_ptr = np.zeros(n_vertices + 1, dtype=np.int64)
    for v in range(n_vertices):
        out_ptr[v + 1] = out_ptr[v] + ptr[label[v] + 1] - ptr[label[v]]
    out = np.empty(len(corners), dtype=np.int64)
    for v in range(n_vertices):
        a, b = ptr[label[v]], ptr[label[v] + 1]
        out[out_ptr[v]:out_ptr[v] + b - a] = corners[a:b]
    return out_ptr, out

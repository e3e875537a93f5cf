"""Feature edges of a mesh: the creases the smooth surface model keeps sharp (issue 13, point 1).

CAD tessellations are planes of two triangles or of fans round holes, cylinders of rim-to-rim
slivers, creases between faces.  Vertex normals averaged across a crease bend the long faces
beside it into a surface the part does not have (a box's top face 10 mm off its plane, a CAD
cylinder's side 13 mm).  The smooth model therefore splits every vertex's fan into *wedges*,
the faces round it between feature edges (:func:`corner_wedges`), fits one normal per wedge
and gives it to the wedge's face corners (:mod:`tapeplan.geometry.smooth_surface`).  An edge
is a feature edge when

1. its dihedral θ exceeds FEATURE_DIHEDRAL_RAD = 30° (:func:`feature_edges`).  A curved CAD
   face is tessellated with at most OpenCASCADE's default angular deflection, 0.5 rad = 28.6°,
   between neighbouring facets (the STEP reader uses it), so it stays smooth; an edge sharper
   than that is an edge of the part.  The limit lies above the shipped cell's crease limit
   (23.3°, :mod:`tapeplan.geometry.creases`): a feature edge stops a path on its own, at the
   edge itself and with its dihedral, as on the flat model; an edge of 23.3°–30° is rounded,
   and its turn counts over the faces beside it (it stops the path where they are narrower
   than the crease window, as a tessellated small fillet does);
2. it borders a face the fit leaves unfit (a corner normal turned more than 30° from the face's
   own, or the patch more than FEATURE_LIFT_MM off the triangle): that face keeps its plane
   (:func:`tapeplan.geometry.smooth_surface.smooth_corner_normals`);
3. it borders a plane region that bulges: coplanar faces whose patches lift more than
   FEATURE_PLANE_LIFT_MM and more than FEATURE_PLANE_LIFT_RATIO times the faces they meet
   (:func:`bulging_planes`; a plane meeting a fillet or a boss at a small angle).

Boundary and non-manifold edges end a wedge too.  Units: mm, rad.
"""

from __future__ import annotations

import math

import numpy as np

from tapeplan.geometry.mesh import SurfaceMesh, cross3

#: Rule 1: an edge whose dihedral exceeds this (rad) is a feature edge (module docstring).
FEATURE_DIHEDRAL_RAD = math.radians(30.0)
#: Rule 3: faces within this (rad) of each other across an edge are coplanar; a region of them
#: lifting more than FEATURE_PLANE_LIFT_MM and more than FEATURE_PLANE_LIFT_RATIO times the
#: faces it meets is kept flat.
FEATURE_COPLANAR_RAD = 1e-4
FEATURE_PLANE_LIFT_MM = 0.025
FEATURE_PLANE_LIFT_RATIO = 2.0


def edge_dihedrals(mesh: SurfaceMesh) -> np.ndarray:
    """(F, 3) angle (rad) between the normals of face f and of the face across its edge i
    (edge i runs from corner i to corner i + 1); NaN where there is no single neighbour."""
    g = mesh.neighbors
    nf = mesh.face_normals[:, None, :]
    ng = mesh.face_normals[np.where(g >= 0, g, 0)]
    angle = np.arctan2(np.linalg.norm(cross3(nf, ng), axis=2), np.einsum("fik,fik->fi", nf.repeat(3, 1), ng))
    return np.where(g >= 0, angle, np.nan)


def feature_edges(mesh: SurfaceMesh, dihedral: np.ndarray | None = None) -> np.ndarray:
    """(F, 3) bool: edge i of face f turns by more than FEATURE_DIHEDRAL_RAD (rule 1; ``dihedral``:
    :func:`edge_dihedrals`, if already known).  Marked in both its faces; boundary and
    non-manifold edges are not marked (they separate the corners anyway)."""
    with np.errstate(invalid="ignore"):
        return (edge_dihedrals(mesh) if dihedral is None else dihedral) > FEATURE_DIHEDRAL_RAD


def plane_regions(mesh: SurfaceMesh, dihedral: np.ndarray | None = None) -> np.ndarray:
    """(F,) label of each face's plane region: faces joined through edges whose dihedral is at
    most FEATURE_COPLANAR_RAD (a CAD plane's fan, a prism facet's strip; a face of a curved
    tessellation is a region of its own)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    with np.errstate(invalid="ignore"):
        f, e = np.nonzero((edge_dihedrals(mesh) if dihedral is None else dihedral) <= FEATURE_COPLANAR_RAD)
    n_f = mesh.n_faces
    graph = sp.csr_matrix((np.ones(len(f)), (f, mesh.neighbors[f, e])), shape=(n_f, n_f))
    return connected_components(graph, directed=False)[1]


def corner_wedges(mesh: SurfaceMesh, feature: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wedges of every vertex's fan: the faces around it between feature edges.

    Two faces at vertex v are in one wedge when they are joined, around v, through edges
    at v that are neither feature, boundary nor non-manifold edges.  Returns (wedge (F, 3):
    the wedge of each face corner, wedge_vertex (W,): the vertex of each wedge).  A vertex's
    first wedge (the one holding its lowest corner) has the vertex's own index, its others
    get the indices from V on, in order: where every vertex has one wedge (no feature edges,
    no non-manifold fans) wedge == faces, and the fit is the feature-blind one.
    """
    from tapeplan.geometry.mesh_sorts import lowest_of_component

    faces = mesh.faces
    n_f, n_v = len(faces), len(mesh.vertices)
    f, e = np.nonzero((mesh.neighbors >= 0) & ~feature)
    g, k = mesh.neighbors[f, e], mesh.neighbor_edge[f, e]
    a, b = faces[f, e], faces[f, (e + 1) % 3]
    # the corners of the edge's two vertices in g (k or k + 1, whichever holds the vertex)
    ga = np.where(faces[g, k] == a, k, (k + 1) % 3)
    gb = np.where(faces[g, k] == b, k, (k + 1) % 3)
    src = np.concatenate((3 * f + e, 3 * f + (e + 1) % 3))
    dst = np.concatenate((3 * g + ga, 3 * g + gb))
    # the wedges are the connected components of this graph of corners, each known by its lowest corner
    lowest = lowest_of_component(3 * n_f, src.astype(np.int64), dst.astype(np.int64))
    is_first = lowest == np.arange(3 * n_f)
    label = (np.cumsum(is_first) - 1)[lowest]
    corner_vertex = faces.ravel()
    first = np.flatnonzero(is_first)  # each wedge's lowest corner
    vertex = corner_vertex[first]
    order = np.lexsort((first, vertex))
    # rank of each wedge among its vertex's wedges (0 for the first)
    sorted_vertex = vertex[order]
    starts = np.flatnonzero(np.r_[True, sorted_vertex[1:] != sorted_vertex[:-1]])
    rank = np.arange(len(order)) - np.repeat(starts, np.diff(np.r_[starts, len(order)]))
    index = np.empty(len(order), dtype=np.int64)
    extra = rank > 0
    index[order[~extra]] = sorted_vertex[~extra]
    index[order[extra]] = n_v + np.arange(int(extra.sum()))
    wedge_vertex = np.concatenate((np.arange(n_v), sorted_vertex[extra]))
    return index[label].reshape(n_f, 3), wedge_vertex


def bulging_planes(mesh: SurfaceMesh, region: np.ndarray, lift: np.ndarray, feature: np.ndarray) -> np.ndarray:
    """(F, 3) bool: the edges round plane regions that bulge (rule 3), not yet features.

    A region of two or more coplanar faces (:func:`plane_regions`) bulges when its patches lift
    more than FEATURE_PLANE_LIFT_MM off the plane and more than FEATURE_PLANE_LIFT_RATIO times
    the largest lift of the faces it meets across its other edges (``lift``: (F,) mm).  A
    tessellated curved surface lifts its faces about equally (a prism's facet strips by the
    same sagitta); a plane whose corners took the tilt of a curved face it meets at a small
    angle (a fillet's end, the wall of featuretype.STL beside a 5° edge: 0.31 mm) bulges alone.
    """
    n_f = mesh.n_faces
    size = np.bincount(region, minlength=n_f)
    has = mesh.neighbors >= 0
    g = np.where(has, mesh.neighbors, 0)
    rim = has & ~feature & (region[g] != region[:, None])  # edges out of the region
    f, e = np.nonzero(rim)
    region_lift = _largest_per(region, lift, n_f)
    met = _largest_per(region[f], lift[g[f, e]], n_f)
    bulges = (size >= 2) & (region_lift > FEATURE_PLANE_LIFT_MM) & (region_lift > FEATURE_PLANE_LIFT_RATIO * met)
    return rim & bulges[region][:, None]


def _largest_per(label: np.ndarray, value: np.ndarray, n: int) -> np.ndarray:
    """(n,) the largest non-negative ``value`` of each label (0 for a label without any)."""
    out = np.zeros(n)
    if len(label):
        from tapeplan.geometry.mesh_sorts import stable_argsort_small

        order = stable_argsort_small(label, n)  # = np.argsort(label, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(label[order]) != 0])
        out[label[order][starts]] = np.maximum.reduceat(value[order], starts)
    return out

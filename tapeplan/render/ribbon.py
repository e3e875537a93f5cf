"""The tape drawn as a ribbon on the part: its cross-sections, triangles and edge lines (mm).

Cross-sections every 1 mm along the path (the rows of frames.csv), each the geodesic of the
tape's width across the path, perpendicular to it on the surface (b = e3 × π′, as the tape's
edges are), traced on the part like the tape edges of :mod:`tapeplan.path.strain` and
lifted off the surface by :func:`ribbon_lift_mm` so that a viewer draws it in front of the part.
"""

from __future__ import annotations

import numpy as np
import trimesh

from tapeplan.errors import InputError
from tapeplan.geometry.mapping import sample_positions
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.path.controller_path import ControllerPath, parallel_contact_frame, path_quantities
from tapeplan.path.stage import ROW_SPACING_MM
from tapeplan.path.strain import edge_columns, edge_direction
from tapeplan.render.scene import COLOURS, Node

#: How far the tape ribbon and its edge lines float above the part (mm), the least of it:
#: enough for a viewer's depth buffer on parts up to 500 mm, well below anything that matters.
RIBBON_OFFSET_MM = 0.05
#: The lift grows with the part: this fraction of its bounding-box diagonal.  A viewer's
#: 24-bit depth buffer with the near plane at ~1/100 of the scene and the camera ~2 sizes
#: away resolves about 2.4e-5 of the size at the part: 1e-4 is four times that.
RIBBON_LIFT_FRACTION = 1e-4
#: ... and stays below this (mm): a ribbon visibly off the part would misdraw the tape.
RIBBON_MAX_LIFT_MM = 0.5
#: Cross-section points on each side of the centre line: 4 give 2.5 mm chords on a
#: 20 mm tape, which sag 2.5²/(8R) ≈ 0.01 mm below a part of radius R = 70 mm.
RIBBON_HALF_COLUMNS = 4
#: Cross-sections closer than this along the path (mm) are drawn once.
MIN_ROW_SPACING_MM = 1e-3


def frames_of_path(cpath: ControllerPath) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x (mm), the parallel contact frame and φ (rad) every 1 mm of a controller path, as
    frames.csv has them."""
    s = sample_positions(cpath.length_mm, ROW_SPACING_MM)
    frame = parallel_contact_frame(cpath, s)
    return cpath.position(s), frame, path_quantities(cpath, s, frame).phi


def ribbon_lift_mm(vertices: np.ndarray) -> float:
    """The ribbon's lift off the part (mm): ``RIBBON_LIFT_FRACTION`` of the part's bounding-box
    diagonal, at least ``RIBBON_OFFSET_MM`` and at most ``RIBBON_MAX_LIFT_MM``."""
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(vertices, dtype=float), axis=0)))
    return float(np.clip(RIBBON_LIFT_FRACTION * diagonal, RIBBON_OFFSET_MM, RIBBON_MAX_LIFT_MM))


def path_faces(mesh, x: np.ndarray) -> np.ndarray:
    """The face under each centre point (n,): exact for the first, then each searched from the
    one before (the points are 1 mm apart), which keeps the traces' start searches local.

    (The face with the nearest centre is no hint on a CAD part: under a point of a flat top
    made of two big triangles it may be the bottom face's, and the local search from there
    stays on the bottom — the ribbon was drawn on the underside.)"""
    faces = np.empty(len(x), dtype=np.int64)
    hint = None
    for k, p in enumerate(x):
        hint = mesh.closest_point(p, hint)[0]
        faces[k] = hint
    return faces


def cross_sections(surface: SurfaceModel, x: np.ndarray, e2: np.ndarray, width_mm: float,
                   half_columns: int = RIBBON_HALF_COLUMNS) -> np.ndarray:
    """Tape cross-sections on the part (n, 2·half_columns + 1, 3), mm.

    Column j lies (half_columns − j)/half_columns · w/2 along the surface from the centre
    line in the +e2 direction: column 0 is the left edge (+e2), the middle one the centre
    line, the last the right edge (−e2).  NaN where a trace left the part.
    """
    hints = path_faces(surface.mesh, x)
    n = half_columns
    grid = np.empty((len(x), 2 * n + 1, 3))
    grid[:, n] = x
    # one trace per row and side, sampled at every column (the design model's traces are most
    # of a view's time; bench/bench_view.py)
    left, right = edge_columns(surface, x, e2, 0.5 * width_mm * np.arange(1, n + 1) / n, hints)
    grid[:, n - 1::-1], grid[:, n + 1:] = left, right
    return grid


def grid_normals(grid: np.ndarray, e3: np.ndarray) -> np.ndarray:
    """Unit normals (n, c, 3) of a ribbon grid (rows along, columns across), on e3's side.

    From the grid itself (central differences): the traces give points only, and the
    normal only moves the ribbon by the offset, so its small error does not matter.
    """
    along = np.gradient(grid, axis=0)
    across = np.gradient(grid, axis=1)
    nrm = np.cross(along, across)
    with np.errstate(invalid="ignore", divide="ignore"):  # NaN next to a trace off the part: dropped later
        nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    flip = np.einsum("ijk,ik->ij", nrm, e3) < 0
    nrm[flip] *= -1
    return nrm


def ribbon_mesh(grid: np.ndarray, normals: np.ndarray, offset_mm: float = RIBBON_OFFSET_MM):
    """Triangles of a ribbon grid lifted ``offset_mm`` along the normals.

    Returns vertices (m·c, 3), faces (counter-clockwise seen from the normal's side) and
    the kept row indices: rows with a NaN (a trace left the part) are dropped and
    not bridged.
    """
    c = grid.shape[1]
    ok = np.all(np.isfinite(grid) & np.isfinite(normals), axis=(1, 2))
    keep = np.flatnonzero(ok)
    vertices = (grid[keep] + offset_mm * normals[keep]).reshape(-1, 3)
    pairs = np.flatnonzero(np.diff(keep) == 1)  # consecutive kept rows i, i+1 (in kept numbering)
    j = np.arange(c - 1)
    a = (pairs[:, None] * c + j[None, :]).ravel()
    b, d, e = a + 1, a + c, a + c + 1
    # Columns run +e2 → −e2 and rows along e1: (a, b, d) has normal (−e2) × e1 = e3.
    faces = np.concatenate((np.column_stack((a, b, d)), np.column_stack((b, e, d))))
    return vertices, faces.astype(np.int64), keep


def edge_lines(rows: np.ndarray, columns: int) -> list[np.ndarray]:
    """Index polylines of the ribbon's two outer columns, split where rows were dropped."""
    runs = np.split(np.arange(len(rows)), np.flatnonzero(np.diff(rows) != 1) + 1)
    lines = []
    for col in (0, columns - 1):
        lines += [r * columns + col for r in runs if len(r) >= 2]
    return lines


def known_columns(grid: np.ndarray) -> np.ndarray:
    """The contiguous columns of a ribbon grid (n, c, 3) round the middle one (the centre line)
    that are finite in every row; the middle one alone if a neighbour is unknown somewhere."""
    ok = np.all(np.isfinite(grid), axis=(0, 2))
    mid = grid.shape[1] // 2
    lo, hi = mid, mid
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < grid.shape[1] - 1 and ok[hi + 1]:
        hi += 1
    return grid[:, lo:hi + 1]


def tape_nodes(surface: SurfaceModel, rows: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]],
               width_mm: float, transform: np.ndarray) -> list[Node]:
    """Ribbon and edge-line nodes of each tape part (``rows``: name suffix, x, frame, φ)."""
    nodes = []
    lift = ribbon_lift_mm(surface.mesh.vertices)
    for k, (suffix, x, frame, phi) in enumerate(rows):
        # frames.csv ends with p = L after ⌊L⌋, which may be a hair apart: one cross-section there
        distinct = np.concatenate(([True], np.linalg.norm(np.diff(x, axis=0), axis=1) > MIN_ROW_SPACING_MM))
        x, frame, phi = x[distinct], frame[distinct], phi[distinct]
        # cross-sections perpendicular to the path, b = e3 × π′, where the strain's tape edges
        # are; along e2 the split parts' ends would not meet (e2 turns by φ)
        across = edge_direction(frame, phi)
        grid = cross_sections(surface, x, across, width_mm)
        normals = grid_normals(grid, frame[:, 2])
        vertices, faces, keep = ribbon_mesh(grid, normals, lift)
        if len(faces) == 0:
            # One edge off the part all along (a tape beside a plate's rim): draw the part of the
            # tape that lies on it, the columns known in every row round the centre line.
            grid = known_columns(grid)
            if grid.shape[1] >= 2:
                vertices, faces, keep = ribbon_mesh(grid, grid_normals(grid, frame[:, 2]))
        if len(faces) == 0:
            raise InputError(f"the tape{suffix} leaves the part across its whole length; is it the right mesh?")
        ribbon = trimesh.Trimesh(vertices, faces, process=False)
        ribbon.visual.face_colors = COLOURS["tape_alt" if k % 2 else "tape"]
        columns = grid.shape[1]
        ribbon.metadata.update(kind="tape ribbon", width_mm=float(width_mm), columns=int(columns),
                               offset_mm=lift, rows_dropped=int(len(grid) - len(keep)))
        lines = edge_lines(keep, columns)
        edges = trimesh.path.Path3D(entities=[trimesh.path.entities.Line(ix) for ix in lines],
                                    vertices=vertices, colors=np.tile(COLOURS["tape_edges"], (len(lines), 1)))
        edges.metadata.update(kind="tape edges", width_mm=float(width_mm))
        nodes += [Node(f"tape{suffix}", "tape", ribbon, transform),
                  Node(f"tape_edges{suffix}", "tape_edges", edges, transform)]
    return nodes


"""The picture of ``tapeplan view``: a small software renderer on matplotlib (Agg: no screen, no OpenGL).

A painter's algorithm: every triangle of the scene's nodes (:mod:`tapeplan.render.scene`)
projected orthographically here, back faces culled, Lambert shading, sorted far to near and
drawn as one 2D PolyCollection.  (mplot3d's Poly3DCollection sorts the same way but cannot be
told that the tape lies *on* the part: the part's coarse triangles then cover the fine ribbon
in speckles.)  Two rules put the tape on top of the faces it lies on:
- the part's faces under the tape (:func:`faces_under`) sort by their far corner, not their
  centre: the tape on such a face is nearer than that corner whatever the face's size (a
  CAD part's flat top of two 300 mm triangles has its centre up to 150 mm nearer than the
  tape on it, which hid the tape in shreds);
- the tape counts ``PNG_TAPE_BIAS_MM`` nearer in the sort, for the small faces beside its
  triangles; it only decides against what lies within that depth, i.e. the part under it.
Lengths in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from tapeplan.render.scene import COLOURS, Node

#: The picture draws at most this many triangles of the part (it decimates above).
PNG_PART_FACES = 30000
#: Part triangles of a worse shape (4√3·area / Σ edge², 1 for an equilateral one) are left out of the picture.
PNG_MIN_QUALITY = 0.05
#: The picture splits the cell's primitives into triangles no longer than this (mm).
PNG_MAX_EDGE_MM = 25.0
#: Default picture size, pixels (width, height).
PNG_SIZE_PX = (1600, 900)


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A coarser copy of a mesh with about ``max_faces`` faces (mm), for the picture only.

    trimesh's quadric decimation if its backend (fast_simplification) is installed, else
    vertex clustering on a grid: the corners in one cell merge and collapsed faces go,
    so the surface stays closed (subsampling faces would leave holes).
    """
    if len(faces) <= max_faces:
        return vertices, faces
    try:
        m = trimesh.Trimesh(vertices, faces, process=False).simplify_quadric_decimation(face_count=max_faces)
        return np.asarray(m.vertices), np.asarray(m.faces)
    except (ImportError, ValueError, TypeError):
        pass
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    cell = np.sqrt(np.linalg.norm(normal, axis=1).sum() / max_faces)  # ≈ two triangles per grid square
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    merged = (np.stack([np.bincount(inverse, weights=vertices[:, i]) for i in range(3)], axis=1)
              / np.bincount(inverse)[:, None])
    f = inverse[faces]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f, normal = f[ok], normal[ok]
    # merging can turn a face over: keep each facing like the face it came from
    t = merged[f]
    over = np.einsum("ij,ij->i", np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), normal) < 0
    f[over] = f[over][:, ::-1]
    first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)[1]  # one of each duplicate
    return merged, f[np.sort(first)]


def view_direction(elev_deg: float, azim_deg: float) -> np.ndarray:
    """Unit vector from the scene towards a camera at elevation/azimuth (degrees, like matplotlib's)."""
    e, a = np.radians(elev_deg), np.radians(azim_deg)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def camera_basis(direction: np.ndarray) -> np.ndarray:
    """Rows right, up, towards-the-camera (3×3) of an orthographic camera, z up on screen."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    right = np.cross(up, d)
    right /= np.linalg.norm(right)
    return np.stack((right, np.cross(d, right), d))


#: The overview camera (elevation, azimuth; degrees).
OVERVIEW_VIEW = (28.0, -60.0)
#: The close-up looks at the tape this far (rad) off its mean normal, towards the overview camera.
CLOSE_UP_TILT = np.radians(50.0)
#: In the picture's depth sort the tape counts this much nearer to the camera (mm):
#: whole triangles are sorted (painter's algorithm), and the part's coarse triangles
#: under the fine ribbon would otherwise cover it in places; the edges a bit more.
PNG_TAPE_BIAS_MM = 3.0
#: The mount frame's axes count this much nearer (mm): over everything in the picture.
PNG_MOUNT_BIAS_MM = 1e9
#: Width of the tape's edge lines in the picture, points.
PNG_EDGE_PT = 1.2


def lambert(normals: np.ndarray, colours: np.ndarray, light: np.ndarray, ambient: float = 0.35) -> np.ndarray:
    """Face colours (n, 4, 0…1) shaded ambient + (1 − ambient)·max(0, n·l)."""
    shade = ambient + (1.0 - ambient) * np.clip(normals @ light, 0.0, 1.0)
    out = colours.copy()
    out[:, :3] *= shade[:, None]
    return out


@dataclass(frozen=True)
class Soup:
    """A node's triangles for the picture, in the scene frame (mm)."""

    kind: str
    tris: np.ndarray     # (n, 3, 3) triangles, or (n, 2, 3) line segments
    normals: np.ndarray  # (n, 3) unit
    colours: np.ndarray  # (n, 4) RGBA 0…1
    bias_mm: float = 0.0  # counts this much nearer in the depth sort
    grid: np.ndarray | None = None  # a ribbon's vertices (rows, columns, 3), for its edge lines
    edge_rows: np.ndarray | None = None  # rows i whose quad to row i + 1 exists
    under_tape: np.ndarray | None = None  # (n,) bool: a part's faces the tape lies on (sorted by their far corner)


#: A part's face counts as under the tape when a ribbon vertex or triangle centre lies
#: within this of its plane (mm) and of the face itself: the ribbon's lift
#: (``ribbon.RIBBON_MAX_LIFT_MM`` at most) and the decimated picture mesh's deviation.
PNG_UNDER_TAPE_MM = 1.0


def faces_under(tris: np.ndarray, normals: np.ndarray, points: np.ndarray,
                tolerance_mm: float = PNG_UNDER_TAPE_MM) -> np.ndarray:
    """(n,) bool: the triangles ``tris`` (n, 3, 3) that one of ``points`` (the tape's, mm)
    lies on — within ``tolerance_mm`` of the triangle's plane and of its bounding sphere
    about the centroid (unit ``normals``)."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(tris), dtype=bool)
    if len(tris) == 0 or len(points) == 0:
        return out
    centre = tris.mean(axis=1)
    radius = np.linalg.norm(tris - centre[:, None], axis=2).max(axis=1) + tolerance_mm
    tree = cKDTree(points)
    near = tree.query_ball_point(centre, radius, return_length=True) > 0
    for k in np.flatnonzero(near):
        idx = tree.query_ball_point(centre[k], radius[k])
        out[k] = np.abs((points[idx] - tris[k, 0]) @ normals[k]).min() <= tolerance_mm
    return out


def png_soups(nodes: list[Node], part_faces: int | None = PNG_PART_FACES) -> list[Soup]:
    """The mesh nodes as triangle soups in the scene frame: the part decimated to about
    ``part_faces`` (None: as it is), its faces under the tape marked (:func:`faces_under`),
    the ribbons with their grids (for ``edge_segments``)."""
    soups = []
    for n in nodes:
        g = n.geometry
        if not isinstance(g, trimesh.Trimesh):
            continue
        v, f = np.asarray(g.vertices), np.asarray(g.faces)
        if n.kind == "part":
            if part_faces is not None:
                v, f = decimate(v, f, part_faces)
        elif n.kind not in ("tape", "mount"):
            # long thin triangles (a cylinder's sides) sort badly where bodies overlap
            v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=PNG_MAX_EDGE_MM)
        v = trimesh.transform_points(v, n.transform)
        t = v[f]
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        if n.kind == "part":
            # slivers have no reliable normal (they would show as dark scratches) and cover
            # next to nothing: the seams of their neighbours close the gap
            edges2 = np.sum((t - np.roll(t, 1, axis=1)) ** 2, axis=(1, 2))
            fat = 2 * np.sqrt(3) * np.linalg.norm(nrm, axis=1) > PNG_MIN_QUALITY * edges2
            t, nrm = t[fat], nrm[fat]
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        rgba = np.asarray(g.visual.face_colors, dtype=float)
        # a node has one colour, but the mount frame's axes: red, green, blue (not subdivided)
        colours = rgba / 255.0 if n.kind == "mount" else np.tile(rgba[0] / 255.0, (len(t), 1))
        if n.kind == "tape":
            c = int(g.metadata["columns"])
            edge_rows = np.unique(f[f[:, 0] % c == 0, 0] // c)  # the (a, b, d) faces at column 0
            soups.append(Soup(n.kind, t, nrm, colours, PNG_TAPE_BIAS_MM, v.reshape(-1, c, 3), edge_rows))
        elif n.kind == "mount":
            # the mount frame is a marker: drawn over everything, as if seen through the part
            soups.append(Soup(n.kind, t, nrm, colours, PNG_MOUNT_BIAS_MM))
        else:
            soups.append(Soup(n.kind, t, nrm, colours))
    tape = [s.tris for s in soups if s.kind == "tape"]
    if tape:
        points = np.concatenate([np.concatenate((t.reshape(-1, 3), t.mean(axis=1))) for t in tape])
        soups = [replace(s, under_tape=faces_under(s.tris, s.normals, points)) if s.kind == "part" else s
                 for s in soups]
    return soups


def edge_segments(soup: Soup) -> Soup:
    """The ribbon's two edges as line segments (n, 2, 3), with the ribbon's side as their normals.

    Drawn in the same depth-sorted collection as the triangles, so that what lies in
    front of the tape hides them too.
    """
    g, i = soup.grid, soup.edge_rows
    segs, nrms = [], []
    for j0, j1 in ((0, 1), (-2, -1)):
        # the ribbon's side, as ribbon_mesh winds it: (column j+1 − j) × (row i+1 − i)
        side = np.cross(g[i, j1] - g[i, j0], g[i + 1, j0] - g[i, j0])
        side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-300)
        outer = 0 if j0 == 0 else -1
        segs.append(np.stack((g[i, outer], g[i + 1, outer]), axis=1))
        nrms.append(side)
    segs = np.concatenate(segs)
    rgba = np.asarray(COLOURS["tape_edges"], dtype=float) / 255.0
    return Soup("tape_edges", segs, np.concatenate(nrms), np.tile(rgba, (len(segs), 1)), bias_mm=soup.bias_mm + 0.5)


def panel_frame(soups: list[Soup], basis: np.ndarray, panel_px: tuple[float, float],
                frame_kinds: set[str] | None = None, margin: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """The panel's frame in camera coordinates (mm): its middle (3,) and its half width and
    height (2,), fitting the soups of ``frame_kinds`` (all if None) with ``margin`` (a fraction
    of the size) on each side at an equal scale of ``panel_px`` (width, height in pixels)."""
    pts = np.concatenate([s.tris.reshape(-1, 3) for s in soups
                          if frame_kinds is None or s.kind in frame_kinds]) @ basis.T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mm_per_px = max((hi[0] - lo[0]) / panel_px[0], (hi[1] - lo[1]) / panel_px[1], 1e-6) * (1 + 2 * margin)
    return 0.5 * (lo + hi), 0.5 * mm_per_px * np.asarray(panel_px, dtype=float)


def in_frame(proj: np.ndarray, mid: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(n,) bool: the projected polygons (n, k, ≥2) whose bounding box meets the frame."""
    return (np.all(proj[:, :, :2].max(axis=1) >= mid[:2] - half, axis=1)
            & np.all(proj[:, :, :2].min(axis=1) <= mid[:2] + half, axis=1))


def segment_quads(segments: np.ndarray, half_width: float) -> np.ndarray:
    """Screen line segments (n, 2, 2) as two triangles each (2n, 3, 2), ``half_width`` to each side
    (the same units): drawn among the triangles with their edge width, so that the whole picture
    is one collection of triangles of one line width (matplotlib then makes each path from one
    template and broadcasts one width, not one dash pattern per polygon)."""
    p, q = segments[:, 0], segments[:, 1]
    d = q - p
    n = np.column_stack((-d[:, 1], d[:, 0])) / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    off = half_width * n
    first = np.stack((p + off, q + off, q - off), axis=1)
    second = np.stack((p + off, q - off, p - off), axis=1)
    return np.stack((first, second), axis=1).reshape(-1, 3, 2)


#: The width of every triangle's edge in the picture, points: drawn in the triangle's colour,
#: it closes the hairline seams between neighbours.
PNG_SEAM_PT = 0.3


def draw_panel(ax, soups: list[Soup], direction: np.ndarray, title: str, panel_px: tuple[float, float],
               frame_kinds: set[str] | None = None, margin: float = 0.03) -> None:
    """One panel: the soups' front faces projected orthographically along ``direction``,
    sorted far to near (depth + bias), Lambert-shaded, equal scale, as one PolyCollection of
    triangles (the tape's edges as thin quads, :func:`segment_quads`).

    The frame fits the soups of ``frame_kinds`` (all if None) with ``margin`` (a fraction
    of the size) on each side (:func:`panel_frame`); the rest is cut at it.  ``panel_px`` is
    the axes' width and height in pixels.
    """
    from matplotlib.collections import PolyCollection  # matplotlib only for a picture (not --no-png)

    basis = camera_basis(direction)
    view = basis[2]
    # the light comes from a little above and left of the camera
    light = view + 0.35 * basis[1] - 0.2 * basis[0]
    light /= np.linalg.norm(light)
    mid, half = panel_frame(soups, basis, panel_px, frame_kinds, margin)
    mm_per_pt = 2 * half[0] / panel_px[0] * ax.figure.dpi / 72.0
    soups = soups + [edge_segments(s) for s in soups if s.grid is not None]
    polys, depth, colours = [], [], []
    for s in soups:
        proj = s.tris @ basis.T
        # back faces are hidden anyway (fewer to sort, fewer sorting errors), so is what lies outside the frame
        keep = (s.normals @ view > 0) & in_frame(proj, mid, half)
        d = proj[keep, :, 2].mean(axis=1)
        if s.under_tape is not None:  # the tape on these faces is nearer than their far corner
            d = np.where(s.under_tape[keep], proj[keep, :, 2].min(axis=1), d)
        lit = s.colours[keep] if s.kind == "tape_edges" else lambert(s.normals[keep], s.colours[keep], light)
        if s.kind == "tape_edges":
            # a line PNG_EDGE_PT wide: a quad that wide less the seam drawn round it
            polys.append(segment_quads(proj[keep, :, :2], 0.5 * (PNG_EDGE_PT - PNG_SEAM_PT) * mm_per_pt))
            d, lit = np.repeat(d, 2), np.repeat(lit, 2, axis=0)
        else:
            polys.append(proj[keep, :, :2])
        depth.append(d + s.bias_mm)
        colours.append(lit)
    order = np.argsort(np.concatenate(depth), kind="stable")  # far (small depth) first
    polys, colours = np.concatenate(polys)[order], np.concatenate(colours)[order]
    if len(polys):
        ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=PNG_SEAM_PT),
                          autolim=False)
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])
    ax.set_axis_off()
    ax.set_title(title, fontsize=11)


def close_up_direction(soups: list[Soup], overview: np.ndarray) -> np.ndarray:
    """A camera facing the tape: its mean normal tilted ``CLOSE_UP_TILT`` towards ``overview``."""
    n = sum((s.normals.sum(axis=0) for s in soups if s.kind == "tape"), np.zeros(3))
    if np.linalg.norm(n) < 1e-9:
        return overview
    n /= np.linalg.norm(n)
    u = overview - (overview @ n) * n
    if np.linalg.norm(u) < 1e-6:
        return n
    return np.cos(CLOSE_UP_TILT) * n + np.sin(CLOSE_UP_TILT) * u / np.linalg.norm(u)


def part_in_frame(node: Node, direction: np.ndarray, mid: np.ndarray, half: np.ndarray) -> Node:
    """The part's node cut to the faces whose projection along ``direction`` meets the frame
    (``panel_frame``'s ``mid``, ``half``), in the scene frame: the close-up's part, undecimated
    where it is seen, without the faces the panel would cut away anyway."""
    g = node.geometry
    v = trimesh.transform_points(np.asarray(g.vertices), node.transform)
    proj = v[np.asarray(g.faces)] @ camera_basis(direction).T
    f = np.asarray(g.faces)[in_frame(proj, mid, half)]
    used, f = np.unique(f, return_inverse=True)
    cut = trimesh.Trimesh(v[used], f.reshape(-1, 3), process=False)
    cut.visual.face_colors = np.asarray(g.visual.face_colors)[0]
    return Node(node.name, node.kind, cut, np.eye(4))


def render_png(path: Path, nodes: list[Node], title: str, size_px=PNG_SIZE_PX, plan: bool = False) -> None:
    """The picture: part and tape (a manifest), or the cell at q_start and a close-up of
    the tape side (a plan), with matplotlib's Agg canvas (no screen, no OpenGL, no pyplot).

    Obstacles bigger than the rest of the cell (table, wall) are left out of the
    overview: they would fill it.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # only for a picture (not --no-png)
    from matplotlib.figure import Figure
    from PIL import Image  # matplotlib's own dependency

    if plan:
        # (before the soups: the table's and the wall's triangles split for the sort are many)
        sizes = [np.ptp(trimesh.transform_points(np.asarray(n.geometry.vertices), n.transform), axis=0).max()
                 if isinstance(n.geometry, trimesh.Trimesh) else 0.0 for n in nodes]
        extent = max(d for n, d in zip(nodes, sizes) if n.kind != "obstacle")
        nodes = [n for n, d in zip(nodes, sizes) if n.kind != "obstacle" or d <= extent]
    soups = png_soups(nodes)
    overview = view_direction(*OVERVIEW_VIEW)
    close = close_up_direction(soups, overview)
    near = [s for s in soups if s.kind in ("part", "tape", "roll", "sensor", "mount")]
    dpi = 100
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    if plan:
        half = (0.5 * size_px[0], 0.93 * size_px[1])
        draw_panel(fig.add_axes((0.0, 0.0, 0.5, 0.93)), soups, overview, f"{title}: the cell at q_start", half)
        # the close-up shows a part of the part only: its full mesh, cut at the frame first
        # (fewer faces to sort out), looks smoother
        others = [s for s in near if s.kind not in ("part", "tape")]
        tape = [s for s in near if s.kind == "tape"]
        margin = 0.12
        mid, frame_half = panel_frame(tape + [s for s in others if s.kind == "roll"], camera_basis(close), half,
                                      margin=margin)
        cut = [part_in_frame(n, close, mid, frame_half) if n.kind == "part" else n
               for n in nodes if n.kind in ("part", "tape")]
        draw_panel(fig.add_axes((0.5, 0.0, 0.5, 0.93)), png_soups(cut, None) + others, close,
                   "the tape side: part, tape and roll", half, frame_kinds={"tape", "roll"}, margin=margin)
    else:
        draw_panel(fig.add_axes((0.0, 0.0, 1.0, 0.93)), near, close, title, (size_px[0], 0.93 * size_px[1]))
    canvas.draw()
    # 256 colours (dithered: no bands on the smooth part) make the file ~3× smaller
    rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[:, :, :3])
    palette = rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    rgb.quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG).save(path, format="PNG", optimize=True)

"""``tapeplan view``: a 3D scene (GLB) and a picture (PNG) of a mapped tape or of a plan.

A map manifest ``NAME.path.json`` gives ``NAME.view.glb`` / ``NAME.view.png`` next to it: the part
and the tape in the part's frame O.  A plan directory ``NAME[.partK].plan/`` gives
``view.glb`` / ``view.png`` inside it (like ``sim.json``): the cell at the start pose
q_start in the robot base frame B — the part where the robot holds it, the roll, the
arm's links, the F/T sensor and the cell's obstacles.  Everything is in mm (glTF says
metres: a viewer shows the scene 1000× too large, the proportions are right).

The tape is drawn as a ribbon: cross-sections every 1 mm along the path (the rows of
frames.csv), each the geodesic of the tape's width across the path along e2 (the roll
axis) traced on the part like the tape edges of :mod:`tapeplan.strain`, lifted
``RIBBON_OFFSET_MM`` off the surface so that a viewer draws it in front of the part.

The picture is drawn with matplotlib (Agg: no screen, no OpenGL) by a small painter's
algorithm: every triangle projected orthographically here, back faces culled, Lambert
shading, sorted far to near and drawn as one 2D PolyCollection.  (mplot3d's
Poly3DCollection sorts the same way but cannot be told that the tape lies *on* the
part: the part's coarse triangles then cover the fine ribbon in speckles.  Here the
tape counts ``PNG_TAPE_BIAS_MM`` nearer in the sort, which only decides against what
lies within that depth, i.e. the part under it.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION, __version__
from tapeplan.errors import InputError
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.surface_models import DEFAULT_SURFACE, surface_model

#: How far the tape ribbon and its edge lines float above the part (mm): enough for a
#: viewer's depth buffer, well below anything that matters on the part.
RIBBON_OFFSET_MM = 0.05
#: Cross-section points on each side of the centre line: 4 give 2.5 mm chords on a
#: 20 mm tape, which sag 2.5²/(8R) ≈ 0.01 mm below a part of radius R = 70 mm.
RIBBON_HALF_COLUMNS = 4
#: Cross-sections closer than this along the path (mm) are drawn once.
MIN_ROW_SPACING_MM = 1e-3
#: Sections of the roll's and the links' cylinders in the scene.
CYLINDER_SECTIONS = 48
#: The picture draws at most this many triangles of the part (it decimates above).
PNG_PART_FACES = 30000
#: Part triangles of a worse shape (4√3·area / Σ edge², 1 for an equilateral one) are left out of the picture.
PNG_MIN_QUALITY = 0.05
#: The picture splits the cell's primitives into triangles no longer than this (mm).
PNG_MAX_EDGE_MM = 25.0
#: Default picture size, pixels (width, height).
PNG_SIZE_PX = (1600, 900)

#: RGBA colours per kind of node (uint8); they survive GLB as vertex colours.
COLOURS = {
    "part": (165, 165, 165, 255),
    "tape": (255, 140, 0, 255),
    "tape_alt": (255, 196, 64, 255),   # every other part of a split tape
    "tape_edges": (40, 40, 40, 255),
    "roll": (40, 110, 220, 255),
    "robot": (222, 222, 222, 255),
    "robot_accent": (255, 102, 0, 255),  # KUKA orange
    "sensor": (90, 90, 90, 255),
    "obstacle": (205, 195, 175, 255),
}
#: Links drawn orange (the rest light grey), so that neighbouring links stand apart.
ACCENT_LINKS = {"link_1", "link_3", "link_5"}


@dataclass
class Node:
    """One named node of the scene: geometry in its own frame and its pose in the scene (mm)."""

    name: str
    kind: str           # part, tape, tape_edges, roll, robot, sensor, obstacle
    geometry: object    # trimesh.Trimesh or trimesh.path.Path3D, mm
    transform: np.ndarray


# -- the tape ribbon -------------------------------------------------------------------------

def read_frames(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Centre points x (n, 3, mm) and parallel contact frames (n, 3, 3; rows e1, e2, e3) of a frames.csv."""
    from tapeplan.formats.files import read_csv_columns

    cols = read_csv_columns(path)
    need = ["x", "y", "z"] + [f"e{i}{c}" for i in (1, 2, 3) for c in "xyz"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputError(f"{path}: columns {', '.join(missing)} are missing (not a frames.csv of tapeplan map)")
    x = np.column_stack([cols[c] for c in "xyz"])
    frame = np.stack([np.column_stack([cols[f"e{i}{c}"] for c in "xyz"]) for i in (1, 2, 3)], axis=1)
    if len(x) < 2:
        raise InputError(f"{path}: needs at least two rows")
    return x, frame


def frames_of_path(cpath) -> tuple[np.ndarray, np.ndarray]:
    """x (mm) and the parallel contact frame every 1 mm of a controller path, as frames.csv has them."""
    from tapeplan.path.controller_path import parallel_contact_frame

    s = np.append(np.arange(0.0, cpath.length_mm, 1.0), cpath.length_mm)
    return cpath.position(s), parallel_contact_frame(cpath, s)


def cross_sections(surface: SurfaceModel, x: np.ndarray, e2: np.ndarray, width_mm: float,
                   half_columns: int = RIBBON_HALF_COLUMNS) -> np.ndarray:
    """Tape cross-sections on the part (n, 2·half_columns + 1, 3), mm.

    Column j lies (half_columns − j)/half_columns · w/2 along the surface from the centre
    line in the +e2 direction: column 0 is the left edge (+e2), the middle one the centre
    line, the last the right edge (−e2).  NaN where a trace left the part.
    """
    from scipy.spatial import cKDTree

    from tapeplan.path.strain import edge_points

    # Faces near each centre point keep the traces' start searches local.
    hints = cKDTree(surface.mesh.vertices[surface.mesh.faces].mean(axis=1)).query(x)[1]
    n = half_columns
    grid = np.empty((len(x), 2 * n + 1, 3))
    grid[:, n] = x
    for k in range(1, n + 1):
        left, right = edge_points(surface, x, e2, 0.5 * width_mm * k / n, hints)
        grid[:, n - k], grid[:, n + k] = left, right
    return grid


def grid_normals(grid: np.ndarray, e3: np.ndarray) -> np.ndarray:
    """Unit normals (n, c, 3) of a ribbon grid (rows along, columns across), on e3's side.

    From the grid itself (central differences): the traces give points only, and the
    normal only moves the ribbon by the offset, so its small error does not matter.
    """
    along = np.gradient(grid, axis=0)
    across = np.gradient(grid, axis=1)
    nrm = np.cross(along, across)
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


def tape_nodes(surface: SurfaceModel, rows: list[tuple[str, np.ndarray, np.ndarray]], width_mm: float,
               transform: np.ndarray) -> list[Node]:
    """Ribbon and edge-line nodes of each tape part (``rows``: name suffix, x, frame)."""
    import trimesh

    nodes = []
    for k, (suffix, x, frame) in enumerate(rows):
        # frames.csv ends with p = L after ⌊L⌋, which may be a hair apart: one cross-section there
        distinct = np.concatenate(([True], np.linalg.norm(np.diff(x, axis=0), axis=1) > MIN_ROW_SPACING_MM))
        x, frame = x[distinct], frame[distinct]
        # cross-sections perpendicular to the path, b = e3 × π′, as the tape's edges are
        # (run.tape_edges); along e2 the split parts' ends would not meet (e2 turns by φ)
        tangent = np.gradient(x, axis=0)
        across = np.cross(frame[:, 2], tangent)
        across /= np.linalg.norm(across, axis=1)[:, None]
        grid = cross_sections(surface, x, across, width_mm)
        normals = grid_normals(grid, frame[:, 2])
        vertices, faces, keep = ribbon_mesh(grid, normals)
        if len(faces) == 0:
            raise InputError(f"the tape{suffix} leaves the part across its whole length; is it the right mesh?")
        ribbon = trimesh.Trimesh(vertices, faces, process=False)
        ribbon.visual.face_colors = COLOURS["tape_alt" if k % 2 else "tape"]
        columns = grid.shape[1]
        ribbon.metadata.update(kind="tape ribbon", width_mm=float(width_mm), columns=int(columns),
                               offset_mm=RIBBON_OFFSET_MM, rows_dropped=int(len(grid) - len(keep)))
        lines = edge_lines(keep, columns)
        edges = trimesh.path.Path3D(entities=[trimesh.path.entities.Line(ix) for ix in lines],
                                    vertices=vertices, colors=np.tile(COLOURS["tape_edges"], (len(lines), 1)))
        edges.metadata.update(kind="tape edges", width_mm=float(width_mm))
        nodes += [Node(f"tape{suffix}", "tape", ribbon, transform),
                  Node(f"tape_edges{suffix}", "tape_edges", edges, transform)]
    return nodes


# -- the part, the cell and the robot ---------------------------------------------------------

def part_node(mesh, transform: np.ndarray) -> Node:
    """The part's mesh, all its vertices and faces as loaded (mm)."""
    import trimesh

    geom = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    geom.visual.face_colors = COLOURS["part"]
    geom.metadata.update(kind="part", source=Path(mesh.source).name if mesh.source else None)
    return Node("part", "part", geom, transform)


def primitive_mesh(geom):
    """A trimesh of a python-fcl primitive in mm, centred like fcl (cylinders along z)."""
    import fcl
    import trimesh

    if isinstance(geom, fcl.Cylinder):
        return trimesh.creation.cylinder(radius=geom.radius * 1000, height=geom.lz * 1000,
                                         sections=CYLINDER_SECTIONS)
    if isinstance(geom, fcl.Sphere):
        return trimesh.creation.icosphere(subdivisions=2, radius=geom.radius * 1000)
    if isinstance(geom, fcl.Box):
        return trimesh.creation.box(extents=np.asarray(geom.side) * 1000)
    if isinstance(geom, fcl.Capsule):
        # trimesh puts one hemisphere at the origin, fcl centres the capsule
        return trimesh.creation.capsule(height=geom.lz * 1000, radius=geom.radius * 1000).apply_translation(
            [0, 0, -geom.lz * 500])
    return None


def mm_pose(T_m: np.ndarray) -> np.ndarray:
    """A 4×4 pose with its translation converted from m to mm."""
    T = np.array(T_m, dtype=float)
    T[:3, 3] *= 1000.0
    return T


def fcl_pose(obj) -> np.ndarray:
    """The 4×4 pose (m) an fcl collision object is placed at."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = obj.getRotation(), obj.getTranslation()
    return T


def robot_nodes(world, data) -> list[Node]:
    """One node per link (``robot.link_0`` … ``robot.link_7``) at its pose, and the ``sensor``.

    The collision world's bodies (:func:`tapeplan.collision.collision_world`) are the
    URDF's collision primitives and the sensor stack; a link's node sits at the link
    frame (pinocchio's FK in ``data``) and holds its primitives at their offsets.
    """
    import trimesh

    by_link: dict[str, list] = {}
    for body in world.robot_bodies:
        by_link.setdefault(body.name, []).append(body)
    nodes = []
    for link, bodies in by_link.items():
        parts = []
        for b in bodies:
            m = primitive_mesh(b.geom)
            if m is not None:
                parts.append(m.apply_transform(mm_pose(b.offset)))
        if not parts:
            continue
        geom = trimesh.util.concatenate(parts)
        geom.visual.face_colors = COLOURS["robot_accent" if link in ACCENT_LINKS else "robot"]
        geom.metadata.update(kind="robot link", link=link)
        nodes.append(Node(f"robot.{link}", "robot", geom, mm_pose(data.oMf[bodies[0].frame].homogeneous)))
    s = world.sensor
    geom = primitive_mesh(s.geom).apply_transform(mm_pose(s.offset))
    geom.visual.face_colors = COLOURS["sensor"]
    geom.metadata.update(kind="F/T sensor and adapter plates")
    # The sensor's node sits at the flange: its pose is the flange's.
    nodes.append(Node("sensor", "sensor", geom, mm_pose(data.oMf[s.frame].homogeneous)))
    return nodes


def fixed_nodes(world) -> list[Node]:
    """The roll (``roll``, a cylinder along its node's z axis) and the obstacles (``obstacle.NAME``)."""
    nodes = []
    for body in world.fixed_for_robot:
        geom = primitive_mesh(body.geom)
        if geom is None:
            continue
        kind = "roll" if body.name == "roll" else "obstacle"
        geom.visual.face_colors = COLOURS[kind]
        geom.metadata.update(kind=kind, name=body.name)
        name = "roll" if kind == "roll" else "obstacle." + body.name.replace(" ", "_")
        nodes.append(Node(name, kind, geom, mm_pose(fcl_pose(body.obj))))
    return nodes


def scene_of(nodes: list[Node], metadata: dict):
    """A trimesh.Scene with every node under its name (geometry named like its node)."""
    import trimesh

    scene = trimesh.Scene()
    for n in nodes:
        scene.add_geometry(n.geometry, node_name=n.name, geom_name=n.name, transform=n.transform)
    scene.metadata.update(metadata)
    return scene


# -- inputs ------------------------------------------------------------------------------------

def manifest_nodes(path_json: Path) -> tuple[list[Node], dict]:
    """Part and tape nodes of a map manifest, in the part's frame O (mm)."""
    from tapeplan.formats.documents import read_path_manifest

    manifest = read_path_manifest(path_json)
    mesh = _load_part(_resolved(manifest, path_json), manifest["object"])
    parts = manifest["splitting"]["parts"]
    try:
        csvs = ([p["frames_csv"] for p in parts] if len(parts) > 1 else [manifest["files"]["frames_csv"]])
    except (KeyError, TypeError):
        raise InputError(f"{path_json}: the frames.csv files are not listed (files.frames_csv, "
                         "splitting.parts[].frames_csv)")
    rows = []
    for k, name in enumerate(csvs, start=1):
        x, frame = read_frames(Path(path_json).parent / name)
        rows.append((f".part{k}" if len(csvs) > 1 else "", x, frame))
    eye = np.eye(4)
    surface = surface_model(mesh, manifest.get("surface", DEFAULT_SURFACE))
    nodes = [part_node(mesh, eye)] + tape_nodes(surface, rows, float(manifest["tape"]["width_mm"]), eye)
    return nodes, {"frame": "part (object frame O)", "tape": manifest["tape"]["name"], "parts": len(rows),
                   "stem": manifest["tape"]["name"] + ".view"}


def plan_nodes(plan_dir: Path, plan: dict | None = None) -> tuple[list[Node], dict]:
    """The cell at q_start in the robot base frame B (mm): part, tape, roll, robot, sensor, obstacles.

    ``plan``: plan.json as ``read_plan`` returned it, if it has been read already."""
    from tapeplan.robot.cell import parse_cell
    from tapeplan.robot.collision import collision_world
    from tapeplan.path.controller_path import controller_path_from_document
    from tapeplan.robot.kinematics import make_setup, object_pose
    from tapeplan.robot.model import load_robot
    from tapeplan.formats.documents import read_plan

    plan = read_plan(plan_dir) if plan is None else plan
    where = plan_dir / "plan.json"
    cell = parse_cell(plan["cell"]["resolved"], f"{where}: cell.resolved")
    # resolve_object looks next to the given path: for the plan directory that is where
    # the manifest and the mesh copy are (as simulate does)
    mesh = _load_part(_resolved(plan, plan_dir), plan["object"])
    try:
        cpath = controller_path_from_document(plan["controller_path"])
        width = float(plan["tape"]["width_mm"])
        roll_angle, mount_angle = float(plan["setup"]["roll_angle_rad"]), float(plan["setup"]["mount_angle_rad"])
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}: controller_path, tape.width_mm or setup is malformed")
    robot = load_robot()
    setup = make_setup(robot, cell, roll_angle, mount_angle)
    data = robot.model.createData()
    q = np.asarray(plan["q_start_rad"], dtype=float)
    T_bo = mm_pose(object_pose(setup, data, q))  # also leaves the FK of q in data
    world = collision_world(cell, mesh, setup)
    world.place(data)
    x, frame = frames_of_path(cpath)
    # plan.json does not say which surface model the tape was mapped with (yet): the default
    surface = surface_model(mesh, plan.get("surface", DEFAULT_SURFACE))
    nodes = ([part_node(mesh, T_bo)] + tape_nodes(surface, [("", x, frame)], width, T_bo)
             + fixed_nodes(world) + robot_nodes(world, data))
    return nodes, {"frame": "robot base B", "tape": plan["tape"].get("part", plan["tape"].get("name")),
                   "q_start_rad": q.tolist(), "stem": "view"}


def _resolved(doc: dict, where: Path) -> Path:
    """The part's mesh file that a manifest or plan names (tapeplan.formats.documents.resolve_object), sha256 checked."""
    from tapeplan.formats.documents import resolve_object

    try:
        return resolve_object(doc, where)
    except (KeyError, TypeError):
        raise InputError(f"{where}: object.source or object.sha256 is missing")


def _load_part(mesh_file: Path, obj: dict):
    return load_mesh(mesh_file, units=obj.get("units", "mm"), flip_normals=bool(obj.get("flip_normals", False)),
                     step_tolerance_mm=float(obj.get("step_tolerance_mm", 0.01)))


# -- the picture ---------------------------------------------------------------------------------

def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A coarser copy of a mesh with about ``max_faces`` faces (mm), for the picture only.

    trimesh's quadric decimation if its backend (fast_simplification) is installed, else
    vertex clustering on a grid: the corners in one cell merge and collapsed faces go,
    so the surface stays closed (subsampling faces would leave holes).
    """
    if len(faces) <= max_faces:
        return vertices, faces
    import trimesh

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
#: Width of the tape's edge lines in the picture, points.
PNG_EDGE_PT = 1.2


def lambert(normals: np.ndarray, colours: np.ndarray, light: np.ndarray, ambient: float = 0.35) -> np.ndarray:
    """Face colours (n, 4, 0…1) shaded ambient + (1 − ambient)·max(0, n·l)."""
    shade = ambient + (1.0 - ambient) * np.clip(normals @ light, 0.0, 1.0)
    out = colours.copy()
    out[:, :3] *= shade[:, None]
    return out


@dataclass
class Soup:
    """A node's triangles for the picture, in the scene frame (mm)."""

    kind: str
    tris: np.ndarray     # (n, 3, 3) triangles, or (n, 2, 3) line segments
    normals: np.ndarray  # (n, 3) unit
    colours: np.ndarray  # (n, 4) RGBA 0…1
    bias_mm: float = 0.0  # counts this much nearer in the depth sort
    grid: np.ndarray | None = None  # a ribbon's vertices (rows, columns, 3), for its edge lines
    edge_rows: np.ndarray | None = None  # rows i whose quad to row i + 1 exists


def png_soups(nodes: list[Node], part_faces: int | None = PNG_PART_FACES) -> list[Soup]:
    """The mesh nodes as triangle soups in the scene frame: the part decimated to about
    ``part_faces`` (None: as it is), the ribbons with their grids (for ``edge_segments``)."""
    import trimesh

    soups = []
    for n in nodes:
        g = n.geometry
        if not isinstance(g, trimesh.Trimesh):
            continue
        v, f = np.asarray(g.vertices), np.asarray(g.faces)
        if n.kind == "part":
            if part_faces is not None:
                v, f = decimate(v, f, part_faces)
        elif n.kind != "tape":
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
        rgba = np.asarray(g.visual.face_colors, dtype=float)[0] / 255.0
        soup = Soup(n.kind, t, nrm, np.tile(rgba, (len(t), 1)))
        if n.kind == "tape":
            c = int(g.metadata["columns"])
            soup.bias_mm, soup.grid = PNG_TAPE_BIAS_MM, v.reshape(-1, c, 3)
            soup.edge_rows = np.unique(f[f[:, 0] % c == 0, 0] // c)  # the (a, b, d) faces at column 0
        soups.append(soup)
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


def draw_panel(ax, soups: list[Soup], direction: np.ndarray, title: str, panel_px: tuple[float, float],
               frame_kinds: set[str] | None = None, margin: float = 0.03) -> None:
    """One panel: the soups' front faces projected orthographically along ``direction``,
    sorted far to near (depth + bias), Lambert-shaded, equal scale.

    The frame fits the soups of ``frame_kinds`` (all if None) with ``margin`` (a fraction
    of the size) on each side; the rest is cut at it.  ``panel_px`` is the axes' width
    and height in pixels.
    """
    from matplotlib.collections import PolyCollection

    basis = camera_basis(direction)
    view = basis[2]
    # the light comes from a little above and left of the camera
    light = view + 0.35 * basis[1] - 0.2 * basis[0]
    light /= np.linalg.norm(light)
    pts = np.concatenate([s.tris.reshape(-1, 3) for s in soups
                          if frame_kinds is None or s.kind in frame_kinds]) @ basis.T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mm_per_px = max((hi[0] - lo[0]) / panel_px[0], (hi[1] - lo[1]) / panel_px[1], 1e-6) * (1 + 2 * margin)
    mid = 0.5 * (lo + hi)
    half = 0.5 * mm_per_px * np.asarray(panel_px, dtype=float)
    soups = soups + [edge_segments(s) for s in soups if s.grid is not None]
    polys, depth, colours, widths = [], [], [], []
    for s in soups:
        proj = s.tris @ basis.T
        # back faces are hidden anyway (fewer to sort, fewer sorting errors), so is what lies outside the frame
        keep = ((s.normals @ view > 0) & np.all(proj[:, :, :2].max(axis=1) >= mid[:2] - half, axis=1)
                & np.all(proj[:, :, :2].min(axis=1) <= mid[:2] + half, axis=1))
        polys += list(proj[keep, :, :2])
        depth.append(proj[keep, :, 2].mean(axis=1) + s.bias_mm)
        lit = s.colours[keep] if s.kind == "tape_edges" else lambert(s.normals[keep], s.colours[keep], light)
        colours.append(lit)
        # a triangle's edge in its own colour closes the hairline seams between neighbours;
        # a segment (a two-corner polygon) is all edge
        widths.append(np.full(keep.sum(), PNG_EDGE_PT if s.kind == "tape_edges" else 0.3))
    order = np.argsort(np.concatenate(depth), kind="stable")  # far (small depth) first
    colours, widths = np.concatenate(colours)[order], np.concatenate(widths)[order]
    ax.add_collection(PolyCollection([polys[k] for k in order], facecolors=colours, edgecolors=colours,
                                     linewidths=widths))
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


def render_png(path: Path, nodes: list[Node], title: str, size_px=PNG_SIZE_PX, plan: bool = False) -> None:
    """The picture: part and tape (a manifest), or the cell at q_start and a close-up of
    the tape side (a plan), with matplotlib's Agg backend (no screen, no OpenGL).

    Obstacles bigger than the rest of the cell (table, wall) are left out of the
    overview: they would fill it.
    """
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image  # matplotlib's own dependency

    soups = png_soups(nodes)
    overview = view_direction(*OVERVIEW_VIEW)
    close = close_up_direction(soups, overview)
    near = [s for s in soups if s.kind in ("part", "tape", "roll", "sensor")]
    dpi = 100
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    if plan:
        sizes = [np.ptp(s.tris.reshape(-1, 3), axis=0).max() for s in soups]
        extent = max(d for s, d in zip(soups, sizes) if s.kind != "obstacle")
        cell = [s for s, d in zip(soups, sizes) if s.kind != "obstacle" or d <= extent]
        half = (0.5 * size_px[0], 0.93 * size_px[1])
        draw_panel(fig.add_axes((0.0, 0.0, 0.5, 0.93)), cell, overview, f"{title}: the cell at q_start", half)
        # the close-up shows a part of the part only: its full mesh (cut at the frame) looks smoother
        fine = png_soups([n for n in nodes if n.kind == "part"], None) + [s for s in near if s.kind != "part"]
        draw_panel(fig.add_axes((0.5, 0.0, 0.5, 0.93)), fine, close, "the tape side: part, tape and roll", half,
                   frame_kinds={"tape", "roll"}, margin=0.12)
    else:
        draw_panel(fig.add_axes((0.0, 0.0, 1.0, 0.93)), near, close, title, (size_px[0], 0.93 * size_px[1]))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    # 256 colours (dithered: no bands on the smooth part) make the file ~3× smaller
    with Image.open(buf) as im:
        rgb = im.convert("RGB")
        palette = rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE)
        rgb.quantize(palette=palette, dither=Image.Dither.FLOYDSTEINBERG).save(path, format="PNG", optimize=True)


# -- the verb --------------------------------------------------------------------------------------

def run_view(target: Path, out_dir: Path | None = None, png: bool = True, size_px=PNG_SIZE_PX,
             force: bool = False) -> dict:
    """``tapeplan view``: NAME.path.json → NAME.view.glb (+ .png, .json); a plan directory →
    view.glb (+ view.png, view.json); the JSON records what was drawn from what.

    ``out_dir`` defaults to the manifest's directory or the plan directory.  Lengths in
    the scene are mm; a manifest's scene is in the part's frame, a plan's in the robot
    base frame at q_start.  Nothing is redrawn when the record names the same inputs (the
    manifest or plan.json by content, the options) and its files are there, unless ``force``.
    """
    import json

    from tapeplan.formats.files import AtomicOutputs, write_json
    from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date

    t0 = time.perf_counter()
    target = Path(target)
    if not target.exists():
        raise InputError(f"{target}: no such file or directory")
    w, h = (int(v) for v in size_px)
    if not (16 <= w <= 8000 and 16 <= h <= 8000):
        raise InputError(f"the picture size must be 16 … 8000 pixels each way (got {w}×{h})")
    is_plan = target.is_dir() or target.name == "plan.json"
    plan_dir = (target if target.is_dir() else target.parent) if is_plan else None
    out_dir = Path(out_dir) if out_dir is not None else (plan_dir if is_plan else target.parent)
    plan = None
    if is_plan:
        from tapeplan.formats.documents import read_plan

        plan = read_plan(plan_dir)  # says what is missing before anything is hashed
    source = plan_dir / "plan.json" if is_plan else target
    digest = inputs_digest("tapeplan.view", source=file_sha256(source), png=png, size_px=[w, h])
    if not is_plan:
        try:
            name = json.loads(source.read_text(encoding="utf-8"))["tape"]["name"]
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
            name = None  # manifest_nodes says what is wrong with it
    # NAME.view.*: NAME.png is map --plot's picture
    record = out_dir / ("view.json" if is_plan else f"{name}.view.json")
    done = None if force or (not is_plan and name is None) else up_to_date(record, digest)
    if done is not None:
        return done | {"written": [], "out_dir": out_dir.as_posix(), "skipped": True}
    nodes, info = plan_nodes(plan_dir, plan) if is_plan else manifest_nodes(target)
    t1 = time.perf_counter()
    stem = info.pop("stem")
    meta = {"generator": f"tapeplan {__version__} view", "units": "mm", **info}
    scene = scene_of(nodes, meta)
    files = {"glb": f"{stem}.glb"}
    with AtomicOutputs(out_dir) as out:
        out.path(files["glb"]).write_bytes(scene.export(file_type="glb"))
        t2 = time.perf_counter()
        if png:
            files["png"] = f"{stem}.png"
            render_png(out.path(files["png"]), nodes, str(info["tape"]), (w, h), plan=is_plan)
        doc = {"format_version": FORMAT_VERSION, "kind": "tapeplan.view", "source": target.as_posix(),
               "frame": info["frame"], "units": "mm",
               "glb": (out_dir / files["glb"]).as_posix(),
               "png": (out_dir / files["png"]).as_posix() if png else None,
               "nodes": [n.name for n in nodes], "files": files, "inputs_sha256": digest}
        write_json(out.path(record.name), doc)
    t3 = time.perf_counter()
    return doc | {"written": [f.name for f in out.finals], "out_dir": out_dir.as_posix(), "skipped": False,
                  "timings": {"build_s": round(t1 - t0, 3), "glb_s": round(t2 - t1, 3), "png_s": round(t3 - t2, 3)}}

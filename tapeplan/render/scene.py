"""The 3D scene of ``tapeplan view``: named nodes (geometry and pose, mm) and their GLB scene.

A :class:`Node` is one piece of the scene: the part (:func:`part_node`), a link of the arm
or the F/T sensor (:func:`robot_nodes`), the roll or an obstacle (:func:`fixed_nodes`), or a
tape ribbon and its edge lines (:func:`tapeplan.render.ribbon.tape_nodes`).  The cell's
collision primitives are in m (python-fcl); the scene is in mm (:func:`mm_pose`).
:func:`scene_of` puts the nodes into one trimesh.Scene, which exports as GLB (glTF says
metres: a viewer shows the scene 1000× too large, the proportions are right).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

#: Sections of the roll's and the links' cylinders in the scene.
CYLINDER_SECTIONS = 48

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
    "mount_x": (220, 30, 30, 255),
    "mount_y": (30, 170, 30, 255),
    "mount_z": (30, 60, 230, 255),
}
#: The mount frame's axes are this fraction of the part's bounding-box diagonal long.
MOUNT_AXIS_FRACTION = 0.15
#: Links drawn orange (the rest light grey), so that neighbouring links stand apart.
ACCENT_LINKS = {"link_1", "link_3", "link_5"}


@dataclass(frozen=True)
class Node:
    """One named node of the scene: geometry in its own frame and its pose in the scene (mm)."""

    name: str
    kind: str           # part, tape, tape_edges, roll, robot, sensor, obstacle
    geometry: object    # trimesh.Trimesh or trimesh.path.Path3D, mm
    transform: np.ndarray



def part_node(mesh, transform: np.ndarray) -> Node:
    """The part's mesh, all its vertices and faces as loaded (mm)."""
    geom = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    geom.visual.face_colors = COLOURS["part"]
    geom.metadata.update(kind="part", source=Path(mesh.source).name if mesh.source else None)
    return Node("part", "part", geom, transform)


def mount_node(transform: np.ndarray, length_mm: float) -> Node:
    """The mount frame (``mount``): the point where the part sits on the F/T sensor and its
    axes, x red, y green, z blue (the flange axis, towards the roll), ``length_mm`` long;
    ``transform`` is the mount pose in the scene (mm)."""
    radius = length_mm / 40
    parts = []
    for axis, turn in ((0, [0, np.pi / 2, 0]), (1, [-np.pi / 2, 0, 0]), (2, [0, 0, 0])):
        T = trimesh.transformations.euler_matrix(*turn)
        T[:3, 3] = 0.5 * length_mm * np.eye(3)[axis]
        rod = trimesh.creation.cylinder(radius=radius, height=length_mm, sections=12, transform=T)
        rod.visual.face_colors = COLOURS["mount_" + "xyz"[axis]]
        parts.append(rod)
    geom = trimesh.util.concatenate(parts)
    geom.metadata.update(kind="mount frame", axes="x red, y green, z blue (towards the roll)",
                         axis_length_mm=float(length_mm))
    return Node("mount", "mount", geom, np.asarray(transform, dtype=float))


def primitive_mesh(geom):
    """A trimesh of a python-fcl primitive in mm, centred like fcl (cylinders along z)."""
    import fcl  # only a plan's cell has fcl primitives: a manifest's view goes without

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


def robot_nodes(world, data) -> list[Node]:
    """One node per link (``robot.link_0`` … ``robot.link_7``) at its pose, and the ``sensor``.

    The cell's bodies (``world``: :func:`tapeplan.robot.collision.cell_bodies`, or a collision world) are the
    URDF's collision primitives and the sensor stack; a link's node sits at the link
    frame (pinocchio's FK in ``data``) and holds its primitives at their offsets.
    """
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
    from tapeplan.robot.collision import fcl_pose  # (the world's module: loaded already with ``world``)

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
    scene = trimesh.Scene()
    for n in nodes:
        scene.add_geometry(n.geometry, node_name=n.name, geom_name=n.name, transform=n.transform)
    scene.metadata.update(metadata)
    return scene


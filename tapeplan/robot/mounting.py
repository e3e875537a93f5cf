"""How the part sits on the F/T sensor, checked before any robot work (mm, degrees).

The mesh's frame is the object frame O.  The cell holds O on the sensor's tool side by the
mount pose M = (xyz mm, rpy deg, URDF order): O seen from the mount frame, whose origin is
the centre of the sensor's (adapter's) face and whose z axis is the flange axis, pointing
away from the robot (``Cell.flange_to_object`` = sensor stack · M).  The robot presses the
part down onto the roll along that axis, so the tape side must face +z of the mount frame.
``placement.mount`` in the tape file overrides the cell's ``mount`` (``robot.cell.with_mount``).

In O the mount frame is M⁻¹: its origin (the mount point) at −Rᵀ·xyz, its axes the columns
of Rᵀ.  :func:`mount_check` says when the mount point lies far from the part or the
tape's start normal R·n points away from +z, and which ``placement.mount`` would fix it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The mount point may lie this far outside the part's bounding box (mm) before ``map``
#: warns: further than a sensor adapter plate reaches, it is not where the part is held.
FAR_MOUNT_MARGIN_MM = 50.0
#: ``map`` warns when the start normal, mounted, is more than this from +z (deg): beyond
#: 90° the tape side faces the sensor, and the robot cannot press it onto the roll.
MAX_START_NORMAL_ANGLE_DEG = 90.0


@dataclass(frozen=True)
class MountCheck:
    """The mount as ``map`` checked it (mm, deg; in the part's frame O unless said)."""

    xyz_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    source: str                       # "tape" (placement.mount) or "cell" (the cell's mount)
    point_mm: np.ndarray              # the mount point in O
    axes: np.ndarray                  # 3×3: columns the mount frame's x, y, z in O
    outside_mm: float                 # how far the mount point lies outside the part's bounding box
    start_normal_angle_deg: float     # between the mounted start normal and +z
    warnings: tuple[str, ...]


def rotation_rpy(rpy_deg) -> np.ndarray:
    """R (3×3) of roll-pitch-yaw in degrees, URDF order (as ``robot.cell.pose_from_mm_deg``)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", np.radians(np.asarray(rpy_deg, dtype=float))).as_matrix()


def mount_frame_in_object(xyz_mm, rpy_deg) -> np.ndarray:
    """4×4 (mm): the mount frame seen from O, M⁻¹ = (Rᵀ, −Rᵀ·xyz)."""
    R = rotation_rpy(rpy_deg)
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ np.asarray(xyz_mm, dtype=float)
    return T


def underside_mount(vertices_mm: np.ndarray, rpy_deg) -> list[float]:
    """The xyz (mm) that puts the mount point at the centre of the part's underside for this
    rpy: the middle of the turned part's bounding box in x and y, its lowest z."""
    turned = np.asarray(vertices_mm, dtype=float) @ rotation_rpy(rpy_deg).T
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    return [-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]]


def upright_rpy(normal) -> list[float]:
    """rpy (deg) of the shortest turn that takes ``normal`` (in O) to +z."""
    from scipy.spatial.transform import Rotation

    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    if n[2] < -1 + 1e-9:  # upside down: half a turn about x
        return [180.0, 0.0, 0.0]
    rot, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [n])
    return [float(a) for a in rot.as_euler("xyz", degrees=True)]


def mount_text(xyz, rpy) -> str:
    """A ``placement.mount`` line, rounded to 0.1 mm and 0.1°."""
    def fmt(v):
        return ", ".join(f"{0.0 if abs(a) < 0.05 else a:.1f}" for a in v)

    return f"mount: {{xyz: [{fmt(xyz)}], rpy: [{fmt(rpy)}]}}"


def mount_check(vertices_mm: np.ndarray, start_normal, xyz_mm, rpy_deg, source: str) -> MountCheck:
    """The mount point's distance outside the part's bounding box and the mounted start
    normal's angle from +z, with a warning (and the ``placement.mount`` that fixes it)
    for each limit passed: ``FAR_MOUNT_MARGIN_MM``, ``MAX_START_NORMAL_ANGLE_DEG``."""
    v = np.asarray(vertices_mm, dtype=float)
    T = mount_frame_in_object(xyz_mm, rpy_deg)
    point, axes = T[:3, 3], T[:3, :3]
    lo, hi = v.min(axis=0), v.max(axis=0)
    outside = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo - point, point - hi))))
    n = np.asarray(start_normal, dtype=float) / np.linalg.norm(start_normal)
    angle = float(np.degrees(np.arccos(np.clip(axes[:, 2] @ n, -1.0, 1.0))))  # (R n)·e_z = n·(Rᵀ e_z)
    where = "placement.mount" if source == "tape" else "the cell's mount (no placement.mount)"
    warnings = []
    if angle > MAX_START_NORMAL_ANGLE_DEG + 1e-6:
        rpy = upright_rpy(n)
        warnings.append(
            f"the tape's start normal points {angle:.0f}° away from the sensor's +z as mounted by {where}: "
            f"the tape side must face +z (towards the roll); turn the part with placement.mount, "
            f"e.g. {mount_text(underside_mount(v, rpy), rpy)} (start normal up, the underside centred on the sensor)")
    if outside > FAR_MOUNT_MARGIN_MM:
        warnings.append(
            f"the mount point (the F/T sensor) is {outside:.0f} mm outside the part as mounted by {where}: "
            f"it is at ({', '.join(f'{a:.1f}' for a in point)}) mm in the mesh's frame, the part spans "
            f"({', '.join(f'{a:.1f}' for a in lo)}) … ({', '.join(f'{a:.1f}' for a in hi)}) mm; the mesh origin is "
            f"the mount point unless placement.mount says otherwise, e.g. "
            f"{mount_text(underside_mount(v, rpy_deg), rpy_deg)} (the part's underside centred on the sensor)")
    return MountCheck(xyz_mm=tuple(float(a) for a in xyz_mm), rpy_deg=tuple(float(a) for a in rpy_deg),
                      source=source, point_mm=point, axes=axes, outside_mm=outside,
                      start_normal_angle_deg=angle, warnings=tuple(warnings))


def turned_mount(xyz_mm, rpy_deg, angle_deg: float) -> tuple[list[float], list[float]]:
    """The ``placement.mount`` (xyz mm, rpy deg) of the part turned by ``angle_deg`` about the
    flange axis on its mount: M' = R_z(δ)·M — what the search's mount angle δ does
    (``robot.kinematics.make_setup``: sensor · R_z(δ) · M)."""
    from scipy.spatial.transform import Rotation

    Rz = rotation_rpy([0.0, 0.0, angle_deg])
    R = Rz @ rotation_rpy(rpy_deg)
    rpy = Rotation.from_matrix(R).as_euler("xyz", degrees=True)
    return [float(a) for a in Rz @ np.asarray(xyz_mm, dtype=float)], [float(a) for a in rpy]

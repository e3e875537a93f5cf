"""The work cell file (YAML, mm and degrees) — see tapeplan/data/default_cell.yaml.

Converted once here: poses to 4×4 homogeneous transforms in m (robot and control
code is SI), the roll's dimensions stay in mm (the path geometry is in mm), masses in kg.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import InputError
from .fileio import read_input_bytes
from .tape import _Fields

DEFAULT_CELL = Path(__file__).resolve().parent / "data" / "default_cell.yaml"


@dataclass(frozen=True)
class Roll:
    """The stationary compliant draping roll (paper Fig. 1); lengths in mm."""

    radius_mm: float
    length_mm: float
    layer_thickness_mm: float
    layer_stiffness_n_per_mm2: float


@dataclass(frozen=True)
class Sensor:
    """The F/T sensor and its adapter plates between flange and part (m, kg)."""

    diameter_m: float
    height_m: float
    mass_kg: float
    adapter_thickness_m: float
    adapter_mass_kg: float


@dataclass(frozen=True)
class Box:
    name: str
    size_m: np.ndarray
    pose: np.ndarray  # 4×4, m, in the world frame


@dataclass(frozen=True)
class Cell:
    """Everything about the cell the planner needs (poses 4×4 in m, world frame W)."""

    base_pose: np.ndarray
    tool_pose: np.ndarray
    mount_pose: np.ndarray
    roll: Roll
    sensor: Sensor
    obstacles: tuple
    joint_limit_margin_rad: float
    nullspace_stiffness: float
    nullspace_damping: float
    source: str


def pose_from_mm_deg(xyz_mm, rpy_deg) -> np.ndarray:
    """4×4 transform (m) from a position in mm and roll-pitch-yaw in degrees (URDF order)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", np.radians(rpy_deg)).as_matrix()
    T[:3, 3] = np.asarray(xyz_mm, dtype=float) / 1000.0
    return T


def _pose(f: _Fields, spec, name: str) -> np.ndarray:
    spec = f.mapping(spec, name, {"xyz", "rpy"}, {"xyz", "rpy"})
    return pose_from_mm_deg(f.vector(spec["xyz"], f"{name}.xyz", 3), f.vector(spec["rpy"], f"{name}.rpy", 3))


def load_cell(path: Path | None = None) -> Cell:
    """Read and validate a cell file (the package's default cell if None)."""
    path = Path(path) if path is not None else DEFAULT_CELL
    try:
        data = yaml.safe_load(read_input_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError):
        raise InputError(f"{path}: not a valid YAML text file")
    f = _Fields(str(path))
    keys = {"robot", "tool", "roll", "sensor", "mount", "obstacles", "nullspace"}
    data = f.mapping(data, "", keys, keys - {"obstacles"})
    robot = f.mapping(data["robot"], "robot", {"base", "joint_limit_margin"}, {"base"})
    margin = f.number(robot.get("joint_limit_margin", 5.0), "robot.joint_limit_margin", nonnegative=True)
    r = f.mapping(data["roll"], "roll", {"radius", "length", "layer_thickness", "layer_stiffness"},
                  {"radius", "length", "layer_thickness", "layer_stiffness"})
    roll = Roll(radius_mm=f.number(r["radius"], "roll.radius", positive=True),
                length_mm=f.number(r["length"], "roll.length", positive=True),
                layer_thickness_mm=f.number(r["layer_thickness"], "roll.layer_thickness", nonnegative=True),
                layer_stiffness_n_per_mm2=f.number(r["layer_stiffness"], "roll.layer_stiffness", positive=True))
    if roll.layer_thickness_mm >= roll.radius_mm:
        f.fail("roll.layer_thickness", "must be smaller than roll.radius")
    sk = {"diameter", "height", "mass", "adapter_thickness", "adapter_mass"}
    s = f.mapping(data["sensor"], "sensor", sk, sk)
    sensor = Sensor(diameter_m=f.number(s["diameter"], "sensor.diameter", positive=True) / 1000,
                    height_m=f.number(s["height"], "sensor.height", positive=True) / 1000,
                    mass_kg=f.number(s["mass"], "sensor.mass", nonnegative=True),
                    adapter_thickness_m=f.number(s["adapter_thickness"], "sensor.adapter_thickness",
                                                 nonnegative=True) / 1000,
                    adapter_mass_kg=f.number(s["adapter_mass"], "sensor.adapter_mass", nonnegative=True))
    boxes = []
    obstacles = data.get("obstacles") or []
    if not isinstance(obstacles, list):
        f.fail("obstacles", "must be a list of boxes")
    for i, ob in enumerate(obstacles):
        name = f"obstacles[{i}]"
        ob = f.mapping(ob, name, {"name", "size", "xyz", "rpy"}, {"size", "xyz", "rpy"})
        size = f.vector(ob["size"], f"{name}.size", 3)
        if np.any(size <= 0):
            f.fail(f"{name}.size", "must be positive in every direction")
        boxes.append(Box(name=str(ob.get("name", f"box {i}")), size_m=size / 1000,
                         pose=pose_from_mm_deg(f.vector(ob["xyz"], f"{name}.xyz", 3),
                                               f.vector(ob["rpy"], f"{name}.rpy", 3))))
    ns = f.mapping(data["nullspace"], "nullspace", {"stiffness", "damping"}, {"stiffness", "damping"})
    return Cell(base_pose=_pose(f, robot["base"], "robot.base"), tool_pose=_pose(f, data["tool"], "tool"),
                mount_pose=_pose(f, data["mount"], "mount"), roll=roll, sensor=sensor, obstacles=tuple(boxes),
                joint_limit_margin_rad=float(np.radians(margin)),
                nullspace_stiffness=f.number(ns["stiffness"], "nullspace.stiffness", positive=True),
                nullspace_damping=f.number(ns["damping"], "nullspace.damping", positive=True),
                source=path.as_posix())

"""The robot model: KUKA LBR iiwa 14 R820, loaded with pinocchio from the package URDF.

``tapeplan/data/iiwa14.urdf`` is written by ``scripts/make_iiwa_urdf.py`` from public
numbers (sources in both files).  The model is SI (m, rad, kg, N·m) like all robot and
control code; the boundary to mm is elsewhere.

Rotor inertias (pinocchio's armature, reflected to the joint) are not public; the
values below are of the size reported for the iiwa's drive trains (a few tenths of a
kg·m² on the large axes, less on the wrist) and are a modelling choice, not data.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

URDF = Path(__file__).resolve().parents[1] / "data" / "iiwa14.urdf"
FLANGE = "flange"
#: Reflected rotor inertia per joint, kg·m² (a modelling choice, see the module docstring).
ARMATURE_KG_M2 = np.array([0.40, 0.40, 0.20, 0.20, 0.08, 0.04, 0.04])
#: Standard DH parameters (m, rad) of the same arm (SRS: shoulder A1–A3, wrist A5–A7).
DH_D = np.array([0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126])
DH_ALPHA = np.array([-np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
#: Joint acceleration limits (rad/s²) — Drake's values, not KUKA data (unverified); the URDF has none.
ACCELERATION_LIMIT = np.array([8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72])


@dataclass(frozen=True)
class Robot:
    """pinocchio model of the arm with its limits (SI)."""

    model: object
    flange_frame: int
    q_lower: np.ndarray
    q_upper: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray


@lru_cache(maxsize=1)
def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint limits (rad) of A1–A7 as the URDF states them — what pinocchio reads
    into the model, without loading pinocchio (checking a cell file's home pose in ``map``)."""
    joints = [j for j in ET.parse(URDF).getroot().iter("joint") if j.get("type") == "revolute"]
    return tuple(np.array([float(j.find("limit").get(side)) for j in joints]) for side in ("lower", "upper"))


@lru_cache(maxsize=1)
def load_robot() -> Robot:
    """The iiwa 14 model, built once per process (the model is immutable; data is per user)."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    model = pin.buildModelFromUrdf(str(URDF))
    model.armature = ARMATURE_KG_M2.copy()
    return Robot(model=model, flange_frame=model.getFrameId(FLANGE), q_lower=model.lowerPositionLimit.copy(),
                 q_upper=model.upperPositionLimit.copy(), velocity_limit=model.velocityLimit.copy(),
                 torque_limit=model.effortLimit.copy())


def flange_pose(robot: Robot, q: np.ndarray, data=None) -> np.ndarray:
    """4×4 pose of the flange in the base frame (m) at joint angles q (rad)."""
    import pinocchio as pin  # (pinocchio: heavy to import, not needed by map)

    data = robot.model.createData() if data is None else data
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return data.oMf[robot.flange_frame].homogeneous


def dh_flange_pose(q: np.ndarray) -> np.ndarray:
    """The same pose from the standard DH chain (an independent reference for tests)."""
    T = np.eye(4)
    for qi, d, a in zip(q, DH_D, DH_ALPHA):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(a), np.sin(a)
        T = T @ np.array([[c, -s * ca, s * sa, 0.0], [s, c * ca, -c * sa, 0.0], [0.0, sa, ca, d], [0, 0, 0, 1.0]])
    return T

"""Does the tape fit the part at all?  A check of sizes before any mapping, for unit mix-ups.

A mesh in metres (or inches) read as mm is 1000 (25.4) times too small, and the mapping then
runs a 200 mm tape over a 0.5 mm part thousands of times round (37,161 face transitions, exit 0).
Two bounds, each one a tape cannot break whatever the part's shape:

* the part's largest bounding-box side is at least the tape width (a tape wider than the whole
  part cannot lie on it);
* the tape's area L·w is at most the part's surface area (a tape on a surface does not overlap
  itself, so it covers at most the whole surface).

A long tape wound round a small cylinder as a helix keeps both (600 mm × 10 mm = 6000 mm² on a
cylinder R 20 mm, 100 mm long: 15 080 mm²); a unit mix-up breaks the second by the square of its
factor (10⁶ for metres, 645 for inches).  Units: mm, mm².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PartSize:
    """A mesh's size: bounding-box sides (3,) and surface area, mm and mm²."""

    sides_mm: np.ndarray
    area_mm2: float

    def scaled(self, factor: float) -> PartSize:
        return PartSize(self.sides_mm * factor, self.area_mm2 * factor * factor)

    @property
    def across_mm(self) -> float:
        """The largest bounding-box side, mm."""
        return float(np.max(self.sides_mm))


def part_size(vertices: np.ndarray, faces: np.ndarray) -> PartSize:
    """Bounding-box sides and surface area of a triangle mesh (mm)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    return PartSize(np.ptp(vertices, axis=0), float(area))


def size_mismatch(part: PartSize, length_mm: float, width_mm: float) -> str | None:
    """Why a tape of this length and width cannot lie on the part (the first bound broken), or
    None when it can."""
    if part.across_mm < width_mm:
        return f"is {part.across_mm:.4g} mm across, less than the tape's width ({width_mm:g} mm)"
    if length_mm * width_mm > part.area_mm2:
        return (f"is {part.across_mm:.4g} mm across with {part.area_mm2:.4g} mm² of surface, less than the "
                f"tape's own area ({length_mm:.4g} × {width_mm:g} mm = {length_mm * width_mm:.4g} mm²)")
    return None


def fitting_unit(part: PartSize, length_mm: float, width_mm: float, scales: dict[str, float]) -> str | None:
    """The unit of ``scales`` (name → factor on the mesh as read) with the smallest factor
    above 1 under which the tape fits the part, or None."""
    for name, factor in sorted(scales.items(), key=lambda kv: kv[1]):
        if factor > 1.0 and size_mismatch(part.scaled(factor), length_mm, width_mm) is None:
            return name
    return None

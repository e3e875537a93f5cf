"""The work cell file (YAML, mm and degrees): so far the draping roll.

```yaml
roll:
  radius: 25              # mm
  length: 60              # mm, axial
  layer_thickness: 5      # mm, compliant layer
  layer_stiffness: 1.5    # N/mm per mm of contact length
```
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
class Cell:
    roll: Roll
    source: str


def load_cell(path: Path | None = None) -> Cell:
    """Read and validate a cell file (the package's default cell if None)."""
    path = Path(path) if path is not None else DEFAULT_CELL
    try:
        data = yaml.safe_load(read_input_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError):
        raise InputError(f"{path}: not a valid YAML text file")
    f = _Fields(str(path))
    data = f.mapping(data, "", {"roll"}, {"roll"})
    r = f.mapping(data["roll"], "roll", {"radius", "length", "layer_thickness", "layer_stiffness"},
                  {"radius", "length", "layer_thickness", "layer_stiffness"})
    roll = Roll(radius_mm=f.number(r["radius"], "roll.radius", positive=True),
                length_mm=f.number(r["length"], "roll.length", positive=True),
                layer_thickness_mm=f.number(r["layer_thickness"], "roll.layer_thickness", nonnegative=True),
                layer_stiffness_n_per_mm2=f.number(r["layer_stiffness"], "roll.layer_stiffness", positive=True))
    if roll.layer_thickness_mm >= roll.radius_mm:
        f.fail("roll.layer_thickness", "must be smaller than roll.radius")
    return Cell(roll=roll, source=path.as_posix())

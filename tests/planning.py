"""Shared set-up of the start-pose and simulation tests: the dome-straight tape, planned."""

import shutil
from pathlib import Path

import yaml

from tapeplan.cli import main

ROOT = Path(__file__).resolve().parents[1]
#: A coarse search grid: enough for dome-straight, a few seconds on two workers.
GRID = ["--arm-angle-step", "30", "--roll-angle-max", "15", "--roll-angle-step", "15"]


def plan_dome_straight(out: Path, *extra: str) -> Path:
    """Copy the dome, map dome-straight as tape 't' and plan it with 2 workers; out/t.path.json."""
    shutil.copy(ROOT / "objects" / "dome.stl", out / "dome.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "dome-straight.yaml").read_text())
    tape["placement"]["object"] = "dome.stl"
    (out / "t.yaml").write_text(yaml.safe_dump(tape))
    assert main(["map", str(out / "t.yaml"), "--out", str(out)]) == 0
    assert main(["startpose", str(out / "t.path.json"), "--workers", "2", *extra, *GRID]) == 0
    return out / "t.path.json"

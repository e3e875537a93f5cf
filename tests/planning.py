"""Shared set-up of the start-pose and simulation tests: the dome-straight tape, planned."""

import shutil
from pathlib import Path

import yaml

from tapeplan.cli import main

ROOT = Path(__file__).resolve().parents[1]
#: A coarse search grid: enough for dome-straight, a few seconds on two workers.
GRID = ["--arm-angle-step", "30", "--roll-angle-max", "15", "--roll-angle-step", "15"]


def coarse_grid():
    """GRID as the search's record, for a test that calls the verb's function."""
    from tapeplan.robot.search import SearchGrid

    return SearchGrid(arm_angle_step_deg=30.0, roll_angle_max_deg=15.0, roll_angle_step_deg=15.0)


def plan_dome_straight(out: Path, *extra: str) -> Path:
    """Copy the dome, map dome-straight as tape 't' and plan it with one worker (no processes
    inside the test's: test_startpose plans it again with two and compares); out/t.path.json."""
    shutil.copy(ROOT / "objects" / "dome.stl", out / "dome.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "dome-straight.yaml").read_text())
    tape["placement"]["object"] = "dome.stl"
    (out / "t.yaml").write_text(yaml.safe_dump(tape))
    assert main(["map", str(out / "t.yaml"), "--out", str(out)]) == 0
    assert main(["startpose", str(out / "t.path.json"), "--workers", "1", *extra, *GRID]) == 0
    return out / "t.path.json"


def assert_at_least_as_good_as_naive(summary: dict) -> None:
    """Every part has a plan; where the naive single-IK start is feasible the chosen one is at
    least as good on every score (at its resolution) and better overall, or is the naive start
    itself (nothing better found: dome-arc.part1)."""
    from tapeplan.robot.search import OVERALL_TIE, SCORE_RESOLUTION, SCORE_SENSE

    for part in summary["parts"]:
        chosen, naive = part["chosen"]["scores"], part["naive"]
        assert (Path(part["plan_dir"]) / "plan.json").is_file()
        if naive["rejected"] is None:
            for key, sense in SCORE_SENSE.items():
                assert sense * (chosen[key] - naive["scores"][key]) >= -SCORE_RESOLUTION[key], (part["part"], key)
            if not part["chosen"]["candidate"]["naive"]:
                assert chosen["overall"] > naive["scores"]["overall"] + OVERALL_TIE, part["part"]


def plan_short_helix(out: Path, name: str = "h", length_mm: float = 60.0) -> Path:
    """A short geodesic on the bundled cylinder (copied to out/cyl.stl), mapped, planned on the
    coarse grid with one worker and simulated (``--ideal``): out/NAME.yaml, NAME.path.json, NAME.plan/ (with sim.json)."""
    shutil.copy(ROOT / "objects" / "cylinder_r80.stl", out / "cyl.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "cylinder-helix.yaml").read_text())
    tape.update(name=name, path={"segments": [{"line": length_mm}]})
    tape["placement"]["object"] = "cyl.stl"
    (out / f"{name}.yaml").write_text(yaml.safe_dump(tape))
    assert main(["map", str(out / f"{name}.yaml"), "--out", str(out)]) == 0
    assert main(["startpose", str(out / f"{name}.path.json"), "--workers", "1", *GRID]) == 0
    assert main(["simulate", str(out / f"{name}.plan"), "--ideal"]) == 0
    return out

"""Issue 6: examples/batch.sh plans a directory of tapes with the CLI alone and stops on the
first failure with that tape's exit code."""

import os
import subprocess
import sys
from pathlib import Path

import yaml

from planning import GRID, ROOT


def _batch(tapes: Path, out: Path) -> subprocess.CompletedProcess:
    # one search worker: the suite runs on every core already (the script's default is two)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               TAPEPLAN_STARTPOSE_ARGS=" ".join(GRID), TAPEPLAN_WORKERS="1")
    return subprocess.run(["sh", str(ROOT / "examples" / "batch.sh"), str(tapes), str(out)], env=env,
                          capture_output=True, text=True, timeout=900)


def test_batch_plans_every_tape_and_stops_at_a_broken_one(tmp_path):
    tapes = tmp_path / "tapes"
    tapes.mkdir()
    base = yaml.safe_load((ROOT / "tapes" / "cylinder-helix.yaml").read_text())
    base["placement"]["object"] = str(ROOT / "objects" / "cylinder_r80.stl")
    # One good tape: the loop over the directory goes on from a tape it planned to the next one
    # (each tape's map, startpose and simulate are the verbs' own, tested in their files).
    tape = dict(base, name="a", path={"segments": [{"line": 50}]})
    tape["placement"] = dict(base["placement"], start=[0, -80, 55.0])
    (tapes / "a.yaml").write_text(yaml.safe_dump(tape))
    # Sorted after a; the part's mesh is fine, the start is 1000 times too far (m for mm).
    broken = dict(tape, name="c")
    broken["placement"] = dict(base["placement"], start=[0, -80000, 55000])
    (tapes / "c.yaml").write_text(yaml.safe_dump(broken))

    run = _batch(tapes, tmp_path / "out")
    assert run.returncode == 2, run.stderr
    assert "batch: c: tapeplan map failed with exit code 2" in run.stderr
    assert run.stderr.count("error: ") == 1 and "c.yaml" in run.stderr
    rows = [line.split() for line in run.stdout.splitlines() if line.endswith("passed")]
    assert [r[:2] for r in rows] == [["a", "a"]]
    assert not any(p.name.startswith(("c.", ".c.")) for p in (tmp_path / "out").iterdir())

    (tapes / "c.yaml").unlink()
    again = _batch(tapes, tmp_path / "out")  # the work is done: every verb skips it
    assert again.returncode == 0, again.stderr
    assert "batch: 1 tapes planned and checked" in again.stdout
    assert again.stdout.count("passed") == 1

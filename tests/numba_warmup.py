"""The compiled functions' machine code made once for a session (tests/conftest.py runs this
before the xdist workers start when the numba cache is cold, as on a fresh clone).

tapeplan's numba functions are compiled on first call and cached (``cache=True``) in the
package's __pycache__; a fresh clone has no cache, so every process compiles what it calls
(measured: the 12-triangle plate's map takes 17.0 s of CPU cold against 1.5 s warm, its
start-pose search 26.6 s against 10.7 s).  Without this, each xdist worker compiles the same
functions for itself, and each test that runs the CLI in a subprocess before the cache is
written compiles them again.  Two processes, each calling one side of the pipeline on a small
part, fill the cache for all of them:

- ``geometry``: map (smooth model on the bundled dome, flat model on a box, the design model
  on STEP parts: planes, a cylinder, a B-spline panel when OpenCASCADE's bindings are there),
  unroll;
- ``robot``: a flat box's tape mapped, planned on the coarsest grid, simulated (the realistic
  plant and the ideal model).

Nothing here is asserted: a failure only means the tests compile what it missed.  Run by hand:
``python tests/numba_warmup.py`` (both sides, in parallel) or ``… geometry|robot DIR``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIDES = ("geometry", "robot")
#: Longest a side may take, s (it is only a head start for the tests).
TIMEOUT_S = 600.0


def _tape(where: Path, name: str, part: str, start, direction, length: float = 40.0) -> Path:
    import yaml

    doc = {"name": name, "width": 20, "path": {"segments": [{"line": length}]},
           "placement": {"object": part, "start": list(start), "direction": list(direction)}}
    (where / f"{name}.yaml").write_text(yaml.safe_dump(doc))
    return where / f"{name}.yaml"


def _box(where: Path) -> None:
    import trimesh

    box = trimesh.creation.box(extents=(200.0, 150.0, 10.0))
    box.apply_translation((0.0, 0.0, 5.0))
    box.export(where / "box.stl")


def geometry(where: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests" / "data"))
    import yaml

    from tapeplan.cli import main

    shutil.copy(ROOT / "objects" / "dome.stl", where / "dome.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "dome-mixed.yaml").read_text())
    tape["placement"]["object"] = "dome.stl"
    (where / "dome.yaml").write_text(yaml.safe_dump(tape))
    main(["map", str(where / "dome.yaml"), "--out", str(where)])
    main(["unroll", str(where / "demo.path.csv"), "--object", str(where / "dome.stl"), "-o",
          str(where / "u" / "d.yaml"), "--width", "12"])
    _box(where)
    main(["map", str(_tape(where, "flat", "box.stl", (-20, 0, 10), (1, 0, 0))), "--surface", "flat",
          "--out", str(where)])
    import importlib.util

    if importlib.util.find_spec("cascadio") is None:  # no STEP reader: no design model to compile
        return
    import make_step

    (where / "b.step").write_text(make_step.box_step(size=(100.0, 60.0, 40.0), origin=(-50.0, -30.0, 0.0)))
    main(["map", str(_tape(where, "plane", "b.step", (-20, 0, 40), (1, 0, 0))), "--out", str(where)])
    (where / "c.step").write_text(make_step.cylinder_step(radius=30.0, height=80.0))
    main(["map", str(_tape(where, "round", "c.step", (30, 0, 40), (0, 0, 1), 30.0)), "--out", str(where)])
    try:
        make_step.panel_step(where / "p.step")
    except ImportError:  # no OpenCASCADE bindings: no free-form faces to evaluate
        return
    start = (-20.0, 0.0, make_step.panel_height(-20.0, 0.0))
    main(["map", str(_tape(where, "panel", "p.step", start, (1, 0, 0), 30.0)), "--out", str(where)])


def robot(where: Path) -> None:
    from tapeplan.cli import main

    _box(where)
    main(["map", str(_tape(where, "t", "box.stl", (-60, -30, 10), (1, 0, 0), 80.0)), "--surface", "flat",
          "--out", str(where)])
    main(["startpose", str(where / "t.path.json"), "--workers", "1", "--arm-angle-step", "180",
          "--roll-angle-max", "0"])
    main(["simulate", str(where / "t.plan")])


def run_both() -> None:
    """Both sides at once, each in its own process and directory; their output is dropped."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    with tempfile.TemporaryDirectory(prefix="tapeplan-warmup-") as tmp:
        runs = [subprocess.Popen([sys.executable, __file__, side, str(Path(tmp) / side)], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for side in SIDES]
        for run in runs:
            try:
                run.wait(timeout=TIMEOUT_S)
            except subprocess.TimeoutExpired:
                run.kill()
                run.wait()


def numba_cache_is_cold() -> bool:
    """True when a module of tapeplan with cached numba functions has no cache index at least
    as new as its source (numba's index records the source's time stamp; a stale one is redone)."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return False
    elsewhere = os.environ.get("NUMBA_CACHE_DIR")  # numba's own cache directory, by source path below it
    for source in sorted((ROOT / "tapeplan").rglob("*.py")):
        if "cache=True" not in source.read_text():
            continue
        stamp = source.stat().st_mtime
        indexes = (Path(elsewhere).rglob(f"{source.stem}.*.nbi") if elsewhere
                   else (source.parent / "__pycache__").glob(f"{source.stem}.*.nbi"))
        if not any(index.stat().st_mtime >= stamp for index in indexes):
            return True
    return False


if __name__ == "__main__":
    if len(sys.argv) == 1:
        run_both()
    else:
        directory = Path(sys.argv[2])
        directory.mkdir(parents=True, exist_ok=True)
        {"geometry": geometry, "robot": robot}[sys.argv[1]](directory)

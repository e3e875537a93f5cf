"""Wall time of ``tapeplan view`` against the base commit (run: python bench/bench_view.py [N] [TARGET ...]).

Each TARGET (a map manifest NAME.path.json or a plan directory NAME.plan/) is viewed (GLB and
PNG, ``--force``) in fresh processes by this tree and by the base commit (bench/base_commit.py),
N rounds round-robin in this run (default 3); the medians, their ratio and view's own stage
times (``--json``: build, GLB, PNG) are printed.  Without targets: the bundled sphere-straight
tape mapped and planned (coarse grid) into a temporary directory, both its manifest and its plan.
Issue 22's target: at most 3 s for a plan.  Nothing here is asserted.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from base_commit import BASE_COMMIT, base_tree, env_with

ROOT = Path(__file__).resolve().parents[1]


def view(tree: Path, target: Path, out: Path) -> tuple[float, dict]:
    t = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "tapeplan", "view", str(target), "--out", str(out), "--force",
                           "--json"], check=True, capture_output=True, text=True, cwd=tree, env=env_with(tree))
    return time.perf_counter() - t, json.loads(done.stdout).get("timings", {})


def bench(targets: list[Path], n: int, tmp: Path) -> None:
    trees = {"this tree": ROOT, f"base {BASE_COMMIT}": base_tree()}
    for target in targets:
        outs = {label: tmp / f"view-{k}" for k, label in enumerate(trees)}
        for label, tree in trees.items():
            view(tree, target, outs[label])  # warm-up: file cache, numba's caches
        walls = {label: [] for label in trees}
        stages = {}
        for _ in range(n):
            for label, tree in trees.items():
                wall, stages[label] = view(tree, target, outs[label])
                walls[label].append(wall)
        med = {label: statistics.median(w) for label, w in walls.items()}
        print(f"view {target}:")
        for label in trees:
            print(f"  {label:16s} {med[label]:7.2f} s median of {n} (whole process); stages {stages[label]}")
        a, b = med.values()
        print(f"  this tree / base = {a / b:.2f}")


def demo_targets(tmp: Path) -> list[Path]:
    """The bundled sphere-straight tape's manifest and plan, made in ``tmp``."""
    sys.path.insert(0, str(ROOT))
    from tapeplan.robot.search import SearchGrid
    from tapeplan.verbs.map import run_map
    from tapeplan.verbs.startpose import run_startpose

    run_map(ROOT / "tapes" / "sphere-straight.yaml", out_dir=tmp)
    run_startpose(tmp / "sphere-straight.path.json", out_dir=tmp, grid=SearchGrid(30, 15, 15), workers=1)
    return [tmp / "sphere-straight.path.json", tmp / "sphere-straight.plan"]


def main(argv: list[str]) -> None:
    n = int(argv[0]) if argv and argv[0].isdigit() else 3
    targets = [Path(a).resolve() for a in argv[1 if argv and argv[0].isdigit() else 0:]]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bench(targets or demo_targets(tmp), n, tmp)


if __name__ == "__main__":
    main(sys.argv[1:])

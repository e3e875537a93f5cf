"""Benchmark of the start-pose search (run: python bench/bench_startpose.py).

A 300 mm tape on the bundled cylinder (a geodesic helix, one part, so one search) is
mapped, then the whole candidate search of the default grid (plus its refinement) is
timed with 1 and 2 worker processes, in this process.  Reference in the same process:
the bare pinocchio cost of the same number of path samples (forward kinematics and a
frame Jacobian per sample), i.e. the floor any Python-driven kinematic simulation has.

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import functools
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.formats.mesh_file import load_mesh
    from tapeplan.formats.path_document import read_path_document
    from tapeplan.robot.search import SearchGrid, search
    from tapeplan.verbs.map import run_map
    from tapeplan.verbs.startpose import SEARCH_WORKER, search_context

    with tempfile.TemporaryDirectory() as tmp:
        tape = yaml.safe_load((ROOT / "tapes" / "cylinder-helix.yaml").read_text())
        tape["name"] = "helix300"
        tape["path"]["segments"] = [{"line": 300}]
        tape["placement"]["object"] = str(ROOT / "objects" / "cylinder_r80.stl")
        (Path(tmp) / "t.yaml").write_text(yaml.safe_dump(tape))
        run_map(Path(tmp) / "t.yaml", out_dir=Path(tmp))
        manifest = read_path_document(Path(tmp) / "helix300.path.json")
        assert len(manifest.parts) == 1
        mesh = load_mesh(manifest.object.source)
        factory = functools.partial(search_context, manifest.parts[0].controller_path, mesh, load_cell())
        ctx = factory()
        grid = SearchGrid()
        rates = {}
        for workers in (1, 2):
            t = time.perf_counter()
            results = search(ctx, grid, workers, factory, preload=(SEARCH_WORKER,))
            dt = time.perf_counter() - t
            n, feasible = len(results), sum(r.feasible for r in results)
            started = sum(r.q_start is not None for r in results)
            rates[workers] = n / dt
            print(f"search, {workers} worker(s): {n} candidates ({started} with a start pose, {feasible} feasible) "
                  f"in {dt:.2f} s = {n / dt:.1f} candidates/s")
        print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x")
        # Reference: pinocchio alone for every sample the simulated candidates visit.
        import pinocchio as pin

        robot = ctx.robot
        samples = len(ctx.targets)
        data = robot.model.createData()
        q = robot.q_upper * 0.3
        t = time.perf_counter()
        for _ in range(samples * 50):
            pin.framesForwardKinematics(robot.model, data, q)
            pin.computeFrameJacobian(robot.model, data, q, robot.flange_frame, pin.ReferenceFrame.LOCAL)
        per_candidate = (time.perf_counter() - t) / 50
        full = [r for r in results if r.feasible]
        t = time.perf_counter()
        from tapeplan.robot.search import candidates, evaluate

        cands = {c.index: c for c in candidates(grid)}
        sample = [cands[r.candidate.index] for r in full[:40] if r.candidate.index in cands]
        for c in sample:
            evaluate(ctx, c)
        per_feasible = (time.perf_counter() - t) / max(len(sample), 1)
        print(f"one feasible candidate ({samples} samples of the 300 mm path): {per_feasible * 1000:.1f} ms; "
              f"pinocchio FK + Jacobian alone for those samples: {per_candidate * 1000:.2f} ms "
              f"(ratio {per_feasible / per_candidate:.1f}x)")


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the start-pose search (run: python bench/bench_startpose.py [TAPE.yaml ...]).

Issue 22's target first (>= 500 candidates/s with 2 workers): the whole search of the default
grid with 2 workers in fresh processes, this tree and the base commit START_POSE_BASE
(bench/base_commit.py) back to back, on the bench cylinder below, on a synthetic freeform CAD
part of ~50k triangles (a jittered height field closed by a flat underside, tests/shapes.py) and
on every TAPE.yaml given (a real part's tape, e.g. hood-arc.yaml beside hood.stp); each with
the ratio of the two rates and whether both found the same results (a digest of every
candidate's start, scores and rejection; where it differs, how many candidates agree in start,
rejection and clearance pair, how far their scores are apart and whether both choose the same
start: ``agreement``); then the same search with 1 worker in CPU time
(``time.process_time``: on a shared machine the wall time swings with its load, the CPU time
much less).  Then the measurements below, in this process.

A 300 mm tape on the bundled cylinder (a geodesic helix, one part, so one search) is
mapped, then the whole candidate search of the default grid (plus its refinement) is
timed with 1 and 2 worker processes, in this process.  Reference in the same process:
the bare pinocchio cost of the same number of path samples (forward kinematics and a
frame Jacobian per sample), i.e. the floor any Python-driven kinematic simulation has.

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
#: The commit the start-pose search's speed is compared with (main before the mesh bounds).
START_POSE_BASE = "863f80a"

#: Run in a fresh process with a tree on PYTHONPATH: the search of every part of a mapped tape
#: with 2 workers (on a coarse grid, the first part only, with a second argument "warm-up": the
#: tree's numba kernels compiled and cached); prints {"candidates", "seconds", "digest"} as JSON.
_SEARCH_RUN = """
import functools, hashlib, json, sys, time
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import read_path_document, resolve_mesh
from tapeplan.robot.search import SearchGrid, choose, search
from tapeplan.verbs.startpose import SEARCH_WORKER, search_context
from pathlib import Path
manifest = read_path_document(Path(sys.argv[1]))
ref = manifest.object
mesh = load_mesh(resolve_mesh(ref, Path(sys.argv[1])), units=ref.units, flip_normals=ref.flip_normals,
                 step_tolerance_mm=ref.step_tolerance_mm)
warm, cpu = sys.argv[2:] == ["warm-up"], sys.argv[2:] == ["cpu"]
grid = SearchGrid(arm_angle_step_deg=120.0, roll_angle_max_deg=0.0) if warm else SearchGrid()
n, seconds, digest, each, chosen = 0, 0.0, hashlib.sha256(), [], []
for part in manifest.parts[:1] if warm else manifest.parts:
    factory = functools.partial(search_context, part.controller_path, mesh, load_cell())
    ctx = factory()
    if cpu:  # one worker, this process: its CPU time (the waits for a core left out)
        search(ctx, SearchGrid(arm_angle_step_deg=120.0, roll_angle_max_deg=0.0), 1)  # the world built, kernels warm
        t = time.process_time()
        results = search(ctx, grid, 1)
        seconds += time.process_time() - t
    else:
        t = time.perf_counter()
        results = search(ctx, grid, 2, factory, preload=(SEARCH_WORKER,))
        seconds += time.perf_counter() - t
    n += len(results)
    for r in results:
        digest.update(repr((r.candidate, None if r.q_start is None else r.q_start.tolist(), r.scores, r.reason,
                            r.shortfall)).encode())
        s, f = r.scores, r.shortfall
        each.append({"candidate": repr(r.candidate), "q": None if r.q_start is None else r.q_start.tolist(),
                     "reason": r.reason, "pair": None if s is None else s.clearance_pair,
                     "numbers": ([] if s is None else [s.clearance_mm, s.joint_reserve_rad, s.peak_joint_speed,
                                                       s.peak_joint_acceleration, s.manipulability, s.overall])
                                + ([] if f is None or f.amount is None else [f.amount, f.progress])})
    best = choose(results)
    chosen.append(None if best is None else [repr(best.candidate), best.q_start.tolist()])
print(json.dumps({"candidates": n, "seconds": seconds, "digest": digest.hexdigest(), "each": each,
                  "chosen": chosen}))
"""


def _freeform_tape(where: Path) -> Path:
    """A closed freeform CAD-style part of ~50k triangles (the jittered height field of
    tests/shapes.py, 240 × 180 mm, closed below) with a 150 mm line across its crown."""
    import importlib.util

    import numpy as np
    import trimesh

    spec = importlib.util.spec_from_file_location("shapes", ROOT / "tests" / "shapes.py")
    shapes = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT / "tests"))
    spec.loader.exec_module(shapes)
    top = shapes.height_field(nx=159, ny=159)
    v, f = np.asarray(top.vertices), np.asarray(top.faces)
    # close it: the rim dropped to z = -20 mm and a flat underside of two triangles per rim edge fan
    solid = trimesh.Trimesh(v, f, process=False)
    edges = trimesh.grouping.group_rows(solid.edges_sorted, require_count=1)
    rim = solid.edges[edges]
    low = v.copy()
    low[:, 2] = -20.0
    n = len(v)
    sides = [(a, b, n + b) for a, b in rim] + [(a, n + b, n + a) for a, b in rim]
    centre = len(v) * 2
    bottom = [(n + b, n + a, centre) for a, b in rim]
    verts = np.vstack((v, low, [[0.0, 0.0, -20.0]]))
    part = trimesh.Trimesh(verts, np.vstack((f, sides, bottom)), process=True)
    part.fix_normals()
    part.export(where / "freeform.stl")
    doc = {"name": "freeform", "width": 20, "path": {"segments": [{"line": 150}]},
           "placement": {"object": "freeform.stl", "start": [-75, 0, 70], "tolerance": 60, "direction": [1, 0, 0]}}
    (where / "freeform.yaml").write_text(yaml.safe_dump(doc))
    return where / "freeform.yaml"


def _cylinder_tape(where: Path) -> Path:
    """The bench cylinder's tape: a 300 mm geodesic helix on the bundled cylinder (one part)."""
    tape = yaml.safe_load((ROOT / "tapes" / "cylinder-helix.yaml").read_text())
    tape["name"] = "helix300"
    tape["path"]["segments"] = [{"line": 300}]
    tape["placement"]["object"] = str(ROOT / "objects" / "cylinder_r80.stl")
    (where / "helix300.yaml").write_text(yaml.safe_dump(tape))
    return where / "helix300.yaml"


def agreement(base: dict, this: dict) -> str:
    """How two searches' results agree where their digests differ (python-fcl's GJK clearances
    move by up to ~1e-6 m with the last bits of a pose): candidates with the same grid point,
    start and rejection and clearance pair, the largest relative difference of their scores and
    shortfalls, and whether both choose the same start."""
    same, worst = 0, 0.0
    for a, b in zip(base["each"], this["each"]):
        if (a["candidate"], a["q"], a["reason"], a["pair"]) == (b["candidate"], b["q"], b["reason"], b["pair"]) \
                and len(a["numbers"]) == len(b["numbers"]):
            same += 1
            for x, y in zip(a["numbers"], b["numbers"]):
                worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-300) if x != y else 0.0)
    return (f"{same} of {len(base['each'])} candidates alike (start, rejection, clearance pair; "
            f"scores within {worst:.1e} relative); same chosen start: {base['chosen'] == this['chosen']}")


def against_base(tapes: list[Path]) -> None:
    """Each tape mapped (this tree), then its whole search with 2 workers in a fresh process of
    the base commit and of this tree, back to back; rates, ratio, same results or not."""
    from base_commit import base_tree, env_with

    trees = {f"base {START_POSE_BASE}": base_tree(START_POSE_BASE), "this tree": ROOT}
    with tempfile.TemporaryDirectory() as tmp:
        for tape in tapes:
            out = Path(tmp) / tape.stem
            done = subprocess.run([sys.executable, "-m", "tapeplan", "map", str(tape), "--out", str(out), "--json"],
                                  capture_output=True, text=True, cwd=ROOT, env=env_with(ROOT))
            if done.returncode != 0:
                print(f"{tape.name}: map failed: {done.stderr.strip()}")
                continue
            path_json = next(out.glob("*.path.json"))
            if tape == tapes[0]:
                for tree in trees.values():
                    subprocess.run([sys.executable, "-c", _SEARCH_RUN, str(path_json), "warm-up"], capture_output=True,
                                   cwd=tree, env=env_with(tree))
            for mode, what in (([], "2 workers, wall time"), (["cpu"], "1 worker, CPU time")):
                runs = {}
                for label, tree in trees.items():
                    run = subprocess.run([sys.executable, "-c", _SEARCH_RUN, str(path_json), *mode],
                                         capture_output=True, text=True, cwd=tree, env=env_with(tree))
                    if run.returncode != 0:
                        print(f"{tape.name}, {label}: search failed: {run.stderr.strip()[-400:]}")
                        break
                    runs[label] = json.loads(run.stdout.strip().splitlines()[-1])
                    r = runs[label]
                    print(f"{tape.name}, {label}: {r['candidates']} candidates in {r['seconds']:.2f} s = "
                          f"{r['candidates'] / r['seconds']:.1f} candidates/s ({what})")
                if len(runs) == 2:
                    base, this = runs.values()
                    ratio = (this["candidates"] / this["seconds"]) / (base["candidates"] / base["seconds"])
                    print(f"{tape.name}: this tree / base = {ratio:.2f}x ({what}); "
                          f"same results: {base['digest'] == this['digest']}; {agreement(base, this)}")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        given = [Path(a).resolve() for a in sys.argv[1:]]
        against_base([_cylinder_tape(Path(tmp)), _freeform_tape(Path(tmp))] + given)
    in_process()


def in_process() -> None:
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

"""The fixed cost of a call, as a batch script feels it (run: python bench/bench_startup.py [N [BASE]]).

1. Issue 22's target: whole-process wall time of a small ``tapeplan map --surface flat`` (the
   bundled sphere-straight tape: a 120 mm geodesic on the 20,480-face sphere), of the same map
   run again on its own outputs (inputs unchanged: the work skipped) and of ``tapeplan map
   --help`` against the bare imports of numpy, scipy, trimesh and yaml (the least any such call
   pays), for the working tree and for the base commit (BASE, default bench/base_commit.py's),
   all in fresh processes N times round-robin in this run; medians and ratios of the wall times
   and of the CPU times (user + system; less moved by the machine's other processes).  Twice:
   with Python's bytecode cache (.pyc files written and used, as an installed package has them)
   and without it (``PYTHONDONTWRITEBYTECODE=1``: every tapeplan module compiled from source).
2. Against a reference script that does the least the same job needs: start Python, load the
   same mesh with trimesh and trace the same geodesic with potpourri3d (geometry-central).
3. map's own stage times and where the import time goes (``python -X importtime``, the largest
   of tapeplan's own modules and of the libraries).

Nothing here is asserted.
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TAPE = ROOT / "tapes" / "sphere-straight.yaml"
MESH = ROOT / "objects" / "sphere_r100.stl"

REFERENCE = """
import sys
import numpy as np
import potpourri3d as pp3d
import trimesh

mesh = trimesh.load(sys.argv[1], force="mesh")
start = np.array([61.237, -61.237, 50.0])
direction = np.array([0.0, 0.6, 1.0])
face = int(np.argmin(np.linalg.norm(mesh.triangles_center - start, axis=1)))
n = mesh.face_normals[face]
d = direction - (direction @ n) * n
tri = mesh.triangles[face]
bary = trimesh.triangles.points_to_barycentric(tri[None], start[None])[0]
tracer = pp3d.GeodesicTracer(mesh.vertices, mesh.faces)
path = tracer.trace_geodesic_from_face(face, bary, 120.0 * d / np.linalg.norm(d))
np.savetxt(sys.argv[2], path, delimiter=",")
"""


def run(cmd: list[str], env: dict | None = None) -> float:
    return run_timed(cmd, env)[0]


def run_timed(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """(wall time, CPU time: user + system of the process and its children), s."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    # cwd: the tree run (``-m`` puts the working directory first on sys.path)
    subprocess.run(cmd, check=True, capture_output=True, cwd=(env or {}).get("PYTHONPATH", ROOT), env=env)
    wall = time.perf_counter() - t
    d = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (d.ru_utime - c.ru_utime) + (d.ru_stime - c.ru_stime)


BARE = [sys.executable, "-c", "import numpy, scipy, trimesh, yaml"]


def against_base(n: int, tmp: str, base: str | None = None) -> None:
    """Issue 22's startup target: map and map --help against the bare imports, head and base."""
    from base_commit import BASE_COMMIT, base_tree, env_with

    base = base or BASE_COMMIT
    trees = {"this tree": ROOT, f"base {base}": base_tree(base)}
    for bytecode in (True, False):
        cmds = {"bare imports of numpy, scipy, trimesh, yaml": (BARE, env_with(ROOT, bytecode))}
        for label, tree in trees.items():
            env = env_with(tree, bytecode)
            out = str(Path(tmp) / label.replace(" ", "_"))
            flat_map = [sys.executable, "-m", "tapeplan", "map", str(TAPE), "--surface", "flat", "--out", out]
            cmds[f"map --surface flat, {label}"] = (flat_map + ["--force"], env)
            # the same call again on its own outputs: a batch script's rerun, the work skipped
            cmds[f"map, inputs unchanged, {label}"] = (flat_map, env)
            cmds[f"map --help, {label}"] = ([sys.executable, "-m", "tapeplan", "map", "--help"], env)
        for cmd, env in cmds.values():
            run(cmd, env)  # warm the file cache, numba's caches and (with bytecode) the .pyc files
        times = {k: [] for k in cmds}
        for _ in range(n):
            for k, (cmd, env) in cmds.items():
                times[k].append(run_timed(cmd, env))
        # wall time (the target's measure) and CPU time (less moved by the machine's other processes)
        med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in times.items()}
        bare = next(iter(med.values()))
        print(f"startup, {'with' if bytecode else 'without'} the bytecode cache (median of {n}, round-robin; "
              f"wall time, CPU time):")
        for k, (w, c) in med.items():
            print(f"  {k:55s} {w:6.3f} s  {w / bare[0]:5.2f}x the bare imports; CPU {c:6.3f} s  {c / bare[1]:5.2f}x")
        for verb in ("map --surface flat", "map, inputs unchanged", "map --help"):
            (a, ac), (b, bc) = (med[f"{verb}, {label}"] for label in trees)
            print(f"  {verb}: this tree / base = {a / b:.2f} (CPU {ac / bc:.2f})")


def main(n: int = 7, base: str | None = None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        against_base(n, tmp, base)
        ref = Path(tmp) / "reference.py"
        ref.write_text(REFERENCE)
        ours = [sys.executable, "-m", "tapeplan", "map", str(TAPE), "--surface", "flat", "--out", tmp, "--force"]
        theirs = [sys.executable, str(ref), str(MESH), str(Path(tmp) / "ref.csv")]
        run(ours), run(theirs)  # warm the file cache and numba's cache
        t_ours, t_ref = [], []
        for _ in range(n):
            t_ours.append(run(ours))
            t_ref.append(run(theirs))
        a, b = statistics.median(t_ours), statistics.median(t_ref)
        print(f"tapeplan map --surface flat (whole process): {a:.3f} s median of {n}")
        print(f"trimesh + potpourri3d script (whole process): {b:.3f} s median of {n}")
        print(f"ratio: {a / b:.2f}")
        done = subprocess.run(ours + ["--json"], check=True, capture_output=True, text=True, cwd=ROOT)
        stages = json.loads(done.stdout)["timings"]
        print("map's stages (s): " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items()))
        # the imports of the whole call: the verb's modules are imported as it runs
        imp = subprocess.run([sys.executable, "-X", "importtime"] + ours[1:], capture_output=True, text=True,
                             cwd=ROOT).stderr
        rows = []
        for line in imp.splitlines():
            fields = line.removeprefix("import time:").split("|")
            if line.startswith("import time:") and len(fields) == 3 and fields[1].strip().isdigit():
                name = fields[2].rstrip()
                rows.append((int(fields[1]), name.strip(), (len(name) - len(name.lstrip()) - 1) // 2))
        top = [(c, m) for c, m, _ in rows if m.count(".") <= 1 or m.startswith("tapeplan")]
        total = sum(c for c, _, depth in rows if depth == 0)
        print(f"imports of map --surface flat: {total / 1e6:.3f} s; largest (cumulative s):")
        for cum, name in sorted(top, reverse=True)[:12]:
            print(f"  {cum / 1e6:7.3f}  {name}")
        from base_commit import env_with

        split = [statistics.median(v) for v in zip(*(json.loads(subprocess.run(
            [sys.executable, "-c", SPLIT, str(TAPE), tmp], check=True, capture_output=True, text=True,
            cwd=ROOT, env=env_with(ROOT, bytecode=True)).stdout.splitlines()[-1]) for _ in range(3)))]
        print("beyond the bare imports, in one process (CPU s, median of 3; bytecode cache on): "
              + ", ".join(f"{k} {v:.3f}" for k, v in zip(SPLIT_STEPS, split)))


#: What a small flat map costs beyond the bare imports, step by step in one process (CPU time).
SPLIT_STEPS = ("bare imports", "typer", "pydantic (typer's parameter adapters)", "tapeplan.cli", "numba's import",
               "numba's first cached kernel (its target context)", "tapeplan's modules of map", "the call")
SPLIT = """
import json, sys, time
marks = [time.process_time()]
import numpy, scipy, trimesh, yaml; marks.append(time.process_time())
import typer; marks.append(time.process_time())
import typer._adapters; marks.append(time.process_time())
import tapeplan.cli; marks.append(time.process_time())
import numba; marks.append(time.process_time())
from tapeplan.geometry.mesh_sorts import stable_argsort_small
stable_argsort_small(numpy.arange(3), 3); marks.append(time.process_time())
import tapeplan.verbs.map, tapeplan.formats.mesh_file, tapeplan.geometry.mapping, tapeplan.path.stage
import tapeplan.robot.mounting, tapeplan.geometry.flat; marks.append(time.process_time())
assert tapeplan.cli.main(["map", sys.argv[1], "--surface", "flat", "--out", sys.argv[2], "--force"]) == 0
marks.append(time.process_time())
print(json.dumps([b - a for a, b in zip(marks, marks[1:])]))  # the last line of stdout
"""

if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7, sys.argv[2] if len(sys.argv) > 2 else None)

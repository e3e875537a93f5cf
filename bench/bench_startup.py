"""The fixed cost of a call, as a batch script feels it (run: python bench/bench_startup.py [N]).

1. Issue 22's target: whole-process wall time of a small ``tapeplan map --surface flat`` (the
   bundled sphere-straight tape: a 120 mm geodesic on the 20,480-face sphere) and of
   ``tapeplan map --help`` against the bare imports of numpy, scipy, trimesh and yaml (the least
   any such call pays), for the working tree and for the base commit (bench/base_commit.py),
   all in fresh processes N times round-robin in this run; medians and ratios.  Twice: with
   Python's bytecode cache (.pyc files written and used, as an installed package has them) and
   without it (``PYTHONDONTWRITEBYTECODE=1``: every tapeplan module compiled from source).
2. Against a reference script that does the least the same job needs: start Python, load the
   same mesh with trimesh and trace the same geodesic with potpourri3d (geometry-central).
3. map's own stage times and where the import time goes (``python -X importtime``, the largest
   of tapeplan's own modules and of the libraries).

Nothing here is asserted.
"""

from __future__ import annotations

import json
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
    t = time.perf_counter()
    # cwd: the tree run (``-m`` puts the working directory first on sys.path)
    subprocess.run(cmd, check=True, capture_output=True, cwd=(env or {}).get("PYTHONPATH", ROOT), env=env)
    return time.perf_counter() - t


BARE = [sys.executable, "-c", "import numpy, scipy, trimesh, yaml"]


def against_base(n: int, tmp: str) -> None:
    """Issue 22's startup target: map and map --help against the bare imports, head and base."""
    from base_commit import BASE_COMMIT, base_tree, env_with

    trees = {"this tree": ROOT, f"base {BASE_COMMIT}": base_tree()}
    for bytecode in (True, False):
        cmds = {"bare imports of numpy, scipy, trimesh, yaml": (BARE, env_with(ROOT, bytecode))}
        for label, tree in trees.items():
            env = env_with(tree, bytecode)
            out = str(Path(tmp) / label.replace(" ", "_"))
            cmds[f"map --surface flat, {label}"] = (
                [sys.executable, "-m", "tapeplan", "map", str(TAPE), "--surface", "flat", "--out", out, "--force"], env)
            cmds[f"map --help, {label}"] = ([sys.executable, "-m", "tapeplan", "map", "--help"], env)
        for cmd, env in cmds.values():
            run(cmd, env)  # warm the file cache, numba's caches and (with bytecode) the .pyc files
        times = {k: [] for k in cmds}
        for _ in range(n):
            for k, (cmd, env) in cmds.items():
                times[k].append(run(cmd, env))
        med = {k: statistics.median(v) for k, v in times.items()}
        bare = next(iter(med.values()))
        print(f"startup, {'with' if bytecode else 'without'} the bytecode cache (median of {n}, round-robin):")
        for k, v in med.items():
            print(f"  {k:55s} {v:6.3f} s  {v / bare:5.2f}x the bare imports")
        for verb in ("map --surface flat", "map --help"):
            a, b = (med[f"{verb}, {label}"] for label in trees)
            print(f"  {verb}: this tree / base = {a / b:.2f}")


def main(n: int = 7) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        against_base(n, tmp)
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
        imp = subprocess.run([sys.executable, "-X", "importtime", "-c", "import tapeplan.cli, tapeplan.verbs.map"],
                             capture_output=True, text=True, cwd=ROOT).stderr
        rows = []
        for line in imp.splitlines():
            fields = line.removeprefix("import time:").split("|")
            if line.startswith("import time:") and len(fields) == 3 and fields[1].strip().isdigit():
                rows.append((int(fields[1]), fields[2].strip()))
        top = [r for r in rows if r[1].count(".") <= 1 or r[1].startswith("tapeplan")]
        total = max(c for c, _ in rows)
        print(f"imports of the CLI and map: {total / 1e6:.3f} s; largest (cumulative s):")
        for cum, name in sorted(top, reverse=True)[:12]:
            print(f"  {cum / 1e6:7.3f}  {name}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)

"""The fixed cost of a call, as a batch script feels it (run: python bench/bench_startup.py).

Whole-process wall time of ``tapeplan map --surface flat`` on a small part (the bundled
sphere-straight tape: a 120 mm geodesic on the 20,480-face sphere) against a reference script
that does the least the same job needs: start Python, load the same mesh with trimesh and trace
the same geodesic with potpourri3d (geometry-central).  Both run N times back to back in fresh
processes; the medians and their ratio are printed, with map's own stage times and where the
import time goes (``python -X importtime``, the ten largest of tapeplan's own modules and of
the libraries).  Nothing here is asserted.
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


def run(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t


def main(n: int = 7) -> None:
    with tempfile.TemporaryDirectory() as tmp:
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

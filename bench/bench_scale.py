"""Scale: map tapes up to 2 m long on cylinder meshes of up to 2M faces; peak memory and how
the time grows.

    python bench/bench_scale.py [--sizes 125000,500000,2000000] [--lengths 500,2000] [--surface flat]

Each run is a fresh process (so its peak RSS is its own) mapping a geodesic helix (20° pitch)
on a prism cylinder R 150 mm, 1 m high.  It prints, per mesh and tape: faces crossed, the
stage times, the mapping time per face crossed (the tracer's cost: it should stay flat as the
mesh and the tape grow), loading time per face of the mesh, and the peak RSS.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
from tapeplan.verbs.map import run_map
s = run_map(sys.argv[1], out_dir=sys.argv[2], surface=sys.argv[3], force=True)
print(json.dumps({"timings": s["timings"], "faces_crossed": s["faces_crossed"], "length_mm": s["length_mm"],
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def cylinder_stl(path: Path, faces: int, radius=150.0, height=1000.0) -> None:
    """A closed-side prism cylinder (open ends) with about ``faces`` faces, squarish quads."""
    import trimesh

    bands = max(1, round(math.sqrt(faces / 2 * height / (2 * math.pi * radius))))
    sections = max(8, round(faces / 2 / bands))
    a = 2 * np.pi * np.arange(sections) / sections
    z = np.linspace(0, height, bands + 1)
    verts = np.column_stack((np.tile(radius * np.cos(a), bands + 1), np.tile(radius * np.sin(a), bands + 1),
                             np.repeat(z, sections)))
    j, k = np.meshgrid(np.arange(bands), np.arange(sections), indexing="ij")
    v00 = (j * sections + k).ravel()
    v01 = (j * sections + (k + 1) % sections).ravel()
    v10 = v00 + sections
    v11 = v01 + sections
    tri = np.concatenate([np.column_stack((v00, v01, v11)), np.column_stack((v00, v11, v10))])
    trimesh.Trimesh(verts, tri, process=False).export(path)


def tape_yaml(path: Path, mesh: Path, length_mm: float) -> None:
    pitch = math.radians(20.0)
    path.write_text(
        f"name: helix\nwidth: 25\npath:\n  segments:\n    - line: {length_mm}\n"
        f"placement:\n  object: {mesh.as_posix()}\n  start: [150, 0, 100]\n  tolerance: 2\n"
        f"  direction: [0, {math.cos(pitch):.6f}, {math.sin(pitch):.6f}]\n")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="125000,500000,2000000")
    ap.add_argument("--lengths", default="500,2000")
    ap.add_argument("--surface", default="flat")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="tapeplan-scale-"))
    rows = []
    for faces in (int(v) for v in args.sizes.split(",")):
        mesh = work / f"cyl{faces}.stl"
        cylinder_stl(mesh, faces)
        for length in (float(v) for v in args.lengths.split(",")):
            tape = work / "t.yaml"
            tape_yaml(tape, mesh, length)
            out = subprocess.run([sys.executable, "-c", CHILD, str(tape), str(work / "out"), args.surface],
                                 capture_output=True, text=True, check=True, cwd=ROOT)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            t = r["timings"]
            rows.append((faces, length, r["faces_crossed"], t["load_s"], t["map_s"], t["controller_path_s"],
                         r["peak_rss_mb"]))
            print(f"{faces:>9} faces  {length:6.0f} mm  crossed {r['faces_crossed']:6d}  load {t['load_s']:6.2f} s "
                  f"({1e6 * t['load_s'] / faces:.1f} µs/face)  map {t['map_s']:6.3f} s "
                  f"({1e6 * t['map_s'] / r['faces_crossed']:.0f} µs/face crossed)  controller path "
                  f"{t['controller_path_s']:6.2f} s  peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)
    print("\n| mesh faces | tape (mm) | faces crossed | load (s) | load per mesh face (µs) | map (s) | "
          "map per face crossed (µs) | controller path (s) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for faces, length, crossed, load, mp, cp, rss in rows:
        print(f"| {faces:,} | {length:.0f} | {crossed:,} | {load:.2f} | {1e6 * load / faces:.1f} | {mp:.3f} | "
              f"{1e6 * mp / crossed:.0f} | {cp:.2f} | {rss:.0f} |")


if __name__ == "__main__":
    main()

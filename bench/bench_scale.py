"""Scale: map tapes up to 2 m long on cylinder meshes of up to 2M faces; peak memory and how
the time grows; issue 22's large-part target against trimesh.load and the base commit.

    python bench/bench_scale.py [--sizes 125000,500000,2000000] [--lengths 500,2000] [--surface flat]
                                [--base 863f80a] [--rounds 1]

Each run is a fresh process (so its peak RSS is its own) mapping a geodesic helix (20° pitch)
on a prism cylinder R 150 mm, 1 m high.  It prints, per mesh and tape: faces crossed, the
stage times (the surface model's build, ``model_s``, is map's time outside its stages), the
mapping time per face crossed (the tracer's cost: it should stay flat as the mesh and the tape
grow), loading time per face of the mesh, and the peak RSS.

Issue 22's target ("fast on real parts": ``map`` of a 1.3M-face STL within ``trimesh.load`` of
the same file with ``--surface flat``, within 1.5× it smooth): in the same run, round-robin in
fresh processes, the same map by the base commit's tree (``--base``, bench/base_commit.py; its
files checked byte-identical to this tree's) and a process that only imports trimesh and
``trimesh.load``s the file.  Ratios of whole processes (interpreter, imports and work) and of the
work alone (run_map's wall time against the trimesh.load call's) and of the work's CPU time (less
moved by other processes on a shared machine).  Nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
from tapeplan.verbs.map import run_map
t, c = time.perf_counter(), time.process_time()
s = run_map(sys.argv[1], out_dir=sys.argv[2], surface=sys.argv[3], force=True)
print(json.dumps({"timings": s["timings"], "faces_crossed": s["faces_crossed"], "length_mm": s["length_mm"],
                  "run_s": time.perf_counter() - t, "cpu_s": time.process_time() - c,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

#: The reference: read the same STL with trimesh (its default processing: vertices merged).
TRIMESH_LOAD = r"""
import json, sys, time
import trimesh
t, c = time.perf_counter(), time.process_time()
mesh = trimesh.load(sys.argv[1])
print(json.dumps({"load_s": time.perf_counter() - t, "cpu_s": time.process_time() - c, "faces": len(mesh.faces)}))
"""


def fresh(code: str, args: list, tree: Path) -> tuple[dict, float]:
    """Run ``code`` in a fresh Python with ``tree``'s tapeplan: (its last JSON line, process wall s)."""
    from base_commit import env_with

    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, check=True,
                         cwd=tree, env=env_with(tree, bytecode=True))
    return json.loads(out.stdout.strip().splitlines()[-1]), time.perf_counter() - t


def same_files(a: Path, b: Path, tree_a: Path, tree_b: Path) -> bool:
    """Whether two output directories hold the same files, byte for byte but for the path of each
    tree's own default cell file (NAME.path.json's "cell")."""
    names = sorted(p.name for p in a.iterdir())
    read = lambda d, n, tree: (d / n).read_bytes().replace(str(tree).encode(), b"TREE")
    return names == sorted(p.name for p in b.iterdir()) and all(
        read(a, n, tree_a) == read(b, n, tree_b) for n in names)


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
    ap.add_argument("--base", default="863f80a", help="the base commit (none: only this tree)")
    ap.add_argument("--rounds", type=int, default=1, help="round-robin rounds (medians)")
    args = ap.parse_args()
    from base_commit import base_tree

    trees = {"this tree": ROOT}
    if args.base != "none":
        trees[f"base {args.base}"] = base_tree(args.base)
    work = Path(tempfile.mkdtemp(prefix="tapeplan-scale-"))
    rows, targets = [], []
    for faces in (int(v) for v in args.sizes.split(",")):
        mesh = work / f"cyl{faces}.stl"
        cylinder_stl(mesh, faces)
        for length in (float(v) for v in args.lengths.split(",")):
            tape = work / f"t{length:.0f}.yaml"
            tape_yaml(tape, mesh, length)
            runs = {label: [] for label in [*trees, "trimesh.load"]}
            for label, tree in trees.items():  # warm-up: numba's caches, the .pyc files, the file cache
                fresh(CHILD, [tape, work / "warm", args.surface], tree)
            for _ in range(args.rounds):
                for label, tree in trees.items():
                    out_dir = work / label.replace(" ", "_")
                    runs[label].append(fresh(CHILD, [tape, out_dir, args.surface], tree))
                runs["trimesh.load"].append(fresh(TRIMESH_LOAD, [mesh], ROOT))
            mine = sorted(runs["this tree"], key=lambda x: x[0]["run_s"])
            r = mine[len(mine) // 2][0]  # the stages of this tree's median run
            t = r["timings"]
            model = r["run_s"] - sum(t.values())
            rows.append((faces, length, r["faces_crossed"], t["load_s"], model, t["map_s"], t["controller_path_s"],
                         r["run_s"], r["peak_rss_mb"]))
            print(f"{faces:>9} faces  {length:6.0f} mm  crossed {r['faces_crossed']:6d}  load {t['load_s']:6.2f} s "
                  f"({1e6 * t['load_s'] / faces:.1f} µs/face)  model {model:6.2f} s  map {t['map_s']:6.3f} s "
                  f"({1e6 * t['map_s'] / r['faces_crossed']:.0f} µs/face crossed)  controller path "
                  f"{t['controller_path_s']:6.2f} s  run_map {r['run_s']:6.2f} s  peak RSS {r['peak_rss_mb']:.0f} MB",
                  flush=True)
            med = {label: (statistics.median(x[0].get("run_s", x[0].get("load_s")) for x in v),
                           statistics.median(x[1] for x in v), statistics.median(x[0]["cpu_s"] for x in v))
                   for label, v in runs.items()}
            ref_work, ref_proc, ref_cpu = med["trimesh.load"]
            for label in trees:
                work_s, proc_s, cpu_s = med[label]
                targets.append((faces, length, label, work_s, proc_s, work_s / ref_work, proc_s / ref_proc,
                                cpu_s, cpu_s / ref_cpu))
            if len(trees) > 1:
                a, b = (work / label.replace(" ", "_") for label in trees)
                print(f"  outputs of this tree and the base byte-identical: {same_files(a, b, *trees.values())}")
            print(f"  trimesh.load: {ref_work:.2f} s (process {ref_proc:.2f} s, CPU {ref_cpu:.2f} s)", flush=True)
    print("\n| mesh faces | tape (mm) | faces crossed | load (s) | load per mesh face (µs) | smooth model (s) | map (s) "
          "| map per face crossed (µs) | controller path (s) | run_map (s) | peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for faces, length, crossed, load, model, mp, cp, run, rss in rows:
        print(f"| {faces:,} | {length:.0f} | {crossed:,} | {load:.2f} | {1e6 * load / faces:.1f} | {model:.2f} | "
              f"{mp:.3f} | {1e6 * mp / crossed:.0f} | {cp:.2f} | {run:.2f} | {rss:.0f} |")
    print(f"\nissue 22 (--surface {args.surface}; median of {args.rounds}; target: flat ≤ 1×, smooth ≤ 1.5× trimesh.load)")
    print("| mesh faces | tape (mm) | tree | run_map (s) | process (s) | run_map / trimesh.load | process / process "
          "| run_map CPU (s) | CPU / trimesh.load's |")
    print("|---|---|---|---|---|---|---|---|---|")
    for faces, length, label, work_s, proc_s, rw, rp, cpu_s, rc in targets:
        print(f"| {faces:,} | {length:.0f} | {label} | {work_s:.2f} | {proc_s:.2f} | {rw:.2f} | {rp:.2f} | {cpu_s:.2f} "
              f"| {rc:.2f} |")
    if len(trees) > 1:
        for k in range(0, len(targets), len(trees)):
            a, b = targets[k], targets[k + 1]
            print(f"{a[0]:,} faces, {a[1]:.0f} mm: this tree / base = {a[3] / b[3]:.2f} (run_map), "
                  f"{a[4] / b[4]:.2f} (process), {a[7] / b[7]:.2f} (CPU)")


if __name__ == "__main__":
    main()

"""Benchmarks of `tapeplan map` (run: python bench/bench_map.py).

1. The flat tracer against potpourri3d's GeodesicTracer (geometry-central), the same
   250 mm geodesic from the same start on the same 81,920-face icosphere (R = 100 mm),
   in one process: median times and their ratio, for the trace alone and for
   `map_path` (trace + samples every 4 mm), and for the one-off preparation.
2. Wall time of the whole `tapeplan map` command (process start to exit) on a
   1,310,720-face binary STL (icosphere, subdivision 8), generated into bench/out/.
3. (`python bench/bench_map.py edges [--case=TEXT ...] [COMMIT ...]`) The tape's edges (`tape_edges`: one short
   trace per row and side) and the whole `map_tape` (warm) on the free-form STEP part
   tests/data/realparts/hood.stp (design model) and on tapes/dome-straight.yaml (smooth and flat model),
   with the working tree against base commits (bench/base_commit.py; default: the base of issue
   22's targets and the given ones), each tree in a fresh process, the trees taken in turns;
   wall and CPU time (``time.process_time``, less moved by other processes); ``--case=TEXT``
   runs only the cases whose label holds TEXT (e.g. ``--case=dome``).

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parent / "out"


def median_time(fn, repeat=30):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench_against_potpourri3d():
    import potpourri3d as pp3d

    from tapeplan.geometry.flat import trace_flat
    from tapeplan.geometry.mapping import map_path
    from tapeplan.geometry.mesh import prepare_mesh
    from tapeplan.geometry.planar import planar_path_from_pieces
    from tapeplan.geometry.surface_models import surface_model
    from tapeplan.geometry.trace_types import SurfaceStart

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=100.0)
    t = time.perf_counter()
    tracer = pp3d.GeodesicTracer(sphere.vertices, sphere.faces)
    build_ref = time.perf_counter() - t
    t = time.perf_counter()
    mesh = prepare_mesh(sphere.vertices, sphere.faces)
    mesh.mean_edge_length
    build_ours = time.perf_counter() - t
    flat = surface_model(mesh, "flat")
    t = time.perf_counter()
    smooth_model = surface_model(mesh, "smooth")
    build_smooth = time.perf_counter() - t

    rng = np.random.default_rng(1)
    rows = []
    for _ in range(5):
        face = int(rng.integers(mesh.n_faces))
        bary = rng.dirichlet([2, 2, 2])
        point = bary @ mesh.vertices[mesh.faces[face]]
        d = np.cross(mesh.face_normals[face], rng.normal(size=3))
        d /= np.linalg.norm(d)
        start = SurfaceStart(face, point, d)
        line = planar_path_from_pieces([250.0], [0.0], [0.0])
        ref = median_time(lambda: tracer.trace_geodesic_from_face(face, bary, d * 250.0))
        ours = median_time(lambda: trace_flat(mesh, line, start, np.array([0.0, 250.0])))
        mapped = median_time(lambda: map_path(flat, line, start, step_mm=4.0))
        smooth = median_time(lambda: map_path(smooth_model, line, start, step_mm=4.0), repeat=5)
        end_ref = tracer.trace_geodesic_from_face(face, bary, d * 250.0)[-1]
        end = trace_flat(mesh, line, start, np.array([0.0, 250.0])).points[-1]
        rows.append((ref, ours, mapped, float(np.linalg.norm(end - end_ref)), smooth))
    ref, ours, mapped, dev, smooth = (np.median([r[k] for r in rows]) for k in range(5))
    print("81,920-face icosphere, 250 mm geodesic, median of 5 starts x 30 runs:")
    print(f"  potpourri3d trace   {ref * 1e3:8.3f} ms")
    print(f"  tapeplan trace_flat {ours * 1e3:8.3f} ms   ratio {ours / ref:6.1f}x")
    print(f"  tapeplan map_path   {mapped * 1e3:8.3f} ms   ratio {mapped / ref:6.1f}x  (trace + 4 mm samples)")
    print(f"  tapeplan map_path --surface smooth {smooth * 1e3:8.3f} ms   ratio {smooth / ref:6.1f}x")
    print(f"  flat and potpourri3d end points differ by {dev:.2e} mm (median)")
    print(f"  preparation: potpourri3d tracer {build_ref * 1e3:.1f} ms, tapeplan prepare_mesh "
          f"{build_ours * 1e3:.1f} ms, ratio {build_ours / build_ref:.1f}x; smooth patches "
          f"{build_smooth * 1e3:.1f} ms more")


def bench_large_stl():
    OUT.mkdir(exist_ok=True)
    stl = OUT / "icosphere-1.3M.stl"
    if not stl.exists():
        trimesh.creation.icosphere(subdivisions=8, radius=100.0).export(stl)
    tape = OUT / "large.yaml"
    tape.write_text(f"""name: large
width: 20
path:
  segments:
    - line: 100
    - arc: {{radius: 150, angle: 40}}
    - clothoid: {{length: 50, k0: 0.0066667, k1: -0.01}}
placement:
  object: {stl.name}
  start: [0, 0, 100]
  direction: [1, 0.2, 0]
""")
    exe = Path(sys.executable).with_name("tapeplan")
    import json

    for surface in ("flat", "smooth"):
        walls = []
        for _ in range(3):
            t = time.perf_counter()
            # --force: the same inputs would otherwise be skipped after the first run
            run = subprocess.run([str(exe), "map", str(tape), "--out", str(OUT), "--surface", surface, "--force",
                                  "--json"], check=True, capture_output=True, text=True)
            walls.append(time.perf_counter() - t)
        timings = json.loads(run.stdout)["timings"]
        print(f"tapeplan map --surface {surface} on a 1,310,720-face STL ({stl.stat().st_size / 1e6:.0f} MB): "
              f"wall {min(walls):.2f} s best of 3 (median {statistics.median(walls):.2f} s); stages {timings}")


#: Run in each tree's process: the median edges time and map_tape time over repeats (JSON on stdout).
EDGES_SNIPPET = r"""
import json, statistics, sys, time
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.tape import load_tape
from tapeplan.geometry.surface_models import surface_model
from tapeplan.path import stage
from tapeplan.verbs.map import MapOptions, map_tape

tape_file, part, surface, repeat = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
spent, spent_cpu = [], []
inner = stage.tape_edges
def timed(*args, **kwargs):
    t, c = time.perf_counter(), time.process_time()
    out = inner(*args, **kwargs)
    spent.append(time.perf_counter() - t)
    spent_cpu.append(time.process_time() - c)
    return out
stage.tape_edges = timed
tape, cell = load_tape(tape_file), load_cell(None)
mesh = load_mesh(part)
model = surface_model(mesh, surface)
options = MapOptions(surface=surface)
map_tape(tape, mesh, model, cell, options)  # compile and warm
edges, runs, edges_cpu, runs_cpu = [], [], [], []
for _ in range(repeat):
    spent.clear()
    spent_cpu.clear()
    t, c = time.perf_counter(), time.process_time()
    map_tape(tape, mesh, model, cell, options)
    runs.append(time.perf_counter() - t)
    runs_cpu.append(time.process_time() - c)
    edges.append(sum(spent))
    edges_cpu.append(sum(spent_cpu))
print(json.dumps({"edges_s": statistics.median(edges), "map_tape_s": statistics.median(runs),
                  "edges_cpu_s": statistics.median(edges_cpu), "map_tape_cpu_s": statistics.median(runs_cpu),
                  "edge_calls": len(spent)}))
"""


def bench_edges(commits, only=()) -> None:
    import json

    from base_commit import BASE_COMMIT, ROOT, base_tree, env_with

    cases = (("hood-arc (design, B-spline STEP)", ROOT / "tests/data/realparts/hood-arc.yaml",
              ROOT / "tests/data/realparts/hood.stp", "design"),
             ("dome-straight (smooth)", ROOT / "tapes/dome-straight.yaml", ROOT / "objects/dome.stl", "smooth"),
             ("dome-straight (flat)", ROOT / "tapes/dome-straight.yaml", ROOT / "objects/dome.stl", "flat"))
    cases = [case for case in cases if not only or any(text in case[0] for text in only)]
    trees = [("working tree", ROOT)] + [(c, base_tree(c)) for c in (commits or [BASE_COMMIT])]
    for label, tape, part, surface in cases:
        results = {name: [] for name, _ in trees}
        for turn in range(2):
            for name, tree in trees:
                run = subprocess.run([sys.executable, "-c", EDGES_SNIPPET, str(tape), str(part), surface, "3"],
                                     cwd=tree, env=env_with(tree, bytecode=True), check=True, capture_output=True,
                                     text=True)
                results[name].append(json.loads(run.stdout.strip().splitlines()[-1]))
        print(f"{label}: median of 3 warm map_tape runs, best of 2 processes per tree")
        for clock, suffix in (("wall", "_s"), ("CPU", "_cpu_s")):
            best = {name: (min(r["edges" + suffix] for r in rs), min(r["map_tape" + suffix] for r in rs))
                    for name, rs in results.items()}
            ours = best["working tree"]
            for name, (edges, whole) in best.items():
                print(f"  {clock:4s} {name:12s}: tape_edges {edges * 1e3:8.1f} ms   map_tape {whole * 1e3:8.1f} ms"
                      + ("" if name == "working tree" else
                         f"   ratio working/base: edges {ours[0] / edges:.2f}, map_tape {ours[1] / whole:.2f}"))


if __name__ == "__main__":
    if sys.argv[1:2] == ["edges"]:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        args = sys.argv[2:]
        bench_edges([a for a in args if not a.startswith("--case=")],
                    [a.split("=", 1)[1] for a in args if a.startswith("--case=")])
    else:
        bench_against_potpourri3d()
        bench_large_stl()

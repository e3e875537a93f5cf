"""Benchmark of the design model on a free-form STEP part (run: python bench/bench_freeform.py [TOL ...]).

tests/data/realparts/hood.stp (its top one B-spline surface) with its tape hood-arc.yaml,
read once per tolerance (default: 0.01, the CLI's default, and 0.5).  In one process, on the
same mesh: the design model with the faces' own B-splines against the same model with the
per-triangle patches of the fallback (the B-rep's free-form surfaces left out, as without
OpenCASCADE's bindings) — build, and `map_tape` (the trace every 4 mm, the tape's edges and
their strain, the controller stage); median times and their ratio, and the triangles crossed.

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tapeplan.formats.cell_file import load_cell  # noqa: E402
from tapeplan.formats.mesh_file import load_mesh  # noqa: E402
from tapeplan.formats.tape import load_tape  # noqa: E402
from tapeplan.geometry.surface_models import surface_model  # noqa: E402
from tapeplan.verbs.map import MapOptions, map_tape  # noqa: E402

PART = ROOT / "tests" / "data" / "realparts" / "hood.stp"
TAPE = ROOT / "tests" / "data" / "realparts" / "hood-arc.yaml"


def median_time(fn, repeat=5):
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main(tolerances) -> None:
    tape, cell = load_tape(TAPE), load_cell(None)
    for tol in tolerances:
        t = time.perf_counter()
        mesh = load_mesh(PART, step_tolerance_mm=tol)
        print(f"hood.stp at --step-tolerance {tol}: {mesh.n_faces} triangles, read in {time.perf_counter() - t:.2f} s")
        options = MapOptions(surface="design", step_tolerance_mm=tol)
        patches_mesh = replace(mesh, brep=replace(mesh.brep, freeform=()))
        rows = {}
        for name, m in (("B-splines", mesh), ("patches", patches_mesh)):
            surface_model(m, "design")  # compile before timing
            build, model = median_time(lambda: surface_model(m, "design"), repeat=3)
            map_tape(tape, m, model, cell, options)
            run, mapped = median_time(lambda: map_tape(tape, m, model, cell, options))
            rows[name] = (build, run)
            g = model.geometry
            print(f"  {name:9s}: {g.n_pieces} pieces ({g.freeform_faces} B-spline faces, {g.fallback_faces} on patches);"
                  f" build {build * 1e3:.1f} ms, map_tape {run * 1e3:.1f} ms")
        (b0, r0), (b1, r1) = rows["patches"], rows["B-splines"]
        print(f"  B-splines / patches: build {b1 / b0:.2f}, map_tape {r1 / r0:.2f}")


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]] or [0.01, 0.5])

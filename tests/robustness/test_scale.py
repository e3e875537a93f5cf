"""Issue 7: a 2M-face mesh and a 2 m tape map without running out of memory (the timings are
bench/bench_scale.py's: tests do not time)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))

#: Peak memory the 2M-face, 2 m run may take (MB); measured 1,293 MB.
PEAK_RSS_LIMIT_MB = 2500

CHILD = r"""
import json, resource, sys
from tapeplan.verbs.map import run_map
s = run_map(sys.argv[1], out_dir=sys.argv[2], surface="flat")
print(json.dumps({"faces_crossed": s["faces_crossed"], "length_mm": s["length_mm"],
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def test_a_2_m_tape_on_a_2m_face_mesh(tmp_path):
    """A geodesic helix (20° pitch) on a prism cylinder R 150 mm, 1 m high, of 2,000,000
    faces: mapped in a fresh process (its own peak RSS), 2000 mm long, on the cylinder."""
    from bench_scale import cylinder_stl, tape_yaml

    from tapeplan.formats.files import read_csv_columns

    mesh = tmp_path / "cyl.stl"
    cylinder_stl(mesh, 2_000_000)
    tape_yaml(tmp_path / "t.yaml", mesh, 2000.0)
    run = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "t.yaml"), str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    r = json.loads(run.stdout.strip().splitlines()[-1])
    assert r["peak_rss_mb"] < PEAK_RSS_LIMIT_MB, r
    assert abs(r["length_mm"] - 2000.0) < 1e-6
    cols = read_csv_columns(tmp_path / "out" / "helix.path.csv")
    # On the prism: every point within the chord sag R(1 − cos(π/N)) of the circle R 150
    # (binary STL stores float32: 150 mm to ~1e-5 mm).
    sections = round(2_000_000 / 2 / round(math.sqrt(2_000_000 / 2 * 1000 / (2 * math.pi * 150))))
    r_xy = np.hypot(cols["x"], cols["y"])
    assert np.all(r_xy <= 150 + 1e-4) and np.all(r_xy >= 150 * math.cos(math.pi / sections) - 1e-4)
    # and it climbs as the helix does: Δz = L sin 20°
    # the prism develops to a plane: Δz = L sin 20° (the direction is given to 6 decimals, ~1e-6 rad)
    assert abs((cols["z"][-1] - cols["z"][0]) - 2000.0 * math.sin(math.radians(20))) < 0.01

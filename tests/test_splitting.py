"""Issue 3, acceptance 4: tapes the roll cannot apply in one go are split and say why."""

import json
import math

import numpy as np
import pytest
import trimesh
import yaml

from tapeplan.cli import main
from tapeplan.formats.files import read_csv_columns
from tapeplan.path.splitting import LATERAL, TURNING


@pytest.fixture()
def plate(tmp_path):
    xs = np.linspace(-250, 250, 41)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    verts = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    n = len(xs)
    faces = [(i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1) for i in range(n - 1) for j in range(n - 1)]
    faces += [(i * n + j, (i + 1) * n + j + 1, i * n + j + 1) for i in range(n - 1) for j in range(n - 1)]
    trimesh.Trimesh(verts, faces, process=False).export(tmp_path / "plate.stl")
    return tmp_path


def _map(capsys, folder, segments, width=20.0):
    doc = {"name": "t", "width": width, "path": {"segments": segments},
           "placement": {"object": "plate.stl", "start": [-150.0, -100.0, 0.0], "direction": [1, 0, 0]}}
    (folder / "t.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(folder / "t.yaml"), "--out", str(folder / "out"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    manifest = json.loads((folder / "out" / "t.path.json").read_text())
    return summary, manifest


def test_lateral_travel_beyond_the_roll_is_split(plate, capsys):
    # A gentle 293 mm arc drifts 70 mm sideways; the default roll leaves 60 − 20 = 40 mm.
    _, manifest = _map(capsys, plate, [{"arc": {"radius": 600, "angle": 28}}])
    parts = manifest["splitting"]["parts"]
    assert len(parts) >= 2
    assert all(p["ends_because"] == LATERAL for p in parts[:-1])
    usable = manifest["splitting"]["usable_lateral_mm"]
    for p in parts:
        lo, hi = p["lateral_range_mm"]
        assert hi - lo <= usable + 1e-6  # every part stays on the roll
        frames = read_csv_columns(plate / "out" / p["frames_csv"])
        assert frames["p"][-1] == pytest.approx(p["length_mm"], abs=1e-6)
    assert parts[0]["from_mm"] == 0 and parts[-1]["to_mm"] == pytest.approx(manifest["length_mm"], abs=1e-3)
    assert all(a["to_mm"] == b["from_mm"] for a, b in zip(parts, parts[1:]))


def test_turning_point_is_split_before(plate, capsys):
    # A tight 150° arc: π′ ⟂ e1 after 90° of turning (Remark 5).
    _, manifest = _map(capsys, plate, [{"line": 20}, {"arc": {"radius": 15, "angle": 150}}], width=10.0)
    parts = manifest["splitting"]["parts"]
    assert len(parts) >= 3 and parts[0]["ends_because"] == TURNING
    limit = manifest["splitting"]["max_phi_rad"]
    for p in parts:
        assert p["max_abs_phi_rad"] <= limit + 1e-3
    # The first part ends before the turning point at 20 + 15·π/2 mm.
    assert parts[0]["to_mm"] < 20 + 15 * math.pi / 2


def test_a_tape_that_fits_is_one_part(plate, capsys):
    summary, manifest = _map(capsys, plate, [{"line": 200}])
    assert summary["parts"] == 1 and len(manifest["splitting"]["parts"]) == 1
    assert "frames_csv" not in manifest["splitting"]["parts"][0]


def _map_in_tube(tmp_path, capsys, tube_radius):
    """Map a straight 150 mm tape along the inside of a 200-sided tube (inward normals)."""
    from shapes import _rings

    verts, faces = _rings(np.full(21, tube_radius), np.linspace(0, 300, 21), 200)
    trimesh.Trimesh(verts, faces[:, ::-1], process=False).export(tmp_path / "plate.stl")
    doc = {"name": "t", "width": 20, "path": {"segments": [{"line": 150}]},
           "placement": {"object": "plate.stl", "start": [tube_radius, 0.0, 60.0], "direction": [0, 0, 1]}}
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(tmp_path / "t.yaml"), "--out", str(tmp_path / "out"), "--json"]) == 0
    return json.loads(capsys.readouterr().out)["roll_reach"]


@pytest.mark.parametrize("tube_radius,expect_unreachable", [(200.0, False), (40.0, True)])
def test_roll_reach_inside_a_tube(tmp_path, capsys, tube_radius, expect_unreachable):
    """Inside a tube the roll's core (R 19 − 6 mm layer, 60 long) fits a wide one but not a narrow one."""
    reach = _map_in_tube(tmp_path, capsys, tube_radius)
    assert bool(reach["unreachable"]) is expect_unreachable
    if expect_unreachable:
        assert reach["unreachable"][0]["from_mm"] == 0.0


@pytest.mark.parametrize("tube_radius", [200.0, 400.0])
def test_roll_bridging_inside_a_tube(tmp_path, capsys, tube_radius):
    """Along a tube's inside the straight roll (60 mm) rests on the wall beside the tape:
    the deepest vertex, at θ_k with the largest |R_t sin θ_k| ≤ 30 mm, reaches
    R_t (1 − cos θ_k) into it (1.58 mm for R_t = 200, 0.79 for 400; a smooth tube would
    give 2.26 and 1.13).  The limit is 0.3 · 3 N / 600 N/m = 1.5 mm: the narrower tube is
    flagged."""
    reach = _map_in_tube(tmp_path, capsys, tube_radius)
    theta = 2 * np.pi * np.arange(200) / 200
    side = (np.abs(tube_radius * np.sin(theta)) <= 30.0) & (np.cos(theta) > 0)
    expected = float(np.max(tube_radius * (1 - np.cos(theta[side]))))
    bridging = reach["bridging"]
    assert bridging["limit_mm"] == pytest.approx(1.5)
    # A sample comes within 0.5 mm of a vertex ring (lowering the depth by less than
    # R − √(R² − 0.5²) = 0.007 mm) and the contact point lies on the smooth surface model.
    assert bridging["max_depth_mm"] == pytest.approx(expected, abs=0.01)
    assert bridging["ok"] is (expected <= 1.5) and reach["ok"] is (expected <= 1.5)
    if expected > 1.5:
        assert bridging["bridged"] and bridging["bridged"][0]["part"] == 1

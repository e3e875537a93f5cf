"""Acceptance 4: map → unroll reproduces the planar path (Remark 3 / development)."""

import numpy as np
import pytest
import yaml

from tapeplan.cli import main
from tapeplan.geometry.mapping import find_start, map_path
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.formats.tape import load_tape
from tapeplan.geometry.surface_models import surface_model
from tapeplan.geometry.unroll import DEFAULT_TOLERANCE_MM
from shapes import height_field, prism_cylinder

MIXED = planar_path_from_pieces([60, 100, 80, 100], [0, 1 / 150, 1 / 150, 0], [0, 1 / 150, -0.01, -0.005])
CURVED = planar_path_from_pieces([40, 60, 50], [0, 1 / 120, 1 / 120], [0, 1 / 120, -0.008])


def _roundtrip_error(mesh, path, start, step, surface):
    mp = map_path(surface_model(mesh, surface), path, start, step_mm=step)
    planar, _ = mp.surface.unroll(mp.points, DEFAULT_TOLERANCE_MM)
    assert planar.total_length == pytest.approx(path.total_length, abs=1e-3)
    p = np.linspace(0.0, path.total_length, 400)
    return float(np.abs(planar.position(p) - path.position(p)).max())


@pytest.mark.parametrize("surface", ["flat", "smooth"])
@pytest.mark.parametrize("step", [4.0, 1.0])
def test_roundtrip_prism(step, surface):
    mesh = prism_cylinder(80.0, 200, height=400, rings=41)
    start = find_start(mesh, [80.0, 0.5, 60], [0, 1, 0.35], 1.0)
    assert _roundtrip_error(mesh, MIXED, start, step, surface) < 0.01


@pytest.mark.parametrize("surface", ["flat", "smooth"])
@pytest.mark.parametrize("step", [4.0, 1.0])
def test_roundtrip_freeform(step, surface):
    mesh = height_field(nx=90, ny=70, jitter=0.35, seed=11)
    start = find_start(mesh, [-60, -20, 100], [1, 0.3, 0], 200.0)
    assert _roundtrip_error(mesh, CURVED, start, step, surface) < 0.05


def test_roundtrip_through_the_cli_on_the_bundled_dome(tmp_path, capsys):
    """map the demo tape, unroll its path.csv, map the unrolled tape again: same 3D path."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parent.parent
    tape_file = root / "tapes" / "dome-mixed.yaml"
    assert main(["map", str(tape_file), "--out", str(tmp_path)]) == 0
    tape = load_tape(tape_file)
    csv = tmp_path / f"{tape.name}.path.csv"
    out_yaml = tmp_path / "unrolled.yaml"
    dxf, svg = tmp_path / "unrolled.dxf", tmp_path / "unrolled.svg"
    assert main(["unroll", str(csv), "--object", str(tape.placement.object_path), "-o", str(out_yaml),
                 "--dxf", str(dxf), "--svg", str(svg), "--width", "20"]) == 0
    capsys.readouterr()
    unrolled = load_tape_points(out_yaml, tape)
    p = np.linspace(0.0, tape.path.total_length, 300)
    assert np.abs(unrolled.path.position(p) - tape.path.position(p)).max() < 0.05
    import ezdxf

    doc = ezdxf.readfile(dxf)
    cut = [e for e in doc.modelspace() if e.dxf.layer == "CUT"]
    assert len(cut) == 1 and cut[0].closed
    pts = np.array([q[:2] for q in cut[0].get_points()])
    # The outline is the centre line offset by ±w/2: its width across is 20 mm.
    assert np.ptp(pts[:, 1]) > 20 and doc.header["$INSUNITS"] == 4
    # The plotter files read back as tape outlines: their centre line is the unrolled path.
    for cut_file in (dxf, svg):
        t = tmp_path / f"from-{cut_file.suffix[1:]}.yaml"
        t.write_text(yaml.safe_dump({"name": "c", "outline": {cut_file.suffix[1:]: cut_file.name, "layer": "CUT"},
                                     "placement": {"object": str(tape.placement.object_path),
                                                   "start": tape.placement.start_mm.tolist(),
                                                   "direction": tape.placement.direction.tolist()}}))
        from_cut = load_tape(t)
        assert from_cut.width_mm == pytest.approx(20.0, abs=0.01)
        q = np.linspace(0.0, min(from_cut.path.total_length, unrolled.path.total_length), 300)
        assert abs(from_cut.path.total_length - unrolled.path.total_length) < 0.01
        assert np.abs(from_cut.path.position(q) - unrolled.path.position(q)).max() < 0.01, cut_file.suffix


def load_tape_points(path, original):
    """The unrolled tape file, completed with the original placement, loaded as a tape."""
    doc = yaml.safe_load(path.read_text())
    assert "points" in doc["path"]
    doc["placement"] = {"object": str(original.placement.object_path), "start": original.placement.start_mm.tolist(),
                        "direction": original.placement.direction.tolist()}
    path.write_text(yaml.safe_dump(doc))
    return load_tape(path)


@pytest.fixture(scope="module")
def early_jump(tmp_path_factory):
    """A tape whose curvature changes 2.6 mm after its start (a R 30 arc, then a 20 mm line),
    mapped every 1 mm along the R 80 cylinder's side: the case the ends of a fit cannot see."""
    import trimesh

    d = tmp_path_factory.mktemp("early")
    tube = prism_cylinder(80.0, 256, height=300, rings=61)
    trimesh.Trimesh(tube.vertices, tube.faces).export(d / "cyl.stl")
    segs = [{"arc": {"radius": 30.0, "angle": -5.0}}, {"line": 20.0}]
    (d / "e.yaml").write_text(yaml.safe_dump({
        "name": "e", "width": 10, "path": {"segments": segs},
        "placement": {"object": "cyl.stl", "start": [80, 0, 150], "direction": [0, 0.6, 0.8]}}))
    assert main(["map", str(d / "e.yaml"), "--out", str(d), "--step", "1"]) == 0
    return d, planar_path_from_pieces([30 * np.radians(5), 20.0], [-1 / 30, 0.0], [-1 / 30, 0.0])


def _unrolled_points(d, capsys, csv, *extra):
    assert main(["unroll", str(csv), "--object", str(d / "cyl.stl"), "-o", str(d / "u.yaml"), "--json",
                 *extra]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    return np.array(yaml.safe_load((d / "u.yaml").read_text())["path"]["points"]), summary


@pytest.mark.parametrize("surface", ["flat", "smooth"])
def test_unroll_ends_are_clamped_to_the_path_file(early_jump, capsys, surface):
    """Clamped to the first and last rows' t and κg the unrolled tape is the planar path to
    < 0.02 mm (the cylinder's 256-gon flattens it a little); unclamped (a bare x, y, z file) the
    end tangent tilts and the far end is 0.4 mm off."""
    from scipy.spatial import cKDTree

    d, planar = early_jump
    dense = planar.position(np.linspace(0, planar.total_length, 200001))
    points, summary = _unrolled_points(d, capsys, d / "e.path.csv", "--surface", surface)
    assert summary["ends_from_file"] is True
    assert cKDTree(dense).query(points)[0].max() < 0.02
    from tapeplan.formats.files import read_csv_columns, write_csv

    cols = read_csv_columns(d / "e.path.csv")
    write_csv(d / "bare.csv", [("x", cols["x"], "%.9f"), ("y", cols["y"], "%.9f"), ("z", cols["z"], "%.9f")], "x, y, z in mm")
    bare, summary = _unrolled_points(d, capsys, d / "bare.csv", "--surface", surface)
    assert summary["ends_from_file"] is False
    assert cKDTree(dense).query(bare)[0].max() > 0.1  # what the clamp is for
    # Seen from inside (--flip-normals) the same path unrolls as its mirror image: κg turns sign
    # with the normals, the file's κg included.
    mirrored, _ = _unrolled_points(d, capsys, d / "e.path.csv", "--surface", surface, "--flip-normals")
    assert np.abs(mirrored * [1, -1] - points).max() < 1e-6

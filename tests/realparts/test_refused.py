"""Issue 13, points 4 and 5: nonsense refused before work, and no exit 1 on real-part mishaps.

* A planar path turning tighter than half the tape width (its inner edge folds) is bad input.
* A tape that cannot lie on the part (wider than it, or more tape area than it has surface) is a
  unit mix-up, refused with the --units that makes the sizes agree; a long helix on a small
  cylinder still maps.
* --units other than mm with a STEP file is refused (STEP declares its unit).
* Two former crashes: a line off a thin disc's top face over its rim (opposite normals in
  consecutive samples: exit 1 "zero norm quaternions", now exit 3 with p), and ``--plot`` with a
  tape edge off the part (NaN strain: exit 1 "Axis limits cannot be NaN or Inf", now drawn).

Every mesh is built here from closed forms with numpy / trimesh.
"""

import json
import math

import numpy as np
import pytest
import trimesh
import yaml

from tapeplan.cli import main
from tapeplan.errors import GeometryError
from tapeplan.geometry.planar import planar_path_from_pieces, tightest_turn
from tapeplan.geometry.sizes import fitting_unit, part_size, size_mismatch
from tapeplan.path.controller_path import check_normal_turns
from tapeplan.render.plots import strain_span


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_clean_failure(code, err, expected_code, fragment, out_dir):
    """Exit code, exactly one ``error:`` line containing ``fragment``, nothing written."""
    assert code == expected_code, err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "internal error" not in err
    assert fragment in lines[0], lines[0]
    assert not out_dir.exists() or not any(out_dir.iterdir()), list(out_dir.iterdir())


def write_tape(d, mesh_name, segments, start, direction, width=20.0, name="t"):
    doc = {"name": name, "width": width, "path": {"segments": segments},
           "placement": {"object": mesh_name, "start": list(start), "direction": list(direction)}}
    f = d / f"{name}.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def open_plate(d, half=50.0, n=11, name="plate.stl"):
    """An open square plate z = 0, |x|, |y| ≤ half, of (n−1)² quads (an edge off it is NaN)."""
    x = np.linspace(-half, half, n)
    X, Y = np.meshgrid(x, x)
    v = np.column_stack((X.ravel(), Y.ravel(), np.zeros(n * n)))
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            f += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    trimesh.Trimesh(v, np.array(f), process=False).export(d / name)
    return name


# ----------------------------------------------------------------------------- the inner edge folds


@pytest.mark.parametrize("seg, kind, radius", [
    ({"arc": {"radius": 8, "angle": 90}}, "arc", 8.0),
    ({"arc": {"radius": 9.5, "angle": -30}}, "arc", 9.5),
    # κ linear from 0 to −0.125 1/mm: its extreme, at the end, is the radius 8 mm.
    ({"clothoid": {"length": 30, "k0": 0.0, "k1": -0.125}}, "clothoid", 8.0),
])
def test_turn_tighter_than_half_the_width_is_bad_input(tmp_path, capsys, seg, kind, radius):
    """The issue's case: a 20 mm tape with an 8 mm-radius arc exited 0; now exit 2 naming the
    segment (index, kind) and both numbers, before the mesh is read."""
    tape = write_tape(tmp_path, "nowhere.stl", [{"line": 20}, {"arc": {"radius": 50, "angle": 20}}, seg],
                      (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out")
    assert_clean_failure(code, err, 2, f"path.segments[2] ({kind}) turns with a radius of curvature of "
                                       f"{radius:.3f} mm, below half the tape width (10 mm)", tmp_path / "out")
    assert "t.yaml" in err


def test_turn_of_exactly_half_the_width_is_accepted(tmp_path, capsys):
    """The bound is strict: the inner edge's radius w/2 − r reaches 0, it does not fold."""
    name = open_plate(tmp_path, half=200.0, n=5)
    tape = write_tape(tmp_path, name, [{"line": 20}, {"arc": {"radius": 10, "angle": 90}}], (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--surface", "flat")
    assert code == 0, err


def test_points_path_too_tight_names_p(tmp_path, capsys):
    """A fitted points path is named by its arc length: a circle of radius 5 mm through 24 points."""
    a = np.linspace(0, math.pi, 24)
    pts = np.column_stack((5 * np.sin(a), 5 - 5 * np.cos(a))).round(6).tolist()
    doc = {"name": "t", "width": 20, "path": {"points": pts},
           "placement": {"object": "x.stl", "start": [0, 0, 0], "direction": [1, 0, 0]}}
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    code, _, err = run(capsys, "map", tmp_path / "t.yaml", "--out", tmp_path / "out")
    assert_clean_failure(code, err, 2, "path.points at p = ", tmp_path / "out")
    assert "below half the tape width (10 mm)" in err


def test_tightest_turn_is_exact():
    """κ is linear per piece: the extreme is at a piece end (closed form), wherever it is."""
    path = planar_path_from_pieces([10, 20, 30], [0, 0.01, 0.02], [0, -0.05, 0.0])
    t = tightest_turn(path)
    assert (t.piece, t.p_mm, t.radius_mm) == (1, 30.0, 20.0)
    assert tightest_turn(planar_path_from_pieces([5], [0], [0])).radius_mm == math.inf


# ----------------------------------------------------------------------------- units


def test_sizes_bounds_closed_form():
    """The two bounds on closed forms: a unit cube and a cylinder R 20, L 100 (with caps)."""
    cube = part_size(*(lambda m: (m.vertices, m.faces))(trimesh.creation.box(extents=[1, 1, 1])))
    assert cube.area_mm2 == pytest.approx(6.0) and cube.across_mm == pytest.approx(1.0)
    assert "less than the tape's width (20 mm)" in size_mismatch(cube, 200, 20)
    assert fitting_unit(cube, 200, 20, {"in": 25.4, "m": 1000.0}) == "m"  # 25.4² · 6 = 3871 < 4000
    assert fitting_unit(cube, 100, 20, {"in": 25.4, "m": 1000.0}) == "in"  # 3871 ≥ 2000
    cyl = trimesh.creation.cylinder(radius=20, height=100, sections=256)
    size = part_size(cyl.vertices, cyl.faces)
    exact = 2 * math.pi * 20 * 100 + 2 * math.pi * 20**2
    assert size.area_mm2 == pytest.approx(exact, rel=1e-3)
    assert size_mismatch(size, 600, 10) is None  # 6000 mm² of tape on 15 080 mm²
    assert "less than the tape's own area (2000 × 10 mm = 2e+04 mm²)" in size_mismatch(size, 2000, 10)


def test_mesh_in_metres_is_refused_with_units_m(tmp_path, capsys):
    """The issue's case: a 200 mm tape on a 0.5 mm part (a mesh in metres, start in metres)."""
    m = trimesh.creation.box(extents=[0.5, 0.3, 0.1])
    m.apply_translation([0, 0, -0.05])
    m.export(tmp_path / "m.stl")
    tape = write_tape(tmp_path, "m.stl", [{"line": 200}], (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--surface", "flat")
    assert_clean_failure(code, err, 2, "the mesh (read in mm) is 0.5 mm across, less than the tape's width "
                                       "(20 mm), most likely a unit mix-up; in metres it would be 500 mm across: "
                                       "--units m", tmp_path / "out")


def test_mesh_in_inches_is_refused_with_units_in(tmp_path, capsys):
    """A plate 8 × 6 × 2 (inches) read as mm, a 100 mm tape: in inches it is 203.2 mm across."""
    m = trimesh.creation.box(extents=[8, 6, 2])
    m.apply_translation([0, 0, -1])
    m.export(tmp_path / "in.stl")
    tape = write_tape(tmp_path, "in.stl", [{"line": 100}], (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--surface", "flat")
    assert_clean_failure(code, err, 2, "in inches it would be 203.2 mm across: --units in", tmp_path / "out")


def test_tape_area_beyond_the_part_surface(tmp_path, capsys):
    """A 30 × 30 × 2 mm plate (2040 mm²) and a 200 × 20 mm tape (4000 mm²): wider than the tape,
    but it cannot hold it without overlapping itself; in inches (1.3e6 mm²) it would."""
    m = trimesh.creation.box(extents=[30, 30, 2])
    m.apply_translation([0, 0, -1])
    m.export(tmp_path / "p.stl")
    tape = write_tape(tmp_path, "p.stl", [{"line": 200}], (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--surface", "flat")
    assert_clean_failure(code, err, 2, "is 30 mm across with 2040 mm² of surface, less than the tape's own area "
                                       "(200 × 20 mm = 4000 mm²)", tmp_path / "out")
    assert "--units in" in err


def test_long_helix_on_a_small_cylinder_maps(tmp_path, capsys):
    """Legitimate: a 600 mm, 10 mm wide straight tape wound as a helix on a cylinder R 20 mm, 100 mm
    long (6 times its length, 0.4 of its surface).  The helix of pitch angle α (sin α = 0.14) rises
    600 sin α = 84 mm; its end lies on the cylinder at the closed-form angle and height."""
    m = trimesh.creation.cylinder(radius=20, height=100, sections=256)
    m.apply_translation([0, 0, 50])
    m.export(tmp_path / "c.stl")
    d = np.array([0.0, math.sqrt(1 - 0.14**2), 0.14])
    tape = write_tape(tmp_path, "c.stl", [{"line": 600}], (20, 0, 5), d.tolist(), width=10)
    out = tmp_path / "out"
    code, _, err = run(capsys, "map", tape, "--out", out, "--surface", "flat", "--json")
    assert code == 0, err
    rows = np.genfromtxt(out / "t.path.csv", delimiter=",", skip_header=1, names=True)
    assert rows["p"][-1] == pytest.approx(600.0)
    # The last sample: z = 5 + 600 sin α, angle 600 cos α / R (mod 2π) on the 256-gon.
    x, y, z = rows["x"][-1], rows["y"][-1], rows["z"][-1]
    assert z == pytest.approx(5 + 600 * 0.14, abs=0.5)
    turn = 600 * math.sqrt(1 - 0.14**2) / 20
    assert math.atan2(y, x) == pytest.approx(math.atan2(math.sin(turn), math.cos(turn)), abs=0.03)
    assert 20 * math.cos(math.pi / 256) - 1e-6 <= math.hypot(x, y) <= 20 + 1e-6
    assert json.loads((out / "t.path.json").read_text())["kind"] == "tapeplan.path"


def test_units_with_a_step_file_is_refused(tmp_path, capsys):
    """STEP declares its unit and is read in mm: --units in on top would scale twice; refused
    before the file is tessellated (cascadio need not be installed for this)."""
    (tmp_path / "p.step").write_text("ISO-10303-21;\nEND-ISO-10303-21;\n")
    tape = write_tape(tmp_path, "p.step", [{"line": 50}], (0, 0, 0), (1, 0, 0))
    code, _, err = run(capsys, "map", tape, "--out", tmp_path / "out", "--units", "in")
    assert_clean_failure(code, err, 2, "p.step: --units in does not apply to a STEP file: it declares its own "
                                       "length unit, which is converted to mm on reading; leave --units out",
                         tmp_path / "out")


# ----------------------------------------------------------------------------- former exit 1


def thin_disc(d, name="disc.stl"):
    """A 2 mm disc R 150 mm of 16 sections, top face z = 2 (trimesh's fanned caps)."""
    m = trimesh.creation.cylinder(radius=150, height=2, sections=16)
    m.apply_translation([0, 0, 1])
    m.export(d / name)
    return name


def test_line_off_a_thin_disc_over_its_rim_is_exit_3(tmp_path, capsys):
    """Was exit 1 ("zero norm quaternions in `quat`", controller_path.py): a 400 mm line from near
    the top centre runs over the rim; with 4 mm steps one sample is on top (normal +z) and the
    next on the bottom (−z).  Now exit 3 naming p and what happened: by default the crease at
    the rim stops the path (geometry/creases.py); with the crease check off (--max-crease 180)
    the controller path's own check of the sample normals is the safety net."""
    tape = write_tape(tmp_path, thin_disc(tmp_path), [{"line": 400}], (10, 3, 2), (1, 0.2, 0))
    out = tmp_path / "out"
    code, _, err = run(capsys, "map", tape, "--out", out, "--surface", "flat")
    assert_clean_failure(code, err, 3, "crease at p = 136.725 mm", out)
    code, _, err = run(capsys, "map", tape, "--out", out, "--surface", "flat", "--max-crease", "180")
    assert_clean_failure(code, err, 3, "the path runs over a rim or an edge onto the other side of the part "
                                       "between p = 136.000 and 140.000 mm (the surface normal turns by 180.0°",
                         out)
    # The rim is 150 mm from the centre: the top ends at p ≈ (150 − |start|·cosθ) … 150 along the line.
    assert "shorten the tape so that it ends before p = 136.000 mm" in err


def test_normal_turn_check_closed_form():
    """Consecutive normals 0°, 60°, 179° apart: the 179° step (> 120°) is named, with its p."""
    n = np.array([[0, 0, 1], [0, 0, 1], [0, math.sin(math.radians(60)), math.cos(math.radians(60))],
                  [0, math.sin(math.radians(239)), math.cos(math.radians(239))]])
    with pytest.raises(GeometryError) as exc:
        check_normal_turns(np.array([0.0, 4.0, 8.0, 12.0]), n)
    assert exc.value.p == 8.0 and "turns by 179.0°" in str(exc.value)
    check_normal_turns(np.array([0.0, 4.0, 8.0]), n[:3])  # 60°: no error


@pytest.mark.parametrize("surface", ["smooth", "flat"])
def test_plot_with_an_edge_off_the_part(tmp_path, capsys, surface):
    """Was exit 1 ("Axis limits cannot be NaN or Inf", render/plots.py): a 20 mm tape 5 mm from the
    rim of an open plate, one edge off it (strain NaN).  Now the picture shows what is known."""
    name = open_plate(tmp_path)
    tape = write_tape(tmp_path, name, [{"line": 80}], (-45, 45, 0), (1, 0, 0))
    out = tmp_path / "out"
    code, _, err = run(capsys, "map", tape, "--out", out, "--plot", "--surface", surface)
    assert code == 0, err
    assert "RuntimeWarning" not in err and "All-NaN" not in err
    png = (out / "t.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    frames = (out / "t.frames.csv").read_text()
    assert "nan" in frames.lower()  # the left edge is unknown: the case this test is about
    # view read map's own frames.csv as "a value is not finite" (exit 2), and then had no row
    # with both edges on the part ("leaves the part across its whole length"): now it draws the
    # columns on the part (the left edge is 5 mm beyond the rim: 4 of the 9 columns).
    code, _, err = run(capsys, "view", out / "t.path.json", "--out", tmp_path / "view")
    assert code == 0, err
    doc = json.loads((tmp_path / "view" / "t.view.json").read_text())
    assert "tape" in json.dumps(doc)


def test_plot_limits_ignore_unknown():
    """The colour scale from the known values only (closed form); the 3D box frames the finite
    points of the tape (test_plot_with_an_edge_off_the_part)."""
    assert strain_span(0.005, [np.nan, np.nan], [0.01, -0.02, np.nan]) == 0.02
    assert strain_span(0.005, [np.nan], [np.nan]) == 0.005


def test_bundled_examples_fit_their_parts():
    """The size check lets every bundled tape on its part through (the cylinder helix included)."""
    from pathlib import Path

    from tapeplan.formats.mesh_file import check_tape_fits, load_mesh
    from tapeplan.formats.tape import load_tape

    tapes = sorted((Path(__file__).resolve().parents[2] / "tapes").glob("*.yaml"))
    assert len(tapes) >= 9
    for f in tapes:
        tape = load_tape(f)
        check_tape_fits(load_mesh(tape.placement.object_path), tape.path.total_length, tape.width_mm)

"""Issue 13, point 6: how the part sits on the F/T sensor, checked by ``map`` and shown by ``view``.

The mesh origin is the mount point and the tape side faces +z, unless ``placement.mount``
says otherwise (docs/formats.md, "How the part sits on the sensor").  ``map`` warns when the
mount point lies more than 50 mm outside the part's bounding box or the start normal,
mounted, points more than 90° from +z, and says which ``placement.mount`` fixes it.
References: the boxes' bounds and normals in closed form, the counter's bounds from trimesh.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

from tapeplan.cli import main
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.tape import load_tape
from tapeplan.geometry.mapping import find_start
from tapeplan.robot.mounting import FAR_MOUNT_MARGIN_MM, mount_check

DATA = Path(__file__).parent.parent / "data" / "realparts"
ROOT = Path(__file__).parents[2]


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def tape_doc(start, direction=(1, 0, 0), mount=None, length=200):
    doc = {"name": "t", "width": 20, "path": {"segments": [{"line": length}]},
           "placement": {"object": "box.stl", "start": list(start), "direction": list(direction)}}
    if mount is not None:
        doc["placement"]["mount"] = mount
    return doc


def write_box(where: Path, extents=(1000.0, 1000.0, 20.0), shift=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """A CAD-style box of 12 triangles (two per face), centred at ``shift`` (mm)."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(shift)
    box.export(where / "box.stl")
    return box


def map_json(capsys, where: Path, doc: dict, *extra):
    (where / "t.yaml").write_text(yaml.safe_dump(doc))
    code, out, err = run(capsys, "map", where / "t.yaml", "--surface", "flat", "--out", where / "out", "--json",
                         *extra)
    return code, (json.loads(out) if out.strip() else None), err


# -- the shared counter part (mikedh/trimesh, MIT): mounted as its tape says, and without its mount line ----

@pytest.fixture(scope="module")
def counter(tmp_path_factory):
    where = tmp_path_factory.mktemp("counter")
    for name in ("counter.unitsmm.STL", "counter-top-mounted.yaml"):
        shutil.copy(DATA / name, where / name)
    doc = yaml.safe_load((where / "counter-top-mounted.yaml").read_text())
    del doc["placement"]["mount"]
    (where / "counter-unmounted.yaml").write_text(yaml.safe_dump(doc))
    return where


def test_the_counter_mounted_by_its_tape_gives_no_warning(counter, capsys):
    code, out, err = run(capsys, "map", counter / "counter-top-mounted.yaml", "--surface", "flat",
                         "--out", counter / "a", "--json")
    s = json.loads(out)
    assert code == 0 and "warning: " not in err and s["warnings"] == []
    m = s["mounting"]
    # xyz [-41, -158, -256], rpy 0: the mount point at −xyz in the part's frame, on its underside
    assert m["from"] == "tape" and np.allclose(m["point_mm"], [41, 158, 256])
    assert m["outside_part_mm"] == 0.0 and m["start_normal_angle_deg"] < 1e-6


def test_the_counter_without_its_mount_line_gets_the_far_mount_warning(counter, capsys):
    code, out, err = run(capsys, "map", counter / "counter-unmounted.yaml", "--surface", "flat",
                         "--out", counter / "b", "--json")
    s = json.loads(out)
    assert code == 0  # a warning, not a refusal
    lines = [ln for ln in err.splitlines() if ln.startswith("warning: the mount point")]
    assert len(lines) == 1 and s["warnings"] == [lines[0][len("warning: "):]]
    lo, hi = trimesh.load(counter / "counter.unitsmm.STL").bounds
    # the origin lies below the part: its distance to the bounding box in closed form
    outside = np.linalg.norm(np.maximum(0, np.maximum(lo, -hi)))
    assert outside > FAR_MOUNT_MARGIN_MM
    assert s["mounting"]["outside_part_mm"] == pytest.approx(outside, abs=1e-3)
    assert f"is {outside:.0f} mm outside the part" in lines[0]
    # the fix: the centre of the underside, x and y of the box's middle, its lowest z
    fix = [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]
    assert "mount: {xyz: [" + ", ".join(f"{a:.1f}" for a in fix) + "], rpy: [0.0, 0.0, 0.0]}" in lines[0]
    assert "placement.mount" in lines[0]


# -- the bundled examples: mounted as the default cell says, no warning --------------------------------

@pytest.mark.parametrize("tape_file", sorted((ROOT / "tapes").glob("*.yaml")), ids=lambda p: p.stem)
def test_the_bundled_examples_are_mounted_without_warning(tape_file):
    tape = load_tape(tape_file)
    mesh = load_mesh(tape.placement.object_path)
    start = find_start(mesh, tape.placement.start_mm, tape.placement.direction, tape.placement.tolerance_mm)
    check = mount_check(mesh.vertices, mesh.face_normals[start.face], [0, 0, 0], [0, 0, 0], "cell")
    assert check.warnings == () and check.outside_mm == 0.0
    assert check.start_normal_angle_deg <= 90 + 1e-6  # the cylinders' and the sphere's sides: 90°


# -- synthetic boxes: the start normal and the mount point ---------------------------------------------

def test_a_tape_on_the_underside_gets_the_normal_warning_and_its_fix_works(tmp_path, capsys):
    box = write_box(tmp_path)
    code, s, err = map_json(capsys, tmp_path, tape_doc([-100, 0, -10]))
    assert code == 0 and len(s["warnings"]) == 1
    w = s["warnings"][0]
    assert s["mounting"]["start_normal_angle_deg"] == pytest.approx(180.0, abs=1e-6)
    assert "points 180° away from the sensor's +z" in err and w.startswith("the tape's start normal")
    # turned half a turn about x, the part sits on the sensor on its (old) top face, z = +10
    assert "mount: {xyz: [0.0, 0.0, 10.0], rpy: [180.0, 0.0, 0.0]}" in w
    R = Rotation.from_euler("xyz", [180, 0, 0], degrees=True).as_matrix()
    assert np.allclose(R @ [0, 0, -1], [0, 0, 1])  # the start normal, mounted, is +z
    assert np.allclose(-R.T @ [0, 0, 10], [0, 0, box.bounds[1, 2]])  # the mount point on the old top
    code, s, err = map_json(capsys, tmp_path, tape_doc([-100, 0, -10], mount={"xyz": [0, 0, 10],
                                                                             "rpy": [180, 0, 0]}), "--force")
    assert code == 0 and s["warnings"] == [] and "warning: " not in err


def test_a_side_face_at_90_degrees_is_no_warning_but_beyond_is(tmp_path):
    box = write_box(tmp_path, extents=(200.0, 200.0, 200.0))
    v = np.asarray(box.vertices)
    assert mount_check(v, [0, -1, 0], [0, 0, 0], [0, 0, 0], "cell").warnings == ()
    tilted = np.array([0.0, -np.cos(np.radians(30)), -np.sin(np.radians(30))])  # 120° from +z
    check = mount_check(v, tilted, [0, 0, 0], [0, 0, 0], "cell")
    assert check.start_normal_angle_deg == pytest.approx(120.0, abs=1e-9) and len(check.warnings) == 1
    # the suggested rpy turns that normal to +z
    rpy = [float(a) for a in check.warnings[0].split("rpy: [")[1].split("]")[0].split(",")]
    R = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    assert np.allclose(R @ tilted, [0, 0, 1], atol=2e-3)  # rounded to 0.1°
    # a mount turned 120° about x puts a +z normal 120° off, and the message says the mount came from the tape
    turned = mount_check(v, [0, 0, 1], [0, 0, 0], [120, 0, 0], "tape")
    assert turned.start_normal_angle_deg == pytest.approx(120.0, abs=1e-9) and "by placement.mount" in turned.warnings[0]


def test_a_part_far_from_its_origin_gets_the_far_mount_warning(tmp_path, capsys):
    write_box(tmp_path, extents=(300.0, 300.0, 20.0), shift=(0.0, 0.0, 500.0))
    code, s, err = map_json(capsys, tmp_path, tape_doc([-100, 0, 510]))
    assert code == 0 and len(s["warnings"]) == 1 and s["warnings"][0].startswith("the mount point")
    assert s["mounting"]["outside_part_mm"] == pytest.approx(490.0, abs=1e-6)  # z from 490 to 510
    assert "mount: {xyz: [0.0, 0.0, -490.0], rpy: [0.0, 0.0, 0.0]}" in s["warnings"][0]
    # 50 mm is the margin: at 40 mm below the part, no warning
    near = mount_check(np.array([[0, 0, 40.0], [10, 10, 60.0]]), [0, 0, 1], [0, 0, 0], [0, 0, 0], "cell")
    assert near.outside_mm == pytest.approx(40.0) and near.warnings == ()


# -- view: the mount frame is a node of the scene at the mount pose --------------------------------------

def test_the_view_has_a_mount_node_at_the_mount_pose(tmp_path, capsys):
    from tapeplan.verbs.view import run_view

    write_box(tmp_path, extents=(300.0, 300.0, 20.0))
    mount = {"xyz": [10, -20, -30], "rpy": [0, 0, 30]}
    code, s, _ = map_json(capsys, tmp_path, tape_doc([-100, 0, 10], mount=mount, length=150))
    assert code == 0
    doc = run_view(tmp_path / "out" / "t.path.json", png=False)
    assert "mount" in doc["nodes"]
    scene = trimesh.load(tmp_path / "out" / "t.view.glb")
    T, _ = scene.graph["mount"]
    # M: O seen from the sensor's mount frame; the node is the mount frame seen from O, M⁻¹
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("xyz", mount["rpy"], degrees=True).as_matrix()
    M[:3, 3] = mount["xyz"]
    assert np.abs(T - np.linalg.inv(M)).max() < 1e-4
    # its axes: x red, y green, z blue, each along its own axis of the node
    g = scene.geometry["mount"]
    colours = np.asarray(g.visual.face_colors)[:, :3]
    for axis, rgb in enumerate(((220, 30, 30), (30, 170, 30), (30, 60, 230))):
        tips = np.asarray(g.vertices)[np.unique(np.asarray(g.faces)[np.all(colours == rgb, axis=1)])]
        assert tips[:, axis].max() > 10 * np.abs(np.delete(tips, axis, axis=1)).max()

"""tapeplan view: the GLB scene and the PNG of a mapped tape and of a plan.

One short tape (a 60 mm line on the dome) is mapped and planned on the coarse grid
once; the checks measure the scenes as a viewer would load them back.
"""

import json
import shutil

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial import cKDTree

from tapeplan.cli import main
from tapeplan.errors import InputError
from tapeplan.formats.files import read_csv_columns
from tapeplan.verbs.view import run_view

from planning import GRID, ROOT

LINKS = [f"robot.link_{k}" for k in range(8)]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """short.path.json and short.plan/ (60 mm, one part), viewed both ways."""
    out = tmp_path_factory.mktemp("view")
    shutil.copy(ROOT / "objects" / "dome.stl", out / "dome.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "dome-straight.yaml").read_text())
    tape.update(name="short", path={"segments": [{"line": 60}]})
    tape["placement"]["object"] = "dome.stl"
    (out / "short.yaml").write_text(yaml.safe_dump(tape))
    assert main(["map", str(out / "short.yaml"), "--out", str(out)]) == 0
    assert main(["startpose", str(out / "short.path.json"), "--workers", "1", *GRID]) == 0
    manifest = run_view(out / "short.path.json", size_px=(640, 360))
    plan = run_view(out / "short.plan")
    return out, manifest, plan


def _scene(path):
    return trimesh.load(path, force="scene")


def _part(out):
    from tapeplan.formats.mesh_file import load_mesh

    mesh = load_mesh(out / "dome.stl")
    return mesh, trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)


def test_the_files_and_the_summary(made):
    out, m, p = made
    assert m["kind"] == "tapeplan.view" and m["written"] == ["short.view.glb", "short.view.png", "short.view.json"]
    assert m["glb"] == (out / "short.view.glb").as_posix() and m["png"] == (out / "short.view.png").as_posix()
    assert m["nodes"] == ["part", "tape", "tape_edges", "mount"]
    assert p["written"] == ["view.glb", "view.png", "view.json"] and p["out_dir"] == (out / "short.plan").as_posix()
    assert {"part", "tape", "tape_edges", "roll", "sensor", "mount", *LINKS} <= set(p["nodes"])
    assert not list(out.rglob("*.part"))  # no temporary file left behind


def test_an_unchanged_view_is_not_redrawn(made):
    """The record (view.json) names the inputs by sha256: a second view does nothing."""
    from tapeplan.verbs.view import run_view

    out, _, p = made
    glb = out / "short.plan" / "view.glb"
    before = glb.stat().st_mtime_ns
    again = run_view(out / "short.plan")
    assert again["skipped"] and again["written"] == [] and glb.stat().st_mtime_ns == before
    assert again["nodes"] == p["nodes"]


def test_the_scenes_load_back_with_every_node(made):
    out, m, p = made
    mesh, _ = _part(out)
    for glb, nodes in ((m["glb"], m["nodes"]), (p["glb"], p["nodes"])):
        scene = _scene(glb)
        assert set(nodes) <= set(scene.graph.nodes_geometry)
        assert len(scene.geometry["part"].vertices) == len(mesh.vertices)
        assert len(scene.geometry["part"].faces) == len(mesh.faces)
        # Path3D survives GLB (as glTF lines)
        assert isinstance(scene.geometry["tape_edges"], trimesh.path.Path3D)
        assert scene.metadata["units"] == "mm"


def test_the_ribbon_lies_on_the_part_and_is_as_wide_as_the_tape(made):
    out, m, p = made
    _, part = _part(out)
    ribbon = _scene(m["glb"]).geometry["tape"]
    v = np.asarray(ribbon.vertices)
    closest, dist, _ = trimesh.proximity.closest_point(part, v)
    print(f"ribbon above the part: {dist.min():.4f} … {dist.max():.4f} mm")
    # the documented lift (docs/view.md): 1e-4 of the part's diagonal, 0.05 … 0.5 mm (the dome: 0.05)
    lift = float(np.clip(1e-4 * np.linalg.norm(np.ptp(part.vertices, axis=0)), 0.05, 0.5))
    assert ribbon.metadata["offset_mm"] == pytest.approx(lift)
    assert dist.max() < lift + 0.05 and dist.min() > lift - 0.03  # on it, and floating just above it
    c = ribbon.metadata["columns"]
    on_part = closest.reshape(-1, c, 3)
    width = np.linalg.norm(np.diff(on_part, axis=1), axis=2).sum(axis=1)
    print(f"ribbon width on the part: {width.min():.4f} … {width.max():.4f} mm")
    tape_width = yaml.safe_load((out / "short.yaml").read_text())["width"]
    assert np.abs(width - tape_width).max() < 0.01
    rows = read_csv_columns(out / "short.frames.csv")
    # a cross-section every 1 mm, none dropped (the last row, p = L, may be a hair after ⌊L⌋: drawn once)
    distinct = np.concatenate(([True], np.diff(rows["p"]) > 1e-3))
    assert len(v) == c * distinct.sum() and ribbon.metadata["rows_dropped"] == 0
    centre = np.column_stack([rows[k] for k in "xyz"])[distinct]
    assert np.linalg.norm(v.reshape(-1, c, 3)[:, c // 2] - centre, axis=1).max() < 0.06
    # the edge lines are the ribbon's outer columns
    edges = np.asarray(_scene(m["glb"]).geometry["tape_edges"].vertices)
    outer = np.concatenate((v.reshape(-1, c, 3)[:, 0], v.reshape(-1, c, 3)[:, -1]))
    assert cKDTree(outer).query(edges)[0].max() < 1e-4
    assert len(np.unique(np.round(edges, 6), axis=0)) == len(outer)
    # the plan draws the same ribbon (its own controller path, in the part's frame)
    plan_ribbon = np.asarray(_scene(p["glb"]).geometry["tape"].vertices)
    assert plan_ribbon.shape == v.shape and np.abs(plan_ribbon - v).max() < 1e-4


def test_the_mount_frame_is_at_the_mount_pose(made):
    """The dome's tape has no placement.mount: the default cell's mount (identity) puts the
    mount frame at O in the manifest's scene, and at the part's pose in the plan's."""
    out, m, p = made
    T, _ = _scene(m["glb"]).graph["mount"]
    assert np.abs(T - np.eye(4)).max() < 1e-9
    plan_scene = _scene(p["glb"])
    T_mount, _ = plan_scene.graph["mount"]
    T_part, _ = plan_scene.graph["part"]
    assert np.abs(T_mount - T_part).max() < 1e-6


def test_the_robot_links_and_the_sensor_are_at_the_forward_kinematics_of_q_start(made):
    import pinocchio as pin

    from tapeplan.robot.model import load_robot

    out, _, p = made
    plan = json.loads((out / "short.plan" / "plan.json").read_text())
    scene = _scene(p["glb"])
    robot = load_robot()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.array(plan["q_start_rad"]))
    worst = 0.0
    for name, frame in [(n, n.split(".")[1]) for n in LINKS] + [("sensor", "flange")]:
        T = data.oMf[robot.model.getFrameId(frame)].homogeneous.copy()
        T[:3, 3] *= 1000
        worst = max(worst, np.abs(scene.graph.get(name)[0] - T).max())
    print(f"link poses vs FK: {worst:.2e} (mm and rotation entries)")
    assert worst < 1e-6


def test_the_roll_is_at_the_approach_distance_from_the_path_start(made):
    out, _, p = made
    plan = json.loads((out / "short.plan" / "plan.json").read_text())
    scene = _scene(p["glb"])
    T_roll = scene.graph.get("roll")[0]
    T_part = scene.graph.get("part")[0]
    assert np.allclose(scene.graph.get("tape")[0], T_part)
    rows = read_csv_columns(out / "short.frames.csv")
    start = T_part @ np.array([rows["x"][0], rows["y"][0], rows["z"][0], 1.0])
    axis, r = T_roll[:3, 2], start[:3] - T_roll[:3, 3]
    radial = np.linalg.norm(r - (r @ axis) * axis)
    xi3 = plan["phases"][0]["xi3_from_mm"]
    print(f"path start to roll axis: {radial:.5f} mm (approach ξ3 {xi3} mm)")
    assert xi3 == 30.0 and abs(radial - xi3) < 0.01
    assert abs(r @ axis) < 0.5 * plan["cell"]["resolved"]["roll"]["length"]  # beside the roll, not past its end
    roll = np.asarray(scene.geometry["roll"].vertices)
    along = roll @ [0, 0, 1]
    assert np.ptp(along) == pytest.approx(plan["cell"]["resolved"]["roll"]["length"])
    assert np.linalg.norm(roll[:, :2], axis=1).max() == pytest.approx(plan["cell"]["resolved"]["roll"]["radius"])


def test_the_pictures_are_pngs_of_the_requested_size_and_not_blank(made):
    from PIL import Image

    _, m, p = made
    for path, size in ((m["png"], (640, 360)), (p["png"], (1600, 900))):
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size == size
            px = np.asarray(im.convert("RGB"), dtype=float)
        assert px.std() > 20  # a picture, not a blank page
        assert (np.abs(px - [255, 140, 0]).sum(axis=2) < 120).sum() > 50  # the tape's orange is in it


def test_bad_inputs_raise_input_error_and_write_nothing(made, tmp_path):
    out, _, _ = made
    dest = tmp_path / "out"
    with pytest.raises(InputError, match="nope.path.json: no such file"):
        run_view(tmp_path / "nope.path.json", dest)
    (tmp_path / "x.json").write_text('{"kind": "something else"}')
    with pytest.raises(InputError, match="x.json: not a path manifest"):
        run_view(tmp_path / "x.json", dest)
    (tmp_path / "empty.plan").mkdir()
    with pytest.raises(InputError, match="empty.plan: plan.json is missing"):
        run_view(tmp_path / "empty.plan", dest)
    # the mesh changed since the map and since the plan
    doc = json.loads((out / "short.path.json").read_text())
    doc["object"]["sha256"] = "0" * 64
    (tmp_path / "short.path.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"dome.stl: the part's mesh changed .*sha256 mismatch"):
        run_view(tmp_path / "short.path.json", dest)
    shutil.copytree(out / "short.plan", tmp_path / "short.plan", ignore=shutil.ignore_patterns("view.*"))
    plan = json.loads((tmp_path / "short.plan" / "plan.json").read_text())
    plan["object"]["sha256"] = "0" * 64
    (tmp_path / "short.plan" / "plan.json").write_text(json.dumps(plan))
    with pytest.raises(InputError, match="sha256 mismatch"):
        run_view(tmp_path / "short.plan")
    assert not dest.exists()
    assert sorted(f.name for f in (tmp_path / "short.plan").iterdir()) == sorted(
        f.name for f in (out / "short.plan").iterdir() if not f.name.startswith("view."))


def test_a_failure_while_writing_leaves_no_file(made, tmp_path, monkeypatch):
    import tapeplan.verbs.view as view

    out, _, _ = made

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(view, "render_png", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        run_view(out / "short.path.json", tmp_path)
    assert list(tmp_path.iterdir()) == []

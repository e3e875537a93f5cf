"""Issue 13, point 8: the tape drawn on a CAD part's large flat faces, in view.glb and view.png.

A box of 12 triangles (two per face, 1000 mm square top): the ribbon floats above its top
face by exactly the documented lift (``render.ribbon.ribbon_lift_mm``: 1e-4 of the part's
diagonal, 0.05 … 0.5 mm), and the painter of view.png draws the tape over the two big
triangles it lies on, whose centres are up to 500 mm nearer the camera than the tape.
"""

import numpy as np
import pytest
import trimesh
import yaml

from tapeplan.cli import main
from tapeplan.render.ribbon import RIBBON_MAX_LIFT_MM, RIBBON_OFFSET_MM, ribbon_lift_mm
from tapeplan.render.scene import COLOURS

EXTENTS = (1000.0, 1000.0, 20.0)


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    """The box mapped with a 300 mm line + arc on its top face and viewed (GLB, and nodes for the PNG)."""
    where = tmp_path_factory.mktemp("plate")
    box = trimesh.creation.box(extents=EXTENTS)
    box.export(where / "box.stl")
    doc = {"name": "t", "width": 20, "path": {"segments": [{"line": 200}, {"arc": {"radius": 150, "angle": 40}}]},
           "placement": {"object": "box.stl", "start": [-300, -100, 10], "direction": [1, 0, 0]}}
    (where / "t.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(where / "t.yaml"), "--surface", "flat", "--out", str(where)]) == 0
    assert main(["view", str(where / "t.path.json"), "--no-png"]) == 0
    return where, box


def test_the_lift_rule_scales_with_the_part_and_is_bounded():
    assert ribbon_lift_mm(np.array([[0, 0, 0], [30, 40, 0.0]])) == RIBBON_OFFSET_MM == 0.05  # 50 mm: the floor
    assert ribbon_lift_mm(np.array([[0, 0, 0], [3000, 4000, 0.0]])) == pytest.approx(0.5)  # 5 m: 1e-4 of it
    assert ribbon_lift_mm(np.array([[0, 0, 0], [30000, 40000, 0.0]])) == RIBBON_MAX_LIFT_MM == 0.5  # the cap
    # the bundled examples (diagonals 317 … 346 mm) keep 0.05 mm
    assert ribbon_lift_mm(np.array([[-100, -100, -100], [100, 100, 100.0]])) == 0.05


def test_the_ribbon_is_the_documented_lift_above_a_flat_face_of_two_triangles(plate):
    where, box = plate
    scene = trimesh.load(where / "t.view.glb")
    ribbon = scene.geometry["tape"]
    v = np.asarray(ribbon.vertices)
    lift = 1e-4 * np.linalg.norm(EXTENTS)  # 0.1414 mm: the rule, from the box's size
    assert RIBBON_OFFSET_MM < lift < RIBBON_MAX_LIFT_MM
    _, dist, tri = trimesh.proximity.closest_point(box, v)
    print(f"ribbon above the top face: {dist.min():.6f} … {dist.max():.6f} mm (rule {lift:.6f})")
    assert np.all(box.face_normals[tri][:, 2] > 0.999)  # all on the top face
    assert np.abs(dist - lift).max() < 1e-4 and dist.max() <= lift + 1e-4
    assert ribbon.metadata["offset_mm"] == pytest.approx(lift)
    assert np.abs(v[:, 2] - (EXTENTS[2] / 2 + lift)).max() < 1e-4  # above it, not below


def test_the_picture_draws_the_tape_over_the_large_face_it_lies_on(plate):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tapeplan.formats.files import read_csv_columns
    from tapeplan.render.raster import OVERVIEW_VIEW, camera_basis, close_up_direction, draw_panel, png_soups, \
        view_direction
    from tapeplan.verbs.view import manifest_nodes

    where, _ = plate
    nodes, _ = manifest_nodes(where / "t.path.json")
    soups = [s for s in png_soups(nodes) if s.kind in ("part", "tape")]
    part = next(s for s in soups if s.kind == "part")
    # under the tape: the top face's two triangles (the 20 mm sides are slivers the picture leaves out)
    top = np.all(np.abs(part.tris[:, :, 2] - EXTENTS[2] / 2) < 1e-9, axis=1)
    assert top.sum() == 2 and np.array_equal(part.under_tape, top)
    direction = close_up_direction(soups, view_direction(*OVERVIEW_VIEW))
    w, h = 800, 450
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    draw_panel(ax, soups, direction, "", (w, h))
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(int)
    rows = read_csv_columns(where / "t.frames.csv")
    centre = np.column_stack([rows[k] for k in "xyz"])
    px = ax.transData.transform((centre @ camera_basis(direction).T)[:, :2])
    plt.close(fig)
    i, j = np.round(h - px[:, 1]).astype(int), np.round(px[:, 0]).astype(int)
    colour = rgb[i, j]
    # the tape's orange, shaded: red well above green well above blue; the part is grey
    orange = (colour[:, 0] > colour[:, 1] + 40) & (colour[:, 1] > colour[:, 2] + 40)
    print(f"tape-coloured pixels on the centre line: {orange.mean():.3f} of {len(orange)}")
    assert orange.mean() > 0.95
    tape = np.asarray(COLOURS["tape"][:3])
    assert tape[0] > tape[1] > tape[2]


def test_map_plot_draws_the_tape_over_a_thin_disc(tmp_path, monkeypatch):
    """A 2 mm disc: mplot3d's depth sort of whole collections put the disc's faces over the tape
    (and the panel was framed on the near faces); the tape is now drawn over the part, framed on it."""
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d import proj3d
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    from tapeplan.formats.files import read_csv_columns

    figures = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figures.append(fig))  # keep the figure to look at
    trimesh.creation.cylinder(radius=100, height=2, sections=64).export(tmp_path / "disc.stl")
    doc = {"name": "d", "width": 20, "path": {"segments": [{"line": 80}, {"arc": {"radius": 60, "angle": 90}}]},
           "placement": {"object": "disc.stl", "start": [-60, -30, 1], "direction": [1, 0, 0]}}
    (tmp_path / "d.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(tmp_path / "d.yaml"), "--surface", "flat", "--plot", "--out", str(tmp_path)]) == 0
    fig = figures[-1]
    ax = fig.axes[0]
    assert ax.computed_zorder is False
    part = [c for c in ax.collections if isinstance(c, Poly3DCollection)]
    edges = [c for c in ax.collections if isinstance(c, Line3DCollection) and c.get_array() is not None]
    assert part and len(edges) == 2 and max(c.zorder for c in part) < min(c.zorder for c in edges)
    rows = read_csv_columns(tmp_path / "d.frames.csv")
    centre = np.column_stack([rows[k] for k in "xyz"])
    for lim, v in zip((ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()), centre.T):
        assert lim[0] < v.min() and v.max() < lim[1]
    # the black centre line is there, over the disc, at its projected pixels (±1 px)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].astype(int)
    x2, y2, _ = proj3d.proj_transform(*centre.T, ax.get_proj())
    px = ax.transData.transform(np.column_stack((x2, y2)))
    h = rgb.shape[0]
    dark = [rgb[max(0, i - 1):i + 2, max(0, j - 1):j + 2].sum(axis=2).min() < 200
            for i, j in zip(np.round(h - px[:, 1]).astype(int), np.round(px[:, 0]).astype(int))]
    print(f"centre line drawn at {np.mean(dark):.3f} of {len(dark)} points")
    assert np.mean(dark) > 0.9
    monkeypatch.undo()
    plt.close("all")

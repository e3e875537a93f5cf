"""Issue 7: property-based tests (hypothesis) of the tape and cell schemas and the planar path.

Valid random segment lists map onto a plane exactly as the planar path (a plane is developable:
the mapping is a rigid motion of the planar path) and unroll back to it; random invalid values
each give exit 2 with a one-line message naming the field, and write nothing.
"""

import copy
import json
import math
import os

import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tapeplan.formats.cell_file import DEFAULT_CELL
from tapeplan.cli import main
from tapeplan.formats.files import read_csv_columns
from tapeplan.geometry.planar import planar_path_from_pieces

# CI runs a fixed set of examples (derandomize) so that a red run can be rerun as it was; set
# TAPEPLAN_HYPOTHESIS_EXAMPLES=N to draw N fresh random examples per test instead.
EXPLORE = int(os.environ.get("TAPEPLAN_HYPOTHESIS_EXAMPLES", "0"))


def _settings(max_examples):
    return settings(max_examples=EXPLORE or max_examples, derandomize=not EXPLORE, database=None,
                    deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    """A flat 800 × 800 mm plate (z = 0 on top), irregularly triangulated (no edge lines along
    the path directions), 10 mm thick so it is a closed solid."""
    from scipy.spatial import Delaunay

    d = tmp_path_factory.mktemp("plane")
    rng = np.random.default_rng(3)
    g = np.linspace(-400, 400, 61)
    xy = np.array([(x, y) for x in g for y in g])
    inner = (np.abs(xy) < 399).all(axis=1)
    xy[inner] += rng.uniform(-4, 4, (inner.sum(), 2))
    top = Delaunay(xy).simplices
    n = len(xy)
    verts = np.vstack((np.column_stack((xy, np.zeros(n))), np.column_stack((xy, np.full(n, -10.0)))))
    faces = [top, top[:, ::-1] + n]
    boundary = trimesh.Trimesh(np.column_stack((xy, np.zeros(n))), top, process=False).outline()
    for ent in boundary.entities:
        loop = ent.points
        for a, b in zip(loop[:-1], loop[1:]):
            faces.append(np.array([[a, b + n, b], [a, a + n, b + n]]))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=True)
    trimesh.repair.fix_normals(mesh)
    mesh.export(d / "plane.stl")
    return d


# -- valid tapes ---------------------------------------------------------------------------------

line = st.floats(5, 40).map(lambda v: {"line": round(v, 3)})
arc = st.tuples(st.floats(30, 300), st.floats(5, 60), st.booleans()).map(
    lambda t: {"arc": {"radius": round(t[0], 3), "angle": round(t[1] if t[2] else -t[1], 3)}})
clothoid = st.tuples(st.floats(10, 40), st.floats(-0.02, 0.02), st.floats(-0.02, 0.02)).map(
    lambda t: {"clothoid": {"length": round(t[0], 3), "k0": round(t[1], 5), "k1": round(t[2], 5)}})
segments = st.lists(st.one_of(line, arc, clothoid), min_size=1, max_size=5)


def _planar(segs):
    """The planar path of a segment list, built directly (mm, 1/mm)."""
    lengths, k0, k1 = [], [], []
    for s in segs:
        (kind, v), = s.items()
        if kind == "line":
            lengths.append(v), k0.append(0.0), k1.append(0.0)
        elif kind == "arc":
            k = math.copysign(1 / v["radius"], v["angle"])
            lengths.append(v["radius"] * math.radians(abs(v["angle"]))), k0.append(k), k1.append(k)
        else:
            lengths.append(v["length"]), k0.append(v["k0"]), k1.append(v["k1"])
    return planar_path_from_pieces(lengths, k0, k1)


@_settings(8)
@given(segs=segments, heading=st.floats(0, 2 * math.pi))
def test_random_valid_tapes_map_onto_a_plane_as_their_planar_path_and_unroll_back(plane, tmp_path_factory,
                                                                                   capsys, segs, heading):
    planar = _planar(segs)
    # The plate reaches 400 mm from the start: a longer tape would wrap round its edge (rightly so)
    # and leave the plane this test compares with.
    assume(planar.total_length < 380)
    work = tmp_path_factory.mktemp("valid")
    direction = [math.cos(heading), math.sin(heading), 0.0]
    tape = {"name": "r", "width": 10, "path": {"segments": segs},
            "placement": {"object": str(plane / "plane.stl"), "start": [0, 0, 0], "direction": direction}}
    (work / "r.yaml").write_text(yaml.safe_dump(tape))
    assert main(["map", str(work / "r.yaml"), "--out", str(work), "--surface", "flat", "--step", "1",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["length_mm"] == pytest.approx(planar.total_length, rel=1e-9)
    cols = read_csv_columns(work / "r.path.csv")
    xy = np.asarray(planar.position(cols["p"]))[:, :2]
    # the tape frame's x along the start direction, y to its left (seen from the normal, +z)
    c, s = math.cos(heading), math.sin(heading)
    expected = np.column_stack((c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]))
    got = np.column_stack((cols["x"], cols["y"]))
    assert np.abs(got - expected).max() < 1e-6 and np.abs(cols["z"]).max() < 1e-9
    # unroll gives the planar tape back (its own frame: start at the origin along +x)
    out = work / "u.yaml"
    assert main(["unroll", str(work / "r.path.csv"), "--object", str(plane / "plane.stl"), "-o", str(out),
                 "--surface", "flat"]) == 0
    capsys.readouterr()
    from scipy.spatial import cKDTree

    points = np.array(yaml.safe_load(out.read_text())["path"]["points"], dtype=float)
    n = int(planar.total_length / 2e-4) + 2  # samples 0.2 µm apart: nearest sample within 0.1 µm
    dense = np.asarray(planar.position(np.linspace(0, planar.total_length, n)))[:, :2]
    # Unrolling works from the 1 mm samples, fitted smoothly: next to a curvature jump Δκ the
    # fit rounds it, by up to ~0.75 Δκ h² (measured: 0.025 mm at a line → R 30 mm arc, h = 1 mm).
    # The ends are clamped to the path file's tangents and κg, so a curvature change within two
    # samples of an end does not tilt the whole tape (it did: 0.47 mm at the end of a 2.6 mm
    # arc then a 20 mm line).
    sag = max(1e-3, np.abs(planar.curvature(cols["p"])).max())
    assert cKDTree(dense).query(points)[0].max() < sag
    assert np.linalg.norm(points[-1] - dense[-1]) < sag
    # ... and the unrolled tape (points and their ends) maps again where the original did.
    again = yaml.safe_load(out.read_text())
    again.update(name="a", placement=tape["placement"])
    (work / "a.yaml").write_text(yaml.safe_dump(again))
    assert main(["map", str(work / "a.yaml"), "--out", str(work), "--surface", "flat", "--step", "1"]) == 0
    capsys.readouterr()
    remapped = read_csv_columns(work / "a.path.csv")
    assert cKDTree(np.column_stack((cols["x"], cols["y"]))).query(
        np.column_stack((remapped["x"], remapped["y"])))[0].max() < sag + 0.5  # 1 mm rows: ≤ 0.5 mm apart
    assert math.hypot(remapped["x"][-1] - cols["x"][-1], remapped["y"][-1] - cols["y"][-1]) < 2 * sag


# -- invalid tapes ---------------------------------------------------------------------------------

GOOD = {"name": "t", "width": 20,
        "path": {"segments": [{"line": 30}, {"arc": {"radius": 80, "angle": 20}},
                              {"clothoid": {"length": 20, "k0": 0.0, "k1": 0.01}}]},
        "placement": {"object": "plane.stl", "start": [0, 0, 0], "direction": [1, 0, 0]}}

not_a_number = st.one_of(st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")),
                         st.text(min_size=1, max_size=5), st.lists(st.integers(), max_size=2), st.booleans(),
                         st.none())
not_positive = st.one_of(st.floats(max_value=0, allow_nan=False), not_a_number)

#: (dotted location, strategy of bad values, what the message names)
TAPE_FIELDS = [
    ("width", not_positive, "width"),
    ("path.segments.0.line", not_positive, "path.segments[0].line"),
    ("path.segments.1.arc.radius", not_positive, "path.segments[1].arc.radius"),
    ("path.segments.1.arc.angle", st.one_of(st.just(0), not_a_number), "path.segments[1].arc.angle"),
    ("path.segments.2.clothoid.length", not_positive, "path.segments[2].clothoid.length"),
    ("path.segments.2.clothoid.k1", not_a_number, "path.segments[2].clothoid.k1"),
    ("path.segments", st.one_of(st.just([]), st.text(max_size=3), st.integers()), "path.segments"),
    ("placement.start", st.one_of(st.lists(st.floats(), max_size=2), st.text(max_size=3)), "placement.start"),
    ("placement.start.1", not_a_number, "placement.start"),
    ("placement.direction.0", not_a_number, "placement.direction"),
    ("strain_limit", not_positive, "strain_limit"),
    ("name", st.one_of(st.just(""), st.just("a/b"), st.integers(), st.just(" x")), "name"),
]


def _set(doc, dotted, value):
    d = copy.deepcopy(doc)
    keys = dotted.split(".")
    cur = d
    for k in keys[:-1]:
        cur = cur[int(k)] if k.isdigit() else cur[k]
    cur[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
    return d


def _refused(capsys, tmp_path, args, names):
    code = main([str(a) for a in args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: "), err
    assert names in err[0], err[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@_settings(40)
@given(data=st.data())
def test_random_invalid_tape_fields_are_refused_naming_the_field(plane, tmp_path_factory, capsys, data):
    where, values, names = data.draw(st.sampled_from(TAPE_FIELDS))
    work = tmp_path_factory.mktemp("bad")
    doc = _set(GOOD, where, data.draw(values))
    doc["placement"]["object"] = str(plane / "plane.stl")
    (work / "t.yaml").write_text(yaml.safe_dump(doc, allow_unicode=True))
    _refused(capsys, work, ["map", work / "t.yaml", "--out", work / "out"], names)


@_settings(12)
@given(key=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12),
       where=st.sampled_from(["", "path", "placement", "path.segments.1.arc"]))
def test_unknown_keys_are_refused_naming_them(plane, tmp_path_factory, capsys, key, where):
    known = {"": set(GOOD) | {"outline", "strain_limit", "unrolled"},
             "path": {"segments", "points", "ends", "dxf", "svg", "layer", "units", "start"},
             "placement": {"object", "start", "direction", "tolerance", "mount"},
             "path.segments.1.arc": {"radius", "angle"}}[where]
    if key in known:
        return
    doc = copy.deepcopy(GOOD)
    doc["placement"]["object"] = str(plane / "plane.stl")
    target = doc
    for k in filter(None, where.split(".")):
        target = target[int(k)] if k.isdigit() else target[k]
    target[key] = 1
    work = tmp_path_factory.mktemp("unknown")
    (work / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, work, ["map", work / "t.yaml", "--out", work / "out"], f"{key} is not a known field")


POINTS = {"name": "t", "width": 20, "path": {"points": [[0, 0], [10, 0], [20, 1], [30, 3], [40, 6]]},
          "placement": {"object": "plane.stl", "start": [0, 0, 0], "direction": [1, 0, 0]}}


@pytest.mark.parametrize("ends,names", [
    ({"start": {"heading": 0, "curvature": 0}}, "path.ends.end is missing"),
    ({"start": {"heading": float("nan"), "curvature": 0}, "end": {"heading": 10, "curvature": 0}},
     "path.ends.start.heading"),
    ({"start": {"heading": 0, "curvature": 2.0}, "end": {"heading": 10, "curvature": 0}},
     "path.ends.start.curvature"),
    ({"start": {"heading": 0, "curvature": 0}, "end": {"heading": 10, "kappa": 0}}, "kappa is not a known field"),
    ("segments", "path.ends is only read with points"),
])
def test_point_path_ends_are_checked(plane, tmp_path, capsys, ends, names):
    doc = copy.deepcopy(POINTS)
    doc["placement"]["object"] = str(plane / "plane.stl")
    if ends == "segments":
        doc["path"] = {"segments": [{"line": 30}], "ends": {}}
    else:
        doc["path"]["ends"] = ends
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, tmp_path, ["map", tmp_path / "t.yaml", "--out", tmp_path / "out"], names)


@pytest.mark.parametrize("drop,names", [("width", "width is missing"), ("placement", "placement is missing"),
                                        ("placement.start", "placement.start is missing")])
def test_missing_fields_are_named(plane, tmp_path, capsys, drop, names):
    doc = copy.deepcopy(GOOD)
    doc["placement"]["object"] = str(plane / "plane.stl")
    *parents, last = drop.split(".")
    target = doc
    for k in parents:
        target = target[k]
    del target[last]
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, tmp_path, ["map", tmp_path / "t.yaml", "--out", tmp_path / "out"], names)


@_settings(8)
@given(scale=st.sampled_from([1000.0, 0.001]), x=st.floats(20, 300), y=st.floats(-300, 300))
def test_m_for_mm_puts_the_start_far_away_and_is_refused(plane, tmp_path_factory, capsys, scale, x, y):
    """A start written in the wrong unit lands metres (or µm-scaled: the origin) away."""
    work = tmp_path_factory.mktemp("units")
    doc = copy.deepcopy(GOOD)
    doc["placement"].update(object=str(plane / "plane.stl"), start=[x * scale, y * scale, 5.0 * scale + 3.0])
    (work / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, work, ["map", work / "t.yaml", "--out", work / "out"], "placement.start is")


def test_a_missing_mesh_file_is_named(tmp_path, capsys):
    doc = copy.deepcopy(GOOD)
    doc["placement"]["object"] = "nowhere.stl"
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, tmp_path, ["map", tmp_path / "t.yaml", "--out", tmp_path / "out"], "nowhere.stl: no such file")


# -- invalid cells ---------------------------------------------------------------------------------

CELL_FIELDS = [
    ("roll.radius", not_positive, "roll.radius"),
    ("roll.length", not_positive, "roll.length"),
    ("roll.layer_stiffness", not_positive, "roll.layer_stiffness"),
    ("process.speed", not_positive, "process.speed"),
    ("process.normal_force", not_positive, "process.normal_force"),
    ("impedance.stiffness", st.one_of(st.lists(st.floats(1, 10), max_size=5), st.text(max_size=3)),
     "impedance.stiffness"),
    ("robot.home", st.one_of(st.lists(st.floats(-10, 10), max_size=6), st.just("home")), "robot.home"),
    ("tool.xyz.0", not_a_number, "tool.xyz"),
    ("obstacles.0.size", st.one_of(st.just([1, 2]), st.just([-1, 1, 1]), st.text(max_size=2)), "obstacles[0].size"),
    ("nullspace.damping", not_positive, "nullspace.damping"),
]


@_settings(25)
@given(data=st.data())
def test_random_invalid_cell_fields_are_refused_naming_the_field(plane, tmp_path_factory, capsys, data):
    where, values, names = data.draw(st.sampled_from(CELL_FIELDS))
    cell = yaml.safe_load(DEFAULT_CELL.read_text())
    work = tmp_path_factory.mktemp("cell")
    (work / "cell.yaml").write_text(yaml.safe_dump(_set(cell, where, data.draw(values)), allow_unicode=True))
    doc = copy.deepcopy(GOOD)
    doc["placement"]["object"] = str(plane / "plane.stl")
    (work / "t.yaml").write_text(yaml.safe_dump(doc))
    _refused(capsys, work, ["map", work / "t.yaml", "--out", work / "out", "--cell", work / "cell.yaml"], names)

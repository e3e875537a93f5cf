"""Issue 7: corrupted inputs for every verb get a one-line error naming the file, exit 2,
no traceback, and leave no output behind (outputs are written under temporary names and
renamed only on success)."""

import json
import shutil

import pytest
import yaml

from tapeplan.cli import main

from planning import GRID


@pytest.fixture(scope="module")
def good(short_helix_planned):
    """A mapped, planned and simulated 60 mm tape on the cylinder (tests/conftest.py): this
    module's copy."""
    return short_helix_planned


def _fail(capsys, code_expected, fragment, *args):
    """Run the CLI; assert the exit code and a single `error:` line containing ``fragment``."""
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == code_expected, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]
    return lines[0]


def _files(directory):
    return sorted(p.relative_to(directory).as_posix() for p in directory.rglob("*")) if directory.exists() else []


def _mesh_variants(good, tmp_path):
    """Broken copies of the part's mesh: (file name, bytes, fragment of the message)."""
    stl = (good / "cyl.stl").read_bytes()
    obj = "".join(f"v {i} {i % 7} {i % 3}\n" for i in range(30)) + "f 1 2 3\nf 4 5 6\nf 7 8"
    return [
        ("truncated.stl", stl[: len(stl) // 2 + 7], "truncated.stl"),
        ("header-only.stl", stl[:84], "header-only.stl"),
        ("garbage.stl", bytes(range(256)) * 64, "garbage.stl"),
        ("empty.stl", b"", "empty.stl"),
        ("truncated.obj", obj.encode(), "truncated.obj"),
        ("garbage.obj", b"\x89PNG\r\n\x1a\n" + bytes(range(200)), "garbage.obj"),
        ("nan.obj", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "nan.obj"),
        ("unknown.xyz", b"1 2 3\n", "unknown.xyz"),
    ]


@pytest.mark.parametrize("k", range(8))
def test_map_refuses_a_broken_mesh(good, tmp_path, capsys, k):
    name, data, fragment = _mesh_variants(good, tmp_path)[k]
    (tmp_path / name).write_bytes(data)
    tape = yaml.safe_load((good / "h.yaml").read_text())
    tape["placement"]["object"] = name
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(tape))
    _fail(capsys, 2, fragment, "map", tmp_path / "t.yaml", "--out", tmp_path / "out")
    assert _files(tmp_path / "out") == []


@pytest.mark.parametrize("content,fragment", [
    (b"\x00\xff\xfe garbage", "not a UTF-8 text file"),
    (b"- just\n- a list\n", "t.yaml"),
    (b"name: t\nwidth: 20\npath: {segments: [{line: 50}]\n", "not valid YAML"),  # truncated
    (b"", "t.yaml"),
])
def test_map_refuses_a_broken_tape_file(good, tmp_path, capsys, content, fragment):
    (tmp_path / "t.yaml").write_bytes(content)
    _fail(capsys, 2, fragment, "map", tmp_path / "t.yaml", "--out", tmp_path / "out")
    assert _files(tmp_path / "out") == []


@pytest.mark.parametrize("edit,fragment", [
    (lambda text: text[: len(text) // 2], "h.path.csv"),                      # truncated mid-row
    (lambda text: text.replace("\np,x,", "\np,q,", 1), "x"),                       # a column renamed
    (lambda text: text.replace("\n1", "\nabc", 1), "h.path.csv"),             # not a number
])
def test_unroll_refuses_a_broken_path_csv(good, tmp_path, capsys, edit, fragment):
    (tmp_path / "h.path.csv").write_text(edit((good / "h.path.csv").read_text()))
    out = tmp_path / "out"
    _fail(capsys, 2, fragment, "unroll", tmp_path / "h.path.csv", "--object", good / "cyl.stl",
          "-o", out / "u.yaml", "--dxf", out / "u.dxf", "--width", "25")
    assert _files(out) == []


@pytest.mark.parametrize("edit,fragment", [
    (lambda text: text[: len(text) // 2], "not a JSON file written by tapeplan map"),  # truncated
    (lambda text: "\x00\x01\x02", "h.path.json"),                               # garbage
    (lambda text: text.replace('"tapeplan.path"', '"tapeplan.plan"'), "h.path.json"),   # wrong kind
    (lambda text: json.dumps({k: v for k, v in json.loads(text).items() if k != "controller_path"}),
     "controller_path"),                                                      # a field missing
    (lambda text: text.replace(json.loads(text)["object"]["sha256"], "0" * 64), "sha256 mismatch"),
])
def test_startpose_refuses_a_broken_manifest(good, tmp_path, capsys, edit, fragment):
    shutil.copy(good / "cyl.stl", tmp_path / "cyl.stl")
    (tmp_path / "h.path.json").write_text(edit((good / "h.path.json").read_text()))
    _fail(capsys, 2, fragment, "startpose", tmp_path / "h.path.json", "--out", tmp_path / "out", *GRID)
    assert _files(tmp_path / "out") == []


def test_startpose_refuses_a_changed_mesh_and_a_broken_cell(good, tmp_path, capsys):
    work = tmp_path / "w"
    shutil.copytree(good, work, ignore=shutil.ignore_patterns("*.plan"))
    data = bytearray((work / "cyl.stl").read_bytes())
    data[200] ^= 0xFF  # one byte of one vertex
    (work / "cyl.stl").write_bytes(bytes(data))
    # The manifest names the original mesh by its absolute path: point it at the copy.
    manifest = json.loads((work / "h.path.json").read_text())
    manifest["object"]["source"] = (work / "cyl.stl").as_posix()
    (work / "h.path.json").write_text(json.dumps(manifest))
    _fail(capsys, 2, "sha256 mismatch", "startpose", work / "h.path.json", *GRID)
    assert not (work / "h.plan").exists()
    shutil.copy(good / "cyl.stl", work / "cyl.stl")
    (tmp_path / "cell.yaml").write_text("roll: {radius: [19\n")
    _fail(capsys, 2, "cell.yaml", "startpose", work / "h.path.json", "--cell", tmp_path / "cell.yaml", *GRID)
    assert not (work / "h.plan").exists()


@pytest.mark.parametrize("which,edit,fragment", [
    ("plan.json", lambda t: t[: len(t) // 3], "not valid JSON"),
    ("plan.json", lambda t: json.dumps({k: v for k, v in json.loads(t).items() if k != "phases"}), "phases"),
    ("plan.json", lambda t: json.dumps(json.loads(t) | {"q_start_rad": [0.0] * 6}), "q_start_rad"),
    ("plan.json", lambda t: json.dumps(json.loads(t) | {"format_version": 99}), "format_version"),
    ("trajectory.csv", lambda t: t[: len(t) // 2], "trajectory.csv: changed since the plan was made"),
    ("trajectory.csv", lambda t: t.replace("\nt,phase,", "\ntime,phase,", 1), "sha256 mismatch"),
])
def test_simulate_refuses_an_edited_plan(good, tmp_path, capsys, which, edit, fragment):
    plan = tmp_path / "h.plan"
    shutil.copytree(good / "h.plan", plan, ignore=shutil.ignore_patterns("sim.*"))
    (plan / which).write_text(edit((plan / which).read_text()))
    before = _files(plan)
    _fail(capsys, 2, fragment, "simulate", plan, "--force")
    assert _files(plan) == before  # no sim.json, sim.csv


def test_simulate_refuses_a_changed_mesh_and_a_missing_plan(good, tmp_path, capsys):
    plan = tmp_path / "h.plan"
    shutil.copytree(good / "h.plan", plan, ignore=shutil.ignore_patterns("sim.*"))
    doc = json.loads((plan / "plan.json").read_text())
    data = bytearray((good / "cyl.stl").read_bytes())
    data[300] ^= 0xFF
    (tmp_path / "cyl.stl").write_bytes(bytes(data))
    doc["object"]["source"] = (tmp_path / "cyl.stl").as_posix()
    (plan / "plan.json").write_text(json.dumps(doc))
    _fail(capsys, 2, "sha256 mismatch", "simulate", plan)
    assert not (plan / "sim.json").exists()
    _fail(capsys, 2, "not a plan directory", "simulate", tmp_path / "nowhere.plan")


def test_demo_refuses_bad_workers_before_writing_anything(tmp_path, capsys):
    out = tmp_path / "demo"
    _fail(capsys, 2, "--workers must be at least 1", "demo", "--out", out, "--workers", "0")
    assert _files(out) == []

"""Issue 7: every verb gives byte-identical outputs for identical inputs and seeds, with any
number of workers."""

import shutil

import yaml

from tapeplan.cli import main

from planning import GRID, ROOT


def _tree(directory):
    """{relative path: bytes} of every file below ``directory``."""
    return {p.relative_to(directory).as_posix(): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def _pipeline(work, workers):
    """map (with its picture), unroll (YAML + DXF), startpose, simulate (a seeded trial with
    sensor noise beside the realistic and ideal runs, picture) and view of a 79 mm tape on the
    cylinder, all into ``work``."""
    shutil.copy(ROOT / "objects" / "cylinder_r80.stl", work / "cyl.stl")
    tape = yaml.safe_load((ROOT / "tapes" / "cylinder-mixed.yaml").read_text())
    tape.update(name="d", path={"segments": [{"line": 20}, {"arc": {"radius": 150, "angle": 15}}, {"line": 20}]})
    tape["placement"]["object"] = "cyl.stl"
    (work / "d.yaml").write_text(yaml.safe_dump(tape))
    for args in (["map", work / "d.yaml", "--out", work, "--plot"],
                 ["unroll", work / "d.path.csv", "--object", work / "cyl.stl", "-o", work / "u" / "d.yaml",
                  "--dxf", work / "u" / "d.dxf", "--width", "25"],
                 ["startpose", work / "d.path.json", "--workers", str(workers), *GRID],
                 ["simulate", work / "d.plan", "--trials", "1", "--object-offset", "0.3,0.3,0.3",
                  "--sensor-noise", "0.05", "--seed", "7", "--plot"],
                 ["view", work / "d.plan"], ["view", work / "d.path.json"]):
        # (the faceted cylinder with mounting errors may fail the check: exit 4 is fine here)
        assert main([str(a) for a in args]) in ((0, 4) if args[0] == "simulate" else (0,)), args[0]


def test_every_verb_repeats_byte_for_byte(tmp_path, capsys):
    """The same pipeline twice in the same directory (outputs name their inputs by absolute
    path), the start-pose search once with one worker and once with two."""
    work = tmp_path / "w"
    trees = []
    for workers in (1, 2):
        work.mkdir()
        _pipeline(work, workers)
        trees.append(_tree(work))
        shutil.rmtree(work)
    capsys.readouterr()
    ta, tb = trees
    assert sorted(ta) == sorted(tb)
    # Every kind of output is there: CSV, JSON, YAML, DXF, PNG, GLB.
    assert {name.rsplit(".", 1)[-1] for name in ta} >= {"csv", "json", "yaml", "dxf", "png", "glb", "stl"}
    different = [name for name in ta if ta[name] != tb[name]]
    assert different == [], different

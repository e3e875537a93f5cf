"""The STEP tessellation cache (tapeplan.formats.mesh_cache): a cached read is the fresh read
bit for bit, a damaged or foreign entry is a miss that a fresh read replaces, the key follows
the file and the tolerance, and ``TAPEPLAN_CACHE_DIR=off`` reads uncached and writes nothing.

The parts are tests/data/make_step.py's cylinder (analytic faces) and, where OpenCASCADE's
bindings are installed, its free-form panel (B-spline faces read with OCP).
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tapeplan.formats.mesh_file as mesh_file
from tapeplan.errors import InputError
from tapeplan.formats import mesh_cache
from tapeplan.formats.mesh_file import load_mesh

_spec = importlib.util.spec_from_file_location("make_step", Path(__file__).parent / "data" / "make_step.py")
make_step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_step)

pytest.importorskip("cascadio")


@pytest.fixture
def cylinder(tmp_path):
    path = tmp_path / "cylinder.step"
    path.write_text(make_step.cylinder_step(30.0, 80.0))
    return path


@pytest.fixture(scope="module")
def panel(tmp_path_factory):
    pytest.importorskip("OCP")
    path = tmp_path_factory.mktemp("panel") / "panel.step"
    make_step.panel_step(path, rational=True)
    return path


def fresh(path, monkeypatch, tol=0.05):
    with monkeypatch.context() as m:
        m.setenv("TAPEPLAN_CACHE_DIR", "off")
        return load_mesh(path, step_tolerance_mm=tol)


def assert_same_mesh(a, b):
    assert a.vertices.dtype == b.vertices.dtype and np.array_equal(a.vertices, b.vertices)
    assert a.faces.dtype == b.faces.dtype and np.array_equal(a.faces, b.faces)
    assert a.repairs == b.repairs and a.sha256 == b.sha256
    assert np.array_equal(a.brep.face_ids, b.brep.face_ids)
    assert np.array_equal(a.brep.corner_normals, b.brep.corner_normals)
    assert a.brep.primitives == b.brep.primitives
    assert len(a.brep.freeform) == len(b.brep.freeform)
    for s, t in zip(a.brep.freeform, b.brep.freeform):
        assert (s is None) == (t is None)
        if s is not None:
            assert (s.degree_u, s.degree_v, s.period_u, s.period_v, s.source) == (
                t.degree_u, t.degree_v, t.period_u, t.period_v, t.source)
            for name in ("knots_u", "knots_v", "poles", "weights"):
                u, v = getattr(s, name), getattr(t, name)
                assert u.shape == v.shape and np.array_equal(u, v)


def only_entry(directory: Path) -> Path:
    entries = sorted(directory.glob("step-*.npz"))
    assert len(entries) == 1 and not list(directory.glob(".*.part"))
    return entries[0]


def no_fresh_read(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("read_step called: the entry was not used")

    monkeypatch.setattr(mesh_file, "read_step", refuse)


@pytest.mark.parametrize("part", ["cylinder", "panel"])
def test_cached_read_is_the_fresh_read(part, request, tmp_path, monkeypatch):
    path = request.getfixturevalue(part)
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(tmp_path / "cache"))
    reference = fresh(path, monkeypatch)
    assert not (tmp_path / "cache").exists()
    first = load_mesh(path, step_tolerance_mm=0.05)  # a miss: read and stored
    only_entry(tmp_path / "cache")
    no_fresh_read(monkeypatch)
    second = load_mesh(path, step_tolerance_mm=0.05)  # the entry
    assert_same_mesh(first, reference)
    assert_same_mesh(second, reference)
    if part == "panel":
        assert sum(s is not None for s in second.brep.freeform) == 6


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_damaged_entry_is_read_again(cylinder, damage, tmp_path, monkeypatch):
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(tmp_path / "cache"))
    load_mesh(cylinder, step_tolerance_mm=0.05)
    entry = only_entry(tmp_path / "cache")
    data = entry.read_bytes()
    entry.write_bytes({"garbage": b"not a cache entry" * 100, "truncated": data[: len(data) // 2],
                       "empty": b""}[damage])
    assert_same_mesh(load_mesh(cylinder, step_tolerance_mm=0.05), fresh(cylinder, monkeypatch))
    assert entry.read_bytes() == data  # written anew
    no_fresh_read(monkeypatch)
    load_mesh(cylinder, step_tolerance_mm=0.05)


def test_key_follows_file_and_tolerance(cylinder, tmp_path, monkeypatch):
    """Each tolerance and each file content has its own entry; an entry under another key's
    name (a renamed or colliding file) is not taken."""
    directory = tmp_path / "cache"
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(directory))
    coarse, fine = load_mesh(cylinder, step_tolerance_mm=0.5), load_mesh(cylinder, step_tolerance_mm=0.05)
    assert coarse.n_faces < fine.n_faces
    assert len(list(directory.glob("step-*.npz"))) == 2
    other = tmp_path / "other.step"
    other.write_text(make_step.cylinder_step(31.0, 80.0))
    radius = lambda mesh: float(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]).max())
    assert radius(load_mesh(other, step_tolerance_mm=0.5)) == pytest.approx(31.0, abs=1e-4)
    assert radius(coarse) == pytest.approx(30.0, abs=1e-4)
    assert len(list(directory.glob("step-*.npz"))) == 3
    key_coarse, key_fine = (mesh_cache.step_key(coarse.sha256, t) for t in (0.5, 0.05))
    assert key_coarse != key_fine
    mesh_cache.entry_path(directory, key_coarse).write_bytes(mesh_cache.entry_path(directory, key_fine).read_bytes())
    assert mesh_cache.read_entry(mesh_cache.entry_path(directory, key_coarse), key_coarse) is None
    assert load_mesh(cylinder, step_tolerance_mm=0.5).n_faces == coarse.n_faces


@pytest.mark.parametrize("value", ["off", "0", ""])
def test_off_reads_uncached_and_writes_nothing(value, cylinder, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", value)
    assert mesh_cache.cache_dir() is None
    load_mesh(cylinder, step_tolerance_mm=0.5)
    assert not (tmp_path / "xdg").exists() and not (tmp_path / "home").exists()
    monkeypatch.delenv("TAPEPLAN_CACHE_DIR")
    assert mesh_cache.cache_dir() == tmp_path / "xdg" / "tapeplan"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert mesh_cache.cache_dir() == tmp_path / "home" / ".cache" / "tapeplan"


def test_unwritable_cache_is_no_error(cylinder, tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(blocker / "cache"))  # under a file: cannot be made
    assert_same_mesh(load_mesh(cylinder, step_tolerance_mm=0.5), fresh(cylinder, monkeypatch, 0.5))


def test_a_bad_step_file_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(tmp_path / "cache"))
    bad = tmp_path / "bad.step"
    bad.write_text("ISO-10303-21;\nnot a step file\n")
    for _ in range(2):
        with pytest.raises(InputError):
            load_mesh(bad)
    assert not (tmp_path / "cache").exists() or not list((tmp_path / "cache").iterdir())


def test_without_cascadio_a_cached_part_is_still_an_input_error(cylinder, tmp_path, monkeypatch):
    """Whether a STEP file reads does not depend on the cache: cascadio missing is the same
    InputError with the entry there."""
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(tmp_path / "cache"))
    load_mesh(cylinder, step_tolerance_mm=0.01)
    only_entry(tmp_path / "cache")
    code = ("import sys\nsys.modules['cascadio'] = None\nfrom tapeplan.errors import InputError\n"
            "from tapeplan.formats.mesh_file import load_mesh\n"
            f"try:\n    load_mesh({str(cylinder)!r})\nexcept InputError as exc:\n    print(exc)\n"
            "else:\n    print('loaded')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(cylinder)) and "cascadio" in out.stdout


def test_no_reader_source_means_no_cache(cylinder, tmp_path, monkeypatch):
    """Installed without the reader's .py files the key cannot be made: the read goes uncached."""
    monkeypatch.setenv("TAPEPLAN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(mesh_cache, "READER_SOURCES", ("no-such-module.py",))
    assert_same_mesh(load_mesh(cylinder, step_tolerance_mm=0.5), fresh(cylinder, monkeypatch, 0.5))
    assert not (tmp_path / "cache").exists()

"""Fixtures shared by the suite's files (pytest finds them here; tests/planning.py has the
builders they call).

Expensive outputs — a mapped and planned tape takes tens of seconds — are built once per test
session and copied for each module that asks, so the suite pays for each once whatever the
number of files (and of xdist workers) using it:

- ``shared_build(tmp_path_factory, name, build)``: the directory ``build(directory)`` filled,
  built once per session under a file lock in a directory every xdist worker of the session
  sees (the parent of the worker's base temporary directory; without xdist the base directory
  itself), so that two workers asking at once build it once; a build that fails leaves nothing
  that a later call would take for done.  Treat it as read-only: copy it (``copied``) to change
  anything in it.
- ``copied(source, tmp_path_factory, name)``: a fresh copy of a shared directory for one module.
- ``plate_program_planned`` (session): the three-tape plate program (tests/data/coarse_parts.plate_program,
  order auto) run once per session, each xdist worker's copy: (its directory, the program file,
  the summary); the program directory is DIR/out.  test_program and test_export_program use it
  (the copy's plans still name the shared build's plate.stl, of the same bytes, and are up to
  date in the copy: the digests are by content).
- ``dome_straight_planned``: the dome-straight tape mapped and planned with 2 workers on the
  coarse grid (planning.plan_dome_straight), a module's own copy: the directory with t.yaml,
  dome.stl, t.path.json and t.plan/.  Files that used to plan it themselves: test_startpose,
  test_start_at_rest, test_simulate, test_plant, test_export.
- ``short_helix_planned``: a 60 mm geodesic on the bundled cylinder mapped, planned on the coarse
  grid and simulated (planning.plan_short_helix), a module's own copy: the directory with
  h.yaml, cyl.stl, h.path.json and h.plan/.  test_skip and robustness/test_corrupted_inputs.
  ``short_helix_built`` is the shared build itself, for a test that compares files naming the
  part's mesh by its absolute path (the copy's still name the shared cyl.stl).

The STEP tessellation cache (tapeplan.formats.mesh_cache) is the session's own
(``step_cache_dir``, autouse): the suite neither reads nor fills the user's ~/.cache.

A new test file that needs a planned tape takes one of these fixtures (or adds one here built
with ``shared_build``) instead of planning in a module fixture of its own.

Before the xdist workers start, when the numba cache is cold (a fresh clone), the compiled
functions are compiled once for the session by two processes (tests/numba_warmup.py) instead of
once in every worker and in every CLI subprocess that runs before the cache is written.
"""

from __future__ import annotations

import fcntl
import os
import pickle
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))


def pytest_configure(config):
    """The numba cache filled once, in the controller of an xdist run (see the module docstring)."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", 0):
        return
    if config.option.collectonly:
        return
    from numba_warmup import numba_cache_is_cold, run_both

    if numba_cache_is_cold():
        run_both()


def shared_build(tmp_path_factory, name: str, build) -> Path:
    """The directory NAME of this session's shared area, filled by ``build(directory)`` the
    first time any process of the session asks (see the module docstring)."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the session's directory, above each worker's popen-gwN
    area = root / "shared"
    area.mkdir(exist_ok=True)
    target = area / name
    with open(area / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not (target / ".built").exists():
            # Built where it stays: the files record absolute paths (a plan's object.source), so
            # a build moved after the fact would point at a directory that is gone.
            shutil.rmtree(target, ignore_errors=True)
            target.mkdir()
            try:
                build(target)
            except BaseException:
                shutil.rmtree(target, ignore_errors=True)
                raise
            (target / ".built").touch()  # last: a half-made build is never taken for done
    return target


@pytest.fixture(scope="session", autouse=True)
def step_cache_dir(tmp_path_factory) -> Path:
    """``TAPEPLAN_CACHE_DIR`` for the session (its processes and the verbs' subprocesses): one
    directory of the session's temporary area that every xdist worker shares."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    directory = root / "step-cache"
    directory.mkdir(exist_ok=True)
    saved = os.environ.get("TAPEPLAN_CACHE_DIR")
    os.environ["TAPEPLAN_CACHE_DIR"] = str(directory)
    yield directory
    if saved is None:
        os.environ.pop("TAPEPLAN_CACHE_DIR", None)
    else:
        os.environ["TAPEPLAN_CACHE_DIR"] = saved


def copied(source: Path, tmp_path_factory, name: str) -> Path:
    """A module's own copy of a shared directory."""
    out = tmp_path_factory.mktemp(name) / source.name
    shutil.copytree(source, out, ignore=shutil.ignore_patterns(".built"))
    return out


def _plan_dome_straight(out: Path) -> None:
    from planning import plan_dome_straight

    plan_dome_straight(out)


@pytest.fixture(scope="module")
def dome_straight_planned(tmp_path_factory) -> Path:
    """dome-straight mapped and planned (see the module docstring): this module's copy."""
    return copied(shared_build(tmp_path_factory, "dome-straight", _plan_dome_straight), tmp_path_factory, "dome")


def _run_plate_program(where: Path) -> None:
    from coarse_parts import plate_program

    from tapeplan.verbs.program import run_program

    program = plate_program(where)
    summary = run_program(program, where / "out")
    # pickled, not JSON: the tests compare its floats exactly with reruns' (JSON rounds them)
    (where / "summary.pickle").write_bytes(pickle.dumps(summary))


def _plan_short_helix(out: Path) -> None:
    from planning import plan_short_helix

    plan_short_helix(out)


@pytest.fixture(scope="session")
def short_helix_built(tmp_path_factory) -> Path:
    """The 60 mm geodesic on the cylinder mapped, planned and simulated (see the module
    docstring): the shared build itself, read-only (its files name its own cyl.stl)."""
    return shared_build(tmp_path_factory, "short-helix", _plan_short_helix)


@pytest.fixture(scope="module")
def short_helix_planned(short_helix_built, tmp_path_factory) -> Path:
    """``short_helix_built``: this module's copy."""
    return copied(short_helix_built, tmp_path_factory, "helix")


@pytest.fixture(scope="session")
def plate_program_planned(tmp_path_factory):
    """The three-tape plate program (tests/data/coarse_parts.plate_program, order: auto) run
    once per session (``shared_build``), this worker's copy: (its directory, the program file,
    the summary); the program directory is DIR/out."""
    where = copied(shared_build(tmp_path_factory, "plate-program", _run_plate_program), tmp_path_factory, "program")
    return where, where / "panel.yaml", pickle.loads((where / "summary.pickle").read_bytes())

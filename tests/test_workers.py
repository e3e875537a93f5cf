"""The start-pose search's worker processes: they cannot hang, and a dead or stalled one is an error.

A STEP part is the case that hung: after OpenCASCADE's tessellator has run, the verb's process
holds a thread pool, and workers forked from it blocked forever.  Such a process's workers fork
from a fork server that has only imported the search (robot.search.worker_context); a process
that runs no other thread and has had OpenCASCADE read nothing forks them itself
(robot.search.can_fork_workers).
"""

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from planning import GRID, ROOT

_spec = importlib.util.spec_from_file_location("make_step", Path(__file__).parent / "data" / "make_step.py")
make_step = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_step)


def tapeplan(*args, timeout=None):
    return subprocess.run([sys.executable, "-m", "tapeplan", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_a_step_part_is_planned_with_two_workers_as_with_one(tmp_path):
    pytest.importorskip("cascadio")
    (tmp_path / "box.step").write_text(make_step.box_step(size=(100.0, 60.0, 40.0), origin=(-50.0, -30.0, 0.0)))
    (tmp_path / "t.yaml").write_text("name: t\nwidth: 20\npath: {segments: [{line: 40}]}\n"
                                     "placement: {object: box.step, start: [-20, 0, 40], direction: [1, 0, 0]}\n")
    assert tapeplan("map", tmp_path / "t.yaml", "--out", tmp_path, "--surface", "flat").returncode == 0
    one = tapeplan("startpose", tmp_path / "t.path.json", "--workers", "1", *GRID, timeout=600)
    assert one.returncode == 0, one.stderr
    first = (tmp_path / "t.plan" / "plan.json").read_bytes()
    # It hung forever before (killed after 90 s and 265 s on two STEP parts); 1 worker takes ~10 s.
    two = tapeplan("startpose", tmp_path / "t.path.json", "--workers", "2", "--force", *GRID, timeout=600)
    assert two.returncode == 0, two.stderr
    assert (tmp_path / "t.plan" / "plan.json").read_bytes() == first


def _dying_context():
    os._exit(3)


def _stalling_context():
    time.sleep(60)


@pytest.mark.parametrize("factory, said", [(_dying_context, "died"), (_stalling_context, "gave no result")])
def test_a_worker_that_dies_or_stalls_is_an_error(monkeypatch, factory, said):
    from tapeplan.errors import WorkerFailed
    from tapeplan.robot import search as search_module
    from tapeplan.robot.search import SearchGrid, search

    monkeypatch.setattr(search_module, "WORKER_STALL_S", 3.0)
    t = time.perf_counter()
    with pytest.raises(WorkerFailed, match=said) as caught:
        search(None, SearchGrid(), workers=2, context_factory=factory)
    assert caught.value.exit_code == 1 and "--workers 1" in str(caught.value)
    assert time.perf_counter() - t < 45  # the stalled workers are ended, not waited for


#: Run in a fresh process (one thread, as the verb's): the search of the short helix's part on the
#: coarse grid with 1 and with 2 workers; prints whether the workers forked from it, then whether
#: they still may after OpenCASCADE has read a STEP file, and the two searches' results alike.
_FORKED_SEARCH = """
import functools, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from planning import coarse_grid
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import read_path_document, resolve_mesh
from tapeplan.robot.search import can_fork_workers, search
from tapeplan.verbs.startpose import SEARCH_WORKER, search_context
manifest = read_path_document(Path(sys.argv[1]))
mesh = load_mesh(resolve_mesh(manifest.object, Path(sys.argv[1])), units=manifest.object.units)
factory = functools.partial(search_context, manifest.parts[0].controller_path, mesh, load_cell())
forks = can_fork_workers()
one = search(factory(), coarse_grid(), 1)
two = search(factory(), coarse_grid(), 2, factory, preload=(SEARCH_WORKER,))
load_mesh(Path(sys.argv[3]), units="mm")
same = [repr((r.candidate, r.reason, r.scores, r.shortfall, None if r.q_start is None else r.q_start.tolist()))
        for r in one] == [repr((r.candidate, r.reason, r.scores, r.shortfall,
                                None if r.q_start is None else r.q_start.tolist())) for r in two]  # (NaN arm angles)
print(forks, can_fork_workers(), same, len(one))
"""


def test_workers_fork_from_a_process_without_threads_with_the_same_results(short_helix_planned, tmp_path):
    (tmp_path / "b.step").write_text(make_step.box_step(size=(50.0, 40.0, 30.0)))
    env = dict(os.environ, TAPEPLAN_CACHE_DIR="off", PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", _FORKED_SEARCH, str(short_helix_planned / "h.path.json"),
                          str(ROOT / "tests"), str(tmp_path / "b.step")], capture_output=True, text=True,
                         timeout=600, env=env)
    assert run.returncode == 0, run.stderr
    forks, after_step, same, n = run.stdout.split()
    assert (forks, after_step, same) == ("True", "False", "True") and int(n) > 100

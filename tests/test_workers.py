"""The start-pose search's worker processes: they cannot hang, and a dead or stalled one is an error.

A STEP part is the case that hung: after OpenCASCADE's tessellator has run, the verb's process
holds a thread pool, and workers forked from it blocked forever.  The workers now fork from a
fork server that has only imported the search (robot.search.worker_context).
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

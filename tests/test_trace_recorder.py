"""The recorder the smooth and design tracers share: the padding of an early stop, back_to, the
last node — the TraceResult contract (p ascending, p[-1] = end_p on an early stop)."""

import numpy as np

from tapeplan.geometry.trace_recorder import TraceRecorder
from tapeplan.geometry.trace_types import BOUNDARY, OK

STOP = (np.array([9.0, 9.0, 9.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 7)
UP = np.array([0.0, 0.0, 1.0])


def row(p):
    return np.array([p, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), UP, 3


def started(sample_p):
    rec = TraceRecorder(np.asarray(sample_p, dtype=float))
    rec.node(0.0, np.zeros(3), UP, UP)
    return rec


def test_an_early_stop_pads_every_pending_sample_then_the_stop_itself():
    rec = started([0.0, 1.0, 2.0, 3.0])
    rec.sample(0.0, *row(0.0))
    res = rec.finish(BOUNDARY, 2.5, lambda: STOP, lambda: (STOP[0], UP), 4, 0)
    assert res.p.tolist() == [0.0, 1.0, 2.0, 2.5] and res.end_p == 2.5 and res.status == BOUNDARY
    assert res.faces.tolist() == [3, 7, 7, 7] and np.array_equal(res.points[1:], np.tile(STOP[0], (3, 1)))
    assert res.node_p.tolist() == [0.0, 2.5] and res.node_normals.shape == (2, 2, 3)


def test_a_stop_on_a_sample_is_not_padded_twice_and_a_stop_on_a_node_adds_none():
    rec = started([0.0, 1.0, 2.0])
    rec.sample(0.0, *row(0.0))
    rec.node(1.0, np.ones(3), UP, -UP)
    res = rec.finish(BOUNDARY, 1.0, lambda: STOP, lambda: (STOP[0], UP), 1, 0)
    assert res.p.tolist() == [0.0, 1.0]
    assert res.node_p.tolist() == [0.0, 1.0] and np.array_equal(res.node_normals[1], [UP, -UP])


def test_a_complete_trace_is_not_padded_and_back_to_forgets_what_lies_beyond():
    rec = started([0.0, 1.0, 2.0])
    for p in (0.0, 1.0, 2.0):
        rec.sample(p, *row(p))
        rec.node(p + 0.5, np.full(3, p), UP, UP)
    rec.back_to(1.2)
    assert rec.count == 2 and rec.next_p == 2.0 and rec.last_p == 1.0 and rec.last_node_p == 0.5
    rec.sample(2.0, *row(2.0))
    res = rec.finish(OK, 2.0, lambda: STOP, lambda: (np.full(3, 2.0), UP), 0, 0)
    assert res.p.tolist() == [0.0, 1.0, 2.0] and 7 not in res.faces
    assert res.node_p.tolist() == [0.0, 0.5, 2.0]

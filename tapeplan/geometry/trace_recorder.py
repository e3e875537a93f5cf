"""What a stepping tracer records on its way: samples, nodes, and the padding of an early stop.

The smooth and the design tracer (:mod:`tapeplan.geometry.smooth_trace`,
:mod:`tapeplan.geometry.design_trace`) integrate the path in steps and record into one
:class:`TraceRecorder`: a sample row (p, point, tangent, normal, face) at every requested arc
length reached, a node (p, point, normal before, normal after) at every event, and at the end
the :class:`~tapeplan.geometry.trace_types.TraceResult` they both return.  The sample arrays
are preallocated, so that a compiled kernel can write rows into them itself (``count`` is
then the number written).

Units: mm.
"""

from __future__ import annotations

import numpy as np

from tapeplan.geometry.trace_types import OK, TraceResult


class TraceRecorder:
    """Samples and nodes of one trace (the builder of a TraceResult).

    Attributes:
        sample_p: (n,) requested arc lengths, ascending, mm.
        p, points, tangents, normals, faces: (n + 1, ...) sample rows; the first ``count`` are
            written (one more than requested: the stop of an early end).
        count: rows written; the next requested sample is sample_p[count] until the end pads.
    """

    def __init__(self, sample_p: np.ndarray):
        self.sample_p = np.ascontiguousarray(sample_p, dtype=np.float64)
        n = len(self.sample_p) + 1
        self.p = np.empty(n)
        self.points, self.tangents, self.normals = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        self.faces = np.empty(n, dtype=np.int64)
        self.count = 0
        self._node_p: list[float] = []
        self._node_points: list[np.ndarray] = []
        self._node_normals: list[list[np.ndarray]] = []

    # ------------------------------------------------------------------ samples

    def sample(self, p: float, point, tangent, normal, face: int) -> None:
        """Append a sample row at arc length p (mm)."""
        k = self.count
        self.p[k], self.points[k], self.tangents[k], self.normals[k], self.faces[k] = p, point, tangent, normal, face
        self.count = k + 1

    def pending(self, up_to: float) -> bool:
        """Whether the next requested sample lies at or before arc length ``up_to`` (mm)."""
        return self.count < len(self.sample_p) and self.sample_p[self.count] <= up_to

    @property
    def next_p(self) -> float:
        """The next requested arc length (mm); inf when every one is written."""
        return float(self.sample_p[self.count]) if self.count < len(self.sample_p) else float("inf")

    @property
    def last_p(self) -> float:
        """Arc length of the last row written (mm); −1 before the first."""
        return float(self.p[self.count - 1]) if self.count else -1.0

    # ------------------------------------------------------------------ nodes

    def node(self, p: float, point, before, after) -> None:
        """Append a node at arc length p (mm) with the unit normals just before and after it."""
        self._node_p.append(p)
        self._node_points.append(np.array(point, dtype=float))
        self._node_normals.append([before, after])

    def set_after(self, normal) -> None:
        """The last node's normal after it (known once the next face is)."""
        self._node_normals[-1][1] = normal

    @property
    def last_node_p(self) -> float:
        return self._node_p[-1]

    def back_to(self, p: float) -> None:
        """Forget the samples and nodes (but the first node) beyond arc length p (mm)."""
        while self.count and self.p[self.count - 1] > p:
            self.count -= 1
        while len(self._node_p) > 1 and self._node_p[-1] > p:
            self._node_p.pop()
            self._node_points.pop()
            self._node_normals.pop()

    # ------------------------------------------------------------------ the end

    def finish(self, status: str, end_p: float, stop_row, end_node, faces_crossed: int,
               vertex_hits: int) -> TraceResult:
        """The TraceResult of a trace that stopped at ``end_p`` (mm) with ``status``.

        An early stop (status not OK) pads the samples: every requested one up to end_p, then
        end_p itself unless the last row is there, each the row ``stop_row()`` (point, tangent,
        normal, face) of the stop.  A last node at end_p ``end_node()`` (point, normal) is added
        unless a node is already there (a stop at an edge) — always when the start is the only one.
        """
        if status != OK:
            while self.pending(end_p):
                self.sample(float(self.sample_p[self.count]), *stop_row())
            if self.count == 0 or self.p[self.count - 1] < end_p:
                self.sample(end_p, *stop_row())
        if self._node_p[-1] != end_p or len(self._node_p) == 1:
            x, n = end_node()
            self.node(end_p, x, n, n)
        k = self.count
        return TraceResult(p=self.p[:k].copy(), points=self.points[:k].copy(), tangents=self.tangents[:k].copy(),
                           normals=self.normals[:k].copy(), faces=self.faces[:k].copy(),
                           node_p=np.array(self._node_p), node_points=np.array(self._node_points),
                           faces_crossed=faces_crossed, vertex_hits=vertex_hits, status=status,
                           end_p=float(end_p), node_normals=np.array(self._node_normals, dtype=float).reshape(-1, 2, 3))

"""2D geometry of a drawing (a cut file's path or outline): elements, chains and their planar path.

Everything is in the drawing plane (mm, x right, y up):

* :class:`Line` and :class:`Arc` are exact and become line and arc pieces of the planar path
  (:mod:`tapeplan.geometry.planar`): length, and curvature 0 or ±1/r.
* :class:`Curve` is a rational B-spline (DXF SPLINE, SVG quadratic/cubic Bézier, SVG
  elliptical arc); it becomes the G² clothoid chain through its curvature sampled every
  :data:`CURVE_SPACING_MM` of arc length (exact curvature from the spline's derivatives).

The elements are joined end to end into one :class:`Chain` (:func:`chain_elements`) and the
chain is turned into a :class:`~tapeplan.geometry.planar.PlanarPath` moved rigidly to start at
the origin heading +x (:func:`path_from_chain`); :func:`to_frame` / :func:`from_frame` map
between the drawing and that tape frame A.  :func:`sample_contour` samples a closed chain for
:mod:`tapeplan.geometry.strip`.  Every problem is an InputError naming the drawing (``where``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.interpolate import BSpline

from tapeplan.errors import InputError
from tapeplan.geometry.arc_length import cumulative_arc_length, parameter_at_arc_length
from tapeplan.geometry.planar import planar_path_from_pieces

#: Ends closer than this join (mm); farther apart they are a gap.
JOIN_TOLERANCE_MM = 0.01
#: A change of heading above this at a join is a corner, not a tape path (degrees).
CORNER_LIMIT_DEG = 1.0
#: The heading-continuous path through the drawing must stay this close to it (mm).
DEVIATION_LIMIT_MM = 0.05
#: Lines joined at kinks in this range (degrees) are facets of a flattened curve.
FACET_KINK_DEG = (0.05, 10.0)
#: In an outline, a kink of this much or more is a corner (degrees); less, a facet.
OUTLINE_CORNER_DEG = 30.0
#: Arc-length spacing of the curvature samples of a curve (mm).
CURVE_SPACING_MM = 0.5
#: As for tape files: a radius below 1 mm is most likely a unit mix-up (1/mm).
MAX_CURVATURE = 1.0

#: Gauss–Legendre points per sub-interval of a curve's arc-length table.
ARC_GAUSS_ORDER = 8


def unit_rows(v) -> np.ndarray:
    """v scaled to unit length along its last axis (one direction or rows of them)."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def left_normal(v) -> np.ndarray:
    """v rotated by +90° (the left normal of a direction), rows."""
    v = np.asarray(v, dtype=float)
    return np.stack((-v[..., 1], v[..., 0]), axis=-1)


def cross_2d(a, b):
    """The z component of a × b for 2D vectors (rows): positive when b turns left of a."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def format_point(p) -> str:
    """A drawing point for a message: "(x, y) mm", 0.001 mm."""
    return f"({p[0]:.3f}, {p[1]:.3f}) mm"


#: Nearest loose ends of separate chains at most this far apart (mm) are called a gap.
GAP_HINT_MM = 1.0


@dataclass(frozen=True)
class DrawingUnits:
    """The drawing's own coordinates, for messages and for points the user gives (``near:``).

    Elements are in mm with y up; a drawing point is (x, ±y) / mm_per_unit, y down for SVG
    (as in the file), in the unit ``name`` (``units:``, the file's unit, or mm)."""

    mm_per_unit: float = 1.0
    name: str = "mm"
    y_down: bool = False
    #: ``units:`` was given in the tape file (then no message asks whether the drawing is in mm).
    given: bool = False

    def to_mm(self, xy) -> np.ndarray:
        x, y = (float(v) for v in xy)
        return np.array([x, -y if self.y_down else y]) * self.mm_per_unit

    def to_drawing(self, p_mm) -> np.ndarray:
        x, y = np.asarray(p_mm, float) / self.mm_per_unit
        return np.array([x, -y if self.y_down else y])

    def format(self, p_mm) -> str:
        """"(x, y) UNIT" of a point (mm) in the drawing's coordinates, to 0.001 of its unit."""
        def num(v):
            text = f"{v:.3f}".rstrip("0").rstrip(".")
            return "0" if text == "-0" else text

        x, y = self.to_drawing(p_mm)
        return f"({num(x)}, {num(y)}) {self.name}" + (", y down" if self.y_down else "")


# --------------------------------------------------------------------------- elements


@dataclass(frozen=True, eq=False)
class Line:
    """Straight element from a to b (mm)."""

    a: np.ndarray
    b: np.ndarray
    source: str
    kind = "line"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    start = property(lambda self: self.a)
    end = property(lambda self: self.b)
    start_tangent = property(lambda self: unit_rows(self.b - self.a))
    end_tangent = property(lambda self: unit_rows(self.b - self.a))

    def reversed(self) -> Line:
        return Line(self.b, self.a, self.source)

    def sample(self, h: float):
        """(s, points, unit tangents) about h mm apart, both ends included."""
        s = np.linspace(0.0, self.length, max(2, math.ceil(self.length / h) + 1))
        t = self.start_tangent
        return s, self.a + s[:, None] * t, np.repeat(t[None], s.size, axis=0)

    def pieces(self, spacing: float):
        return [self.length], [0.0], [0.0]


@dataclass(frozen=True, eq=False)
class Arc:
    """Circular arc: centre (mm), radius (mm), start angle and signed sweep (rad, CCW > 0)."""

    centre: np.ndarray
    radius: float
    a0: float
    sweep: float
    source: str
    kind = "arc"

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    def _point(self, phi):
        phi = np.asarray(phi, dtype=float)
        return self.centre + self.radius * np.stack((np.cos(phi), np.sin(phi)), axis=-1)

    def _tangent(self, phi):
        phi = np.asarray(phi, dtype=float)
        return math.copysign(1.0, self.sweep) * np.stack((-np.sin(phi), np.cos(phi)), axis=-1)

    start = property(lambda self: self._point(self.a0))
    end = property(lambda self: self._point(self.a0 + self.sweep))
    start_tangent = property(lambda self: self._tangent(self.a0))
    end_tangent = property(lambda self: self._tangent(self.a0 + self.sweep))

    def reversed(self) -> Arc:
        return Arc(self.centre, self.radius, self.a0 + self.sweep, -self.sweep, self.source)

    def sample(self, h: float):
        u = np.linspace(0.0, 1.0, max(2, math.ceil(self.length / h) + 1))
        phi = self.a0 + self.sweep * u
        return u * self.length, self._point(phi), self._tangent(phi)

    def pieces(self, spacing: float):
        k = math.copysign(1.0 / self.radius, self.sweep)
        return [self.length], [k], [k]


@dataclass(frozen=True, eq=False)
class Curve:
    """Rational B-spline in homogeneous form: ``spline(t)`` = (w x, w y, w), t in [t0, t1].

    Traversed from t0 to t1, or from t1 to t0 when ``backwards``.
    """

    spline: BSpline
    t0: float
    t1: float
    source: str
    backwards: bool = False
    kind = "curve"

    def derivatives(self, t):
        """Point, first and second derivative in t (mm), each (n, 2) (quotient rule)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        h0, h1, h2 = self.spline(t), self.spline(t, 1), self.spline(t, 2)
        w, w1, w2 = h0[:, 2:], h1[:, 2:], h2[:, 2:]
        p = h0[:, :2] / w
        d1 = (h1[:, :2] - w1 * p) / w
        d2 = (h2[:, :2] - 2.0 * w1 * d1 - w2 * p) / w
        return p, d1, d2

    @cached_property
    def _table(self):
        """Parameter grid and arc length at it: 16 sub-intervals per knot span, 8-point Gauss."""
        knots = np.unique(self.spline.t)
        knots = knots[(knots > self.t0) & (knots < self.t1)]
        spans = np.concatenate(([self.t0], knots, [self.t1]))
        grid = np.unique(np.concatenate([np.linspace(a, b, 17) for a, b in zip(spans[:-1], spans[1:])]))
        return grid, cumulative_arc_length(self._speed, grid, ARC_GAUSS_ORDER)

    def _speed(self, t):
        """|dP/dt| at parameters t (mm per unit of t)."""
        return np.linalg.norm(self.derivatives(t)[1], axis=1)

    @property
    def length(self) -> float:
        return float(self._table[1][-1])

    def t_at(self, s):
        """Parameter at arc length s from t0 (:func:`tapeplan.geometry.arc_length.parameter_at_arc_length`)."""
        grid, arc = self._table
        return parameter_at_arc_length(self._speed, grid, arc, s, ARC_GAUSS_ORDER)

    def at(self, s):
        """Points, unit tangents and curvature (1/mm) at arc length s along the traversal."""
        s = np.asarray(s, dtype=float)
        t = self.t_at(self.length - s if self.backwards else s)
        # A repeated end control point has zero speed there; its tangent is the limit inside.
        eps = 1e-9 * (self.t1 - self.t0)
        p = self.derivatives(t)[0]
        _, d1, d2 = self.derivatives(np.clip(t, self.t0 + eps, self.t1 - eps))
        speed = np.linalg.norm(d1, axis=1)
        kappa = cross_2d(d1, d2) / speed**3
        tangent = d1 / speed[:, None]
        if self.backwards:  # dP/ds flips, d²P/ds² does not: curvature changes sign
            tangent, kappa = -tangent, -kappa
        return p, tangent, kappa

    start = property(lambda self: self.at(np.array([0.0]))[0][0])
    end = property(lambda self: self.at(np.array([self.length]))[0][0])
    start_tangent = property(lambda self: self.at(np.array([0.0]))[1][0])
    end_tangent = property(lambda self: self.at(np.array([self.length]))[1][0])

    def reversed(self) -> Curve:
        c = Curve(self.spline, self.t0, self.t1, self.source, not self.backwards)
        if "_table" in self.__dict__:
            c.__dict__["_table"] = self._table
        return c

    def sample(self, h: float):
        s = np.linspace(0.0, self.length, max(2, math.ceil(self.length / h) + 1))
        p, tangent, _ = self.at(s)
        return s, p, tangent

    def pieces(self, spacing: float):
        """Clothoid chain through the curvature sampled at equal arc length (≥ 8 pieces)."""
        n = max(8, math.ceil(self.length / spacing))
        s = np.linspace(0.0, self.length, n + 1)
        _, tangent, kappa = self.at(s)
        if not (np.all(np.isfinite(kappa)) and np.all(np.isfinite(tangent))):
            raise ValueError("has a cusp (its speed vanishes)")
        return np.diff(s).tolist(), kappa[:-1].tolist(), kappa[1:].tolist()


def bezier_curve(points, source: str, weights=None) -> Curve:
    """A (rational) Bézier curve through control points (k+1, 2) mm as a :class:`Curve`."""
    pts = np.asarray(points, dtype=float)
    k = len(pts) - 1
    w = np.ones(k + 1) if weights is None else np.asarray(weights, dtype=float)
    knots = np.concatenate((np.zeros(k + 1), np.ones(k + 1)))
    return Curve(BSpline(knots, np.column_stack((pts * w[:, None], w)), k), 0.0, 1.0, source)


def line_or_arc(p, tangent, kappa: float, length: float, source: str):
    """Line or arc of a given length from point p with unit tangent and curvature (1/mm)."""
    if abs(kappa) < 1e-12:
        return Line(np.asarray(p, float), np.asarray(p, float) + length * np.asarray(tangent), source)
    centre = p + left_normal(tangent) / kappa
    return Arc(centre, 1.0 / abs(kappa), math.atan2(*(p - centre)[::-1]), kappa * length, source)


# --------------------------------------------------------------------------- chains


class _UnionFind:
    def __init__(self, n):
        self.parent = list(range(n))

    def find(self, i):
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i, j):
        self.parent[self.find(i)] = self.find(j)


@dataclass(frozen=True)
class Chain:
    """Elements joined end to end, oriented along the chain."""

    elements: list
    closed: bool
    report: dict = field(default_factory=dict)


def chain_groups(elements: list) -> list[list[int]]:
    """Indices of the elements of each separate chain (ends within :data:`JOIN_TOLERANCE_MM`
    join), in the order of each chain's first element in the file."""
    from scipy.spatial import cKDTree

    n = len(elements)
    ends = np.array([[e.start, e.end] for e in elements]).reshape(2 * n, 2)
    uf = _UnionFind(n)
    for i, j in cKDTree(ends).query_pairs(JOIN_TOLERANCE_MM):
        uf.union(i // 2, j // 2)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(uf.find(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def _nearest_group(elements: list, groups: list[list[int]], point: np.ndarray) -> tuple[int, float]:
    """Index of the chain nearest to a point (mm) and its distance (mm; sampled every 0.5 mm)."""
    dist = []
    for g in groups:
        pts = np.vstack([elements[i].sample(0.5)[1] for i in g])
        dist.append(float(np.linalg.norm(pts - point, axis=1).min()))
    k = int(np.argmin(dist))
    return k, dist[k]


def pick_chain(elements: list, where: str, hint: str = "", chain: int | None = None, near=None,
               units: DrawingUnits = DrawingUnits()) -> list:
    """The elements of the one chain to read: all of them when they form one chain; else the
    ``chain``-th (1-based, in the order of the chains' first elements in the file) or the one
    nearest to ``near`` (drawing coordinates, :class:`DrawingUnits`).  Several chains and no
    pick, or a pick that does not exist, are InputErrors saying how to pick (``hint``: how
    else, e.g. by layer)."""
    groups = chain_groups(elements)
    if chain is not None and not 1 <= chain <= len(groups):
        raise InputError(f"{where}: has no chain {chain}: it has {len(groups)} "
                         f"(chain: 1{' … ' + str(len(groups)) if len(groups) > 1 else ''})")
    if len(groups) == 1:
        return elements
    if chain is not None:
        return [elements[i] for i in groups[chain - 1]]
    if near is not None:
        k, _ = _nearest_group(elements, groups, units.to_mm(near))
        return [elements[i] for i in groups[k]]
    listing = "; ".join(
        f"{k}: {len(g)} element{'s' if len(g) > 1 else ''} from {units.format(elements[g[0]].start)}, "
        f"{sum(elements[i].length for i in g):.4g} mm" for k, g in enumerate(groups[:8], start=1))
    more = " …" if len(groups) > 8 else ""
    gap = _nearest_loose_ends(elements, groups)
    if gap is not None and gap[0] <= GAP_HINT_MM:
        head = (f"has a gap: its entities form {len(groups)} separate chains; the nearest loose ends are "
                f"{gap[0]:.3f} mm apart, at {units.format(gap[1])} and {units.format(gap[2])} (joining "
                f"tolerance {JOIN_TOLERANCE_MM:g} mm); join them, or")
    else:
        head = f"has {len(groups)} separate chains:"
    raise InputError(f"{where}: {head} pick one with chain: N (1 … {len(groups)}) or near: [x, y] (a point "
                     f"in the drawing's coordinates near it){hint} "
                     f"(chains: {listing}{more})")


def _nearest_loose_ends(elements: list, groups: list[list[int]]):
    """(distance mm, a, b) of the nearest loose ends (joined to nothing) of two different
    chains, or None (closed contours have none).  A k-d tree per chain: O(n log n) a chain."""
    from scipy.spatial import cKDTree

    ends = np.array([[e.start, e.end] for e in elements]).reshape(-1, 2)
    loose = np.array([len(ix) == 1 for ix in cKDTree(ends).query_ball_point(ends, JOIN_TOLERANCE_MM)])
    label = np.repeat(np.arange(len(elements)), 2)
    chain_of = np.empty(len(elements), int)
    for k, g in enumerate(groups):
        chain_of[g] = k
    label = chain_of[label]
    best = None
    for k in range(len(groups)):
        mine, others = ends[loose & (label == k)], ends[loose & (label != k)]
        if len(mine) and len(others):
            d, j = cKDTree(others).query(mine)
            i = int(np.argmin(d))
            if best is None or d[i] < best[0]:
                best = (float(d[i]), mine[i], others[j[i]])
    return best


def chain_elements(elements: list, where: str, start: str = "first", hint: str = "", chain: int | None = None,
                   near=None, units: DrawingUnits = DrawingUnits()) -> Chain:
    """Join elements end to end into one chain (ends within :data:`JOIN_TOLERANCE_MM`).

    Of several separate chains, ``chain`` (1-based) or ``near`` (a drawing point) picks one
    (:func:`pick_chain`).  Elements are reversed as needed.  An open chain runs from the end
    on the side of the first element in the file (``start: first``, default; a single element
    keeps its drawn direction) or from the other end (``start: last``).  A closed chain starts
    where the first element starts, along it (``last``: the other way round).  Zero-length
    elements, gaps, branches and several chains without a pick are InputErrors; ``hint`` says
    how else to pick a chain.
    """
    from scipy.spatial import cKDTree

    tol = JOIN_TOLERANCE_MM
    if not elements:
        raise InputError(f"{where}: has nothing to read")
    for e in elements:
        if not e.length >= tol:
            raise InputError(f"{where}: {e.source} has zero length ({e.length:.3g} mm, below the "
                             f"{tol:g} mm joining tolerance)")
    elements = pick_chain(elements, where, hint, chain, near, units)
    n = len(elements)
    ends = np.array([[e.start, e.end] for e in elements]).reshape(2 * n, 2)
    uf = _UnionFind(2 * n)
    max_gap = 0.0
    for i, j in cKDTree(ends).query_pairs(tol):
        uf.union(i, j)
        max_gap = max(max_gap, float(np.linalg.norm(ends[i] - ends[j])))
    node = np.array([uf.find(i) for i in range(2 * n)])
    degree = {}
    for v in node:
        degree[v] = degree.get(v, 0) + 1
    for v, d in degree.items():
        if d > 2:
            at = ends[np.flatnonzero(node == v)[0]]
            raise InputError(f"{where}: branches at {format_point(at)}: {d} ends meet there; a tape path is one chain")
    incident = {}
    for i in range(2 * n):
        incident.setdefault(node[i], []).append(i)
    loose_nodes = [v for v, d in degree.items() if d == 1]
    closed = not loose_nodes
    here = node[0] if closed else min(loose_nodes, key=lambda v: min(incident[v]))
    used = np.zeros(n, bool)
    order, flipped = [], []
    for _ in range(n):
        i = next(i for i in incident[here] if not used[i // 2])
        used[i // 2] = True
        order.append(i // 2)
        flipped.append(i % 2 == 1)  # entered at its end: traversed backwards
        here = node[i ^ 1]
    if closed:
        backwards = flipped[0]  # start along the first element as drawn
    elif n == 1:
        backwards = flipped[0]
    else:
        backwards = order.index(0) > order.index(n - 1)
    if backwards:
        order, flipped = order[::-1], [not f for f in flipped[::-1]]
    if closed and order[0] != 0:  # rotate the loop to start at the first element
        k = order.index(0)
        order, flipped = order[k:] + order[:k], flipped[k:] + flipped[:k]
    chain = [elements[i].reversed() if f else elements[i] for i, f in zip(order, flipped)]
    if start == "last":
        chain = [e.reversed() for e in chain[::-1]]
    return Chain(chain, closed, {"max_gap_mm": max_gap, "closed": closed})


def _kinks(chain: list, closed: bool):
    """Heading change (rad) at every join, and where."""
    pairs = list(zip(chain[:-1], chain[1:])) + ([(chain[-1], chain[0])] if closed else [])
    out = []
    for a, b in pairs:
        ta, tb = a.end_tangent, b.start_tangent
        out.append((abs(math.atan2(cross_2d(ta, tb), float(ta @ tb))), a, b))
    return out


def to_frame(points, origin, heading: float) -> np.ndarray:
    """Drawing coordinates (mm) → the tape frame A that starts at ``origin`` heading ``heading``."""
    c, s = math.cos(heading), math.sin(heading)
    return (np.asarray(points, float) - origin) @ np.array([[c, -s], [s, c]])


def from_frame(points, origin, heading: float) -> np.ndarray:
    """Tape frame A → drawing coordinates (mm); inverse of :func:`to_frame`."""
    c, s = math.cos(heading), math.sin(heading)
    return np.asarray(points, float) @ np.array([[c, s], [-s, c]]) + origin


def _turn_deg(a, b) -> float:
    """Heading change (degrees) from the end of element a to the start of element b."""
    ta, tb = a.end_tangent, b.start_tangent
    return math.degrees(abs(math.atan2(cross_2d(ta, tb), float(ta @ tb))))


def interpolating_curve(points, source: str) -> Curve:
    """Quintic (fewer for few points) interpolating spline through points (n, 2) over chord length."""
    from scipy.interpolate import make_interp_spline

    pts = np.asarray(points, dtype=float)
    chord = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
    spl = make_interp_spline(chord, pts, k=min(5, len(pts) - 1))
    return Curve(BSpline(spl.t, np.column_stack((spl.c, np.ones(len(spl.c)))), spl.k), 0.0, float(chord[-1]),
                 source)


def _smooth_facets(els: list):
    """Replace flattened curves (runs of 3 or more lines, each turning by less than
    FACET_KINK_DEG[1] into the next and at least one by more than FACET_KINK_DEG[0]) by the
    interpolating spline through their vertices, as for a ``points:`` path; long lines in a
    run get intermediate points so that the spline stays straight along them.
    Returns (elements, number of runs replaced)."""
    lo, hi = FACET_KINK_DEG
    out, runs, i = [], 0, 0
    while i < len(els):
        j, bent = i, False
        while (j + 1 < len(els) and els[j].kind == "line" and els[j + 1].kind == "line"
               and _turn_deg(els[j], els[j + 1]) < hi):
            bent = bent or _turn_deg(els[j], els[j + 1]) > lo
            j += 1
        if j - i >= 2 and bent:
            run = els[i:j + 1]
            # Only lines much longer than the facets get points in between: a point between a
            # facet's ends lies off the curve it flattens.
            step = 2.5 * float(np.median([e.length for e in run]))
            pts = [run[0].start] + [p for e in run for p in e.sample(step)[1][1:]]
            out.append(interpolating_curve(pts, f"{run[0].source} … {run[-1].source} (a flattened curve)"))
            runs += 1
        else:
            out.extend(els[i:j + 1])
        i = j + 1
    return out, runs


#: A curvature above the limit over less than this fraction of a curve is a (near-)cusp, not a
#: curve drawn too small.
CUSP_FRACTION = 0.25


def _curvature_problem(e, spacing: float, units: DrawingUnits) -> str | None:
    """Why an element turns too tightly for a tape path (above :data:`MAX_CURVATURE`), naming the
    place in the drawing's coordinates; None when it does not.

    A curve whose speed vanishes (non-finite curvature), or whose curvature exceeds the limit
    over a short stretch only (< :data:`CUSP_FRACTION` of it), has a cusp there: a drawing
    problem at a point, whatever the unit.  A whole element that tight is drawn in a unit
    other than mm, unless ``units:`` was given."""
    if e.kind == "curve":
        n = max(8, math.ceil(e.length / spacing))
        s = np.linspace(0.0, e.length, n + 1)
        with np.errstate(divide="ignore", invalid="ignore"):  # a zero speed: the cusp reported here
            p, tangent, kappa = e.at(s)
        finite = np.isfinite(kappa) & np.all(np.isfinite(tangent), axis=1)
        if not finite.all():
            return (f"has a cusp at {units.format(p[int(np.argmin(finite))])} in the drawing (its speed vanishes "
                    "there): a tape path must turn smoothly; smooth the curve there")
        # The turn between samples, too: a near-cusp turns by up to 180° between two of them.
        turn = np.abs(np.arctan2(cross_2d(tangent[:-1], tangent[1:]), np.einsum("ij,ij->i", tangent[:-1], tangent[1:])))
        rate = np.maximum(np.maximum(np.abs(kappa[:-1]), np.abs(kappa[1:])), turn / np.diff(s))
        bad = rate > MAX_CURVATURE * (1 + 1e-9)
        if not bad.any():
            return None
        k = int(np.argmax(rate))
        at, radius = units.format(e.at(np.array([0.5 * (s[k] + s[k + 1])]))[0][0]), 1.0 / rate[k]
        if bad.mean() < CUSP_FRACTION:
            return (f"has a cusp at {at} in the drawing (it turns with a radius of {radius:.2g} mm or less "
                    "there, below 1 mm): a tape path must turn smoothly; smooth the curve there")
    elif e.kind == "arc":
        if 1.0 / e.radius <= MAX_CURVATURE:
            return None
        radius, at = e.radius, units.format(e.start)
    else:
        return None
    if units.given:
        return (f"turns with a radius of {radius:.3g} mm at {at} in the drawing (units: {units.name}), "
                "below 1 mm: too tight for a tape path")
    return (f"has a curvature above 1/mm (radius {radius:.3g} mm, at {at}); is the drawing in mm? "
            "(give units:)")


def path_from_chain(chain: Chain, where: str, spacing: float = CURVE_SPACING_MM,
                    units: DrawingUnits = DrawingUnits()):
    """The planar path of a chain (from its start, moved to the origin heading +x).

    Lines and arcs are exact pieces, curves clothoid chains.  Returns (path, frame, report)
    with frame = (origin (2,) mm, heading rad) of the start in the drawing.  ``units`` names
    places in the drawing's own coordinates in messages.
    """
    els, flattened = _smooth_facets(chain.elements)
    lengths, k0s, k1s = [], [], []
    for e in els:
        problem = _curvature_problem(e, spacing, units)
        if problem is not None:
            raise InputError(f"{where}: {e.source} {problem}")
        ln, a, b = e.pieces(spacing)
        lengths += list(ln)
        k0s += list(a)
        k1s += list(b)
    kinks = _kinks(els, False)
    worst = max(kinks, key=lambda k: k[0]) if kinks else (0.0, None, None)
    if math.degrees(worst[0]) > CORNER_LIMIT_DEG:
        raise InputError(f"{where}: has a corner of {math.degrees(worst[0]):.2f}° at {format_point(worst[1].end)} "
                         f"between {worst[1].source} and {worst[2].source}; a tape path must be "
                         f"tangent-continuous (limit {CORNER_LIMIT_DEG:g}°)")
    path = planar_path_from_pieces(lengths, k0s, k1s)
    origin, t0 = np.array(els[0].start, float), els[0].start_tangent
    heading = math.atan2(t0[1], t0[0])
    # How far the heading-continuous path strays from the drawing (kinks, gaps, curve fits).
    deviation, offset = 0.0, 0.0
    for e in els:
        s, pts, _ = e.sample(1.0)
        back = from_frame(path.position(offset + s), origin, heading)
        deviation = max(deviation, float(np.linalg.norm(back - pts, axis=1).max()))
        offset += e.length
    if deviation > DEVIATION_LIMIT_MM:
        raise InputError(f"{where}: its pieces do not join tangentially: a path with continuous heading "
                         f"through them strays {deviation:.3f} mm from the drawing (limit "
                         f"{DEVIATION_LIMIT_MM:g} mm; largest kink {math.degrees(worst[0]):.3f}°"
                         + (f" at {format_point(worst[1].end)})" if worst[1] is not None else ")"))
    counts = {}
    for e in els:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    report = {**chain.report, "elements": dict(sorted(counts.items())), "flattened_curves": flattened,
              "pieces": path.n_pieces,
              "length_mm": path.total_length, "max_kink_deg": math.degrees(worst[0]),
              "max_deviation_mm": deviation}
    return path, (origin, heading), report


# --------------------------------------------------------------------------- closed contours


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def sample_contour(chain: Chain, h: float):
    """Closed polygon through a closed chain, counter-clockwise, and its tangents.

    Samples are about h mm apart and include every element's ends; the first is the chain's
    start.  A line that meets a neighbour at a small kink (0.05° … 30°) is a facet of a
    flattened curve and gets no samples between its ends (along it the facet's normal is off
    the curve's by up to half the kink).  Tangents are exact inside elements and at smooth
    joins; at a facet vertex they are those of the circle through it and its neighbours; a
    kink of 30° or more is a corner.  Returns (points (m, 2), unit tangents (m, 2), and the
    Hermite end tangents (m, 2) at the start and end of every polygon side m → m+1, which at a
    corner come from the side's own neighbours, and the corner flags (m,)).
    """
    els = chain.elements

    def turn(a, b):
        return math.degrees(abs(math.atan2(cross_2d(a, b), float(a @ b))))

    kink = [turn(a.end_tangent, b.start_tangent) for a, b in zip([els[-1]] + els[:-1], els)]
    pts, tan, exact = [], [], []
    for k, e in enumerate(els):
        facet = e.kind == "line" and any(FACET_KINK_DEG[0] < x < OUTLINE_CORNER_DEG
                                           for x in (kink[k], kink[(k + 1) % len(els)]))
        _, p, t = e.sample(e.length if facet else h)
        t = t.copy()
        ex = np.ones(len(p), bool)
        if kink[k] <= FACET_KINK_DEG[0]:
            t[0] = unit_rows(els[k - 1].end_tangent + t[0])
        else:
            ex[0] = False  # a kink: tangent from the polygon below
        pts.append(p[:-1])
        tan.append(t[:-1])
        exact.append(ex[:-1])
    pts, tan, exact = np.vstack(pts), np.vstack(tan), np.concatenate(exact)
    if np.sum(cross_2d(pts, np.roll(pts, -1, axis=0))) < 0:  # clockwise: reverse, first point first
        rev = np.concatenate(([0], np.arange(len(pts) - 1, 0, -1)))
        pts, tan, exact = pts[rev], -tan[rev], exact[rev]
    d = np.roll(pts, -1, axis=0) - pts  # side i: from point i to i + 1
    hl = np.linalg.norm(d, axis=1)
    ang = np.arctan2(d[:, 1], d[:, 0])
    alpha = _wrap(ang - np.roll(ang, 1))  # turn at point i, from side i−1 to side i
    corner = ~exact & (np.abs(alpha) >= math.radians(OUTLINE_CORNER_DEG))
    facet = ~exact & ~corner
    # Circle through points i−1, i, i+1: its tangent at i splits the turn in proportion to the sides.
    a_fac = np.roll(ang, 1) + alpha * np.roll(hl, 1) / (np.roll(hl, 1) + hl)
    tan[facet] = np.column_stack((np.cos(a_fac), np.sin(a_fac)))[facet]
    tan[corner] = unit_rows(unit_rows(np.roll(d, 1, axis=0)) + unit_rows(d))[corner]
    t_start, t_end = tan.copy(), np.roll(tan, -1, axis=0)
    # At a corner, a side's tangent there mirrors its turn at its other end (circle through
    # its two points and the next one).
    nxt = np.roll(np.arange(len(pts)), -1)
    for c in np.flatnonzero(corner):
        j = nxt[c]
        a_s = ang[c] - (alpha[j] * hl[c] / (hl[c] + hl[j]) if not corner[j] else 0.0)
        t_start[c] = (math.cos(a_s), math.sin(a_s))
        i = c - 1
        a_e = ang[i] + (alpha[i] * hl[i] / (hl[i - 1] + hl[i]) if not corner[i] else 0.0)
        t_end[i] = (math.cos(a_e), math.sin(a_e))
    return pts, tan, t_start, t_end, corner


"""Tapes from the files cutting plotters use: DXF (read with ezdxf) and SVG (svgpathtools).

A cut file gives the tape's planar application path (``path: {dxf: tape.dxf}``) or its
closed cut outline (``outline: {svg: cut.svg}``).  Everything is read into *elements* in the
drawing plane (mm, x right, y up; SVG's y axis, which points down, is flipped so that a
counter-clockwise turn on paper stays counter-clockwise):

* :class:`Line` and :class:`Arc` are exact and become line and arc pieces of the planar path
  (:mod:`tapeplan.planar`): length, and curvature 0 or ±1/r.
* :class:`Curve` is a rational B-spline (DXF SPLINE, SVG quadratic/cubic Bézier, SVG
  elliptical arc); it becomes the G² clothoid chain through its curvature sampled every
  :data:`CURVE_SPACING_MM` of arc length (exact curvature from the spline's derivatives).

The elements are joined end to end into one chain (:func:`chain_elements`) and the chain is
turned into a :class:`~tapeplan.planar.PlanarPath` moved rigidly to start at the origin heading
+x (:func:`path_from_chain`).  A closed strip-shaped outline gives its centre line and width
(:func:`strip_centre_line`).  Every problem is an InputError naming the file.
"""

from __future__ import annotations

import hashlib
import io
import math
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline

from tapeplan.errors import InputError
from tapeplan.formats.files import read_input_bytes
from tapeplan.geometry.planar import PlanarPath, planar_path_from_pieces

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
#: A strip's two sides may be this much farther apart or closer than its width (mm).
STRIP_WIDTH_TOLERANCE_MM = 0.1
#: Least knot spacing (mm) and degree of the least-squares spline through a strip's midpoints:
#: it follows a step in curvature (a line meeting an arc) to ~0.002 mm.
CENTRE_KNOT_MM = 2.0
CENTRE_DEGREE = 5

#: mm per drawing unit for the DXF $INSUNITS codes we accept (0, unitless, is read as mm).
DXF_UNITS_MM = {0: 1.0, 1: 25.4, 2: 304.8, 4: 1.0, 5: 10.0, 6: 1000.0, 13: 1e-3, 14: 100.0}
#: mm per unit name for ``units:`` (CSS absolute units; px is 1/96 in).
UNIT_NAMES_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "pt": 25.4 / 72, "pc": 25.4 / 6,
                 "px": 25.4 / 96}

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _left(v) -> np.ndarray:
    """v rotated by +90° (the left normal of a direction), rows."""
    v = np.asarray(v, dtype=float)
    return np.stack((-v[..., 1], v[..., 0]), axis=-1)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _fmt(p) -> str:
    return f"({p[0]:.3f}, {p[1]:.3f}) mm"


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
    start_tangent = property(lambda self: _unit(self.b - self.a))
    end_tangent = property(lambda self: _unit(self.b - self.a))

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
        return grid, np.concatenate(([0.0], np.cumsum(self._arc(grid[:-1], grid[1:]))))

    def _arc(self, a, b):
        """Arc length from a to b (arrays) by 8-point Gauss–Legendre."""
        u = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * _GL_X[None, :]
        speed = np.linalg.norm(self.derivatives(u.ravel())[1], axis=1).reshape(u.shape)
        return 0.5 * (b - a) * (speed @ _GL_W)

    @property
    def length(self) -> float:
        return float(self._table[1][-1])

    def t_at(self, s):
        """Parameter at arc length s from t0 (Newton from the tabulated arc length)."""
        grid, arc = self._table
        s = np.clip(np.asarray(s, dtype=float), 0.0, arc[-1])
        t = np.interp(s, arc, grid)
        for _ in range(6):
            i = np.clip(np.searchsorted(grid, t, side="right") - 1, 0, grid.size - 2)
            speed = np.linalg.norm(self.derivatives(t)[1], axis=1)
            t = np.clip(t - (arc[i] + self._arc(grid[i], t) - s) / np.maximum(speed, 1e-12),
                        self.t0, self.t1)
        return t

    def at(self, s):
        """Points, unit tangents and curvature (1/mm) at arc length s along the traversal."""
        s = np.asarray(s, dtype=float)
        t = self.t_at(self.length - s if self.backwards else s)
        # A repeated end control point has zero speed there; its tangent is the limit inside.
        eps = 1e-9 * (self.t1 - self.t0)
        p = self.derivatives(t)[0]
        _, d1, d2 = self.derivatives(np.clip(t, self.t0 + eps, self.t1 - eps))
        speed = np.linalg.norm(d1, axis=1)
        kappa = _cross(d1, d2) / speed**3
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


def _arc_element(p, tangent, kappa: float, length: float, source: str):
    """Line or arc of a given length from point p with unit tangent and curvature (1/mm)."""
    if abs(kappa) < 1e-12:
        return Line(np.asarray(p, float), np.asarray(p, float) + length * np.asarray(tangent), source)
    centre = p + _left(tangent) / kappa
    return Arc(centre, 1.0 / abs(kappa), math.atan2(*(p - centre)[::-1]), kappa * length, source)


# --------------------------------------------------------------------------- DXF


def _dxf_planar_map(entity, where: str, source: str):
    """(M, wcs_z) with WCS xy = M @ OCS xy, wcs_z(OCS z), for an entity whose extrusion is ±z."""
    ext = np.array(entity.dxf.get("extrusion", (0.0, 0.0, 1.0)), dtype=float)
    ext = ext / np.linalg.norm(ext)
    if abs(abs(ext[2]) - 1.0) > 1e-9:
        raise InputError(f"{where}: {source} is not in the XY plane (extrusion {np.round(ext, 6).tolist()}); "
                         "draw the tape flat in XY")
    ocs = entity.ocs()
    m = np.array([list(ocs.to_wcs((1.0, 0.0, 0.0)))[:2], list(ocs.to_wcs((0.0, 1.0, 0.0)))[:2]]).T
    return m, (lambda z: float(ocs.to_wcs((0.0, 0.0, z))[2]))


def _bulge_element(p0, p1, bulge: float, source: str):
    """Element of a polyline segment: a line, or the arc of bulge b = tan(θ/4) (θ signed, CCW > 0)."""
    if bulge == 0.0:
        return Line(p0, p1, source)
    theta = 4.0 * math.atan(bulge)
    d = p1 - p0
    chord = float(np.linalg.norm(d))
    if chord == 0.0:
        return Line(p0, p1, source)  # zero length: reported by the chain check
    radius = chord / (2.0 * abs(math.sin(0.5 * theta)))
    # The centre lies on the chord's bisector, left of it for a CCW arc shorter than a half circle.
    centre = 0.5 * (p0 + p1) + _left(d / chord) * (0.5 * chord / math.tan(0.5 * theta))
    return Arc(centre, radius, math.atan2(*(p0 - centre)[::-1]), theta, source)


def _polyline_elements(points_xyb, closed: bool, m, scale: float, source: str):
    """Elements of a 2D polyline given as OCS (x, y, bulge) rows; m maps OCS xy to WCS xy."""
    pts = np.array([[x, y] for x, y, _ in points_xyb], dtype=float) @ m.T * scale
    # A mirroring OCS (extrusion −z) turns CCW bulges clockwise.
    sign = math.copysign(1.0, np.linalg.det(m))
    bulges = [sign * float(b) for _, _, b in points_xyb]
    if closed and len(pts) > 2 and np.all(pts[-1] == pts[0]):
        pts, bulges = pts[:-1], bulges[:-1]  # closed, and the first vertex repeated: one closing side
    n = len(pts)
    idx = list(range(n - 1)) + ([n - 1] if closed and n > 1 else [])
    return [_bulge_element(pts[i], pts[(i + 1) % n], bulges[i], f"{source} segment {i + 1}") for i in idx]


def _dxf_entity_elements(e, where: str, source: str, scale: float):
    """Elements (mm) and the z values of one modelspace entity."""
    kind = e.dxftype()
    if kind == "LINE":
        a, b = np.array(e.dxf.start, float), np.array(e.dxf.end, float)
        return [Line(a[:2] * scale, b[:2] * scale, source)], [a[2], b[2]]
    if kind == "ARC":
        m, wcs_z = _dxf_planar_map(e, where, source)
        centre_ocs = np.array(e.dxf.center, float)
        centre = m @ centre_ocs[:2] * scale
        a0 = math.radians(e.dxf.start_angle)
        sweep = math.radians((e.dxf.end_angle - e.dxf.start_angle) % 360.0) or 2.0 * math.pi
        d0 = m @ np.array([math.cos(a0), math.sin(a0)])
        sign = math.copysign(1.0, np.linalg.det(m))
        return [Arc(centre, float(e.dxf.radius) * scale, math.atan2(d0[1], d0[0]), sign * sweep, source)], \
            [wcs_z(centre_ocs[2])]
    if kind == "LWPOLYLINE":
        m, wcs_z = _dxf_planar_map(e, where, source)
        return _polyline_elements(list(e.get_points("xyb")), bool(e.closed), m, scale, source), \
            [wcs_z(e.dxf.get("elevation", 0.0))]
    if kind == "POLYLINE":
        if e.is_2d_polyline:
            m, wcs_z = _dxf_planar_map(e, where, source)
            # Spline-fit polylines keep their frame vertices too; the curve is the fit vertices.
            verts = [v for v in e.vertices if not v.dxf.flags & 16]
            xyb = [(v.dxf.location[0], v.dxf.location[1], v.dxf.get("bulge", 0.0)) for v in verts]
            return _polyline_elements(xyb, bool(e.is_closed), m, scale, source), \
                [wcs_z(e.dxf.elevation[2])]
        if e.is_3d_polyline:
            pts = np.array([list(v.dxf.location) for v in e.vertices if not v.dxf.flags & 16], float)
            xyb = [(x, y, 0.0) for x, y, _ in pts]
            return _polyline_elements(xyb, bool(e.is_closed), np.eye(2), scale, source), pts[:, 2].tolist()
        raise InputError(f"{where}: {source} is a polygon mesh, not a path")
    if kind == "SPLINE":
        try:
            bs = e.construction_tool()
        except Exception as exc:  # ezdxf raises several types for inconsistent spline data
            raise InputError(f"{where}: {source} has inconsistent spline data ({exc})")
        ctrl = np.array([list(p) for p in bs.control_points], float)
        w = np.array(bs.weights(), float) if bs.is_rational else np.ones(len(ctrl))
        knots = np.array(bs.knots(), float)
        k = int(bs.degree)
        spline = BSpline(knots, np.column_stack((ctrl[:, :2] * scale * w[:, None], w)), k)
        return [Curve(spline, float(knots[k]), float(knots[len(ctrl)]), source)], ctrl[:, 2].tolist()
    raise InputError(f"{where}: {source} is not supported (supported: LINE, ARC, LWPOLYLINE, POLYLINE, SPLINE)"
                     "; put other entities on another layer and pick the path with layer:")


def read_dxf(file: Path, where: str, layer: str | None = None, units=None):
    """Elements (mm, drawing plane) of the modelspace entities of a DXF file (on ``layer``).

    Lengths are converted by ``units`` (a name of :data:`UNIT_NAMES_MM` or mm per drawing
    unit) or else by the file's $INSUNITS (unitless is read as mm).  Returns (elements, info).
    """
    import ezdxf
    from ezdxf import recover

    data = read_input_bytes(file)  # missing or unreadable file: the usual message
    try:
        # recover tolerates the small structure errors of files from other programs.
        doc, _ = recover.read(io.BytesIO(data))
    except (ezdxf.DXFError, OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{where}: not a readable DXF file ({exc})")
    if units is None:
        code = int(doc.header.get("$INSUNITS", 0))
        if code not in DXF_UNITS_MM:
            raise InputError(f"{where}: its drawing units ($INSUNITS = {code}) are not supported; give units:")
        scale = DXF_UNITS_MM[code]
    else:
        scale = unit_scale(units)
    entities = list(doc.modelspace())
    layers = sorted({str(e.dxf.layer) for e in entities})
    if layer is not None:
        entities = [e for e in entities if str(e.dxf.layer).lower() == str(layer).lower()]
        if not entities:
            raise InputError(f"{where}: no entities on layer {layer!r} (layers with entities: "
                             f"{', '.join(layers) or 'none'})")
    if not entities:
        raise InputError(f"{where}: has no entities in its modelspace")
    elements, zs, counts = [], [], {}
    for k, e in enumerate(entities, start=1):
        counts[e.dxftype()] = counts.get(e.dxftype(), 0) + 1
        els, z = _dxf_entity_elements(e, where, f"{e.dxftype()} #{k} (layer {e.dxf.layer})", scale)
        elements += els
        zs += list(z)
    if np.ptp(np.array(zs, float) * scale) > JOIN_TOLERANCE_MM:
        raise InputError(f"{where}: is not flat: its entities span z = {min(zs) * scale:g} … "
                         f"{max(zs) * scale:g} mm; draw the tape in the XY plane")
    info = {"kind": "dxf", "sha256": hashlib.sha256(data).hexdigest(), "layer": layer, "mm_per_unit": scale,
            "entities": dict(sorted(counts.items())), "layers": layers}
    return elements, info


# --------------------------------------------------------------------------- SVG

_SVG_SHAPES = {"path", "polyline", "polygon", "line"}
_SVG_UNSUPPORTED = {"rect", "circle", "ellipse", "text", "image", "use", "foreignObject"}
# Never rendered (or not geometry): their content is skipped.
_SVG_SKIP = {"defs", "clipPath", "mask", "marker", "pattern", "symbol", "metadata", "title", "desc",
             "style", "script", "linearGradient", "radialGradient", "filter"}
_INKSCAPE_LABEL = "{http://www.inkscape.org/namespaces/inkscape}label"
_LENGTH = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([a-z%]*)\s*$")


def unit_scale(units) -> float:
    """mm per drawing unit from a ``units:`` value (a unit name or a positive number of mm)."""
    if isinstance(units, str) and units in UNIT_NAMES_MM:
        return UNIT_NAMES_MM[units]
    if isinstance(units, (int, float)) and not isinstance(units, bool) and math.isfinite(units) and units > 0:
        return float(units)
    raise ValueError(f"must be one of {', '.join(UNIT_NAMES_MM)} or a positive number of mm per unit "
                     f"(got {units!r})")


def _svg_root_scale(root) -> float | None:
    """mm per user unit stated by the root's width/height in mm, cm, in, pt or pc with a viewBox."""
    vb = root.get("viewBox")
    if not vb:
        return None
    try:
        box = [float(v) for v in re.split(r"[\s,]+", vb.strip())]
    except ValueError:
        return None
    scales = []
    for attr, size in (("width", box[2] if len(box) == 4 else 0), ("height", box[3] if len(box) == 4 else 0)):
        m = _LENGTH.match(root.get(attr, ""))
        if m and m.group(2) in ("mm", "cm", "in", "pt", "pc") and size > 0:
            scales.append(float(m.group(1)) * UNIT_NAMES_MM[m.group(2)] / size)
    if not scales:
        return None
    if len(scales) == 2 and abs(scales[0] - scales[1]) > 1e-6 * scales[0]:
        raise ValueError("its width/height and viewBox scale x and y differently; give units:")
    return scales[0]


def _tag(elem) -> str | None:
    """Local name of an SVG (or un-namespaced) element; None for foreign namespaces."""
    tag = elem.tag if isinstance(elem.tag, str) else ""
    if tag.startswith("{"):
        ns, _, local = tag[1:].partition("}")
        return local if ns == "http://www.w3.org/2000/svg" else None
    return tag or None


def _hidden(elem) -> bool:
    style = (elem.get("style") or "").replace(" ", "")
    return elem.get("display") == "none" or "display:none" in style


def _svg_segment_elements(seg, tf: np.ndarray, source: str) -> list:
    """Elements (mm, y up) of one svgpathtools segment under the affine map tf (3×3)."""
    from svgpathtools import Arc as SvgArc, Line as SvgLine

    m, b = tf[:2, :2], tf[:2, 2]

    def xy(z):
        return m @ np.array([z.real, z.imag]) + b

    if isinstance(seg, SvgLine):
        return [Line(xy(seg.start), xy(seg.end), source)]
    if isinstance(seg, SvgArc):
        # P(θ) = c + R(φ) diag(rx, ry) (cos θ, sin θ) in user units; A is the whole linear part.
        phi = math.radians(seg.rotation)
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        a = m @ rot @ np.diag([seg.radius.real, seg.radius.imag])
        centre = xy(seg.center)
        th0, dth = math.radians(seg.theta), math.radians(seg.delta)
        g = a.T @ a
        s2 = 0.5 * np.trace(g)
        if np.abs(g - s2 * np.eye(2)).max() <= 1e-10 * s2:  # a circle: A = s Q, Q orthogonal
            s = math.sqrt(s2)
            q = a / s
            alpha = math.atan2(q[1, 0], q[0, 0])
            if np.linalg.det(q) > 0:
                return [Arc(centre, s, th0 + alpha, dth, source)]
            # Q = R(α) diag(1, −1): the flip reverses the turn (sweep flag 1 is clockwise on paper).
            return [Arc(centre, s, alpha - th0, -dth, source)]
        # An ellipse: exact rational quadratic Béziers of at most 90° each.
        n = max(1, math.ceil(abs(dth) / (0.5 * math.pi) - 1e-9))
        out = []
        for j in range(n):
            ta, tb = th0 + dth * j / n, th0 + dth * (j + 1) / n
            h = 0.5 * (tb - ta)
            unit = np.array([[math.cos(ta), math.sin(ta)],
                             [math.cos(ta + h) / math.cos(h), math.sin(ta + h) / math.cos(h)],
                             [math.cos(tb), math.sin(tb)]])
            out.append(bezier_curve(unit @ a.T + centre, f"{source} part {j + 1}", [1.0, math.cos(h), 1.0]))
        return out
    pts = np.array([xy(z) for z in seg.bpoints()])
    return [bezier_curve(pts, source)]


def read_svg(file: Path, where: str, layer: str | None = None, units=None):
    """Elements (mm, y up) of the <path>, <polyline>, <polygon> and <line> elements of an SVG.

    ``layer`` picks an element or group by id (or Inkscape layer label); transforms are
    applied; user units are ``units`` (name or mm per unit), else the unit the root's
    width/height in mm/cm/in with a viewBox define, else mm.  Returns (elements, info).
    """
    from svgpathtools import parse_path
    from svgpathtools.parser import parse_transform
    from svgpathtools.svg_to_paths import line2pathd, polygon2pathd, polyline2pathd

    data = read_input_bytes(file)
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise InputError(f"{where}: not a readable SVG file ({exc})")
    if _tag(root) != "svg":
        raise InputError(f"{where}: not an SVG file (its root element is <{root.tag}>)")
    try:
        scale = unit_scale(units) if units is not None else (_svg_root_scale(root) or 1.0)
    except ValueError as exc:
        raise InputError(f"{where}: {exc}")
    flip = np.diag([scale, -scale, 1.0])  # y down in SVG → y up on paper
    to_d = {"path": lambda e: e.get("d", ""), "polyline": polyline2pathd, "polygon": polygon2pathd,
            "line": line2pathd}

    found, elements, counts, ids, seen = [], [], {}, [], []  # seen: drawing elements, for their numbers

    def walk(elem, tf, selected):
        tag = _tag(elem)
        if tag is None or tag in _SVG_SKIP or _hidden(elem):
            return
        ident = elem.get("id")
        if ident:
            ids.append(ident)
        if layer is not None and str(layer) in (ident, elem.get(_INKSCAPE_LABEL)):
            selected = True
            found.append(elem)
        try:
            tf = tf @ parse_transform(elem.get("transform"), strict=True)
        except ValueError as exc:
            raise InputError(f"{where}: <{tag}> has an invalid transform ({exc})")
        if tag in _SVG_SHAPES or tag in _SVG_UNSUPPORTED:
            seen.append(tag)
        source = f"<{tag} id=\"{ident}\">" if ident else f"<{tag}> #{len(seen)}"
        if tag in _SVG_SHAPES and selected:
            counts[tag] = counts.get(tag, 0) + 1
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # e.g. zero-radius arcs, which become lines
                    path = parse_path(to_d[tag](elem))
            except Exception as exc:  # svgpathtools raises ValueError, IndexError, … on bad data
                raise InputError(f"{where}: {source} has invalid path data ({exc})")
            for i, seg in enumerate(path, start=1):
                elements.extend(_svg_segment_elements(seg, flip @ tf, f"{source} segment {i}"))
        elif tag in _SVG_UNSUPPORTED and selected:
            raise InputError(f"{where}: {source} is not supported (supported: path, polyline, polygon, line)"
                             "; move it out of the selection or pick the path with layer:")
        for child in elem:
            walk(child, tf, selected)

    walk(root, np.eye(3), layer is None)
    if layer is not None and not found:
        shown = ", ".join(ids[:12]) + (" …" if len(ids) > 12 else "")
        raise InputError(f"{where}: has no element or group with id {layer!r} (ids: {shown or 'none'})")
    if not elements:
        raise InputError(f"{where}: has no path, polyline, polygon or line" + (
            f" in {layer!r}" if layer is not None else ""))
    info = {"kind": "svg", "sha256": hashlib.sha256(data).hexdigest(), "layer": layer, "mm_per_unit": scale,
            "elements": dict(sorted(counts.items())), "segments": len(elements)}
    return elements, info


def read_cut_file(kind: str, file: Path, where: str, layer=None, units=None):
    """:func:`read_dxf` or :func:`read_svg` by ``kind`` ("dxf" or "svg")."""
    return (read_dxf if kind == "dxf" else read_svg)(Path(file), where, layer, units)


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


@dataclass
class Chain:
    """Elements joined end to end, oriented along the chain."""

    elements: list
    closed: bool
    report: dict = field(default_factory=dict)


def chain_elements(elements: list, where: str, start: str = "first", hint: str = "") -> Chain:
    """Join elements end to end into one chain (ends within :data:`JOIN_TOLERANCE_MM`).

    Elements are reversed as needed.  An open chain runs from the end on the side of the
    first element in the file (``start: first``, default; a single element keeps its drawn
    direction) or from the other end (``start: last``).  A closed chain starts where the
    first element starts, along it (``last``: the other way round).  Zero-length elements,
    gaps, branches and several chains are InputErrors; ``hint`` is appended to the latter.
    """
    from scipy.spatial import cKDTree

    tol = JOIN_TOLERANCE_MM
    if not elements:
        raise InputError(f"{where}: has nothing to read")
    for e in elements:
        if not e.length >= tol:
            raise InputError(f"{where}: {e.source} has zero length ({e.length:.3g} mm, below the "
                             f"{tol:g} mm joining tolerance)")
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
            raise InputError(f"{where}: branches at {_fmt(at)}: {d} ends meet there; a tape path is one chain")
    comp = _UnionFind(2 * n)
    for i in range(n):
        comp.union(node[2 * i], node[2 * i + 1])
    components = {comp.find(v) for v in node}
    if len(components) > 1:
        loose = [i for i in range(2 * n) if degree[node[i]] == 1]
        best = None
        for a in loose:
            for b in loose:
                if comp.find(node[a]) != comp.find(node[b]):
                    d = float(np.linalg.norm(ends[a] - ends[b]))
                    if best is None or d < best[0]:
                        best = (d, ends[a], ends[b])
        if best is None:
            msg = f"consists of {len(components)} separate closed contours"
        else:
            msg = (f"has a gap: its entities form {len(components)} separate chains; the nearest loose ends are "
                   f"{best[0]:.3f} mm apart, at {_fmt(best[1])} and {_fmt(best[2])} (joining tolerance {tol:g} mm)")
        raise InputError(f"{where}: {msg}{hint}")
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
        out.append((abs(math.atan2(_cross(ta, tb), float(ta @ tb))), a, b))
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
    return math.degrees(abs(math.atan2(_cross(ta, tb), float(ta @ tb))))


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


def path_from_chain(chain: Chain, where: str, spacing: float = CURVE_SPACING_MM):
    """The planar path of a chain (from its start, moved to the origin heading +x).

    Lines and arcs are exact pieces, curves clothoid chains.  Returns (path, frame, report)
    with frame = (origin (2,) mm, heading rad) of the start in the drawing.
    """
    els, flattened = _smooth_facets(chain.elements)
    lengths, k0s, k1s = [], [], []
    for e in els:
        try:
            ln, a, b = e.pieces(spacing)
        except ValueError as exc:
            raise InputError(f"{where}: {e.source} {exc}")
        if max(np.abs(a).max(), np.abs(b).max()) > MAX_CURVATURE:
            raise InputError(f"{where}: {e.source} has a curvature above 1/mm (radius below 1 mm); "
                             "is the drawing in mm? (give units:)")
        lengths += list(ln)
        k0s += list(a)
        k1s += list(b)
    kinks = _kinks(els, False)
    worst = max(kinks, key=lambda k: k[0]) if kinks else (0.0, None, None)
    if math.degrees(worst[0]) > CORNER_LIMIT_DEG:
        raise InputError(f"{where}: has a corner of {math.degrees(worst[0]):.2f}° at {_fmt(worst[1].end)} "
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
                         + (f" at {_fmt(worst[1].end)})" if worst[1] is not None else ")"))
    counts = {}
    for e in els:
        counts[e.kind] = counts.get(e.kind, 0) + 1
    report = {**chain.report, "elements": dict(sorted(counts.items())), "flattened_curves": flattened,
              "pieces": path.n_pieces,
              "length_mm": path.total_length, "max_kink_deg": math.degrees(worst[0]),
              "max_deviation_mm": deviation}
    return path, (origin, heading), report


# --------------------------------------------------------------------------- strips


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
        return math.degrees(abs(math.atan2(_cross(a, b), float(a @ b))))

    kink = [turn(a.end_tangent, b.start_tangent) for a, b in zip([els[-1]] + els[:-1], els)]
    pts, tan, exact = [], [], []
    for k, e in enumerate(els):
        facet = e.kind == "line" and any(FACET_KINK_DEG[0] < x < OUTLINE_CORNER_DEG
                                           for x in (kink[k], kink[(k + 1) % len(els)]))
        _, p, t = e.sample(e.length if facet else h)
        t = t.copy()
        ex = np.ones(len(p), bool)
        if kink[k] <= FACET_KINK_DEG[0]:
            t[0] = _unit(els[k - 1].end_tangent + t[0])
        else:
            ex[0] = False  # a kink: tangent from the polygon below
        pts.append(p[:-1])
        tan.append(t[:-1])
        exact.append(ex[:-1])
    pts, tan, exact = np.vstack(pts), np.vstack(tan), np.concatenate(exact)
    if np.sum(_cross(pts, np.roll(pts, -1, axis=0))) < 0:  # clockwise: reverse, first point first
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
    tan[corner] = _unit(_unit(np.roll(d, 1, axis=0)) + _unit(d))[corner]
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


def _hermite(p0, p1, t0, t1, u):
    """Cubic Hermite side from p0 to p1 with unit end tangents (tangent length = chord): point, derivative."""
    h = np.linalg.norm(p1 - p0, axis=1)[:, None]
    u = u[:, None]
    u2, u3 = u * u, u * u * u
    point = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * t0 + (3 * u2 - 2 * u3) * p1 + (u3 - u2) * h * t1
    deriv = (6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * h * t0 + (6 * u - 6 * u2) * p1 + (3 * u2 - 2 * u) * h * t1
    return point, deriv


def _ray_hits(q, n, a, b, chunk: int = 256, t_min: float = 1e-6):
    """First hit of the rays q + t n (t > t_min) on the segments a→b: (t, segment, u); t = inf: none."""
    e = b - a
    t_best = np.full(len(q), np.inf)
    k_best = np.full(len(q), -1)
    u_best = np.zeros(len(q))
    for i0 in range(0, len(q), chunk):
        qq, nn = q[i0:i0 + chunk, None, :], n[i0:i0 + chunk, None, :]
        d = a[None] - qq
        den = _cross(nn, e[None])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _cross(d, e[None]) / den
            u = _cross(d, nn) / den
        ok = (np.abs(den) > 1e-12) & (t > t_min) & (u >= -1e-9) & (u <= 1 + 1e-9)
        t = np.where(ok, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(len(k))
        t_best[i0:i0 + chunk] = t[rows, k]
        k_best[i0:i0 + chunk] = k
        u_best[i0:i0 + chunk] = np.clip(u[rows, k], 0.0, 1.0)
    return t_best, k_best, u_best


def _cast(q, n, pts, t_start, t_end, t_min: float = 1e-6):
    """Rays q + t n onto the closed contour through pts, landing on its Hermite sides.

    The polygon hit is refined onto the side's cubic (between the samples of a curve, or the
    vertices of a flattened one, the chord lies up to h²/8R inside it).  Returns t (inf: no
    hit), side index, parameter on the side, the points hit and the inward unit normals there.
    """
    nxt = np.roll(pts, -1, axis=0)
    t, k, u = _ray_hits(q, n, pts, nxt, t_min=t_min)
    hit = np.isfinite(t)
    kh, uh, qh, nh = k[hit], u[hit], q[hit], n[hit]
    for _ in range(4):
        hp, hd = _hermite(pts[kh], nxt[kh], t_start[kh], t_end[kh], uh)
        uh = np.clip(uh - _cross(hp - qh, nh) / _cross(hd, nh), 0.0, 1.0)
    hp, hd = _hermite(pts[kh], nxt[kh], t_start[kh], t_end[kh], uh)
    t[hit], u[hit] = np.einsum("ij,ij->i", hp - qh, nh), uh
    points, normals = np.full((len(q), 2), np.nan), np.full((len(q), 2), np.nan)
    points[hit], normals[hit] = hp, _left(_unit(hd))
    return t, k, u, points, normals


def _runs(flag):
    """Runs of True in a (non-cyclic) boolean array as (first, last) index pairs."""
    d = np.diff(np.concatenate(([0], flag.astype(int), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def _not_strip(where: str, why: str) -> InputError:
    return InputError(f"{where}: the outline is not a strip ({why}); an outline must be a closed contour of "
                      "two long sides at the tape width and two short ends")


def _fit_midline(par, mid, where: str, iterations: int = 3):
    """Least-squares quintic spline through midpoints (n, 2) over parameters par (n,), mm.

    The starting parameters (positions along one side) are off along the curve wherever the
    rays were not quite normal (facets of a polygon outline); each pass re-parametrises the
    midpoints by their foot points on the previous fit so that only their distance across
    the curve is fitted.  Returns (spline, parameters, largest distance of a midpoint mm).
    """
    from scipy.interpolate import make_lsq_spline

    deg = CENTRE_DEGREE

    def knots_for(xs):
        """Interior knots CENTRE_KNOT_MM apart, but with at least 4 distinct midpoints per span."""
        xs = np.unique(np.round(xs, 6))  # the two sides' midpoints often coincide
        out, here = [], xs[0]
        while True:
            i = int(np.searchsorted(xs, here, side="right"))
            nxt = max(here + CENTRE_KNOT_MM, xs[min(i + 3, len(xs) - 1)])
            if nxt > xs[-1] - CENTRE_KNOT_MM or i + 3 >= len(xs) - 4:
                return np.array(out)
            out.append(nxt)
            here = nxt

    for it in range(iterations + 1):
        order = np.argsort(par, kind="stable")
        par, mid = par[order], mid[order]
        par, keep = np.unique(par, return_index=True)
        mid = mid[keep]
        x0, x1 = float(par[0]), float(par[-1])
        knots = np.concatenate((np.full(deg + 1, x0), knots_for(par), np.full(deg + 1, x1)))
        try:
            fit = make_lsq_spline(par, mid, knots, k=deg)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise _not_strip(where, f"its midline cannot be fitted ({exc})")
        if not np.all(np.isfinite(fit.c)):
            raise _not_strip(where, "its midline cannot be fitted")
        if it == iterations:
            break
        d1, d2 = fit.derivative(1), fit.derivative(2)
        for _ in range(3):  # Newton on (f(x) − m)·f'(x) = 0; the fit extrapolates past its ends
            r, g, h = fit(par) - mid, d1(par), d2(par)
            step = np.einsum("ij,ij->i", r, g) / (np.einsum("ij,ij->i", g, g) + np.einsum("ij,ij->i", r, h))
            par = par - np.clip(step, -1.0, 1.0)
    return fit, par, float(np.linalg.norm(fit(par) - mid, axis=1).max())


def strip_centre_line(chain: Chain, where: str, width: float | None = None, start: str = "first",
                      h: float | None = None):
    """Centre line and width of a strip-shaped closed outline (drawing plane, mm).

    The outline is sampled about h mm apart (default 0.25 mm; :func:`sample_contour`); from
    every sample a ray along the inward normal meets the other side: on the two long sides it
    hits the opposite side head-on at the width w, and the ray back returns to its start (the
    sides of a strip are offset curves and share normals).  The two longest runs of such
    samples are the sides, the stretches between them the ends.  The midpoints of the rays,
    from both sides, lie on the centre line; a least-squares quintic spline through them
    (:func:`_fit_midline`) is continued along its osculating circle to meet the two end cuts.
    The centre line starts at the end nearer the outline's first point (``start: first``) or
    the other one (``last``).

    Returns (elements of the centre line, width mm, outline polygon (m, 2), report).
    """
    if not chain.closed:
        raise _not_strip(where, "it is not closed")
    # At most ~6000 samples: the ray casting below costs samples² (0.25 mm up to 1.5 m of outline).
    perimeter_drawn = sum(e.length for e in chain.elements)
    pts, tan, t_start, t_end, _ = sample_contour(chain, max(0.25 if h is None else h, perimeter_drawn / 6000))
    m = len(pts)
    seg_len = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    pos = np.concatenate(([0.0], np.cumsum(seg_len)[:-1]))
    perimeter = float(seg_len.sum())
    area = 0.5 * float(np.sum(_cross(pts, np.roll(pts, -1, axis=0))))
    # A strip of length L and width w: perimeter 2L + 2w, area L w  →  w from the quadratic.
    disc = perimeter**2 / 16 - area
    if disc <= 0:
        raise _not_strip(where, "it is too compact")
    w0 = perimeter / 4 - math.sqrt(disc)
    normal = _left(tan)
    t, k, u, hp, hn = _cast(pts, normal, pts, t_start, t_end)
    hit = np.isfinite(t)
    # Head-on within 3° and mutual: the ray back from where it lands returns to where it
    # started.  Sides of a strip are offset curves with shared normals; a ray from a rounded
    # end near a side passes neither test.
    facing = np.zeros(m, bool)
    facing[hit] = np.einsum("ij,ij->i", normal[hit], hn[hit]) < -math.cos(math.radians(3.0))
    # (From a point on a side's cubic the ray first crosses that side's chord, within the sag.)
    t_back, _, _, back, _ = _cast(hp[facing], hn[facing], pts, t_start, t_end, t_min=0.5 * w0)
    facing[facing] = np.isfinite(t_back) & (np.linalg.norm(back - pts[facing], axis=1) < 0.05 + 1e-3 * w0)
    hit_pos = np.where(hit, pos[np.maximum(k, 0)] + u * seg_len[np.maximum(k, 0)], np.nan)
    flag = facing & (np.abs(t - w0) < 0.3 * w0)
    if flag.sum() < 10:
        raise _not_strip(where, "no two sides run parallel")
    w1 = float(np.median(t[flag]))
    flag = facing & (np.abs(t - w1) < 0.1 * w1)
    # Roll the samples so that the longest stretch without parallel sides straddles the seam;
    # then no side wraps around.
    if flag.all():
        raise _not_strip(where, "it has no ends")
    r0 = int(np.flatnonzero(~flag)[0])
    order = (r0 + np.arange(m)) % m
    gaps = _runs(~flag[order])
    g_len = [(pos[order[b]] - pos[order[a]]) % perimeter for a, b in gaps]
    a, b = gaps[int(np.argmax(g_len))]
    r0 = order[(a + b) // 2]
    order = (r0 + np.arange(m)) % m
    rpos = (pos[order] - pos[r0]) % perimeter
    rflag = flag[order]
    runs = _runs(rflag)
    merged = [list(runs[0])]
    for a, b in runs[1:]:  # close gaps much shorter than the width (facets, noise)
        if rpos[a] - rpos[merged[-1][1]] < 0.25 * w1:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    lengths = [rpos[b] - rpos[a] for a, b in merged]
    if len(merged) < 2:
        raise _not_strip(where, "it does not have two parallel sides")
    i1, i2 = sorted(np.argsort(lengths)[::-1][:2])
    others = [lengths[i] for i in range(len(merged)) if i not in (i1, i2)]
    if others and max(others) > w1:
        raise _not_strip(where, f"it has {len(others) + 2} long parallel stretches, not two")
    (a1, b1), (a2, b2) = merged[i1], merged[i2]
    end_hi = rpos[a2] - rpos[b1]  # between side 1 and side 2
    end_lo = perimeter - (rpos[b2] - rpos[a1])  # between side 2 and side 1, across the seam
    side1, side2 = lengths[i1], lengths[i2]
    if min(side1, side2) < max(end_lo, end_hi):
        raise _not_strip(where, f"its sides ({min(side1, side2):.1f} mm) are shorter than its ends "
                                f"({max(end_lo, end_hi):.1f} mm)")
    # Midpoints of the rays that cross from one side to the other; parameter: position along side 1.
    hit_r = (hit_pos[order] - pos[r0]) % perimeter
    t_r, q_r, n_r = t[order], pts[order], normal[order]
    idx1 = np.arange(a1, b1 + 1)
    idx1 = idx1[rflag[idx1] & (hit_r[idx1] >= rpos[a2] - 0.5) & (hit_r[idx1] <= rpos[b2] + 0.5)]
    idx2 = np.arange(a2, b2 + 1)
    idx2 = idx2[rflag[idx2] & (hit_r[idx2] >= rpos[a1] - 0.5) & (hit_r[idx2] <= rpos[b1] + 0.5)]
    if len(idx1) < 0.9 * np.count_nonzero(rflag[a1:b1 + 1]) or len(idx2) < 0.9 * np.count_nonzero(rflag[a2:b2 + 1]):
        raise _not_strip(where, "its sides do not face each other")
    widths = np.concatenate((t_r[idx1], t_r[idx2]))
    width_mm = float(np.median(widths))
    spread = float(np.max(np.abs(widths - width_mm)))
    if spread > STRIP_WIDTH_TOLERANCE_MM:
        raise _not_strip(where, f"its sides are {widths.min():.3f} … {widths.max():.3f} mm apart, not parallel "
                                f"within {STRIP_WIDTH_TOLERANCE_MM:g} mm")
    if width is not None and abs(width_mm - width) > STRIP_WIDTH_TOLERANCE_MM:
        raise InputError(f"{where}: the outline is {width_mm:.3f} mm wide but width is {width:g} mm "
                         f"(tolerance {STRIP_WIDTH_TOLERANCE_MM:g} mm)")
    mid = np.vstack((q_r[idx1] + 0.5 * t_r[idx1, None] * n_r[idx1], q_r[idx2] + 0.5 * t_r[idx2, None] * n_r[idx2]))
    par = np.concatenate((rpos[idx1], hit_r[idx2])) - rpos[a1]
    fit, par, residual = _fit_midline(par, mid, where)
    x0, x1, deg = float(par[0]), float(par[-1]), fit.k
    spline = BSpline(fit.t, np.column_stack((fit.c, np.ones(len(fit.c)))), deg)
    middle = Curve(spline, x0, x1, "the centre line fitted to the outline")
    # The ends: extend the midline along its osculating circle to the end cuts.
    stretch_hi = q_r[b1:a2 + 1]
    stretch_lo = np.vstack((q_r[b2:], q_r[:a1 + 1]))  # across the seam

    def extension(p, tangent, kappa, stretch, label):
        a, e = stretch[:-1], stretch[1:] - stretch[:-1]
        u = np.clip(np.einsum("ij,ij->i", p - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        if np.linalg.norm(a + u[:, None] * e - p, axis=1).min() < 1e-6:
            return None  # the midline already ends on the cut
        reach = 3.0 * width_mm + 2.0
        s = np.linspace(0.0, reach, max(2, math.ceil(reach / 0.02) + 1))
        probe = _arc_element(p, tangent, kappa, reach, label)
        if isinstance(probe, Line):
            line = p + s[:, None] * tangent
        else:
            line = probe.centre + probe.radius * np.column_stack(
                (np.cos(probe.a0 + probe.sweep * s / reach), np.sin(probe.a0 + probe.sweep * s / reach)))
        hit_t, _, _ = _ray_hits(line[:-1], line[1:] - line[:-1], stretch[:-1], stretch[1:])
        ok = np.flatnonzero(hit_t <= 1.0 + 1e-6)  # a crossing at a probe vertex counts once
        if not ok.size:
            raise _not_strip(where, "its centre line does not meet an end")
        j = ok[0]
        d = float(s[j] + min(hit_t[j], 1.0) * (s[j + 1] - s[j]))
        return _arc_element(p, tangent, kappa, d, label) if d > 1e-6 else None

    p_lo, t_lo, k_lo = middle.at(np.array([0.0]))
    p_hi, t_hi, k_hi = middle.at(np.array([middle.length]))
    ext_lo = extension(p_lo[0], -t_lo[0], -k_lo[0], stretch_lo, "the centre line's continuation to an end")
    ext_hi = extension(p_hi[0], t_hi[0], k_hi[0], stretch_hi, "the centre line's continuation to an end")
    els = ([ext_lo.reversed()] if ext_lo is not None else []) + [middle] + ([ext_hi] if ext_hi is not None else [])
    # Which end comes first: the one nearer (along the outline) to the outline's first point.
    seam = (pos[0] - pos[r0]) % perimeter
    mid_lo = (rpos[b2] + 0.5 * end_lo) % perimeter
    mid_hi = rpos[b1] + 0.5 * end_hi

    def cyc(x, y):
        d = abs(x - y) % perimeter
        return min(d, perimeter - d)

    if (cyc(seam, mid_hi) < cyc(seam, mid_lo)) != (start == "last"):
        els = [e.reversed() for e in els[::-1]]
    report = {"width_mm": width_mm, "width_range_mm": [float(widths.min()), float(widths.max())],
              "midline_residual_mm": residual, "side_lengths_mm": [float(side1), float(side2)],
              "end_lengths_mm": [float(end_lo), float(end_hi)], "samples": int(m)}
    return els, width_mm, pts, report


# --------------------------------------------------------------------------- tape files


def _hint(info: dict) -> str:
    """How to pick one chain of a file that has several."""
    if info.get("layer") is not None:
        return ""
    if info["kind"] == "dxf" and len(info.get("layers", [])) > 1:
        return f"; pick one with layer: (layers: {', '.join(info['layers'])})"
    return "; pick one with layer:" + (" (an element or group id)" if info["kind"] == "svg" else "")


def path_from_file(kind: str, file: Path, where: str, layer=None, units=None, start: str = "first"):
    """The planar path drawn in a DXF/SVG file: (PlanarPath, frame, report).

    frame = (origin mm, heading rad) of the path's start in the drawing; the report says what
    was read (kind, sha256, entity counts, units) and how closely the path follows the drawing.
    """
    elements, info = read_cut_file(kind, file, where, layer, units)
    chain = chain_elements(elements, where, start, _hint(info))
    path, frame, report = path_from_chain(chain, where)
    return path, frame, {**info, **report}


def outline_from_file(kind: str, file: Path, where: str, layer=None, units=None, start: str = "first",
                      width: float | None = None):
    """The strip outline drawn in a DXF/SVG file, with its centre line.

    Returns (centre PlanarPath, frame of the centre line's start, width mm, outline polygon
    (m, 2) in drawing mm, report).  ``width``, if given, must match the outline's within
    :data:`STRIP_WIDTH_TOLERANCE_MM`.
    """
    elements, info = read_cut_file(kind, file, where, layer, units)
    chain = chain_elements(elements, where, "first", _hint(info))
    centre, width_mm, polygon, report = strip_centre_line(chain, where, width, start)
    path, frame, centre_report = path_from_chain(Chain(centre, False), where)
    report = {**info, **report, "centre_length_mm": path.total_length,
              "centre_max_deviation_mm": centre_report["max_deviation_mm"]}
    return path, frame, width_mm, polygon, report


def centre_vs_path(centre: PlanarPath, centre_frame, path: PlanarPath, frame, spacing: float = 0.5) -> float:
    """Largest distance (mm) from an outline's centre line to a drawn path, in the drawing."""
    from scipy.spatial import cKDTree

    def drawn(p, fr, h):
        s = np.linspace(0.0, p.total_length, max(2, math.ceil(p.total_length / h) + 1))
        return from_frame(p.position(s), *fr)

    c = drawn(centre, centre_frame, spacing)
    q = drawn(path, frame, spacing)
    _, i = cKDTree(q).query(c)
    best = np.full(len(c), np.inf)
    for j in (i - 1, i):  # the segments either side of the nearest vertex
        j = np.clip(j, 0, len(q) - 2)
        a, e = q[j], q[j + 1] - q[j]
        u = np.clip(np.einsum("ij,ij->i", c - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * e - c, axis=1))
    return float(best.max())

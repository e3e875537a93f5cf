"""Tapes from the files cutting plotters use: DXF (read with ezdxf) and SVG (svgpathtools).

A cut file gives the tape's planar application path (``path: {dxf: tape.dxf}``) or its
closed cut outline (``outline: {svg: cut.svg}``).  Everything is read into *elements* in the
drawing plane (mm, x right, y up; SVG's y axis, which points down, is flipped so that a
counter-clockwise turn on paper stays counter-clockwise): the lines, arcs and curves of
:mod:`tapeplan.geometry.drawing`, which joins them into a chain and turns that into a planar
path (:func:`path_from_file`).  A closed strip-shaped outline gives its centre line and width
(:func:`outline_from_file`, with :mod:`tapeplan.geometry.strip`).  Every problem is an
InputError naming the file.
"""

from __future__ import annotations

import hashlib
import io
import math
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline

from tapeplan.errors import InputError
from tapeplan.formats.files import read_input_bytes
from tapeplan.geometry.drawing import (JOIN_TOLERANCE_MM, Arc, Chain, Curve, DrawingUnits, Line, bezier_curve,
                                       chain_elements, left_normal, path_from_chain)
from tapeplan.geometry.strip import strip_centre_line

#: mm per drawing unit for the DXF $INSUNITS codes we accept (0, unitless, is read as mm).
DXF_UNITS_MM = {0: 1.0, 1: 25.4, 2: 304.8, 4: 1.0, 5: 10.0, 6: 1000.0, 13: 1e-3, 14: 100.0}
#: mm per unit name for ``units:`` (CSS absolute units; px is 1/96 in).
UNIT_NAMES_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "pt": 25.4 / 72, "pc": 25.4 / 6,
                 "px": 25.4 / 96}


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
    centre = 0.5 * (p0 + p1) + left_normal(d / chord) * (0.5 * chord / math.tan(0.5 * theta))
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



# --------------------------------------------------------------------------- tape files


def _hint(info: dict) -> str:
    """How else to pick one chain of a file that has several: by layer (DXF) or id (SVG)."""
    if info.get("layer") is not None:
        return ""
    if info["kind"] == "dxf" and len(info.get("layers", [])) > 1:
        return f", or layer: (layers: {', '.join(info['layers'])})"
    return ", or layer: (an element or group id)" if info["kind"] == "svg" else ""


def drawing_units(info: dict, units) -> DrawingUnits:
    """The drawing's own coordinates (for messages and ``near:``): its unit and, for SVG, y down."""
    scale = info["mm_per_unit"]
    if isinstance(units, str):
        name = units
    else:
        name = next((u for u, f in UNIT_NAMES_MM.items() if abs(f - scale) <= 1e-12 * scale), f"× {scale:g} mm")
    return DrawingUnits(scale, name, info["kind"] == "svg", units is not None)


def path_from_file(kind: str, file: Path, where: str, layer=None, units=None, start: str = "first",
                   chain: int | None = None, near=None):
    """The planar path drawn in a DXF/SVG file: (PlanarPath, frame, report).

    ``chain`` (1-based) or ``near`` (a point in the drawing's coordinates) picks one of several
    separate chains.  frame = (origin mm, heading rad) of the path's start in the drawing; the
    report says what was read (kind, sha256, entity counts, units) and how closely the path
    follows the drawing.
    """
    elements, info = read_cut_file(kind, file, where, layer, units)
    du = drawing_units(info, units)
    picked = chain_elements(elements, where, start, _hint(info), chain, near, du)
    path, frame, report = path_from_chain(picked, where, units=du)
    return path, frame, {**info, **report}


def outline_from_file(kind: str, file: Path, where: str, layer=None, units=None, start: str = "first",
                      width: float | None = None, chain: int | None = None, near=None):
    """The strip outline drawn in a DXF/SVG file, with its centre line.

    Returns (centre PlanarPath, frame of the centre line's start, width mm, outline polygon
    (m, 2) in drawing mm, report).  ``width``, if given, must match the outline's within
    :data:`STRIP_WIDTH_TOLERANCE_MM`.
    """
    elements, info = read_cut_file(kind, file, where, layer, units)
    du = drawing_units(info, units)
    picked = chain_elements(elements, where, "first", _hint(info), chain, near, du)
    centre, width_mm, polygon, report = strip_centre_line(picked, where, width, start)
    path, frame, centre_report = path_from_chain(Chain(centre, False), where, units=du)
    report = {**info, **report, "centre_length_mm": path.total_length,
              "centre_max_deviation_mm": centre_report["max_deviation_mm"]}
    return path, frame, width_mm, polygon, report


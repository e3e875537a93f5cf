"""Tapes from cutting-plotter files: DXF and SVG paths and outlines (formats.cutfile, geometry.drawing, .strip).

The fixtures are generated here: DXF with ezdxf, SVG as text written from the SVG spec (y down,
sweep-flag 0 = counter-clockwise on the page), both from closed-form geometry placed anywhere in
the drawing (rotated and shifted) so that the rigid move to the tape frame is exercised too.
"""

import math
from pathlib import Path

import ezdxf
import numpy as np
import pytest
import yaml
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from tapeplan.formats import cutfile
from tapeplan.cli import main
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.verbs.map import run_map
from tapeplan.formats.tape import load_tape
from tapeplan.formats.outline import write_outline_dxf, write_outline_svg
from tapeplan.geometry.unroll import outline_polygon

ROOT = Path(__file__).resolve().parent.parent
CYLINDER = ROOT / "objects" / "cylinder_r80.stl"

# The reference tape: line, left arc, clothoid (curvature 1/150 → −1/125), right arc, line.
R1, A1, LC, R2, A2 = 150.0, 20.0, 40.0, 125.0, -15.0
SEGMENTS = [{"line": 30.0}, {"arc": {"radius": R1, "angle": A1}},
            {"clothoid": {"length": LC, "k0": 1 / R1, "k1": -1 / R2}},
            {"arc": {"radius": R2, "angle": A2}}, {"line": 20.0}]
REF = planar_path_from_pieces([30.0, R1 * math.radians(A1), LC, R2 * math.radians(-A2), 20.0],
                              [0, 1 / R1, 1 / R1, -1 / R2, 0], [0, 1 / R1, -1 / R2, -1 / R2, 0])
ROT, OFFSET = math.radians(30.0), np.array([100.0, 50.0])  # where the tape sits in the drawings
PLACEMENT = {"object": str(CYLINDER), "start": [80, 0, 75], "direction": [0, 1, 0]}


def place(p):
    """Tape frame → drawing (mm): rotate by ROT, then shift by OFFSET."""
    c, s = math.cos(ROT), math.sin(ROT)
    return np.asarray(p, float) @ np.array([[c, s], [-s, c]]) + OFFSET


def tangent(p):
    h = REF.heading(p) + ROT
    return np.array([math.cos(h), math.sin(h)])


def write_tape(tmp_path, name, path=None, outline=None, width=20):
    doc = {"name": name, "placement": PLACEMENT}
    if width is not None:
        doc["width"] = width
    if path is not None:
        doc["path"] = path
    if outline is not None:
        doc["outline"] = outline
    f = tmp_path / f"{name}.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def clothoid_spline(n_points=11):
    """Cubic spline through n points of the clothoid, over arc length, with its exact end tangents."""
    bp = REF.breakpoints()
    s = np.linspace(bp[2], bp[3], n_points)
    return make_interp_spline(s - s[0], place(REF.position(s)), k=3,
                              bc_type=([(1, tangent(bp[2]))], [(1, tangent(bp[3]))]))


def curve_deviation(points, p0, p1):
    """Largest distance (mm) from points (drawing) to the reference between arc lengths p0, p1
    (to the chords of a 0.01 mm polyline of it, which lie within 1e-8 mm of the curve)."""
    return polyline_distance(points, place(REF.position(np.linspace(p0, p1, int((p1 - p0) / 0.01) + 1))))


def polyline_distance(points, ref):
    """Largest distance (mm) from points to the polyline ref (n, 2)."""
    _, i = cKDTree(ref).query(points)
    best = np.full(len(points), np.inf)
    for j in (np.clip(i - 1, 0, len(ref) - 2), np.clip(i, 0, len(ref) - 2)):
        a, e = ref[j], ref[j + 1] - ref[j]
        u = np.clip(np.einsum("ij,ij->i", points - a, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(a + u[:, None] * e - points, axis=1))
    return float(best.max())


def reference_dxf(file):
    """The reference tape as a plotter would get it: LWPOLYLINE (line + bulge arc), SPLINE
    (the clothoid), ARC (the right turn, drawn counter-clockwise, i.e. backwards), LINE."""
    bp = REF.breakpoints()
    P = place(REF.position(bp))
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_lwpolyline([(*P[0], 0, 0, 0), (*P[1], 0, 0, math.tan(math.radians(A1) / 4)), (*P[2], 0, 0, 0)],
                       format="xyseb")
    spl = clothoid_spline()
    msp.add_open_spline([(x, y, 0.0) for x, y in spl.c], degree=3, knots=list(spl.t))
    t3 = tangent(bp[3])
    c = P[3] + R2 * np.array([t3[1], -t3[0]])  # the centre lies to the right
    msp.add_arc(c, R2, math.degrees(math.atan2(*(P[4] - c)[::-1])), math.degrees(math.atan2(*(P[3] - c)[::-1])))
    msp.add_line(P[4], P[5])
    doc.saveas(file)
    return spl


def svg_y(p):
    return f"{p[0]:.12g},{-p[1]:.12g}"


def reference_svg(file, n_bezier=4):
    """The reference tape as an SVG path: L, A (sweep 0: left), n cubic Béziers (C) for the
    clothoid, A (sweep 1: right), L; y negated since SVG's y axis points down."""
    bp = REF.breakpoints()
    P = place(REF.position(bp))
    d = [f"M {svg_y(P[0])}", f"L {svg_y(P[1])}", f"A {R1:.12g} {R1:.12g} 0 0 0 {svg_y(P[2])}"]
    s = np.linspace(bp[2], bp[3], n_bezier + 1)
    for a, b in zip(s[:-1], s[1:]):  # Hermite cubics: end points and tangents of the clothoid
        q0, q3 = place(REF.position(a)), place(REF.position(b))
        q1, q2 = q0 + (b - a) / 3 * tangent(a), q3 - (b - a) / 3 * tangent(b)
        d.append(f"C {svg_y(q1)} {svg_y(q2)} {svg_y(q3)}")
    d += [f"A {R2:.12g} {R2:.12g} 0 0 1 {svg_y(P[4])}", f"L {svg_y(P[5])}"]
    file.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="300mm" height="200mm" viewBox="0 -200 300 200">'
                    f'<g id="tape"><path d="{" ".join(d)}" fill="none" stroke="black"/></g>'
                    '<text x="0" y="0">ignored: outside the picked group</text></svg>')
    return s


def max_gap(path, ref, p):
    """Largest distance (mm) between two planar paths at the arc lengths p (clipped to path)."""
    return float(np.linalg.norm(path.position(np.minimum(p, path.total_length)) - ref.position(p), axis=1).max())


def path_csv(out_dir, name):
    return np.loadtxt(out_dir / f"{name}.path.csv", delimiter=",", skiprows=2, usecols=(0, 1, 2, 3))


def test_dxf_and_svg_tapes_map_like_the_yaml_tape(tmp_path):
    """The DXF and SVG tapes map onto the cylinder to the YAML tape's 3D path within 0.01 mm.

    The curved transition is only approximated in the files: the DXF SPLINE (11 points of the
    clothoid, cubic, exact end tangents) lies within 1e-6 mm of it (measured 3.6e-7 mm), the
    SVG's four Hermite cubic Béziers within 2e-5 mm (measured 6.8e-6 mm), so the YAML clothoid
    is the equivalent tape.  Lines and arcs are read exactly.  Measured 3D deviations from the
    YAML tape's path: DXF 9.3e-7 mm, SVG 6.4e-6 mm.
    """
    spl = reference_dxf(tmp_path / "t.dxf")
    bp = REF.breakpoints()
    assert curve_deviation(spl(np.linspace(0, LC, 2001)), bp[2], bp[3]) < 1e-6
    s = reference_svg(tmp_path / "t.svg")
    bez = []
    for a, b in zip(s[:-1], s[1:]):
        q0, q3 = place(REF.position(a)), place(REF.position(b))
        q1, q2 = q0 + (b - a) / 3 * tangent(a), q3 - (b - a) / 3 * tangent(b)
        u = np.linspace(0, 1, 501)[:, None]
        bez.append((1 - u) ** 3 * q0 + 3 * u * (1 - u) ** 2 * q1 + 3 * u**2 * (1 - u) * q2 + u**3 * q3)
    assert curve_deviation(np.vstack(bez), bp[2], bp[3]) < 2e-5

    tapes = {"yaml": write_tape(tmp_path, "yaml", {"segments": SEGMENTS}),
             "dxf": write_tape(tmp_path, "dxf", {"dxf": "t.dxf"}),
             "svg": write_tape(tmp_path, "svg", {"svg": "t.svg", "layer": "tape"})}
    rows = {}
    for name, f in tapes.items():
        run_map(f, out_dir=tmp_path / name)
        rows[name] = path_csv(tmp_path / name, name)
    ref = rows["yaml"]
    for name in ("dxf", "svg"):
        got = rows[name]
        assert got.shape == ref.shape
        assert np.abs(got[:-1, 0] - ref[:-1, 0]).max() == 0  # the same arc-length grid
        assert abs(got[-1, 0] - ref[-1, 0]) < 1e-4  # and nearly the same length
        assert np.linalg.norm(got[:, 1:] - ref[:, 1:], axis=1).max() < 0.01, name
    report = load_tape(tapes["dxf"]).path_report
    assert report["kind"] == "dxf" and report["entities"] == {"ARC": 1, "LINE": 1, "LWPOLYLINE": 1, "SPLINE": 1}
    assert report["elements"] == {"arc": 2, "curve": 1, "line": 2} and report["max_deviation_mm"] < 1e-4
    report = load_tape(tapes["svg"]).path_report
    assert report["kind"] == "svg" and report["elements"] == {"arc": 2, "curve": 4, "line": 2}


def test_lines_and_arcs_are_read_exactly(tmp_path):
    """Lengths and end headings of line/arc drawings against closed form, to 1e-9."""
    # DXF: line 25, a 200° left arc of radius 60 as a bulge (|b| > 1), line 15, a 45° right arc
    # as an ARC in a mirrored OCS (extrusion −z), line 10 drawn backwards.
    ref = planar_path_from_pieces([25, 60 * math.radians(200), 15, 80 * math.radians(45), 10],
                                  [0, 1 / 60, 0, -1 / 80, 0], [0, 1 / 60, 0, -1 / 80, 0])
    bp = ref.breakpoints()
    P, H = place(ref.position(bp)), ref.heading(bp) + ROT
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_lwpolyline([(*P[0], 0, 0, 0), (*P[1], 0, 0, math.tan(math.radians(200) / 4)), (*P[2], 0, 0, 0),
                        (*P[3], 0, 0, 0)], format="xyseb")
    c = P[3] + 80 * np.array([math.sin(H[3]), -math.cos(H[3])])
    mirror = np.array([-1.0, 1.0])  # OCS of extrusion (0, 0, −1): x is mirrored
    ang = [math.degrees(math.atan2(*((q - c) * mirror)[::-1])) for q in (P[3], P[4])]
    msp.add_arc(c * mirror, 80, ang[0], ang[1], dxfattribs={"extrusion": (0, 0, -1)})
    msp.add_line(P[5], P[4])
    doc.saveas(tmp_path / "la.dxf")
    path, frame, report = cutfile.path_from_file("dxf", tmp_path / "la.dxf", "la.dxf")
    assert path.n_pieces == 5 and np.all(path.k0 == path.k1)  # exactly lines and arcs
    assert path.total_length == pytest.approx(ref.total_length, abs=1e-9)
    assert path.heading(path.total_length) == pytest.approx(math.radians(200 - 45), abs=1e-9)
    assert np.abs(frame[0] - OFFSET).max() < 1e-9 and frame[1] == pytest.approx(ROT, abs=1e-12)
    assert np.abs(path.position(path.total_length) - ref.position(ref.total_length)).max() < 1e-9

    # SVG: H 25, a 90° left arc (sweep 0) to heading 90°, V up 15, relative 135° right arc
    # (sweep 1, large-arc 0) of radius 40, relative l 10; 1 user unit = 1 mm.
    r = 40.0
    end = np.array([25 + 60, 60 + 15])  # paper coordinates after the first arc and the line
    centre = end + r * np.array([1.0, 0.0])  # a right turn from heading 90° turns about +x
    arc_end = centre + r * np.array([math.cos(math.radians(45)), math.sin(math.radians(45))])  # 180° − 135°
    rel = arc_end - end
    head = math.radians(90 - 135)
    d = (f"M 0,0 H 25 A 60 60 0 0 0 85,-60 V {-end[1]} "
         f"a {r} {r} 0 0 1 {rel[0]:.15g},{-rel[1]:.15g} l {10 * math.cos(head):.15g},{-10 * math.sin(head):.15g}")
    (tmp_path / "la.svg").write_text(f'<svg xmlns="http://www.w3.org/2000/svg"><path d="{d}"/></svg>')
    path, frame, report = cutfile.path_from_file("svg", tmp_path / "la.svg", "la.svg")
    assert path.n_pieces == 5 and np.all(path.k0 == path.k1)
    assert path.total_length == pytest.approx(25 + 60 * math.pi / 2 + 15 + r * math.radians(135) + 10, abs=1e-9)
    assert path.heading(path.total_length) == pytest.approx(math.radians(90 - 135), abs=1e-9)
    assert np.allclose(path.k0, [0, 1 / 60, 0, -1 / r, 0], atol=1e-12, rtol=0)
    # units: cm per user unit scales every length; the layer picks the element by id.
    (tmp_path / "cm.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg">'
                                     f'<path id="a" d="{d}"/><path id="b" d="M 0,0 L 5,5"/></svg>')
    path_cm, _, _ = cutfile.path_from_file("svg", tmp_path / "cm.svg", "cm.svg", layer="a", units="cm")
    assert path_cm.total_length == pytest.approx(10 * path.total_length, abs=1e-8)
    # Without units: the root's width in mm over its viewBox defines the user unit (here 2 mm).
    (tmp_path / "vb.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg" width="600mm" height="400mm" '
                                     f'viewBox="0 0 300 200"><path d="{d}"/></svg>')
    path_vb, _, report = cutfile.path_from_file("svg", tmp_path / "vb.svg", "vb.svg")
    assert report["mm_per_unit"] == 2.0 and path_vb.total_length == pytest.approx(2 * path.total_length, abs=1e-9)


def test_svg_transforms_and_elliptical_arcs(tmp_path):
    """Nested group transforms, a rotated elliptical arc, Q and C, a circle under non-uniform
    scale: every element lies on the affine image (y flipped, 2.54 mm per user unit) of the
    untransformed path as svgpathtools evaluates it, within 1e-6 mm."""
    from svgpathtools import parse_path
    from svgpathtools.parser import parse_transform

    d = "M 0 0 L 20 0 A 10 6 20 0 1 35 12 Q 45 20 50 10 C 55 0 60 5 70 5 A 8 8 0 1 0 80 15"
    outer, inner = "translate(10,5) rotate(30)", "scale(2,1.5)"
    (tmp_path / "tf.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg">'
                                     f'<g transform="{outer}"><g transform="{inner}"><path d="{d}"/></g></g></svg>')
    elements, info = cutfile.read_svg(tmp_path / "tf.svg", "tf.svg", units=2.54)
    assert [e.kind for e in elements] == ["line"] + ["curve"] * 7  # ellipses: exact rational quadratics
    tf = parse_transform(outer) @ parse_transform(inner)
    raw = parse_path(d)
    z = np.array([seg.point(u) for seg in raw for u in np.linspace(0, 1, 50001)])  # ends included
    ref = (np.column_stack((z.real, z.imag, np.ones(len(z)))) @ tf.T)[:, :2] * [2.54, -2.54]
    for e in elements:
        assert polyline_distance(e.sample(0.5)[1], ref) < 1e-6, e.source


def test_chain_order_and_start(tmp_path):
    """Entities in any order and direction chain up; start: last runs the other way."""
    pts = place(REF.position(np.array([0.0, 30.0])))
    mid = place(np.array([40.0, 0.0]))
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    msp.add_line(pts[0], pts[1])  # first in the file: the path starts at its free end
    msp.add_line(place(np.array([60.0, 0.0])), mid)  # drawn backwards, out of order
    msp.add_line(mid, pts[1])  # drawn backwards
    doc.saveas(tmp_path / "lines.dxf")
    path, frame, _ = cutfile.path_from_file("dxf", tmp_path / "lines.dxf", "lines.dxf")
    assert path.total_length == pytest.approx(60.0, abs=1e-9) and path.n_pieces == 3
    assert np.abs(frame[0] - pts[0]).max() < 1e-9
    _, frame, _ = cutfile.path_from_file("dxf", tmp_path / "lines.dxf", "lines.dxf", start="last")
    assert np.abs(frame[0] - place(np.array([60.0, 0.0]))).max() < 1e-9
    assert frame[1] == pytest.approx(ROT - math.pi, abs=1e-9) or frame[1] == pytest.approx(ROT + math.pi, abs=1e-9)


@pytest.mark.parametrize("centre", ["arc", "mixed"])
def test_strip_outline_gives_centre_line_and_width(tmp_path, centre):
    """An outline written by write_outline_dxf (1 mm facets) gives back its centre line and width.

    Measured (centre line at equal arc length in the tape frame): arc 2e-7 mm, line–arc–
    clothoid–arc with its curvature steps 1.3e-3 mm; the width exactly (the rays from the
    vertices of one side meet the vertices of the other).  The CENTRE layer read as the path:
    1e-9 mm and 3.1e-4 mm.
    """
    ref = {"arc": planar_path_from_pieces([157.0], [0.01], [0.01]),
           "mixed": planar_path_from_pieces([40, 60, 50, 30], [0, 1 / 120, 1 / 120, -0.008],
                                            [0, 1 / 120, -0.008, -0.008])}[centre]
    outline = place(outline_polygon(ref, 20.0))
    write_outline_dxf(tmp_path / "cut.dxf", outline, place(ref.position(np.linspace(0, ref.total_length, 181))), "t")
    tape = load_tape(write_tape(tmp_path, "t", outline={"dxf": "cut.dxf", "layer": "CUT"}, width=None))
    assert tape.width_mm == pytest.approx(20.0, abs=0.01)
    p = np.linspace(0.0, ref.total_length, 2000)
    assert tape.path.total_length == pytest.approx(ref.total_length, abs=0.01)
    assert max_gap(tape.path, ref, p) < 0.01
    report = tape.path_report
    assert report["kind"] == "outline" and report["outline"]["entities"] == {"LWPOLYLINE": 1}
    # The outline is kept in the tape frame: the centre line's start at the origin.
    assert tape.outline_mm is not None and np.abs(tape.outline_mm[0] - [0, -10]).max() < 0.01
    # The same file, the centre-line layer as the path (a flattened curve, fitted like points:)
    # and the outline beside it: they agree in the drawing.
    both = load_tape(write_tape(tmp_path, "both", path={"dxf": "cut.dxf", "layer": "CENTRE"},
                                outline={"dxf": "cut.dxf", "layer": "CUT"}))
    assert both.path_report["flattened_curves"] == 1
    assert both.path_report["outline"]["centre_vs_path_mm"] < 0.01
    assert np.linalg.norm(both.path.position(p) - ref.position(p), axis=1).max() < 0.01
    # start: last reverses the derived centre line.
    rev = load_tape(write_tape(tmp_path, "rev", outline={"dxf": "cut.dxf", "layer": "CUT", "start": "last"},
                               width=None))
    # The same curve run backwards: the same length, its curvature mirrored and negated.
    assert rev.path.total_length == pytest.approx(tape.path.total_length, abs=1e-6)
    q = p[50:-50]
    assert np.abs(rev.path.curvature(rev.path.total_length - q) + tape.path.curvature(q)).max() < 1e-3


def test_rounded_and_slanted_ends(tmp_path):
    """Other end cuts: the centre line runs from end to end (for round ends, tip to tip)."""
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    msp = doc.modelspace()
    # A straight 100 mm stadium, semicircular ends as bulges of 1, placed anywhere.
    msp.add_lwpolyline([(*place([0, -10]), 0, 0, 0), (*place([100, -10]), 0, 0, 1), (*place([100, 10]), 0, 0, 0),
                        (*place([0, 10]), 0, 0, 1)], format="xyseb", close=True, dxfattribs={"layer": "ROUND"})
    # Ends slanted by 26.6°.
    msp.add_lwpolyline([tuple(place(q)) for q in ([0, -10], [100, -10], [110, 10], [10, 10])], close=True,
                       dxfattribs={"layer": "SLANTED"})
    doc.saveas(tmp_path / "ends.dxf")
    path, frame, width, _, report = cutfile.outline_from_file("dxf", tmp_path / "ends.dxf", "ends.dxf", layer="ROUND")
    # (To the tips the fitted midline is continued along its end curvature: 4e-6 mm short.)
    assert width == pytest.approx(20.0, abs=1e-6) and path.total_length == pytest.approx(120.0, abs=1e-4)
    assert np.abs(frame[0] - place([-10, 0])).max() < 1e-4 and np.abs(path.k0).max() < 1e-6
    path, frame, width, _, _ = cutfile.outline_from_file("dxf", tmp_path / "ends.dxf", "ends.dxf", layer="SLANTED")
    # (The least-squares midline's rounding follows the BLAS kernels: its length is 2.5e-6 mm
    # long with OpenBLAS's AVX2 kernels, below 1e-6 with its AVX-512 ones.)
    assert width == pytest.approx(20.0, abs=1e-6) and path.total_length == pytest.approx(100.0, abs=1e-5)
    assert np.abs(frame[0] - place([5, 0])).max() < 1e-6 and frame[1] == pytest.approx(ROT, abs=1e-6)


def test_outline_svg_roundtrip(tmp_path):
    """write_outline_svg: parses back (svgpathtools) to the outline within 1e-6 mm, y flipped;
    read as a tape outline it gives the same centre line as the DXF."""
    from svgpathtools import Document

    ref = planar_path_from_pieces([60, 80], [0, 0.01], [0, 0.01])
    outline = place(outline_polygon(ref, 25.0))
    centre = place(ref.position(np.linspace(0, ref.total_length, 50)))
    write_outline_svg(tmp_path / "cut.svg", outline, centre, "t")
    doc = Document(str(tmp_path / "cut.svg"))
    paths = {p.element.get("id"): p for p in doc.paths()}
    cut = paths["t-cut"]
    assert cut.isclosed()
    back = np.array([[seg.start.real, -seg.start.imag] for seg in cut])
    assert back.shape == outline.shape and np.abs(back - outline).max() < 1e-6
    line = np.array([[seg.start.real, -seg.start.imag] for seg in paths["t-centre"]] +
                    [[paths["t-centre"][-1].end.real, -paths["t-centre"][-1].end.imag]])
    assert np.abs(line - centre).max() < 1e-6
    root = doc.tree.getroot()
    assert root.get("width").endswith("mm") and len(root.get("viewBox").split()) == 4
    tape = load_tape(write_tape(tmp_path, "t", outline={"svg": "cut.svg", "layer": "CUT"}, width=25))
    p = np.linspace(0.0, ref.total_length, 1000)
    assert tape.width_mm == 25 and tape.path_report["outline"]["width_mm"] == pytest.approx(25.0, abs=0.01)
    assert max_gap(tape.path, ref, p) < 0.01


def _dxf(tmp_path, build, name="bad.dxf"):
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 4
    build(doc.modelspace())
    doc.saveas(tmp_path / name)
    return name


def _svg(tmp_path, body, name="bad.svg"):
    (tmp_path / name).write_text(f'<svg xmlns="http://www.w3.org/2000/svg">{body}</svg>')
    return name


def _lines(*pairs):
    def build(msp):
        for a, b in pairs:
            msp.add_line(a, b)
    return build


BAD = {
    "missing": (lambda d: "nowhere.dxf", "dxf", "no such file"),
    "not a dxf": (lambda d: (d / "bad.dxf").write_text("hello\n") and "bad.dxf", "dxf", "not a readable DXF"),
    "gap": (lambda d: _dxf(d, _lines(((0, 0), (50, 0)), ((51, 0), (100, 0)))), "dxf", "has a gap"),
    "branch": (lambda d: _dxf(d, _lines(((0, 0), (50, 0)), ((50, 0), (100, 0)), ((50, 0), (50, 40)))), "dxf",
               "branches at (50.000, 0.000)"),
    "zero length": (lambda d: _dxf(d, _lines(((0, 0), (50, 0)), ((50, 0), (50, 0)))), "dxf", "zero length"),
    "corner": (lambda d: _dxf(d, _lines(((0, 0), (50, 0)), ((50, 0), (50, 40)))), "dxf", "has a corner of 90.00°"),
    "no entities": (lambda d: _dxf(d, lambda msp: None), "dxf", "has no entities"),
    "no such layer": (lambda d: _dxf(d, _lines(((0, 0), (50, 0)))), "dxf", "no entities on layer 'CUT'"),
    "unsupported": (lambda d: _dxf(d, lambda msp: msp.add_circle((0, 0), 20)), "dxf",
                    "CIRCLE #1 (layer 0) is not supported"),
    "not svg": (lambda d: (d / "bad.svg").write_text("<svg") and "bad.svg", "svg", "not a readable SVG"),
    "svg rect": (lambda d: _svg(d, '<rect width="9" height="9"/>'), "svg", "<rect> #1 is not supported"),
    "svg bad d": (lambda d: _svg(d, '<path d="M 0 0 L x"/>'), "svg", "has invalid path data"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_path_files_exit_2(tmp_path, capsys, case):
    make, kind, fragment = BAD[case]
    name = make(tmp_path)
    spec = {kind: name, **({"layer": "CUT"} if case == "no such layer" else {})}
    tape = write_tape(tmp_path, "t", spec)
    out = tmp_path / "out"
    assert main(["map", str(tape), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "Traceback" not in err[0], err
    assert str(tmp_path / name) in err[0] and fragment in err[0], err[0]
    assert not out.exists() or not any(out.iterdir())


def _outline_dxf(tmp_path, polygon):
    def build(msp):
        msp.add_lwpolyline([tuple(q) for q in polygon], close=True)
    return _dxf(tmp_path, build, "cut.dxf")


@pytest.mark.parametrize("case", ["square", "open", "width", "tapered"])
def test_bad_outlines_exit_2(tmp_path, capsys, case):
    ref = planar_path_from_pieces([120.0], [0.005], [0.005])
    strip = outline_polygon(ref, 20.0)
    polygon, width, fragment = {
        "square": (np.array([[0, 0], [40, 0], [40, 40], [0, 40.0]]), None, "is not a strip"),
        "open": (strip, None, "is not a strip (it is not closed)"),
        "width": (strip, 20.5, "the outline is 20.000 mm wide but width is 20.5 mm"),
        # The sides spread apart by 0.02 mm per mm.
        "tapered": (strip + np.column_stack((np.zeros(len(strip)), 0.01 * strip[:, 0] * np.sign(strip[:, 1]))),
                    None, "is not a strip"),
    }[case]
    if case == "open":
        name = _dxf(tmp_path, lambda msp: msp.add_lwpolyline([tuple(q) for q in polygon]), "cut.dxf")
    else:
        name = _outline_dxf(tmp_path, polygon)
    tape = write_tape(tmp_path, "t", outline={"dxf": name}, width=width)
    out = tmp_path / "out"
    assert main(["map", str(tape), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert str(tmp_path / name) in err[0] and fragment in err[0], err[0]
    assert not out.exists() or not any(out.iterdir())


def test_tape_file_fields(tmp_path):
    """The new keys are validated like the others: named field, the tape file."""
    for path, fragment in [
            ({"dxf": "a.dxf", "svg": "a.svg"}, "path must have exactly one of segments, points, dxf, svg"),
            ({"segments": SEGMENTS, "layer": "x"}, "path.layer is only read with dxf or svg"),
            ({"svg": "a.svg", "units": "furlong"}, "path.units must be one of"),
            ({"dxf": "a.dxf", "start": "middle"}, "path.start must be first or last")]:
        with pytest.raises(Exception) as exc:
            load_tape(write_tape(tmp_path, "t", path))
        assert fragment in str(exc.value) and "t.yaml" in str(exc.value)
    with pytest.raises(Exception, match="width is missing"):
        load_tape(write_tape(tmp_path, "t", {"segments": SEGMENTS}, width=None))


# --------------------------------------------------------------------------- several chains, cusps (issue 13.7)

FOUR = ('<svg xmlns="http://www.w3.org/2000/svg" width="300mm" height="200mm" viewBox="0 0 300 200">'
        '<path d="M 10 10 L 110 10"/><path d="M 10 50 L 150 50"/>'
        '<path d="M 10 90 A 60 60 0 0 0 70 150"/><path d="M 200 20 L 200 180"/></svg>')


def _cut_tape(tmp_path, spec):
    return write_tape(tmp_path, "t", spec, width=10)


def test_several_unnamed_chains_say_how_to_pick(tmp_path):
    """4 chains without ids: the message lists them (where they start, in the drawing's coordinates,
    y down as in the SVG) and says chain: / near:, not only layer:."""
    (tmp_path / "four.svg").write_text(FOUR)
    with pytest.raises(Exception) as exc:
        load_tape(_cut_tape(tmp_path, {"svg": "four.svg"}))
    msg = str(exc.value)
    assert "has 4 separate chains: pick one with chain: N (1 … 4) or near: [x, y]" in msg, msg
    assert "1: 1 element from (10, 10) mm, y down, 100 mm" in msg
    assert "3: 1 element from (10, 90) mm, y down, 94.25 mm" in msg
    assert "or layer: (an element or group id)" in msg


@pytest.mark.parametrize("pick, length", [({"chain": 3}, 60 * math.pi / 2), ({"chain": 2}, 140.0),
                                          ({"near": [199, 100]}, 160.0), ({"near": [60, 12]}, 100.0)])
def test_chain_picked_by_number_or_point(tmp_path, pick, length):
    """The picked chain's length is the closed form (a quarter circle R 60, lines)."""
    (tmp_path / "four.svg").write_text(FOUR)
    tape = load_tape(_cut_tape(tmp_path, {"svg": "four.svg", **pick}))
    assert tape.path.total_length == pytest.approx(length, abs=1e-9)


def test_near_is_in_the_drawing_units(tmp_path):
    """A DXF in inches ($INSUNITS 1): near: is read in inches, like the drawing."""
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = 1
    doc.modelspace().add_line((0, 0), (4, 0))
    doc.modelspace().add_line((0, 2), (6, 2))
    doc.saveas(tmp_path / "two.dxf")
    assert load_tape(_cut_tape(tmp_path, {"dxf": "two.dxf", "near": [3, 1.9]})).path.total_length == \
        pytest.approx(6 * 25.4)
    assert load_tape(_cut_tape(tmp_path, {"dxf": "two.dxf", "chain": 1})).path.total_length == \
        pytest.approx(4 * 25.4)
    with pytest.raises(Exception, match=r"has 2 separate chains: .*1: 1 element from \(0, 0\) in, 101.6 mm"):
        load_tape(_cut_tape(tmp_path, {"dxf": "two.dxf"}))


@pytest.mark.parametrize("spec, fragment", [
    ({"chain": 7}, "has no chain 7: it has 4 (chain: 1 … 4)"),
    ({"chain": 0}, "path.chain must be a chain number 1, 2, … (got 0)"),
    ({"chain": "2"}, "path.chain must be a chain number"),
    ({"near": [1]}, "path.near must be a list of 2 numbers"),
    ({"chain": 1, "near": [0, 0]}, "path.near and chain both pick a chain; give one of them"),
])
def test_chain_fields_validated(tmp_path, spec, fragment):
    (tmp_path / "four.svg").write_text(FOUR)
    with pytest.raises(Exception) as exc:
        load_tape(_cut_tape(tmp_path, {"svg": "four.svg", **spec}))
    assert fragment in str(exc.value) and "t.yaml" in str(exc.value)


def test_chain_fields_only_with_a_cut_file(tmp_path):
    with pytest.raises(Exception, match="path.chain is only read with dxf or svg"):
        load_tape(_cut_tape(tmp_path, {"segments": SEGMENTS, "chain": 1}))


# The classic cubic cusp: P(½) = (50, 75) in SVG coordinates, speed 0 there; moving P2 by 1 makes
# it a near-cusp (a radius of about 0.2 mm next to (50.4, 75)).
CUSP, NEAR_CUSP = "M 0 0 C 100 100 0 100 100 0", "M 0 0 C 100 100 1 100 100 0"


def _sharpest_point(d):
    """Where a cubic Bézier "M x0 y0 C x1 y1 x2 y2 x3 y3" is curved most (SVG coordinates), by
    dense sampling of its closed-form derivatives (10⁶ parameters)."""
    P = np.array(d.replace("M", "").replace("C", "").split(), float).reshape(4, 2)
    t = np.linspace(0, 1, 1_000_001)[:, None]
    d1 = 3 * ((1 - t) ** 2 * (P[1] - P[0]) + 2 * (1 - t) * t * (P[2] - P[1]) + t**2 * (P[3] - P[2]))
    d2 = 6 * ((1 - t) * (P[2] - 2 * P[1] + P[0]) + t * (P[3] - 2 * P[2] + P[1]))
    speed = np.linalg.norm(d1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):  # the exact cusp: speed 0, curvature inf
        kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
    k = int(np.argmax(np.where(np.isnan(kappa), np.inf, kappa)))
    tt = t[k, 0]
    return ((1 - tt) ** 3 * P[0] + 3 * (1 - tt) ** 2 * tt * P[1] + 3 * (1 - tt) * tt**2 * P[2] + tt**3 * P[3])


@pytest.mark.parametrize("d, units", [(CUSP, None), (NEAR_CUSP, None), (NEAR_CUSP, "mm"), (NEAR_CUSP, "cm")])
def test_cusp_named_at_its_place_in_the_drawing(tmp_path, d, units):
    """Named as a cusp, at its place in the drawing's own coordinates and unit (SVG user units,
    y down; within the 0.5 mm sampling of the curve), never "is the drawing in mm?"."""
    import re

    (tmp_path / "c.svg").write_text(f'<svg xmlns="http://www.w3.org/2000/svg"><path d="{d}"/></svg>')
    with pytest.raises(Exception) as exc:
        load_tape(_cut_tape(tmp_path, {"svg": "c.svg", **({"units": units} if units else {})}))
    msg = str(exc.value)
    unit = units or "mm"
    m = re.search(rf"has a cusp at \(([-\d.]+), ([-\d.]+)\) {unit}, y down in the drawing", msg)
    assert m, msg
    scale = cutfile.UNIT_NAMES_MM[unit]
    assert np.linalg.norm(np.array([float(m[1]), float(m[2])]) - _sharpest_point(d)) <= 0.5 / scale + 1e-3
    assert "is the drawing in mm" not in msg
    if d == CUSP and units is None:
        assert "(50, 75) mm, y down" in msg and "its speed vanishes there" in msg


def test_tight_arc_with_units_given_does_not_ask_for_units(tmp_path):
    """A whole arc of radius 0.5 (a too-small drawing): without units: the question; with it, not."""
    (tmp_path / "a.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"><path d="M 0 0 A 0.5 0.5 0 0 0 1 0"/></svg>')
    with pytest.raises(Exception, match=r"is the drawing in mm\? \(give units:\)"):
        load_tape(_cut_tape(tmp_path, {"svg": "a.svg"}))
    with pytest.raises(Exception) as exc:
        load_tape(_cut_tape(tmp_path, {"svg": "a.svg", "units": "mm"}))
    assert "turns with a radius of 0.5 mm at (0, 0) mm, y down in the drawing (units: mm), below 1 mm" in \
        str(exc.value) and "give units" not in str(exc.value)

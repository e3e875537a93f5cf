"""Write small, deterministic ISO-10303-21 (AP214) STEP files of simple solids.

The test suite imports :func:`box_step`, :func:`cylinder_step` and :func:`revolution_step`
and writes the files it needs into a temporary directory; run this file to write samples::

    python tests/data/make_step.py OUTDIR

Geometry is given in mm and written in the declared length unit (``"mm"``,
``"m"`` or ``"in"``): an axis-aligned box as six PLANE faces bounded by LINE
edges, a cylinder as a CYLINDRICAL_SURFACE face (one seam LINE, two CIRCLE
edges) closed by two PLANE caps, and any solid of revolution about z whose profile
is made of lines and circular arcs (:func:`revolution_step`: cylinders, cones, spheres,
tori and planes, meeting at creases or tangentially).  Faces point outward and every
edge is used once in each direction, so OpenCASCADE tessellates a closed solid.

:func:`panel_step` writes a free-form part with OpenCASCADE itself (its Python bindings, OCP):
a slab whose top is one B-spline surface through a grid of points (a crowned saddle),
polynomial or rational, its sides extrusions of the top's edges, its bottom the top moved down.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

#: Length of one declared unit in mm.
UNIT_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4}


def _num(x: float) -> str:
    """A STEP REAL: always with a decimal point, shortest exact repr."""
    s = repr(float(x))
    if "e" in s or "E" in s:
        mant, exp = s.lower().split("e")
        if "." not in mant:
            mant += "."
        return f"{mant}E{int(exp)}"
    return s if "." in s else s + "."


class _Writer:
    def __init__(self):
        self.lines: list[str] = []

    def add(self, text: str) -> str:
        ref = f"#{len(self.lines) + 1}"
        self.lines.append(f"{ref}={text};")
        return ref

    def point(self, p) -> str:
        return self.add(f"CARTESIAN_POINT('',({','.join(_num(c) for c in p)}))")

    def direction(self, d) -> str:
        return self.add(f"DIRECTION('',({','.join(_num(c) for c in d)}))")

    def axis2(self, origin, z, x) -> str:
        return self.add(f"AXIS2_PLACEMENT_3D('',{self.point(origin)},{self.direction(z)},{self.direction(x)})")

    def line(self, p, q) -> str:
        d = [b - a for a, b in zip(p, q)]
        length = sum(c * c for c in d) ** 0.5
        vec = self.add(f"VECTOR('',{self.direction([c / length for c in d])},{_num(length)})")
        return self.add(f"LINE('',{self.point(p)},{vec})")

    def edge(self, v0: str, v1: str, curve: str) -> str:
        return self.add(f"EDGE_CURVE('',{v0},{v1},{curve},.T.)")

    def face(self, surface: str, loop: list[tuple[str, bool]], same_sense: bool = True) -> str:
        oes = [self.add(f"ORIENTED_EDGE('',*,*,{e},{'.T.' if fwd else '.F.'})") for e, fwd in loop]
        el = self.add(f"EDGE_LOOP('',({','.join(oes)}))")
        bound = self.add(f"FACE_OUTER_BOUND('',{el},.T.)")
        return self.add(f"ADVANCED_FACE('',({bound}),{surface},{'.T.' if same_sense else '.F.'})")


def _document(name: str, unit: str, build) -> str:
    """The whole STEP text; ``build(writer, s)`` adds the faces (s = mm → file units)."""
    if unit not in UNIT_MM:
        raise ValueError(f"unit must be one of {', '.join(UNIT_MM)}")
    w = _Writer()
    app = w.add("APPLICATION_CONTEXT('automotive design')")
    w.add(f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,{app})")
    pctx = w.add(f"PRODUCT_CONTEXT('',{app},'mechanical')")
    prod = w.add(f"PRODUCT('{name}','{name}','',({pctx}))")
    w.add(f"PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,({prod}))")
    pdf = w.add(f"PRODUCT_DEFINITION_FORMATION('','',{prod})")
    pdctx = w.add(f"PRODUCT_DEFINITION_CONTEXT('part definition',{app},'design')")
    pd = w.add(f"PRODUCT_DEFINITION('design','',{pdf},{pdctx})")
    pds = w.add(f"PRODUCT_DEFINITION_SHAPE('','',{pd})")
    # Units: the length unit is what this file is about.
    if unit == "mm":
        lu = w.add("(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT(.MILLI.,.METRE.))")
    elif unit == "m":
        lu = w.add("(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT($,.METRE.))")
    else:
        mm = w.add("(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT(.MILLI.,.METRE.))")
        lmwu = w.add(f"LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),{mm})")
        dim = w.add("DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.)")
        lu = w.add(f"(CONVERSION_BASED_UNIT('INCH',{lmwu})LENGTH_UNIT()NAMED_UNIT({dim}))")
    au = w.add("(NAMED_UNIT(*)PLANE_ANGLE_UNIT()SI_UNIT($,.RADIAN.))")
    su = w.add("(NAMED_UNIT(*)SI_UNIT($,.STERADIAN.)SOLID_ANGLE_UNIT())")
    unc = w.add(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE({_num(1e-7 / UNIT_MM[unit])}),{lu},"
                "'distance_accuracy_value','confusion accuracy')")
    ctx = w.add(f"(GEOMETRIC_REPRESENTATION_CONTEXT(3)GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT(({unc}))"
                f"GLOBAL_UNIT_ASSIGNED_CONTEXT(({lu},{au},{su}))REPRESENTATION_CONTEXT('',''))")
    s = 1.0 / UNIT_MM[unit]
    faces = build(w, s)
    shell = w.add(f"CLOSED_SHELL('',({','.join(faces)}))")
    solid = w.add(f"MANIFOLD_SOLID_BREP('{name}',{shell})")
    origin = w.axis2((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    rep = w.add(f"ADVANCED_BREP_SHAPE_REPRESENTATION('',({solid},{origin}),{ctx})")
    w.add(f"SHAPE_DEFINITION_REPRESENTATION({pds},{rep})")
    header = [
        "ISO-10303-21;",
        "HEADER;",
        f"FILE_DESCRIPTION(('tapeplan test part {name}'),'2;1');",
        f"FILE_NAME('{name}.step','2000-01-01T00:00:00',(''),(''),'tapeplan make_step','tapeplan','');",
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));",
        "ENDSEC;",
        "DATA;",
    ]
    return "\n".join(header + w.lines + ["ENDSEC;", "END-ISO-10303-21;", ""])


def box_step(size=(100.0, 60.0, 40.0), origin=(0.0, 0.0, 0.0), unit: str = "mm", name: str = "box") -> str:
    """STEP text of the axis-aligned box ``origin`` .. ``origin + size`` (mm), written in ``unit``."""

    def build(w: _Writer, s: float):
        lo = [o * s for o in origin]
        hi = [(o + d) * s for o, d in zip(origin, size)]
        corners = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
        vp = [w.add(f"VERTEX_POINT('',{w.point(c)})") for c in corners]
        # Corner i has bits (x, y, z) = (i & 1, i & 2, i & 4).  Each face: outward
        # axis, its corners counter-clockwise seen from outside.
        quads = [
            ((0, 0, -1), (0, 2, 3, 1)), ((0, 0, 1), (4, 5, 7, 6)),
            ((0, -1, 0), (0, 1, 5, 4)), ((0, 1, 0), (2, 6, 7, 3)),
            ((-1, 0, 0), (0, 4, 6, 2)), ((1, 0, 0), (1, 3, 7, 5)),
        ]
        edges: dict[tuple[int, int], str] = {}
        faces = []
        for normal, quad in quads:
            loop = []
            for a, b in zip(quad, quad[1:] + quad[:1]):
                key = (min(a, b), max(a, b))
                if key not in edges:
                    edges[key] = w.edge(vp[key[0]], vp[key[1]], w.line(corners[key[0]], corners[key[1]]))
                loop.append((edges[key], a < b))
            p0 = corners[quad[0]]
            xdir = [q - p for p, q in zip(p0, corners[quad[1]])]
            n = sum(c * c for c in xdir) ** 0.5
            plane = w.add(f"PLANE('',{w.axis2(p0, normal, [c / n for c in xdir])})")
            faces.append(w.face(plane, loop))
        return faces

    return _document(name, unit, build)


def cylinder_step(radius: float = 30.0, height: float = 80.0, unit: str = "mm", name: str = "cylinder") -> str:
    """STEP text of the solid cylinder x² + y² ≤ radius², 0 ≤ z ≤ height (mm), written in ``unit``."""

    def build(w: _Writer, s: float):
        r, h = radius * s, height * s
        p0, p1 = (r, 0.0, 0.0), (r, 0.0, h)
        v0 = w.add(f"VERTEX_POINT('',{w.point(p0)})")
        v1 = w.add(f"VERTEX_POINT('',{w.point(p1)})")
        c0 = w.edge(v0, v0, w.add(f"CIRCLE('',{w.axis2((0.0, 0.0, 0.0), (0, 0, 1), (1, 0, 0))},{_num(r)})"))
        c1 = w.edge(v1, v1, w.add(f"CIRCLE('',{w.axis2((0.0, 0.0, h), (0, 0, 1), (1, 0, 0))},{_num(r)})"))
        seam = w.edge(v0, v1, w.line(p0, p1))
        side = w.add(f"CYLINDRICAL_SURFACE('',{w.axis2((0.0, 0.0, 0.0), (0, 0, 1), (1, 0, 0))},{_num(r)})")
        bottom = w.add(f"PLANE('',{w.axis2((0.0, 0.0, 0.0), (0, 0, -1), (1, 0, 0))})")
        top = w.add(f"PLANE('',{w.axis2((0.0, 0.0, h), (0, 0, 1), (1, 0, 0))})")
        # Side face, counter-clockwise in (angle, height): bottom circle forward, up
        # the seam, top circle backward, down the seam.
        return [
            w.face(side, [(c0, True), (seam, True), (c1, False), (seam, False)]),
            w.face(bottom, [(c0, False)]),
            w.face(top, [(c1, True)]),
        ]

    return _document(name, unit, build)


def revolution_step(profile, unit: str = "mm", name: str = "revolved") -> str:
    """STEP text of the solid swept by a closed profile in the (r, z) half-plane about the z axis (mm).

    ``profile``: the corners (r, z) counter-clockwise in the (r, z) plane (r to the right, z up),
    each followed by how the profile goes on to the next corner: ``None`` for a straight line or
    the centre (r, z) of a circular arc (the shorter one, counter-clockwise about its centre where
    the solid bulges out, clockwise where it is hollow).  Lines along the axis (r = 0 at both
    ends) are left out; no other line or arc may touch the axis (no apex or pole).  Each segment
    becomes a face: a horizontal line a PLANE (a disc or an annulus), a vertical one a
    CYLINDRICAL_SURFACE, a slanted one a CONICAL_SURFACE, an arc centred on the axis a
    SPHERICAL_SURFACE and one off it a TOROIDAL_SURFACE, each closed by a seam in the plane y = 0.
    """
    corners = [(float(r), float(z)) for (r, z), _ in profile]
    centres = [None if c is None else (float(c[0]), float(c[1])) for _, c in profile]
    n = len(corners)

    def build(w: _Writer, s: float):
        vertex, circle = {}, {}
        for i, (r, z) in enumerate(corners):
            if r > 0:
                p = (r * s, 0.0, z * s)
                vertex[i] = w.add(f"VERTEX_POINT('',{w.point(p)})")
                curve = w.add(f"CIRCLE('',{w.axis2((0.0, 0.0, z * s), (0, 0, 1), (1, 0, 0))},{_num(r * s)})")
                circle[i] = w.edge(vertex[i], vertex[i], curve)
        faces = []
        for i in range(n):
            j = (i + 1) % n
            (r0, z0), (r1, z1), c = corners[i], corners[j], centres[i]
            if r0 == 0 and r1 == 0:
                continue  # on the axis
            dr, dz = r1 - r0, z1 - z0
            if c is None and dz == 0:
                # A disc or an annulus: the outward normal is (dz, -dr) in (r, z), here ∓z.
                plane = w.add(f"PLANE('',{w.axis2((0.0, 0.0, z0 * s), (0, 0, -1 if dr > 0 else 1), (1, 0, 0))})")
                loops = ([(circle[i], True)] if r0 > 0 else []), ([(circle[j], False)] if r1 > 0 else [])
                faces.append(_planar_face(w, plane, [loop for loop in loops if loop]))
                continue
            if r0 == 0 or r1 == 0:
                raise ValueError("only a horizontal line may reach the axis (no apex, no pole)")
            if c is None:
                seam_curve = w.line((r0 * s, 0.0, z0 * s), (r1 * s, 0.0, z1 * s))
                if dr == 0:
                    surface = w.add(f"CYLINDRICAL_SURFACE('',{w.axis2((0.0, 0.0, 0.0), (0, 0, 1), (1, 0, 0))},"
                                    f"{_num(r0 * s)})")
                else:
                    # The radius grows along the placement's axis from r0 at the placement.
                    up = 1 if (dr > 0) == (dz > 0) else -1
                    semi = math.atan2(abs(dr), abs(dz))
                    surface = w.add(f"CONICAL_SURFACE('',{w.axis2((0.0, 0.0, z0 * s), (0, 0, up), (1, 0, 0))},"
                                    f"{_num(r0 * s)},{_num(semi)})")
                # The natural normal points away from the axis; outward is (dz, -dr).
                same = dz > 0
            else:
                rc, zc = c
                radius = math.hypot(r0 - rc, z0 - zc)
                ccw = (r0 - rc) * (z1 - zc) - (z0 - zc) * (r1 - rc) > 0
                # In the plane y = 0, (r, z) = (x, z): counter-clockwise there is about -y.
                ref = ((r0 - rc) / radius, 0.0, (z0 - zc) / radius)
                arc = w.add(f"CIRCLE('',{w.axis2((rc * s, 0.0, zc * s), (0, -1 if ccw else 1, 0), ref)},"
                            f"{_num(radius * s)})")
                seam_curve = arc
                placement = w.axis2((0.0, 0.0, zc * s), (0, 0, 1), (1, 0, 0))
                if rc == 0:
                    surface = w.add(f"SPHERICAL_SURFACE('',{placement},{_num(radius * s)})")
                else:
                    surface = w.add(f"TOROIDAL_SURFACE('',{placement},{_num(rc * s)},{_num(radius * s)})")
                # The natural normal points away from the centre: outward where the solid bulges.
                same = ccw
            seam = w.edge(vertex[i], vertex[j], seam_curve)
            faces.append(w.face(surface, [(circle[i], True), (seam, True), (circle[j], False), (seam, False)],
                                same_sense=same))
        return faces

    return _document(name, unit, build)


def _planar_face(w: _Writer, plane: str, loops: list) -> str:
    """An ADVANCED_FACE on ``plane`` bounded by one or two edge loops (an annulus: the outer first)."""
    bounds = []
    for k, loop in enumerate(loops):
        oes = [w.add(f"ORIENTED_EDGE('',*,*,{e},{'.T.' if fwd else '.F.'})") for e, fwd in loop]
        el = w.add(f"EDGE_LOOP('',({','.join(oes)}))")
        bounds.append(w.add(f"{'FACE_OUTER_BOUND' if k == 0 else 'FACE_BOUND'}('',{el},.T.)"))
    return w.add(f"ADVANCED_FACE('',({','.join(bounds)}),{plane},.T.)")


def panel_height(x, y, size=(80.0, 60.0), crown=6.0, saddle=3.0):
    """The panel's top z over (x, y) (mm): a crown falling off along x and a saddle twist."""
    a, b = size[0] / 2.0, size[1] / 2.0
    return crown * (1.0 - (x / a) ** 2) * (1.0 - 0.3 * (y / b) ** 2) + saddle * (x / a) * (y / b)


def panel_step(path, size=(80.0, 60.0), crown=6.0, saddle=3.0, thickness=20.0, rational=False, grid=(7, 5)) -> None:
    """Write a free-form STEP part with OpenCASCADE (needs OCP): a slab centred on the origin,
    ``size`` (mm) in x and y, whose top is the bicubic B-spline surface through ``grid`` points of
    :func:`panel_height` (GeomAPI_PointsToBSplineSurface), made rational where ``rational`` (the
    weights of the interior poles set off 1: a NURBS surface that is no longer the
    interpolating one), extruded down by ``thickness`` (BRepPrimAPI_MakePrism: the sides are
    extrusions of the top's B-spline edges).  The declared unit is mm."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.GeomAPI import GeomAPI_PointsToBSplineSurface
    from OCP.gp import gp_Pnt, gp_Vec
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.OCP.collections import Array2_gp_Pnt
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    nx, ny = grid
    points = Array2_gp_Pnt(1, nx, 1, ny)
    for i in range(nx):
        for j in range(ny):
            x = size[0] * (i / (nx - 1) - 0.5)
            y = size[1] * (j / (ny - 1) - 0.5)
            points.SetValue(i + 1, j + 1, gp_Pnt(x, y, panel_height(x, y, size, crown, saddle)))
    surface = GeomAPI_PointsToBSplineSurface(points, 3, 3).Surface()
    if rational:
        for i in range(2, surface.NbUPoles()):
            for j in range(2, surface.NbVPoles()):
                surface.SetWeight(i, j, 1.0 + 0.4 * math.sin(1.3 * i + 0.7 * j))
    u0, u1, v0, v1 = surface.Bounds()
    face = BRepBuilderAPI_MakeFace(surface, u0, u1, v0, v1, 1e-7).Face()
    solid = BRepPrimAPI_MakePrism(face, gp_Vec(0.0, 0.0, -thickness)).Shape()
    Interface_Static.SetCVal_s("write.step.unit", "MM")
    writer = STEPControl_Writer()
    # OpenCASCADE reports the transfer on the process's C stdout: not among a script's output.
    sys.stdout.flush()
    saved, null = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        writer.Transfer(solid, STEPControl_AsIs)
        status = writer.Write(str(path))
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)
    if status != IFSelect_RetDone:
        raise RuntimeError(f"OpenCASCADE could not write {path}")


def main(argv=None) -> None:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else ".")
    out.mkdir(parents=True, exist_ok=True)
    for unit in UNIT_MM:
        (out / f"box_{unit}.step").write_text(box_step(unit=unit))
        (out / f"cylinder_{unit}.step").write_text(cylinder_step(unit=unit))


if __name__ == "__main__":
    main()

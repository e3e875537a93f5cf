"""A STEP part's free-form surfaces read once as rational B-splines (OpenCASCADE's bindings, OCP).

cascadio tessellates a STEP part and reports each analytic face's surface; a face that is not
analytic (a B-spline, Bezier, an extrusion or a revolution of a curve, ...) is read here with
OpenCASCADE's Python bindings (the optional ``cadquery-ocp-novtk`` or ``cadquery-ocp``
package): its surface, placed by the face's location, in OpenCASCADE's working unit mm (the
file's declared length unit converted as cascadio does), converted to a B-spline exactly where
it is not one (GeomConvert; an infinite extrusion first cut to the face's parameter range,
widened a little), and kept as poles, weights and knots (:class:`FreeformSurface`).  Faces are
listed in the order of ``TopExp_Explorer`` over the file's shape, which is the order cascadio
numbers them in; the design model checks each against the triangles cascadio made of it
(:func:`tapeplan.geometry.design_surface.build_design_geometry`).  Offset surfaces and anything
else GeomConvert cannot convert exactly are None (the design model's fallback).

Units: mm.
"""

from __future__ import annotations

import numpy as np

from tapeplan.geometry.brep import FreeformSurface

#: An extrusion's infinite direction is cut to the face's range widened by this fraction of it.
WIDEN = 0.25


def ocp_available() -> bool:
    """Whether OpenCASCADE's Python bindings can be imported."""
    try:
        from OCP.Geom import Geom_BSplineSurface
    except ImportError:
        return False
    return Geom_BSplineSurface is not None


def bspline_data(surface, source: str = "bspline") -> FreeformSurface:
    """The poles (mm), weights and knots of an OCP ``Geom_BSplineSurface`` (periodic directions
    made not periodic on a copy: one period of knots, the period kept)."""
    from OCP.Geom import Geom_BSplineSurface

    period_u = surface.UPeriod() if surface.IsUPeriodic() else 0.0
    period_v = surface.VPeriod() if surface.IsVPeriodic() else 0.0
    if period_u or period_v:
        surface = Geom_BSplineSurface(surface)  # a copy: the file's surface stays as it is
        if period_u:
            surface.SetUNotPeriodic()
        if period_v:
            surface.SetVNotPeriodic()
    nu, nv = surface.NbUPoles(), surface.NbVPoles()
    poles = np.empty((nu, nv, 3))
    weights = np.ones((nu, nv))
    rational = surface.IsURational() or surface.IsVRational()
    for i in range(nu):
        for j in range(nv):
            p = surface.Pole(i + 1, j + 1)
            poles[i, j] = p.X(), p.Y(), p.Z()
            if rational:
                weights[i, j] = surface.Weight(i + 1, j + 1)

    def flat_knots(count, knot, mult):
        return np.repeat([knot(k) for k in range(1, count + 1)], [mult(k) for k in range(1, count + 1)])

    ku = flat_knots(surface.NbUKnots(), surface.UKnot, surface.UMultiplicity)
    kv = flat_knots(surface.NbVKnots(), surface.VKnot, surface.VMultiplicity)
    return FreeformSurface(int(surface.UDegree()), int(surface.VDegree()), ku.astype(float), kv.astype(float),
                           poles, weights, float(period_u), float(period_v), source)


def _face_bspline(face):
    """The B-spline of one OCP face's surface (placed), or None where it is not exact."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepTools import BRepTools
    from OCP.Geom import Geom_BSplineSurface, Geom_OffsetSurface, Geom_RectangularTrimmedSurface
    from OCP.GeomConvert import GeomConvert

    surface = BRep_Tool.Surface_s(face)
    base = surface
    while isinstance(base, Geom_RectangularTrimmedSurface):
        base = base.BasisSurface()
    if isinstance(base, Geom_BSplineSurface):
        return bspline_data(base)
    if isinstance(base, Geom_OffsetSurface):
        return None  # GeomConvert only approximates an offset surface
    kind = type(base).__name__.removeprefix("Geom_")
    u0, u1, v0, v1 = BRepTools.UVBounds_s(face)
    su0, su1, sv0, sv1 = base.Bounds()
    wu, wv = WIDEN * (u1 - u0), WIDEN * (v1 - v0)
    lo_u, hi_u = max(u0 - wu, su0), min(u1 + wu, su1)
    lo_v, hi_v = max(v0 - wv, sv0), min(v1 + wv, sv1)
    if base.IsUPeriodic():
        lo_u, hi_u = su0, su1
    if base.IsVPeriodic():
        lo_v, hi_v = sv0, sv1
    try:
        converted = GeomConvert.SurfaceToBSplineSurface_s(
            Geom_RectangularTrimmedSurface(base, lo_u, hi_u, lo_v, hi_v))
    except Exception:  # OCP raises Standard_Failure subclasses for what it cannot convert
        return None
    return bspline_data(converted, kind)


def read_freeform_surfaces(step_path: str, analytic: list[bool]) -> tuple:
    """One entry per B-rep face of the STEP file (TopExp_Explorer order): the face's
    :class:`FreeformSurface` where ``analytic`` (as cascadio reported, one per face) is False,
    else None.  Empty if OCP is not installed, the file does not read or its face count is not
    cascadio's (then the faces cannot be matched and the design model keeps its fallback)."""
    if not ocp_available():
        return ()
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    reader = STEPControl_Reader()
    if reader.ReadFile(step_path) != IFSelect_RetDone:
        return ()
    reader.TransferRoots()
    shape = reader.OneShape()
    faces = []
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    while explorer.More():
        faces.append(TopoDS.Face(explorer.Current()))
        explorer.Next()
    if len(faces) != len(analytic):
        return ()
    return tuple(None if known else _face_bspline(face) for face, known in zip(faces, analytic))

"""An independent reference for tapes on free-form STEP faces: OpenCASCADE's own surface.

Nothing of tapeplan's evaluation is used: the STEP file is read with OpenCASCADE's bindings
(OCP), a point is projected on a face's surface with ``GeomAPI_ProjectPointOnSurf`` and the
surface's normal and second fundamental form come from its ``D2``.  :func:`reference_trace`
integrates eq. (14), π″ = κg σ_n × π′ + κn(π′) σ_n, on that surface with scipy's DOP853 at
tolerance 1e-12 from a given start: the path the design model should follow.

Units: mm.
"""

from __future__ import annotations

import numpy as np


def step_faces(path):
    """The faces of a STEP file (TopExp_Explorer order), as OCP ``TopoDS_Face``."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.Interface import Interface_Static
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    reader = STEPControl_Reader()
    assert reader.ReadFile(str(path)) == IFSelect_RetDone
    reader.TransferRoots()
    out, explorer = [], TopExp_Explorer(reader.OneShape(), TopAbs_FACE)
    while explorer.More():
        out.append(TopoDS.Face(explorer.Current()))
        explorer.Next()
    return out


class OccSurface:
    """One face's surface as OpenCASCADE evaluates it."""

    def __init__(self, face):
        from OCP.BRep import BRep_Tool

        from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf

        self.surface = BRep_Tool.Surface_s(face)
        # Initialised once (its sampling of the surface is most of a projection's cost).
        self.projector = GeomAPI_ProjectPointOnSurf()
        self.projector.Init(self.surface, *self.surface.Bounds())

    def project(self, x):
        """(closest point, distance, (u, v)) of x on the surface (GeomAPI_ProjectPointOnSurf)."""
        from OCP.gp import gp_Pnt

        proj = self.projector
        proj.Perform(gp_Pnt(*map(float, x)))
        q = proj.NearestPoint()
        return np.array([q.X(), q.Y(), q.Z()]), float(proj.LowerDistance()), proj.LowerDistanceParameters()

    def d2(self, u, v):
        """σ, σ_u, σ_v, σ_uu, σ_vv, σ_uv at (u, v) (rows)."""
        from OCP.gp import gp_Pnt, gp_Vec

        p, vecs = gp_Pnt(), [gp_Vec() for _ in range(5)]
        self.surface.D2(u, v, p, *vecs)
        return np.array([[p.X(), p.Y(), p.Z()]] + [[w.X(), w.Y(), w.Z()] for w in vecs])

    def frame(self, x):
        """(closest point, unit normal σ_u × σ_v, II as a function of a tangent) at x."""
        q, _, (u, v) = self.project(x)
        d = self.d2(u, v)
        su, sv, suu, svv, suv = d[1], d[2], d[3], d[4], d[5]
        n = np.cross(su, sv)
        n /= np.linalg.norm(n)
        g = np.array([[su @ su, su @ sv], [su @ sv, sv @ sv]])
        h = np.array([[n @ suu, n @ suv], [n @ suv, n @ svv]])

        def second_form(t):
            duv = np.linalg.solve(g, np.array([t @ su, t @ sv]))
            return float(duv @ h @ duv)

        return q, n, second_form


def reference_trace(surface: OccSurface, path, x0, t0, side_normal, p):
    """Eq. (14) integrated on ``surface`` from x0 along the unit tangent t0; the tape side is
    the one of ``side_normal`` (a normal near x0); points at the arc lengths p (mm)."""
    from scipy.integrate import solve_ivp

    _, n0, _ = surface.frame(x0)
    sign = 1.0 if n0 @ side_normal >= 0 else -1.0

    def rhs(s, y):
        x, t = y[:3], y[3:]
        _, n, second_form = surface.frame(x)
        n = sign * n
        kappa = float(path.curvature(s))
        return np.concatenate((t, kappa * np.cross(n, t) + sign * second_form(t) * n))

    # κg jumps at the path's breakpoints: integrate piece by piece.
    breaks = np.unique(np.concatenate(([0.0], path.breakpoints(), [float(p[-1])])))
    breaks = breaks[breaks <= p[-1]]
    y = np.concatenate((np.asarray(x0, float), np.asarray(t0, float)))
    out = np.empty((len(p), 3))
    for a, b in zip(breaks[:-1], breaks[1:]):
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
        inside = (p >= a) & (p <= b)
        out[inside] = sol.sol(p[inside]).T[:, :3]
        y = sol.y[:, -1]
    return out

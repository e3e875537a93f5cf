"""What a STEP part's mesh knows of its design surface: the B-rep face of every triangle.

OpenCASCADE tessellates each B-rep face on its own; the tessellator (cascadio, read in
:mod:`tapeplan.formats.mesh_file`) reports which face each triangle belongs to, the face's
surface where it is analytic (plane, cylinder, cone, sphere, torus) and the exact surface
normal at every node of the face.  A free-form face's surface is read once as a rational
B-spline (:class:`FreeformSurface`, :mod:`tapeplan.formats.step_surfaces`, where OpenCASCADE's
Python bindings are installed).  :class:`BrepFaces` carries that along with the mesh
(:class:`tapeplan.geometry.mesh.SurfaceMesh.brep`), kept per triangle through the mesh
repairs; the design surface model (:mod:`tapeplan.geometry.design_surface`) maps tapes on it.

Units: mm, rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The analytic surface kinds a B-rep face may have here.
PRIMITIVE_KINDS = ("plane", "cylinder", "cone", "sphere", "torus")


@dataclass(frozen=True)
class Primitive:
    """An analytic surface of a B-rep face, in mm (its natural normal as below, not the part's side).

    kind: one of PRIMITIVE_KINDS.
    origin: (3,) plane: a point on it; cylinder: a point on its axis; cone: its apex;
        sphere, torus: the centre.
    axis: (3,) unit; plane: its normal; cylinder, torus: the axis; cone: from the apex into
        the cone; sphere: unused.
    radius: cylinder, sphere: the radius; torus: the major radius (centre to tube centre).
    minor_radius: torus: the tube radius.
    semi_angle: cone: the angle between its axis and its generators, rad.

    The natural normal points along ``axis`` (plane), away from the axis (cylinder, cone),
    away from the centre (sphere) or away from the tube's centre circle (torus).
    """

    kind: str
    origin: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    radius: float = 0.0
    minor_radius: float = 0.0
    semi_angle: float = 0.0


@dataclass(frozen=True, eq=False)
class FreeformSurface:
    """A free-form B-rep face's surface as a rational B-spline, in mm (its natural normal
    σ_u × σ_v, not the part's side; :mod:`tapeplan.geometry.bspline` evaluates it).

    degree_u, degree_v: the degrees.
    knots_u, knots_v: (nu + degree_u + 1,), (nv + degree_v + 1,) the knots, each repeated as
        often as its multiplicity.
    poles: (nu, nv, 3) mm; weights: (nu, nv) (all 1 for a polynomial surface).
    period_u, period_v: a periodic direction's period (its knots then cover one period), else 0.
    source: the surface kind in the file (B-spline, Bezier, extrusion, ...), converted exactly.
    """

    degree_u: int
    degree_v: int
    knots_u: np.ndarray
    knots_v: np.ndarray
    poles: np.ndarray
    weights: np.ndarray
    period_u: float = 0.0
    period_v: float = 0.0
    source: str = "bspline"


@dataclass(frozen=True, eq=False)
class BrepFaces:
    """The B-rep faces of a mesh's triangles.

    face_ids: (F,) index into ``primitives`` of each triangle's B-rep face.
    primitives: one entry per B-rep face: its :class:`Primitive`, or None where the face is
        not analytic (a B-spline or other free-form face).
    corner_normals: (F, 3, 3) the B-rep face's exact unit normal at each triangle corner, as
        the tessellator gives it (on the side the face is oriented to in the file).
    freeform: one entry per B-rep face: its :class:`FreeformSurface` where the face is not
        analytic and its surface could be read, else None; empty: none read.
    """

    face_ids: np.ndarray
    primitives: tuple
    corner_normals: np.ndarray
    freeform: tuple = ()

    @property
    def analytic_fraction(self) -> float:
        """Fraction of the triangles whose B-rep face is analytic."""
        analytic = np.array([p is not None for p in self.primitives], dtype=bool)
        return float(np.mean(analytic[self.face_ids])) if len(self.face_ids) else 0.0

    def select(self, rows: np.ndarray) -> "BrepFaces":
        """The same for the triangles ``rows`` of the mesh (repairs drop and split triangles)."""
        return BrepFaces(self.face_ids[rows], self.primitives, self.corner_normals[rows], self.freeform)

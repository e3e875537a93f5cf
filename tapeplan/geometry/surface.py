"""The surface-model interface: what mapping, strain, unrolling and the view ask of the surface.

A tape is mapped onto, and unrolled from, a surface model built on the part's mesh: the
polyhedron itself (``flat``) or a smooth surface fitted to it (``smooth``), both in
:mod:`tapeplan.geometry.surface_models`, which also holds the factory
``surface_model(mesh, name)`` that builds one, once per mesh.  A new model (e.g. exact CAD
surfaces) subclasses :class:`SurfaceModel`, implements its abstract methods and is added
to that factory; nothing else names the models.

Units: mm, rad, 1/mm.  The tape lies on the side the mesh's face normals point to.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.trace_types import OK, PathEnds, SurfaceStart, TraceResult


class SurfaceModel(ABC):
    """A surface a tape lies on, over the faces of ``mesh`` (each model is built once per mesh).

    Points on the model are addressed by a mesh face and barycentric coordinates in it;
    the model may lie off the face's plane (its lift).
    """

    #: What ``--surface`` selects and path.json records as "surface".
    name: ClassVar[str]
    mesh: SurfaceMesh

    @abstractmethod
    def trace(self, path: PlanarPath, start: SurfaceStart, sample_p,
              max_transitions: int | None = None) -> TraceResult:
        """Map ``path`` onto the model from ``start`` (Algorithm 1), sampled at the ascending arc
        lengths ``sample_p`` (mm); ``max_transitions`` caps the face transitions (a default
        scaled to the path's length and the mesh's edges when None)."""

    def trace_ends(self, path: PlanarPath, starts) -> np.ndarray:
        """The end points (n, 3) of ``path`` mapped from each of the ``starts`` (n SurfaceStart),
        NaN where a trace stops early: what :meth:`trace` sampled at the path's end gives, for many
        short traces at once (the tape's edges).  A model whose tracer can take them in one
        compiled call overrides this; here one trace each."""
        sample = np.array([path.total_length])
        ends = np.full((len(starts), 3), np.nan)
        for k, start in enumerate(starts):
            res = self.trace(path, start, sample)
            if res.status == OK:
                ends[k] = res.points[-1]
        return ends

    @abstractmethod
    def point_normal(self, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
        """The model's point (mm) and unit normal over ``face`` at barycentric coordinates ``bary``."""

    @abstractmethod
    def unroll(self, points: np.ndarray, tolerance_mm: float,
               ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
        """The planar tape path of a path given by points (n, 3) on the model, in order (the
        inverse of :meth:`trace`), and a report (length_mm, max_abs_kappa_g, input_points, ...).

        Every point must lie within ``tolerance_mm`` of the mesh; ``ends`` (what a path file
        says of the path's ends) clamp the fit there."""

    def exact_normals(self, points: np.ndarray, hint_faces=None) -> np.ndarray | None:
        """The part's own unit normals (n, 3) at points on the model, where the model knows them
        exactly (a STEP part's design surface); None for the mesh-based models, whose normals are
        estimates (the controller path's smooth normal then serves better, e.g. for the
        geodesic curvature the edge strain is measured against).  ``hint_faces``: faces near
        each point."""
        return None

    def lift(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Distance (mm) of each point from the plane of its face: 0 on the flat model, the
        Phong patch's offset on the smooth one."""
        corner = self.mesh.vertices[self.mesh.faces[faces, 0]]
        return np.abs(np.einsum("ij,ij->i", points - corner, self.mesh.face_normals[faces]))

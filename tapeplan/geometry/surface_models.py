"""The surface models a tape is mapped on, and the factory that builds one per mesh.

* ``flat`` (:class:`FlatSurface`): the polyhedron itself, exact (:mod:`tapeplan.geometry.flat`);
  unrolled by developing the strip of triangles the path crosses.
* ``smooth`` (:class:`SmoothSurface`, the default): Phong patches on fitted vertex normals
  (:mod:`tapeplan.geometry.smooth_surface`), traced by the ODE of eq. (14)
  (:mod:`tapeplan.geometry.smooth_trace`); unrolled by Remark 3 on its normals.

Both implement :class:`tapeplan.geometry.surface.SurfaceModel`; :func:`surface_model` is the one
place that maps a ``--surface`` name to a model.  Units: mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from tapeplan.errors import InputError
from tapeplan.geometry.flat import trace_flat
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.smooth_surface import SmoothGeometry, build_smooth_geometry, patch_point_normal
from tapeplan.geometry.smooth_trace import trace_smooth
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import PathEnds, SurfaceStart, TraceResult
from tapeplan.geometry.unroll import unroll_points, unroll_points_flat

SURFACE_MODELS = ("flat", "smooth")
#: The smooth model is more accurate against the true surface on every reference
#: (sphere, prism cylinder and cone, freeform; docs/accuracy.md), so it is the default.
DEFAULT_SURFACE = "smooth"


@dataclass(frozen=True, eq=False)
class FlatSurface(SurfaceModel):
    """The polyhedron: each face its own plane, paths exact on it (``--surface flat``)."""

    name: ClassVar[str] = "flat"
    mesh: SurfaceMesh

    def trace(self, path: PlanarPath, start: SurfaceStart, sample_p,
              max_transitions: int | None = None) -> TraceResult:
        return trace_flat(self.mesh, path, start, sample_p, max_transitions)

    def point_normal(self, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
        """The point in the face's plane (mm) and the face normal."""
        return np.asarray(bary, dtype=float) @ self.mesh.vertices[self.mesh.faces[face]], self.mesh.face_normals[face]

    def unroll(self, points: np.ndarray, tolerance_mm: float,
               ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
        """By development of the triangles (:func:`tapeplan.geometry.unroll.unroll_points_flat`)."""
        return unroll_points_flat(self.mesh, points, tolerance_mm=tolerance_mm, ends=ends)


@dataclass(frozen=True, eq=False)
class SmoothSurface(SurfaceModel):
    """Phong patches on the mesh's fitted vertex normals (``--surface smooth``).

    ``geometry``: the patches, built once for the mesh (:func:`surface_model`)."""

    name: ClassVar[str] = "smooth"
    mesh: SurfaceMesh
    geometry: SmoothGeometry

    def trace(self, path: PlanarPath, start: SurfaceStart, sample_p,
              max_transitions: int | None = None) -> TraceResult:
        return trace_smooth(self.mesh, self.geometry, path, start, sample_p, max_transitions)

    def point_normal(self, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
        return patch_point_normal(self.geometry, face, bary)

    def unroll(self, points: np.ndarray, tolerance_mm: float,
               ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
        """By Remark 3 on the patches' normals (:func:`tapeplan.geometry.unroll.unroll_points`)."""
        return unroll_points(self, points, tolerance_mm=tolerance_mm, ends=ends)


def surface_model(mesh: SurfaceMesh, name: str = DEFAULT_SURFACE) -> SurfaceModel:
    """The surface model ``name`` (one of SURFACE_MODELS) of ``mesh``, built once: build it
    once per mesh and pass it on (the smooth one fits its normals and patches here)."""
    if name == "flat":
        return FlatSurface(mesh)
    if name == "smooth":
        return SmoothSurface(mesh, build_smooth_geometry(mesh))
    raise InputError(f"unknown surface model {name!r} (use {' or '.join(SURFACE_MODELS)})")

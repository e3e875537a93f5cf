"""The surface models a tape is mapped on, and the factory that builds one per mesh.

* ``flat`` (:class:`FlatSurface`): the polyhedron itself, exact (:mod:`tapeplan.geometry.flat`);
  unrolled by developing the strip of triangles the path crosses.
* ``smooth`` (:class:`SmoothSurface`, the default for meshes): Phong patches on fitted vertex
  normals (:mod:`tapeplan.geometry.smooth_surface`), traced by the ODE of eq. (14)
  (:mod:`tapeplan.geometry.smooth_trace`); unrolled by Remark 3 on its normals.
* ``design`` (:class:`DesignSurface`, the default for STEP parts read with their B-rep): the
  part's own analytic B-rep surfaces (:mod:`tapeplan.geometry.design_surface`), traced by eq.
  (14) on them (:mod:`tapeplan.geometry.design_trace`), Phong patches on the B-rep's exact
  normals on faces that are not analytic; unrolled by Remark 3 on its normals.

All implement :class:`tapeplan.geometry.surface.SurfaceModel`; :func:`surface_model` is the one
place that maps a ``--surface`` name to a model, :func:`default_surface` the one that picks it
when none is given.  Units: mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from tapeplan.errors import InputError
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import PathEnds, SurfaceStart, TraceResult
from tapeplan.geometry.unroll import unroll_points, unroll_points_flat

# Each model's modules are imported when that model is built or used: a call pays only for the
# model it maps on (the smooth and design tracers and their numba kernels are most of the
# import time of a flat map; bench/bench_startup.py).
if TYPE_CHECKING:
    from tapeplan.geometry.design_surface import DesignGeometry
    from tapeplan.geometry.smooth_surface import SmoothGeometry

SURFACE_MODELS = ("flat", "smooth", "design")
#: The smooth model is more accurate against the true surface on every reference
#: (sphere, prism cylinder and cone, freeform; docs/accuracy.md), so it is the default for a
#: mesh (and what a manifest without a "surface" was mapped on); a STEP part read with its
#: B-rep is mapped on its design surface (:func:`default_surface`).
DEFAULT_SURFACE = "smooth"


@dataclass(frozen=True, eq=False)
class FlatSurface(SurfaceModel):
    """The polyhedron: each face its own plane, paths exact on it (``--surface flat``)."""

    name: ClassVar[str] = "flat"
    mesh: SurfaceMesh

    def trace(self, path: PlanarPath, start: SurfaceStart, sample_p,
              max_transitions: int | None = None) -> TraceResult:
        from tapeplan.geometry.flat import trace_flat

        return trace_flat(self.mesh, path, start, sample_p, max_transitions)

    def trace_ends(self, path: PlanarPath, starts) -> np.ndarray:
        """All the traces' walks in one compiled call (:func:`tapeplan.geometry.flat.trace_flat_ends`)."""
        from tapeplan.geometry.flat import trace_flat_ends

        return trace_flat_ends(self.mesh, path, starts)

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
        from tapeplan.geometry.smooth_trace import trace_smooth

        return trace_smooth(self.mesh, self.geometry, path, start, sample_p, max_transitions)

    def point_normal(self, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
        from tapeplan.geometry.smooth_surface import patch_point_normal

        return patch_point_normal(self.geometry, face, bary)

    def unroll(self, points: np.ndarray, tolerance_mm: float,
               ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
        """By Remark 3 on the patches' normals (:func:`tapeplan.geometry.unroll.unroll_points`)."""
        return unroll_points(self, points, tolerance_mm=tolerance_mm, ends=ends)


@dataclass(frozen=True, eq=False)
class DesignSurface(SurfaceModel):
    """A STEP part's design surface: its analytic B-rep surfaces, exact (``--surface design``).

    ``geometry``: the pieces over the mesh, built once for the mesh (:func:`surface_model`)."""

    name: ClassVar[str] = "design"
    mesh: SurfaceMesh
    geometry: DesignGeometry

    def trace(self, path: PlanarPath, start: SurfaceStart, sample_p,
              max_transitions: int | None = None) -> TraceResult:
        from tapeplan.geometry.design_trace import trace_design

        return trace_design(self.mesh, self.geometry, path, start, sample_p, max_transitions)

    def trace_ends(self, path: PlanarPath, starts) -> np.ndarray:
        """In one compiled call where the traces stay on their B-rep surface
        (:func:`tapeplan.geometry.design_trace.trace_design_ends`)."""
        from tapeplan.geometry.design_trace import trace_design_ends

        return trace_design_ends(self.mesh, self.geometry, path, list(starts))

    def point_normal(self, face: int, bary) -> tuple[np.ndarray, np.ndarray]:
        """The point of the face's B-rep surface over ``bary`` of the triangle (along its normal)."""
        from tapeplan.geometry.design_surface import design_point_normal

        return design_point_normal(self.geometry, self.mesh, face, bary)

    def unroll(self, points: np.ndarray, tolerance_mm: float,
               ends: PathEnds | None = None) -> tuple[PlanarPath, dict]:
        """By Remark 3 on the design surface's normals (:func:`tapeplan.geometry.unroll.unroll_points`)."""
        return unroll_points(self, points, tolerance_mm=tolerance_mm, ends=ends)

    def exact_normals(self, points: np.ndarray, hint_faces=None) -> np.ndarray:
        """The B-rep surfaces' normals at the points (:func:`tapeplan.geometry.design_surface.design_normals`)."""
        from tapeplan.geometry.design_surface import design_normals

        return design_normals(self.geometry, self.mesh, points, hint_faces)


def default_surface(mesh: SurfaceMesh) -> str:
    """The surface model a part is mapped on when ``--surface`` is not given: ``design`` for a
    STEP part read with its B-rep, else ``smooth`` (DEFAULT_SURFACE)."""
    return "design" if mesh.brep is not None else DEFAULT_SURFACE


def surface_model(mesh: SurfaceMesh, name: str | None = None) -> SurfaceModel:
    """The surface model ``name`` (one of SURFACE_MODELS; None: :func:`default_surface`) of
    ``mesh``, built once: build it once per mesh and pass it on (the smooth one fits its
    normals and patches here, the design one sorts the B-rep's surfaces)."""
    name = default_surface(mesh) if name is None else name
    if name == "flat":
        return FlatSurface(mesh)
    if name == "smooth":
        from tapeplan.geometry.smooth_surface import build_smooth_geometry

        return SmoothSurface(mesh, build_smooth_geometry(mesh))
    if name == "design":
        if mesh.brep is None:
            raise InputError(f"{mesh.source or 'the mesh'}: --surface design needs a STEP part (its B-rep "
                             "surfaces); use flat or smooth for a mesh")
        from tapeplan.geometry.design_surface import build_design_geometry

        return DesignSurface(mesh, build_design_geometry(mesh))
    raise InputError(f"unknown surface model {name!r} (use {', '.join(SURFACE_MODELS)})")

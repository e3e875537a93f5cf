"""The controller-path stage of ``map``: from the mapped samples to what the robot follows.

The C³ controller path (Sec. V-B) sampled every millimetre with its parallel contact frame
(eq. (38)), κg, φ and the lateral position (eqs. (10), (11)); the tape's edges and their strain;
where the roll cannot reach (Remark 2) or rests beside the tape; and the parts the tape is split
into where the roll cannot apply it in one go (Remarks 1, 5), each a controller path of its own.

Units: mm, rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from tapeplan.errors import GeometryError
from tapeplan.geometry.mapping import MappedPath, map_path, sample_positions
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.geometry.planar import PlanarPath
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import SurfaceStart
from tapeplan.path.controller_path import (ControllerPath, PathQuantities, contact_frame_and_quantities,
                                           controller_path, interpolation_quality)
from tapeplan.path.roll_reach import (bridging_depths, bridging_summary, core_collisions,
                                      reach_summary)
from tapeplan.path.splitting import PathPart, split_path
from tapeplan.path.strain import edge_direction, edge_points, edge_strain, strain_summary

#: Spacing of the rows of frames.csv (and of every check along the controller path), mm.
ROW_SPACING_MM = 1.0


@dataclass(frozen=True)
class TapeEdges:
    """The tape's edge points (n, 3) mm, w/2 either side of the centre line, and their strain
    (n,) against the planar cut edges (NaN where an edge left the part)."""

    left: np.ndarray
    right: np.ndarray
    strain_left: np.ndarray
    strain_right: np.ndarray


@dataclass(frozen=True)
class PathRows:
    """A controller path sampled every ROW_SPACING_MM: arc length s (n,) mm, points (n, 3) mm,
    the parallel contact frame (n, 3, 3) (rows e1, e2, e3), the path quantities, the tape's
    edges and the strain summary (JSON-ready) — the rows of frames.csv."""

    s: np.ndarray
    points: np.ndarray
    frame: np.ndarray
    quantities: PathQuantities
    edges: TapeEdges
    strain: dict


@dataclass(frozen=True)
class StagePart:
    """One part of the tape: where it lies on the whole path, and — when the tape is split —
    its own controller path and rows (None when the part is the whole path).  ``bridging`` is
    the roll-rests-beside-the-tape report (JSON-ready)."""

    part: PathPart
    path: ControllerPath | None
    rows: PathRows | None
    bridging: dict


@dataclass(frozen=True)
class ControllerStage:
    """The whole tape's controller path and rows, its interpolation quality against a four
    times finer mapping, the roll-reach report and the parts (JSON-ready reports as dicts)."""

    path: ControllerPath
    rows: PathRows
    quality: dict
    roll_reach: dict
    usable_lateral_mm: float
    parts: tuple[StagePart, ...]


def tape_edges(surface: SurfaceModel, s: np.ndarray, x: np.ndarray, frame: np.ndarray,
               phi: np.ndarray, turn: np.ndarray, half_width_mm: float, hints=None) -> TapeEdges:
    """The tape's edge points and their strain along a controller path sampled at arc lengths
    ``s`` (mm), points ``x``, with its parallel contact frame and φ; ``turn`` (rad): how far the
    path has turned on the part since s[0], ∫ κg ds (:func:`path_turn`).

    The edges are w/2 from the centre line along b = e3 × π′, perpendicular to the path on the
    surface (not along e2, which turns away from b by φ and at |φ| = 90° runs along the path),
    and their strain is against the planar cut edges: an edge of the cut tape is (1 ∓ κg w/2)
    times as long as its centre line (Remark 3: κg is the planar curvature).
    """
    left, right = edge_points(surface, x, edge_direction(frame, phi), half_width_mm, hints)
    # The cut edges' own arc length: ∫ (1 ∓ κg w/2) ds = s ∓ (w/2) ∫ κg ds.
    eps_left = edge_strain(s - half_width_mm * turn, left, left)[0]
    eps_right = edge_strain(s + half_width_mm * turn, right, right)[0]
    return TapeEdges(left=left, right=right, strain_left=eps_left, strain_right=eps_right)


def path_turn(surface: SurfaceModel, cpath: ControllerPath, s: np.ndarray, phi: np.ndarray, hints=None) -> np.ndarray:
    """How far the controller path has turned on the part from s[0] to each s, ∫ κg ds (rad).

    The controller path's own κg, not the design's: the C³ spline rounds a curvature jump over
    a few mm, and the tape edges traced from it would show that rounding against the design's
    cut edges as a strain of several % on a plane.  On a model that knows the part's normals
    exactly (:meth:`SurfaceModel.exact_normals`, a STEP part's design surface) κg = σ_n·(π′ × π″)
    about them (Remark 3), integrated by 6-point Gauss–Legendre between the rows: the controller
    path's own normal errs by up to ~1 mrad (its quaternion spline, mapped every 4 mm) and eq.
    (38)'s parallel frame, transported by projection every FRAME_STEP_MM, drifts by κn τg
    FRAME_STEP_MM per mm (κn the normal curvature, τg the geodesic torsion); on a 50° helix round
    a 30 mm cylinder each read as 1e-4 of edge strain on a 20 mm tape.  Elsewhere (the mesh
    models' normals are estimates) φ − φ(s[0]), the turn against that frame.
    """
    nodes, weights = np.polynomial.legendre.leggauss(6)
    a, b = s[:-1], s[1:]
    u = (0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * nodes).ravel()
    normals = surface.exact_normals(cpath.position(u), None if hints is None else np.repeat(hints[:-1], len(nodes)))
    if normals is None:
        return np.asarray(phi) - phi[0]
    kappa = np.einsum("ij,ij->i", normals, np.cross(cpath.position.derivative(1)(u), cpath.position.derivative(2)(u)))
    step = np.sum(kappa.reshape(-1, len(nodes)) * weights, axis=1) * 0.5 * (b - a)
    return np.concatenate(([0.0], np.cumsum(step)))


def path_rows(surface: SurfaceModel, width_mm: float, strain_limit: float, cpath: ControllerPath,
              mp: MappedPath) -> PathRows:
    """The controller path every ROW_SPACING_MM with its frame, quantities, edges and strain.

    The mapped path ``mp`` gives each row a nearby face, so surface look-ups stay local.
    """
    s = sample_positions(cpath.length_mm, ROW_SPACING_MM)
    frame, q = contact_frame_and_quantities(cpath, s)
    x = cpath.position(s)
    hints = mp.faces[cKDTree(mp.points).query(x)[1]]
    edges = tape_edges(surface, s, x, frame, q.phi, path_turn(surface, cpath, s, q.phi, hints), 0.5 * width_mm,
                       hints)
    strain = strain_summary(edges.strain_left, edges.strain_right, s, strain_limit)
    return PathRows(s=s, points=x, frame=frame, quantities=q, edges=edges, strain=strain)


def part_bridging(mesh: SurfaceMesh, roll, rows: PathRows, limit_mm: float) -> dict:
    """How deep the roll rests on the part beside the tape along one part, with the roll's
    middle where the plan puts it: ξ2 = −(π_l − c), c the middle of the part's π_l range."""
    lateral = rows.quantities.lateral
    offset = -(lateral - 0.5 * (lateral.min() + lateral.max()))
    depth, where = bridging_depths(mesh, roll.radius_mm, roll.length_mm, rows.points, rows.frame[:, 1],
                                   rows.frame[:, 2], offset)
    return bridging_summary(rows.s, depth, where, limit_mm)


def controller_stage(surface: SurfaceModel, planar: PlanarPath, start: SurfaceStart, mp: MappedPath,
                     width_mm: float, strain_limit: float, roll, bridging_limit_mm: float,
                     max_phi_rad: float) -> ControllerStage:
    """Controller path of a mapped tape (Sec. V-B), its rows, strain, roll reach and parts.

    The quality is measured against the same tape mapped with four times finer samples,
    i.e. between the samples the spline interpolates.  Where the roll cannot apply the
    tape in one go (Remarks 1, 5) it is split; each part is a controller path of its
    own, re-fitted to the whole path's spline sampled every millimetre.  ``roll`` is the
    cell's roll (radius_mm, length_mm, layer_thickness_mm).
    """
    mesh = surface.mesh
    cpath = controller_path(mp.p, mp.points, mp.normals)
    rows = path_rows(surface, width_mm, strain_limit, cpath, mp)
    fine = map_path(surface, planar, start, step_mm=mp.step_mm / 4)
    quality = interpolation_quality(cpath, fine.p, fine.points, fine.normals)
    hits = core_collisions(mesh, roll.radius_mm, roll.length_mm, roll.layer_thickness_mm, rows.points,
                           rows.frame[:, 1], rows.frame[:, 2])
    reach = reach_summary(rows.s, hits, roll)
    usable = roll.length_mm - width_mm
    if usable <= 0:
        raise GeometryError(f"the tape ({width_mm:g} mm) is wider than the roll ({roll.length_mm:g} mm)")
    split = split_path(rows.s, rows.quantities.phi, usable, max_phi_rad)
    parts = []
    if len(split) > 1:
        for part in split:
            a, b = part.from_mm, part.to_mm
            # Resampled at ≤ 1 mm (the whole path's spline is the better source than the
            # coarse mapped samples) and at least 2·degree samples for a short part.
            ps = np.linspace(a, b, max(int(np.ceil((b - a) / min(mp.step_mm, ROW_SPACING_MM))) + 1, 11))
            sub = controller_path(ps - a, cpath.position(ps), cpath.normal.normal(ps))
            sub_rows = path_rows(surface, width_mm, strain_limit, sub, mp)
            parts.append(StagePart(part=part, path=sub, rows=sub_rows,
                                   bridging=part_bridging(mesh, roll, sub_rows, bridging_limit_mm)))
    else:
        parts.append(StagePart(part=split[0], path=None, rows=None,
                               bridging=part_bridging(mesh, roll, rows, bridging_limit_mm)))
    bridged = [dict(r, part=k + 1) for k, part in enumerate(parts) for r in part.bridging["bridged"]]
    reach = dict(reach, bridging={"ok": not bridged, "limit_mm": bridging_limit_mm,
                                  "max_depth_mm": max(p.bridging["max_depth_mm"] for p in parts),
                                  "bridged": bridged})
    reach["ok"] = reach["ok"] and not bridged
    return ControllerStage(path=cpath, rows=rows, quality=quality, roll_reach=reach, usable_lateral_mm=usable,
                           parts=tuple(parts))

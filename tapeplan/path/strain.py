"""Tape edge strain: how much the tape's edges must stretch to lie on the part.

The tape is pressed along the roll axis e2 of the parallel contact frame.  Its two
edges are the points w/2 along the surface from the centre line in the ±e2
directions (geodesics, mapped with the chosen surface model).  In the planar tape
the frame does not turn (e1 = +x, e2 = +y in A), so each planar edge is the centre
line translated by ±w/2·ŷ and has the centre line's length.  The edge strain is

    ε(p) = (d(edge length on the part)/dp − 1),

zero on a developable part (the edges develop to translates) and, for a straight
tape on a sphere of radius R, cos(w/(2R)) − 1 (the edges are geodesic parallels).
A tape wrinkles (ε < 0) or lifts off / overstretches (ε > 0) beyond a limit.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from tapeplan.geometry.mapping import find_start
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.surface import SurfaceModel
from tapeplan.geometry.trace_types import OK

#: Centre-line intervals shorter than this (mm) are too short to difference the edge points over.
NOISE_INTERVAL_MM = 1e-6


def edge_points(surface: SurfaceModel, points: np.ndarray, e2: np.ndarray,
                half_width_mm: float, hint_faces=None) -> tuple[np.ndarray, np.ndarray]:
    """Left (+e2) and right (−e2) tape edge points (n, 3) for centre points and roll axes,
    traced on the surface model the centre line was mapped on.

    ``hint_faces`` (n,), faces near each centre point, make the start search local.
    """
    line = planar_path_from_pieces([half_width_mm], [0.0], [0.0])
    # Both edges start from the same centre point: its closest point on the mesh, searched once.
    closest = [surface.mesh.closest_point(np.asarray(x, dtype=float), None if hint_faces is None else int(hint_faces[k]))
               for k, x in enumerate(points)]
    starts = []
    for sign in (1.0, -1.0):
        for k, (x, d) in enumerate(zip(points, e2)):
            hint = None if hint_faces is None else int(hint_faces[k])
            face, q, dist = closest[k]
            # No distance limit: the centre points lie on the surface model by construction,
            # and the smooth model lifts them off a coarse mesh by more than any fixed
            # tolerance (1.049 mm next to the apex of a 4-sided pyramid with 20 mm edges); a
            # limit here turned a successful map into "exit 2: tape edge.start is … mm from
            # the surface" (tests/robustness/test_awkward_geometry.py).
            starts.append(find_start(surface.mesh, x, sign * d, math.inf, where="tape edge", hint_face=hint,
                                     closest=(face, q.copy(), dist)))
    # Every row's two edges in one call: a model whose tracer is compiled takes them in one pass.
    ends = surface.trace_ends(line, starts).reshape(2, len(points), 3)
    return ends[0], ends[1]

def edge_columns(surface: SurfaceModel, points: np.ndarray, e2: np.ndarray, distances_mm: np.ndarray,
                 hint_faces=None) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, m, 3) at the ascending ``distances_mm`` (m,) along the surface from each
    centre point, on the left (+e2) and on the right (−e2): what :func:`edge_points` gives for
    each distance as the half width, from one trace per point and side sampled at every
    distance (the same geodesic; a trace's samples are its points there).  NaN at the distances
    beyond where a trace left the part."""
    distances_mm = np.asarray(distances_mm, dtype=float)
    line = planar_path_from_pieces([float(distances_mm[-1])], [0.0], [0.0])
    out = []
    for sign in (1.0, -1.0):
        cols = np.full((len(points), len(distances_mm), 3), np.nan)
        for k, (x, d) in enumerate(zip(points, e2)):
            hint = None if hint_faces is None else int(hint_faces[k])
            start = find_start(surface.mesh, x, sign * d, math.inf, where="tape edge", hint_face=hint)
            res = surface.trace(line, start, distances_mm)
            # A trace stopped early ends with a sample at its stop: only the samples at the
            # distances asked for (up to where it stopped) count.
            reached = len(distances_mm) if res.status == OK else int(np.sum(distances_mm < res.end_p))
            cols[k, :reached] = res.points[:reached]
        out.append(cols)
    return out[0], out[1]


def edge_strain(s: np.ndarray, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ε_left(s), ε_right(s): edge length per centre-line length, minus 1 (central differences).

    NaN where an edge left the part.
    """
    ds = np.diff(s)
    # An interval shorter than NOISE_INTERVAL_MM holds only the rounding noise of the edge
    # points (~1e-12 mm) divided by its length: the frames grid ends with one when the
    # controller path is a hair longer than its last whole mm (40 + 1e-10 mm), and that gave
    # "edge strain 44 %" at p = 40 of a straight tape on a plane.  Such an interval takes
    # the strain interpolated from the regular ones (the nearest one's at the ends).
    tiny = ds < NOISE_INTERVAL_MM
    idx = np.arange(len(ds))

    def strain(edge):
        seg = np.linalg.norm(np.diff(edge, axis=0), axis=1) / ds - 1.0
        if np.any(tiny) and not np.all(tiny):
            seg[tiny] = np.interp(idx[tiny], idx[~tiny], seg[~tiny])
        out = np.empty(len(s))
        out[0], out[-1] = seg[0], seg[-1]
        out[1:-1] = 0.5 * (seg[1:] + seg[:-1])
        return out

    return strain(left), strain(right)


def strain_summary(eps_left: np.ndarray, eps_right: np.ndarray, s: np.ndarray, limit: float) -> dict:
    """Largest |ε| per edge, where it is, and the stretches over the limit (warnings).

    NaN (unknown) where an edge left the part; when it did everywhere the maxima are NaN.
    """
    both = np.vstack((eps_left, eps_right))
    with warnings.catch_warnings():
        # An edge off the part is NaN there (edge_off_part).  An all-NaN column used to
        # print numpy's "All-NaN slice" RuntimeWarning on stderr, and an all-NaN table (a
        # tape wider than a strip-shaped part) ended in exit 1 from np.nanargmax.
        warnings.simplefilter("ignore", RuntimeWarning)
        worst = np.nanmax(np.abs(both), axis=0)
        max_left, max_right = float(np.nanmax(np.abs(eps_left))), float(np.nanmax(np.abs(eps_right)))
    over = worst > limit
    ranges = []
    if np.any(over):
        edges = np.flatnonzero(np.diff(np.concatenate(([0], over.astype(int), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            ranges.append({"from_mm": float(s[a]), "to_mm": float(s[b - 1]),
                           "max_abs_strain": float(worst[a:b].max()),
                           "kind": "compression (wrinkles)" if np.nanmin(both[:, a:b]) < -limit
                           else "tension (lift-off)"})
    known = np.isfinite(worst)
    k = int(np.nanargmax(worst)) if np.any(known) else None
    return {"max_abs_strain": float(worst[k]) if k is not None else math.nan,
            "at_mm": float(s[k]) if k is not None else math.nan,
            "max_left": max_left, "max_right": max_right,
            "limit": float(limit), "warnings": ranges,
            "edge_off_part": bool(np.any(~np.isfinite(both)))}


def edge_direction(frame: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The tape's across-the-path direction b = e3 × π′ (n, 3, unit) from the parallel contact
    frame (n, 3, 3; rows e1, e2, e3) and the path's turn φ (n,, rad) against it.

    π′ = cos φ e1 + sin φ e2, so b = cos φ e2 − sin φ e1: perpendicular to the path on the
    surface (e2, the roll axis, turns away from it by φ and at |φ| = 90° runs along the path).
    """
    ph = np.asarray(phi)[:, None]
    return np.cos(ph) * frame[:, 1] - np.sin(ph) * frame[:, 0]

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

import numpy as np

from .mapping import find_start, trace
from .mesh import SurfaceMesh
from .planar import planar_path_from_pieces
from .trace_types import OK


def edge_points(mesh: SurfaceMesh, surface: str, points: np.ndarray, e2: np.ndarray,
                half_width_mm: float, hint_faces=None) -> tuple[np.ndarray, np.ndarray]:
    """Left (+e2) and right (−e2) tape edge points (n, 3) for centre points and roll axes.

    ``hint_faces`` (n,), faces near each centre point, make the start search local.
    """
    line = planar_path_from_pieces([half_width_mm], [0.0], [0.0])
    out = []
    for sign in (1.0, -1.0):
        edge = np.empty_like(points)
        for k, (x, d) in enumerate(zip(points, e2)):
            hint = None if hint_faces is None else int(hint_faces[k])
            start = find_start(mesh, x, sign * d, 1.0, where="tape edge", hint_face=hint)
            res = trace(mesh, line, start, np.array([half_width_mm]), surface)
            edge[k] = res.points[-1] if res.status == OK else np.nan
        out.append(edge)
    return out[0], out[1]


def edge_strain(s: np.ndarray, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ε_left(s), ε_right(s): edge length per centre-line length, minus 1 (central differences).

    NaN where an edge left the part.
    """
    def strain(edge):
        seg = np.linalg.norm(np.diff(edge, axis=0), axis=1) / np.diff(s) - 1.0
        out = np.empty(len(s))
        out[0], out[-1] = seg[0], seg[-1]
        out[1:-1] = 0.5 * (seg[1:] + seg[:-1])
        return out

    return strain(left), strain(right)


def strain_summary(eps_left: np.ndarray, eps_right: np.ndarray, s: np.ndarray, limit: float) -> dict:
    """Largest |ε| per edge, where it is, and the stretches over the limit (warnings)."""
    both = np.vstack((eps_left, eps_right))
    worst = np.nanmax(np.abs(both), axis=0)
    over = worst > limit
    ranges = []
    if np.any(over):
        edges = np.flatnonzero(np.diff(np.concatenate(([0], over.astype(int), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            ranges.append({"from_mm": float(s[a]), "to_mm": float(s[b - 1]),
                           "max_abs_strain": float(worst[a:b].max()),
                           "kind": "compression (wrinkles)" if np.nanmin(both[:, a:b]) < -limit
                           else "tension (lift-off)"})
    k = int(np.nanargmax(worst))
    return {"max_abs_strain": float(worst[k]), "at_mm": float(s[k]),
            "max_left": float(np.nanmax(np.abs(eps_left))), "max_right": float(np.nanmax(np.abs(eps_right))),
            "limit": float(limit), "warnings": ranges,
            "edge_off_part": bool(np.any(~np.isfinite(both)))}

"""Between the tapes of one part, in and out: the footprints' overlaps and the roll over earlier
edges as JSON entries and warning lines (for a part program's ``overlaps`` and ``warnings``), and
a mapped tape's rows read back from its frames.csv (to rebuild its footprint when ``map`` had
nothing to redo).

Units: mm, mm², rad (as the entries' key names say).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tapeplan.errors import InputError
from tapeplan.formats.files import read_csv_columns
from tapeplan.formats.path_document import FRAME_COLUMNS
from tapeplan.path.footprints import FrameRows, Overlap, RollOverEdge


def overlap_entry(o: Overlap) -> dict:
    """One overlap region as JSON: the two tapes with the arc-length range (mm) on each, its area
    (mm²), centroid (mm, part coordinates), kind ("crossing" or "side") and, for a crossing,
    where the centre lines cross and at what angle (rad)."""
    entry = {"tapes": [o.first, o.second], "kind": o.kind, "area_mm2": o.area_mm2,
             "centroid_mm": list(o.centroid_mm),
             "ranges_mm": [list(o.first_range_mm), list(o.second_range_mm)]}
    if o.crossing_mm is not None:
        entry.update(crossing_mm=list(o.crossing_mm), crossing_angle_rad=o.crossing_angle_rad)
    return entry


def roll_over_entry(r: RollOverEdge) -> dict:
    """One stretch of an earlier tape's edge a later tape's roll runs over, as JSON."""
    return {"tape": r.tape, "over": r.over, "edge": r.edge, "length_mm": r.length_mm,
            "bare_length_mm": r.bare_length_mm, "point_mm": list(r.point_mm),
            "tape_range_mm": list(r.tape_range_mm), "over_range_mm": list(r.over_range_mm)}


def _mm_range(lo: float, hi: float) -> str:
    """'30–50' for a range of p in mm, '25' when it rounds to one value (a roll crossing an edge
    at one p, square to the tape)."""
    a, b = f"{lo:.0f}", f"{hi:.0f}"
    return a if a == b else f"{a}–{b}"


def overlap_text(o: Overlap) -> str:
    """A line for a summary: 'a × b: crossing at 90°, 400 mm² (a 30–50 mm, b 38–58 mm)'."""
    how = (f"crossing at {math.degrees(o.crossing_angle_rad):.0f}°" if o.kind == "crossing"
           else "side by side")
    return (f"{o.first} × {o.second}: {how}, {o.area_mm2:.0f} mm² ({o.first} {_mm_range(*o.first_range_mm)} mm, "
            f"{o.second} {_mm_range(*o.second_range_mm)} mm)")


def roll_over_warning(r: RollOverEdge, min_bare_mm: float = 0.5, order_fixed: bool = False) -> str | None:
    """The warning when a later tape's roll presses an earlier tape's edge bare (beside the
    later tape) over at least ``min_bare_mm``: the roll may lift or pick up that edge.  None when
    the edge lies only under the later tape (the crossing itself, reported as an overlap).
    ``order_fixed``: the program's ``after`` puts ``r.tape`` after ``r.over`` (directly or through
    others), so no order avoids it and the advice is what else can."""
    if r.bare_length_mm < min_bare_mm:
        return None
    where = (f"the roll of {r.tape} runs over the {r.edge} edge of {r.over} beside the tape for "
             f"{r.bare_length_mm:.1f} mm (at p = {_mm_range(*r.tape_range_mm)} mm of {r.tape}, "
             f"{_mm_range(*r.over_range_mm)} mm of {r.over}): it may lift that edge; ")
    if order_fixed:
        return where + (f"no order avoids it ({r.tape} goes on after {r.over} by the program's after): keep the "
                        f"roll clear of {r.over} (a shorter roll, or {r.tape} split or ended before that edge), "
                        f"press that edge with a narrower tape, or drop the after if {r.over} can go on later")
    return where + f"apply {r.tape} first or keep its roll clear of {r.over}"


def read_frame_rows(path: Path) -> FrameRows:
    """The rows of a frames.csv written by ``map`` (NAME.frames.csv or NAME.partK.frames.csv)."""
    cols = read_csv_columns(path, unknown_allowed={"strain_left", "strain_right"})
    need = ["p", "x", "y", "z"] + [c for names in FRAME_COLUMNS for c in names] + ["phi", "lateral"]
    missing = [c for c in need if c not in cols]
    if missing:
        raise InputError(f"{path}: columns {', '.join(missing)} are missing (not a frames.csv of tapeplan map)")
    if len(cols["p"]) < 2:
        raise InputError(f"{path}: needs at least two rows")
    frame = np.stack([np.column_stack([cols[c] for c in names]) for names in FRAME_COLUMNS], axis=1)
    return FrameRows(s_mm=cols["p"], points=np.column_stack([cols[c] for c in "xyz"]), frame=frame,
                     phi=cols["phi"], lateral=cols["lateral"])

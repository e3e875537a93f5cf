"""Where a tape must be split into parts the roll can apply in one go (Remarks 1 and 5).

Remark 1: the contact point travels laterally along the roll by π_l(p); a part's
lateral range plus the tape width must fit the roll's axial length.  Remark 5: at
turning points π′ ⟂ e1 (|φ| = 90°) the transformation L(q) is singular; a part ends
before |φ| — measured from its own start, where e1 = π′ — exceeds ``max_phi``.
Each part restarts the parallel contact frame, so φ and π_l restart with it (two
parallel fields along a curve differ by a constant angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LATERAL = "lateral travel would leave the roll (Remark 1)"
TURNING = "turning point ahead: |phi| would exceed the limit (Remark 5)"


@dataclass(frozen=True)
class PathPart:
    """One part of a split path: its first and last row, its arc lengths on the whole path
    (mm) and why it ends (LATERAL, TURNING or "end of tape")."""

    first_row: int
    last_row: int
    from_mm: float
    to_mm: float
    ends_because: str


def split_path(s: np.ndarray, phi: np.ndarray, usable_lateral_mm: float, max_phi_rad: float) -> list[PathPart]:
    """Greedy parts over the rows s (mm) with φ of one parallel frame along the whole path.

    ``usable_lateral_mm`` is the roll length minus the tape width.
    """
    parts = []
    a = 0
    n = len(s)
    while a < n - 1:
        phi0 = phi[a]
        lat = 0.0
        lo = hi = 0.0
        end, why = n - 1, "end of tape"
        for k in range(a + 1, n):
            rel = phi[k] - phi0
            lat += 0.5 * (np.sin(phi[k - 1] - phi0) + np.sin(rel)) * (s[k] - s[k - 1])
            lo, hi = min(lo, lat), max(hi, lat)
            if abs(rel) > max_phi_rad or hi - lo > usable_lateral_mm:
                end = max(k - 1, a + 1)
                why = TURNING if abs(rel) > max_phi_rad else LATERAL
                break
        parts.append(PathPart(first_row=a, last_row=end, from_mm=float(s[a]), to_mm=float(s[end]), ends_because=why))
        a = end
    return parts

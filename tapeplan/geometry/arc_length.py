"""Arc length of a parametric curve and its inverse, s ↦ t (vectorised).

A curve r(t) is given by its speed |r′(t)| (a function over an array of parameters).  Its arc
length over a parameter grid is integrated by Gauss–Legendre quadrature per grid interval;
the parameter at arc length s is the root of arc(t) − s, which is increasing: found by
Newton's method (the derivative is the speed) inside the grid interval that brackets s, with
a bisection step wherever Newton would leave the bracket (a zero speed, a repeated control
point, a kink).  The planar path fit, the drawing's curves and the controller path use it.

Units: whatever the curve's (mm for all of tapeplan's).
"""

from __future__ import annotations

import functools

import numpy as np

#: Newton stops after the step from a t whose arc(t) is this close to s (mm); the quadrature's
#: own rounding on a path of a few hundred mm, ~1e-13 mm, is below it.
ARC_TOL_MM = 1e-12
#: Most Newton (or bisection) steps; quadratic convergence needs 3 to 5 from the linear guess.
MAX_ITERATIONS = 60


@functools.cache
def _gauss_legendre(order: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(order)


def arc_length_between(speed, a, b, order: int) -> np.ndarray:
    """Arc length from parameters a to b (arrays of one shape, (n,)) by ``order``-point
    Gauss–Legendre quadrature of ``speed`` (parameters (m,) → |r′| (m,))."""
    x, w = _gauss_legendre(order)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    half = 0.5 * (b - a)
    u = a[:, None] + half[:, None] * (1.0 + x[None, :])
    return half * (speed(u.ravel()).reshape(u.shape) @ w)


def cumulative_arc_length(speed, grid: np.ndarray, order: int) -> np.ndarray:
    """Arc length from grid[0] to every grid value (ascending parameters (n,)), (n,)."""
    grid = np.asarray(grid, dtype=float)
    return np.concatenate(([0.0], np.cumsum(arc_length_between(speed, grid[:-1], grid[1:], order))))


def parameter_at_arc_length(speed, grid: np.ndarray, arc: np.ndarray, s, order: int) -> np.ndarray:
    """Parameters t where the arc length from grid[0] is s (clipped to [0, arc[-1]]).

    ``arc`` is :func:`cumulative_arc_length` of ``speed`` over ``grid``, with the same ``order``.
    Newton's method on arc(t) − s within the grid interval holding s, bisection where a Newton
    step would leave the interval; stops one step after :data:`ARC_TOL_MM`.
    """
    grid, arc = np.asarray(grid, dtype=float), np.asarray(arc, dtype=float)
    s = np.clip(np.asarray(s, dtype=float), 0.0, arc[-1])
    shape = s.shape
    s = s.ravel()
    i = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(grid) - 2)
    lo, hi = grid[i].copy(), grid[i + 1].copy()
    t = np.interp(s, arc, grid)
    todo = np.arange(len(s))
    for _ in range(MAX_ITERATIONS):
        if todo.size == 0:
            break
        tt, ii, ss = t[todo], i[todo], s[todo]
        f = arc[ii] + arc_length_between(speed, grid[ii], tt, order) - ss
        done = np.abs(f) <= ARC_TOL_MM
        # arc(t) increases with t: the root lies below t where f > 0, above it where f < 0.
        above = f > 0.0
        hi[todo] = np.where(above, tt, hi[todo])
        lo[todo] = np.where(above, lo[todo], tt)
        v = speed(tt)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = tt - f / v
        inside = (v > 0.0) & (newton > lo[todo]) & (newton < hi[todo])
        # A converged t still takes its last Newton step (quadratic: to rounding), never a bisection.
        t[todo] = np.where(inside, newton, np.where(done, tt, 0.5 * (lo[todo] + hi[todo])))
        todo = todo[~done]
    return t.reshape(shape)

"""The arc-length inversion shared by the planar fit, the drawing's curves and the controller path,
against closed forms."""

import numpy as np

from tapeplan.geometry.arc_length import cumulative_arc_length, parameter_at_arc_length

R = 50.0  # mm


def test_a_circle_run_at_a_speed_that_vanishes_at_the_start_inverts_to_the_closed_form():
    # r(t) = R (cos t², sin t²): speed 2 R t, zero at t = 0 (where Newton alone would divide by
    # zero); arc length R t², so t(s) = √(s / R).
    def speed(t):
        return 2.0 * R * np.abs(t)

    grid = np.linspace(0.0, 2.0, 9)
    arc = cumulative_arc_length(speed, grid, 8)
    assert np.allclose(arc, R * grid**2, rtol=0, atol=1e-11)
    s = np.linspace(0.0, arc[-1], 301)
    t = parameter_at_arc_length(speed, grid, arc, s, 8)
    assert np.max(np.abs(t - np.sqrt(s / R))) < 1e-12
    # Beyond the ends: clipped to the curve.
    assert np.allclose(parameter_at_arc_length(speed, grid, arc, [-1.0, arc[-1] + 1.0], 8), [0.0, 2.0])


def test_a_helix_with_a_wildly_uneven_grid_inverts_to_its_constant_speed():
    # r(t) = (R cos t, R sin t, c t): speed √(R² + c²) everywhere; grid intervals from 1e-3 to 2.
    c = 7.0
    v = np.hypot(R, c)
    grid = np.concatenate(([0.0], np.cumsum(np.geomspace(1e-3, 2.0, 12))))
    arc = cumulative_arc_length(lambda t: np.full_like(t, v), grid, 10)
    s = np.linspace(0.0, arc[-1], 97)
    t = parameter_at_arc_length(lambda t: np.full_like(t, v), grid, arc, s, 10)
    assert np.max(np.abs(t * v - s)) < 1e-12

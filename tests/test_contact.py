"""Issue 5: the roll contact against closed-form Winkler-foundation forces."""

import math

import numpy as np
import pytest

from tapeplan.robot.contact import RollContact, contact_wrench


def _plate(dx=0.05e-3, dy=1e-3, half_x=8e-3, half_y=40e-3):
    xs = np.arange(-half_x, half_x + 1e-12, dx)
    ys = np.arange(-half_y + 0.5 * dy, half_y, dy)  # no vertex on the roll's end planes
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    return pts, np.full(len(pts), dx * dy)


@pytest.mark.parametrize("depth_mm", [0.2, 0.5, 1.0])
def test_static_press_of_a_plate_gives_the_winkler_force(depth_mm):
    """Plate z = 0 (normal +z) pressed by δ onto a roll along y, axis at height h = R − δ.
    The layer pushes radially with k·d, d = R − r, r = √(x² + h²) the distance from the
    axis, so F_z = k L ∫ (R − r) h/r dx = 2 k L h (R asinh(b/h) − b), b = √(R² − h²)."""
    R, L, k = 0.015, 0.060, 0.06e9
    roll = RollContact(radius=R, length=L, stiffness=k, damping=0.0, rolling_resistance=0.0)
    pts, areas = _plate()
    delta = depth_mm / 1000
    T_ot = np.eye(4)
    T_ot[2, 3] = R - delta  # the roll axis above the plate; T's z (into the roll) is +z of O
    f, m, fn, n, deepest = contact_wrench(roll, pts, areas, T_ot, np.zeros(3), np.zeros(3))
    h = R - delta
    b = math.sqrt(R**2 - h**2)
    exact = 2 * k * L * h * (R * math.asinh(b / h) - b)
    # The part is pushed away from the roll: −z in O; F_n sums the pressures' magnitudes.
    assert f[2] < 0 and fn >= -f[2]
    assert -f[2] == pytest.approx(exact, rel=2e-3)
    assert abs(f[0]) < 1e-9 * exact and abs(f[1]) < 1e-9 * exact
    assert np.abs(m).max() < 1e-6  # symmetric: no torque about O (under the roll's middle)
    assert deepest == pytest.approx(delta, abs=1e-9)


def test_damping_and_rolling_resistance():
    R, L = 0.015, 0.060
    pts, areas = _plate()
    T_ot = np.eye(4)
    T_ot[2, 3] = R - 0.0005
    base = RollContact(R, L, 0.06e9, 0.0, 0.0)
    f0 = contact_wrench(base, pts, areas, T_ot, np.zeros(3), np.zeros(3))[0]
    damped = RollContact(R, L, 0.06e9, 1e6, 0.0)
    # The part moving towards the roll (+z in O) at 1 mm/s presses more.
    f1 = contact_wrench(damped, pts, areas, T_ot, np.array([0, 0, 1e-3]), np.zeros(3))[0]
    assert -f1[2] > -f0[2]
    rolling = RollContact(R, L, 0.06e9, 0.0, 0.1)
    f2, _, fn, _, _ = contact_wrench(rolling, pts, areas, T_ot, np.array([0.03, 0, 0]), np.zeros(3))
    assert f2[0] == pytest.approx(-0.1 * fn, rel=1e-6)  # against the motion, μ_r F_n

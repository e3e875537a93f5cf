"""Contact of the part's mesh with the compliant draping roll (for ``tapeplan simulate``).

The roll is a cylinder of radius R and length L about T's y axis, its compliant layer a
Winkler foundation: each mesh vertex inside the cylinder pushes back with the pressure
k_w·d + c_w·ḋ (d its depth below the roll surface, ḋ the rate of it) over its share of
the surface (a third of its faces' area).  So tessellation, smoothing and tracking errors
show up as force variations, as they would on the robot.  The roll turns freely: the
only tangential force is the rolling resistance μ_r·F_n against the circumferential
motion.  SI: m, N, s; T-frame coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .mesh import SurfaceMesh


@dataclass(frozen=True)
class RollContact:
    """The roll's geometry and layer (SI): k_w in N/m³ (pressure per depth), c_w in N·s/m³."""

    radius: float
    length: float
    stiffness: float
    damping: float
    rolling_resistance: float


def roll_contact(cell) -> RollContact:
    r = cell.roll
    return RollContact(radius=r.radius_mm / 1000, length=r.length_mm / 1000,
                       stiffness=r.layer_stiffness_n_per_mm3 * 1e9, damping=r.layer_damping_ns_per_mm3 * 1e9,
                       rolling_resistance=r.rolling_resistance)


def vertex_areas(mesh: SurfaceMesh) -> np.ndarray:
    """A third of the area of each vertex's faces (mm²)."""
    tri = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    out = np.zeros(len(mesh.vertices))
    np.add.at(out, mesh.faces.ravel(), np.repeat(area / 3.0, 3))
    return out


@njit(cache=True)
def _wrench(points, areas, R, v_lin, omega, radius, half_length, k, c, mu):
    """Force and torque (about T's origin) on the part, in T coordinates; also F_n, contacts, depth.

    ``points`` (n,3) in the part's frame; R (3×3), v_lin: the part's pose in T
    (x_T = R p + v_lin); ``omega``/velocity of the part in T: point velocity = v + ω × x.
    """
    force = np.zeros(3)
    torque = np.zeros(3)
    normal_total = 0.0
    n_contact = 0
    deepest = 0.0
    circ = np.zeros(3)
    vel_sum = np.zeros(3)
    for i in range(points.shape[0]):
        x = R @ points[i] + v_lin[:3]
        if abs(x[1]) > half_length:
            continue
        r = np.sqrt(x[0] * x[0] + x[2] * x[2])
        d = radius - r
        if d <= 0.0 or r == 0.0:
            continue
        radial = np.array([x[0] / r, 0.0, x[2] / r])
        vel = v_lin[3:] + np.cross(omega, x)
        ddot = -(radial @ vel)
        p = k * d + c * ddot
        if p <= 0.0:  # the layer only pushes
            continue
        f = p * areas[i] * radial
        force += f
        torque += np.cross(x, f)
        normal_total += p * areas[i]
        n_contact += 1
        deepest = max(deepest, d)
        vel_sum += vel * (p * areas[i])
        circ += np.cross(np.array([0.0, 1.0, 0.0]), radial) * (p * areas[i])
    if mu > 0.0 and normal_total > 0.0:
        # rolling resistance at the pressure centroid, against its circumferential velocity
        t_dir = circ / max(np.sqrt(circ @ circ), 1e-300)
        vt = (vel_sum / normal_total) @ t_dir
        if abs(vt) > 1e-9:
            ft = -np.sign(vt) * mu * normal_total * t_dir
            force += ft
    return force, torque, normal_total, n_contact, deepest


def contact_wrench(contact: RollContact, points_o: np.ndarray, areas_m2: np.ndarray, T_ot: np.ndarray,
                   v_o: np.ndarray, omega_o: np.ndarray):
    """The roll's wrench on the part in O coordinates about O's origin (f, m in N, N·m), F_n (N),
    the number of vertices in contact and the deepest penetration (m).

    ``points_o`` (m) and ``areas_m2`` are the candidate vertices (those near the roll);
    ``T_ot`` the pose of T in O; ``v_o``, ``omega_o`` the part's velocity (of O's
    origin) and angular velocity, in O coordinates.
    """
    R_to = T_ot[:3, :3].T                      # O → T rotation
    t = -R_to @ T_ot[:3, 3]                    # O's origin in T
    v_t = R_to @ v_o
    w_t = R_to @ omega_o
    # a point x (in T) of the part moves with v_O + ω × (x − t) = (v_O − ω × t) + ω × x
    f, m_t, fn, n, deepest = _wrench(np.ascontiguousarray(points_o), areas_m2, np.ascontiguousarray(R_to),
                                     np.concatenate((t, v_t - np.cross(w_t, t))), w_t, contact.radius,
                                     0.5 * contact.length, contact.stiffness, contact.damping,
                                     contact.rolling_resistance)
    # torque about O's origin: m_O = m_T − t × f (T coordinates), then to O coordinates
    m_o = m_t - np.cross(t, f)
    return R_to.T @ f, R_to.T @ m_o, fn, n, deepest

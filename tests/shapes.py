"""Meshes with known geometry for the tests (mm)."""

from __future__ import annotations

import math

import numpy as np

from tapeplan.geometry.mesh import prepare_mesh


def _rings(radii, heights, sections):
    """Vertices of stacked rings (angles 2πk/N) and their quad-split faces, CCW outward."""
    a = 2 * math.pi * np.arange(sections) / sections
    verts = np.concatenate([np.column_stack((r * np.cos(a), r * np.sin(a), np.full(sections, z)))
                            for r, z in zip(radii, heights)])
    faces = []
    for j in range(len(heights) - 1):
        for k in range(sections):
            v00 = j * sections + k
            v01 = j * sections + (k + 1) % sections
            v10 = (j + 1) * sections + k
            v11 = (j + 1) * sections + (k + 1) % sections
            faces += [(v00, v01, v11), (v00, v11, v10)]
    return verts, np.array(faces)


def prism_cylinder(radius=80.0, sections=200, height=400.0, rings=41):
    """Open prism tube around z, z in [0, height]; vertex angles 2πk/N."""
    z = np.linspace(0.0, height, rings)
    v, f = _rings(np.full(rings, radius), z, sections)
    return prepare_mesh(v, f)


def prism_cone(r0=120.0, r1=40.0, height=240.0, sections=200, rings=41):
    """Open prism cone frustum: radius r0 at z = 0 to r1 at z = height."""
    z = np.linspace(0.0, height, rings)
    v, f = _rings(r0 + (r1 - r0) * z / height, z, sections)
    return prepare_mesh(v, f)


def develop_cylinder(points, radius, sections):
    """Isometric development (u, z) of points on the prism cylinder, seen from outside."""
    ang = np.unwrap(np.arctan2(points[:, 1], points[:, 0]))
    step = 2 * math.pi / sections
    k = np.floor(ang / step + 1e-12)
    v0 = np.column_stack((radius * np.cos(k * step), radius * np.sin(k * step)))
    chord = 2 * radius * math.sin(step / 2)
    return np.column_stack((k * chord + np.linalg.norm(points[:, :2] - v0, axis=1), points[:, 2]))


def develop_cone(points, r0, r1, height, sections):
    """Isometric development of points on the prism cone: polar (ρ, kγ + ψ) about the apex."""
    z_apex = r0 * height / (r0 - r1)
    apex = np.array([0.0, 0.0, z_apex])
    step = 2 * math.pi / sections
    ang = np.unwrap(np.arctan2(points[:, 1], points[:, 0]))
    k = np.floor(ang / step + 1e-12)
    base = lambda kk: np.column_stack((r0 * np.cos(kk * step), r0 * np.sin(kk * step), np.zeros(len(kk))))
    e0 = base(k) - apex
    e1 = base(k + 1) - apex
    gamma = math.acos(float(np.dot(e0[0], e1[0]) / np.linalg.norm(e0[0]) / np.linalg.norm(e1[0])))
    r = points - apex
    rho = np.linalg.norm(r, axis=1)
    cosang = np.einsum("ij,ij->i", r, e0) / rho / np.linalg.norm(e0, axis=1)
    psi = np.arccos(np.clip(cosang, -1, 1))
    phi = k * gamma + psi
    return np.column_stack((rho * np.cos(phi), rho * np.sin(phi)))


def height_field(nx=60, ny=45, size=(240.0, 180.0), jitter=0.3, seed=7, closed=False):
    """A doubly curved, irregularly jittered freeform surface z = h(x, y), open."""
    rng = np.random.default_rng(seed)
    xs = np.linspace(-size[0] / 2, size[0] / 2, nx)
    ys = np.linspace(-size[1] / 2, size[1] / 2, ny)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    dx, dy = xs[1] - xs[0], ys[1] - ys[0]
    inner = np.zeros_like(X, dtype=bool)
    inner[1:-1, 1:-1] = True
    X = X + inner * rng.uniform(-jitter, jitter, X.shape) * dx
    Y = Y + inner * rng.uniform(-jitter, jitter, Y.shape) * dy
    Z = (60 * np.exp(-((X / 110) ** 2 + (Y / 80) ** 2)) + 12 * np.exp(-(((X - 50) / 40) ** 2 + ((Y + 30) / 35) ** 2))
         + 0.0008 * X * Y)
    verts = np.column_stack((X.ravel(), Y.ravel(), Z.ravel()))
    faces = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            faces += [(a, b, c), (a, c, d)] if (i + j) % 2 == 0 else [(a, b, d), (b, c, d)]
    return prepare_mesh(verts, np.array(faces))


def _circle_frame(x0, t0, kg, radius):
    """Angular radius ρ, axis c, in-plane unit a and tangent t0 of a constant-κg sphere curve."""
    n = x0 / np.linalg.norm(x0)
    t0 = t0 - (t0 @ n) * n
    t0 = t0 / np.linalg.norm(t0)
    rho = math.atan2(1.0, kg * radius)
    c = math.cos(rho) * n + math.sin(rho) * np.cross(n, t0)
    return rho, c, (n - math.cos(rho) * c) / math.sin(rho), t0


def sphere_circle(x0, t0, kg, s, radius=100.0):
    """Point at arc length s on the sphere curve of constant geodesic curvature kg (1/mm).

    A small circle of angular radius ρ = arccot(kg R) about c = cos ρ x̂0 + sin ρ (x̂0 × t0),
    turning left seen from outside; kg = 0 is the great circle.
    """
    rho, c, a, t0 = _circle_frame(x0, t0, kg, radius)
    phi = np.asarray(s)[..., None] / (radius * math.sin(rho))
    return radius * (math.cos(rho) * c + math.sin(rho) * (np.cos(phi) * a + np.sin(phi) * t0))


def sphere_circle_tangent(x0, t0, kg, s, radius=100.0):
    """Unit tangent at arc length s of :func:`sphere_circle`."""
    rho, c, a, t0 = _circle_frame(x0, t0, kg, radius)
    phi = s / (radius * math.sin(rho))
    return -math.sin(phi) * a + math.cos(phi) * t0

"""The smooth surface model (tapeplan.geometry.smooth_surface, smooth_trace) against closed forms.

Sphere: great and small circles (exact); prism cylinder: the development of the true
cylinder (exact); plane: the planar path itself; plus boundaries, non-manifold edges,
vertices, edges and the iteration cap.  The sphere bounds are the acceptance targets:
5× better than the exact polyhedral straightest geodesic, which potpourri3d puts
0.49 / 0.25 / 0.12 mm off the great circle after 250 mm on these icospheres.
"""

import functools
import math

import numpy as np
import pytest
import trimesh

from tapeplan.geometry.mesh import barycentric, prepare_mesh
from tapeplan.geometry.planar import planar_path_from_pieces
from tapeplan.geometry.smooth_surface import build_smooth_geometry, fitted_vertex_normals, phong_coefficients
from tapeplan.geometry.smooth_trace import transfer_tangent
from tapeplan.geometry.surface_models import surface_model
from tapeplan.geometry.trace_types import BOUNDARY, ITERATION_CAP, NON_MANIFOLD, OK, SurfaceStart
from shapes import sphere_circle, sphere_circle_tangent, prism_cylinder

R_SPHERE = 100.0  # mm
LENGTH = 250.0  # mm
#: Acceptance targets (mm) for a 250 mm trace on icosphere(subdivisions, radius=100).
TARGET_MM = {4: 0.098, 5: 0.05, 6: 0.024}
#: A regression guard well inside the targets: this implementation measured at most
#: 1.1e-3 / 1.8e-4 / 7.7e-6 mm over the starts below; ~5× headroom.
MEASURED_MM = {4: 5e-3, 5: 1e-3, 6: 5e-5}
KG_SMALL_CIRCLE = 1.0 / (R_SPHERE * math.tan(math.radians(60)))  # angular radius ρ = 60°
FLAT_TOL_MM = 1e-9
#: Mixed line / arc / clothoid tape, 340 mm, turning both ways (as the flat model's tests).
MIXED = planar_path_from_pieces([60, 100, 80, 100], [0, 1 / 150, 1 / 150, 0], [0, 1 / 150, -0.01, -0.005])


# ----------------------------------------------------------------------------- helpers


def start_at(mesh, point, direction):
    """SurfaceStart at the surface point closest to ``point``, direction in that face's plane."""
    face, q, _ = mesh.closest_point(point)
    n = mesh.face_normals[face]
    d = np.asarray(direction, float)
    d = d - (d @ n) * n
    return SurfaceStart(face, q, d / np.linalg.norm(d))


@functools.lru_cache(maxsize=None)
def smooth_surface(mesh):
    """The mesh's smooth surface model, built once per mesh (meshes hash by identity)."""
    return surface_model(mesh, "smooth")


@functools.lru_cache(maxsize=None)
def icosphere_mesh(subdivisions):
    """icosphere(subdivisions, radius=100) with its smooth patches built."""
    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=R_SPHERE)
    mesh = prepare_mesh(ico.vertices, ico.faces)
    smooth_surface(mesh)  # build the patches outside the timed traces
    return mesh


@pytest.fixture(scope="module", params=[4, 5, 6])
def icosphere(request):
    return request.param, icosphere_mesh(request.param)


def sphere_starts(mesh, n=4, seed=0):
    """Random start points and directions, not aligned with the icosphere's symmetry."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        x = rng.normal(size=3)
        out.append(start_at(mesh, R_SPHERE * x / np.linalg.norm(x), rng.normal(size=3)))
    return out


def trace_error_on_sphere(mesh, kg, start, length=LENGTH):
    """End error (mm) against the exact curve from the trace's own (smooth) start, and the result."""
    path = planar_path_from_pieces([length], [kg], [kg])
    res = smooth_surface(mesh).trace(path, start, np.linspace(0.0, length, 26))
    assert res.status == OK
    ref = sphere_circle(res.points[0], res.tangents[0], kg, res.p)
    return np.linalg.norm(res.points - ref, axis=1).max(), res


def jittered_plane(n=30, size=150.0, jitter=0.25, seed=3, tilt=(0.3, -0.2)):
    """Irregular triangulation of a tilted plane z = a x + b y, square [0, size]²; (mesh, normal)."""
    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    inner = np.zeros_like(X, dtype=bool)
    inner[1:-1, 1:-1] = True
    h = g[1] - g[0]
    X = X + inner * rng.uniform(-jitter, jitter, X.shape) * h
    Y = Y + inner * rng.uniform(-jitter, jitter, X.shape) * h
    mesh, normal = _grid_mesh(X, Y, tilt)
    assert np.all(mesh.face_normals @ normal > 1 - 1e-12)  # irregular, but no folded triangle
    return mesh, normal


def regular_plane(n=21, size=100.0, tilt=(0.0, 0.0)):
    """Regular grid of a plane, every square split along the same diagonal."""
    g = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    return _grid_mesh(X, Y, tilt, alternate=False)


def _grid_mesh(X, Y, tilt, alternate=True):
    nx, ny = X.shape
    Z = tilt[0] * X + tilt[1] * Y
    verts = np.column_stack((X.ravel(), Y.ravel(), Z.ravel()))
    faces = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            faces += [(a, b, c), (a, c, d)] if (not alternate or (i + j) % 2 == 0) else [(a, b, d), (b, c, d)]
    normal = np.array([-tilt[0], -tilt[1], 1.0]) / math.sqrt(1 + tilt[0] ** 2 + tilt[1] ** 2)
    return prepare_mesh(verts, np.array(faces)), normal


def planar_reference(path, p, origin, direction, normal):
    """The planar path placed in 3D: origin, +x along ``direction``, +y = normal × direction."""
    x = direction / np.linalg.norm(direction)
    y = np.cross(normal, x)
    xy = path.position(p)
    return origin + xy[:, :1] * x + xy[:, 1:] * y


# ----------------------------------------------------------------------------- patches


def test_phong_coefficients_are_the_phong_patch():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(5, 3, 3)) * 10
    n = rng.normal(size=(5, 3, 3))
    n /= np.linalg.norm(n, axis=2)[..., None]
    coef = phong_coefficients(P, n, alpha=0.5)
    for u, v in rng.uniform(0, 0.5, size=(10, 2)):
        b = np.array([1 - u - v, u, v])
        p = np.einsum("i,fij->fj", b, P)
        direct = p + 0.5 * np.einsum("i,fi,fij->fj", b, np.einsum("fij,fij->fi", P - p[:, None], n), n)
        mono = (coef[:, 0] + coef[:, 1] * u + coef[:, 2] * v
                + coef[:, 3] * u * u + coef[:, 4] * u * v + coef[:, 5] * v * v)
        assert np.abs(direct - mono).max() < 1e-12


def test_neighbouring_patches_agree_on_the_shared_edge():
    mesh = prism_cylinder(80.0, 40, height=100, rings=6)
    coef = build_smooth_geometry(mesh).coef
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    sigma = lambda f, uv: coef[f, 0] + coef[f, 1] * uv[0] + coef[f, 2] * uv[1] + coef[f, 3] * uv[0] ** 2 \
        + coef[f, 4] * uv[0] * uv[1] + coef[f, 5] * uv[1] ** 2
    worst = 0.0
    for f in range(0, mesh.n_faces, 7):
        for e in range(3):
            g = mesh.neighbors[f, e]
            if g < 0:
                continue
            va, vb = mesh.faces[f, e], mesh.faces[f, (e + 1) % 3]
            ja, jb = (int(np.flatnonzero(mesh.faces[g] == v)[0]) for v in (va, vb))
            for w in (0.2, 0.5, 0.9):
                xf = sigma(f, (1 - w) * corner[e] + w * corner[(e + 1) % 3])
                xg = sigma(g, (1 - w) * corner[ja] + w * corner[jb])
                worst = max(worst, np.linalg.norm(xf - xg))
    assert worst < 1e-12


def test_fitted_normals_beat_angle_weighted_on_a_sphere():
    ico = trimesh.creation.icosphere(subdivisions=4, radius=R_SPHERE)
    mesh = prepare_mesh(ico.vertices, ico.faces)
    exact = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1)[:, None]
    err = lambda n: np.arccos(np.clip(np.einsum("ij,ij->i", n, exact), -1, 1)).max()
    assert err(fitted_vertex_normals(mesh)) < err(mesh.vertex_normals) / 30


def test_transfer_tangent_keeps_the_angle_to_the_edge():
    edge = np.array([1.0, 0, 0])
    n_f, n_g = np.array([0, 0, 1.0]), np.array([0, -math.sin(0.2), math.cos(0.2)])
    t = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    tg = transfer_tangent(t, edge, n_f, n_g)
    assert abs(tg @ edge - t @ edge) < 1e-15 and abs(tg @ n_g) < 1e-15 and abs(np.linalg.norm(tg) - 1) < 1e-15


# ----------------------------------------------------------------------------- sphere


def test_sphere_geodesic_is_the_great_circle(icosphere):
    sub, mesh = icosphere
    errors = [trace_error_on_sphere(mesh, 0.0, s)[0] for s in sphere_starts(mesh)]
    assert max(errors) < TARGET_MM[sub]
    assert max(errors) < MEASURED_MM[sub], errors


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_constant_kappa_is_the_small_circle(icosphere, sign):
    sub, mesh = icosphere
    errors = [trace_error_on_sphere(mesh, sign * KG_SMALL_CIRCLE, s)[0]
              for s in sphere_starts(mesh, seed=5 if sign > 0 else 6)]
    assert max(errors) < TARGET_MM[sub]
    assert max(errors) < MEASURED_MM[sub], errors


def test_curvature_jumps_between_pieces_on_the_sphere(icosphere):
    """Line, left arc, right arc: κg jumps at the breakpoints; exact by chaining small circles."""
    sub, mesh = icosphere
    lengths, kappas = [70.0, 90.0, 90.0], [0.0, 2 * KG_SMALL_CIRCLE, -KG_SMALL_CIRCLE]
    path = planar_path_from_pieces(lengths, kappas, kappas)
    start = sphere_starts(mesh, n=1, seed=11)[0]
    res = smooth_surface(mesh).trace(path, start, path.breakpoints())
    assert res.status == OK
    x, t = res.points[0], res.tangents[0]
    for i, (length, kg) in enumerate(zip(lengths, kappas)):
        x, t = sphere_circle(x, t, kg, length), sphere_circle_tangent(x, t, kg, length)
        assert np.linalg.norm(res.points[i + 1] - x) < MEASURED_MM[sub]


def test_sphere_samples_are_consistent(icosphere):
    sub, mesh = icosphere
    start = sphere_starts(mesh, n=1, seed=9)[0]
    _, res = trace_error_on_sphere(mesh, KG_SMALL_CIRCLE, start)
    radial = res.points / np.linalg.norm(res.points, axis=1)[:, None]
    assert np.abs(np.linalg.norm(res.points, axis=1) - R_SPHERE).max() < MEASURED_MM[sub]
    assert np.abs(np.linalg.norm(res.tangents, axis=1) - 1).max() < 1e-12
    assert np.abs(np.einsum("ij,ij->i", res.tangents, res.normals)).max() < 1e-9
    assert np.arccos(np.clip(np.einsum("ij,ij->i", res.normals, radial), -1, 1)).max() < 1e-3
    assert res.p[-1] == res.end_p == LENGTH
    assert np.all(np.diff(res.node_p) >= 0) and res.node_p[0] == 0 and res.node_p[-1] == LENGTH
    assert len(res.node_p) == res.faces_crossed + 2
    # Every sample lies on the patch over the face reported for it: its projection on the
    # face plane is inside the triangle (up to the tilt of the vertex normals, ~1e-3).
    bary = np.array([barycentric(mesh, f, x) for f, x in zip(res.faces, res.points)])
    assert bary.min() > -1e-2


def test_start_on_a_sphere_vertex(icosphere):
    sub, mesh = icosphere
    v = 17
    d = np.cross(mesh.vertex_normals[v], [0.3, 0.5, 0.8])
    start = start_at(mesh, mesh.vertices[v], d)
    err, res = trace_error_on_sphere(mesh, KG_SMALL_CIRCLE, start)
    assert np.linalg.norm(res.points[0] - mesh.vertices[v]) < 1e-12
    assert err < MEASURED_MM[sub]


@pytest.mark.parametrize("kg", [0.0, KG_SMALL_CIRCLE])
def test_starts_on_vertices_along_edges(kg):
    """From vertices exactly along mesh edges, some of them on great-circle chains of edges.

    On those chains both patches turn a curve tangent to the edge towards each other
    (the edge attracts it): the trace must slide along the edge, not bounce between
    the two faces in ever shorter hops (without sliding: 1362 transitions in 10 mm and
    ITERATION_CAP for the first two cases).
    """
    mesh = icosphere_mesh(3)  # 1,280 faces, 15 mm edges: strong kinks between patches
    rng = np.random.default_rng(0)
    cases = [(185, 713, 2), (201, 73, 2), (176, 740, 2)]
    cases += [(int(v), int(mesh.vertex_faces(v)[0]), 1 + int(rng.integers(2))) for v in rng.choice(642, 10)]
    worst = 0.0
    for v, f, corner in cases:
        iv = int(np.flatnonzero(mesh.faces[f] == v)[0])
        w = mesh.faces[f, (iv + corner) % 3]
        start = SurfaceStart(f, mesh.vertices[v], _unit(mesh.vertices[w] - mesh.vertices[v]))
        err, res = trace_error_on_sphere(mesh, kg, start)  # asserts status OK
        assert res.faces_crossed < 5 * LENGTH / mesh.mean_edge_length
        worst = max(worst, err)
    assert worst < ALONG_EDGES_TOL_MM


#: Measured ≤ 0.017 mm from the vertices of icosphere(3) along their edges (flat model: 3.6 mm).
ALONG_EDGES_TOL_MM = 0.03


def _unit(x):
    return x / np.linalg.norm(x)


# ----------------------------------------------------------------------------- cylinder

R_CYL, N_CYL = 80.0, 200


@pytest.fixture(scope="module")
def cylinder():
    return prism_cylinder(R_CYL, N_CYL, height=400, rings=41)


def develop_true_cylinder(points):
    """Isometric development (R θ, z) of the smooth cylinder, seen from outside."""
    return np.column_stack((R_CYL * np.unwrap(np.arctan2(points[:, 1], points[:, 0])), points[:, 2]))


def development_error(res, path):
    """Largest distance (mm) of the developed trace from the planar path, aligned at the start."""
    dev = develop_true_cylinder(res.points)
    x0, t0 = res.points[0], res.tangents[0]
    r0 = np.hypot(x0[0], x0[1])
    t = np.array([(-x0[1] * t0[0] + x0[0] * t0[1]) / r0, t0[2]])  # (dθ R, dz) direction
    th = math.atan2(t[1], t[0])
    rot = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    return np.linalg.norm((dev - dev[0]) @ rot.T - path.position(res.p), axis=1).max()


#: The Phong surface of the 200-section prism is the cylinder to ~2e-6 mm; measured 3.7e-6 mm
#: development error (the flat model: 0.01 mm, the chord sag).
CYL_TOL_MM = 2e-5


@pytest.mark.parametrize("path", [planar_path_from_pieces([250.0], [0.0], [0.0]), MIXED], ids=["helix", "mixed"])
def test_cylinder_development_is_the_planar_path(cylinder, path):
    a = 0.37 * 2 * math.pi / N_CYL
    start = start_at(cylinder, [R_CYL * math.cos(a), R_CYL * math.sin(a), 60.0], [-math.sin(a), math.cos(a), 0.45])
    res = smooth_surface(cylinder).trace(path, start, np.linspace(0, path.total_length, 100))
    assert res.status == OK
    assert development_error(res, path) < CYL_TOL_MM
    assert np.abs(np.hypot(res.points[:, 0], res.points[:, 1]) - R_CYL).max() < 1e-5


def test_cylinder_along_a_generator_through_vertices(cylinder):
    """Start on a vertex and run exactly along the axial edges: the line x, y = const."""
    v = 5 * N_CYL + 3
    start = start_at(cylinder, cylinder.vertices[v], [0, 0, 1])
    path = planar_path_from_pieces([200.0], [0.0], [0.0])
    res = smooth_surface(cylinder).trace(path, start, np.linspace(0, 200, 41))
    assert res.status == OK
    assert np.abs(res.points[:, :2] - cylinder.vertices[v, :2]).max() < 1e-9
    assert np.abs(res.points[:, 2] - cylinder.vertices[v, 2] - res.p).max() < 1e-9
    assert res.faces_crossed < 100  # no ping-pong between the faces on either side


def test_helix_off_the_open_end_stops_at_the_boundary(cylinder):
    psi = math.radians(30)  # heading above the circumferential direction
    z0 = 360.0
    start = start_at(cylinder, [0.0, R_CYL, z0], [-math.cos(psi), 0.0, math.sin(psi)])
    path = planar_path_from_pieces([250.0], [0.0], [0.0])
    res = smooth_surface(cylinder).trace(path, start, np.linspace(0, 250, 51))
    assert res.status == BOUNDARY
    expected = (400.0 - res.points[0, 2]) / res.tangents[0, 2]  # a helix climbs at a constant rate
    assert abs(res.end_p - expected) < 1e-5
    assert res.p[-1] == res.end_p and abs(res.points[-1, 2] - 400.0) < 1e-6
    assert np.all(res.p[:-1] < res.end_p) and len(res.p) == np.sum(np.linspace(0, 250, 51) < res.end_p) + 1


# ----------------------------------------------------------------------------- torus

TORUS_A, TORUS_B = 80.0, 30.0  # mm, major and minor radius
TORUS_TOL_MM = 0.01  # measured ≤ 0.0044 mm on torus(192, 96) over 10 starts; flat: ≤ 0.54 mm


def torus_frame(u, v):
    """Point, σ_u, σ_v, σ_uu, σ_uv, σ_vv of the torus ((A + B cos v) cos u, (A + B cos v) sin u, B sin v)."""
    r = TORUS_A + TORUS_B * math.cos(v)
    cu, su, cv, sv = math.cos(u), math.sin(u), math.cos(v), math.sin(v)
    B = TORUS_B
    return (np.array([r * cu, r * su, B * sv]), np.array([-r * su, r * cu, 0.0]),
            np.array([-B * sv * cu, -B * sv * su, B * cv]), np.array([-r * cu, -r * su, 0.0]),
            np.array([B * sv * su, -B * sv * cu, 0.0]), np.array([-B * cv * cu, -B * cv * su, -B * sv]))


def torus_reference(path, x0, t0):
    """End point of eq. (14) on the exact torus from x0 along t0, integrated by scipy (rtol 1e-12)."""
    from scipy.integrate import solve_ivp

    u0 = math.atan2(x0[1], x0[0])
    v0 = math.atan2(x0[2], math.hypot(x0[0], x0[1]) - TORUS_A)

    def accel(p, y):
        _, su, sv, suu, suv, svv = torus_frame(y[0], y[1])
        J = np.column_stack((su, sv))
        t = J @ y[2:]
        n = np.cross(su, sv)
        n /= np.linalg.norm(n)
        g = float(path.curvature(p)) * np.cross(n, t) - (suu * y[2] ** 2 + 2 * suv * y[2] * y[3] + svv * y[3] ** 2)
        return np.concatenate((y[2:], np.linalg.solve(J.T @ J, J.T @ g)))

    _, su, sv, *_ = torus_frame(u0, v0)
    J = np.column_stack((su, sv))
    ds = np.linalg.solve(J.T @ J, J.T @ t0)
    y = np.array([u0, v0, *(ds / np.linalg.norm(J @ ds))])
    bp = path.breakpoints()
    for a, b in zip(bp[:-1], bp[1:]):
        y = solve_ivp(accel, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    return torus_frame(y[0], y[1])[0]


@functools.lru_cache(maxsize=None)
def torus_mesh():
    t = trimesh.creation.torus(major_radius=TORUS_A, minor_radius=TORUS_B, major_sections=192, minor_sections=96)
    return prepare_mesh(t.vertices, t.faces)


@pytest.mark.parametrize("seed", range(4))
def test_torus_against_the_exact_torus(seed):
    """Negative and positive Gaussian curvature: compare with eq. (14) on the analytic torus."""
    mesh = torus_mesh()
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2 * math.pi, 2)
    r = TORUS_A + TORUS_B * math.cos(v)
    start = start_at(mesh, [r * math.cos(u), r * math.sin(u), TORUS_B * math.sin(v)], rng.normal(size=3))
    path = MIXED if seed % 2 else planar_path_from_pieces([140.0], [0.0], [0.0])
    res = smooth_surface(mesh).trace(path, start, np.array([0.0, path.total_length]))
    assert res.status == OK
    ref = torus_reference(path, res.points[0], res.tangents[0])
    assert np.linalg.norm(res.points[-1] - ref) < TORUS_TOL_MM


# ----------------------------------------------------------------------------- plane


def test_plane_reproduces_the_planar_path():
    mesh, normal = jittered_plane(n=50, size=400.0)
    x = np.array([40.0, 120.0, 0.0])
    x[2] = 0.3 * x[0] - 0.2 * x[1]
    start = start_at(mesh, x, [1.0, 0.1, 0.0])
    path = MIXED
    p = np.linspace(0, path.total_length, 171)
    res = smooth_surface(mesh).trace(path, start, p)
    assert res.status == OK and res.faces_crossed > 50
    ref = planar_reference(path, p, start.point, start.direction, normal)
    assert np.abs(res.points - ref).max() < FLAT_TOL_MM
    heading = path.heading(p)
    xa = start.direction
    ref_t = np.cos(heading)[:, None] * xa + np.sin(heading)[:, None] * np.cross(normal, xa)
    assert np.abs(res.tangents - ref_t).max() < 1e-9
    assert np.abs(res.normals - normal).max() < 1e-12


@pytest.mark.parametrize("case", ["along_edges", "diagonal_along_edges", "across_through_vertices",
                                  "from_vertex", "from_edge_outward", "grazing_then_along_edge"])
def test_plane_vertices_and_edges(case):
    """Paths through vertices, along edges, from a vertex or an edge, grazing an edge line."""
    mesh, normal = regular_plane(n=21, size=100.0)  # 5 mm grid, diagonals (i, j)→(i+1, j+1)
    path = planar_path_from_pieces([40.0], [0.0], [0.0])
    face = None
    if case == "along_edges":
        x, d = [20.0, 35.0, 0], [1.0, 0, 0]
    elif case == "diagonal_along_edges":
        x, d = [12.5, 12.5, 0], [1.0, 1.0, 0]  # mid-diagonal, then vertex after vertex
    elif case == "across_through_vertices":
        x, d = [10.0, 20.0, 0], [2.0, 1.0, 0]  # through the vertices (10 + 10k, 20 + 5k)
    elif case == "from_vertex":
        x, d = [50.0, 50.0, 0], [math.cos(2.0), math.sin(2.0), 0]
    elif case == "from_edge_outward":
        # On the grid line y = 50, in the face above it, heading down out of that face.
        x, d = [42.0, 50.0, 0], [0.3, -1.0, 0]
        face = mesh.closest_point([42.0, 50.5, 0])[0]
    else:
        # Half circle of radius 20 about (22, 50): its top touches the grid line y = 70
        # between two vertices; then it runs along that line.
        x, d = [22.0, 30.0, 0], [1.0, 0, 0]
        path = planar_path_from_pieces([math.pi * 20.0, 15.0], [1 / 20, 0.0], [1 / 20, 0.0])
    x, d = np.asarray(x, float), np.asarray(d, float) / np.linalg.norm(d)
    start = start_at(mesh, x, d) if face is None else SurfaceStart(face, x, d)
    p = np.linspace(0, path.total_length, 61)
    res = smooth_surface(mesh).trace(path, start, p)
    assert res.status == OK
    ref = planar_reference(path, p, x, d, normal)
    assert np.abs(res.points - ref).max() < FLAT_TOL_MM
    assert res.faces_crossed < 100  # no ping-pong along edges or around vertices
    if case in ("diagonal_along_edges", "across_through_vertices"):
        assert res.vertex_hits >= 4


def test_plane_boundary_returns_where_the_path_leaves():
    mesh, normal = jittered_plane(tilt=(0.0, 0.0))
    start = start_at(mesh, [100.0, 60.0, 0], [1.0, 0.2, 0])
    path = planar_path_from_pieces([20.0, 60.0], [0.0, 1 / 80], [0.0, 1 / 80])
    sample_p = np.linspace(0, path.total_length, 81)
    res = smooth_surface(mesh).trace(path, start, sample_p)
    assert res.status == BOUNDARY
    assert abs(res.points[-1, 0] - 150.0) < FLAT_TOL_MM
    ref = planar_reference(path, np.array([res.end_p]), start.point, start.direction, normal)[0]
    assert np.linalg.norm(res.points[-1] - ref) < FLAT_TOL_MM
    assert res.p[-1] == res.end_p and np.all(res.p[:-1] <= res.end_p) and res.node_p[-1] == res.end_p
    assert res.p.size == np.sum(sample_p <= res.end_p) + (res.end_p not in sample_p)


def test_leaving_through_a_boundary_corner_and_running_along_the_boundary():
    mesh, normal = regular_plane(n=21, size=100.0)
    res = smooth_surface(mesh).trace(planar_path_from_pieces([80.0], [0.0], [0.0]),
                                     start_at(mesh, [70.0, 70.0, 0], [1.0, 1.0, 0]), np.linspace(0, 80, 9))
    assert res.status == BOUNDARY and abs(res.end_p - 30 * math.sqrt(2)) < 1e-9
    assert np.abs(res.points[-1] - [100.0, 100.0, 0.0]).max() < 1e-9
    along = smooth_surface(mesh).trace(planar_path_from_pieces([60.0], [0.0], [0.0]),
                                       start_at(mesh, [20.0, 0.0, 0], [1.0, 0.0, 0]), np.linspace(0, 60, 7))
    assert along.status == OK and np.abs(along.points[:, 1]).max() < 1e-12


def test_non_manifold_edge_stops_the_trace():
    # Two squares in the plane z = 0 and a fin standing on their shared edge x = 10.
    V = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [20, 0, 0], [20, 10, 0],
                  [10, 0, 10], [10, 10, 10]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2], [1, 2, 7], [1, 7, 6]])
    mesh = prepare_mesh(V, F)
    start = SurfaceStart(1, np.array([3.0, 5.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    res = smooth_surface(mesh).trace(planar_path_from_pieces([15.0], [0.0], [0.0]), start, np.array([0.0, 15.0]))
    assert res.status == NON_MANIFOLD
    # The fin bends the vertex normals on that edge, so the patch is not flat there.
    assert 6.0 < res.end_p < 8.0 and abs(res.points[-1, 0] - 10.0) < 1e-9


def test_iteration_cap():
    mesh, _ = regular_plane()
    start = start_at(mesh, [12.3, 40.1, 0], [1.0, 0.1, 0])
    res = smooth_surface(mesh).trace(planar_path_from_pieces([80.0], [0.0], [0.0]), start, np.linspace(0, 80, 9),
                                     max_transitions=5)
    assert res.status == ITERATION_CAP
    assert res.faces_crossed == 6 and 0 < res.end_p < 80 and res.p[-1] == res.end_p

"""Mesh files in: STL, OBJ, PLY, GLB/glTF, OFF and STEP read into a :class:`SurfaceMesh` in mm.

Binary STL is read here directly (fast, no trimesh import); the other formats with trimesh,
STEP tessellated by OpenCASCADE (cascadio) with its B-rep faces (:func:`read_step`), once per
file, tolerance and reader (:mod:`tapeplan.formats.mesh_cache`).
Coordinates are converted once to mm (``units``), then repaired and prepared by
:mod:`tapeplan.geometry.mesh`; the mesh records its file, the file's sha256 and the repairs
made, and a STEP part the B-rep face of every triangle (:mod:`tapeplan.geometry.brep`).
"""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

import numpy as np

from tapeplan.errors import InputError
from tapeplan.formats.files import read_input_bytes
from tapeplan.formats.mesh_cache import cached_step_read
from tapeplan.geometry.brep import BrepFaces, Primitive
from tapeplan.geometry.mesh import SurfaceMesh, column_extent, prepare_mesh, repair_arrays
from tapeplan.geometry.sizes import PartSize, fitting_unit, size_mismatch
from tapeplan.robot.orphans import native_threads_started

#: Length of one mesh unit in mm.
UNIT_SCALE_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4}
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off", ".step", ".stp")
STEP_SUFFIXES = (".step", ".stp")
CASCADIO_MISSING = "install the optional cascadio package: pip install 'tapeplan[step]'"
UNIT_WORDS = {"mm": "millimetres", "m": "metres", "in": "inches"}


def _read_binary_stl(data: bytes):
    """Triangles of a binary STL, or None if the data is not one (then trimesh reads it)."""
    if len(data) < 84:
        return None
    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if n == 0 or len(data) != 84 + 50 * n:
        return None
    rec = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tri = np.frombuffer(data, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3).astype(np.float64)
    return tri, np.arange(3 * n, dtype=np.int64).reshape(n, 3)


def load_mesh(path, units: str = "mm", flip_normals: bool = False,
              step_tolerance_mm: float = 0.01) -> SurfaceMesh:
    """Load, convert to mm, repair and prepare a mesh file.

    ``units`` is the length unit the file's coordinates are in (mm, m, in);
    ``step_tolerance_mm`` is the linear tessellation tolerance for STEP files.
    """
    path = Path(path)
    if units not in UNIT_SCALE_MM:
        raise InputError(f"{path}: unknown mesh units {units!r} (use one of {', '.join(UNIT_SCALE_MM)})")
    data = read_input_bytes(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {suffix or '(none)'} "
                         f"(use {', '.join(MESH_SUFFIXES)})")
    if suffix in STEP_SUFFIXES and units != "mm":
        # OpenCASCADE converts a STEP file from the unit it declares to mm: a second scale
        # on top would be wrong for every STEP file.
        raise InputError(f"{path}: --units {units} does not apply to a STEP file: it declares its own length "
                         "unit, which is converted to mm on reading; leave --units out")
    sha = hashlib.sha256(data).hexdigest()
    brep = None
    try:
        stl = _read_binary_stl(data) if suffix == ".stl" else None
        if stl is not None:
            vertices, faces = stl
            if UNIT_SCALE_MM[units] != 1.0:  # (x * 1.0 is x: a copy of 4M coordinates saved)
                vertices = vertices * UNIT_SCALE_MM[units]
        elif suffix in STEP_SUFFIXES:
            _require_cascadio()  # also for a cached read: whether a STEP file reads does not depend on the cache
            # the tessellation is the slow part of a STEP read: once per file, tolerance and reader
            vertices, faces, brep = cached_step_read(
                sha, step_tolerance_mm, lambda: read_step(data, path.name, suffix, step_tolerance_mm))
            units = "mm"
        else:
            import io

            import trimesh  # ~1 s to import: binary STL, the common case, does without it

            loaded = trimesh.load(io.BytesIO(data), file_type=suffix[1:], force="mesh", process=False)
            vertices = np.asarray(loaded.vertices, dtype=np.float64) * UNIT_SCALE_MM[units]
            faces = np.asarray(loaded.faces, dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError("no triangles found")
    except ImportError as exc:
        raise InputError(f"{path}: cannot read {suffix} files here ({exc})")
    except Exception as exc:  # trimesh raises many kinds on corrupt data
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: not a readable {suffix[1:].upper()} mesh ({reason[:120]})")
    try:
        original = vertices[faces] if brep is not None else None
        vertices, faces, report, adjacency, origin = repair_arrays(vertices, faces)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}")
    if flip_normals:
        faces = faces[:, ::-1].copy()
        adjacency = None
    if brep is not None:
        brep = _repaired_brep(brep, origin, original, vertices[faces])
    report["flipped_normals"] = bool(flip_normals)
    # STL (and tessellated STEP) store every triangle's corners: merging them is reading,
    # not repairing, in those formats.
    report["shared_vertices_in_file"] = suffix not in (".stl", ".step", ".stp")
    return prepare_mesh(vertices, faces, repairs=report, source=path.as_posix(), sha256=sha, units=units,
                        adjacency=adjacency, brep=brep)


def _require_cascadio() -> None:
    """ImportError (the install hint) when cascadio is not importable; not imported here."""
    from importlib.util import find_spec

    try:
        found = find_spec("cascadio") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise ImportError(CASCADIO_MISSING)


def read_step(data: bytes, name: str, suffix: str, step_tolerance_mm: float):
    """A STEP file's tessellation in mm: (vertices, faces, BrepFaces or None).

    OpenCASCADE (cascadio) reads the B-rep, converts it from the length unit the file declares
    (mm, m, inch, ...) to its working unit, mm, and tessellates it there with the linear
    tolerance ``step_tolerance_mm`` (``--units`` does not apply: a STEP file always declares
    its unit).  It writes a GLB, which glTF puts in metres: positions and the B-rep's exact
    normals at the nodes in float32 (100 mm come back as 100.0000015 mm, 6e-8 of the size), and
    the B-rep data (the extension TM_brep_faces: the B-rep face of each triangle and each
    analytic face's surface, in float64).  Each B-rep face has its own nodes: they are merged by
    the repairs, so that the faces meet.  One tessellation serves the mesh and the design
    surface (and is faster than the OBJ export with its parsing: 0.23 s against 0.37 s on the
    featuretype part at 0.01 mm).  Where a face is not analytic, its surface is read once more
    with OpenCASCADE's Python bindings, where installed, as a B-spline
    (:mod:`tapeplan.formats.step_surfaces`): the design model then evaluates it exactly.
    """
    import os
    import tempfile

    try:
        import cascadio  # noqa: F401  (also registers trimesh's reader of TM_brep_faces)
    except ImportError:
        raise ImportError(CASCADIO_MISSING)
    import trimesh

    tol = float(step_tolerance_mm)
    if not (np.isfinite(tol) and tol > 0):  # NaN hangs OpenCASCADE, <= 0 raises
        raise ValueError(f"the STEP tolerance must be a positive number of mm, not {step_tolerance_mm}")
    with tempfile.TemporaryDirectory(prefix="tapeplan-step-") as tmp:
        # OpenCASCADE reports parse errors naming this copy: give it the file's name.
        src = os.path.join(tmp, name if name.isascii() else "part" + suffix)
        glb = os.path.join(tmp, "part.glb")
        with open(src, "wb") as fh:
            fh.write(data)
        # OpenCASCADE keeps a thread pool after a read (a read the tessellation cache serves is none)
        native_threads_started("OpenCASCADE")
        with _c_output_silenced():
            status = cascadio.step_to_glb(src, glb, tol_linear=tol, include_brep=True)
        if status != 0 or not os.path.exists(glb):
            raise ValueError("OpenCASCADE could not read it")
        scene = trimesh.load(glb, file_type="glb", force="scene", process=False)
        vertices, faces, brep = _scene_arrays(scene)
        if brep is not None and any(p is None for p in brep.primitives):
            from tapeplan.formats.step_surfaces import read_freeform_surfaces

            with _c_output_silenced():
                freeform = read_freeform_surfaces(src, [p is not None for p in brep.primitives])
            brep = BrepFaces(brep.face_ids, brep.primitives, brep.corner_normals, freeform)
    return vertices, faces, brep


@contextlib.contextmanager
def _c_output_silenced():
    """File descriptors 1 and 2 on /dev/null for the duration: OpenCASCADE prints its STEP
    parse messages (``**** ERR StepFile : …``, in colour) to the process's C++ stdout, which is
    where ``--json`` prints its one object, and cascadio adds its own line on stderr, where the
    verb's one-line ``error:`` goes.  Python's and C's buffers are flushed on either side so
    that nothing written before lands in /dev/null and nothing of OpenCASCADE's after."""
    import ctypes
    import os
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no fd 1 or 2 (a daemon): nothing to protect
        yield
        return
    libc = ctypes.CDLL(None)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        libc.fflush(None)
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        libc.fflush(None)
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)


def _scene_arrays(scene):
    """Vertices (mm), faces and B-rep faces of every mesh placed in a GLB scene (metres).

    The B-rep is dropped (None) if a mesh lacks it or is placed with a scale or shear, which
    no design surface survives here."""
    vertices, faces, ids, normals, primitives = [], [], [], [], []
    brep_ok = True
    n_v = 0
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geom = scene.geometry[geometry_name]
        if not hasattr(geom, "faces") or len(geom.faces) == 0:
            continue
        rot, shift = np.asarray(transform, dtype=float)[:3, :3], np.asarray(transform, dtype=float)[:3, 3]
        v = np.asarray(geom.vertices, dtype=np.float64) @ rot.T + shift
        vertices.append(1000.0 * v)
        faces.append(np.asarray(geom.faces, dtype=np.int64) + n_v)
        n_v += len(v)
        index = getattr(geom, "face_attributes", {}).get("brep_index")
        listed = (geom.metadata.get("cascadio") or {}).get("brep_faces")
        if index is None or listed is None or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9):
            brep_ok = False
            continue
        ids.append(np.asarray(index, dtype=np.int64).ravel() + len(primitives))
        normals.append(np.asarray(geom.vertex_normals, dtype=np.float64)[geom.faces] @ rot.T)
        primitives.extend(_primitive_mm(f, rot, shift) for f in listed)
    if not faces:
        raise ValueError("no triangles found")
    vertices, faces = np.concatenate(vertices), np.concatenate(faces)
    brep = None
    if brep_ok and ids:
        ids = np.concatenate(ids)
        if len(ids) == len(faces) and (ids.min() >= 0) and ids.max() < len(primitives):
            brep = BrepFaces(face_ids=ids, primitives=tuple(primitives), corner_normals=np.concatenate(normals))
    return vertices, faces, brep


def _primitive_mm(face: dict | None, rot: np.ndarray, shift: np.ndarray) -> Primitive | None:
    """A B-rep face's analytic surface from cascadio's TM_brep_faces entry (metres) in mm, placed
    by the node's rotation and shift (metres); None for a face that is not analytic."""
    if not face or face.get("type") not in ("plane", "cylinder", "cone", "sphere", "torus"):
        return None
    point = lambda key: tuple(float(c) for c in 1000.0 * (rot @ np.asarray(face[key], dtype=float) + shift))
    direction = lambda key: tuple(float(c) for c in rot @ (np.asarray(face[key], dtype=float)
                                                            / np.linalg.norm(face[key])))
    kind = face["type"]
    try:
        if kind == "plane":
            return Primitive(kind, point("origin"), direction("normal"))
        if kind == "cylinder":
            return Primitive(kind, point("origin"), direction("axis"), radius=1000.0 * float(face["radius"]))
        if kind == "cone":
            return Primitive(kind, point("apex"), direction("axis"), semi_angle=float(face["semi_angle"]))
        if kind == "sphere":
            return Primitive(kind, point("center"), radius=1000.0 * float(face["radius"]))
        return Primitive(kind, point("center"), direction("axis"), radius=1000.0 * float(face["major_radius"]),
                         minor_radius=1000.0 * float(face["minor_radius"]))
    except (KeyError, TypeError, ValueError):
        return None


def _repaired_brep(brep: BrepFaces, origin: np.ndarray, original: np.ndarray, corners: np.ndarray) -> BrepFaces:
    """The B-rep faces of the repaired triangles: row k comes from input triangle origin[k],
    whose corners may have been turned round (winding, --flip-normals) or, at a T-junction
    split, replaced by another node.  ``original`` (F0, 3, 3) and ``corners`` (F, 3, 3) are
    the corner positions before and after; the merged vertices keep their exact coordinates,
    so each corner's normal is found by its position (a new corner takes the others' mean)."""
    out = brep.select(origin)
    before = original[origin]
    same = np.all(corners[:, :, None, :] == before[:, None, :, :], axis=3)  # (F, new corner, old corner)
    found = same.any(axis=2)
    normals = np.einsum("fjk,fkc->fjc", same / np.maximum(same.sum(axis=2, keepdims=True), 1), out.corner_normals)
    if not found.all():
        mean = out.corner_normals.mean(axis=1)
        normals[~found] = np.repeat(mean[:, None], 3, axis=1)[~found]
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    return BrepFaces(out.face_ids, out.primitives, normals, out.freeform)


def check_tape_fits(mesh: SurfaceMesh, length_mm: float, width_mm: float) -> None:
    """InputError (exit 2) when the tape cannot lie on the part at all (geometry.sizes: wider
    than the part, or more tape area than the part has surface): most likely the mesh's unit.
    The message says which ``--units`` would make the sizes agree, where one does."""
    size = PartSize(column_extent(mesh.vertices), mesh.area_mm2)  # part_size, known since the mesh was prepared
    why = size_mismatch(size, length_mm, width_mm)
    if why is None:
        return
    msg = f"{mesh.source}: the mesh (read in {mesh.units}) {why}, most likely a unit mix-up"
    if Path(str(mesh.source)).suffix.lower() in STEP_SUFFIXES:
        raise InputError(msg + "; check the length unit the STEP file declares")
    here = UNIT_SCALE_MM[mesh.units]
    unit = fitting_unit(size, length_mm, width_mm,
                        {u: f / here for u, f in UNIT_SCALE_MM.items() if u != mesh.units})
    if unit is None:
        raise InputError(msg + "; is it the right part, in the unit --units says?")
    factor = UNIT_SCALE_MM[unit] / here
    # across_mm is in the mesh as read (mm after the --units given); in the other unit it is factor × that.
    raise InputError(f"{msg}; in {UNIT_WORDS[unit]} it would be {size.across_mm * factor:.4g} mm across: "
                     f"--units {unit}")

"""Mesh files in: STL, OBJ, PLY, GLB/glTF, OFF and STEP read into a :class:`SurfaceMesh` in mm.

Binary STL is read here directly (fast, no trimesh import); the other formats with trimesh,
STEP tessellated by OpenCASCADE (cascadio).  Coordinates are converted once to mm
(``units``), then repaired and prepared by :mod:`tapeplan.geometry.mesh`; the mesh records
its file, the file's sha256 and the repairs made.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from tapeplan.errors import InputError
from tapeplan.formats.files import read_input_bytes
from tapeplan.geometry.mesh import SurfaceMesh, prepare_mesh, repair_arrays
from tapeplan.geometry.sizes import fitting_unit, part_size, size_mismatch

#: Length of one mesh unit in mm.
UNIT_SCALE_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4}
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off", ".step", ".stp")
STEP_SUFFIXES = (".step", ".stp")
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
    try:
        stl = _read_binary_stl(data) if suffix == ".stl" else None
        if stl is not None:
            vertices, faces = stl
            vertices = vertices * UNIT_SCALE_MM[units]
        elif suffix in STEP_SUFFIXES:
            import trimesh

            # OpenCASCADE (cascadio) reads the B-rep, converts it from the length unit
            # the file declares (mm, m, inch, ...) to its working unit, mm, and
            # tessellates it there: ``step_tolerance_mm`` is passed as is, and ``units``
            # does not apply (a STEP file always declares its unit).  The mesh is
            # recorded as mm.  cascadio's STEP->GLB route (what trimesh.load uses)
            # rescales to metres in float32 as glTF prescribes, 100 mm coming back as
            # 100.0000015 mm; its OBJ export stays in mm, written to 1e-6 mm.
            import os
            import tempfile

            try:
                import cascadio
            except ImportError:
                raise ImportError("install the optional cascadio package: pip install 'tapeplan[step]'")
            tol = float(step_tolerance_mm)
            if not (np.isfinite(tol) and tol > 0):  # NaN hangs OpenCASCADE, <= 0 raises
                raise ValueError(f"the STEP tolerance must be a positive number of mm, not {step_tolerance_mm}")
            with tempfile.TemporaryDirectory(prefix="tapeplan-step-") as tmp:
                # OpenCASCADE reports parse errors naming this copy: give it the file's name.
                src = os.path.join(tmp, path.name if path.name.isascii() else "part" + suffix)
                obj = os.path.join(tmp, "part.obj")
                with open(src, "wb") as fh:
                    fh.write(data)
                if cascadio.step_to_obj(src, obj, tol_linear=tol) != 0 or not os.path.exists(obj):
                    raise ValueError("OpenCASCADE could not read it")
                loaded = trimesh.load(obj, file_type="obj", force="mesh", process=False)
            vertices = np.asarray(loaded.vertices, dtype=np.float64)
            faces = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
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
        vertices, faces, report, adjacency = repair_arrays(vertices, faces)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}")
    if flip_normals:
        faces = faces[:, ::-1].copy()
        adjacency = None
    report["flipped_normals"] = bool(flip_normals)
    # STL (and tessellated STEP) store every triangle's corners: merging them is reading,
    # not repairing, in those formats.
    report["shared_vertices_in_file"] = suffix not in (".stl", ".step", ".stp")
    return prepare_mesh(vertices, faces, repairs=report, source=path.as_posix(), sha256=sha, units=units,
                        adjacency=adjacency)


def check_tape_fits(mesh: SurfaceMesh, length_mm: float, width_mm: float) -> None:
    """InputError (exit 2) when the tape cannot lie on the part at all (geometry.sizes: wider
    than the part, or more tape area than the part has surface): most likely the mesh's unit.
    The message says which ``--units`` would make the sizes agree, where one does."""
    size = part_size(mesh.vertices, mesh.faces)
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

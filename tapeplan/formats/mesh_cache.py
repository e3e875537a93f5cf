"""A content-addressed cache of STEP tessellations, so that each verb does not tessellate again.

OpenCASCADE's tessellation of a STEP part and the reading of its free-form surfaces take seconds
(hood.stp, 85k triangles: ~6 s of CPU), and every verb reads the part again: map, startpose,
simulate, view.  What :func:`tapeplan.formats.mesh_file.read_step` returns (vertices in mm,
faces, the B-rep faces) is kept in one ``.npz`` file per key (numpy's own format, no pickles),
and read back exactly: the same float64 and int64 arrays, the same primitives and B-splines.

The key (:func:`step_key`) is the sha256 of everything that decides the result: the file's
sha256, the STEP tolerance (mm, the float's repr), the source of the reading code
(``mesh_file.py`` and ``step_surfaces.py``: any change there is a new key), the versions of
cascadio, OpenCASCADE's Python bindings and trimesh (which reads cascadio's GLB), and
``CACHE_FORMAT``.  An entry repeats its key; one that does not read, or whose key or arrays do
not agree, is ignored and written anew from a fresh read.

Where: ``$TAPEPLAN_CACHE_DIR`` if set (``off``, ``0``, ``no`` or empty: no cache), else
``$XDG_CACHE_HOME/tapeplan``, else ``~/.cache/tapeplan``.  Entries are written under a temporary
name and renamed (atomic: a reader never sees half a file, two processes writing the same
entry write the same bytes).  A directory that cannot be written, or reader sources that cannot
be read (a bytecode-only install), is no error: the read then goes uncached.  Deleting the directory is always safe.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from tapeplan.geometry.brep import BrepFaces, FreeformSurface, Primitive

#: The layout of an entry; a change of it is a new key.
CACHE_FORMAT = 1
#: ``TAPEPLAN_CACHE_DIR`` values that turn the cache off.
CACHE_OFF = ("", "off", "0", "no", "none")
#: The packages whose versions enter the key (distribution names; absent ones count as absent).
KEY_PACKAGES = ("cascadio", "cadquery-ocp", "cadquery-ocp-novtk", "trimesh")
#: The modules whose source enters the key (next to this file).
READER_SOURCES = ("mesh_file.py", "step_surfaces.py")


def cache_dir() -> Path | None:
    """The cache directory, or None when ``TAPEPLAN_CACHE_DIR`` turns the cache off."""
    env = os.environ.get("TAPEPLAN_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in CACHE_OFF else Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "tapeplan"


def _package_versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in KEY_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _reader_digest() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in READER_SOURCES:
        h.update(name.encode() + b"\0" + (here / name).read_bytes() + b"\0")
    return h.hexdigest()


def step_key(file_sha256: str, step_tolerance_mm: float) -> str:
    """The cache key (hex sha256) of a STEP file's tessellation at ``step_tolerance_mm``."""
    what = {"cache_format": CACHE_FORMAT, "kind": "step tessellation", "file_sha256": file_sha256,
            "step_tolerance_mm": repr(float(step_tolerance_mm)), "reader": _reader_digest(),
            "packages": _package_versions()}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()


def entry_path(directory: Path, key: str) -> Path:
    """The file of the entry ``key`` in ``directory``."""
    return Path(directory) / f"step-{key}.npz"


def _primitive_json(p: Primitive | None):
    if p is None:
        return None
    return {"kind": p.kind, "origin": list(p.origin), "axis": list(p.axis), "radius": p.radius,
            "minor_radius": p.minor_radius, "semi_angle": p.semi_angle}


def _primitive_of(d) -> Primitive | None:
    if d is None:
        return None
    return Primitive(str(d["kind"]), tuple(float(c) for c in d["origin"]), axis=tuple(float(c) for c in d["axis"]),
                     radius=float(d["radius"]), minor_radius=float(d["minor_radius"]),
                     semi_angle=float(d["semi_angle"]))


def entry_arrays(key: str, vertices: np.ndarray, faces: np.ndarray, brep: BrepFaces | None) -> dict:
    """The arrays of one entry (``np.savez`` keywords): the read's arrays, its B-rep's in a JSON
    header and arrays ``freeform_K_*`` per free-form face K."""
    arrays = {"vertices": np.ascontiguousarray(vertices, dtype=np.float64),
              "faces": np.ascontiguousarray(faces, dtype=np.int64)}
    header = {"key": key, "brep": brep is not None}
    if brep is not None:
        arrays["face_ids"] = np.ascontiguousarray(brep.face_ids, dtype=np.int64)
        arrays["corner_normals"] = np.ascontiguousarray(brep.corner_normals, dtype=np.float64)
        header["primitives"] = [_primitive_json(p) for p in brep.primitives]
        header["freeform"] = []
        for k, s in enumerate(brep.freeform):
            if s is None:
                header["freeform"].append(None)
                continue
            header["freeform"].append({"degree_u": int(s.degree_u), "degree_v": int(s.degree_v),
                                       "period_u": float(s.period_u), "period_v": float(s.period_v),
                                       "source": s.source})
            for name in ("knots_u", "knots_v", "poles", "weights"):
                arrays[f"freeform_{k}_{name}"] = np.ascontiguousarray(getattr(s, name), dtype=np.float64)
    arrays["header"] = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    return arrays


def read_entry(path: Path, key: str):
    """(vertices, faces, brep) of the entry at ``path``, or None if it is missing, does not
    read, is another key's or its arrays do not fit together."""
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            if header.get("key") != key:
                return None
            vertices, faces = z["vertices"], z["faces"]
            if (vertices.dtype != np.float64 or vertices.ndim != 2 or vertices.shape[1] != 3
                    or faces.dtype != np.int64 or faces.ndim != 2 or faces.shape[1] != 3
                    or (len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)))):
                return None
            brep = None
            if header["brep"]:
                primitives = tuple(_primitive_of(d) for d in header["primitives"])
                freeform = []
                for k, d in enumerate(header["freeform"]):
                    if d is None:
                        freeform.append(None)
                        continue
                    knots_u, knots_v, poles, weights = (z[f"freeform_{k}_{n}"]
                                                        for n in ("knots_u", "knots_v", "poles", "weights"))
                    freeform.append(FreeformSurface(int(d["degree_u"]), int(d["degree_v"]), knots_u, knots_v,
                                                    poles, weights, float(d["period_u"]), float(d["period_v"]),
                                                    str(d["source"])))
                face_ids, normals = z["face_ids"], z["corner_normals"]
                if (face_ids.shape != (len(faces),) or normals.shape != (len(faces), 3, 3)
                        or (len(face_ids) and (face_ids.min() < 0 or face_ids.max() >= len(primitives)))):
                    return None
                brep = BrepFaces(face_ids, primitives, normals, tuple(freeform))
    except Exception:  # a damaged entry (truncated, not a zip, wrong header) is only a miss
        return None
    return vertices, faces, brep


def write_entry(path: Path, key: str, vertices: np.ndarray, faces: np.ndarray, brep: BrepFaces | None) -> bool:
    """Write the entry atomically (a temporary file renamed); False if the directory cannot be written."""
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".part", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **entry_arrays(key, vertices, faces, brep))
        os.replace(tmp, path)
        return True
    except OSError:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        return False


def cached_step_read(file_sha256: str, step_tolerance_mm: float, read):
    """``read()`` — a STEP file's (vertices, faces, brep) — through the cache: the entry of
    (file, tolerance, reader) when there is a good one, else ``read()``'s result, stored."""
    directory = cache_dir()
    if directory is None:
        return read()
    try:
        key = step_key(file_sha256, step_tolerance_mm)
    except OSError:  # the reader's source is not there to read (a bytecode-only install): no cache
        return read()
    path = entry_path(directory, key)
    hit = read_entry(path, key) if path.exists() else None
    if hit is not None:
        return hit
    vertices, faces, brep = read()
    write_entry(path, key, vertices, faces, brep)
    return vertices, faces, brep

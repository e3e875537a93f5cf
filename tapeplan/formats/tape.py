"""Tape files: YAML in mm and degrees, validated field by field.

```yaml
name: curved-01            # optional, defaults to the file stem
width: 20                  # mm
strain_limit: 0.5          # percent, optional (default 0.5)
path:
  segments:
    - line: 60
    - arc: {radius: 150, angle: 40}               # degrees, positive turns left
    - clothoid: {length: 50, k0: 0.0, k1: -0.01}  # curvature 1/mm, linear in arc length
  # or: points: [[x, y], ...]                      # mm, fitted smoothly
  # or: dxf: tape.dxf  (or svg: tape.svg), with optional layer:, units:, start: first|last,
  #     chain: N or near: [x, y] (which of several separate chains; drawing coordinates)
# outline: {dxf: cut.dxf, layer: CUT}   # optional closed cut outline; without path, its centre line
placement:
  object: ../objects/dome.stl   # relative to the tape file
  start: [0, 0, 80]             # mm, object frame; the closest surface point is used
  tolerance: 2                  # mm
  direction: [1, 0, 0]          # projected onto the tangent plane at the start
```

Every value is converted once here to the internal units (mm, rad); messages name
the file and the field.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from tapeplan.errors import InputError
from tapeplan.formats.fields import Fields
from tapeplan.formats.files import read_input_bytes
from tapeplan.geometry.planar import (
    PlanarPath,
    planar_path_from_pieces,
    planar_path_from_points,
    tightest_turn,
)
from tapeplan.robot.cell import Mount, mount_of

DEFAULT_TOLERANCE_MM = 2.0
DEFAULT_STRAIN_LIMIT_PERCENT = 0.5


@dataclass(frozen=True)
class Placement:
    """Where the tape starts on the object (object frame, mm)."""

    object_path: Path | None
    start_mm: np.ndarray
    direction: np.ndarray
    tolerance_mm: float = DEFAULT_TOLERANCE_MM
    #: How this part sits on the sensor, overriding the cell's mount; None: the cell's.
    mount: Mount | None = None


@dataclass(frozen=True)
class Tape:
    """A pre-cut tape: its planar application path and where it goes on the part."""

    name: str
    width_mm: float
    path: PlanarPath
    placement: Placement
    strain_limit: float = DEFAULT_STRAIN_LIMIT_PERCENT / 100.0
    source: Path | None = None
    sha256: str | None = None
    path_report: dict = field(default_factory=dict)
    #: The cut outline (m, 2) in the tape frame A, mm, when the tape file gives one.
    outline_mm: np.ndarray | None = None


def _segments(f: Fields, segs) -> tuple[list, list, list]:
    if not isinstance(segs, list) or not segs:
        f.fail("path.segments", "must be a non-empty list")
    lengths, k0s, k1s = [], [], []
    for i, seg in enumerate(segs):
        name = f"path.segments[{i}]"
        seg = f.mapping(seg, name, {"line", "arc", "clothoid"})
        if len(seg) != 1:
            f.fail(name, "must have exactly one of line, arc, clothoid")
        (kind, spec), = seg.items()
        if kind == "line":
            lengths.append(f.number(spec, f"{name}.line", positive=True))
            k0s.append(0.0)
            k1s.append(0.0)
        elif kind == "arc":
            spec = f.mapping(spec, f"{name}.arc", {"radius", "angle"}, {"radius", "angle"})
            radius = f.number(spec["radius"], f"{name}.arc.radius", positive=True)
            angle = math.radians(f.number(spec["angle"], f"{name}.arc.angle", nonzero=True))
            lengths.append(radius * abs(angle))
            k0s.append(math.copysign(1.0 / radius, angle))
            k1s.append(k0s[-1])
        else:
            spec = f.mapping(spec, f"{name}.clothoid", {"length", "k0", "k1"}, {"length", "k0", "k1"})
            lengths.append(f.number(spec["length"], f"{name}.clothoid.length", positive=True))
            k0s.append(f.number(spec["k0"], f"{name}.clothoid.k0"))
            k1s.append(f.number(spec["k1"], f"{name}.clothoid.k1"))
        # A curvature radius below 1 mm is not a tape path; most likely m/mm confusion.
        if max(abs(k0s[-1]), abs(k1s[-1])) > 1.0:
            f.fail(name, "has a curvature above 1/mm (radius below 1 mm); curvatures are in 1/mm")
    return lengths, k0s, k1s


def _check_turns(f: Fields, path: PlanarPath, width: float, field_name: str, kinds=None, frame=None) -> None:
    """Bad input where the path's radius of curvature is below half the tape width: the inner
    edge would have a negative radius, i.e. fold over itself (no strain limit makes that a tape).

    ``kinds`` (one per piece: a segments path) names the segment; a fitted or drawn path is
    named by its arc length p and, with ``frame`` (origin, heading in the drawing), its point in
    the drawing (mm)."""
    turn = tightest_turn(path)
    half = 0.5 * width
    if not turn.radius_mm < half:
        return
    if kinds is not None:
        where = f"{field_name}[{turn.piece}] ({kinds[turn.piece]})"
    else:
        where = f"{field_name} at p = {turn.p_mm:.3f} mm"
        if frame is not None:
            from tapeplan.geometry.drawing import format_point, from_frame

            where += f" (at {format_point(from_frame(path.position(turn.p_mm)[None], *frame)[0])} in the drawing)"
    f.fail(where, f"turns with a radius of curvature of {turn.radius_mm:.3f} mm, below half the tape width "
                  f"({half:g} mm): the tape's inner edge would fold; use a radius of at least {half:g} mm "
                  "or a narrower tape")


def _point_ends(f: Fields, spec) -> tuple[tuple[float, float], tuple[float, float]]:
    """``path.ends`` of a points path: ((heading rad, curvature 1/mm) at the first point, at the last).

    Headings are in degrees in the file, in the points' own coordinates; ``unroll`` writes them
    so that its tape maps again with the ends it had (the fit cannot see a curvature change
    within two points of an end).
    """
    spec = f.mapping(spec, "path.ends", {"start", "end"}, {"start", "end"})
    out = []
    for side in ("start", "end"):
        end = f.mapping(spec[side], f"path.ends.{side}", {"heading", "curvature"}, {"heading", "curvature"})
        heading = math.radians(f.number(end["heading"], f"path.ends.{side}.heading"))
        curvature = f.number(end["curvature"], f"path.ends.{side}.curvature")
        if abs(curvature) > 1.0:
            f.fail(f"path.ends.{side}.curvature", "is above 1/mm (radius below 1 mm); curvatures are in 1/mm")
        out.append((heading, curvature))
    return out[0], out[1]


_CUT_KINDS = ("dxf", "svg")
_CUT_OPTIONS = {"layer", "units", "start", "chain", "near"}


def _cut_spec(f: Fields, spec: dict, name: str, base_dir: Path | None):
    """(kind, file, layer, units, start, chain, near) of a ``{dxf: FILE}`` / ``{svg: FILE}`` mapping.

    ``chain`` (1-based) or ``near`` ([x, y] in the drawing's coordinates) picks one of several
    separate chains in the file."""
    kind = next(k for k in _CUT_KINDS if k in spec)
    file = spec[kind]
    if not isinstance(file, str) or not file:
        f.fail(f"{name}.{kind}", f"must be a file path (got {file!r})")
    layer = spec.get("layer")
    if layer is not None:
        # DXF layer names such as 0 read as numbers in YAML.
        if isinstance(layer, bool) or not isinstance(layer, (str, int)) or str(layer) == "":
            f.fail(f"{name}.layer", f"must be a layer name or element id (got {layer!r})")
        layer = str(layer)
    units = spec.get("units")
    if units is not None:
        from tapeplan.formats.cutfile import unit_scale

        try:
            unit_scale(units)
        except ValueError as exc:
            f.fail(f"{name}.units", str(exc))
    start = spec.get("start", "first")
    if start not in ("first", "last"):
        f.fail(f"{name}.start", f"must be first or last (got {start!r})")
    chain = near = None
    if "chain" in spec and "near" in spec:
        f.fail(f"{name}.near", "and chain both pick a chain; give one of them")
    if "chain" in spec:
        chain = spec["chain"]
        if isinstance(chain, bool) or not isinstance(chain, int) or chain < 1:
            f.fail(f"{name}.chain", f"must be a chain number 1, 2, … (got {chain!r})")
    if "near" in spec:
        near = f.vector(spec["near"], f"{name}.near", 2).tolist()
    path = Path(file) if base_dir is None else base_dir / file
    return kind, path, layer, units, start, chain, near


def parse_tape(data, where: str, base_dir: Path | None = None, stem: str = "tape") -> Tape:
    """Validate a tape document (already parsed YAML) and convert it to internal units."""
    f = Fields(where)
    # "unrolled" is provenance written by `tapeplan unroll`; it is not read.
    data = f.mapping(data, "", {"name", "width", "path", "outline", "placement", "strain_limit", "unrolled"},
                     {"placement"})
    # An outline stands in for the path and gives the width.
    for key in ("width", "path"):
        if key not in data and "outline" not in data:
            f.fail(key, "is missing")
    name = data.get("name", stem)
    if not isinstance(name, str) or not name or any(c in name for c in "/\\\0") or name.strip() != name:
        f.fail("name", f"must be a non-empty file-name-safe string (got {name!r})")
    width = f.number(data["width"], "width", positive=True) if "width" in data else None
    strain_limit = f.number(data.get("strain_limit", DEFAULT_STRAIN_LIMIT_PERCENT),
                            "strain_limit", positive=True) / 100.0

    # Field checks first, then the (slower) reading of cut files.
    path_spec = None
    if "path" in data:
        path_spec = f.mapping(data["path"], "path", {"segments", "points", "ends", *_CUT_KINDS, *_CUT_OPTIONS})
        given = [k for k in ("segments", "points", *_CUT_KINDS) if k in path_spec]
        if len(given) != 1:
            f.fail("path", "must have exactly one of segments, points, dxf, svg")
        for key in sorted(_CUT_OPTIONS & set(path_spec)):
            if given[0] not in _CUT_KINDS:
                f.fail(f"path.{key}", "is only read with dxf or svg")
        if "ends" in path_spec and given[0] != "points":
            f.fail("path.ends", "is only read with points")
        path_cut = _cut_spec(f, path_spec, "path", base_dir) if given[0] in _CUT_KINDS else None
    outline_cut = None
    if "outline" in data:
        outline_spec = f.mapping(data["outline"], "outline", {*_CUT_KINDS, *_CUT_OPTIONS})
        if sum(k in outline_spec for k in _CUT_KINDS) != 1:
            f.fail("outline", "must have exactly one of dxf, svg")
        outline_cut = _cut_spec(f, outline_spec, "outline", base_dir)

    frame = None  # where a drawn path starts in its drawing: (origin mm, heading rad)
    if (path_spec is not None and path_cut is not None) or outline_cut is not None:
        # Drawings only: their readers (ezdxf, svgpathtools, scipy's splines) are imported when
        # a tape names one, not by every verb that reads a tape.
        from tapeplan.formats import cutfile
        from tapeplan.geometry.drawing import to_frame
        from tapeplan.geometry.strip import centre_vs_path
    if path_spec is None:
        pass
    elif path_cut is not None:
        kind, file, layer, units, start, chain, near = path_cut
        path, frame, cut_report = cutfile.path_from_file(kind, file, f"{file} (path.{kind} of {where})",
                                                         layer, units, start, chain, near)
        report = {"file": path_spec[kind], **cut_report}
    elif "segments" in path_spec:
        path = planar_path_from_pieces(*_segments(f, path_spec["segments"]))
        report = {"kind": "segments", "count": len(path_spec["segments"])}
    else:
        pts = path_spec["points"]
        if not isinstance(pts, list) or len(pts) < 2:
            f.fail("path.points", "must be a list of at least two [x, y] points")
        arr = np.array([f.vector(p, f"path.points[{i}]", 2) for i, p in enumerate(pts)])
        ends = _point_ends(f, path_spec["ends"]) if "ends" in path_spec else None
        try:
            path, report = planar_path_from_points(arr, ends=ends)
        except ValueError as exc:
            f.fail("path.points", str(exc))
        report = {"kind": "points", "count": len(pts), **report}

    outline_mm = None
    if outline_cut is not None:
        kind, file, layer, units, start, chain, near = outline_cut
        centre, centre_frame, outline_width, polygon, outline_report = cutfile.outline_from_file(
            kind, file, f"{file} (outline.{kind} of {where})", layer, units, start, width, chain, near)
        outline_report = {"file": outline_spec[kind], **outline_report}
        width = outline_width if width is None else width
        if path_spec is None:
            path, frame = centre, centre_frame
            report = {"kind": "outline", "outline": outline_report}
        else:
            if frame is not None:
                # A drawn path and its outline share the drawing's coordinates.
                outline_report["centre_vs_path_mm"] = centre_vs_path(centre, centre_frame, path, frame)
            report["outline"] = outline_report
        # Placed with the drawn path; a segments/points path has no drawing, so by its own centre line.
        outline_mm = to_frame(polygon, *(frame if frame is not None else centre_frame))
    if path.total_length < 1e-6:
        f.fail("path", "has zero length")
    if path_spec is None:
        _check_turns(f, path, width, f"outline.{outline_cut[0]} (its centre line)", frame=frame)
    elif path_cut is not None:
        _check_turns(f, path, width, f"path.{path_cut[0]}", frame=frame)
    elif "segments" in path_spec:
        _check_turns(f, path, width, "path.segments", kinds=[next(iter(seg)) for seg in path_spec["segments"]])
    else:
        _check_turns(f, path, width, "path.points")

    pl = f.mapping(data["placement"], "placement", {"object", "start", "tolerance", "direction", "mount"},
                   {"start", "direction"})
    obj = pl.get("object")
    obj_path = None
    if obj is not None:
        if not isinstance(obj, str) or not obj:
            f.fail("placement.object", f"must be a file path (got {obj!r})")
        obj_path = Path(obj) if base_dir is None else (base_dir / obj)
    start = f.vector(pl["start"], "placement.start", 3)
    direction = f.vector(pl["direction"], "placement.direction", 3)
    if np.linalg.norm(direction) < 1e-12:
        f.fail("placement.direction", "must not be the zero vector")
    tolerance = f.number(pl.get("tolerance", DEFAULT_TOLERANCE_MM), "placement.tolerance", positive=True)
    mount = None
    if "mount" in pl:
        m = f.mapping(pl["mount"], "placement.mount", {"xyz", "rpy"}, {"xyz", "rpy"})
        mount = mount_of(f.vector(m["xyz"], "placement.mount.xyz", 3), f.vector(m["rpy"], "placement.mount.rpy", 3))
    placement = Placement(obj_path, start, direction / np.linalg.norm(direction), tolerance, mount)
    return Tape(name=name, width_mm=width, path=path, placement=placement,
                strain_limit=strain_limit, path_report=report, outline_mm=outline_mm)


def read_yaml_file(path: Path):
    """(the parsed YAML document, the file's bytes) of a file people write (tape, program);
    InputError naming the file when it cannot be read or is not UTF-8 YAML."""
    path = Path(path)
    text = read_input_bytes(path)
    try:
        return yaml.safe_load(text.decode("utf-8")), text
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file")
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"{path}: not valid YAML{at}")


def load_tape(path: Path) -> Tape:
    """Read and validate a tape YAML file (mm, degrees)."""
    path = Path(path)
    data, text = read_yaml_file(path)
    tape = parse_tape(data, str(path), base_dir=path.parent, stem=path.stem)
    return Tape(**{**tape.__dict__, "source": path,
                   "sha256": hashlib.sha256(text).hexdigest()})


def write_tape_file(path: Path, doc: dict, comment: str) -> None:
    """A tape file: one ``# comment`` line, then ``doc`` (``tape_document``) as YAML."""
    Path(path).write_text(f"# {comment}\n" + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))


def tape_document(name: str, width_mm: float, points_mm: np.ndarray, placement: dict | None = None,
                  ends=None) -> dict:
    """A tape file document with a ``path.points`` polyline (as written by ``unroll``); ``ends``
    ((heading rad, curvature 1/mm) at the first and the last point) become ``path.ends``."""
    doc = {"name": name, "width": float(width_mm),
           "path": {"points": [[round(float(x), 6), round(float(y), 6)] for x, y in points_mm]}}
    if ends is not None:
        doc["path"]["ends"] = {side: {"heading": round(math.degrees(h), 9), "curvature": round(float(k), 12)}
                               for side, (h, k) in zip(("start", "end"), ends)}
    if placement:
        doc["placement"] = placement
    return doc

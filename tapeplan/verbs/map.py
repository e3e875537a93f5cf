"""``tapeplan map``: tape + mesh → NAME.path.csv, NAME[.partK].frames.csv, NAME.path.json (and NAME.png).

The work is :func:`map_tape`, over records: a :class:`~tapeplan.formats.tape.Tape`, the part's
mesh and surface model (read and built once by the caller: a program maps every tape of a part
on the same ones), the cell and the validated :class:`MapOptions` → a :class:`MappedTape` with
the documents to write.  :func:`run_map` (the CLI's) reads the files, skips unchanged work
(:func:`map_digest`), calls it and writes (:func:`write_mapped`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tapeplan.errors import InputError
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.files import AtomicOutputs, write_csv, write_json
from tapeplan.formats.path_document import (
    FRAMES_CSV_COMMENT,
    PATH_CSV_COMMENT,
    frames_csv_columns,
    part_frames_csv,
    path_csv_columns,
    path_document,
    path_outputs,
    mounting_entry,
    path_summary,
)
from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
from tapeplan.formats.tape import Tape, load_tape
from tapeplan.geometry.surface_models import surface_model
from tapeplan.path.roll_reach import bridging_limit_mm, crease_rule
from tapeplan.robot.cell import NORMAL_FORCE_TOLERANCE, Cell

# The mesh reader, the mapping, the controller stage (scipy's splines) and the plot are imported
# by the functions that use them: a map whose inputs are unchanged reads the tape and the cell,
# hashes and stops, without importing the tracers, numba or scipy's splines (bench/bench_startup.py).
if TYPE_CHECKING:
    from tapeplan.geometry.mapping import MappedPath
    from tapeplan.geometry.mesh import SurfaceMesh
    from tapeplan.geometry.surface import SurfaceModel
    from tapeplan.geometry.trace_types import SurfaceStart
    from tapeplan.path.stage import ControllerStage
    from tapeplan.robot.mounting import MountCheck


@dataclass(frozen=True)
class MapOptions:
    """The options of ``map``, validated on construction (InputError with the CLI's option names).

    ``surface``: the surface model (None: the part's default, ``design`` for a STEP part,
    :func:`tapeplan.geometry.surface_models.default_surface`); ``step_mm`` the sample spacing;
    ``units``, ``flip_normals``, ``step_tolerance_mm`` how the mesh file is read
    (:func:`load_part`); ``max_phi_deg`` the split angle (Remark 5); ``max_crease_deg`` the
    largest crease the path may cross (None: what the cell's roll follows,
    :func:`tapeplan.path.roll_reach.crease_rule`); ``plot``: also NAME.png."""

    surface: str | None = None
    step_mm: float = 4.0
    units: str = "mm"
    flip_normals: bool = False
    step_tolerance_mm: float = 0.01
    max_phi_deg: float = 60.0
    max_crease_deg: float | None = None
    plot: bool = False

    def __post_init__(self):
        if not (0 < self.max_phi_deg < 90):
            raise InputError(f"--max-phi must be between 0 and 90 degrees (got {self.max_phi_deg})")
        if self.max_crease_deg is not None and not (0 < self.max_crease_deg <= 180):
            raise InputError(f"--max-crease must be more than 0 and at most 180 degrees (got {self.max_crease_deg})")
        if not self.step_mm > 0 or not np.isfinite(self.step_mm):
            raise InputError(f"--step must be a positive number of mm (got {self.step_mm})")
        if not self.step_tolerance_mm > 0 or not np.isfinite(self.step_tolerance_mm):
            raise InputError(f"--step-tolerance must be a positive number of mm (got {self.step_tolerance_mm})")


@dataclass(frozen=True)
class MappedTape:
    """A tape mapped onto its part: the start found, the mapped path, the controller stage
    (the 1 mm rows and the parts of a split), the mount check, the files to write (role → name
    relative to the output directory: path_csv, frames_csv, manifest, plot_png with ``plot``;
    a split's part frames are named by ``path_outputs``) and the NAME.path.json ``document``
    (JSON-ready after ``to_jsonable``; its ``inputs_sha256`` is :func:`map_digest`'s).
    ``timings`` (s) are for summaries only."""

    tape: Tape
    start: SurfaceStart
    mapped: MappedPath
    stage: ControllerStage
    mount: MountCheck
    files: dict
    document: dict
    timings: dict


def map_digest(tape: Tape, mesh_sha256: str, cell: Cell, options: MapOptions) -> str:
    """The sha256 of everything the mapped files follow from (the tape, the DXF/SVG files it
    reads, the mesh and the cell by content, the options): NAME.path.json's ``inputs_sha256``."""
    o = options
    # tape.path_report names the DXF/SVG files the tape reads, by sha256
    return inputs_digest("tapeplan.path", tape=tape.sha256, tape_path=tape.path_report,
                         object=mesh_sha256, cell=cell.document,
                         surface=o.surface, step_mm=o.step_mm, units=o.units, flip_normals=o.flip_normals,
                         step_tolerance_mm=o.step_tolerance_mm, max_phi_deg=o.max_phi_deg, plot=o.plot,
                         # only when given: the default follows from the cell, already in the digest
                         **({} if o.max_crease_deg is None else {"max_crease_deg": o.max_crease_deg}))


def load_part(mesh_file: Path, options: MapOptions) -> SurfaceMesh:
    """The part's mesh read as ``options`` say (units, flip_normals, STEP tolerance)."""
    from tapeplan.formats.mesh_file import load_mesh

    return load_mesh(mesh_file, units=options.units, flip_normals=options.flip_normals,
                     step_tolerance_mm=options.step_tolerance_mm)


def part_model(mesh: SurfaceMesh, options: MapOptions) -> SurfaceModel:
    """The surface model ``options.surface`` names on the part (built once per part)."""
    return surface_model(mesh, options.surface)


def map_tape(tape: Tape, mesh: SurfaceMesh, model: SurfaceModel, cell: Cell, options: MapOptions,
             where: str | None = None) -> MappedTape:
    """Map ``tape`` onto the part ``mesh`` with its surface ``model`` (:func:`part_model` of the
    same ``options``): the start on the part, the path mapped every ``step_mm``, the controller
    stage (spline, eqs. (37), (38); edges and strain; roll reach, Remark 2; splitting, Remarks
    1, 5) and the mount check.  ``where`` names the tape in errors (default: its file, else its
    name).  Raises InputError for a tape that cannot lie on the part, GeometryError (exit 3)
    at a crease the roll cannot follow."""
    from tapeplan.formats.mesh_file import check_tape_fits
    from tapeplan.geometry.mapping import find_start, map_path
    from tapeplan.path.stage import controller_stage
    from tapeplan.robot.mounting import mount_check

    t0 = time.perf_counter()
    if where is None:
        where = f"{tape.source if tape.source is not None else tape.name}: placement"
    # Before any mapping: a tape that cannot lie on the part is most likely a unit mix-up.
    check_tape_fits(mesh, tape.path.total_length, tape.width_mm)
    start = find_start(mesh, tape.placement.start_mm, tape.placement.direction, tape.placement.tolerance_mm,
                       where=where)
    t1 = time.perf_counter()
    mp = map_path(model, tape.path, start, step_mm=options.step_mm,
                  crease=crease_rule(cell.roll, cell.process.normal_force_n, options.max_crease_deg))
    t2 = time.perf_counter()
    max_phi_rad = np.radians(options.max_phi_deg)
    stage = controller_stage(model, tape.path, start, mp, tape.width_mm, tape.strain_limit, cell.roll,
                             bridging_limit_mm(cell, NORMAL_FORCE_TOLERANCE), max_phi_rad)
    # how the part sits on the sensor: the tape's placement.mount, else the cell's mount
    mount = tape.placement.mount or cell.mount
    check = mount_check(mesh.vertices, mp.normals[0], mount.xyz_mm, mount.rpy_deg,
                        "tape" if tape.placement.mount else "cell")
    t3 = time.perf_counter()
    files = {"path_csv": f"{tape.name}.path.csv", "frames_csv": f"{tape.name}.frames.csv",
             "manifest": f"{tape.name}.path.json"}
    if options.plot:
        files["plot_png"] = f"{tape.name}.png"
    document = path_document(tape, mesh, mp, stage, files, cell.roll, cell.source, max_phi_rad,
                             options.flip_normals, options.step_tolerance_mm,
                             map_digest(tape, mesh.sha256, cell, options), mounting=mounting_entry(check))
    return MappedTape(tape=tape, start=start, mapped=mp, stage=stage, mount=check, files=files, document=document,
                      timings={"prepare_s": t1 - t0, "map_s": t2 - t1, "controller_path_s": t3 - t2})


def write_mapped(out_dir: Path, mapped: MappedTape, mesh: SurfaceMesh) -> list[Path]:
    """Write a mapped tape's files into ``out_dir``, all or none (formats/files.AtomicOutputs);
    the files written.  ``mesh``: the part (for NAME.png)."""
    tape, stage, files = mapped.tape, mapped.stage, mapped.files
    with AtomicOutputs(out_dir) as out:
        write_csv(out.path(files["path_csv"]), path_csv_columns(mapped.mapped), PATH_CSV_COMMENT)
        write_csv(out.path(files["frames_csv"]), frames_csv_columns(stage.rows), FRAMES_CSV_COMMENT)
        if len(stage.parts) > 1:
            for k, part in enumerate(stage.parts, start=1):
                write_csv(out.path(part_frames_csv(tape.name, k)), frames_csv_columns(part.rows),
                          FRAMES_CSV_COMMENT)
        if "plot_png" in files:
            from tapeplan.render.plots import plot_tape

            plot_tape(out.path(files["plot_png"]), mesh, tape.name, tape.width_mm, stage.rows,
                      [p.part.from_mm for p in stage.parts[1:]], tape.strain_limit, mount=mapped.mount)
        write_json(out.path(files["manifest"]), mapped.document)
    return list(out.finals)


def run_map(tape_file: Path, object_file: Path | None = None, surface: str | None = None,
            step_mm: float = 4.0, out_dir: Path | None = None, units: str = "mm",
            flip_normals: bool = False, step_tolerance_mm: float = 0.01, cell_file: Path | None = None,
            max_phi_deg: float = 60.0, plot: bool = False, force: bool = False,
            max_crease_deg: float | None = None) -> dict:
    """``tapeplan map``: tape + mesh → NAME.path.csv and NAME.path.json in out_dir.

    The files read, :func:`map_tape` called, its files written (options: :class:`MapOptions`).
    Nothing is redone when NAME.path.json records the same inputs (tape, mesh and cell by
    content, the options; :func:`map_digest`) and its files are there, unless ``force``."""
    t0 = time.perf_counter()
    tape = load_tape(Path(tape_file))
    cell = load_cell(cell_file)
    options = MapOptions(surface=surface, step_mm=step_mm, units=units, flip_normals=flip_normals,
                         step_tolerance_mm=step_tolerance_mm, max_phi_deg=max_phi_deg, max_crease_deg=max_crease_deg,
                         plot=plot)
    mesh_file = Path(object_file) if object_file is not None else tape.placement.object_path
    if mesh_file is None:
        raise InputError(f"{tape_file}: placement.object is missing and no --object was given")
    out_dir = Path(out_dir) if out_dir is not None else Path(".")
    digest = map_digest(tape, file_sha256(mesh_file), cell, options)
    done = None if force else up_to_date(out_dir / f"{tape.name}.path.json", digest, path_outputs)
    if done is not None:
        return path_summary(done) | {"out_dir": out_dir.as_posix(), "written": [], "skipped": True, "timings": {}}
    t1 = time.perf_counter()
    mesh = load_part(mesh_file, options)
    t2 = time.perf_counter()
    mapped = map_tape(tape, mesh, part_model(mesh, options), cell, options, where=f"{tape_file}: placement")
    t3 = time.perf_counter()
    written = write_mapped(out_dir, mapped, mesh)
    # Timings go to the summary only: the files are the same for the same inputs.
    timings = {"read_tape_s": t1 - t0, "load_s": t2 - t1, **mapped.timings, "write_s": time.perf_counter() - t3}
    return path_summary(mapped.document) | {"out_dir": out_dir.as_posix(), "written": [f.name for f in written],
                                            "skipped": False,
                                            "timings": {k: round(v, 6) for k, v in timings.items()}}

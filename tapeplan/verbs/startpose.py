"""``tapeplan startpose``: for each part of a mapped tape, the start-pose search and the plan
(robot/search, robot/part_plan), written to NAME[.partK].plan/ (plan.json, trajectory.csv,
joints.csv, approach.csv) and summarised.
"""

from __future__ import annotations

import functools
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION
from tapeplan.errors import GeometryError, InputError
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.files import AtomicOutputs, write_csv, write_json
from tapeplan.formats.path_document import PathDocument, read_path_document, resolve_mesh
from tapeplan.formats.plan_document import (
    APPROACH_CSV_COMMENT,
    JOINTS_CSV_COMMENT,
    TRAJECTORY_CSV_COMMENT,
    approach_csv_columns,
    joints_csv_columns,
    plan_document,
    trajectory_csv_columns,
)
from tapeplan.formats.rejections import start_failure_document, start_failure_message
from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
from tapeplan.formats.mesh_file import STEP_SUFFIXES, load_mesh
from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.path.controller_path import controller_path_from_document
from tapeplan.path.roll_reach import bridging_warning
from tapeplan.robot.cell import Cell, with_mount
from tapeplan.robot.model import load_robot
from tapeplan.robot.advice import StartFailure, start_failure
from tapeplan.robot.mounting import mount_check
from tapeplan.robot.part_plan import NoFeasibleStart, PartPlan, choose_start, plan_part
from tapeplan.robot.path_coordinates import path_table
from tapeplan.robot.search import SearchContext, SearchGrid, StartInRoll, make_context, search, start_in_roll, \
    start_worker_server

#: Imported by the search's fork server: its workers start with numba's kernels loaded.
SEARCH_WORKER = "tapeplan.verbs.search_worker"


def search_context(path_doc: dict, mesh: SurfaceMesh, cell: Cell) -> SearchContext:
    """A part's search context from what can be sent to a worker process: the part's
    controller-path spline document, the part's mesh (read once, by the verb: a worker does not
    read or tessellate the file again) and the cell.  Called in each worker's initializer
    (``search``'s context factory) and once here."""
    table = path_table(controller_path_from_document(path_doc))
    return make_context(load_robot(), cell, table, mesh)


@dataclass(frozen=True)
class StartposeOptions:
    """The options of ``startpose``, validated on construction (InputError with the CLI's option
    names): the search ``grid``, the worker processes (they change how fast, not what), the
    sample time of joints.csv and approach.csv (s)."""

    grid: SearchGrid = field(default_factory=SearchGrid)
    workers: int = 1
    joints_rate_s: float = 0.001

    def __post_init__(self):
        if not (self.joints_rate_s > 0 and np.isfinite(self.joints_rate_s)):
            raise InputError(f"--rate must be a positive number of ms (got {self.joints_rate_s * 1000})")
        if self.workers < 1:
            raise InputError(f"--workers must be at least 1 (got {self.workers})")
        g = self.grid
        for opt, v in (("--arm-angle-step", g.arm_angle_step_deg), ("--roll-angle-step", g.roll_angle_step_deg)):
            if not (0 < v <= 360):
                raise InputError(f"{opt} must be between 0 and 360 degrees (got {v:g})")
        if not (0 <= g.roll_angle_max_deg <= 90) or not (0 <= g.mount_angle_step_deg <= 360):
            raise InputError("--roll-angle-max must be within 0 … 90 and --mount-angle-step within 0 … 360 degrees")


@dataclass(frozen=True)
class PlannedPart:
    """One part's plan: its label (NAME or NAME.partK), the plan (robot/part_plan.PartPlan), its
    plan.json ``document`` without ``files`` and ``files_sha256`` (the writer adds them), the
    warnings it carries and the stage timings (s; summaries only)."""

    label: str
    plan: PartPlan
    document: dict
    warnings: tuple[str, ...]
    timings: dict


@dataclass(frozen=True)
class StartPlans:
    """Every part of a mapped tape planned (``plan_starts``), in the manifest's order."""

    tape_name: str
    parts: tuple[PlannedPart, ...]


def _context_for(doc: dict, mesh: SurfaceMesh, cell: Cell):
    """The search's context factory for the part on another cell (another mount)."""
    return functools.partial(search_context, doc, mesh, cell)


def plan_digest(path: PathDocument, cell: Cell, options: StartposeOptions, label: str) -> str:
    """The sha256 of what part ``label``'s plan follows from (plan.json's ``inputs_sha256``): the
    path manifest (``path.sha256``) and the cell with the tape's mount, by content; the grid and
    rate (not the workers, which do not change the result)."""
    cell = with_mount(cell, path.mount)
    return inputs_digest("tapeplan.plan", path_manifest=path.sha256, cell=cell.document, grid=asdict(options.grid),
                         joints_rate_s=options.joints_rate_s, part=label)


def plan_starts(path: PathDocument, mesh: SurfaceMesh, cell: Cell, options: StartposeOptions, progress=None,
                choose_among=None, labels=None) -> StartPlans:
    """Search the start pose of each part of the mapped tape ``path`` (robot/search.search) and
    plan it (robot/part_plan.choose_start, plan_part) on the part ``mesh`` in ``cell`` (the
    tape's placement.mount applied here).  ``progress(label, done, total)`` is told how the
    search goes; ``choose_among`` (results → the CandidateResult to plan next, or None) replaces
    robot/search.choose in the start choice; ``labels``: plan only these parts (None: all).
    Raises GeometryError (exit 3) naming the part when a part has no start pose, with the
    ``--json`` failure summary as ``details`` (its ``out_dir`` None: the caller's to fill)."""
    planned = []
    for p in path.parts:
        if labels is not None and p.label not in labels:
            continue
        searched = search_part(path, p.label, mesh, cell, options, progress=progress, choose_among=choose_among)
        t3 = time.perf_counter()
        planned.append(planned_part(path, p.label, mesh, cell, options, searched.ctx, searched.start,
                                    plan_digest(path, cell, options, p.label),
                                    searched.timings | {"prepare_s": round(searched.timings["prepare_s"], 3)}, t3,
                                    mount_warnings=searched.mount_warnings))
    return StartPlans(tape_name=path.tape_name, parts=tuple(planned))


@dataclass(frozen=True)
class SearchedPart:
    """One part searched (``search_part``): its search context, the results (every candidate in
    index order, those rejected when planned in time with their reasons), the start chosen from
    them (robot/part_plan.StartChoice) and the stage timings (s)."""

    ctx: SearchContext
    results: tuple
    start: object
    mount_warnings: tuple
    timings: dict


def search_part(path: PathDocument, label: str, mesh: SurfaceMesh, cell: Cell, options: StartposeOptions,
                progress=None, choose_among=None, results=None, previous_q=None, reading=None) -> SearchedPart:
    """Part ``label`` of the mapped tape ``path``: its search (robot/search.search; ``results``:
    a kept search's instead) and the start chosen (robot/part_plan.choose_start, with
    ``previous_q`` (rad) the transfer from there in the score).  Raises GeometryError (exit 3)
    naming the part when it has no start pose (with the failure advice).  ``reading``: the search's
    results → the results to choose from (a program chooses from them as it keeps them)."""
    cell = with_mount(cell, path.mount)
    name, path_json, grid, workers, rate = path.tape_name, path.file, options.grid, options.workers, \
        options.joints_rate_s
    t0 = time.perf_counter()
    p = next(q for q in path.parts if q.label == label)
    doc = p.controller_path
    factory = functools.partial(search_context, doc, mesh, cell)
    ctx = factory()
    mounted = startpose_mount_check(path, mesh, cell)
    t1 = t2 = time.perf_counter()
    if results is None:
        in_roll = start_in_roll(ctx)
        if in_roll is not None:
            raise start_in_roll_error(path_json, name, label, None, in_roll, cell, _mount_warnings(path, mounted))
        t1 = time.perf_counter()
        told = (lambda d, n, lb=label: progress(f"searching {lb}", d, n)) if progress else None
        results = search(ctx, grid, workers, factory, progress=told, preload=(SEARCH_WORKER,))
        results = results if reading is None else reading(results)
        t2 = time.perf_counter()
    try:
        start = choose_start(ctx, list(results), rate, previous_q=previous_q,
                             **({} if choose_among is None else {"choose_among": choose_among}))
    except NoFeasibleStart as exc:
        failure = start_failure(ctx, exc.results, factory, functools.partial(_context_for, doc, mesh), grid,
                                workers, rate, mesh.vertices, path.start_normal, mounted, progress, label,
                                preload=(SEARCH_WORKER,))
        raise no_start_error(path_json, name, label, failure, _mount_warnings(path, mounted)) from None
    t3 = time.perf_counter()
    return SearchedPart(ctx=ctx, results=tuple(results), start=start, mount_warnings=tuple(_mount_warnings(path, mounted)),
                        timings={"prepare_s": t1 - t0, "search_s": round(t2 - t1, 3), "plan_s": round(t3 - t2, 3)})


def _mount_warnings(path: PathDocument, mounted) -> list[str]:
    return list(mounted.warnings) if mounted else list((path.mounting or {}).get("warnings", []))


def planned_part(path: PathDocument, label: str, mesh: SurfaceMesh, cell: Cell, options: StartposeOptions,
                 ctx: SearchContext, start, digest: str, timings: dict, t_chosen: float,
                 mount_warnings=(), start_choice: dict | None = None) -> PlannedPart:
    """Part ``label`` planned from its chosen start (robot/part_plan.plan_part) with its
    plan.json document (``inputs_sha256`` = ``digest``; ``start_choice``: the program's account
    of a transfer-aware choice, added as plan.json's ``start_choice``)."""
    cell = with_mount(cell, path.mount)
    part = plan_part(ctx, start)
    t4 = time.perf_counter()
    p = next(q for q in path.parts if q.label == label)
    warnings = list(mount_warnings) + bridging_warning(p.roll_bridging)
    speed = part.speed_limits
    if not speed.admissible:
        warnings.append(f"the process speed {part.phases.speed * 1000:g} mm/s is not admissible on this path: "
                        f"the {speed.binding_limit} limit allows {speed.max_constant_speed_mm_s:.1f} mm/s")
    document = plan_document(path, Path(mesh.source), cell, label, p.controller_path, part, warnings, options.grid,
                             digest)
    if start_choice is not None:
        document["start_choice"] = start_choice
    return PlannedPart(label=label, plan=part, document=document, warnings=tuple(warnings),
                       timings=timings | {"limits_s": round(t4 - t_chosen, 3)})


PLAN_FILES = {"plan": "plan.json", "trajectory": "trajectory.csv", "joints": "joints.csv", "approach": "approach.csv"}


def write_plans(out_dir: Path, plans: StartPlans) -> list[Path]:
    """Write each planned part to ``out_dir``/LABEL.plan/ (each directory all or none); the
    plan directories."""
    dirs = []
    for p in plans.parts:
        plan_dir = Path(out_dir) / f"{p.label}.plan"
        with AtomicOutputs(plan_dir) as out:
            _write_plan_files(out, dict(PLAN_FILES), dict(p.document), p.plan)
        dirs.append(plan_dir)
    return dirs


def run_startpose(path_json: Path, cell_file: Path | None = None, out_dir: Path | None = None,
                  grid=None, workers: int = 1, joints_rate_s: float = 0.001, progress=None,
                  force: bool = False) -> dict:
    """``tapeplan startpose``: search the start pose of each part and write NAME[.partK].plan/.

    The files read, :func:`plan_starts` called, its plans written (:func:`write_plans`).
    Nothing is redone when every part's plan.json records the same inputs
    (:func:`plan_digest`) and its files are there, unless ``force``."""
    path_json = Path(path_json)
    manifest = read_path_document(path_json)
    cell = load_cell(cell_file)
    options = StartposeOptions(grid=grid or SearchGrid(), workers=workers, joints_rate_s=joints_rate_s)
    mesh_file = resolve_mesh(manifest.object, path_json)
    name = manifest.tape_name
    out_dir = Path(out_dir) if out_dir is not None else path_json.parent
    labels = [p.label for p in manifest.parts]
    done = [None if force else up_to_date(out_dir / f"{label}.plan" / "plan.json",
                                          plan_digest(manifest, cell, options, label))
            for label in labels]
    if all(d is not None for d in done):
        return _startpose_summary(name, [_plan_summary(label, out_dir / f"{label}.plan", d, len(d["candidates"]), {})
                                         for label, d in zip(labels, done)], out_dir, skipped=True)
    if options.workers > 1 and Path(mesh_file).suffix.lower() in STEP_SUFFIXES:
        # OpenCASCADE may read it: then the workers come from the fork server, not from this
        # process (robot.search.can_fork_workers), and the server warms up while the part is read
        start_worker_server((SEARCH_WORKER,))
    # Read once, with the options the tape was mapped with (a STEP file at its tolerance);
    # the search's workers get the mesh itself.
    mesh = load_mesh(mesh_file, units=manifest.object.units, flip_normals=manifest.object.flip_normals,
                     step_tolerance_mm=manifest.object.step_tolerance_mm)
    try:
        plans = plan_starts(manifest, mesh, cell, options, progress=progress)
    except GeometryError as exc:
        if exc.details is not None:
            exc.details["out_dir"] = out_dir.as_posix()
        raise
    # All parts planned: only now write (a failure above leaves nothing behind).
    write_plans(out_dir, plans)
    # Timings go to the summary only: the plan's files are the same for the same inputs.
    return _startpose_summary(name, [_plan_summary(p.label, out_dir / f"{p.label}.plan", p.document,
                                                   len(p.plan.results), p.timings) for p in plans.parts],
                              out_dir, skipped=False)


def startpose_mount_check(manifest, mesh: SurfaceMesh, cell: Cell):
    """The mount checks of ``map`` (robot.mounting.mount_check) again, with the mount this
    run uses (placement.mount, else this cell's): a mount point far from the part or a tape
    side facing away from the roll, each with its fix.  None when the manifest has no start
    normal (older manifests: their ``mounting`` warnings are used)."""
    if manifest.start_normal is None:
        return None
    mount = cell.mount
    return mount_check(mesh.vertices, manifest.start_normal, mount.xyz_mm, mount.rpy_deg,
                       "tape" if manifest.mount else "cell")


def no_start_error(path_json, name, label, failure: StartFailure, warnings) -> GeometryError:
    """The exit-3 error when no candidate passed: robot/advice's StartFailure in words
    (formats/rejections).  ``details`` is the ``--json`` summary of the failure (its
    ``out_dir`` None: the caller's to fill)."""
    message = f"{path_json}: {label}: {start_failure_message(failure)}"
    details = {"format_version": FORMAT_VERSION, "kind": "tapeplan.startpose", "tape": name, "failed": True,
               "exit_code": GeometryError.exit_code, "error": message, "part": label, "parts": [],
               "rejections": start_failure_document(failure), "warnings": list(warnings),
               "out_dir": None, "skipped": False}
    return GeometryError(message, details=details)


def start_in_roll_error(path_json, name, label, out_dir, in_roll: StartInRoll, cell: Cell,
                        warnings) -> GeometryError:
    """The exit-3 error when the part is on the roll already where phase 1 starts: how deep and
    where, and the approach distance that starts it off the roll (every candidate starts there,
    so no search can help)."""
    approach = cell.process.approach_distance_mm
    where = (f"{in_roll.depth_mm:.2f} mm into it at ({', '.join(f'{v:.1f}' for v in in_roll.where_mm)}) mm of the part"
             if in_roll.depth_mm > 0 else "a face of the part crosses its surface")
    fix = (f"set process.approach_distance to at least {in_roll.approach_needed_mm:g} mm in the cell file"
           if np.isfinite(in_roll.approach_needed_mm) else "move the tape's start away from the part's other faces")
    message = (f"{path_json}: {label}: the part is on the roll already where contact establishment starts "
               f"(ξ3 = {approach:g} mm; {where}): phase 1 must start off the roll — {fix}")
    details = {"format_version": FORMAT_VERSION, "kind": "tapeplan.startpose", "tape": name, "failed": True,
               "exit_code": GeometryError.exit_code, "error": message, "part": label, "parts": [],
               "start_in_roll": {"depth_mm": in_roll.depth_mm, "where_mm": in_roll.where_mm,
                                 "approach_distance_mm": approach,
                                 "approach_needed_mm": in_roll.approach_needed_mm
                                 if np.isfinite(in_roll.approach_needed_mm) else None},
               "warnings": list(warnings), "out_dir": None if out_dir is None else Path(out_dir).as_posix(),
               "skipped": False}
    return GeometryError(message, details=details)


def _write_plan_files(out: AtomicOutputs, files: dict, doc: dict, part: PartPlan) -> None:
    write_csv(out.path(files["trajectory"]), trajectory_csv_columns(part.trajectory), TRAJECTORY_CSV_COMMENT)
    write_csv(out.path(files["joints"]), joints_csv_columns(part.joints), JOINTS_CSV_COMMENT)
    write_csv(out.path(files["approach"]), approach_csv_columns(part.approach), APPROACH_CSV_COMMENT)
    doc["files"] = files
    # What a controller (and simulate) runs is checked against these: an edited or truncated
    # CSV is refused instead of executed.
    doc["files_sha256"] = {name: file_sha256(tmp) for name, tmp in out.pending_for(files, exclude=("plan",))}
    write_json(out.path(files["plan"]), doc)


def _plan_summary(label, plan_dir, doc, n, timings) -> dict:
    return {"part": label, "plan_dir": plan_dir.as_posix(), "candidates": n, "feasible": doc["search"]["feasible"],
            "search_s": timings.get("search_s", 0.0), "timings": timings, "chosen": doc["chosen"], "naive": doc["naive"],
            "q_start_rad": doc["q_start_rad"], "duration_s": doc["duration_s"], "speed_limits": doc["speed_limits"],
            "tracking": doc["tracking"], "warnings": doc["warnings"]}


def _startpose_summary(name: str, summaries: list[dict], out_dir: Path, skipped: bool) -> dict:
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.startpose", "tape": name, "failed": False,
            "parts": summaries,
            "warnings": [w for s in summaries for w in s["warnings"]], "out_dir": Path(out_dir).as_posix(),
            "skipped": skipped}

"""``tapeplan program``: every tape of one part — mapped, planned, ordered, with the moves
between them — into one program directory.

The part is read and its surface model built once.  Per tape: the map (DIR/tapes/NAME/
NAME.path.json …) and the start-pose search and plan (DIR/tapes/NAME/NAME[.partK].plan/),
each skipped when its inputs (sha256) are unchanged.  Then the order (robot/sequence: given,
or the shortest cycle within ``after``), the transfers between the tapes (robot/transfer),
the overlaps of their footprints and the cut sheet, and last program.json.

Nothing is lost: a tape that cannot be mapped or planned (exit 3) is named with why, and the
others are still planned and written; each tape's files, each transfer and the program's own
files are written atomically (formats/files.AtomicOutputs), program.json last, so a killed run
leaves no half-written file and the next run redoes only what is missing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tapeplan import FORMAT_VERSION
from tapeplan.errors import GeometryError, InputError
from tapeplan.formats.cell_file import load_cell
from tapeplan.formats.files import AtomicOutputs, write_bytes, write_csv, write_json
from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import path_outputs
from tapeplan.formats.program_file import Program, load_program
from tapeplan.formats.stamp import file_sha256, inputs_digest, up_to_date
from tapeplan.geometry.surface_models import surface_model
from tapeplan.robot.cell import with_mount
from tapeplan.robot.search import SearchGrid
from tapeplan.robot.sequence import best_order, keeps, moves_time

from tapeplan.verbs.program_moves import (JOINTS_RATE_S, PROGRAM_JOINTS_CSV_COMMENT, PlanWorlds, cycle_time,
                                          moves_of, program_joints, read_plan_ends, timeline)


@dataclass(frozen=True)
class TapeOutcome:
    """One tape's map and plans: its directory (relative to DIR), the path manifest, the plan
    directories of its parts in order (relative to DIR), or why it could not be planned; whether
    its map, its search and its plans were up to date."""

    name: str
    tape_dir: str
    manifest: str | None
    plans: tuple[str, ...]
    failed: str | None
    mapped_skipped: bool
    planned_skipped: bool
    searched_skipped: bool = False


def _tell(progress, label, done, total):
    if progress is not None:
        progress(label, done, total)


def map_options(program: Program):
    """``map``'s options record (verbs/map.MapOptions) of the program."""
    from tapeplan.verbs.map import MapOptions

    return MapOptions(surface=program.surface, step_mm=program.step_mm, units=program.units,
                      flip_normals=program.flip_normals, step_tolerance_mm=program.step_tolerance_mm,
                      max_phi_deg=program.max_phi_deg)


def startpose_options(program: Program, workers: int):
    """``startpose``'s options record (verbs/startpose.StartposeOptions) of the program."""
    from tapeplan.verbs.startpose import StartposeOptions

    s = program.search
    grid = SearchGrid(s["arm_angle_step"], s["roll_angle_max"], s["roll_angle_step"], s["mount_angle_step"])
    return StartposeOptions(grid=grid, workers=workers, joints_rate_s=JOINTS_RATE_S)


def plan_tapes(program: Program, out_dir: Path, workers: int, force: bool, progress, home_q: np.ndarray):
    """Map, search and plan every tape; returns (outcomes in the listed order, the order (names of
    the planned tapes), how it was found, each plan's ends (verbs/program_moves.PlanEnds) as read
    back, and (the part's mesh, its surface model) when they were needed here, else None: the
    caller reads them only if not).

    Per tape, in the listed order: the map (verbs/map.map_tape) and each part's start-pose search
    with its naive choice (verbs/startpose.search_part: the best start with no previous tape),
    kept in DIR/tapes/NAME/LABEL.search.json (formats/search_results) by the tape's own digest
    (map_digest, plan_digest): neither depends on the other tapes.  Then the order: given, or
    auto from the transfer estimates between the naive starts and ends (``tape_order``).  Then,
    along that order, each part's start chosen with the transfer from where the previous plan
    ends in the score (robot/part_plan.choose_start(previous_q=...)) from the kept results, and
    planned; its plan.json's digest is the search's and that end configuration, so a changed
    tape re-plans the next only when its own end moved.  The part is read, and its surface model
    built, once and only when some tape needs them; a tape that fails (exit 3) is kept with its
    reason."""
    from tapeplan.formats.files import to_jsonable
    from tapeplan.formats.path_document import read_path_document
    from tapeplan.formats.search_results import (NaiveChoice, kept_search_of, normalized, read_search,
                                                 search_document, write_search)
    from tapeplan.verbs.map import map_digest, map_tape, write_mapped
    from tapeplan.verbs.startpose import StartPlans, plan_digest, planned_part, search_part, write_plans

    cell = load_cell(program.cell_file)
    mopts, sopts = map_options(program), startpose_options(program, workers)
    object_sha = file_sha256(program.object_path)
    mesh = model = None

    def part():
        nonlocal mesh
        if mesh is None:  # once for every tape that needs it; not at all when every tape is up to date
            mesh = load_mesh(program.object_path, units=program.units, flip_normals=program.flip_normals,
                             step_tolerance_mm=program.step_tolerance_mm)
        return mesh

    found = {}  # name → (rel, manifest rel, path, labels, kept searches, mapped_before, searched_before) or failure
    n = len(program.tapes)
    for k, pt in enumerate(program.tapes):
        _tell(progress, "mapping and searching the tapes", k, n)
        tape_dir = out_dir / "tapes" / pt.name
        rel = tape_dir.relative_to(out_dir).as_posix()
        manifest = tape_dir / f"{pt.name}.path.json"
        digest = map_digest(pt.tape, object_sha, cell, mopts)
        mapped_before = not force and up_to_date(manifest, digest, path_outputs) is not None
        if not mapped_before:
            if model is None:
                model = surface_model(part(), program.surface)
            try:
                mapped = map_tape(pt.tape, part(), model, cell, mopts,
                                  where=f"{program.source}: {pt.where} ({pt.name}): placement")
            except GeometryError as exc:
                found[pt.name] = TapeOutcome(pt.name, rel, None, (), f"cannot be mapped: {exc}", False, False)
                continue
            write_mapped(tape_dir, mapped, part())
        path = read_path_document(manifest)
        labels = [p.label for p in path.parts]
        kept, searched_before = {}, True
        try:
            for label in labels:
                where = tape_dir / f"{label}.search.json"
                sdigest = plan_digest(path, cell, sopts, label)
                if not force and up_to_date(where, sdigest, lambda doc: ()) is not None:
                    kept[label] = (sdigest, read_search(where))
                    continue
                searched_before = False
                done = search_part(path, label, part(), cell, sopts, progress=progress, reading=normalized)
                start = done.start
                naive = NaiveChoice(start.chosen.candidate.index, start.chosen.q_start, start.joints.q[-1],
                                    start.score)
                doc = search_document(start.results, naive, sdigest)
                with AtomicOutputs(tape_dir) as out:
                    write_search(out.path(where.name), doc)
                kept[label] = (sdigest, kept_search_of(to_jsonable(doc)))
        except GeometryError as exc:
            found[pt.name] = TapeOutcome(pt.name, rel, f"{rel}/{manifest.name}", (), f"has no start pose: {exc}",
                                         mapped_before, False, False)
            continue
        found[pt.name] = (rel, f"{rel}/{manifest.name}", path, labels, kept, mapped_before, searched_before)
    _tell(progress, "mapping and searching the tapes", n, n)

    searched = [name for name, f in found.items() if not isinstance(f, TapeOutcome)]
    from tapeplan.robot.model import load_robot

    robot = load_robot()
    first = [found[name][4][found[name][3][0]][1].naive.q_start for name in searched]
    last = [found[name][4][found[name][3][-1]][1].naive.q_end for name in searched]
    order, how = tape_order(program, searched, first, last, home_q, robot) if searched else ([], {"method": "given"})

    from tapeplan.robot.plan import motion_limits

    limits = motion_limits(robot)
    sequence = [(name, label) for name in order for label in found[name][3]]
    # where each plan's successor starts when chosen with no tape before it (home after the last)
    following = {key: found[nxt[0]][4][nxt[1]][1].naive.q_start for key, nxt in zip(sequence, sequence[1:])}
    previous, previous_plan = None, None  # the previous plan's end configuration (rad) as joints.csv has it
    planned, ends = {}, {}
    for k, name in enumerate(order):
        _tell(progress, "choosing the starts along the order", k, len(order))
        rel, manifest, path, labels, kept, mapped_before, searched_before = found[name]
        tape_dir = out_dir / rel
        plans, planned_before = [], True
        try:
            for label in labels:
                sdigest, search = kept[label]
                plan = f"{rel}/{label}.plan"
                next_q = following.get((name, label), home_q)
                digest = inputs_digest("tapeplan.plan", search=sdigest,
                                       previous_q_rad=None if previous is None else previous.tolist(),
                                       next_q_rad=next_q.tolist())
                if force or up_to_date(out_dir / plan / "plan.json", digest) is None:
                    planned_before = False
                    t0 = time.perf_counter()
                    done = search_part(path, label, part(), cell, sopts, results=search.results, previous_q=previous)
                    choice = start_choice_record(done.start, search, previous, previous_plan, next_q, limits)
                    if choice["kept"] == "naive" and done.start.chosen.candidate.index != search.naive.index:
                        done = search_part(path, label, part(), cell, sopts, results=search.results)
                    t1 = time.perf_counter()
                    pp = planned_part(path, label, part(), cell, sopts, done.ctx, done.start, digest,
                                      {"prepare_s": 0.0, "search_s": 0.0, "plan_s": round(t1 - t0, 3)}, t1,
                                      mount_warnings=done.mount_warnings, start_choice=choice)
                    write_plans(tape_dir, StartPlans(tape_name=name, parts=(pp,)))
                plans.append(plan)
                ends[plan] = read_plan_ends(out_dir, plan)  # read once: the moves use them too
                previous, previous_plan = ends[plan].q_end, plan
        except GeometryError as exc:
            planned[name] = TapeOutcome(name, rel, manifest, (), f"has no start pose: {exc}", mapped_before, False,
                                        searched_before)
            continue
        planned[name] = TapeOutcome(name, rel, manifest, tuple(plans), None, mapped_before, planned_before,
                                    searched_before)
    _tell(progress, "choosing the starts along the order", len(order), len(order))
    outcomes = [found[pt.name] if isinstance(found[pt.name], TapeOutcome) else planned[pt.name] for pt in program.tapes]
    failed_late = [o.name for o in outcomes if o.failed is not None and o.name in order]
    return outcomes, [name for name in order if name not in failed_late], how, ends, (mesh, model)


def start_choice_record(start, search, previous_q, previous_plan, next_q, limits) -> dict:
    """plan.json's ``start_choice``: the plan it follows (None: the first), where that ended and
    where the next plan's naive start is (rad; home after the last), and for the start chosen with
    the transfer from ``previous_q`` in the score and for the naive choice (the best with no tape
    before): the overall ``score``, the ``transfer_score`` (robot/transfer.transfer_score, what
    the choice ranks by) with its estimate (s), and ``with_next_s`` the estimate on to ``next_q``.
    ``kept``: which of the two the plan follows — the transfer-aware one unless the naive one's
    score less TRANSFER_WEIGHT_PER_S per second of both moves (in and on) is higher: the choice
    sees only the move in, and a start nearer the previous end can end farther from what comes
    next (the last tape's way home)."""
    from tapeplan.robot.transfer import TRANSFER_WEIGHT_PER_S, transfer_score, transfer_time_estimate

    naive = search.results[search.naive.index]

    def account(result, q_end):
        est_in, score_in = (None, None) if previous_q is None else transfer_score(result, previous_q, limits)
        on = transfer_time_estimate(q_end, next_q, limits)
        both = (est_in or 0.0) + on
        return {"candidate": result.candidate.index, "score": result.scores.overall, "transfer_score": score_in,
                "transfer_estimate_s": est_in, "with_next_s": on,
                "both_moves_score": result.scores.overall - TRANSFER_WEIGHT_PER_S * both}

    aware = account(start.chosen, start.joints.q[-1])
    plain = account(naive, search.naive.q_end)
    kept = "transfer-aware" if aware["both_moves_score"] >= plain["both_moves_score"] else "naive"
    return {"after_plan": previous_plan, "previous_q_rad": previous_q, "next_q_rad": next_q,
            **(aware if kept == "transfer-aware" else plain), "kept": kept, "transfer_aware": aware, "naive": plain}


# -- the order -----------------------------------------------------------------------------------

def tape_order(program: Program, names: list[str], first: list, last: list, home_q: np.ndarray, robot):
    """The tapes' order (names) and how it was found, from the transfer-time estimate
    (robot/transfer.transfer_time_estimate) between one tape's end and the next tape's start —
    ``first``/``last``: each tape's naive start and end (rad; the starts chosen with no previous
    tape: the transfer-aware choice follows the order, so the order cannot wait for it);
    ``after`` constraints on tapes that could not be planned drop."""
    from tapeplan.robot.plan import motion_limits
    from tapeplan.robot.transfer import transfer_time_estimate

    if program.order == "given" or len(names) < 2:
        return names, {"method": "given"}
    limits = motion_limits(robot)
    from_home = [transfer_time_estimate(home_q, q, limits) for q in first]
    to_home = [transfer_time_estimate(q, home_q, limits) for q in last]
    between = np.array([[transfer_time_estimate(a, b, limits) for b in first] for a in last])
    index = {n: k for k, n in enumerate(names)}
    before = [[index[b] for b in program.tape(n).after if b in index] for n in names]
    seq = best_order(from_home, between, to_home, before)
    listed = list(range(len(names)))
    return [names[k] for k in seq.order], {
        "method": seq.method, "estimated_from": "the naive starts", "estimated_moves_s": seq.moves_s,
        "estimated_moves_given_s": moves_time(listed, from_home, between, to_home) if keeps(listed, before) else None}


def after_closure(program: Program) -> dict[str, set[str]]:
    """Each tape's name → every tape the program's ``after`` puts before it (directly or
    through others)."""
    direct = {pt.name: set(pt.after) for pt in program.tapes}
    closed = {}

    def before(name, seen=()):
        if name not in closed:
            out = set()
            for b in direct.get(name, ()):
                if b not in seen:
                    out |= {b} | before(b, (*seen, name))
            closed[name] = out
        return closed[name]

    for name in direct:
        before(name)
    return closed


def plan_sequence(order: list[str], outcomes: dict) -> list[str]:
    """The plans in the order they run: each tape's parts in turn."""
    return [p for name in order for p in outcomes[name].plans]


# -- the program directory -----------------------------------------------------------------------

def tape_drawing(out_dir: Path, outcome: TapeOutcome, width_mm: float):
    """(centre, left edge, right edge) points (n, 3) mm of a mapped tape, from its frames.csv."""
    from tapeplan.formats.path_document import read_frames
    from tapeplan.path.strain import edge_direction

    x, frame, phi = read_frames(out_dir / outcome.tape_dir / f"{outcome.name}.frames.csv")
    across = edge_direction(frame, phi)
    return x, x + 0.5 * width_mm * across, x - 0.5 * width_mm * across


def program_scene(out_dir: Path, program: Program, mesh, model, outcomes: list[TapeOutcome], numbers: dict):
    """The GLB scene of the whole program in the part's frame O (mm): the part and every mapped
    tape's ribbon, named "N-NAME" in the order (nodes of render/scene, render/ribbon)."""
    from dataclasses import replace as _replace

    from tapeplan.formats.path_document import read_frames
    from tapeplan.render.ribbon import tape_nodes
    from tapeplan.render.scene import part_node, scene_of

    eye = np.eye(4)
    nodes = [part_node(mesh, eye)]
    for o in outcomes:
        if o.manifest is None:
            continue
        x, frame, phi = read_frames(out_dir / o.tape_dir / f"{o.name}.frames.csv")
        label = f"{numbers.get(o.name, 'x')}-{o.name}"
        nodes += [_replace(n, name=f"{label}.{n.name}")
                  for n in tape_nodes(model, [("", x, frame, phi)], program.tape(o.name).tape.width_mm, eye)]
    from tapeplan import __version__

    return scene_of(nodes, {"generator": f"tapeplan {__version__} program", "units": "mm",
                            "frame": "part (object frame O)", "program": program.name})


def tape_footprints(out_dir: Path, program: Program, model, outcomes: list[TapeOutcome]) -> list:
    """Each mapped tape's footprint on the part (path/footprints.frames_footprint), rebuilt from
    its frames.csv files on the surface model it was mapped on: its edges traced w/2 across the
    path, a split tape's roll passes part by part."""
    from tapeplan.formats.overlaps import read_frame_rows
    from tapeplan.path.footprints import frames_footprint

    fps = []
    for o in outcomes:
        if o.manifest is None:
            continue
        doc = written_document(out_dir / o.manifest, "tapeplan.path")
        tape_dir = out_dir / o.tape_dir
        whole = read_frame_rows(tape_dir / doc["files"]["frames_csv"])
        parts = doc["splitting"]["parts"]
        split = [(p["from_mm"], read_frame_rows(tape_dir / p["frames_csv"])) for p in parts if "frames_csv" in p]
        fps.append(frames_footprint(o.name, program.tape(o.name).tape.width_mm, model, whole,
                                    split if len(parts) > 1 else ()))
    return fps


def program_digest(program: Program, out_dir: Path, outcomes: list[TapeOutcome], sheet_width_mm, cell) -> str:
    """The inputs of the program's own files: the program file, each tape's manifest and plans
    by content (plan.json), the cell and the sheet width."""
    tapes = {o.name: {"manifest": None if o.manifest is None else file_sha256(out_dir / o.manifest),
                      "plans": [file_sha256(out_dir / p / "plan.json") for p in o.plans], "failed": o.failed}
             for o in outcomes}
    return inputs_digest("tapeplan.program", program=program.sha256, tapes=tapes, cell=cell.document,
                         sheet_width_mm=sheet_width_mm)


PROGRAM_FILES = {"manifest": "program.json", "joints": "program.joints.csv", "picture": "program.png",
                 "scene": "program.glb"}
#: The cut sheet's width when none is given (mm): a common roll width of tape stock.
DEFAULT_SHEET_WIDTH_MM = 1000.0


def run_program(program_file: Path, out_dir: Path, workers: int = 1, sheet_width_mm: float = DEFAULT_SHEET_WIDTH_MM,
                force: bool = False, progress=None) -> dict:
    """``tapeplan program``: map, plan and order every tape of a part program and write the
    program directory (see the module's docstring); returns the summary.

    Raises GeometryError (exit 3) after writing everything else when a tape could not be
    planned or a transfer found, naming it and why; its ``details`` is the summary."""
    t0 = time.perf_counter()
    program = load_program(Path(program_file))
    if workers < 1:
        raise InputError(f"--workers must be at least 1 (got {workers})")
    if not (sheet_width_mm > 0 and np.isfinite(sheet_width_mm)):
        raise InputError(f"--sheet-width must be a positive number of mm (got {sheet_width_mm})")
    out_dir = Path(out_dir)
    cell = with_mount(load_cell(program.cell_file), program.mount)
    tell = (lambda label, done, total: progress(label, done, total)) if progress else (lambda *a: None)
    home_q = np.asarray(cell.home_q, dtype=float)
    outcomes, order, how, known_ends, (mesh, model) = plan_tapes(program, out_dir, workers, force, progress, home_q)
    t1 = time.perf_counter()
    by_name = {o.name: o for o in outcomes}
    planned = [o for o in outcomes if o.failed is None]
    problems = [f"{o.name} {o.failed}" for o in outcomes if o.failed is not None]
    digest = program_digest(program, out_dir, outcomes, sheet_width_mm, cell)
    done = None if force else up_to_date(out_dir / PROGRAM_FILES["manifest"], digest)
    if done is not None:
        summary = program_summary(done, out_dir, skipped=True, outcomes=outcomes) | {"transfer_work": []}
        if done.get("failed"):
            raise GeometryError(f"{program.source}: " + "; ".join(done["failed"]), details=summary)
        return summary
    ends = {p: known_ends.get(p) or read_plan_ends(out_dir, p) for o in planned for p in o.plans}
    if mesh is None:  # the part is read once per run (a STEP file's tessellation takes seconds)
        mesh = load_mesh(program.object_path, units=program.units, flip_normals=program.flip_normals,
                         step_tolerance_mm=program.step_tolerance_mm)
    worlds = PlanWorlds(program, out_dir, mesh)
    moves, cycle, given_cycle, work = [], None, None, []
    if planned:
        try:
            plans = plan_sequence(order, by_name)
            moves = moves_of(plans, worlds, ends, home_q, cell, force, tell, work)
            cycle = cycle_time(plans, ends, moves)
            listed = [o.name for o in planned]
            if program.order == "auto" and how.get("estimated_moves_given_s") is not None and listed != order:
                # The estimate ordered the tapes; the planned transfers decide: never slower than given.
                given_plans = plan_sequence(listed, by_name)
                given_moves = moves_of(given_plans, worlds, ends, home_q, cell, force, tell, work)
                given_cycle = cycle_time(given_plans, ends, given_moves)
                if given_cycle < cycle:
                    order, plans, moves, cycle = listed, given_plans, given_moves, given_cycle
                    how["kept_given"] = "the planned transfers make the listed order the faster"
            elif program.order == "auto":
                given_cycle = cycle if listed == order else None
        except GeometryError as exc:
            problems.append(f"the transfers: {exc}")
            moves, cycle = [], None
    numbers = {name: k for k, name in enumerate(order, start=1)} if cycle is not None else {}
    t2 = time.perf_counter()
    warnings = [f"{o.name}: {w}" for o in planned for w in _plan_warnings(out_dir, o)]
    files = dict(PROGRAM_FILES)
    model = model if model is not None else surface_model(mesh, program.surface)
    # Between the tapes: the footprints' overlaps (every pair of mapped tapes), the roll of a
    # later tape over an earlier tape's edge (in the order), the flat patterns nested.
    from tapeplan.formats.overlaps import overlap_entry, overlap_text, roll_over_entry, roll_over_warning
    from tapeplan.geometry.nesting import nest_patterns, tape_pattern
    from tapeplan.path.footprints import footprint_overlaps, roll_over_edges

    tell("footprints and the cut sheet", 0, 1)
    fps = tape_footprints(out_dir, program, model, outcomes)
    overlaps = footprint_overlaps(fps)
    run_over = roll_over_edges([f for f in fps if f.name in numbers], list(numbers), cell.roll.length_mm,
                               cell.roll.radius_mm) if numbers else []
    must_follow = after_closure(program)
    warnings += [w for w in (roll_over_warning(r, order_fixed=r.over in must_follow.get(r.tape, ())) for r in run_over)
                 if w is not None]
    listed = [o.name for o in outcomes if o.manifest is not None]
    patterns = [tape_pattern(name, numbers.get(name, 0), program.tape(name).tape.path,
                             program.tape(name).tape.width_mm, program.tape(name).tape.outline_mm)
                for name in sorted(listed, key=lambda n: numbers.get(n, len(listed) + 1))]
    sheet = nest_patterns(patterns, sheet_width_mm) if patterns and sheet_width_mm is not None else None
    tell("footprints and the cut sheet", 1, 1)
    between = {"overlaps": [overlap_entry(o) | {"text": overlap_text(o)} for o in overlaps],
               "roll_over_edges": [roll_over_entry(r) for r in run_over],
               "cut_sheet": None if sheet is None else {"width_mm": sheet.width_mm, "length_mm": sheet.length_mm,
                                                        "gap_mm": sheet.gap_mm, "patterns": len(sheet.placed)}}
    with AtomicOutputs(out_dir) as out:
        spans = []
        if cycle is not None:
            segs = timeline(plans, ends, moves)
            t, q, dq, seg, spans = program_joints(segs)
            cols = ([("t", t, "%.6f")] + [(f"q{i + 1}", q[:, i], "%.10f") for i in range(7)]
                    + [(f"dq{i + 1}", dq[:, i], "%.10f") for i in range(7)] + [("segment", seg, "%d")])
            write_csv(out.path(files["joints"]), cols, PROGRAM_JOINTS_CSV_COMMENT)
        else:
            del files["joints"]
        from tapeplan.render.program_plot import plot_program

        drawn = [(numbers.get(o.name), o.name, *tape_drawing(out_dir, o, program.tape(o.name).tape.width_mm))
                 for o in sorted(outcomes, key=lambda o: numbers.get(o.name, len(outcomes) + 1))
                 if o.manifest is not None]
        plot_program(out.path(files["picture"]), mesh, f"{program.name}: {len(order)} tapes in their order", drawn)
        write_bytes(out.path(files["scene"]), program_scene(out_dir, program, mesh, model, outcomes, numbers)
                    .export(file_type="glb"))
        if sheet is not None:
            from tapeplan.formats.cut_sheet import write_cut_sheet_dxf, write_cut_sheet_svg

            files.update(cut_dxf="program.cut.dxf", cut_svg="program.cut.svg")
            write_cut_sheet_dxf(sheet, out.path(files["cut_dxf"]))
            write_cut_sheet_svg(sheet, out.path(files["cut_svg"]))
        doc = program_document(program, out_dir, outcomes, order if cycle is not None else [], how, cycle,
                               given_cycle, moves, segs if cycle is not None else [], spans, warnings, problems,
                               files, digest, between)
        write_json(out.path(files["manifest"]), doc)
    timings = {"tapes_s": round(t1 - t0, 3), "order_and_transfers_s": round(t2 - t1, 3),
               "write_s": round(time.perf_counter() - t2, 3)}
    summary = program_summary(doc, out_dir, skipped=False, outcomes=outcomes) | {"timings": timings,
                                                                                 "transfer_work": work}
    if problems:
        raise GeometryError(f"{program.source}: " + "; ".join(problems), details=summary)
    return summary


def written_document(path: Path, kind: str) -> dict:
    """A JSON document this program wrote (a plan.json, a NAME.path.json), read back through
    formats/files (its kind and format version checked)."""
    from tapeplan.formats.files import read_json_document

    return read_json_document(path, kind, (), f"not a {kind} document (not JSON)", f"not a {kind} document")


def _plan_warnings(out_dir: Path, outcome: TapeOutcome) -> list[str]:
    out = []
    for p in outcome.plans:
        doc = written_document(out_dir / p / "plan.json", "tapeplan.plan")
        out += [w for w in doc.get("warnings", []) if w not in out]
    manifest = written_document(out_dir / outcome.manifest, "tapeplan.path")
    for w in manifest.get("strain", {}).get("warnings", []):
        out.append(f"edge strain {100 * w['max_abs_strain']:.2f} % ({w['kind']}) from p = {w['from_mm']:.0f} "
                   f"to {w['to_mm']:.0f} mm")
    return out


def program_document(program: Program, out_dir: Path, outcomes, order, how, cycle, given_cycle, moves, segs, spans,
                     warnings, problems, files, digest, between) -> dict:
    """program.json (JSON-ready)."""
    number = {name: k for k, name in enumerate(order, start=1)}
    tapes = []
    for o in outcomes:
        entry = {"name": o.name, "order": number.get(o.name), "passed": o.failed is None and o.name in number,
                 "plan": o.plans[0] if o.plans else None, "plans": list(o.plans), "manifest": o.manifest,
                 "after": list(program.tape(o.name).after), "failed": o.failed}
        if o.plans:
            docs = [written_document(out_dir / p / "plan.json", "tapeplan.plan") for p in o.plans]
            entry["duration_s"] = sum(d["duration_s"] for d in docs)
            entry["scores"] = [d["chosen"]["scores"] for d in docs]
            # both scores of each part's start: its own, and with the transfer from the plan before
            entry["start_choices"] = [d.get("start_choice") for d in docs]
        if o.manifest is not None:
            m = written_document(out_dir / o.manifest, "tapeplan.path")
            entry["length_mm"] = m["length_mm"]
            entry["max_abs_strain"] = m["strain"]["max_abs_strain"]
        tapes.append(entry)
    transfers = [{"from": m.source, "to": m.target, "duration_s": m.doc["duration_s"], "via": m.doc["via"],
                  "estimate_s": m.doc["estimate_s"], "min_clearance_mm": m.doc["min_clearance_mm"],
                  "checked": m.doc["check"]["passed"], "file": f"transfers/{m.doc['files']['csv']}"}
                 for m in moves]
    return {"kind": "tapeplan.program", "name": program.name, "source": program.source.as_posix(),
            "object": {"source": program.object_path.resolve().as_posix(),
                       "sha256": file_sha256(program.object_path)},
            "units": {"length": "mm", "angle": "rad", "time": "s"},
            "order": list(order), "order_rule": program.order, "ordering": how,
            "cycle_time_s": cycle, "given_order_cycle_time_s": given_cycle,
            "tapes": tapes, "transfers": transfers,
            "timeline": [{"what": what, "label": label, "from_s": a, "to_s": b}
                         for (what, label, *_), (a, b) in zip(segs, spans)],
            "overlaps": between["overlaps"], "roll_over_edges": between["roll_over_edges"],
            "cut_sheet": between["cut_sheet"], "warnings": warnings, "failed": list(problems),
            "files": files, "inputs_sha256": digest}


def program_summary(doc: dict, out_dir: Path, skipped: bool, outcomes=None) -> dict:
    """The ``--json`` summary of ``program`` from its program.json."""
    return {"format_version": FORMAT_VERSION, "kind": "tapeplan.program", "name": doc["name"],
            "order": doc["order"], "cycle_time_s": doc["cycle_time_s"],
            "given_order_cycle_time_s": doc["given_order_cycle_time_s"], "ordering": doc["ordering"],
            "tapes": doc["tapes"], "transfers": doc["transfers"], "overlaps": doc["overlaps"],
            "roll_over_edges": doc["roll_over_edges"], "cut_sheet": doc["cut_sheet"],
            "warnings": doc["warnings"], "failed": doc["failed"], "out_dir": Path(out_dir).as_posix(),
            "files": [(Path(out_dir) / f).as_posix() for f in doc["files"].values()],
            "tape_work": [] if outcomes is None else [
                {"name": o.name, "mapped": "up to date" if o.mapped_skipped else "done",
                 "searched": "up to date" if o.searched_skipped else ("failed" if o.failed and not o.plans else "done"),
                 "planned": "up to date" if o.planned_skipped else ("done" if o.plans else "failed")}
                for o in outcomes],
            "skipped": skipped}

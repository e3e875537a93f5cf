"""Command-line interface: parses options, calls the verb (:mod:`tapeplan.verbs`), prints.

Each command imports its own verb when it runs, so a call pays only for the stages it uses
(the fixed cost that a batch script feels, bench/bench_startup.py).

Exit codes: 0 ok, 2 bad input, 3 geometrically or kinematically infeasible,
4 a check that ran and failed (1: an internal error; rerun with --debug); 130 / 143 interrupted
by SIGINT / SIGTERM (``main``: the signal becomes an exception, so the verb's clean-up runs).
"""

from __future__ import annotations

import json
import signal
import sys
import traceback
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from tapeplan.errors import EXIT_BAD_INPUT, CheckFailed, GeometryError, InputError, Interrupted, TapeplanError
from tapeplan.formats.files import to_jsonable
from tapeplan.interrupts import STOP_SIGNALS, signals_deferred, signals_raise

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Plan the robotic application of pre-cut adhesive tapes on freeform 3D objects.\n\n"
         "Files people write (tape and cell YAML) are in mm and degrees; machine outputs are in "
         "mm, rad, N, N·m and s and say so in their headers.\n\n"
         "Exit codes: 0 ok, 2 bad input, 3 geometrically infeasible, 4 a check failed, "
         "130 / 143 interrupted (SIGINT / SIGTERM).",
)


class Surface(str, Enum):
    flat = "flat"
    smooth = "smooth"
    design = "design"


class Units(str, Enum):
    mm = "mm"
    m = "m"
    inch = "in"


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show a traceback on errors.")):
    """tapeplan: map tapes onto parts, plan and check the robot motion."""


def _print(summary: dict, as_json: bool, lines: list[str]) -> None:
    """The summary on stdout (one JSON object with --json); warnings on stderr either way."""
    for line in lines:
        if line.startswith("warning: "):
            print(line, file=sys.stderr)
    if as_json:
        print(json.dumps(to_jsonable(summary), sort_keys=False, allow_nan=False))
    else:
        print("\n".join(line for line in lines if not line.startswith("warning: ")))


@app.command("map")
def map_cmd(
    tape: Path = typer.Argument(..., help="Tape file (YAML, mm and degrees)."),
    object: Optional[Path] = typer.Option(None, "--object", help="Mesh of the part (STL, OBJ, PLY, GLB, STEP); "
                                          "default: placement.object of the tape file."),
    surface: Optional[Surface] = typer.Option(None, "--surface", help="Surface model: 'design' (the default "
                                              "for a STEP part) maps onto the part's own B-rep surfaces, "
                                              "whatever --step-tolerance; 'smooth' (the default for a mesh) "
                                              "onto a smooth surface fitted to the mesh (Phong patches on "
                                              "fitted vertex normals); 'flat' is exact on the polyhedron (the "
                                              "paper's method)."),
    step: float = typer.Option(4.0, "--step", help="Sample spacing along the path, mm (the paper uses 4)."),
    out: Path = typer.Option(Path("."), "--out", help="Output directory."),
    units: Units = typer.Option("mm", "--units", help="Length unit of the mesh file's coordinates (not for STEP, which declares its own)."),
    flip_normals: bool = typer.Option(False, "--flip-normals", help="Put the tape on the other side of the faces."),
    step_tolerance: float = typer.Option(0.01, "--step-tolerance", help="Tessellation tolerance for STEP files, mm."),
    cell: Optional[Path] = typer.Option(None, "--cell", help="Work cell file (YAML, mm): the draping roll; "
                                        "default: the cell shipped with tapeplan."),
    max_phi: float = typer.Option(60.0, "--max-phi", help="Split a part before the path turns more than this "
                                  "from the part's start direction (Remark 5), degrees."),
    max_crease: Optional[float] = typer.Option(None, "--max-crease", help="Stop (exit 3) where the surface "
                                               "normal turns by more than this, degrees, within the roll's "
                                               "contact half-length (a sharp edge, a bore's rim, a plate's rim); "
                                               "default: what the cell's roll follows (23.3° for the shipped "
                                               "cell, docs/method.md)."),
    plot: bool = typer.Option(False, "--plot", help="Also write NAME.png: the tape on the part, coloured by "
                              "edge strain, and kappa_g, phi, lateral position and strain over p."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
):
    """Map a tape onto the part: NAME.path.csv, NAME.frames.csv (controller path) and NAME.path.json."""
    from tapeplan.verbs.map import run_map

    s = run_map(tape, object, surface and surface.value, step, out, units.value, flip_normals, step_tolerance,
                cell_file=cell, max_phi_deg=max_phi, plot=plot, force=force, max_crease_deg=max_crease)
    _print(s, as_json, _repair_lines(s["repairs"]) + [
        f"mapped {s['tape']}: {s['length_mm']:.3f} mm on the {s['surface']} surface, "
        f"{s['faces_crossed']} triangle transitions",
        f"start {_fmt3(s['start_mm'])} mm, end {_fmt3(s['end_mm'])} mm",
        f"controller path: position error {s['quality']['max_position_error_mm']:.2e} mm, orientation "
        f"{s['quality']['max_orientation_error_mrad']:.3f} mrad; max edge strain "
        f"{_percent(s['strain']['max_abs_strain'])} (limit {100 * s['strain']['limit']:.2f} %); "
        f"{s['parts']} part{'s' if s['parts'] > 1 else ''}",
    ] + [f"warning: edge strain {100 * w['max_abs_strain']:.2f} % ({w['kind']}) from p = {w['from_mm']:.0f} "
         f"to {w['to_mm']:.0f} mm" for w in s["strain"]["warnings"]] + [
        f"warning: the roll's core hits the part (valley deeper than the roll reaches, Remark 2) from "
        f"p = {r['from_mm']:.0f} to {r['to_mm']:.0f} mm" for r in s["roll_reach"]["unreachable"]] + [
        f"warning: {w}" for w in s.get("warnings", [])] + [
        _wrote(s),
    ])


@app.command("unroll")
def unroll_cmd(
    path_csv: Path = typer.Argument(..., help="3D path on the part: CSV with columns x, y, z (mm) at least."),
    object: Path = typer.Option(..., "--object", help="Mesh of the part the path lies on."),
    output: Path = typer.Option(..., "-o", "--output", help="Tape file to write (YAML with path.points, mm)."),
    dxf: Optional[Path] = typer.Option(None, "--dxf", help="Also write the cut outline as DXF (mm); needs --width."),
    svg: Optional[Path] = typer.Option(None, "--svg", help="Also write the cut outline as SVG (mm); needs --width."),
    width: Optional[float] = typer.Option(None, "--width", help="Tape width, mm: written to the tape file (20 if not given) and needed for the DXF outline."),
    name: Optional[str] = typer.Option(None, "--name", help="Tape name (default: the output file stem)."),
    surface: Optional[Surface] = typer.Option(None, "--surface", help="Surface model the path lies on: "
                                              "'design' (the default for a STEP part) and 'smooth' (the "
                                              "default for a mesh) use Remark 3 with the model's normals "
                                              "(inverse of map with the same model); 'flat' develops the "
                                              "polyhedron (exact inverse of map --surface flat)."),
    tolerance: float = typer.Option(1.0, "--tolerance", help="How far a path point may lie from the mesh, mm."),
    units: Units = typer.Option("mm", "--units", help="Length unit of the mesh file's coordinates (not for STEP, which declares its own)."),
    flip_normals: bool = typer.Option(False, "--flip-normals", help="The path lies on the other side of the faces."),
    step_tolerance: float = typer.Option(0.01, "--step-tolerance", help="Tessellation tolerance for STEP files, mm."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
):
    """Unroll a 3D path on the part into its planar tape path (Remark 3)."""
    from tapeplan.verbs.unroll import run_unroll

    s = run_unroll(path_csv, object, output, dxf, width, name, units.value, flip_normals,
                   surface=surface and surface.value, tolerance_mm=tolerance, svg=svg,
                   step_tolerance_mm=step_tolerance)
    _print(s, as_json, [f"unrolled {s['tape']}: {s['length_mm']:.3f} mm, max |kappa_g| "
                        f"{s['max_abs_kappa_g']:.6f} 1/mm", "wrote " + ", ".join(s["files"])])


@app.command("startpose")
def startpose_cmd(
    path_json: Path = typer.Argument(..., help="NAME.path.json written by tapeplan map."),
    cell: Optional[Path] = typer.Option(None, "--cell", help="Work cell file (YAML, mm and degrees); "
                                        "default: the cell shipped with tapeplan."),
    out: Optional[Path] = typer.Option(None, "--out", help="Directory for NAME.plan/ (default: next to the "
                                       "path manifest)."),
    workers: int = typer.Option(1, "--workers", help="Processes for the search (results are the same for any number)."),
    arm_angle_step: float = typer.Option(20.0, "--arm-angle-step", help="Grid step of the arm angle, degrees."),
    roll_angle_max: float = typer.Option(30.0, "--roll-angle-max", help="Largest turn of the part about the roll "
                                         "axis, degrees (0: contact at the top of the roll only)."),
    roll_angle_step: float = typer.Option(15.0, "--roll-angle-step", help="Grid step of the roll angle, degrees."),
    mount_angle_step: float = typer.Option(0.0, "--mount-angle-step", help="Also search the part's rotation "
                                           "about the flange axis in this step, degrees (0: as mounted)."),
    rate: float = typer.Option(1.0, "--rate", help="Sample time of joints.csv and approach.csv, ms."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
):
    """Search a collision-free start pose and write the controller-ready plan NAME.plan/."""
    from tapeplan.verbs.startpose import run_startpose
    from tapeplan.robot.search import SearchGrid

    for opt, v in (("--arm-angle-step", arm_angle_step), ("--roll-angle-step", roll_angle_step)):
        if not (0 < v <= 360):
            raise InputError(f"{opt} must be between 0 and 360 degrees (got {v:g})")
    if not (0 <= roll_angle_max <= 90) or not (0 <= mount_angle_step <= 360):
        raise InputError("--roll-angle-max must be within 0 … 90 and --mount-angle-step within 0 … 360 degrees")
    grid = SearchGrid(arm_angle_step, roll_angle_max, roll_angle_step, mount_angle_step)
    try:
        with _progress() as progress:
            s = run_startpose(path_json, cell, out, grid, workers, rate / 1000.0, progress=progress, force=force)
    except GeometryError as exc:
        # No start pose (exit 3): with --json the failure's summary (its ranked `rejections`)
        # is still the one JSON object on stdout; the error line follows on stderr.
        if exc.details is not None:
            for w in exc.details.get("warnings", []):
                print(f"warning: {w}", file=sys.stderr)
            if as_json:
                _print(exc.details, True, [])
        raise
    lines = []
    for p in s["parts"]:
        c, n = p["chosen"], p["naive"]
        sc = c["scores"]
        lines += [f"{p['part']}: {p['feasible']} of {p['candidates']} candidates feasible ({p['search_s']:.1f} s)",
                  f"  chosen #{c['candidate']['index']}: clearance {sc['clearance_mm']:.1f} mm, joint reserve "
                  f"{sc['joint_reserve_rad']:.3f} rad, peak speed {100 * sc['peak_joint_speed']:.1f} % of the "
                  f"limit, manipulability {sc['manipulability']:.4f}, overall {sc['overall']:.3f}",
                  "  naive single-IK start: " + (f"rejected ({n['rejected']})" if n["rejected"] else
                                                 f"overall {n['scores']['overall']:.3f}"),
                  f"  q_start [rad] {' '.join(f'{v:.4f}' for v in p['q_start_rad'])}",
                  f"  process {p['duration_s']:.2f} s; speed limit {p['speed_limits']['max_constant_speed_mm_s']:.1f}"
                  f" mm/s ({p['speed_limits']['binding_limit']}); tracking "
                  f"{p['tracking']['max_position_error_mm']:.2e} mm",
                  f"  {'up to date (inputs unchanged; --force redoes it):' if s['skipped'] else 'wrote'} "
                  f"{p['plan_dir']}/"]
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    _print(s, as_json, lines)


def _three(text: str, option: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise InputError(f"{option} takes three comma-separated numbers, e.g. 1,0,0 (got {text!r})")
    return vals


@app.command("simulate")
def simulate_cmd(
    plan_dir: Path = typer.Argument(..., help="A plan directory written by tapeplan startpose (NAME.plan/), or a "
                                    "program directory written by tapeplan program (its program.json)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Directory for sim.json, sim.csv (default: the plan directory)."),
    object_offset: Optional[str] = typer.Option(None, "--object-offset", help="The part really sits this far off "
                                                "its planned mount, x,y,z in mm in the object frame (default: "
                                                "0.3,0.3,0.3; with --ideal 0,0,0)."),
    object_tilt: Optional[str] = typer.Option(None, "--object-tilt", help="… and turned by this rotation vector, in "
                                              "degrees (default: 0.2,0.2,0.2; with --ideal 0,0,0)."),
    ideal: bool = typer.Option(False, "--ideal", help="Simulate the controller's own model (exact M, n and τ_e, no "
                               "friction, no delay) instead of the realistic plant (docs/method.md)."),
    trials: int = typer.Option(0, "--trials", help="Also run N seeded Monte-Carlo trials with offsets and tilts "
                               "drawn uniformly within ± the given ones (and the realistic plant's uncertain "
                               "values within theirs)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the trials and the sensor noise."),
    sensor_noise: float = typer.Option(0.0, "--sensor-noise", help="F/T sensor noise σ, N (torques 1 % of it per N·m)."),
    plot: bool = typer.Option(False, "--plot", help="Also write sim.png (the paper's Fig. 9 layout)."),
    sensor_feedback: bool = typer.Option(False, "--sensor-feedback", help="Feed the F/T sensor into the impedance "
                                         "law (35) instead of the joint-torque estimate."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
    target: str = typer.Option("paper", "--target", help="Where the plan runs: paper (the controller at the plan's "
                               "Ts), fri (a 1 ms KUKA FRI torque overlay on joint impedance) or position (the joint "
                               "path through a joint trajectory controller; docs/method.md)."),
):
    """Check a plan in closed loop: robot dynamics, the path following controller and the compliant roll.

    On a program directory (tapeplan program --out DIR): every plan of it, and every transfer on
    the arm's dynamics (torques within the limits less the gravity reserve)."""
    from tapeplan.verbs.program_check import is_program_dir

    if is_program_dir(plan_dir):
        if out is not None:
            raise InputError("--out is not read for a program directory: each plan's sim.json goes into its plan "
                             "directory, program.sim.json into the program directory")
        _simulate_program(plan_dir, as_json, force,
                          object_offset_mm=None if object_offset is None else _three(object_offset, "--object-offset"),
                          object_tilt_deg=None if object_tilt is None else _three(object_tilt, "--object-tilt"),
                          trials=trials, seed=seed, sensor_noise_n=sensor_noise, plot=plot,
                          sensor_feedback=sensor_feedback, ideal=ideal, target=target)
        return
    from tapeplan.verbs.simulate import run_simulate

    s = run_simulate(plan_dir, out, None if object_offset is None else _three(object_offset, "--object-offset"),
                     None if object_tilt is None else _three(object_tilt, "--object-tilt"),
                     trials, seed, sensor_noise, plot, sensor_feedback, force, ideal, target)
    a = s["application"] or {}
    nf = a.get("normal_force_settled_n", {})
    _print(s, as_json, [
        f"simulated {s['plan']} ({s['model']} plant"
        + ("" if s["target"] == "paper" else f", target {s['target']}") + f"): {'passed' if s['passed'] else 'FAILED'}",
        f"  application: max |e1| {a.get('max_abs_e1_mm', float('nan')):.3f} mm, |e2| "
        f"{a.get('max_abs_e2_mm', float('nan')):.3f} mm; normal force {nf.get('mean', float('nan')):.2f} N "
        f"({nf.get('min', float('nan')):.2f} … {nf.get('max', float('nan')):.2f}); tangential "
        f"{max(a.get('max_tangential_force_n', [float('nan')])):.3f} N; torques "
        f"{max(a.get('max_torque_nm', [float('nan')])):.4f} N·m",
        f"  min clearance {s['min_clearance_mm']:.1f} mm"
        + (f"; real-time factor {s['real_time_factor']:.2f}" if s["real_time_factor"] else "")
        + (f"; {s['trials']} trials" if s["trials"] else ""),
        *_margin_lines(s["margins"]),
        _wrote(s),
    ])
    if not s["passed"]:
        raise CheckFailed(f"{plan_dir}: the closed-loop check failed: " + "; ".join(s["failed"]))


def _simulate_program(program_dir: Path, as_json: bool, force: bool, **options) -> None:
    from tapeplan.verbs.program_check import run_simulate_program

    with _progress() as progress:
        s = run_simulate_program(program_dir, progress, force, **options)
    lines = [f"simulated program {s['program']}: {'passed' if s['passed'] else 'FAILED'}"]
    for p in s["plans"]:
        a = p["application"] or {}
        nf = a.get("normal_force_settled_n", {})
        lines.append(f"  {p['plan']}: {'passed' if p['passed'] else 'FAILED'}; max |e1| "
                     f"{a.get('max_abs_e1_mm', float('nan')):.3f} mm, |e2| {a.get('max_abs_e2_mm', float('nan')):.3f}"
                     f" mm, normal force {nf.get('mean', float('nan')):.2f} N")
    for m in s["transfers"]:
        lines.append(f"  transfer {m['from']} → {m['to']}: {'passed' if m['passed'] and m['checked'] else 'FAILED'}; "
                     f"peak torque {100 * max(m['allowed_ratio']):.0f} % of the limit less the reserve "
                     f"({m['worst_joint']})")
    lines.append(f"wrote {Path(s['out_dir']) / 'program.sim.json'}")
    _print(s, as_json, lines)
    if not s["passed"]:
        raise CheckFailed(f"{program_dir}: the program's check failed: " + "; ".join(s["failed"]))


class _progress:
    """A rich progress bar on stderr while a search runs (only when stderr is a terminal)."""

    def __enter__(self):
        self._bar = None
        if sys.stderr.isatty():
            from rich.progress import Progress

            # Redrawn on each update, not by a thread of its own: the search's workers fork from
            # this process only while it runs no other thread (robot.search.can_fork_workers).
            self._bar = Progress(transient=True, auto_refresh=False)
            self._bar.start()
            self._tasks = {}
        return self._update if self._bar else None

    def _update(self, label, done, total):
        if label not in self._tasks:
            self._tasks[label] = self._bar.add_task(label, total=total)
        self._bar.update(self._tasks[label], completed=done, total=total, refresh=True)

    def __exit__(self, *exc):
        if self._bar:
            with signals_deferred():  # the terminal gets its cursor back whatever signal comes
                self._bar.stop()
        return False


@app.command("view")
def view_cmd(
    target: Path = typer.Argument(..., help="NAME.path.json written by tapeplan map, or a plan directory NAME.plan/."),
    out: Optional[Path] = typer.Option(None, "--out", help="Directory for the files (default: next to the "
                                       "manifest, or the plan directory)."),
    png: bool = typer.Option(True, "--png/--no-png", help="Also render the picture (NAME.png / view.png)."),
    size: str = typer.Option("1600x900", "--size", help="Picture size in pixels, WIDTHxHEIGHT."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
):
    """Write a 3D scene (GLB) and a picture (PNG) of a mapped tape, or of a plan at its start pose."""
    from tapeplan.verbs.view import run_view

    try:
        w, h = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size takes WIDTHxHEIGHT in pixels, e.g. 1600x900 (got {size!r})")
    s = run_view(target, out, png, (w, h), force)
    _print(s, as_json, [
        f"viewed {s['source']}: {len(s['nodes'])} nodes in the {s['frame']} frame, mm: {', '.join(s['nodes'])}",
        _wrote(s),
    ])


@app.command("export")
def export_cmd(
    plan_dir: Path = typer.Argument(..., help="A plan directory written by tapeplan startpose (NAME.plan/), or a "
                                    "program directory written by tapeplan program (its program.json)."),
    out: Path = typer.Option(..., "--out", help="Directory for NAME.mcap, NAME.goal.yaml, NAME.urdf, NAME.srdf, "
                             "meshes/, NAME.splinejp.csv and NAME.export.json."),
    joints: str = typer.Option("lbr", "--joints", help="Joint and link names: lbr (lbr_fri_ros2_stack: lbr_A1…), "
                               "iiwa_ros2 (ICube: joint_a1…) or kuka (kuka_drivers: joint_1…)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
):
    """Write a plan or a whole program for the iiwa's robot software: a ROS 2 bag, action goals, the cell as URDF/SRDF, SplineJP points."""
    from tapeplan.verbs.export import run_export

    s = run_export(plan_dir, out, joints, force)
    trajectories = "; ".join(f"{t['segment']} {t['points']} points (max deviation {t['max_deviation_rad']:.2e} rad)"
                             for t in s["trajectories"])
    sj = s["splinejp"]
    _print(s, as_json, [
        f"exported {s['plan']}: {s['duration_s']:.3f} s as {', '.join(g['name'] for g in s['segments'])}; "
        f"bag {s['bag']['bytes'] / 1e6:.2f} MB ({sum(s['bag']['messages'].values())} messages)",
        f"  joint trajectories: {trajectories}; action {s['action']}",
        f"  SplineJP: {sj['points']} points, max deviation {sj['max_deviation_rad']:.2e} rad "
        f"(tolerance {sj['tolerance_rad']:.0e})",
        _wrote(s),
    ])


@app.command("program")
def program_cmd(
    program_file: Path = typer.Argument(..., help="Part program file (YAML, mm and degrees): the part and its tapes."),
    out: Path = typer.Option(..., "--out", help="Program directory (program.json, program.joints.csv, the tapes' "
                             "plans under tapes/, the transfers under transfers/)."),
    workers: int = typer.Option(1, "--workers", help="Processes for the start-pose searches (results are the same "
                                "for any number)."),
    sheet_width: float = typer.Option(1000.0, "--sheet-width", help="Width of the sheet the flat patterns are nested "
                                      "on for the cut sheet (program.cut.dxf, .svg), mm."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
    force: bool = typer.Option(False, "--force", help="Redo the work even if its inputs (by sha256) are unchanged."),
):
    """Map, plan and order every tape of one part, with the moves between them: one program directory."""
    from tapeplan.verbs.program import run_program

    try:
        with _progress() as progress:
            s = run_program(program_file, out, workers, sheet_width, force, progress)
    except GeometryError as exc:
        # A tape (or a transfer) is infeasible: everything else is written; the summary is still
        # printed (the one JSON object with --json), the error line follows on stderr.
        if exc.details is not None:
            _print(exc.details, as_json, _program_lines(exc.details))
        raise
    _print(s, as_json, _program_lines(s))


def _program_lines(s: dict) -> list[str]:
    """The program's summary table: each tape in its order, the transfers, the cycle time."""
    head = f"{'#':>3}  {'tape':<16}{'length':>8}{'parts':>6}{'pose':>7}{'process':>9}  {'after':<18}verdict"
    units = f"{'':>3}  {'':<16}{'mm':>8}{'':>6}{'score':>7}{'s':>9}"
    rows = []
    for t in sorted(s["tapes"], key=lambda t: (t["order"] is None, t["order"] or 0)):
        score = min((sc["overall"] for sc in t.get("scores", [])), default=float("nan"))
        rows.append(f"{t['order'] if t['order'] else '–':>3}  {t['name']:<16}{t.get('length_mm', float('nan')):>8.1f}"
                    f"{len(t['plans']):>6}{score:>7.3f}{t.get('duration_s', float('nan')):>9.2f}  "
                    f"{', '.join(t['after']) or '–':<17} {'planned' if t['passed'] else 'FAILED'}")  # a long after: a space
    moves = [f"  {m['from'] + ' → ' + m['to']:<34}{m['duration_s']:>7.2f} s  via {m['via']:<10}"
             f"clearance {m['min_clearance_mm']:.1f} mm, {'checked' if m['checked'] else 'CHECK FAILED'}"
             for m in s["transfers"]]
    cycle = s["cycle_time_s"]
    lines = [f"tapeplan program {s['name']}: {len(s['tapes'])} tapes, order {s['ordering']['method']}", "",
             "  " + head, "  " + units, *("  " + r for r in rows), "", "  transfers:", *moves, ""]
    if cycle is not None:
        given = s.get("given_order_cycle_time_s")
        lines.append(f"cycle time {cycle:.2f} s (home → " + " → ".join(s["order"]) + " → home)"
                     + (f"; as listed {given:.2f} s" if given is not None and s["ordering"]["method"] != "given"
                        else ""))
    lines += [f"overlap {o['text']}" for o in s["overlaps"]]
    if s.get("cut_sheet"):
        c = s["cut_sheet"]
        lines.append(f"cut sheet: {c['patterns']} patterns on {c['width_mm']:g} × {c['length_mm']:.0f} mm")
    lines += [f"warning: {w}" for w in s["warnings"]]
    work = s.get("tape_work", [])
    redone = [w["name"] for w in work if w["mapped"] == "done" or w["planned"] == "done"]
    if s.get("skipped"):
        lines.append(f"up to date in {s['out_dir']} (inputs unchanged; --force redoes it)")
    else:
        if work and len(redone) < len(work):
            lines.append("tapes redone: " + (", ".join(redone) or "none (all up to date)"))
        lines.append("wrote " + ", ".join(s["files"]))
    return lines


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("tapeplan-demo"), "--out", help="Output directory."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Processes for the start-pose search "
                                          "(default: the cores, at most 4; the result is the same)."),
    force: bool = typer.Option(False, "--force", help="Redo every step even if its inputs are unchanged."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary on stdout."),
):
    """Run the whole pipeline on the bundled example (tapes/dome-mixed.yaml): map, startpose, simulate; then the
    bundled part program (examples/trim-panel: four tapes on a STEP plate, in order, with the moves between them)."""
    from tapeplan.verbs.demo import run_demo

    with _progress() as progress:
        s = run_demo(out, workers, force, progress)
    for w in s["map"]["strain"]["warnings"]:
        print(f"warning: edge strain {100 * w['max_abs_strain']:.2f} % ({w['kind']})", file=sys.stderr)
    for w in s["map"].get("warnings", []):  # map's own: the mount checks, the roll resting beside the tape
        print(f"warning: {w}", file=sys.stderr)
    for w in s["startpose"]["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    for w in s["program"]["warnings"]:
        print(f"warning: {s['program']['name']}: {w}", file=sys.stderr)
    _print(s, as_json, _demo_lines(s) + [""] + [line for line in _program_lines(s["program"])
                                               if not line.startswith("warning: ")])
    if not s["passed"]:
        raise CheckFailed(f"{out}: the closed-loop check of the demo failed: "
                          + "; ".join(f"{p['part']}: {f}" for p in s["parts"] for f in p["failed"]))


def _demo_lines(s: dict) -> list[str]:
    """The demo's summary table: per part its length, start pose and closed-loop figures."""
    m = s["map"]
    head = (f"{'part':<14}{'length':>8}{'pose':>7}{'clearance':>11}{'reserve':>9}{'process':>9}"
            f"{'|e1|':>7}{'|e2|':>7}{'normal force':>19}{'torque':>8}  verdict")
    units = (f"{'':<14}{'mm':>8}{'score':>7}{'mm':>11}{'rad':>9}{'s':>9}{'mm':>7}{'mm':>7}"
             f"{'N mean (min-max)':>19}{'N·m':>8}")
    rows = []
    for p in s["parts"]:
        a, sc = p["application"], p["scores"]
        nf = a["normal_force_settled_n"]
        force = f"{nf['mean']:.2f} ({nf['min']:.2f}-{nf['max']:.2f})"
        rows.append(f"{p['part']:<14}{p['length_mm']:>8.1f}{sc['overall']:>7.3f}{sc['clearance_mm']:>11.1f}"
                    f"{sc['joint_reserve_rad']:>9.3f}{p['duration_s']:>9.2f}{a['max_abs_e1_mm']:>7.3f}"
                    f"{a['max_abs_e2_mm']:>7.3f}{force:>19}{max(a['max_torque_nm']):>8.4f}  "
                    f"{'passed' if p['passed'] else 'FAILED'}")
    bounds = f"{'part':<14}" + "".join(f"{label:>16}" for _, label in _BOUNDS)
    shares = []
    for p in s["parts"]:
        real, ideal = p["margins"].get("realistic", {}), p["margins"].get("ideal", {})
        cells = [(f"{100 * real[k]:.0f}" if k in real else "–") + " / " + (f"{100 * ideal[k]:.0f} %" if k in ideal
                                                                            else "–")
                 for k, _ in _BOUNDS]
        shares.append(f"{p['part']:<14}" + "".join(f"{c:>16}" for c in cells))
    n = len(s["parts"])
    return [
        f"tapeplan demo: {m['tape']}, {s['length_mm']:.1f} mm on the {m['surface']} surface, "
        f"{n} part{'s' if n > 1 else ''}",
        f"  max edge strain {_percent(s['max_abs_strain'])} (limit {100 * s['strain_limit']:.2f} %); "
        f"roll reach {_reach_word(m['roll_reach'])}; controller path within "
        f"{m['quality']['max_position_error_mm']:.1e} mm",
        "", "  " + head, "  " + units, *("  " + r for r in rows), "",
        "  share of each bound used, realistic plant / ideal model:", "  " + bounds, *("  " + r for r in shares), "",
        f"closed-loop check on the realistic plant: {'passed' if s['passed'] else 'FAILED'} (|e1|, |e2| < 1.2 mm, "
        "normal force 3 N ± 30 %, tangential < 1 N, torques < 0.15 N·m)",
        "pictures: " + ", ".join(s["pictures"]),
        "files:    " + ", ".join(s["files"]),
    ]


#: The bounds of the closed-loop check as the summaries name them (trials.bound_margins' keys).
_BOUNDS = [("e1", "|e1|"), ("e2", "|e2|"), ("normal_force_band", "force band"), ("tangential_force", "tangential"),
           ("contact_torque", "contact torque"), ("joint_torque", "joint torque")]


def _margin_lines(margins: dict) -> list[str]:
    """The share of each bound used, one line per plant simulated (realistic, ideal)."""
    return [f"  bounds used ({name}): " + ", ".join(f"{label} {100 * m[key]:.0f} %" for key, label in _BOUNDS)
            for name, m in margins.items() if m]


def _percent(value) -> str:
    """A strain as a percentage; unknown (an edge off the part: NaN, null in JSON) said so."""
    if value is None or value != value:
        return "unknown (a tape edge is off the part)"
    return f"{100 * value:.3f} %"


def _wrote(s: dict) -> str:
    if s.get("skipped"):
        return f"up to date in {s['out_dir']} (inputs unchanged; --force redoes it)"
    return "wrote " + ", ".join(str(Path(s["out_dir"]) / f) for f in s["written"])


def _reach_word(reach: dict) -> str:
    if reach["ok"]:
        return "ok"
    return "; ".join(w for w, bad in (("valleys deeper than the roll", reach["unreachable"]),
                                      ("the roll rests beside the tape", reach["bridging"]["bridged"])) if bad)


def _repair_lines(repairs: dict) -> list[str]:
    """One line saying what the mesh loader repaired, if anything."""
    counts = [("degenerate_faces_removed", "degenerate faces dropped"),
              ("duplicate_faces_removed", "duplicate faces dropped"),
              ("unreferenced_vertices_removed", "unused vertices dropped"),
              ("t_junctions_split", "faces split to close T-junctions")]
    if repairs.get("shared_vertices_in_file", True):  # in STL, merging corners is just reading
        counts.insert(0, ("merged_vertices", "duplicate vertices merged"))
    said = [f"{repairs[k]} {what}" for k, what in counts if repairs.get(k)]
    if repairs.get("winding_fixed"):
        said.append(f"winding made consistent ({repairs.get('faces_reversed', 0)} faces reversed)")
    if repairs.get("inverted_to_outward"):
        said.append("normals turned outward")
    return ["mesh repaired: " + ", ".join(said)] if said else []


def _fmt3(v) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tapeplan`` console script.

    SIGINT and SIGTERM raise Interrupted wherever the verb is (``interrupts.signals_raise``): its
    clean-up runs — the search's workers are ended, temporary files removed — and the run ends
    with one line and 128 + the signal's number (130, 143), whatever the verb had got to."""
    args = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in args
    try:
        with signals_raise():
            return _run(args, debug)
    except Interrupted as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code


def _run(args: list[str], debug: bool) -> int:
    """The command's exit code; each error said in one line (a traceback only with --debug)."""
    try:
        rv = app(args=args, prog_name="tapeplan", standalone_mode=False)
    except TapeplanError as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        return 130
    except KeyboardInterrupt:  # SIGINT where main's handler is not set (called outside the main thread)
        print("error: interrupted (SIGINT)", file=sys.stderr)
        return 130
    except Exception as exc:
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):
            # The option parser's own errors (typer vendors click): usage text or a usage error.
            if type(exc).__name__ == "NoArgsIsHelpError":
                print(exc.format_message())
                return 0
            print(f"error: {exc.format_message()}", file=sys.stderr)
            return EXIT_BAD_INPUT
        # An internal error: say so in one line unless --debug.
        if debug:
            traceback.print_exc()
        print(f"error: internal error ({type(exc).__name__}: {exc}); rerun with --debug", file=sys.stderr)
        return 1
    return rv if isinstance(rv, int) else 0


def console_main() -> None:
    # Outside main's block SIGINT and SIGTERM are ignored (main's handlers restore this when
    # it returns): a repeat of the signal still on its way, a second Ctrl-C while the error line
    # is printed, or a signal during the interpreter's teardown (seconds with the compiled
    # libraries loaded) would otherwise end it by the default action, a finished run reported
    # as killed (exit -15).
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    console_main()

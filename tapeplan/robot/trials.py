"""The closed-loop check of a plan (``tapeplan simulate``): trials of the simulation with the
part mounted off and the arm not as the controller's model has it (robot/plant_errors), their
verdicts against the paper's figures (Sec. VI) and how much of each bound they use.

``trial_bench`` gathers what every trial of a plan shares (the controller's model with the
payload, the controller, the contact, the collision world); ``run_trial`` simulates one
mounting error and plant and judges it; ``check_plan`` runs the given ones, the ideal model
beside them if asked, and then seeded Monte-Carlo trials within them.  SI inside; reports in
mm, N, N·m, degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tapeplan.robot.cell import NORMAL_FORCE_TOLERANCE, Cell
from tapeplan.robot.collision import CollisionWorld, collision_world, placed_along
from tapeplan.robot.contact import part_triangles, roll_contact
from tapeplan.robot.kinematics import Setup, make_setup
from tapeplan.robot.model import Robot
from tapeplan.robot.path_coordinates import PathTable
from tapeplan.robot.plan import payload_mass_com, payload_model
from tapeplan.robot.plant_errors import IDEAL, PlantErrors, drawn, payload_rows
from tapeplan.robot.simulation import (Controller, PartContact, Plant, SimLog, SimOptions, perturbed_setup,
                                       run_simulation)
from tapeplan.robot.trajectory import PHASE_NAMES, DesiredTrajectory
from tapeplan.robot.targets import PAPER, ExecutionTarget

#: Pass thresholds (paper Sec. VI): errors in mm, forces in N, torques in N·m.
THRESHOLDS = {"max_abs_e1_mm": 1.2, "max_abs_e2_mm": 1.2, "normal_force_tolerance": NORMAL_FORCE_TOLERANCE,
              "max_tangential_force_n": 1.0, "max_torque_nm": 0.15, "min_clearance_mm": 0.0}
#: The normal force is judged after it settled: from this long into the application (s).
FORCE_SETTLE_S = 0.2


def phase_report(log: SimLog, robot, torque_limit: np.ndarray) -> dict:
    """Per phase: max |e1|, |e2| (mm), normal force mean/min/max (N), max tangential forces
    (N), max torques (N·m) in C(p*), joint-limit reserve (rad) and torque reserve (fraction)."""
    t, ph = np.asarray(log.t), np.asarray(log.phase)
    e, f = np.asarray(log.e), np.asarray(log.force_c)
    q, tau = np.asarray(log.q), np.asarray(log.tau)
    out = {}
    for p, name in PHASE_NAMES.items():
        m = ph == p
        if not m.any():
            continue
        normal = -f[m, 2]  # the roll pushes the part along −e3
        entry = {"name": name, "t_start_s": float(t[m][0]), "t_end_s": float(t[m][-1]),
                 "max_abs_e1_mm": float(np.abs(e[m, 0]).max() * 1000),
                 "max_abs_e2_mm": float(np.abs(e[m, 1]).max() * 1000),
                 "max_abs_e3_mm": float(np.abs(e[m, 2]).max() * 1000),
                 "normal_force_n": {"mean": float(normal.mean()), "min": float(normal.min()),
                                    "max": float(normal.max())},
                 "max_tangential_force_n": [float(np.abs(f[m, 0]).max()), float(np.abs(f[m, 1]).max())],
                 "max_torque_nm": [float(x) for x in np.abs(f[m, 3:]).max(axis=0)],
                 "joint_limit_reserve_rad": float(np.min(np.minimum(q[m] - robot.q_lower, robot.q_upper - q[m]))),
                 "torque_reserve": float(1.0 - np.max(np.abs(tau[m]) / torque_limit))}
        if p == 2:
            settled = m & (t >= t[m][0] + FORCE_SETTLE_S)
            n2 = -f[settled, 2] if settled.any() else normal
            entry["normal_force_settled_n"] = {"mean": float(n2.mean()), "min": float(n2.min()),
                                               "max": float(n2.max())}
        out[str(p)] = entry
    return out


def failed_criteria(phases: dict, target_n: float, saturated: bool, clearance_mm: float,
                    thresholds: dict = THRESHOLDS, peak: tuple | None = None, start_force_n: float = 0.0) -> list[str]:
    """The criteria the application phase misses (empty: passed); and, over the whole run, a
    torque at its limit — ``peak`` = (joint 1–7, |τ|/τ_max, t s) says where — and a part on the
    roll already at the start (``start_force_n``, N at t = 0: contact establishment did not start
    off the roll, and that force's step at t = 0 is what the controller reacts to first)."""
    fails = []
    if start_force_n > 0:
        fails.append(f"the part is on the roll already at the start ({start_force_n:.2f} N at t = 0): "
                     "phase 1 must start off the roll")
    if saturated:
        fails.append("a joint torque hits its limit" if peak is None else
                     f"a joint torque hits its limit (A{peak[0]}: {peak[1]:.2f}× at t = {peak[2]:.3f} s)")
    if clearance_mm <= thresholds["min_clearance_mm"]:
        fails.append("a collision")
    a = phases.get("2")
    if a is None:
        return fails + ["the plan has no application phase"]
    if a["max_abs_e1_mm"] > thresholds["max_abs_e1_mm"]:
        fails.append(f"|e1| reaches {a['max_abs_e1_mm']:.2f} mm (limit {thresholds['max_abs_e1_mm']} mm)")
    if a["max_abs_e2_mm"] > thresholds["max_abs_e2_mm"]:
        fails.append(f"|e2| reaches {a['max_abs_e2_mm']:.2f} mm (limit {thresholds['max_abs_e2_mm']} mm)")
    nf = a["normal_force_settled_n"]
    lo, hi = (1 - thresholds["normal_force_tolerance"]) * target_n, (1 + thresholds["normal_force_tolerance"]) * target_n
    if nf["min"] < lo:
        fails.append(f"the normal force drops to {max(nf['min'], 0.0):.2f} N (below {lo:.2f} N: the part lifts off)"
                     if nf["min"] < 0.05 * target_n else f"the normal force drops to {nf['min']:.2f} N (below {lo:.2f} N)")
    if nf["max"] > hi:
        fails.append(f"the normal force reaches {nf['max']:.2f} N (above {hi:.2f} N)")
    ft = max(a["max_tangential_force_n"])
    if ft > thresholds["max_tangential_force_n"]:
        fails.append(f"a tangential force reaches {ft:.2f} N (limit {thresholds['max_tangential_force_n']} N)")
    mt = max(a["max_torque_nm"])
    if mt > thresholds["max_torque_nm"]:
        fails.append(f"a contact torque reaches {mt:.3f} N·m (limit {thresholds['max_torque_nm']} N·m)")
    return fails


def bound_margins(phases: dict, target_n: float, max_torque_fraction: float, thresholds: dict = THRESHOLDS) -> dict:
    """How much of each bound the application phase uses, as fractions of it (1: at the bound,
    more: missed): max |e1|, |e2| of their 1.2 mm; the settled normal force's furthest excursion
    from the target of the ±30 % band; the largest tangential force of its 1 N and contact
    torque of its 0.15 N·m; the largest joint torque of its limit (the whole run)."""
    a = phases.get("2")
    if a is None:
        return {}
    nf = a["normal_force_settled_n"]
    band = thresholds["normal_force_tolerance"] * target_n
    return {"e1": a["max_abs_e1_mm"] / thresholds["max_abs_e1_mm"],
            "e2": a["max_abs_e2_mm"] / thresholds["max_abs_e2_mm"],
            "normal_force_band": max(target_n - nf["min"], nf["max"] - target_n) / band,
            "tangential_force": max(a["max_tangential_force_n"]) / thresholds["max_tangential_force_n"],
            "contact_torque": max(a["max_torque_nm"]) / thresholds["max_torque_nm"],
            "joint_torque": float(max_torque_fraction)}


def log_clearance(world: CollisionWorld, robot: Robot, true_setup: Setup, log: SimLog, every: int = 50) -> float:
    """Smallest clearance (mm) at every ``every``-th logged sample (0 on a collision), the part
    where it really is (``true_setup``; the world is moved there).

    The part's mesh distances (milliseconds each, most of a simulate call's time outside its
    loop) are asked for the fewest samples: first every sample's lower bound (the exact arm and
    cell distance and the part's hull distances, ``clearance_bounds``), then the samples in
    the order of their bounds, each exactly (``clearance`` below the best so far), until the
    next bound is above the best.  The smallest clearance is the same number as of
    every sample asked in turn: a sample whose bound is above the best cannot be nearer."""
    world.setup = true_setup
    qs = list(log.q[::every]) + [log.q[-1]]
    lower = []
    for data in placed_along(robot, qs):
        if world.collides(data):
            return 0.0
        exact, _, pending = world.clearance_bounds(data)
        lower.append(min([exact] + [d for d, _ in pending]))
    best = np.inf
    order = sorted(range(len(qs)), key=lambda i: lower[i])  # stable: ties in time order
    for i, data in zip(order, placed_along(robot, [qs[i] for i in order])):
        if max(lower[i], 0.0) * 1000 > best:
            break
        best = min(best, world.clearance(data, bound=best / 1000)[0] * 1000)
    return float(best)


@dataclass(frozen=True)
class TrialBench:
    """What every trial of a plan shares: the arm and the cell, the nominal kinematics, the
    plant's pinocchio model (payload included), the controller, the contact, the collision
    world (moved to each trial's true kinematics), the trajectory at Ts and q_start (rad)."""

    robot: Robot
    cell: Cell
    setup: Setup
    model: object
    controller: Controller
    contact: PartContact
    world: CollisionWorld
    trajectory: DesiredTrajectory
    q_start: np.ndarray


def trial_bench(robot: Robot, cell: Cell, roll_angle_rad: float, mount_angle_rad: float, table: PathTable, mesh,
                trajectory: DesiredTrajectory, q_start: np.ndarray, q0: np.ndarray) -> TrialBench:
    """The bench of a plan: its setup angles, path table, part mesh (mm), trajectory, q_start and
    the nullspace's rest q0 (rad)."""
    setup = make_setup(robot, cell, roll_angle_rad, mount_angle_rad)
    model = payload_model(robot, cell, setup)
    contact = PartContact(roll=roll_contact(cell), triangles_o=part_triangles(cell, mesh))
    controller = Controller(setup=setup, table=table, impedance=cell.impedance,
                            nullspace_stiffness=cell.nullspace_stiffness, nullspace_damping=cell.nullspace_damping,
                            q0=q0)
    return TrialBench(robot=robot, cell=cell, setup=setup, model=model, controller=controller, contact=contact,
                      world=collision_world(cell, mesh, setup), trajectory=trajectory, q_start=q_start)


@dataclass(frozen=True)
class TrialResult:
    """One trial's verdict: passed, the criteria it failed, the per-phase report (``phase_report``),
    the smallest clearance (mm), the largest |τ|/τ_max (its joint 1–7 and time, s) and whether a
    torque hit its limit, the mounting error it ran with (mm, degrees), its wall time (s) and
    real-time factor, the plant it ran (``errors``) and the share of each bound it used
    (``bound_margins``)."""

    passed: bool
    failed: list
    phases: dict
    min_clearance_mm: float
    max_torque_fraction: float
    torque_saturated: bool
    object_offset_mm: np.ndarray
    object_tilt_deg: np.ndarray
    wall_s: float
    real_time_factor: float
    errors: PlantErrors = IDEAL
    margins: dict = None
    max_torque_joint: int = 0
    max_torque_time_s: float = 0.0


@dataclass(frozen=True)
class PlanCheck:
    """The check of a plan: the trial with the given mounting error and plant (and its log, for
    sim.csv), the same plan on the ideal model beside it (``ideal``; None when not asked or the
    main trial is ideal) and the Monte-Carlo trials."""

    main: TrialResult
    log: SimLog
    trials: tuple[TrialResult, ...]
    ideal: TrialResult | None = None

    @property
    def passed(self) -> bool:
        return self.main.passed and all(r.passed for r in self.trials)


def trial_plant(bench: TrialBench, true_setup: Setup, errors: PlantErrors) -> Plant:
    """The simulated arm of a trial: the bench's model as the controller knows it, the part
    where it really is (``true_setup``) and ``errors`` (its payload's rows from the cell's)."""
    mass, com = payload_mass_com(bench.cell, bench.setup)
    rows = payload_rows(mass, com, bench.setup.object_in_flange[:3, :3], errors)
    return Plant(model=bench.model, setup=true_setup, torque_limit=bench.robot.torque_limit, errors=errors,
                 payload_rows=rows)


def run_trial(bench: TrialBench, offset_m: np.ndarray, tilt_rad: np.ndarray, seed: int, sensor_noise_n: float,
              sensor_feedback: bool, errors: PlantErrors = IDEAL,
              target: ExecutionTarget = PAPER) -> tuple[SimLog, TrialResult]:
    """One simulation with the part mounted off by ``offset_m`` and turned by ``tilt_rad`` (in O)
    on the plant ``errors`` run as ``target`` (robot/targets.py), its log and its verdict."""
    robot = bench.robot
    true_setup = perturbed_setup(bench.setup, offset_m, tilt_rad)
    opts = SimOptions(object_offset_m=offset_m, object_tilt_rad=tilt_rad, sensor_noise_n=sensor_noise_n, seed=seed,
                      sensor_feedback=sensor_feedback, target=target)
    run = run_simulation(trial_plant(bench, true_setup, errors), bench.controller, bench.contact, bench.trajectory,
                         bench.q_start, opts)
    log = run.log
    clearance = log_clearance(bench.world, robot, true_setup, log)
    phases = phase_report(log, robot, robot.torque_limit)
    target = bench.cell.process.normal_force_n
    fails = failed_criteria(phases, target, run.torque_saturated, clearance,
                            peak=(run.max_torque_joint, run.max_torque_fraction, run.max_torque_time_s),
                            start_force_n=float(log.normal[0]))
    duration = float(bench.trajectory.t[-1])
    return log, TrialResult(passed=not fails, failed=fails, phases=phases, min_clearance_mm=clearance,
                            max_torque_fraction=run.max_torque_fraction, torque_saturated=run.torque_saturated,
                            object_offset_mm=offset_m * 1000, object_tilt_deg=np.degrees(tilt_rad), wall_s=run.wall_s,
                            real_time_factor=duration / run.wall_s, errors=errors,
                            margins=bound_margins(phases, target, run.max_torque_fraction),
                            max_torque_joint=run.max_torque_joint, max_torque_time_s=run.max_torque_time_s)


def check_plan(bench: TrialBench, offset_m: np.ndarray, tilt_rad: np.ndarray, trials: int, seed: int,
               sensor_noise_n: float, sensor_feedback: bool, errors: PlantErrors = IDEAL,
               ideal_mount: tuple[np.ndarray, np.ndarray] | None = None,
               target: ExecutionTarget = PAPER) -> PlanCheck:
    """The trial with the given mounting error and plant ``errors`` (seeded ``seed``); with
    ``ideal_mount`` (offset m, tilt rad) and a plant that is not ideal, the ideal model with that
    mount beside it; then ``trials`` trials with mounting errors drawn uniformly within ±|offset|,
    ±|tilt| per axis and, on a plant that is not ideal, its uncertain values drawn within theirs
    (plant_errors.drawn), seeded ``seed`` + 1 + i.  Every run as ``target`` (robot/targets.py)."""
    log, main = run_trial(bench, offset_m, tilt_rad, seed, sensor_noise_n, sensor_feedback, errors, target)
    ideal = None
    if ideal_mount is not None and not errors.ideal:
        _, ideal = run_trial(bench, *ideal_mount, seed, sensor_noise_n, sensor_feedback, IDEAL, target)
    results = []
    if trials:
        rng = np.random.default_rng(seed)
        for i in range(trials):
            off = rng.uniform(-1, 1, 3) * np.abs(offset_m)
            til = rng.uniform(-1, 1, 3) * np.abs(tilt_rad)
            plant = errors if errors.ideal else drawn(errors, rng)
            _, res = run_trial(bench, off, til, seed + 1 + i, sensor_noise_n, sensor_feedback, plant, target)
            results.append(res)
    return PlanCheck(main=main, log=log, trials=tuple(results), ideal=ideal)

"""The robot starting pose: a search over the redundancy, each candidate simulated (Sec. II-B (c)).

For the path start the pose of the part is fixed by aligning the contact frame C(p0)
with the tool frame T at the approach distance ξ3 (paper Sec. VI).  Free are the arm
angle ψ and the IK branch of the SRS arm, the roll angle γ (the part turned about the
roll axis — the roll's cylindrical redundancy, Sec. IV-F) and optionally the mounting
rotation δ of the part about the flange axis.  Every candidate on the grid is followed
kinematically through the whole application — contact approach, the traverse with
ξ2 = −π_l, the release — and scored; a plain numeric IK from the home pose is the
naive start it must beat.  SI inside (m, rad, s); reports in mm and rad.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field

import numpy as np

from tapeplan.errors import WorkerFailed
from tapeplan.interrupts import pause_point, signals_deferred
from tapeplan.robot.cell import Cell
from tapeplan.robot.collision import PartGeometry, collision_world, part_geometry
from tapeplan.robot.follow import AT_LIMIT, CANNOT_FOLLOW, follow_path
from tapeplan.robot.ik import BRANCHES, arm_angle, dh_flange_offset, reach_excess_m, solve_ik, srs_ik
from tapeplan.robot.kinematics import (ArmChain, FramePoses, FrameTable, Setup, arm_chain, frame_poses, frame_poses_along,
                                      frame_table, make_setup)
from tapeplan.robot.path_coordinates import PathTable, desired_pose
from tapeplan.robot.rejections import Cause
from tapeplan.robot.model import ACCELERATION_LIMIT, Robot
from tapeplan.robot.orphans import exit_when_closed, native_threads, quiet_resource_tracker
from tapeplan.robot.trajectory import kinematic_contact_distance

#: Step along the path (m) of the candidate simulation; joints.csv is done at 1 ms.
SEARCH_STEP_M = 0.002
#: Collisions are tested at every COLLISION_EVERY-th sample (4 mm of path: the part moves
#: less between tests than any body is thick); the chosen plan is tested again at 10 ms.
COLLISION_EVERY = 2
#: Clearance is measured at every CLEARANCE_EVERY-th sample (distance queries are dear).
CLEARANCE_EVERY = 20
#: A sample whose residual after the Newton step exceeds this cannot be followed (m).
MAX_TRACKING_RESIDUAL_M = 1e-4
#: Extra Newton steps on one sample while the residual exceeds follow.CORRECTION_TOL_M, _RAD.
CORRECTIONS = 3
#: How many of the best grid candidates the refinement looks around (besides the naive start).
REFINE_SEEDS = 4
#: Most accepted moves per step size of the pattern search from the naive start.
IMPROVE_MOVES = 6
#: Reference values that turn each score into a utility in [0, 1) (see ``overall``).
SCORE_REFERENCES = {"clearance_mm": 50.0, "joint_reserve_rad": 0.5, "manipulability": 0.05}

#: A worker chunk (16 candidates, well under a second each) that gives no result for this long
#: has stalled, s.
WORKER_STALL_S = 300.0
#: With workers forked from the verb's process: the most candidates it evaluates itself before
#: they fork, if none of them is feasible (a feasible one has loaded every kernel).
WARM_CANDIDATES = 64


@dataclass(frozen=True)
class Candidate:
    """One point of the search grid (angles in rad); ``naive`` marks the plain-IK start."""

    index: int
    arm_angle: float
    branch: tuple
    roll_angle: float
    mount_angle: float
    naive: bool = False


@dataclass(frozen=True)
class SearchGrid:
    """Resolution of the search (deg): arm angle over a full turn, roll angle ±max, mount angle."""

    arm_angle_step_deg: float = 20.0
    roll_angle_max_deg: float = 30.0
    roll_angle_step_deg: float = 15.0
    mount_angle_step_deg: float = 0.0  # 0: the mount as in the cell file only

    def values(self):
        arm = np.radians(np.arange(-180.0, 180.0 - 1e-9, self.arm_angle_step_deg))
        n = int(np.floor(self.roll_angle_max_deg / self.roll_angle_step_deg + 1e-9)) if self.roll_angle_step_deg else 0
        roll = np.radians(self.roll_angle_step_deg * np.arange(-n, n + 1))
        roll = roll[np.argsort(np.abs(roll), kind="stable")]
        mount = (np.radians(np.arange(0.0, 360.0 - 1e-9, self.mount_angle_step_deg))
                 if self.mount_angle_step_deg > 0 else np.zeros(1))
        return arm, roll, mount


def candidates(grid: SearchGrid) -> list[Candidate]:
    """The naive start (index 0), then the grid in a fixed order."""
    arm, roll, mount = grid.values()
    out = [Candidate(0, float("nan"), (), 0.0, 0.0, naive=True)]
    for d in mount:
        for g in roll:
            for b in BRANCHES:
                for a in arm:
                    out.append(Candidate(len(out), float(a), b, float(g), float(d)))
    return out


@dataclass(frozen=True)
class Phases:
    """Path-coordinate waypoints of the three phases for the search (m)."""

    approach_xi3: float
    contact_xi3: float
    length: float


def search_targets(table: PathTable, phases: Phases, step: float = SEARCH_STEP_M):
    """Desired ξ (n,6) along approach, traverse and release, and the phase of each (1, 2, 3)."""
    n_app = max(int(np.ceil((phases.approach_xi3 - phases.contact_xi3) / step)), 1)
    xi3 = np.linspace(phases.approach_xi3, phases.contact_xi3, n_app + 1)
    n_tr = max(int(np.ceil(phases.length / step)), 1)
    xi1 = np.linspace(0.0, phases.length, n_tr + 1)
    y0, y1 = float(table.roll_xi2(0.0)), float(table.roll_xi2(phases.length))
    rows = [np.array([0.0, y0, z, 0, 0, 0]) for z in xi3]
    rows += [np.array([x, float(table.roll_xi2(x)), phases.contact_xi3, 0, 0, 0]) for x in xi1[1:]]
    rows += [np.array([phases.length, y1, z, 0, 0, 0]) for z in xi3[::-1][1:]]
    phase = np.concatenate((np.ones(n_app + 1), np.full(n_tr, 2), np.full(n_app, 3))).astype(int)
    return np.array(rows), phase


def start_flange_target(setup: Setup, table: PathTable, approach_xi3: float) -> np.ndarray:
    """Flange pose (4×4, m, base) that puts C(p0) on T at ξ3 = approach distance (and ξ2 =
    the lateral centring, ``PathTable.roll_xi2``)."""
    T_ot, _ = desired_pose(table, np.array([0.0, float(table.roll_xi2(0.0)), approach_xi3, 0, 0, 0]))
    T_bo = setup.tool_in_base @ np.linalg.inv(T_ot)
    return T_bo @ np.linalg.inv(setup.object_in_flange)


#: The gap (mm) the advised approach distance leaves between the part and the roll at the start.
START_CLEARANCE_MM = 1.0


@dataclass(frozen=True)
class StartInRoll:
    """The part at the start of contact establishment reaches into the roll: the deepest mesh
    vertex's depth (mm; 0 when only a face crosses the surface) and position in O (mm), and the
    approach distance (whole mm) that starts it off the roll: the first whole mm at which it is
    off, plus START_CLEARANCE_MM."""

    depth_mm: float
    where_mm: np.ndarray
    approach_needed_mm: float


def start_in_roll(ctx: SearchContext, max_raise_mm: float = 200.0) -> StartInRoll | None:
    """Is the part on the roll already where phase 1 starts (T at ξ = (0, ξ2(0), approach, 0, 0,
    0))?  Contact establishment must start off the roll: a contact force there at t = 0 is a step
    the impedance law (35) turns into f/M_d of acceleration (docs/method.md).  The same for every
    candidate — the start fixes T in O, and the roll angle turns T about the roll's own axis —
    so it is asked once per part.  None when the part is off the roll."""
    setup = make_setup(ctx.robot, ctx.cell)
    world = ctx.world(setup)
    y0 = float(ctx.table.roll_xi2(0.0))

    def placed(xi3):
        T_ot, _ = desired_pose(ctx.table, np.array([0.0, y0, xi3, 0, 0, 0]))
        return T_ot, setup.tool_in_base @ np.linalg.inv(T_ot)

    T_ot, T_bo = placed(ctx.phases.approach_xi3)
    if not world.part_touches_roll(T_bo):
        return None
    # the vertices in T (the roll's axis is T's y): depth = radius − distance from the axis
    points = ctx.mesh.vertices / 1000.0
    local = (points - T_ot[:3, 3]) @ T_ot[:3, :3]
    roll = ctx.cell.roll
    inside = np.abs(local[:, 1]) <= 0.5 * roll.length_m
    depth = np.where(inside, roll.radius_m - np.hypot(local[:, 0], local[:, 2]), 0.0)
    k = int(np.argmax(depth))
    approach_mm = ctx.cell.process.approach_distance_mm
    needed = next((approach_mm + d for d in np.arange(1.0, max_raise_mm + 1.0)
                   if not world.part_touches_roll(placed((approach_mm + d) / 1000)[1])), np.inf)
    return StartInRoll(depth_mm=float(max(depth[k], 0.0)) * 1000, where_mm=ctx.mesh.vertices[k].copy(),
                       approach_needed_mm=float(np.ceil(needed)) + START_CLEARANCE_MM)


def _limit_violation(robot: Robot, q: np.ndarray, margin: float):
    low, high = q < robot.q_lower + margin, q > robot.q_upper - margin
    bad = np.flatnonzero(low | high)
    return int(bad[0]) if len(bad) else None


def limit_excess_rad(robot: Robot, q: np.ndarray, margin: float) -> float:
    """How far (rad) the joint furthest into the margin band (or beyond the limit) lies past
    limit − margin; 0 when every joint is inside."""
    return float(max(np.max(robot.q_lower + margin - q), np.max(q - (robot.q_upper - margin)), 0.0))


@dataclass(frozen=True)
class Shortfall:
    """How far a rejected candidate came from feasible (for ranking the causes and advice):
    ``amount`` in ``unit`` by its cause's ``measure`` — out of reach: the wrist centre beyond
    the arm's reach (mm); a joint limit: how far past limit − margin (rad); cannot follow: the
    tracking residual (mm); a collision: none (None) — and ``progress``, the fraction of the
    application followed before the rejection (0: at the start, 1: all of it)."""

    measure: str
    amount: float | None
    unit: str
    progress: float
    #: what rejected it, and the reason without where or by how much (the causes group by it)
    cause: Cause = Cause.OTHER
    kind: str = ""


@dataclass(frozen=True)
class Scores:
    """How well a candidate follows the application: the smallest clearance (mm) and the pair
    of bodies there, the joint-limit reserve beyond the margin (rad), the peak joint speed and
    acceleration at the process speed (fractions of the limits), the smallest manipulability
    √det(ĴĴᵀ) in the traverse, and ``overall`` (see ``overall``)."""

    clearance_mm: float
    clearance_pair: str
    joint_reserve_rad: float
    peak_joint_speed: float
    peak_joint_acceleration: float
    manipulability: float
    overall: float


@dataclass(frozen=True)
class CandidateResult:
    """A candidate's evaluation: its start configuration (rad; None when there is none), its
    scores (None when it was rejected while followed), and why it is rejected (None: feasible).
    A candidate rejected later (when planned in time) keeps its scores and gets a reason."""

    candidate: Candidate
    q_start: np.ndarray | None = None
    scores: Scores | None = None
    reason: str | None = None
    shortfall: Shortfall | None = None  # rejected: how far from feasible (None when feasible)

    @property
    def feasible(self) -> bool:
        return self.reason is None


@dataclass
class SearchContext:
    """What every candidate's evaluation needs (built once per process)."""

    robot: Robot
    cell: Cell
    table: PathTable
    phases: Phases
    speed: float          # m/s along ξ1
    mesh: object
    targets: np.ndarray
    phase: np.ndarray
    collisions: object = None  # the CollisionWorld, built on first use
    #: the arm's chain for the compiled following, the frames the world reads, and the nullspace
    #: pull K_n/D_n Δt (36) of each sample (``prepare``)
    chain: ArmChain | None = None
    frames: FrameTable | None = None
    pulls: np.ndarray | None = None
    #: the part's hull and triangle clusters (``collision.part_geometry``): formed once, in the
    #: verb's process when workers search, and sent to them (``geometry``)
    part_geometry: PartGeometry | None = None
    _flange_offset: np.ndarray | None = None
    _starts: dict = field(default_factory=dict)

    def prepare(self, setup: Setup) -> None:
        """Build, once, what every candidate's following needs (the world for ``setup``'s cell)."""
        world = self.world(setup)
        if self.chain is None:
            self.chain = arm_chain(self.robot)
            self.frames = frame_table(self.robot, world.frames)
            pull = self.cell.nullspace_stiffness / self.cell.nullspace_damping
            self.pulls = np.array([pull * _sample_time(self, k) for k in range(len(self.targets))])

    @property
    def flange_offset(self) -> np.ndarray:
        """``ik.dh_flange_offset`` of the arm (the same for every candidate: formed once)."""
        if self._flange_offset is None:
            self._flange_offset = dh_flange_offset(self.robot)
        return self._flange_offset

    def start_target(self, roll_angle: float, mount_angle: float) -> tuple[Setup, np.ndarray]:
        """The setup of a roll and mount angle and its ``start_flange_target`` — the same for
        every arm angle and branch: formed once for each pair."""
        key = (roll_angle, mount_angle)
        if key not in self._starts:
            setup = make_setup(self.robot, self.cell, roll_angle, mount_angle)
            self._starts[key] = setup, start_flange_target(setup, self.table, self.phases.approach_xi3)
        return self._starts[key]

    def geometry(self) -> PartGeometry:
        """The part's ``collision.part_geometry`` with its clusters (formed on first use)."""
        if self.part_geometry is None:
            self.part_geometry = part_geometry(self.mesh, clustered=True)
        return self.part_geometry

    def world(self, setup: Setup):
        # The fixed bodies do not depend on the setup and the part's BVH is dear to build
        # (~4 µs a face): one world, told which setup places the part.
        if self.collisions is None:
            self.collisions = collision_world(self.cell, self.mesh, setup, self.geometry())
        self.collisions.setup = setup
        return self.collisions


def make_context(robot, cell, table, mesh) -> SearchContext:
    """The context of a part's search: the arm, the cell, the part's path table and mesh (mm)."""
    p = cell.process
    phases = Phases(approach_xi3=p.approach_distance_m, contact_xi3=kinematic_contact_distance(cell),
                    length=float(table.xi1[-1]))
    targets, phase = search_targets(table, phases)
    return SearchContext(robot=robot, cell=cell, table=table, phases=phases, speed=p.speed_m_s,
                         mesh=mesh, targets=targets, phase=phase)


def start_configuration(ctx: SearchContext, cand: Candidate):
    """(setup, q_start (rad), None, None), or (setup, None, the reason there is none, its Shortfall)."""
    setup, target = ctx.start_target(cand.roll_angle, cand.mount_angle)
    if cand.naive:
        res = solve_ik(ctx.robot, target, ctx.cell.home_q)
        q = res.q if res.converged else None
    else:
        q = srs_ik(ctx.robot, target, cand.arm_angle, cand.branch, flange_offset=ctx.flange_offset)
    if q is None:
        if cand.naive:  # the numeric IK did not converge: its final q measures the miss
            return setup, None, "start pose out of reach", Shortfall(
                "the numeric IK's position error", res.position_error_m * 1000, "mm", 0.0, Cause.OUT_OF_REACH,
                "start pose out of reach")
        return setup, None, "start pose out of reach", Shortfall(
            "the wrist centre beyond the arm's reach", reach_excess_m(ctx.robot, target) * 1000, "mm", 0.0,
            Cause.OUT_OF_REACH, "start pose out of reach")
    margin = ctx.cell.joint_limit_margin_rad
    bad = _limit_violation(ctx.robot, q, margin)
    if bad is not None:
        kind = f"A{bad + 1} outside its limits minus the margin"
        return setup, None, f"{kind} at the start", Shortfall(
            "past limit − margin", limit_excess_rad(ctx.robot, q, margin), "rad", 0.0,
            Cause.A7_AT_START if bad == 6 else Cause.LIMIT_AT_START, kind)
    return setup, q, None, None


def evaluate(ctx: SearchContext, cand: Candidate) -> CandidateResult:
    """Follow the whole application from the candidate's start; scores or the rejection reason.

    Scores: minimum clearance (mm), joint-limit reserve (rad, beyond the margin), peak
    joint speed and peak joint acceleration at the process speed (fractions of the
    limits; the latter measures smoothness), minimum manipulability √det(ĴĴᵀ).
    """
    setup, q, reason, short = start_configuration(ctx, cand)
    if q is None:
        return CandidateResult(cand, reason=reason, shortfall=short)
    ctx.prepare(setup)
    robot, cell = ctx.robot, ctx.cell
    world = ctx.world(setup)
    margin = cell.joint_limit_margin_rad
    targets, phase, n = ctx.targets, ctx.phase, len(ctx.targets)
    # The kinematic following first (one compiled call), then the collision tests along what it
    # followed: at a sample where it stopped, its own test came first.
    path = follow_path(ctx.chain, setup, ctx.table, targets, phase, q, ctx.pulls, robot.q_lower, robot.q_upper,
                       margin, CORRECTIONS, MAX_TRACKING_RESIDUAL_M)
    stop = path.stopped_at

    def where(k):
        return f"at ξ1 = {path.xi[k, 0] * 1000:.1f} mm, ξ3 = {path.xi[k, 2] * 1000:.1f} mm (phase {phase[k]})"

    tested = list(range(0, stop, COLLISION_EVERY)) + ([n - 1] if stop == n and (n - 1) % COLLISION_EVERY else [])
    poses = frame_poses_along(ctx.chain, ctx.frames, path.qs[tested])
    for k, pose, near in zip(tested, poses, world.may_collide(poses)):
        data = FramePoses(pose)
        if near and world.collides(data, with_roll_core=False):  # (python-fcl only where the bound cannot tell)
            kind = f"collision {world.collisions(data)[0]}"
            return CandidateResult(cand, q, reason=f"{kind} {where(k)}",
                                   shortfall=Shortfall("collision", None, "mm", k / n, Cause.COLLISION, kind))
    if path.outcome == CANNOT_FOLLOW:
        residual = path.residual_m * 1000
        return CandidateResult(cand, q, reason=f"cannot follow the path {where(stop)} (singular)",
                               shortfall=Shortfall("the tracking residual", residual, "mm", stop / n, Cause.SINGULAR,
                                                   "cannot follow the path"))
    if path.outcome == AT_LIMIT:
        kind = f"A{path.joint + 1} reaches its limit minus the margin"
        return CandidateResult(cand, q, reason=f"{kind} {where(stop)}",
                               shortfall=Shortfall("past limit − margin", limit_excess_rad(robot, path.qs[stop], margin),
                                                   "rad", stop / n, Cause.LIMIT, kind))
    qs = path.qs
    reserve = float(np.min(np.min(np.minimum(qs - robot.q_lower, robot.q_upper - qs), axis=1) - margin))
    manip = path.manipulability
    # measured once the candidate is followed to the end: a rejected one needs none
    clearance_at = [(k, frame_poses(ctx.chain, ctx.frames, qs[k])) for k in range(n)
                    if k % CLEARANCE_EVERY == 0 or k == n - 1]
    # The exact distances at every clearance sample; the part's mesh where its hull says it may be nearest.
    exact, hulls, placed = [], [], {}  # (m, k, group, pair); (hull m, k, group); data at k
    for k, at in clearance_at:
        c, pair, pending = world.clearance_bounds(at)
        exact.append((c, k, -1, pair))
        if pending:
            hulls.extend((d, k, group) for d, group in pending)
            placed[k] = at
    trav = phase == 2
    dt = SEARCH_STEP_M / ctx.speed
    qt = qs[trav]
    vel = np.abs(np.diff(qt, axis=0)) / dt / robot.velocity_limit
    acc = np.abs(np.diff(qt, 2, axis=0)) / dt**2 / ACCELERATION_LIMIT
    bounds = {}

    def mesh_bounds(k, group, stop_at):
        b = bounds[k, group] = world.mesh_bounds(placed[k], group, stop_at)
        return None if b is None else (b.lower, b.upper)

    clearance, clear_pair = smallest_clearance(
        exact, hulls, lambda k, group: world.mesh_distance(placed[k], group, bounds=bounds.get((k, group))),
        mesh_bounds)
    measured = dict(clearance_mm=clearance * 1000, clearance_pair=clear_pair, joint_reserve_rad=reserve,
                    peak_joint_speed=float(vel.max()) if len(vel) else 0.0,
                    peak_joint_acceleration=float(acc.max()) if len(acc) else 0.0, manipulability=manip)
    return CandidateResult(cand, q, Scores(**measured, overall=overall(measured)))


def smallest_clearance(exact: list, hulls: list, mesh_distance, mesh_bounds=None) -> tuple[float, str]:
    """The smallest clearance (m, ≥ 0) over a candidate's samples and its pair, as if the
    part's mesh had been measured at every sample, with the fewest mesh queries.

    ``exact``: (distance m, sample k, -1, pair) measured exactly; ``hulls``: (hull distance
    m, k, group) where the part's mesh may be nearer; ``mesh_distance(k, group)`` → (m, pair);
    ``mesh_bounds(k, group, stop_at)``, if given: (lower, upper) m bounds of that distance
    (cheaper: CollisionWorld.mesh_bounds; it may stop once the lower one is ≥ ``stop_at``), or None.  The mesh is at least as far as its hull, so the
    hulls are visited nearest first and the search stops at the first hull no nearer than the
    best found; a sample whose mesh bound is no nearer than the best is passed over.  Ties go
    to the earlier sample, then the earlier group (the order of a scan along the path).
    """
    best = min(exact, key=lambda e: e[:3]) if exact else (np.inf, 0, -1, "")
    for d_hull, k, group in sorted(hulls):
        if (d_hull, k, group) >= best[:3]:
            break
        if mesh_bounds is not None:
            b = mesh_bounds(k, group, best[0])
            if b is not None and (b[0], k, group) >= best[:3]:
                continue  # the mesh's own bound: no nearer than the best
        d, pair = mesh_distance(k, group)
        if (d, k, group) < best[:3]:
            best = (d, k, group, pair)
    return float(max(best[0], 0.0)), best[3]


def _sample_time(ctx: SearchContext, k: int) -> float:
    """Time (s) between the search samples k and k+1 in the planned motion (for the nullspace pull)."""
    p = ctx.cell.process
    if ctx.phase[k] == 2:
        return SEARCH_STEP_M / ctx.speed
    n_app = int(np.sum(ctx.phase == 1)) - 1
    return p.approach_time_s / max(n_app, 1)


def overall(scores: dict) -> float:
    """One number to rank feasible candidates (higher is better), each score a utility in [0, 1):

    1 − exp(−x/ref) for clearance, joint reserve and manipulability; 1 − min(r, 1) for
    the peak speed and acceleration fractions r; the mean of the five.  ``scores``: the
    measured values by the field names of ``Scores``.
    """
    r = SCORE_REFERENCES
    u = [1 - np.exp(-max(scores["clearance_mm"], 0.0) / r["clearance_mm"]),
         1 - np.exp(-max(scores["joint_reserve_rad"], 0.0) / r["joint_reserve_rad"]),
         1 - np.exp(-max(scores["manipulability"], 0.0) / r["manipulability"]),
         1 - min(scores["peak_joint_speed"], 1.0), 1 - min(scores["peak_joint_acceleration"], 1.0)]
    return float(np.mean(u))


#: Score keys and whether higher is better — for "at least as good on every score".
SCORE_SENSE = {"clearance_mm": 1, "joint_reserve_rad": 1, "manipulability": 1, "peak_joint_speed": -1,
               "peak_joint_acceleration": -1}


#: The resolution each score is measured at: differences below it are not differences.
#: Clearance is sampled every 40 mm of path (against the mesh); the peak joint speed and
#: acceleration (fractions of the limits) come from finite differences at 2 mm steps.
SCORE_RESOLUTION = {"clearance_mm": 0.5, "joint_reserve_rad": 1e-3, "manipulability": 1e-4,
                    "peak_joint_speed": 1e-3, "peak_joint_acceleration": 1e-3}


def at_least_as_good(a: Scores, b: Scores) -> bool:
    """Is score set a at least as good as b on every score (within SCORE_RESOLUTION)?"""
    return all(sense * (getattr(a, k) - getattr(b, k)) >= -SCORE_RESOLUTION[k] for k, sense in SCORE_SENSE.items())


#: Overall scores closer than this are a tie.  The refinement evaluates the naive start's own
#: arm angle again as a grid candidate: the same pose, its scores apart by rounding only
#: (~1e-14, and of either sign with other BLAS kernels), so without it the choice between the
#: two would follow the machine's floating point.
OVERALL_TIE = 1e-9


def _best(results: list[CandidateResult]) -> CandidateResult:
    """The best overall score; within OVERALL_TIE of it, the lowest index (the naive start is 0)."""
    top = max(r.scores.overall for r in results)
    return min((r for r in results if r.scores.overall >= top - OVERALL_TIE), key=lambda r: r.candidate.index)


def choose(results: list[CandidateResult]) -> CandidateResult | None:
    """The feasible candidate with the best overall score among those at least as good on
    every score as the naive start (when the naive start is feasible); ties: lower index."""
    feasible = [r for r in results if r.feasible]
    if not feasible:
        return None
    naive = next((r for r in feasible if r.candidate.naive), None)
    pool = [r for r in feasible if naive is None or at_least_as_good(r.scores, naive.scores)]
    return _best(pool)


# -- the search over all candidates, in one or several processes --------------------------

_WORKER_CONTEXT: SearchContext | None = None  # one per worker process, set by its initializer


def _init_worker(context_factory, parent_alive, geometry: PartGeometry | None = None) -> None:
    global _WORKER_CONTEXT
    exit_when_closed(parent_alive)  # first: the factory takes a while
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the process group; the verb's process decides
    _WORKER_CONTEXT = context_factory()
    if geometry is not None:  # formed by the verb's process: the worker builds only python-fcl's BVHs
        _WORKER_CONTEXT.part_geometry = geometry


def _init_forked_worker(ctx: SearchContext, parent_alive, alive_w) -> None:
    """A worker forked from the verb's process (``can_fork_workers``): its context is the verb's."""
    global _WORKER_CONTEXT
    alive_w.close()  # (inherited: while a worker holds the write end, the others never see EOF)
    exit_when_closed(parent_alive)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the process group; the verb's process decides
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # (the verb's own handler came with the fork)
    _WORKER_CONTEXT = ctx


def _evaluate_chunk(chunk: list[Candidate]) -> list[CandidateResult]:
    return [evaluate(_WORKER_CONTEXT, c) for c in chunk]


def _started() -> bool:
    """A worker's first task: it has started (its initializer has run)."""
    return True


def refinement(results: list[CandidateResult], first_index: int, seeds: int = REFINE_SEEDS) -> list[Candidate]:
    """A finer look around the naive start and the best grid candidates.

    Around each seed — the naive start's own arm angle and branch, and the ``seeds``
    best feasible candidates — the arm angle ±5°, ±10° and the roll angle ±5°.
    """
    picks = []
    naive = results[0]
    if naive.q_start is not None:
        psi, branch = arm_angle(naive.q_start)
        picks.append((psi, branch, 0.0, 0.0, True))
    best = sorted((r for r in results if r.feasible and not r.candidate.naive),
                  key=lambda r: (-r.scores.overall, r.candidate.index))[:seeds]
    for r in best:
        c = r.candidate
        picks.append((c.arm_angle, tuple(c.branch), c.roll_angle, c.mount_angle, False))
    out, seen = [], set()
    for psi, branch, roll, mount, with_centre in picks:
        for dpsi in np.radians([-10.0, -5.0, 0.0, 5.0, 10.0]):
            for droll in np.radians([-5.0, 0.0, 5.0]):
                if dpsi == 0 and droll == 0 and not with_centre:
                    continue  # the seed itself is on the grid
                key = (round(psi + dpsi, 9), branch, round(roll + droll, 9), round(mount, 9))
                if key in seen:
                    continue
                seen.add(key)
                out.append(Candidate(first_index + len(out), float(psi + dpsi), branch, float(roll + droll),
                                     float(mount)))
    return out


def improve_on_naive(results: list[CandidateResult], evaluate_many, first_index: int) -> list[CandidateResult]:
    """Pattern search from the naive start: moves of the arm and roll angle (4°, 2°, 1°, ½°,
    axes and diagonals)
    that keep every score at least as good and raise the overall one.  Returns the results
    of every candidate it evaluated (numbered from ``first_index``)."""
    naive = results[0]
    if not naive.feasible:
        return []
    psi, branch = arm_angle(naive.q_start)
    current = (psi, 0.0, naive.scores)
    extra: list[CandidateResult] = []
    for step in np.radians([4.0, 2.0, 1.0, 0.5]):
        for _ in range(IMPROVE_MOVES):
            psi, roll, scores = current
            # All eight neighbours: the scores trade off along the axes (e.g. a larger arm
            # angle buys clearance with joint speed), diagonals can improve them all.
            moves = [(psi + a * step, roll + b * step) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]
            cands = [Candidate(first_index + len(extra) + i, float(a), branch, float(g), 0.0)
                     for i, (a, g) in enumerate(moves)]
            found = evaluate_many(cands)
            extra.extend(found)
            better = [r for r in found if r.feasible and at_least_as_good(r.scores, scores)
                      and r.scores.overall > scores.overall + OVERALL_TIE]
            if not better:
                break
            best = _best(better)
            current = (best.candidate.arm_angle, best.candidate.roll_angle, best.scores)
    return extra


def search(ctx: SearchContext, grid: SearchGrid, workers: int = 1, context_factory=None,
           progress=None, preload: tuple[str, ...] = ()) -> list[CandidateResult]:
    """Evaluate every candidate of the grid, then a refinement around the best ones
    (``refinement``) and a pattern search from the naive start (``improve_on_naive``).

    With ``workers`` > 1 the candidates are evaluated in that many processes.  Where this process
    may fork them itself (``can_fork_workers``) it evaluates the first chunks until it is warm and
    they fork with ``ctx`` as it is.  Otherwise they fork from the fork server, and each builds
    its own context by calling ``context_factory()`` (a picklable callable returning a
    SearchContext equal to ``ctx``: the search reads no files) and is sent ``ctx``'s part
    geometry (``SearchContext.geometry``, formed here while the workers' fork server starts);
    until the first of them has started (the server's warm-up, ~1.2 s CPU) this process
    evaluates the candidates itself (``_in_order``; ``ctx`` None: it waits).  The result list is
    in candidate order (result i is candidate i) whatever ``workers`` is, and each evaluation is
    deterministic, so the outcome does not depend on it.  ``preload``: modules the workers' fork
    server imports first (``worker_context``).
    ``progress(done, total)`` is called as chunks finish.

    The workers end with this process however it ends (``robot.orphans``); when the search
    ends, also by an exception (SIGINT, SIGTERM: ``errors.Interrupted``), they are ended."""
    cands = candidates(grid)

    share = max(workers, 1)

    def stages(mapper):
        results = _run_all(mapper, cands, progress, 0)
        # the refinement (~75 candidates, most followed to the end) in smaller chunks, a few a worker
        finer = refinement(results, len(cands))
        results += _run_all(mapper, finer, progress, len(results), chunk=max(1, min(16, -(-len(finer) // (4 * share)))))
        # the pattern search's moves (8 a step) in one chunk a worker: each step waits for all of them
        results += improve_on_naive(results, lambda c: _run_all(mapper, c, None, 0, chunk=-(-len(c) // share)),
                                    len(results))
        return results

    if workers <= 1 or context_factory is None:
        return stages(lambda chunks: ([evaluate(ctx, x) for x in c] for c in chunks))
    if ctx is not None and can_fork_workers():
        context = mp.get_context("fork")
        quiet_resource_tracker()
        parent_alive, alive_w = context.Pipe(duplex=False)
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_forked_worker,
                                   initargs=(ctx, parent_alive, alive_w))
        # This process evaluates the first chunks itself until it has built the world and loaded
        # every kernel an evaluation calls (a feasible candidate, or WARM_CANDIDATES): the workers,
        # forked at the first chunk it sends them, inherit both.
        warm = threading.Event()

        def evaluate_here(chunk):
            results = [evaluate(ctx, c) for c in chunk]
            if any(r.feasible for r in results) or chunk[-1].index + 1 >= WARM_CANDIDATES:
                warm.set()
            return results

        return _with_pool(pool, lambda: stages(lambda chunks: _in_order(pool, chunks, evaluate_here, warm, wait=False)),
                          (alive_w, parent_alive))
    # The server imports and warms up (~1.2 s CPU) while this process forms the part's geometry
    # that the workers are sent (the first worker's start waits for the server).
    context = start_worker_server(preload)
    geometry = None if ctx is None else ctx.geometry()
    # Only this process holds the write end: the workers see EOF when it ends (robot.orphans).
    parent_alive, alive_w = context.Pipe(duplex=False)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                               initargs=(context_factory, parent_alive, geometry))
    starting, started = _start_workers(pool)
    here = None if ctx is None else (lambda chunk: [evaluate(ctx, c) for c in chunk])
    return _with_pool(pool, lambda: stages(lambda chunks: _in_order(pool, chunks, here, started)),
                      (alive_w, parent_alive), starting)


def _with_pool(pool: ProcessPoolExecutor, run, pipe_ends, starting: threading.Thread | None = None):
    """``run()`` with the search's workers: a worker that dies or stalls is a WorkerFailed; the
    workers are ended however it ends, then the "alive" pipe's ends closed (robot.orphans)."""
    try:
        return run()
    except BrokenProcessPool as exc:
        raise WorkerFailed(f"a search worker process died ({exc}); rerun with --workers 1") from None
    except FutureTimeout:
        raise WorkerFailed(f"a search worker gave no result for {WORKER_STALL_S:g} s; rerun with --workers 1") from None
    finally:
        with signals_deferred():  # a repeated SIGTERM does not cut the ending of the workers short
            _stop(pool)
            for end in pipe_ends:
                end.close()
            if starting is not None:
                starting.join(timeout=5)


def can_fork_workers() -> bool:
    """Whether the search's workers may fork from this process itself: it runs no thread but its
    own (a fork copies only the forking thread, and a lock another held stays locked in the copy)
    and no native library has started threads of its own in it (``robot.orphans.native_threads``:
    OpenCASCADE's tessellator keeps a pool after a STEP read, which Python does not see; a worker
    forked from such a process blocked forever).  Then the workers start at once with the verb's
    context as it is — nothing is rebuilt or sent — and the fork server (``worker_context``) is
    not needed."""
    return "fork" in mp.get_all_start_methods() and threading.active_count() == 1 and not native_threads()


def _start_workers(pool: ProcessPoolExecutor) -> tuple[threading.Thread, threading.Event]:
    """Start the pool's first worker in a thread, which sets the event once it has started (or
    failed to: the search's own submissions then raise).  A worker's start waits for the fork
    server's warm-up (~1.2 s CPU, more on a loaded machine): meanwhile the search's process
    evaluates candidates itself (``_in_order``)."""
    started = threading.Event()

    def start():
        try:
            pool.submit(_started).result()
        except BaseException:  # (the search's own submissions raise it again, in its thread)
            pass
        finally:
            started.set()

    thread = threading.Thread(target=start, name="tapeplan-search-workers-start", daemon=True)
    thread.start()
    return thread, started


def start_worker_server(preload: tuple[str, ...] = ()):
    """Start the workers' fork server (``worker_context``) now, if it is not running, and return
    the context: it is a fresh process (not a fork of this one), and its imports and warm-up
    (~1.2 s CPU) run beside what this process does next — ``startpose`` reads the part
    meanwhile — for the searches with workers that follow."""
    context = worker_context(preload)
    quiet_resource_tracker()
    if context.get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()
    return context


def worker_context(preload: tuple[str, ...] = ()):
    """The start method of the search's worker processes: a fork server (each worker forks from
    a clean process that has imported this module and ``preload``, not from the verb's process,
    whose libraries may hold threads — OpenCASCADE's tessellator keeps a thread pool after
    reading a STEP file, and a worker forked from it blocked forever), else spawn.  ``preload``
    names modules that warm the server up (verbs.search_worker: numba's kernels), which takes
    effect when the process starts its fork server, i.e. on its first parallel search.  The
    server imports ``robot.fork_server_guard`` first: it ends with the verb's process and ignores
    SIGINT, which the verb's process handles."""
    if "forkserver" in mp.get_all_start_methods():
        context = mp.get_context("forkserver")
        context.set_forkserver_preload(["tapeplan.robot.fork_server_guard", __name__, *preload])
        return context
    return mp.get_context("spawn")


def _in_order(pool: ProcessPoolExecutor, chunks: list[list[Candidate]], here=None, started=None, wait=True):
    """The chunks' results in order; a chunk that gives none for WORKER_STALL_S raises.

    Until ``started`` (a threading.Event: the workers have started, ``_start_workers``; or this
    process is warm, the forked workers') is set, ``here`` (a chunk → its results, in this
    process; None: none) evaluates the chunks from the first on; the others, always the last
    one, go to the workers (with ``wait``, once ``started`` is set).  Each evaluation is
    deterministic: who evaluates a chunk does not change its results."""
    k = 0
    if here is not None:
        while k < len(chunks) - 1 and not started.is_set():
            yield here(chunks[k])
            k += 1
    if wait and started is not None and not started.wait(WORKER_STALL_S):
        raise FutureTimeout
    futures = [pool.submit(_evaluate_chunk, c) for c in chunks[k:]]
    for k, f in enumerate(futures):
        result = f.result(timeout=WORKER_STALL_S)
        if k == 0:
            pause_point("search")  # the test hook (tapeplan.interrupts): killed while the workers search
        yield result


def _stop(pool: ProcessPoolExecutor) -> None:
    """Shut the pool down without waiting for a stalled worker: its processes are ended."""
    processes = list((pool._processes or {}).values())  # (the executor has no public terminate)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)


def _run_all(mapper, cands: list[Candidate], progress, done_before: int, chunk: int = 16) -> list[CandidateResult]:
    chunks = [cands[i:i + chunk] for i in range(0, len(cands), chunk)]
    results: list[CandidateResult] = []
    for part in mapper(chunks):
        results.extend(part)
        if progress:
            progress(done_before + len(results), None)
    return results

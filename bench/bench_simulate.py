"""Benchmark of `tapeplan simulate` (run: python bench/bench_simulate.py [PLAN_DIR]).

Issue 22's target first: the whole verb and its loop against the base commit
(bench/base_commit.py), in fresh processes round-robin in this run, with a check that both
wrote the same bytes.  Given PLAN_DIR (a plan made before), only that and the measurements
below on it.

Maps and plans the bundled dome-straight tape (coarse search), then times the closed-loop
simulation of the whole plan at Ts = 125 µs on one core and reports its real-time factor
(simulated time / wall time) on the realistic plant (the default: robot/plant_errors.REALISTIC)
and on the ideal model (``--ideal``).  Reference in the same process: a bare Python loop of
pinocchio's dynamics alone (computeAllTerms + ABA + integration) for the same number of
steps, and the ratio of the two.  The verb's wall time covers both plants it runs by default (the
realistic one and the ideal beside it); the loop of ``--ideal`` is timed too.  Also, for scale,
what the loop's step costs against pinocchio's computeAllTerms and the flange's getFrameJacobian
called from Python alone (what the loop called every step before it formed those terms itself:
now the whole loop is one compiled call).  The three are timed back to back in ROUNDS rounds (a shared machine's speed drifts) and the median round is
reported.  On a machine shared with other jobs the wall times swing with its load (the ratio
of one round's two loops from 1x to 4x), so the closed loop and the bare loop are also timed in
CPU time (``time.process_time``: the waits for a core left out), ROUNDS times each, median.
The same for a coarse part: a CAD plate of 12 triangles with a curved tape (its first part),
whose faces are integrated along chords (robot/contact.py).

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


#: Rounds of (simulate realistic, simulate ideal, bare loop, pinocchio calls): a shared
#: machine's speed drifts between runs, so each round times them back to back and the median
#: round (by the realistic loop) is reported.
ROUNDS = 3


def _bare_loop(model, data, q, v, steps: int) -> float:
    """Wall time (s) of pinocchio's dynamics alone: computeAllTerms + ABA + integration."""
    import pinocchio as pin

    tau = np.zeros(7)
    t = time.perf_counter()
    for _ in range(steps):
        pin.computeAllTerms(model, data, q, v)
        a = pin.aba(model, data, q, v, tau)
        v = v + 125e-6 * a
        q = q + 125e-6 * v
    return time.perf_counter() - t


def _pinocchio_calls(model, data, q, v, fid, steps: int) -> float:
    """Wall time (s) of the pinocchio calls simulate makes per step, alone."""
    import pinocchio as pin

    t = time.perf_counter()
    for _ in range(steps):
        pin.computeAllTerms(model, data, q, v)
        pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)
    return time.perf_counter() - t


def _plate_tape(where: Path) -> Path:
    """The CAD plate of 12 triangles with a curved tape that tests/realparts/test_coarse_contact.py checks."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("coarse_parts", ROOT / "tests" / "data" / "coarse_parts.py")
    coarse = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(coarse)
    return coarse.plate_with_a_curved_tape(where)


def _cpu_rounds(plan: Path) -> list[tuple[float, float]]:
    """ROUNDS pairs of CPU times (s) of the closed loop (run_simulation, no trials) and of the bare
    loop for the same steps."""
    from tapeplan.formats.mesh_file import load_mesh
    from tapeplan.formats.path_document import resolve_mesh
    from tapeplan.formats.plan_document import read_plan, read_trajectory
    from tapeplan.robot.model import load_robot
    from tapeplan.robot.path_coordinates import path_table
    from tapeplan.robot.simulation import Plant, SimOptions, run_simulation
    from tapeplan.robot.trials import trial_bench

    doc = read_plan(plan)
    traj = read_trajectory(plan / "trajectory.csv", doc.Ts_s)
    mesh = load_mesh(resolve_mesh(doc.object, plan), units=doc.object.units, flip_normals=doc.object.flip_normals)
    robot = load_robot()
    bench = trial_bench(robot, doc.cell, doc.roll_angle_rad, doc.mount_angle_rad, path_table(doc.controller_path),
                        mesh, traj, doc.q_start_rad, doc.q0_nullspace_rad)
    plant = Plant(model=bench.model, setup=bench.setup, torque_limit=robot.torque_limit)
    model, data = robot.model, robot.model.createData()
    q = np.array(doc.q_start_rad)
    out = []
    for _ in range(ROUNDS):
        t = time.process_time()
        run_simulation(plant, bench.controller, bench.contact, bench.trajectory, bench.q_start, SimOptions())
        sim = time.process_time() - t
        t = time.process_time()
        _bare_loop(model, data, q, np.zeros(7), len(traj.t))
        out.append((sim, time.process_time() - t))
    return out


def _bench_plan(plan: Path, out: Path, label: str) -> None:
    """ROUNDS rounds of simulate, the bare loop and the pinocchio calls on ``plan``; prints them."""
    import json

    from tapeplan.robot.model import load_robot
    from tapeplan.verbs.simulate import run_simulate

    run_simulate(plan, out_dir=out / "warm")  # compiles the kernels once
    doc = json.loads((plan / "plan.json").read_text())
    duration = doc["duration_s"]
    steps = int(round(duration / doc["Ts_s"])) + 1
    robot = load_robot()
    model, data = robot.model, robot.model.createData()
    q, v = np.array(doc["q_start_rad"]), np.zeros(7)
    rounds = []
    for r in range(ROUNDS):
        t = time.perf_counter()
        s = run_simulate(plan, out_dir=out / f"sim{r}", force=True)
        total = time.perf_counter() - t
        loop = duration / s["real_time_factor"]
        si = run_simulate(plan, out_dir=out / f"ideal{r}", force=True, ideal=True)
        rounds.append((loop, total, _bare_loop(model, data, q, v, steps),
                       _pinocchio_calls(model, data, q, v, robot.flange_frame, steps),
                       duration / si["real_time_factor"]))
    print(f"{label}: rounds (real-time factor of simulate, realistic plant / of the bare pinocchio loop = ratio of "
          f"their times): " + ", ".join(f"{duration / lp:.2f} / {duration / b:.2f} = {lp / b:.2f}x"
                                        for lp, _, b, _, _ in rounds))
    loop, total, bare, pin_part, loop_ideal = sorted(rounds)[len(rounds) // 2]
    print(f"{label}: simulate, realistic plant (median round): {duration:.2f} s of process in {loop:.2f} s of loop = "
          f"real-time factor {duration / loop:.2f} ({loop / steps * 1e6:.1f} µs a step); whole verb {total:.2f} s "
          f"(with the ideal check beside it)")
    print(f"{label}: simulate --ideal (same round): real-time factor {duration / loop_ideal:.2f}, "
          f"{loop_ideal / bare:.2f}x the bare loop")
    print(f"{label}: bare pinocchio loop (computeAllTerms + ABA + integration): real-time factor {duration / bare:.2f}; "
          f"the full loop takes {loop / bare:.2f}x its time")
    print(f"{label}: of a step: the loop's whole step (dynamics terms, contact, controller, plant; compiled) "
          f"{loop / steps * 1e6:.1f} µs; pinocchio's computeAllTerms + getFrameJacobian from Python alone "
          f"{pin_part / steps * 1e6:.1f} µs")
    cpu = sorted(_cpu_rounds(plan), key=lambda r: r[0] / r[1])
    sim, bare = cpu[len(cpu) // 2]
    print(f"{label}: CPU time (median of {ROUNDS}): the closed loop {sim / steps * 1e6:.1f} µs a step, the bare loop "
          f"{bare / steps * 1e6:.1f} µs: {sim / bare:.2f}x (rounds " + ", ".join(f"{a / b:.2f}" for a, b in cpu) + ")")


def _against_base(plan: Path, out: Path, n: int = 3) -> None:
    """Issue 22's simulate target: the whole verb (both plants, process start to exit) and its loop's
    real-time factor (the realistic plant's, from --json), this tree against the base commit
    (bench/base_commit.py), n rounds round-robin in fresh processes; medians."""
    import json
    import statistics
    import subprocess

    from base_commit import BASE_COMMIT, base_tree, env_with

    trees = {"this tree": ROOT, f"base {BASE_COMMIT}": base_tree()}

    def simulate(tree: Path, where: Path) -> tuple[float, float]:
        t = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "tapeplan", "simulate", str(plan), "--out", str(where), "--force",
                               "--json"], capture_output=True, text=True, cwd=tree, env=env_with(tree))
        if done.returncode not in (0, 4):  # 4: a check failed, still a whole run
            raise RuntimeError(done.stderr)
        return time.perf_counter() - t, json.loads(done.stdout)["real_time_factor"]

    outs = {label: out / f"against-base-{k}" for k, label in enumerate(trees)}
    for label, tree in trees.items():
        simulate(tree, outs[label])  # warm-up: numba's caches (the base tree compiles its kernels once)
    runs = {label: [] for label in trees}
    for _ in range(n):
        for label, tree in trees.items():
            runs[label].append(simulate(tree, outs[label]))
    duration = json.loads((plan / "plan.json").read_text())["duration_s"]
    med = {label: (statistics.median(w for w, _ in r), statistics.median(f for _, f in r)) for label, r in runs.items()}
    for label, (wall, rtf) in med.items():
        print(f"{plan.name}: simulate (whole process, both plants), {label}: {wall:.2f} s for {duration:.2f} s of "
              f"process = {duration / wall:.2f}x real time; the realistic loop's real-time factor {rtf:.2f} "
              f"(median of {n})")
    (a, ra), (b, rb) = med.values()
    same = all((outs[label] / "sim.json").read_bytes() == (outs["this tree"] / "sim.json").read_bytes()
               and (outs[label] / "sim.csv").read_bytes() == (outs["this tree"] / "sim.csv").read_bytes()
               for label in trees)
    print(f"{plan.name}: whole verb this tree / base = {a / b:.2f}; loop real-time factor this tree / base = "
          f"{ra / rb:.2f}; sim.json and sim.csv byte-identical: {same}")


def main() -> None:
    if len(sys.argv) > 1:  # a plan directory made before: only the comparisons on it
        plan = Path(sys.argv[1]).resolve()
        with tempfile.TemporaryDirectory() as tmp:
            _against_base(plan, Path(tmp))
            _bench_plan(plan, Path(tmp), plan.name)
        return
    from tapeplan.robot.search import SearchGrid
    from tapeplan.verbs.map import run_map
    from tapeplan.verbs.startpose import run_startpose

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_map(ROOT / "tapes" / "dome-straight.yaml", out_dir=tmp)
        run_startpose(tmp / "dome-straight.path.json", out_dir=tmp, grid=SearchGrid(30, 15, 15), workers=1)
        _against_base(tmp / "dome-straight.plan", tmp)
        _bench_plan(tmp / "dome-straight.plan", tmp, "dome-straight")
        run_map(_plate_tape(tmp), out_dir=tmp, surface="flat")
        run_startpose(tmp / "plate.path.json", out_dir=tmp, grid=SearchGrid(30, 15, 15), workers=1)
        _bench_plan(tmp / "plate.part1.plan", tmp / "plate", "plate of 12 triangles")


if __name__ == "__main__":
    sys.exit(main())

"""simulate's smallest clearance along a run (robot/trials.log_clearance) asks the part's mesh
distances for the fewest samples; it must give the same number as the exact clearance of every
sample taken in turn (the reference here: CollisionWorld.clearance without a bound)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tapeplan.formats.mesh_file import load_mesh
from tapeplan.formats.path_document import resolve_mesh
from tapeplan.formats.plan_document import read_joint_samples, read_plan, read_trajectory
from tapeplan.robot.collision import placed_along
from tapeplan.robot.model import load_robot
from tapeplan.robot.path_coordinates import path_table
from tapeplan.robot.simulation import perturbed_setup
from tapeplan.robot.trials import log_clearance, trial_bench


def test_smallest_clearance_as_of_every_sample_in_turn(dome_straight_planned):
    plan = dome_straight_planned / "t.plan"
    doc = read_plan(plan)
    mesh = load_mesh(resolve_mesh(doc.object, plan), units=doc.object.units, flip_normals=doc.object.flip_normals)
    robot = load_robot()
    bench = trial_bench(robot, doc.cell, doc.roll_angle_rad, doc.mount_angle_rad, path_table(doc.controller_path),
                        mesh, read_trajectory(plan / "trajectory.csv", doc.Ts_s), doc.q_start_rad,
                        doc.q0_nullspace_rad)
    _, q, _ = read_joint_samples(plan / "joints.csv")
    # the part off its mount as a trial has it, so that the clearances are not the plan's own
    true_setup = perturbed_setup(bench.setup, np.array([3e-4, 3e-4, 3e-4]), np.radians([0.2, 0.2, 0.2]))
    for every in (7, 50):
        got = log_clearance(bench.world, robot, true_setup, SimpleNamespace(q=q), every=every)
        bench.world.setup = true_setup
        samples = list(q[::every]) + [q[-1]]
        exact = [0.0 if bench.world.collides(d) else bench.world.clearance(d)[0] * 1000
                 for d in placed_along(robot, samples)]
        assert got == min(exact) > 0.0

"""How a plan's closed-loop check depends on the rotor inertias (tapeplan.robot.model.ARMATURE_KG_M2).

Runs the plan's main trial (no mounting error) with the plant's and controller's armature scaled
by 0.5, 1 and 2 — the range docs/accuracy.md states for the unvalidated estimate — and prints the
largest |τ|/τ_max (its joint and time), the application's max |e1| (mm) and its settled normal
force range (N).

Run: python scripts/armature_sensitivity.py PLAN_DIR (a plan of tapeplan startpose).
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from tapeplan.formats.path_document import resolve_mesh
from tapeplan.formats.plan_document import read_plan, read_trajectory
from tapeplan.robot.trials import TrialBench, run_trial
from tapeplan.verbs.simulate import plan_trial_bench


def with_armature_scaled(bench: TrialBench, scale: float) -> TrialBench:
    """The bench with the model's rotor inertias times ``scale``, for plant and controller alike."""
    import pinocchio as pin

    model = pin.Model(bench.model)
    model.armature = bench.model.armature * scale
    return replace(bench, model=model)


def main(plan_dir: Path):
    plan = read_plan(plan_dir)
    traj = read_trajectory(plan_dir / "trajectory.csv", plan.Ts_s)
    bench = plan_trial_bench(plan, resolve_mesh(plan.object, plan_dir), traj)
    print("| armature | max \\|τ\\|/τ_max | at | max \\|e1\\| (mm) | normal force settled (N) | verdict |")
    print("|---|---:|---|---:|---|---|")
    for scale in (0.5, 1.0, 2.0):
        _, r = run_trial(with_armature_scaled(bench, scale), np.zeros(3), np.zeros(3), 0, 0.0, False)
        a = r.phases["2"]
        nf = a["normal_force_settled_n"]
        print(f"| ×{scale:g} | {r.max_torque_fraction:.3f} | A{r.max_torque_joint}, t = {r.max_torque_time_s:.3f} s "
              f"| {a['max_abs_e1_mm']:.3f} | {nf['min']:.2f} … {nf['max']:.2f} | "
              f"{'passed' if r.passed else '; '.join(r.failed)} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))

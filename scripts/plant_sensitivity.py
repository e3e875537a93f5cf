"""How the closed-loop check on the realistic plant depends on the assumptions without a source
(robot/plant_errors.REALISTIC): runs each plan's main trial, seed 0, on the realistic default
and on variants of it, one assumption changed at a time, and prints per variant the parts
passing, the range over the plans of the application's max |e1| (mm), of its settled normal
force (N) and of the largest |τ|/τ_max.  The rotor-inertia variants scale the model's armature
(robot/model.ARMATURE_KG_M2) for plant and controller alike, as scripts/armature_sensitivity.py.
The last rows take one error out of the default, or put the payload's alone on the ideal model:
what makes the realistic plant's |e1| and force spread (docs/accuracy.md).

Run: python scripts/plant_sensitivity.py PLAN_DIR [PLAN_DIR ...] (plans of tapeplan startpose).
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from tapeplan.formats.path_document import resolve_mesh
from tapeplan.formats.plan_document import read_plan, read_trajectory
from tapeplan.robot.plant_errors import IDEAL, REALISTIC, REALISTIC_OBJECT_OFFSET_MM, REALISTIC_OBJECT_TILT_DEG
from tapeplan.robot.trials import run_trial
from tapeplan.verbs.simulate import plan_trial_bench

from armature_sensitivity import with_armature_scaled  # noqa: E402  (scripts/, beside this one)

#: (name, plant errors, whether the part is mounted off as by default, armature scale).
VARIANTS = [
    ("the default", REALISTIC, True, 1.0),
    ("no drive friction", replace(REALISTIC, friction=None), True, 1.0),
    ("friction 4× the default's (6× the table)", replace(REALISTIC, friction_error=5.0), True, 1.0),
    ("K_T = 1", replace(REALISTIC, torque_feedback_gain=1.0), True, 1.0),
    ("K_T = 10", replace(REALISTIC, torque_feedback_gain=10.0), True, 1.0),
    ("torque loop lag 50 Hz", replace(REALISTIC, torque_bandwidth_hz=50.0), True, 1.0),
    ("torque loop lag 20 Hz", replace(REALISTIC, torque_bandwidth_hz=20.0), True, 1.0),
    ("estimate at 20 Hz", replace(REALISTIC, estimate_bandwidth_hz=20.0), True, 1.0),
    ("estimate unfiltered", replace(REALISTIC, estimate_bandwidth_hz=None), True, 1.0),
    ("no mount error", REALISTIC, False, 1.0),
    ("rotor inertias ×0.5", REALISTIC, True, 0.5),
    ("rotor inertias ×2", REALISTIC, True, 2.0),
    # The default without one of its errors, and the largest alone on the ideal model: which
    # error makes the realistic plant's |e1| and force spread.
    ("no payload error", replace(REALISTIC, payload_mass_error=0.0, payload_com_error_m=np.zeros(3)), True, 1.0),
    ("no sensor offset or noise", replace(REALISTIC, torque_offset_nm=np.zeros(7), torque_noise_nm=0.0), True, 1.0),
    ("no rotor-inertia error", replace(REALISTIC, rotor_inertia_error=np.zeros(7)), True, 1.0),
    ("the payload's error alone (ideal model, τ_e estimated)",
     replace(IDEAL, payload_mass_error=REALISTIC.payload_mass_error, payload_com_error_m=REALISTIC.payload_com_error_m,
             estimated_tau_e=True, estimate_bandwidth_hz=REALISTIC.estimate_bandwidth_hz), False, 1.0),
]


def main(plan_dirs: list[Path]) -> None:
    benches = []
    for plan_dir in plan_dirs:
        plan = read_plan(plan_dir)
        benches.append(plan_trial_bench(plan, resolve_mesh(plan.object, plan_dir),
                                        read_trajectory(plan_dir / "trajectory.csv", plan.Ts_s)))
    offset = np.asarray(REALISTIC_OBJECT_OFFSET_MM) / 1000
    tilt = np.radians(REALISTIC_OBJECT_TILT_DEG)
    print(f"| variant ({len(benches)} plans) | pass | max \\|e1\\| (mm) | settled normal force (N) | max \\|τ\\|/τ_max | failing |")
    print("|---|---|---|---|---|---|")
    for name, errors, mounted_off, armature in VARIANTS:
        results = []
        for plan_dir, bench in zip(plan_dirs, benches):
            if armature != 1.0:
                bench = with_armature_scaled(bench, armature)
            _, r = run_trial(bench, offset if mounted_off else np.zeros(3), tilt if mounted_off else np.zeros(3),
                             0, 0.0, False, errors)
            results.append((plan_dir.name.removesuffix(".plan"), r))
        e1 = [r.phases["2"]["max_abs_e1_mm"] for _, r in results]
        lo = [r.phases["2"]["normal_force_settled_n"]["min"] for _, r in results]
        hi = [r.phases["2"]["normal_force_settled_n"]["max"] for _, r in results]
        tq = [r.max_torque_fraction for _, r in results]
        failing = ", ".join(f"{part} ({'; '.join(r.failed)})" for part, r in results if not r.passed)
        print(f"| {name} | {sum(r.passed for _, r in results)} / {len(results)} | {min(e1):.2f}–{max(e1):.2f} | "
              f"{min(lo):.2f}–{max(hi):.2f} | {min(tq):.2f}–{max(tq):.2f} | {failing or '–'} |", flush=True)


if __name__ == "__main__":
    main([Path(a) for a in sys.argv[1:]])

"""Re-measure the per-part tables of docs/accuracy.md: every example tape through map,
startpose and simulate (default cell, default search grid, two workers), printed as markdown.

    python scripts/example_tables.py [OUT_DIR]

Takes about ten minutes on two cores.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tapeplan.verbs.map import run_map  # noqa: E402
from tapeplan.verbs.simulate import run_simulate  # noqa: E402
from tapeplan.verbs.startpose import run_startpose  # noqa: E402


def _cell(a: dict) -> str:
    """One plant's application phase: max |e1| / max |e2| (mm) / settled normal force mean
    (min–max) N / max tangential N / max contact torque N·m."""
    nf = a["normal_force_settled_n"]
    return (f"{a['max_abs_e1_mm']:.2f} / {a['max_abs_e2_mm']:.2f} / {nf['mean']:.2f} ({nf['min']:.2f}–{nf['max']:.2f}) / "
            f"{max(a['max_tangential_force_n']):.2f} / {max(a['max_torque_nm']):.3f}")


def _verdict(passed: bool, failed: list[str]) -> str:
    return "pass" if passed else "FAIL: " + "; ".join(failed)


def main(out: Path) -> None:
    plan_rows, sim_rows = [], []
    for tape in sorted((ROOT / "tapes").glob("*.yaml")):
        work = out / tape.stem
        work.mkdir(parents=True, exist_ok=True)
        mapped = run_map(tape, out_dir=work)
        bridging = mapped["roll_reach"]["bridging"]["max_depth_mm"]
        manifest = next(work.glob("*.path.json"))
        for part in run_startpose(manifest, out_dir=work, workers=2)["parts"]:
            sc, naive, sl = part["chosen"]["scores"], part["naive"], part["speed_limits"]
            plan_rows.append(
                f"| {part['part']} | {part['feasible']} / {part['candidates']} | "
                f"{part['tracking']['max_position_error_mm']:.1e} | {sc['overall']:.3f} | "
                + ("infeasible" if naive["rejected"] else f"{naive['scores']['overall']:.3f}")
                + f" | {sc['clearance_mm']:.1f} | {sc['joint_reserve_rad']:.3f} | {100 * sc['peak_joint_speed']:.1f} | "
                f"{sl['max_constant_speed_mm_s']:.0f} ({sl['binding_limit']}) |")
            sim = run_simulate(Path(part["plan_dir"]))
            sim_rows.append(f"| {part['part']} | {bridging:.2f} | {_cell(sim['application'])} | "
                            f"{_verdict(sim['passed'], sim['failed'])} | {_cell(sim['ideal_check']['application'])} | "
                            f"{_verdict(sim['ideal_check']['passed'], sim['ideal_check']['failed'])} |")
            print(plan_rows[-1], file=sys.stderr)
    print("| part | feasible / candidates | joints.csv tracking (mm) | chosen overall | naive overall | "
          "chosen clearance (mm) | joint reserve (rad) | peak speed (% of limit) | max constant speed (mm/s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(plan_rows))
    print()
    print("| part | roll bridging in map (mm, tape's max) | realistic default: e1 / e2 (mm) / normal force N / "
          "tangential N / torque N·m | verdict | ideal model: the same | verdict |")
    print("|---|---|---|---|---|---|")
    print("\n".join(sim_rows))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="tapeplan-tables-")))

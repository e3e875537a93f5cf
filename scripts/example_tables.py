"""Re-measure the per-part tables of docs/accuracy.md: every example tape through map,
startpose and simulate (default cell, default search grid, two workers), printed as markdown.

    python scripts/example_tables.py [OUT_DIR] [--targets] [--tapes STEM,STEM...]

Takes about ten minutes on two cores.  With ``--targets`` every plan is also simulated as the 1 ms
FRI torque overlay and as the joint path on KUKA's joint impedance (simulate ``--target fri`` and
``--target position``), and a third table gives their margins beside the default's.  ``--tapes``
measures only the named tapes (file stems, e.g. ``dome-mixed,dome-straight``) after a change to them.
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


def _margins(sim: dict) -> str:
    """The share of each bound the main run used: e1 / e2 / normal force band / joint torque."""
    m = sim["margins"]["realistic"]
    return f"{m['e1']:.2f} / {m['e2']:.2f} / {m['normal_force_band']:.2f} / {m['joint_torque']:.2f}"


def _force(a: dict) -> str:
    nf = a["normal_force_settled_n"]
    return f"{nf['mean']:.2f} ({nf['min']:.2f}–{nf['max']:.2f})"


def main(out: Path, targets: bool = False, stems: set[str] | None = None) -> None:
    plan_rows, sim_rows, target_rows = [], [], []
    for tape in sorted((ROOT / "tapes").glob("*.yaml")):
        if stems is not None and tape.stem not in stems:
            continue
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
            if targets:
                plan_dir = Path(part["plan_dir"])
                fri = run_simulate(plan_dir, out_dir=plan_dir / "fri", target="fri")
                pos = run_simulate(plan_dir, out_dir=plan_dir / "position", target="position")
                a_pos = pos["application"]
                target_rows.append(
                    f"| {part['part']} | {_margins(sim)} | {_verdict(sim['passed'], sim['failed'])} | "
                    f"{_margins(fri)} | {_cell(fri['application'])} | {_verdict(fri['passed'], fri['failed'])} | "
                    f"{_force(a_pos)} | {a_pos['max_abs_e1_mm']:.2f} / {a_pos['max_abs_e2_mm']:.2f} | "
                    f"{_verdict(pos['passed'], pos['failed'])} |")
                print(target_rows[-1], file=sys.stderr)
    print("| part | feasible / candidates | joints.csv tracking (mm) | chosen overall | naive overall | "
          "chosen clearance (mm) | joint reserve (rad) | peak speed (% of limit) | max constant speed (mm/s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(plan_rows))
    print()
    print("| part | roll bridging in map (mm, tape's max) | realistic default: e1 / e2 (mm) / normal force N / "
          "tangential N / torque N·m | verdict | ideal model: the same | verdict |")
    print("|---|---|---|---|---|---|")
    print("\n".join(sim_rows))
    if targets:
        print()
        print("| part | 125 µs margins e1 / e2 / force band / torque | verdict | fri (1 ms) margins | fri: e1 / e2 (mm) "
              "/ normal force N / tangential N / torque N·m | verdict | position: normal force N | position: e1 / e2 "
              "(mm) | verdict |")
        print("|---|---|---|---|---|---|---|---|---|")
        print("\n".join(target_rows))


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path)
    parser.add_argument("--targets", action="store_true")
    parser.add_argument("--tapes", help="comma-separated tape file stems (default: every tape)")
    args = parser.parse_args()
    main(args.out or Path(tempfile.mkdtemp(prefix="tapeplan-tables-")), args.targets,
         set(args.tapes.split(",")) if args.tapes else None)

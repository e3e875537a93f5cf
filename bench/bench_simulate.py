"""Benchmark of `tapeplan simulate` (run: python bench/bench_simulate.py).

Maps and plans the bundled dome-straight tape (coarse search), then times the closed-loop
simulation of the whole plan at Ts = 125 µs on one core and reports its real-time factor
(simulated time / wall time).  Reference in the same process: a bare Python loop of
pinocchio's dynamics alone (computeAllTerms + ABA + integration) for the same number of
steps.  Also where the time goes: the pinocchio calls of a step (computeAllTerms and the
flange's getFrameJacobian, which is all the loop calls besides the compiled step) and the
compiled step (contact, controller, plant) with its call.

Prints one line per measurement; nothing here is asserted.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    import pinocchio as pin

    from tapeplan.run import run_map, run_simulate, run_startpose
    from tapeplan.startpose import SearchGrid

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_map(ROOT / "tapes" / "dome-straight.yaml", out_dir=tmp)
        run_startpose(tmp / "dome-straight.path.json", out_dir=tmp, grid=SearchGrid(30, 15, 15), workers=1)
        plan = tmp / "dome-straight.plan"
        run_simulate(plan, out_dir=tmp / "warm")  # compiles the kernels once
        t = time.perf_counter()
        s = run_simulate(plan, out_dir=tmp / "sim")
        total = time.perf_counter() - t
        rtf = s["real_time_factor"]
        import json

        doc = json.loads((plan / "plan.json").read_text())
        duration = doc["duration_s"]
        steps = int(round(duration / doc["Ts_s"])) + 1
        print(f"simulate: {duration:.2f} s of process in {duration / rtf:.2f} s of loop = real-time factor "
              f"{rtf:.2f} ({(duration / rtf) / steps * 1e6:.1f} µs a step); whole verb {total:.2f} s")
        # Reference: pinocchio's dynamics alone.
        from tapeplan.robot import load_robot

        robot = load_robot()
        model, data = robot.model, robot.model.createData()
        q, v, tau = np.array(doc["q_start_rad"]), np.zeros(7), np.zeros(7)
        fid = robot.flange_frame
        t = time.perf_counter()
        for _ in range(steps):
            pin.computeAllTerms(model, data, q, v)
            a = pin.aba(model, data, q, v, tau)
            v = v + 125e-6 * a
            q = q + 125e-6 * v
        bare = time.perf_counter() - t
        print(f"bare pinocchio loop (computeAllTerms + ABA + integration): real-time factor {duration / bare:.2f}; "
              f"the full loop takes {(duration / rtf) / bare:.2f}x its time")
        t = time.perf_counter()
        for _ in range(steps):
            pin.computeAllTerms(model, data, q, v)
            pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)
        pin_part = time.perf_counter() - t
        print(f"of a step: pinocchio calls {pin_part / steps * 1e6:.1f} µs, the compiled step with its call "
              f"{((duration / rtf) - pin_part) / steps * 1e6:.1f} µs")


if __name__ == "__main__":
    sys.exit(main())

"""Run every verb on the demo and on every bundled tape and list the sha256 of every file written.

    python scripts/output_digest.py OUT_DIR [--jobs 2]

Writes OUT_DIR/sha256.txt: one line per output file (its path relative to OUT_DIR and its
sha256) and one line per command with its exit code.  Two runs of the same checkout path give
the same listing; run it before and after a change that must not change behaviour and compare
the two listings (`diff`).  Outputs name the meshes by absolute path, so both runs must use the
same checkout path and the same OUT_DIR.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


def tapeplan(*args) -> tuple[str, int]:
    """One verb in a fresh process, as a user runs it; the command line and its exit code."""
    cmd = [sys.executable, "-m", "tapeplan", *map(str, args)]
    # One hash seed for every run: ezdxf orders the DXF's CLASSES by a set of entity types.
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
    return " ".join(map(str, args)), done.returncode


def every_verb(tape: Path, out: Path) -> list[tuple[str, int]]:
    """map (both surfaces, --plot), unroll (--dxf, --svg, both surfaces), startpose, simulate
    (trials, noise, --plot) and view of one tape, into out/NAME/."""
    doc = yaml.safe_load(tape.read_text())
    name, width = doc.get("name", tape.stem), doc["width"]
    d = out / tape.stem
    ran = [tapeplan("map", tape, "--out", d, "--plot"),
           tapeplan("map", tape, "--out", d / "flat", "--surface", "flat", "--plot")]
    manifest = d / f"{name}.path.json"
    obj = (tape.parent / doc["placement"]["object"]).resolve()
    for surface, sub in (("smooth", d), ("flat", d / "flat")):
        ran.append(tapeplan("unroll", sub / f"{name}.path.csv", "--object", obj, "-o", sub / "unrolled.yaml",
                            "--dxf", sub / "unrolled.dxf", "--svg", sub / "unrolled.svg", "--width", width,
                            "--surface", surface))
    ran.append(tapeplan("startpose", manifest, "--workers", "1"))
    ran.append(tapeplan("view", manifest))
    for plan in sorted(d.glob("*.plan")):
        ran.append(tapeplan("simulate", plan, "--plot", "--trials", "2", "--object-offset", "0.5,0.3,0",
                            "--object-tilt", "0.2,0,0.1", "--sensor-noise", "0.05"))
        ran.append(tapeplan("view", plan))
    return ran


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    tapes = sorted((ROOT / "tapes").glob("*.yaml"))
    with ThreadPoolExecutor(a.jobs) as pool:
        runs = [r for rs in pool.map(lambda t: every_verb(t, out), tapes) for r in rs]
    runs.append(tapeplan("demo", "--out", out / "demo", "--workers", "2"))
    lines = [f"exit {code} {cmd.replace(str(out), 'OUT')}" for cmd, code in runs]
    files = sorted(f for f in out.rglob("*") if f.is_file() and f.name != "sha256.txt")
    lines += [f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.relative_to(out).as_posix()}" for f in files]
    (out / "sha256.txt").write_text("\n".join(lines) + "\n")
    print(f"{len(files)} files, {len(runs)} commands: {out / 'sha256.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

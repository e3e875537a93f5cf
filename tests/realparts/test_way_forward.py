"""Issue 14, points 3 and 4: a way forward when no start pose exists, and the mount checks in startpose.

A fan-like part — a long thin blade, a CAD-style box of 12 triangles, 300 × 40 × 4 mm — with a
200 mm tape along it, held at its root but turned on its side (placement.mount rpy [90, 0, 0]:
the tape side faces the sensor's −y, 90° from +z): no candidate is feasible as mounted, and the
part turned on its mount about the flange axis (every 30°) does not help either, since that turn
is one of A7 and A7 is not what stops it.  Exit 3, one error line with the causes ranked by count
and the closest of each, what would change them — the tilt tried: the mount that faces the tape
along the flange axis plans — and the same in the ``rejections`` of --json.

References: the ranking is checked against the plan-free count of the reasons in the JSON; the
turned mount against the setup's own composition sensor · R_z(δ) · M; the far mount's distance
in closed form (the box's bounds).
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from planning import GRID
from tapeplan.cli import main
from tapeplan.robot.cell import pose_from_mm_deg
from tapeplan.robot.mounting import mount_text, turned_mount
from tapeplan.formats.rejections import ACTIONS, rejection_message
from tapeplan.robot.cell import mount_of
from tapeplan.robot.rejections import MountRotation, RejectionCause


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def mapped(where: Path, extents, shift, start, mount=None, length=200.0) -> Path:
    """A box part (12 triangles) with a straight tape along x on its top, mapped: NAME.path.json."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(shift)
    box.export(where / "part.stl")
    doc = {"name": "t", "width": 20, "path": {"segments": [{"line": length}]},
           "placement": {"object": "part.stl", "start": list(start), "direction": [1, 0, 0]}}
    if mount is not None:
        doc["placement"]["mount"] = mount
    (where / "t.yaml").write_text(yaml.safe_dump(doc))
    assert main(["map", str(where / "t.yaml"), "--surface", "flat", "--out", str(where)]) == 0
    return where / "t.path.json"


@pytest.fixture(scope="module")
def blade_sideways(tmp_path_factory):
    where = tmp_path_factory.mktemp("blade")
    # the root end (x = −150) on the sensor, the blade on its side: R_x(90°) turns the tape
    # normal +z of the part to −y of the mount frame, 90° from +z (no mount warning)
    manifest = mapped(where, (300.0, 40.0, 4.0), (0.0, 0.0, 0.0), (-100.0, 0.0, 2.0),
                      mount={"xyz": [150, 2, 0], "rpy": [90, 0, 0]})
    return manifest


def test_the_blade_mounted_sideways_gets_exit_3_with_the_ranked_causes(blade_sideways, capsys):
    code, out, err = run(capsys, "startpose", blade_sideways, "--json", *GRID)
    assert code == 3
    errors = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in err
    line = errors[0]
    assert "no feasible start pose among" in line and "as mounted" in line
    s = json.loads(out)  # one JSON object on stdout, even for exit 3
    assert s["failed"] is True and s["exit_code"] == 3 and s["parts"] == [] and s["error"] in line
    rej = s["rejections"]
    causes = rej["causes"]
    # ranked by count, most first; the counts add up to every candidate (none feasible)
    counts = [c["count"] for c in causes]
    assert counts == sorted(counts, reverse=True) and sum(counts) == rej["candidates"]
    # each shown in the line with its count and its closest candidate's amount
    first = causes[0]
    assert line.split(" as mounted — ")[1].startswith(f"{first['count']}× {first['cause']}")
    for c in causes:
        assert c["what_would_change_it"] and all(a in ACTIONS.values() for a in c["what_would_change_it"])
        if c["unit"] == "rad":  # a joint past limit − margin: a positive amount, in the line to 1 mrad
            assert c["closest"] > 0
            if causes.index(c) < 5:
                assert f"{c['count']}× {c['cause']} (closest {c['closest']:.3f} rad past limit − margin" in line
        assert 0.0 <= c["furthest_progress"] <= 1.0
    # the turn on the mount was tried before giving up, and said
    turned = rej["mount_rotation"]
    assert turned["step_deg"] == 30.0 and turned["planned_angle_deg"] is None
    assert turned["feasible_by_angle_deg"] == {} and "turning the part on its mount every 30° found none" in line
    # and what would change them, without the turn already tried
    assert "what would change them: " in line and ACTIONS["turn"] not in rej["advice"]
    assert rej["advice"] and all(a in line for a in rej["advice"])
    # the tilt, tried: the mount that faces the start normal (+z of the part) along the flange
    # axis, the underside centred on the sensor — rpy 0 and xyz (0, 0, 2) for the box centred at
    # the origin, 4 mm thick — plans
    tilted = rej["tilted_mount"]
    assert tilted["placement_mount"] == {"xyz": [0.0, 0.0, 2.0], "rpy": [0.0, 0.0, 0.0]}
    assert tilted["start_normal_angle_deg"] == pytest.approx(90.0, abs=1e-6)
    assert tilted["plans"] is True and tilted["feasible"] > 0
    assert (f"with placement's mount: {{xyz: [0.0, 0.0, 2.0], rpy: [0.0, 0.0, 0.0]}} it faces along the axis and "
            f"gives a plan ({tilted['feasible']} feasible poses)") in line
    assert not (blade_sideways.parent / "t.plan").exists()  # nothing written


def test_with_the_turn_given_the_same_line_and_rejections_for_one_and_two_workers(blade_sideways, capsys):
    outs = []
    for workers in ("1", "2"):  # --mount-angle-step given: no second search with the part turned
        code, out, err = run(capsys, "startpose", blade_sideways, "--workers", workers, "--json", *GRID,
                             "--mount-angle-step", "180")
        assert code == 3
        lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        outs.append((json.loads(out)["rejections"], lines))
    assert outs[0] == outs[1]
    rej, (line,) = outs[0]
    assert rej["mount_rotation"] is None and "turning the part on its mount" not in line
    assert "what would change them: " in line and rej["tilted_mount"]["plans"] is True


def test_a_turn_that_plans_is_named_with_its_option_and_mount():
    cause = RejectionCause(kind="A7 outside its limits minus the margin", count=12, measure="past limit − margin",
                           closest=0.05, unit="rad", closest_candidate=3, furthest_progress=0.0, hint=("turn", "roll"))
    xyz, rpy = turned_mount([150, 2, 0], [90, 0, 0], 90.0)
    rot = MountRotation(step_deg=30.0, feasible_by_angle={90.0: 37, 270.0: 5}, planned_angle_deg=90.0,
                        mount=mount_of(xyz, rpy), causes=())
    msg = rejection_message(12, (cause,), rot)
    assert msg.startswith("no pose as mounted; turning the part by 90° on its mount about the flange axis gives a plan")
    assert "(42 feasible poses with the part turned: 90° (37), 270° (5))" in msg
    assert f"--mount-angle-step 90 or placement.mount {mount_text(xyz, rpy)} (as mounted" in msg
    assert "12× A7 outside its limits minus the margin (closest 0.050 rad past limit − margin)" in msg
    # a turn of 150° is on the grid of --mount-angle-step 30 (gcd with 360), not of 150
    rot150 = MountRotation(30.0, {150.0: 1}, 150.0, mount_of([0, 0, 0], [0, 0, 150]), ())
    assert "--mount-angle-step 30 " in rejection_message(1, (cause,), rot150)


@pytest.mark.parametrize("angle", [30.0, 90.0, 150.0, 270.0])
def test_the_turned_mount_is_the_search_s_mount_angle(angle):
    """placement.mount M' = R_z(δ)·M places the part as the mount angle δ does (sensor · R_z(δ) · M)."""
    xyz, rpy = [150.0, 2.0, -7.0], [90.0, 10.0, -20.0]
    Rz = pose_from_mm_deg([0, 0, 0], [0, 0, angle])
    M = pose_from_mm_deg(xyz, rpy)
    turned = pose_from_mm_deg(*turned_mount(xyz, rpy, angle))
    assert np.abs(turned - Rz @ M).max() < 1e-12


# -- point 4: startpose repeats map's mount checks ------------------------------------------------

def test_a_part_256_mm_from_its_origin_gets_the_far_mount_warning_in_startpose(tmp_path, capsys):
    # a 200 × 100 × 10 mm plate whose underside lies 256 mm above the mesh origin (the mount point)
    manifest = mapped(tmp_path, (200.0, 100.0, 10.0), (0.0, 0.0, 261.0), (-50.0, 0.0, 266.0), length=100.0)
    capsys.readouterr()  # map's own lines (and its warning)
    code, out, err = run(capsys, "startpose", manifest, "--json", *GRID)
    assert code == 0  # it plans (a warning, not a refusal), and says so once
    s = json.loads(out)
    lines = [ln[len("warning: "):] for ln in err.splitlines() if ln.startswith("warning: the mount point")]
    assert len(lines) == 1 and s["warnings"] == lines
    outside = float(re.search(r"is (\d+) mm outside the part", lines[0]).group(1))
    assert outside == 256.0  # the origin to the plate's box: its underside at z = 256 mm
    assert "mount: {xyz: [0.0, 0.0, -256.0], rpy: [0.0, 0.0, 0.0]}" in lines[0]
    plan = json.loads((tmp_path / "t.plan" / "plan.json").read_text())
    assert plan["warnings"] == lines
    # run again: up to date, and the warning still said (from plan.json)
    code, out, err = run(capsys, "startpose", manifest, "--json", *GRID)
    assert code == 0 and json.loads(out)["skipped"] and f"warning: {lines[0]}" in err

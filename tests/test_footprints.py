"""Footprints of tapes on one part: overlap areas and crossings against closed forms (plane,
cylinder development), and the edges a later tape's roll runs over."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tapeplan.path.footprints import (ROLL_CONTACT_TOLERANCE_MM, Footprint, RollPass, footprint, footprint_overlaps, inside_footprint,
                                      roll_over_edges)


def _straight(name, start, heading_rad, length_mm, width_mm, lines_per_side=1, roll_offset_mm=0.0):
    """A straight tape on the plane z = 0 with rows every mm and its roll pass (frame e1 along it)."""
    s = np.linspace(0.0, length_mm, int(round(length_mm)) + 1)
    d = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    b = np.array([-d[1], d[0], 0.0])
    c = np.asarray(start, float) + s[:, None] * d
    h = 0.5 * width_mm
    inner = {sg * h * k / lines_per_side: c + sg * h * k / lines_per_side * b
             for k in range(1, lines_per_side) for sg in (1.0, -1.0)}
    frame = np.tile(np.stack((d, b, [0.0, 0.0, 1.0])), (len(s), 1, 1))
    rp = RollPass(s_mm=s, points=c, frame=frame, roll_offset_mm=np.full(len(s), roll_offset_mm))
    return footprint(name, width_mm, s, c, c + h * b, c - h * b, (rp,), inner)


def _on_cylinder(name, radius, start_uz, heading_rad, length_mm, width_mm, lines_per_side=4):
    """A tape along a straight line of the cylinder's development (u = R·angle, z), so a geodesic:
    a helix (or a ring at heading 0); its lateral lines are the development's parallels, exact."""
    s = np.linspace(0.0, length_mm, int(round(length_mm)) + 1)
    d = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    b = np.array([-d[1], d[0]])
    uz = np.asarray(start_uz, float) + s[:, None] * d

    def wrap(p):
        return np.column_stack((radius * np.cos(p[:, 0] / radius), radius * np.sin(p[:, 0] / radius), p[:, 1]))

    h = 0.5 * width_mm
    inner = {sg * h * k / lines_per_side: wrap(uz + sg * h * k / lines_per_side * b)
             for k in range(1, lines_per_side) for sg in (1.0, -1.0)}
    return footprint(name, width_mm, s, wrap(uz), wrap(uz + h * b), wrap(uz - h * b), (), inner)


@pytest.mark.parametrize("theta_deg", [90.0, 60.0, 35.0])
def test_two_straight_tapes_crossing_on_a_plane(theta_deg):
    th = math.radians(theta_deg)
    a = _straight("a", [-60.0, 0.0, 0.0], 0.0, 120.0, 20.0)
    b = _straight("b", -50.0 * np.array([math.cos(th), math.sin(th), 0.0]) + [3.0, 0.0, 0.0], th, 100.0, 12.0)
    (o,) = footprint_overlaps([a, b])
    assert o.kind == "crossing"
    assert o.area_mm2 == pytest.approx(20.0 * 12.0 / math.sin(th), rel=1e-9)
    # the parallelogram's centre is where the centre lines cross, (3, 0, 0)
    np.testing.assert_allclose(o.centroid_mm, [3.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(o.crossing_mm, [3.0, 0.0, 0.0], atol=1e-9)
    assert o.crossing_angle_rad == pytest.approx(th, abs=1e-9)
    # on a: x from 3 − (6/sin θ + 10/tan θ) to 3 + …, i.e. s = 63 ± that
    half_a = 6.0 / math.sin(th) + 10.0 / math.tan(th)
    half_b = 10.0 / math.sin(th) + 6.0 / math.tan(th)
    np.testing.assert_allclose(o.first_range_mm, [63.0 - half_a, 63.0 + half_a], atol=1e-9)
    np.testing.assert_allclose(o.second_range_mm, [50.0 - half_b, 50.0 + half_b], atol=1e-9)


def test_parallel_tapes_overlapping_by_d_on_a_plane():
    d = 3.5
    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    b = _straight("b", [30.0, 20.0 - d, 0.0], 0.0, 50.0, 20.0, lines_per_side=3)
    (o,) = footprint_overlaps([a, b])
    assert o.kind == "side" and o.crossing_mm is None
    assert o.area_mm2 == pytest.approx(d * 50.0, rel=1e-9)
    np.testing.assert_allclose(o.first_range_mm, [30.0, 80.0], atol=1e-9)
    np.testing.assert_allclose(o.second_range_mm, [0.0, 50.0], atol=1e-9)
    np.testing.assert_allclose(o.centroid_mm, [55.0, 10.0 - 0.5 * d, 0.0], atol=1e-9)


def test_disjoint_tapes_and_tapes_that_only_touch_do_not_overlap():
    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    apart = _straight("b", [0.0, 25.0, 0.0], 0.0, 100.0, 20.0)
    touching = _straight("c", [0.0, 20.0, 0.0], 0.0, 100.0, 20.0)
    across_beyond_the_end = _straight("d", [110.0, -50.0, 0.0], 0.5 * math.pi, 100.0, 20.0)
    assert footprint_overlaps([a, apart, across_beyond_the_end]) == []
    assert footprint_overlaps([a, touching]) == []
    # the same strip on the other side of a 2 mm wall (normal reversed) is not an overlap
    below = a.lines.copy()
    below[..., 2] -= 2.0
    under = Footprint("u", 20.0, a.s_mm, a.offsets_mm, np.ascontiguousarray(below[:, ::-1]), ())
    assert footprint_overlaps([a, under]) == []


def test_a_helix_crossing_a_ring_on_a_cylinder():
    """On the development the helix (angle α to the ring) crosses the ring as two straight strips:
    the area is w1·w2 / sin α, whatever the cylinder's radius."""
    radius, alpha = 30.0, math.radians(50.0)
    ring = _on_cylinder("ring", radius, [-60.0, 0.0], 0.0, 120.0, 20.0)
    helix = _on_cylinder("helix", radius, [-45.0 * math.cos(alpha), -45.0 * math.sin(alpha)], alpha, 90.0, 15.0)
    (o,) = footprint_overlaps([ring, helix])
    assert o.kind == "crossing"
    # chords of 2.5 mm on 30 mm: the strip's triangles err by ~ (2.5/30)²/24 = 3e-4 of their area
    assert o.area_mm2 == pytest.approx(20.0 * 15.0 / math.sin(alpha), rel=1e-3)
    np.testing.assert_allclose(o.crossing_mm, [radius, 0.0, 0.0], atol=1e-6)
    assert o.crossing_angle_rad == pytest.approx(alpha, abs=1e-3)
    np.testing.assert_allclose(np.mean(o.first_range_mm), 60.0, atol=1e-6)
    np.testing.assert_allclose(np.mean(o.second_range_mm), 45.0, atol=1e-6)


def test_a_helix_going_round_twice_crosses_an_axial_tape_in_two_regions():
    radius = 20.0
    circumference = 2 * math.pi * radius
    pitch = 60.0  # mm per turn: the helix crosses u = 0 at z = 0 and once round later at z = 60
    axial = _on_cylinder("axial", radius, [0.0, -20.0], 0.5 * math.pi, 100.0, 10.0)
    alpha = math.atan2(pitch, circumference)
    turn = math.hypot(circumference, pitch)
    helix = _on_cylinder("h", radius, [-0.3 * circumference, -0.3 * pitch], alpha, 1.6 * turn, 12.0)
    found = footprint_overlaps([axial, helix])
    assert [o.kind for o in found] == ["crossing", "crossing"]
    for o in found:
        assert o.area_mm2 == pytest.approx(120.0 / math.cos(alpha), rel=2e-3)
    np.testing.assert_allclose(sorted(o.crossing_mm[2] for o in found), [0.0, pitch], atol=1e-3)
    np.testing.assert_allclose(sorted(np.mean(o.second_range_mm) for o in found), [0.3 * turn, 1.3 * turn],
                               atol=1e-3)


def test_the_roll_runs_over_the_edges_of_an_earlier_tape_on_a_plane():
    """A 60 mm roll centred on a 20 mm tape covers 20 mm either side of it."""
    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    # beside a: centred at y = 17 (covers 7 … 27, the roll −13 … 47): a's left edge (y = 10) lies
    # under the tape, its right edge (y = −10) is pressed bare; both over x = 30 … 90
    c = _straight("c", [30.0, 17.0, 0.0], 0.0, 60.0, 20.0)
    found = {(r.tape, r.over, r.edge): r for r in roll_over_edges([a, c], ["a", "c"], 60.0, 19.0)}
    assert set(found) == {("c", "a", "left"), ("c", "a", "right")}
    for edge, bare in (("left", 0.0), ("right", 60.0)):
        r = found[("c", "a", edge)]
        assert r.length_mm == pytest.approx(60.0, abs=1e-9)
        assert r.bare_length_mm == pytest.approx(bare, abs=1e-9)
        np.testing.assert_allclose(r.over_range_mm, [30.0, 90.0], atol=0.25)
        np.testing.assert_allclose(r.tape_range_mm, [0.0, 60.0], atol=0.25)
    # the order matters: a goes on first, so its roll runs over nothing
    assert all(r.tape == "c" for r in roll_over_edges([a, c], ["a", "c"], 60.0, 19.0))
    assert {r.tape for r in roll_over_edges([a, c], ["c", "a"], 60.0, 19.0)} == {"a"}
    # a roll only as long as the tape is wide runs over nothing beside it: only a's left edge,
    # which c covers
    (r,) = roll_over_edges([a, c], ["a", "c"], 20.0, 19.0)
    assert (r.edge, r.bare_length_mm) == ("left", 0.0) and r.length_mm == pytest.approx(60.0, abs=1e-9)


def test_the_roll_of_a_crossing_tape_runs_over_both_edges_beside_it():
    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    b = _straight("b", [50.0, -40.0, 0.0], 0.5 * math.pi, 80.0, 20.0)
    found = {r.edge: r for r in roll_over_edges([a, b], ["a", "b"], 60.0, 19.0)}
    assert set(found) == {"left", "right"}
    for edge, s_b in (("left", 50.0), ("right", 30.0)):
        r = found[edge]
        # the roll covers x = 20 … 80; the tape b itself x = 40 … 60
        assert r.length_mm == pytest.approx(60.0, abs=1e-9)
        assert r.bare_length_mm == pytest.approx(40.0, abs=1e-9)
        np.testing.assert_allclose(r.tape_range_mm, [s_b, s_b], atol=1e-9)
    # off-centre roll (ξ2 = +10 mm: the middle 10 mm to the left of b, towards −x): x = 10 … 70
    shifted = _straight("b", [50.0, -40.0, 0.0], 0.5 * math.pi, 80.0, 20.0, roll_offset_mm=10.0)
    r = next(r for r in roll_over_edges([a, shifted], ["a", "b"], 60.0, 19.0) if r.edge == "left")
    np.testing.assert_allclose(r.over_range_mm, [10.0, 70.0], atol=0.25)


def test_the_roll_presses_only_where_the_part_is_within_its_reach():
    """On a cylinder curving away across the roll, the roll (R = 19) touches the surface only
    within ±√(2 R_c tol) of the contact line (tol: the contact tolerance): edges farther out are
    not run over."""
    radius = 30.0
    ring = _on_cylinder("ring", radius, [-50.0, 0.0], 0.0, 100.0, 10.0)  # across the axis
    axial = _on_cylinder("axial", radius, [0.0, -40.0], 0.5 * math.pi, 80.0, 10.0)
    s = axial.s_mm
    pts = axial.centre
    e1 = np.tile([0.0, 0.0, 1.0], (len(s), 1))
    e3 = pts * [1.0, 1.0, 0.0] / radius
    frame = np.stack((e1, np.cross(e3, e1), e3), axis=1)
    axial = Footprint("axial", 10.0, s, axial.offsets_mm, axial.lines,
                      (RollPass(s_mm=s, points=pts, frame=frame, roll_offset_mm=np.zeros(len(s))),))
    # the roll along the circumference: the surface falls away by R_c(1 − cos(y/R_c)) from the
    # contact line; within 0.5 mm for |y| ≤ 5.47 mm — beyond the tape's 5 mm
    found = roll_over_edges([ring, axial], ["ring", "axial"], 60.0, 19.0, contact_tolerance_mm=0.5)
    reach = radius * math.acos(1 - 0.5 / radius)  # arc length on the part
    for r in found:
        assert r.length_mm == pytest.approx(2 * reach, abs=0.6)
    assert {r.edge for r in found} == {"left", "right"}


def test_inside_footprint():
    a = _straight("a", [0.0, 0.0, 0.0], 0.3, 50.0, 10.0)
    d = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    b = np.array([-d[1], d[0], 0.0])
    pts = np.array([10 * d + 4.9 * b, 10 * d + 5.1 * b, 49.9 * d, 50.1 * d, 20 * d + [0, 0, 1.0],
                    20 * d + [0, 0, 3.0]])
    assert inside_footprint(a, pts).tolist() == [True, False, True, False, True, False]


# -- tapes mapped on a part -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mapped_on_a_coarse_cylinder():
    """A ring and an axial tape (20 mm) mapped on a 24-facet prism of radius 40 (CAD-like: every
    facet two triangles 10.5 mm wide), crossing at right angles, as ``map`` maps them."""
    from shapes import prism_cylinder

    from tapeplan.formats.cell_file import load_cell
    from tapeplan.geometry.mapping import find_start, map_path
    from tapeplan.geometry.planar import planar_path_from_pieces
    from tapeplan.geometry.surface_models import surface_model
    from tapeplan.path.roll_reach import bridging_limit_mm, crease_rule
    from tapeplan.path.stage import controller_stage
    from tapeplan.robot.cell import NORMAL_FORCE_TOLERANCE

    mesh = prism_cylinder(radius=40.0, sections=24, height=200.0, rings=3)
    model = surface_model(mesh, None)
    cell = load_cell()
    a0 = -1.2
    tapes = {"ring": ([40 * math.cos(a0), 40 * math.sin(a0), 100.0], [-math.sin(a0), math.cos(a0), 0.0], 100.0),
             "axial": ([40.0, 0.0, 60.0], [0.0, 0.0, 1.0], 80.0)}
    stages = {}
    for name, (start_mm, direction, length) in tapes.items():
        planar = planar_path_from_pieces([length], [0.0], [0.0])
        start = find_start(mesh, np.array(start_mm), np.array(direction), 5.0, where=name)
        mp = map_path(model, planar, start, step_mm=4.0, crease=crease_rule(cell.roll, cell.process.normal_force_n))
        stages[name] = controller_stage(model, planar, start, mp, 20.0, 0.005, cell.roll,
                                        bridging_limit_mm(cell, NORMAL_FORCE_TOLERANCE), math.radians(30))
    return model, cell, stages


def test_mapped_tapes_crossing_on_a_coarse_cylinder(mapped_on_a_coarse_cylinder):
    from tapeplan.path.footprints import frame_rows, frames_footprint, stage_footprint

    model, cell, stages = mapped_on_a_coarse_cylinder
    # the axial tape first: its strip's lateral lines run round the cylinder, where the edges-only
    # strip's chords (10 mm on 40 mm) lose (10/40)²/24 = 0.26 % of the area
    fps = {name: stage_footprint(name, 20.0, stage) for name, stage in stages.items()}
    (o,) = footprint_overlaps([fps["axial"], fps["ring"]])
    assert o.kind == "crossing" and o.crossing_angle_rad == pytest.approx(0.5 * math.pi, abs=2e-3)
    assert o.area_mm2 == pytest.approx(400.0, rel=5e-4)
    (coarse,) = footprint_overlaps([stage_footprint("axial", 20.0, stages["axial"], lines_per_side=1), fps["ring"]])
    assert coarse.area_mm2 == pytest.approx(400.0 * (1 - (10 / 40) ** 2 / 24), rel=5e-4)
    # the axial tape's centre line crosses the ring at its s = 40, the ring's at 40 · 1.2 = 48 mm
    assert np.mean(o.first_range_mm) == pytest.approx(40.0, abs=0.1)
    assert np.mean(o.second_range_mm) == pytest.approx(48.0, abs=0.2)
    assert np.linalg.norm(np.array(o.crossing_mm)[:2]) == pytest.approx(40.0, abs=0.05)
    # the roll (60 mm) of the axial tape over the ring's edges: pressed only where the part (the
    # smooth model: the circle of radius 40 to within 0.01 mm) lies within the contact tolerance
    # of the roll, 2 R acos(1 − tol/R) = 12.65 mm round it, all under the axial tape (20 mm)
    found = roll_over_edges(fps.values(), ["ring", "axial"], cell.roll.length_mm, cell.roll.radius_mm)
    assert {r.edge for r in found} == {"left", "right"}
    for r in found:
        assert r.length_mm == pytest.approx(2 * 40.0 * math.acos(1 - ROLL_CONTACT_TOLERANCE_MM / 40.0), abs=0.6)
        assert r.bare_length_mm == 0.0
    # rebuilt from the frames (as frames.csv holds them) with the edges traced again: the same strip
    ring = stages["ring"]
    again = frames_footprint("ring", 20.0, model, frame_rows(ring.rows))
    np.testing.assert_allclose(again.lines, fps["ring"].lines, atol=1e-9)


def test_parabolic_lateral_lines_follow_a_cylinder_across_the_tape():
    """An axial tape on a cylinder: its lateral lines are circle arcs; the parabola through the
    edges and the centre stays on the part within 0.02 mm (the edges' chord sags (w/2)²/(2R) =
    1.67 mm below it)."""
    from tapeplan.path.footprints import parabolic_lines

    radius = 30.0
    exact = _on_cylinder("axial", radius, [0.0, 0.0], 0.5 * math.pi, 20.0, 20.0, lines_per_side=4)
    lines = parabolic_lines(exact.centre, exact.left, exact.right, 10.0, 4)
    assert sorted(lines) == [-7.5, -5.0, -2.5, 2.5, 5.0, 7.5]
    for t, pts in lines.items():
        j = int(np.flatnonzero(exact.offsets_mm == t)[0])
        assert np.abs(np.linalg.norm(pts[:, :2], axis=1) - radius).max() < 0.02
        # along the part the parabola's parameter is not the arc length: 0.07 mm off at t = ±5 mm
        assert np.abs(pts - exact.lines[:, j]).max() < 0.1


def test_footprint_from_frames_csv_and_the_json_entries(mapped_on_a_coarse_cylinder, tmp_path):
    """What a part program writes and reads: frames.csv back into rows (the footprint rebuilt from
    them matches the mapped one to the file's 1e-9 mm), and the entries of program.json."""
    import json

    from tapeplan.formats.files import to_jsonable, write_csv
    from tapeplan.formats.overlaps import (overlap_entry, overlap_text, read_frame_rows, roll_over_entry,
                                           roll_over_warning)
    from tapeplan.formats.path_document import FRAMES_CSV_COMMENT, frames_csv_columns
    from tapeplan.path.footprints import frame_rows, frames_footprint, stage_footprint

    model, cell, stages = mapped_on_a_coarse_cylinder
    rows = stages["axial"].rows
    write_csv(tmp_path / "axial.frames.csv", frames_csv_columns(rows), FRAMES_CSV_COMMENT)
    back = read_frame_rows(tmp_path / "axial.frames.csv")
    ref = frame_rows(rows)
    for field in ("s_mm", "points", "frame", "phi", "lateral"):
        np.testing.assert_allclose(getattr(back, field), getattr(ref, field), atol=2e-9)
    fp = frames_footprint("axial", 20.0, model, back)
    np.testing.assert_allclose(fp.lines, stage_footprint("axial", 20.0, stages["axial"]).lines, atol=1e-6)

    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    c = _straight("c", [30.0, 17.0, 0.0], 0.0, 60.0, 20.0)
    (o,) = footprint_overlaps([a, c])
    entry = json.loads(json.dumps(to_jsonable(overlap_entry(o))))
    assert entry["tapes"] == ["a", "c"] and entry["kind"] == "side" and entry["area_mm2"] == pytest.approx(180.0)
    assert entry["ranges_mm"] == [pytest.approx([30.0, 90.0]), pytest.approx([0.0, 60.0])]
    assert overlap_text(o) == "a × c: side by side, 180 mm² (a 30–90 mm, c 0–60 mm)"
    runs = {r.edge: r for r in roll_over_edges([a, c], ["a", "c"], 60.0, 19.0)}
    assert roll_over_warning(runs["left"]) is None  # under c
    assert roll_over_warning(runs["right"]).startswith("the roll of c runs over the right edge of a beside the "
                                                       "tape for 60.0 mm (at p = 0–60 mm of c, 30–90 mm of a)")
    # a roll square to the earlier tape meets its edge at one p of the later one: said as one p
    square = dataclasses.replace(runs["right"], tape_range_mm=(25.2, 24.9))
    assert "(at p = 25 mm of c, 30–90 mm of a)" in roll_over_warning(square)
    assert json.loads(json.dumps(to_jsonable(roll_over_entry(runs["right"]))))["bare_length_mm"] == pytest.approx(60.0)
    # with c after a by the program's after, no order avoids it: the advice says so and what else can
    assert "apply c first" in roll_over_warning(runs["right"])
    fixed = roll_over_warning(runs["right"], order_fixed=True)
    assert "apply c first" not in fixed and "no order avoids it (c goes on after a" in fixed


def test_an_edge_off_the_part_leaves_out_its_side_of_the_strip():
    """Where map could not trace an edge (NaN: it left the part) the strip between it and the centre
    line is unknown and left out, the other half kept."""
    a = _straight("a", [0.0, 0.0, 0.0], 0.0, 100.0, 20.0)
    lines = a.lines.copy()
    lines[45:56, -1] = np.nan  # the left edge over x = 45 … 55
    holed = Footprint("a", 20.0, a.s_mm, a.offsets_mm, lines, a.roll_passes)
    b = _straight("b", [50.0, -30.0, 0.0], 0.5 * math.pi, 60.0, 10.0)
    (o,) = footprint_overlaps([holed, b])
    assert o.area_mm2 == pytest.approx(100.0, rel=1e-9)  # y = −10 … 0 of the 10 × 20 crossing
    # b's roll over a's edges skips the unknown stretch of the left edge
    runs = {r.edge: r for r in roll_over_edges([holed, b], ["a", "b"], 60.0, 19.0)}
    assert runs["right"].length_mm == pytest.approx(60.0, abs=1e-9)
    assert sum(r.length_mm for r in roll_over_edges([holed, b], ["a", "b"], 60.0, 19.0) if r.edge == "left") \
        == pytest.approx(60.0 - 12.0, abs=1e-9)  # segments touching a NaN point: x = 44 … 56

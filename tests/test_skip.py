"""Issue 6: a verb skips work whose inputs (by sha256) are unchanged, unless --force."""

import json
import shutil

import pytest

from tapeplan.cli import main

from planning import GRID


def _run(capsys, *args):
    code = main([str(a) for a in args] + ["--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip() else None), err


def _stamps(directory):
    """Modification times (ns) of every file below ``directory``."""
    return {p.relative_to(directory).as_posix(): p.stat().st_mtime_ns for p in sorted(directory.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def work(short_helix_planned):
    """A 60 mm geodesic on the bundled cylinder, mapped, planned (coarse grid) and simulated
    (tests/conftest.py): this module's copy."""
    return short_helix_planned


def test_unchanged_inputs_are_not_redone(work, capsys):
    before = _stamps(work)
    for args in (["map", work / "h.yaml", "--out", work],
                 ["startpose", work / "h.path.json", "--workers", "2", *GRID],
                 ["simulate", work / "h.plan", "--ideal"]):
        code, summary, _ = _run(capsys, *args)
        assert code == 0 and summary["skipped"] is True, args[0]
    assert _stamps(work) == before
    # The skipped summaries carry the results of the run that made the files.
    _, summary, _ = _run(capsys, "simulate", work / "h.plan", "--ideal")
    assert summary["passed"] and summary["application"]["normal_force_n"]["mean"] > 0


def test_force_redoes_the_work_and_gives_the_same_files(work, capsys):
    plan_json = (work / "h.plan" / "plan.json").read_bytes()
    # one worker, as the build: that the workers do not change the plan is
    # robustness/test_determinism's (and test_workers')
    code, summary, _ = _run(capsys, "startpose", work / "h.path.json", "--workers", "1", "--force", *GRID)
    assert code == 0 and summary["skipped"] is False
    assert (work / "h.plan" / "plan.json").read_bytes() == plan_json


@pytest.mark.parametrize("change", ["tape", "option", "missing output"])
def test_a_changed_input_or_a_missing_output_is_redone(work, tmp_path, capsys, change):
    d = tmp_path / "w"
    shutil.copytree(work, d)
    args = ["map", d / "h.yaml", "--out", d]
    if change == "tape":  # the same tape, but the file's bytes differ
        (d / "h.yaml").write_text((d / "h.yaml").read_text() + "# edited\n")
    elif change == "option":
        args += ["--step", "2"]
    else:
        (d / "h.frames.csv").unlink()
    code, summary, _ = _run(capsys, *args)
    assert code == 0 and summary["skipped"] is False and (d / "h.frames.csv").is_file()
    # The new manifest changes the path manifest's sha256, so the plan is redone too.
    code, summary, _ = _run(capsys, "startpose", d / "h.path.json", "--workers", "1", *GRID)
    assert code == 0 and summary["skipped"] is False


def test_a_changed_plan_is_simulated_again(work, tmp_path, capsys):
    d = tmp_path / "h.plan"
    shutil.copytree(work / "h.plan", d)
    code, summary, _ = _run(capsys, "simulate", d, "--ideal")
    assert summary["skipped"] is True
    code, summary, _ = _run(capsys, "simulate", d, "--ideal", "--object-offset", "0.5,0,0")
    assert code == 0 and summary["skipped"] is False


def test_the_verb_functions_give_the_files_the_cli_wrote(short_helix_built, tmp_path):
    """A program calls the verbs' work as functions over records (the part read and its surface
    model built once, the mapped tape's manifest passed on in memory): the same files as the CLI
    (the shared build itself, read-only: its manifest names its own cyl.stl)."""
    from tapeplan.formats.cell_file import load_cell
    from tapeplan.formats.path_document import path_record
    from tapeplan.formats.plan_document import read_plan, read_trajectory
    from tapeplan.formats.stamp import document_sha256, file_sha256
    from tapeplan.formats.tape import load_tape
    from tapeplan.robot.search import SearchGrid
    from tapeplan.verbs.map import MapOptions, load_part, map_digest, map_tape, part_model, write_mapped
    from tapeplan.verbs.simulate import SimulateOptions, check_plans, simulate_digest, write_simulated
    from tapeplan.verbs.startpose import StartposeOptions, plan_digest, plan_starts, write_plans

    work = short_helix_built
    tape, cell, options = load_tape(work / "h.yaml"), load_cell(), MapOptions()
    mesh = load_part(tape.placement.object_path, options)
    mapped = map_tape(tape, mesh, part_model(mesh, options), cell, options)
    assert mapped.document["inputs_sha256"] == map_digest(tape, file_sha256(work / "cyl.stl"), cell, options)
    out = tmp_path / "out"
    written = write_mapped(out, mapped, mesh)
    assert sorted(f.name for f in written) == ["h.frames.csv", "h.path.csv", "h.path.json"]
    for f in written:
        assert f.read_bytes() == (work / f.name).read_bytes(), f.name

    assert document_sha256(mapped.document) == file_sha256(out / "h.path.json")
    path = path_record(mapped.document, work / "h.path.json", document_sha256(mapped.document))
    grid = SearchGrid(*(float(v) for v in GRID[1::2]))
    start_options = StartposeOptions(grid=grid, workers=1)
    plans = plan_starts(path, mesh, cell, start_options)
    assert [p.label for p in plans.parts] == ["h"]
    assert plans.parts[0].document["inputs_sha256"] == plan_digest(path, cell, start_options, "h")
    (plan_dir,) = write_plans(out, plans)
    for name in ("plan.json", "trajectory.csv", "joints.csv", "approach.csv"):
        assert (plan_dir / name).read_bytes() == (work / "h.plan" / name).read_bytes(), name

    plan = read_plan(work / "h.plan")
    sim_options = SimulateOptions(ideal=True)
    sim = check_plans(plan, read_trajectory(work / "h.plan" / "trajectory.csv", plan.Ts_s), mesh, sim_options)
    assert sim.document["inputs_sha256"] == simulate_digest(plan, sim_options)
    written = write_simulated(tmp_path / "sim", sim, plan.cell.process.normal_force_n)
    for f in written:
        assert f.read_bytes() == (work / "h.plan" / f.name).read_bytes(), f.name


@pytest.mark.parametrize("options, message", [
    (dict(step_mm=0), "--step must be a positive number of mm"),
    (dict(max_phi_deg=90), "--max-phi must be between 0 and 90 degrees"),
    (dict(max_crease_deg=0), "--max-crease must be more than 0"),
    (dict(step_tolerance_mm=float("nan")), "--step-tolerance must be a positive number of mm")])
def test_map_options_are_checked_once_on_construction(options, message):
    from tapeplan.errors import InputError
    from tapeplan.verbs.map import MapOptions

    with pytest.raises(InputError, match=message):
        MapOptions(**options)


def test_startpose_and_simulate_options_are_checked_on_construction():
    from tapeplan.errors import InputError
    from tapeplan.robot.search import SearchGrid
    from tapeplan.verbs.simulate import SimulateOptions
    from tapeplan.verbs.startpose import StartposeOptions

    for bad, message in ((dict(workers=0), "--workers must be at least 1"),
                         (dict(joints_rate_s=0.0), "--rate must be a positive number of ms"),
                         (dict(grid=SearchGrid(arm_angle_step_deg=0)), "--arm-angle-step must be between"),
                         (dict(grid=SearchGrid(roll_angle_max_deg=95)), "--roll-angle-max must be within")):
        with pytest.raises(InputError, match=message):
            StartposeOptions(**bad)
    for bad, message in ((dict(trials=-1), "--trials must be 0 or more"),
                         (dict(object_offset_mm=(1, 2)), "--object-offset and --object-tilt take three")):
        with pytest.raises(InputError, match=message):
            SimulateOptions(**bad)
    # the defaults: the realistic plant's mount errors, none on the ideal model
    assert SimulateOptions().ideal_mount_mm_deg is not None and SimulateOptions(ideal=True).ideal_mount_mm_deg is None

"""Issue 34: every size checked against a stated bound, checks that scale, files named in errors."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest

from donuts_core.args import MAX_MODEL_MODULES, MAX_MODULES
from donuts_mj.cli.main import main


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], err
    return lines[0]


# ------------------------------------------------------------------------------------------ sizes
@pytest.mark.parametrize("scenario", ["ts1", "ts2"])
def test_plan_refuses_a_collective_beyond_its_bound_at_once(scenario, tmp_path, capsys):
    out = tmp_path / "plan.json"
    t0 = time.monotonic()
    rc = main(["plan", "--scenario", scenario, "--modules", "100000", "--planner", "faf1", "--out", str(out)])
    assert rc == 2 and time.monotonic() - t0 < 5.0
    line = _one_line(capsys)
    assert "--modules" in line and str(MAX_MODULES) in line
    assert not out.exists()


def test_model_refuses_a_collective_beyond_its_bound_at_once(tmp_path, capsys):
    out = tmp_path / "model.xml"
    t0 = time.monotonic()
    assert main(["model", "--modules", "100000", "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 5.0
    line = _one_line(capsys)
    assert "--modules" in line and str(MAX_MODEL_MODULES) in line
    assert not out.exists()


def test_model_refuses_a_scenario_beyond_its_bound(tmp_path, capsys):
    out = tmp_path / "model.xml"
    n = MAX_MODEL_MODULES + 2
    path = tmp_path / "row.json"
    path.write_text(json.dumps({"modules": [[2.0 * i, 0.0] for i in range(n)], "goal": [0.0, 50.0]}))
    assert main(["model", "--scenario", str(path), "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert f"{n} modules" in line and str(MAX_MODEL_MODULES) in line
    assert not out.exists()


@pytest.mark.parametrize("command", ["plan", "model"])
def test_one_module_is_refused_by_the_option_not_later(command, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--scenario", "ts1", "--planner", "faf1"] if command == "plan" else []
    assert main([command, *argv, "--modules", "1", "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "argument --modules" in line and "at least 2 modules" in line


def test_a_scenario_file_beyond_the_bound_is_refused_naming_the_file(tmp_path, capsys):
    path = tmp_path / "huge.json"
    n = MAX_MODULES + 1
    path.write_text(json.dumps({"modules": [[2.0 * i, 0.0] for i in range(n)], "goal": [0.0, 50.0]}))
    out = tmp_path / "plan.json"
    t0 = time.monotonic()
    assert main(["plan", "--scenario", str(path), "--planner", "faf1", "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 5.0
    line = _one_line(capsys)
    assert str(path) in line and str(MAX_MODULES) in line


def test_largest_plannable_scenario_validates_within_seconds():
    from planners.scenarios import ts1

    sc = ts1(MAX_MODULES)
    t0 = time.monotonic()
    sc.validate()
    assert time.monotonic() - t0 < 10.0


def test_check_layout_scales_to_large_layouts():
    """All pairs of 100 000 centres would need 150 GiB (the old check died with MemoryError)."""
    from donuts_mj.model.collective import BuildError, Layout, check_layout

    side = 316
    xs, ys = np.meshgrid(np.arange(side) * 2.0, np.arange(side) * 2.0)
    centres = np.stack([xs.ravel(), ys.ravel()], axis=1)[:100_000]
    t0 = time.monotonic()
    check_layout(Layout.of(centres))  # touching, not overlapping
    assert time.monotonic() - t0 < 10.0
    bad = centres.copy()
    bad[-1] = bad[-2] + [1.5, 0.0]  # overlaps its neighbour
    with pytest.raises(BuildError, match=f"modules {len(bad) - 2} and {len(bad) - 1} overlap"):
        check_layout(Layout.of(bad))


# ------------------------------------------------------------------ errors about a file name it
def _scenario(**change) -> dict:
    from planners.scenarios import ts1

    doc = ts1(4).to_json()
    doc.update(change)
    return doc


BAD_SCENARIOS = {
    "nan": lambda d: d["modules"][1].__setitem__(0, float("nan")),
    "overlap": lambda d: d["modules"][1].__setitem__(0, d["modules"][0][0] + 0.5),
    "disconnected": lambda d: d["modules"][3].__setitem__(0, 40.0),
    "inf goal": lambda d: d.__setitem__("goal", [float("inf"), 0.0]),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_scenario_file_errors_name_the_file(case, tmp_path, capsys):
    doc = _scenario()
    BAD_SCENARIOS[case](doc)
    path = tmp_path / "bad_scenario.json"
    path.write_text(json.dumps(doc))  # NaN and Infinity as Python's json writes them
    assert main(["plan", "--scenario", str(path), "--planner", "faf1", "--out", str(tmp_path / "p.json")]) == 2
    assert str(path) in _one_line(capsys)


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_plan_file_errors_name_the_file(case, tmp_path, capsys):
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario("ts1", 4, 0)
    doc = plan_to_json(sc, get_planner("faf1")(sc, seed=0, max_moves=2))
    BAD_SCENARIOS[case](doc["scenario"])
    path = tmp_path / "bad_plan.json"
    path.write_text(json.dumps(doc))
    assert main(["execute", str(path), "--out", str(tmp_path / "e.json")]) == 2
    assert str(path) in _one_line(capsys)


# ------------------------------------------------------------------------------------------ outputs
def test_plan_keeps_an_existing_out_unless_forced(tmp_path, capsys):
    out = tmp_path / "plan.json"
    out.write_text("mine")
    argv = ["plan", "--scenario", "ts1", "--modules", "4", "--planner", "faf1", "--max-moves", "2", "--out", str(out)]
    assert main(argv) == 2
    assert "--force" in _one_line(capsys) and out.read_text() == "mine"
    assert main([*argv, "--force"]) == 0
    assert json.loads(out.read_text())["schema"].startswith("donuts-plan")
    captured = capsys.readouterr()
    assert "moves" in captured.out and captured.err == ""  # the summary on stdout, as every command's


@pytest.mark.parametrize("option", ["--rrd", "--video"])
def test_execute_keeps_an_existing_recording_unless_forced(option, tmp_path, capsys):
    """--rrd and --video onto an existing file replaced it silently (issue 34); now refused before
    any physics runs, and nothing is written."""
    mine = tmp_path / ("mine.rrd" if option == "--rrd" else "mine.mp4")
    mine.write_text("mine")
    out = tmp_path / "e.json"
    assert main(["execute", str(_plan_file(tmp_path)), "--out", str(out), option, str(mine), "--no-progress"]) == 2
    assert "--force" in _one_line(capsys) and mine.read_text() == "mine" and not out.exists()


@pytest.mark.parametrize("option", ["--rrd", "--trace"])
def test_primitive_keeps_an_existing_output_unless_forced(option, tmp_path, capsys):
    mine = tmp_path / "mine.out"
    mine.write_text("mine")
    assert main(["primitive", "rotation", "--trials", "1", "--workers", "0", option, str(mine)]) == 2
    assert "--force" in _one_line(capsys) and mine.read_text() == "mine"


def test_tune_still_creates_its_out_folder(tmp_path):
    import argparse

    from donuts_mj.cli.commands.tune import _outputs

    folder = tmp_path / "new" / "tune"
    ns = argparse.Namespace(
        out=str(folder), refine=None, force=False, resume=False, runs=None, install=None, profile="bench"
    )
    _outputs(ns)
    assert not folder.exists()  # checked, not created


# ------------------------------------------------------------------- constants: stated bounds
def _numeric_constants() -> list[str]:
    import dataclasses

    from donuts_mj.model.params import _SECTIONS, _sep_defaults

    keys = []
    for section, cls in _SECTIONS.items():
        for f in dataclasses.fields(cls):
            default = getattr(cls(), f.name)
            if not isinstance(default, (bool, str)):
                keys.append(f"{section}.{f.name}")
    keys += [f"sep.{k}" for k, v in _sep_defaults().items() if not isinstance(v, (bool, str))]
    return keys


@pytest.mark.parametrize("key", _numeric_constants())
def test_every_constant_refuses_an_absurd_value_by_name(key):
    from donuts_mj.model.params import ProfileError, load_profile

    nominal = load_profile("nominal")
    current = nominal.sep.get(key[4:]) if key.startswith("sep.") else None
    value = ",".join(["1e308"] * 3) if key in ("mass.battery_size_m", "numerics.contact_solimp") else "1e308"
    with pytest.raises(ProfileError, match=re.escape(key)):
        nominal.with_overrides({key: value})
    assert current is None or nominal.sep[key[4:]] == current


def test_absurd_mass_is_refused_by_donuts_model_with_its_bound(tmp_path, capsys):
    out = tmp_path / "m.xml"
    assert main(["model", "--modules", "2", "--set", "mass.module_without_battery_kg=1e308", "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "mass.module_without_battery_kg" in line and "<= 10" in line and not out.exists()


def test_a_huge_timestep_is_blamed_on_the_timestep():
    from donuts_mj.model.params import ProfileError, load_profile

    with pytest.raises(ProfileError) as info:
        load_profile("nominal").with_overrides({"numerics.timestep_s": 1e6})
    assert "numerics.timestep_s" in str(info.value) and "contact_timeconst" not in str(info.value)


# ------------------------------------------------------------------------------------ side effects
def test_mujoco_warnings_never_write_a_log_into_the_working_directory(tmp_path):
    import subprocess
    import sys

    code = (
        "import mujoco, donuts_mj.model.collective\n"
        "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=\\'0.1\\'/>"
        "</body></worldbody></mujoco>')\n"
        "d = mujoco.MjData(m); d.qvel[:] = 1e300; mujoco.mj_step(m, d)\n"
    )
    log = tmp_path / "elsewhere" / "mj.txt"
    env = {**__import__("os").environ, "DONUTS_MUJOCO_LOG": str(log)}
    work = tmp_path / "work"
    work.mkdir()
    r = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Nan, Inf or huge value" in r.stdout + r.stderr  # the warning was raised ...
    assert not (work / "MUJOCO_LOG.TXT").exists()  # ... and not written where the user stands
    assert "Nan, Inf or huge value" in log.read_text()


# ------------------------------------------------------------------ the run report and its summary
def _plan_file(tmp_path):
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario("ts1", 4, 0)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_to_json(sc, get_planner("faf1")(sc, seed=0, max_moves=3))))
    return path


def test_an_execution_stopped_before_its_first_move_counts_its_wall_time(tmp_path, monkeypatch):
    """An interrupted execution's summary said "0.0 s wall": the wall time began after the set-up."""
    import donuts_mj.execution.run as runmod

    load = runmod.load_inputs

    def slow_load(*a, **kw):
        time.sleep(0.3)  # as loading and validating a large plan takes time
        return load(*a, **kw)

    monkeypatch.setattr(runmod, "load_inputs", slow_load)
    out = tmp_path / "x.json"
    doc = runmod.execute_plan(_plan_file(tmp_path), out, stop=lambda: True, report_name="x_report")
    s = doc["summary"]
    assert s["status"] == "interrupted" and s["moves_executed"] == 0
    assert s["wall_time_s"] >= 0.3
    assert json.loads(out.read_text())["summary"]["wall_time_s"] == s["wall_time_s"]
    report = (tmp_path / "x_report.md").read_text()
    assert " 0.0 s wall" not in report and re.search(r"\d+\.\d s wall", report)
    assert "status **interrupted**." in report and "(-)" not in report


def test_the_report_explains_a_stop_and_shows_no_placeholder(tmp_path):
    """The run report showed "status complete (-)": the parenthesis is the reason a run stopped."""
    from donuts_mj.execution.report import write_report

    plan = json.loads(_plan_file(tmp_path).read_text())
    summary = {
        "status": "complete",
        "moves_planned": 3,
        "moves_executed": 3,
        "moves_achieved": 3,
        "fraction_achieved": 1.0,
        "outcomes": {"success": 3},
        "retries": 0,
        "recoveries": 0,
        "replans": 0,
        "final_com_distance_R": 7.0,
        "convergence_radius_R": 2.0,
        "goal_reached": False,
        "total_charges": 10,
        "total_energy_J": 3.4,
        "sim_time_s": 3.0,
        "wall_time_s": 2.0,
        "error": None,
    }
    doc = {
        "plan": {"planner": "faf1", "scenario": "ts1-n4"},
        "profile": "gear-tuned",
        "primitive": {"name": "gear"},
        "summary": summary,
        "moves": [],
        "final": {"centres_R": plan["centers"][-1]},
    }
    text = write_report(doc, plan, tmp_path).read_text()
    assert "status **complete**." in text and "(-)" not in text
    summary.update(status="gave_up", error="move cap 50 reached")
    assert "status **gave_up** (move cap 50 reached)." in write_report(doc, plan, tmp_path).read_text()


def test_calibrate_keeps_an_earlier_calibration(tmp_path, capsys):
    """`donuts calibrate NAME --out DIR` replaced DIR's earlier results silently (issue 34)."""
    out = tmp_path / "c"
    assert main(["calibrate", "stiffness", "--quick", "--out", str(out)]) == 0
    capsys.readouterr()
    before = (out / "summary.json").read_text()
    assert main(["calibrate", "stiffness", "--quick", "--out", str(out)]) == 2
    assert "earlier calibration" in _one_line(capsys) and (out / "summary.json").read_text() == before

"""No command is silent for more than a few seconds (issue 34): a long step without a count of its
own (a scenario's set-up, a planner run, a model compile, an execution's set-up and first move)
shows a :class:`donuts_core.progress.Stage` line on stderr, and large scenarios are set up in time
linear in their size.

The commands run in-process with their slow step replaced by one that sleeps, and the stage delays
shortened (STAGE_AFTER_S, STAGE_EVERY_S), so that the file takes seconds.
"""

from __future__ import annotations

import io
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import donuts_core.progress as progress
from donuts_core.progress import STAGE_LINE, Stage
from donuts_mj.cli.main import main

SLOW_S = 0.6


@pytest.fixture
def quick_stages(monkeypatch):
    monkeypatch.setattr(progress, "STAGE_AFTER_S", 0.05)
    monkeypatch.setattr(progress, "STAGE_EVERY_S", 0.1)


def _slow(fn):
    def run(*a, **kw):
        time.sleep(SLOW_S)
        return fn(*a, **kw)

    return run


# ------------------------------------------------------------------------------------- the Stage
def test_a_short_step_shows_nothing():
    out = io.StringIO()
    with Stage("donuts x", "doing", stream=out, after_s=1.0):
        pass
    assert out.getvalue() == ""


def test_a_long_step_shows_itself_and_its_time_in_a_log():
    out = io.StringIO()
    with Stage("donuts x", "doing it", stream=out, after_s=0.05, every_s=0.1):
        time.sleep(0.5)
    lines = out.getvalue().splitlines()
    assert lines[0] == "donuts x: doing it ..."
    assert len(lines) >= 4 and lines[1].startswith("donuts x: doing it ... 00:0")
    assert lines[-1].startswith("donuts x: doing it: done in 0.")
    assert all(STAGE_LINE.match(line) for line in lines), lines


def test_a_failed_step_leaves_the_error_as_the_last_line():
    out = io.StringIO()
    with pytest.raises(ValueError), Stage("donuts x", "doing", stream=out, after_s=0.05, every_s=0.1):
        time.sleep(0.2)
        raise ValueError
    assert "done in" not in out.getvalue() and out.getvalue().startswith("donuts x: doing ...")


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_the_line_is_redrawn_and_erased():
    out = _Tty()
    with Stage("donuts x", "doing", stream=out, after_s=0.05, every_s=0.1):
        time.sleep(0.3)
    text = out.getvalue()
    assert "\n" not in text and text.startswith("\rdonuts x: doing ...") and text.endswith("\r\x1b[K")


def test_stop_is_idempotent_and_a_stage_never_started_stops():
    Stage("donuts x", "never started").stop()
    s = Stage("donuts x", "twice", stream=io.StringIO()).start()
    s.stop()
    s.stop()


def test_stage_lines_are_told_apart_from_errors():
    assert STAGE_LINE.match("donuts plan: setting up scenario ts2 (10000 modules) ... 00:05")
    assert STAGE_LINE.match("donuts plan: planning ts1-n10 with faf1: done in 3.2 s")
    assert not STAGE_LINE.match("donuts plan: error: --modules: must be <= 10000, got '100000'")


# ---------------------------------------------------------------------------- every long step
def _stages(err: str) -> list[str]:
    return [line for line in err.splitlines() if STAGE_LINE.match(line)]


def test_plan_shows_the_scenario_set_up(tmp_path, monkeypatch, quick_stages, capsys):
    import donuts_mj.cli.commands.plan as plan_cmd

    monkeypatch.setattr(plan_cmd, "make_scenario", _slow(plan_cmd.make_scenario))
    out = tmp_path / "p.json"
    assert main(["plan", "--scenario", "ts2", "--modules", "6", "--planner", "faf1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "donuts plan: setting up scenario ts2 (6 modules) ..." in _stages(err), err


def test_plan_shows_the_planner_run(tmp_path, monkeypatch, quick_stages, capsys):
    import donuts_mj.cli.commands.plan as plan_cmd

    real = plan_cmd.get_planner
    monkeypatch.setattr(plan_cmd, "get_planner", lambda name: _slow(real(name)))
    out = tmp_path / "p.json"
    assert main(["plan", "--scenario", "ts1", "--modules", "4", "--planner", "faf1", "--out", str(out)]) == 0
    stages = _stages(capsys.readouterr().err)
    assert "donuts plan: planning ts1-n4 with faf1 ..." in stages
    assert any(s.startswith("donuts plan: planning ts1-n4 with faf1: done in") for s in stages)


def test_plan_shows_the_writing_of_a_large_plan(tmp_path, monkeypatch, quick_stages, capsys):
    import donuts_mj.cli.commands.plan as plan_cmd

    monkeypatch.setattr(plan_cmd, "atomic_write_json", _slow(plan_cmd.atomic_write_json))
    out = tmp_path / "p.json"
    assert main(["plan", "--scenario", "ts1", "--modules", "4", "--planner", "faf1", "--out", str(out)]) == 0
    assert f"donuts plan: writing {out} ..." in _stages(capsys.readouterr().err)


def test_model_shows_the_compile(tmp_path, monkeypatch, quick_stages, capsys):
    import donuts_mj.model.collective as collective

    monkeypatch.setattr(collective, "build_collective", _slow(collective.build_collective))
    assert main(["model", "--modules", "3", "--out", str(tmp_path / "m.xml")]) == 0
    assert "donuts model: building and compiling the model of 3 modules ..." in _stages(capsys.readouterr().err)


def test_model_shows_the_scenario_set_up(tmp_path, monkeypatch, quick_stages, capsys):
    import planners.scenarios as scenarios

    monkeypatch.setattr(scenarios, "make_scenario", _slow(scenarios.make_scenario))
    assert main(["model", "--scenario", "ts4", "--modules", "3", "--out", str(tmp_path / "m.xml")]) == 0
    assert "donuts model: setting up scenario ts4 (3 modules) ..." in _stages(capsys.readouterr().err)


def _plan_file(tmp_path) -> str:
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "ts1", "--modules", "4", "--planner", "faf1", "--out", str(out)]) == 0
    return str(out)


@pytest.fixture
def slow_first_move(monkeypatch):
    """The executor's run: SLOW_S before its first move is reported (the set-up, the move)."""
    from donuts_mj.execution import executor

    def run(self, progress=None):
        time.sleep(SLOW_S)
        if progress is not None:
            progress(1, 1, {"achieved": True})
        self.status = "done"
        return self.document()

    monkeypatch.setattr(executor.Executor, "run", run)


def test_execute_shows_its_set_up_until_the_first_move(tmp_path, quick_stages, slow_first_move, capsys):
    plan = _plan_file(tmp_path)
    capsys.readouterr()
    assert main(["execute", plan, "--out", str(tmp_path / "x.json")]) == 0
    stages = _stages(capsys.readouterr().err)
    assert "donuts execute: loading the plan, building the model and running the first move ..." in stages


def test_execute_without_progress_stays_quiet(tmp_path, quick_stages, slow_first_move, capsys):
    plan = _plan_file(tmp_path)
    capsys.readouterr()
    assert main(["execute", plan, "--no-progress", "--out", str(tmp_path / "x.json")]) == 0
    assert _stages(capsys.readouterr().err) == []


def test_run_shows_its_planner_and_its_execution_set_up(tmp_path, monkeypatch, quick_stages, slow_first_move, capsys):
    import planners.registry as registry

    real = registry.get_planner
    monkeypatch.setattr(registry, "get_planner", lambda name: _slow(real(name)))
    assert main(["run", "--modules", "4", "--no-rrd", "--runs", str(tmp_path / "runs")]) == 0
    stages = _stages(capsys.readouterr().err)
    assert "donuts run: planning ts1-n4 with faf1 ..." in stages
    assert "donuts run: loading the plan, building the model and running the first move ..." in stages


# ------------------------------------------------------------------- large scenarios, linear set-up
def test_ts4_clutter_tests_only_the_modules_and_obstacles_in_reach(monkeypatch):
    """TS4's clutter measured each candidate obstacle against every module and every obstacle placed
    (O(N^2): 15 s at 2000 modules, minutes at 10000); now only those near it, with the same result."""
    import numpy as np
    from shapely.geometry.base import BaseGeometry

    from planners.scenarios import ts4

    calls = []
    real = BaseGeometry.distance

    def counted(self, other):
        calls.append(1)
        return real(self, other)

    monkeypatch.setattr(BaseGeometry, "distance", counted)
    n = 400
    sc = ts4(n, 0.05, np.random.default_rng(0))
    per_obstacle = len(calls) / len(sc.obstacles)
    assert per_obstacle < 60, per_obstacle  # all pairs: more than n (400) per obstacle


def test_a_sweep_shows_itself_until_its_first_trial_ends(tmp_path, quick_stages):
    """A sweep's bar draws when a trial ends; starting the workers and the first trial took 28 s
    (donuts primitive gear, 2 workers), shown now by a Stage."""
    from donuts_core.sweep import RunnerOptions, Sweep, synthetic_trial

    out = io.StringIO()
    Sweep(synthetic_trial, [{"sleep_s": SLOW_S}], tmp_path / "s", name="k", sweep_seed=1).run(
        RunnerOptions(workers=0), label="slow sweep", stream=out
    )
    lines = out.getvalue().splitlines()
    assert lines[0] == "slow sweep: starting the trials ...", lines
    assert any(line.startswith("slow sweep: starting the trials: done in") for line in lines)


def test_execute_shows_the_writing_of_its_log_and_report(tmp_path, monkeypatch, quick_stages, slow_first_move, capsys):
    """After the last move: execution.json and the report with its figure (10 000 modules: 64 s)."""
    import donuts_mj.execution.report as report

    monkeypatch.setattr(report, "write_report", _slow(report.write_report))
    plan = _plan_file(tmp_path)
    capsys.readouterr()
    out = tmp_path / "x.json"
    assert main(["execute", plan, "--out", str(out)]) == 0
    assert f"donuts: writing {out} and the run report ..." in _stages(capsys.readouterr().err)


@settings(max_examples=200, deadline=None)
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
        lambda inner: (
            st.lists(inner, max_size=4)
            | st.dictionaries(st.text() | st.integers() | st.booleans() | st.none(), inner, max_size=4)
        ),
        max_leaves=30,
    )
)
def test_a_compact_document_is_written_in_pieces_that_make_json_dumps(obj):
    """A one-line JSON document is encoded a value at a time (so a progress thread is not held up
    by one long C call), and the pieces joined are exactly ``json.dumps``'s document."""
    import json

    from donuts_core.fileio import _compact_pieces

    assert "".join(_compact_pieces(obj)) == json.dumps(obj, allow_nan=False)


def test_a_compact_document_on_disk_reads_back(tmp_path):
    import json

    from donuts_core.fileio import atomic_write_json

    doc = {"moves": [{"centres": [[0.5, 1.0]] * 3}] * 4, "n": 3}
    atomic_write_json(tmp_path / "p.json", doc, indent=None)
    text = (tmp_path / "p.json").read_text()
    assert text == json.dumps(doc) + "\n" and json.loads(text) == doc

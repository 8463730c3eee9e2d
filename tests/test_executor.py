"""donuts execute / the executor: end to end, forced failures, bad input, interrupted runs."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from donuts_core.fileio import atomic_write_json
from donuts_mj.cli.main import main
from donuts_mj.execution.lattice import snap_module
from donuts_mj.execution.pulses import facing_sep, move_pulses
from donuts_mj.magnets.law import NORTH, OFF, SOUTH
from donuts_mj.primitives.schedules import gear
from donuts_mj.recording.rrd import run_rerun
from planners.plan import PlanResult, plan_to_json
from planners.scenarios import Scenario, ts1
from planners.world import CCW, CW, Move


def _plan(tmp: Path, scenario: Scenario, moves: list[Move], name: str = "plan.json") -> Path:
    col = scenario.collective()
    centers = []
    for mv in moves:
        col.apply(mv)
        centers.append(col.centers.copy())
    res = PlanResult("faf1", {"max_moves": 50}, 0, False, moves, centers)
    path = tmp / name
    atomic_write_json(path, plan_to_json(scenario, res))
    return path


def _pair() -> Scenario:
    return Scenario(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([10.0, 10.0]), [], "pair")


def _ts1_4_plan(tmp: Path, k: int) -> Path:
    from planners.registry import get_planner

    sc = ts1(4)
    res = get_planner("faf1")(sc, seed=0)
    return _plan(tmp, sc, res.moves[:k], "ts1-4.json")


def _achieve_kinematically(ex, shift: np.ndarray | None = None) -> None:
    """Replace the executor's physics: every move is achieved with its kinematic effect, the
    physical centres ``shift`` off the lattice sites (none: left as they are)."""

    def achieved(mv, version, pos):
        ex.col.apply(mv, check=False)
        if shift is not None:
            ex.phys_centres = ex.col.centers + shift
        return {
            "index": len(ex.records),
            "move": mv.to_json(),
            "outcome": "success",
            "achieved": True,
            "retries": 0,
            "resync": None,
        }

    ex._execute_one = achieved


# ---------------------------------------------------------------------------------------- unit
def test_move_pulses_map_the_primitive_onto_facing_seps() -> None:
    prim = gear("roll", "sync")
    centres = np.array([[0.0, 0.0], [0.0, 2.0]])  # mover north of the pivot
    thetas = np.zeros(2)
    levels = np.zeros((2, 12))
    levels[0, 3], levels[1, 9] = 1.0, -1.0  # bonded N (pivot) - S (mover)
    pulses, info = move_pulses(prim, Move(1, 0, CCW), centres, thetas, levels, [0])
    assert (info["pivot_sep"], info["mover_sep"], info["polarity"]) == (3, 9, 1)
    moves = [q for q in pulses if q.purpose == "move"]
    assert {(q.module, q.seps, q.kind) for q in moves} >= {(0, (4,), NORTH), (1, (8,), SOUTH), (0, (3,), OFF)}
    assert not [q for q in pulses if q.purpose == "bond"]  # the bond is already there
    # mirrored for CW, polarity flipped for an S-N bond
    levels[0, 3], levels[1, 9] = -1.0, 1.0
    pulses, info = move_pulses(prim, Move(1, 0, CW), centres, thetas, levels, [0])
    assert info["polarity"] == -1 and info["mirror"] == -1
    assert (0, (2,), SOUTH) in {(q.module, q.seps, q.kind) for q in pulses}
    assert facing_sep(np.pi / 6, np.pi / 2) == 2


def test_snap_picks_the_nearest_valid_lattice_point() -> None:
    col = _pair().collective()
    snapped = snap_module(col, 1, np.array([1.8, 0.9]))  # near 2R at 30 deg about module 0
    assert np.allclose(snapped, [2 * np.cos(np.pi / 6), 2 * np.sin(np.pi / 6)], atol=1e-9)
    assert np.allclose(snap_module(col, 1, np.array([2.05, 0.02])), [2.0, 0.0])


# ------------------------------------------------------------------------------------ end to end
@pytest.mark.slow
def test_execute_short_plan_end_to_end(tmp_path: Path) -> None:
    plan = _plan(tmp_path, _pair(), [Move(1, 0, CCW), Move(1, 0, CCW)])
    out = tmp_path / "execution.json"
    rrd = tmp_path / "run.rrd"
    args = [str(plan), "--out", str(out), "--profile", "gear-tuned"]
    try:
        import donuts_mj.recording.rerun_log  # noqa: F401

        args += ["--rrd", str(rrd)]
    except ImportError:
        rrd = None
    assert main(["execute", *args]) == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == "donuts-execution/1"
    s = doc["summary"]
    for key in (
        "moves_planned",
        "moves_achieved",
        "fraction_achieved",
        "final_com_distance_R",
        "goal_reached",
        "wall_time_s",
    ):
        assert key in s
    assert s["moves_planned"] == 2 and s["moves_executed"] >= 1
    r = doc["moves"][0]
    for key in (
        "planned_pose",
        "achieved_pose",
        "outcome",
        "retries",
        "charges",
        "energy_J",
        "centre_error_R",
        "orientation_error_deg",
        "connections_match",
    ):
        assert key in r
    assert r["outcome"] in ("success", "spun", "slid", "detached", "other")
    assert sum(r["charges"].values()) > 0 and s["total_charges"] > 0
    report = (tmp_path / "execution_report.md").read_text()  # the short report beside the log
    assert f"{s['moves_achieved']} achieved" in report and "| move type |" in report
    assert (tmp_path / "execution_report_paths.png").stat().st_size > 1000
    if rrd is not None:
        v = run_rerun("rrd", "verify", str(rrd), capture_output=True, text=True, timeout=60)
        assert v.returncode == 0, v.stderr


@pytest.mark.slow
def test_forced_failure_retries_resyncs_and_replans(tmp_path: Path) -> None:
    plan = _ts1_4_plan(tmp_path, 3)
    out = tmp_path / "execution.json"
    rc = main(
        [
            "execute",
            str(plan),
            "--out",
            str(out),
            "--set",
            "sep.pull_at_contact_N=0.05",
            "--max-replans",
            "1",
            "--max-retries",
            "2",
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    first = doc["moves"][0]
    assert not first["achieved"] and first["retries"] == 2 and len(first["attempts"]) == 3
    assert first["resync"] is not None and first["resync"]["snapped_to"] == "start"
    assert doc["summary"]["replans"] == 1 and doc["summary"]["recoveries"] >= 1
    assert doc["summary"]["status"] == "gave_up" and not doc["summary"]["goal_reached"]
    assert doc["summary"]["moves_achieved"] == 0


@pytest.mark.slow
def test_open_loop_attempts_every_planned_move_once(tmp_path: Path) -> None:
    plan = _ts1_4_plan(tmp_path, 3)
    out = tmp_path / "execution.json"
    rc = main(
        [
            "execute",
            str(plan),
            "--out",
            str(out),
            "--set",
            "sep.pull_at_contact_N=0.05",
            "--max-retries",
            "0",
            "--open-loop",
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    s = doc["summary"]
    assert s["status"] == "complete" and s["replans"] == 0
    assert s["moves_executed"] == s["moves_planned"] == 3 and s["moves_achieved"] == 0
    planned = json.loads(plan.read_text())["moves"]
    assert [r["move"] for r in doc["moves"]] == planned  # the plan as planned, in order
    assert all(r["resync"]["open_loop_forced"] for r in doc["moves"])
    # the kinematic state followed the plan; the physical one did not
    final = np.array(doc["final"]["kinematic_centres_R"])
    assert np.allclose(final, json.loads(plan.read_text())["centers"][-1], atol=1e-3)
    assert not s["goal_reached"]


@pytest.mark.slow
def test_failed_moves_are_not_repeated_from_the_same_state(tmp_path: Path) -> None:
    """Closed loop: a move that failed is refused to the re-planner in the state it failed from, so
    the controller tries something else; --repeat-failed re-plans blind (faf1 repeats the move)."""
    plan = _ts1_4_plan(tmp_path, 3)
    weak = ["--set", "sep.pull_at_contact_N=0.05", "--max-retries", "0", "--max-replans", "3"]
    out = tmp_path / "execution.json"
    assert main(["execute", str(plan), "--out", str(out), *weak]) == 0
    doc = json.loads(out.read_text())
    recs = doc["moves"]
    assert len(recs) == 4 and not any(r["achieved"] for r in recs)
    assert all(r["resync"]["snapped_to"] == "start" for r in recs)  # the state never changed ...
    tried = [tuple(sorted(r["move"].items())) for r in recs]
    assert len(set(tried)) == len(tried)  # ... and no move was tried twice in it
    assert [len(rp["refused_here"]) for rp in doc["replans"]] == [1, 2, 3]
    assert doc["settings"]["avoid_failed"] is True
    blind = tmp_path / "blind.json"
    assert main(["execute", str(plan), "--out", str(blind), *weak, "--repeat-failed"]) == 0
    recs = json.loads(blind.read_text())["moves"]
    assert recs[0]["move"] == recs[1]["move"]  # the deterministic planner proposes it again


# ---------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"schema": "donuts-plan/9", "scenario": {}, "moves": []}), "unknown plan schema"),
        (None, "illegal"),
    ],
)
def test_bad_plans_are_refused_before_physics(tmp_path: Path, capsys, content, message) -> None:
    path = tmp_path / "bad.json"
    if content is None:
        good = json.loads(_plan(tmp_path, _pair(), [Move(1, 0, CCW)]).read_text())
        good["moves"] = [{"module": 1, "pivot": 0, "direction": "ccw"}, {"module": 0, "pivot": 0, "direction": "cw"}]
        path.write_text(json.dumps(good))
    else:
        path.write_text(content)
    out = tmp_path / "execution.json"
    assert main(["execute", str(path), "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_malformed_move_and_unknown_profile_are_refused(tmp_path: Path, capsys) -> None:
    good = json.loads(_plan(tmp_path, _pair(), [Move(1, 0, CCW)]).read_text())
    good["moves"] = [{"module": 1, "direction": "sideways"}]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(good))
    assert main(["execute", str(path), "--out", str(tmp_path / "e.json")]) == 2
    assert "malformed" in capsys.readouterr().err
    plan = _plan(tmp_path, _pair(), [Move(1, 0, CCW)])
    assert main(["execute", str(plan), "--profile", "no-such-profile", "--out", str(tmp_path / "e.json")]) == 2
    assert "unknown profile" in capsys.readouterr().err
    assert not (tmp_path / "e.json").exists()


# ---------------------------------------------------------------------------------------- interrupts
def _start(tmp_path: Path, plan: Path, out: Path, rrd: Path | None) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "donuts_mj.cli.main", "execute", str(plan), "--out", str(out)]
    if rrd is not None:
        cmd += ["--rrd", str(rrd)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)


def _wait_moves(out: Path, proc: subprocess.Popen, k: int, timeout: float = 90.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if out.exists():
            doc = json.loads(out.read_text())
            if len(doc["moves"]) >= k:
                return doc
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    raise AssertionError(
        f"no {k} moves recorded (rc {proc.poll()}): {proc.stderr.read() if proc.poll() is not None else ''}"
    )


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_run_leaves_valid_files(tmp_path: Path, sig) -> None:
    plan = _plan(tmp_path, _pair(), [Move(1, 0, CCW)] * 6)
    out = tmp_path / "execution.json"
    try:
        import donuts_mj.recording.rerun_log  # noqa: F401

        rrd = tmp_path / "run.rrd"
    except ImportError:
        rrd = None
    proc = _start(tmp_path, plan, out, rrd)
    try:
        _wait_moves(out, proc, 1)
        proc.send_signal(sig)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    doc = json.loads(out.read_text())  # valid JSON in either case (atomic writes)
    assert len(doc["moves"]) >= 1
    if sig == signal.SIGINT:
        assert rc == 130
        assert doc["summary"]["status"] == "interrupted"
        if rrd is not None:
            v = run_rerun("rrd", "verify", str(rrd), capture_output=True, text=True, timeout=60)
            assert v.returncode == 0, v.stderr
    else:
        assert rc == -signal.SIGKILL
        assert doc["summary"]["status"] == "running"


def test_bonded_dynamic_rings_stay_on_the_table() -> None:
    """Regression: bonded rings pressed together by the magnets once popped out of the plane
    (horizontal capsule shells wedged; the mover rose 20-30 mm and landed on its neighbours). With
    flat end-cap faces and isotropic friction no root rises, with nothing capping it."""
    from donuts_mj.execution.neighbourhood import build_local_scene, choose_modules
    from donuts_mj.execution.pulses import initial_bond_levels
    from donuts_mj.model.params import load_profile

    profile = load_profile("gear-tuned")
    sc = ts1(4)
    col = sc.collective()
    th = np.zeros(col.n)
    adjacency = [col.neighbours(i) for i in range(col.n)]
    dyn, static = choose_modules(col.centers, adjacency, 0, 2, None)  # every module dynamic
    scene = build_local_scene(col.centers, th, initial_bond_levels(col, th), profile, dyn, static)
    sim = scene.sim
    from donuts_mj.model.module import table_load
    from donuts_mj.model.readback import TableMeter

    # no module has a vertical joint (the loaded feet): the table carries each one's weight every step
    meter = TableMeter(sim.model, sim.handles, table_load(profile).normal_scale)
    for _ in range(500):  # 0.5 s of bonds only (the capsule model had the mover 3 mm up at 0.3 s)
        sim.step(1)
        meter.accumulate(sim.data)
    table = meter.take()
    assert not table.steps_off.any()
    np.testing.assert_allclose(table.normal_frac, 1.0, atol=0.02)
    # in-plane: no module ends on top of another (the pop-up moved the mover > 1 R)
    centres = sim.module_state().centres_R
    assert np.all(np.linalg.norm(centres - col.centers[scene.global_ids], axis=1) < 0.3)


def test_neighbourhood_check_quick(tmp_path: Path) -> None:
    """The local-vs-full experiment runs end to end and compares every mode with full dynamics."""
    from experiments.neighbourhood_check import main, mcnemar

    assert mcnemar([True, True, False], [False, False, False]) == {"local_only": 2, "full_only": 0, "p_value": 0.5}
    assert mcnemar([True], [True])["p_value"] == 1.0
    assert main(["--quick", "--workers", "0", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "neighbourhood.json").read_text())
    s = data["summary"]
    assert s["moves"] == 2 and s["full"]["different_outcome"] == 0 and s["full"]["median_dpos_R"] == 0.0
    for m in ("hops0", "hops1"):
        assert 0 <= s[m]["different_outcome"] <= 2 and s[m]["mcnemar"]["p_value"] <= 1.0
    assert (tmp_path / "neighbourhood.md").read_text().startswith("| mode |")


@pytest.mark.slow
def test_fidelity_experiment_quick(tmp_path: Path) -> None:
    """The plan-fidelity study (issue 5 section 5) end to end: table, stop reasons, figure."""
    from experiments.fidelity import main

    assert main(["--quick", "--workers", "0", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "fidelity.json").read_text())
    assert {(r["planner"], r["profile"]) for r in rows} == {
        (p, q) for p in ("faf1", "faf0") for q in ("nominal", "gear-tuned")
    }
    for r in rows:
        assert r["moves_executed"] <= 4 and 0 <= r["moves_achieved"] <= r["moves_executed"]
        assert r["status"] in ("complete", "gave_up") and isinstance(r["stop_reason"], str)
    assert (tmp_path / "fidelity.md").read_text().startswith("| scenario |")
    assert (tmp_path / "fidelity.png").stat().st_size > 1000


def test_default_neighbourhood_is_the_one_that_matched_full_dynamics() -> None:
    import argparse

    from donuts_mj.cli.commands import execute
    from donuts_mj.cli.commands.execute import parse_hops
    from donuts_mj.execution.settings import DEFAULT_HOPS, ExecutorSettings

    parser = argparse.ArgumentParser()
    execute.add_arguments(parser)
    args = parser.parse_args(["plan.json"])
    assert parse_hops(args.hops) == DEFAULT_HOPS == ExecutorSettings().hops == 2
    assert args.max_replans == ExecutorSettings().max_replans


def test_a_live_locked_plan_is_broken_by_refusing_the_repeating_move() -> None:
    """A plan that moves one module back and forth (a kinematic live-lock) must not run to the move
    cap: the state revisited more than max_state_visits times has its planned move refused and the
    executor re-plans (physics replaced by 'every move achieved' to test the policy alone)."""
    from donuts_mj.execution.executor import Executor
    from donuts_mj.execution.settings import ExecutorSettings
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of

    sc = ts1(4)
    col = sc.collective()
    move = next(iter(col.legal_moves()))
    back = Move(move.module, move.pivot, -move.direction)
    assert col.after(move).is_legal(back)
    plan = {"planner": "faf1", "params": {"max_moves": 30}, "seed": 0}
    ex = Executor(
        sc,
        [move, back] * 20,
        plan,
        load_profile("nominal"),
        primitive_of({"primitive": "gear"}),
        ExecutorSettings(max_state_visits=3, max_replans=2),
    )

    _achieve_kinematically(ex)
    doc = ex.run()
    assert any(r["why"].startswith("live-lock") for r in doc["replans"])
    first = next(i for i, r in enumerate(doc["replans"]) if r["why"].startswith("live-lock"))
    assert doc["replans"][first]["after_record"] + 1 <= 2 * 4 + 1  # broken when the state comes round a 5th time
    assert len(ex.records) < 40


def test_plan_moves_can_be_rolled_with_the_rotation_translation(tmp_path: Path) -> None:
    """--primitive rotation-translation: the mover's own SEPs roll it (paper 3.2); the pivot only
    gets the bond pulses the primitive starts from, mapped onto the SEPs that face each other."""
    plan = _plan(tmp_path, _pair(), [Move(1, 0, CCW)])
    out = tmp_path / "execution.json"
    assert (
        main(
            [
                "execute",
                str(plan),
                "--out",
                str(out),
                "--profile",
                "nominal",
                "--primitive",
                "rotation-translation",
                "--max-retries",
                "0",
                "--max-replans",
                "0",
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["primitive"]["name"] == "rotation-translation"
    pulses = doc["moves"][0]["schedule"]["pulses"]
    move = [q for q in pulses if q["purpose"] == "move"]
    assert move and {q["module"] for q in move} == {1}  # only the mover switches during the move
    assert sum(q["count"] for q in move) == 10  # paper 3.2: 10 charges


def test_finishing_radius_takes_off_the_physical_offset():
    from donuts_mj.execution.executor import finishing_radius

    assert finishing_radius(2.0, np.array([1.0, 0.0]), np.array([1.0, 0.0])) == 2.0
    assert finishing_radius(2.0, np.array([1.0, 0.3]), np.array([1.0, 0.0])) == pytest.approx(1.7)
    assert finishing_radius(2.0, np.array([5.0, 0.0]), np.array([0.0, 0.0])) == 1.0  # at least half


def test_a_plan_done_kinematically_is_finished_until_the_physical_com_is_in():
    """The kinematic plan converges but the modules rest off their sites (here: every physical
    centre 0.3 R further from the goal than its lattice site): the executor re-plans toward a
    radius tightened by that offset and stops with the physical COM inside the radius."""
    from donuts_mj.execution.executor import Executor
    from donuts_mj.execution.settings import ExecutorSettings
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of

    sc = ts1(4)
    away = sc.collective().com() - np.asarray(sc.goal, float)
    shift = 0.3 * away / np.linalg.norm(away)
    plan = {"planner": "faf1", "params": {"max_moves": 400}, "seed": 0}
    ex = Executor(
        sc, [], plan, load_profile("nominal"), primitive_of({"primitive": "gear"}), ExecutorSettings(max_replans=3)
    )
    ex.phys_centres = ex.col.centers + shift
    _achieve_kinematically(ex, shift)
    doc = ex.run()
    first = doc["replans"][0]
    assert first["why"].startswith("plan done") and first["convergence_radius"] == pytest.approx(2.0 - 0.3)
    s = doc["summary"]
    assert s["status"] == "complete" and s["goal_reached"], s
    assert s["final_com_distance_kinematic_R"] <= 1.7 + 1e-9 < s["final_com_distance_R"] <= 2.0


def test_contact_stiffness_quick(tmp_path: Path, capsys) -> None:
    """The contact-stiffness study runs end to end; softer contacts let faces sink deeper."""
    from experiments.contact_stiffness import main

    assert main(["--quick", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "contact_stiffness.json").read_text())["rows"]
    by_tc = {r["contact_timeconst_ms"]: r for r in rows}
    assert set(by_tc) == {5.0, 2.5}
    assert 0.0 < by_tc[2.5]["max_penetration_mm"] < by_tc[5.0]["max_penetration_mm"]
    assert "| 2.5 | 1 | 1 |" in (tmp_path / "contact_stiffness.md").read_text()
    (probe,) = json.loads((tmp_path / "contact_stiffness.json").read_text())["probes"]
    assert (
        probe["contact_timeconst_ms"] == 2.5 and probe["slide_rise_mm"] <= 0.0
    )  # the loaded feet stay pressed into the table
    assert 0.9 < probe["spin_decel_over_coulomb"] < 1.1  # the invariant test's 10 %
    assert probe["pair_table_min_table_frac"] >= 0.95 and probe["pair_dipole_min_table_frac"] >= 0.95
    with pytest.raises(SystemExit):
        main(["--numerics", "1:1", "--out", str(tmp_path)])
    assert "TC >= 2 DT" in capsys.readouterr().err


class _FrameLog:
    """A recorder that keeps what the executor shows it: (timeline s, move index, centres)."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, int | None, list[float]]] = []

    def log_scene(self, scenario, planned_centers=None) -> None:  # noqa: ARG002
        pass

    def log_sim(self, sim, move_index=None, goal_R=None, module_ids=None) -> None:  # noqa: ARG002
        from donuts_mj.model.readback import module_centres_m

        c = module_centres_m(sim.data, sim.handles)
        self.frames.append((round(float(sim.data.time), 9), move_index, np.round(c, 9).ravel().tolist()))

    def log_event(self, text, level="INFO") -> None:  # noqa: ARG002
        pass

    def log_frame(self, sim) -> None:  # noqa: ARG002
        pass


def _execute_with_lookahead(plan: Path, lookahead: int, **overrides):
    from donuts_mj.execution.executor import Executor, ExecutorSettings
    from donuts_mj.execution.run import load_inputs

    scenario, moves, plan_doc, profile, prim = load_inputs(plan, "gear-tuned", overrides, "auto")
    rec = _FrameLog()
    settings = ExecutorSettings(max_replans=0, max_retries=1, lookahead=lookahead)
    ex = Executor(scenario, moves, plan_doc, profile, prim, settings, recording=rec)
    doc = ex.run()
    for r in doc["moves"]:
        r.pop("wall_s")
        for a in r["attempts"]:
            a.pop("wall_s")
    return doc, rec.frames


@pytest.mark.slow
@pytest.mark.parametrize("pull", [None, "0.05"], ids=["achieved", "failing"])
def test_lookahead_executes_exactly_as_in_line(tmp_path: Path, pull) -> None:
    """Moves run on worker threads ahead of time give the same execution, move records and recorded
    frames as one move after the other: when the moves are achieved (the speculation is used) and
    when the first one fails (the speculation, made on its success, is discarded)."""
    plan = _ts1_4_plan(tmp_path, 3)
    overrides = {} if pull is None else {"sep.pull_at_contact_N": pull}
    seq, seq_frames = _execute_with_lookahead(plan, 1, **overrides)
    par, par_frames = _execute_with_lookahead(plan, 2, **overrides)
    assert seq["settings"]["lookahead"] == 1 and par["settings"]["lookahead"] == 2
    assert par["moves"] == seq["moves"]
    assert {k: v for k, v in par["summary"].items() if "wall" not in k} == {
        k: v for k, v in seq["summary"].items() if "wall" not in k
    }
    assert par_frames == seq_frames and len(seq_frames) > 10
    times = [t for t, _, _ in seq_frames]
    assert times == sorted(times)  # one timeline over the moves, in order
    achieved = [r["achieved"] for r in seq["moves"]]
    assert achieved == ([True] * 3 if pull is None else [False])
    # moves 2 and 3 ran ahead and were used; after the failed first move the one ahead is dropped
    assert par["speculations"] == ({"used": 2, "discarded": 0} if pull is None else {"used": 0, "discarded": 1})
    assert seq["speculations"] == {"used": 0, "discarded": 0}


def test_lookahead_setting_is_checked() -> None:
    from donuts_core.errors import DonutsError
    from donuts_mj.execution.executor import resolve_lookahead
    from donuts_mj.execution.settings import ExecutorSettings

    for bad in (0, -1, 1.5, True):
        with pytest.raises(DonutsError, match="lookahead"):
            ExecutorSettings(lookahead=bad)
    assert resolve_lookahead(2) == 2 and resolve_lookahead(None) in (1, 3)


def test_snap_angle_is_one_float_per_site() -> None:
    """Orientations a turn apart, or either side of +-180 deg, snap to the same float: the
    lookahead compares the state it predicted with the one reached bit for bit."""
    from donuts_mj.execution.lattice import snap_angle

    rng = np.random.default_rng(3)
    for theta in rng.uniform(-np.pi, np.pi, 200):
        s = snap_angle(float(theta))
        assert -np.pi < s <= np.pi
        assert abs(s - round(theta / (np.pi / 6)) * np.pi / 6) < 1e-12 or abs(abs(s) - np.pi) < 1e-12
        for k in (-2, -1, 1, 3):
            assert snap_angle(float(theta) + 2 * np.pi * k) == s
    assert snap_angle(np.pi) == snap_angle(-np.pi) == np.pi


def test_execution_log_writes_are_throttled_not_lost(tmp_path: Path, monkeypatch) -> None:
    """execution.json is rewritten after a move unless the last write ended less than
    WRITE_INTERVAL_FACTOR of its durations ago: the first write always happens, a move right after
    a slow write is skipped, and the next one after the interval is written with every record."""
    from donuts_mj.execution import run as run_mod

    clock = [100.0]
    monkeypatch.setattr(run_mod.time, "monotonic", lambda: clock[0])
    written: list[int] = []

    def slow_write(path, obj):  # each write takes 0.1 s of the fake clock
        clock[0] += 0.1
        written.append(len(obj["moves"]))
        return path

    monkeypatch.setattr(run_mod, "atomic_write_json", slow_write)

    class _Ex:
        def __init__(self) -> None:
            self.records: list[dict] = []

        def document(self) -> dict:
            return {"moves": list(self.records)}

    ex, write = _Ex(), run_mod._ThrottledWriter(tmp_path / "execution.json")
    for k in range(3):
        ex.records.append({"index": k})
        write(ex, ex.records[-1])
        clock[0] += 1.0  # a move takes 1 s
    assert written == [1]  # the next write is due 50 x 0.1 s = 5 s after the first
    clock[0] += 5.0
    ex.records.append({"index": 3})
    write(ex, ex.records[-1])
    assert written == [1, 4]

"""Tests of the A* search-based controller (paper section 5.2) and its experiments (Figs. 10A, 11)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from planners.astar_controller import mean_connections, plan_astar_controller, random_step
from planners.plan import com_distance
from planners.scenarios import Scenario, ts1, ts2


def replay_is_legal(scenario: Scenario, moves) -> bool:
    col = scenario.collective()
    for i, mv in enumerate(moves):
        reason = col.block_reason(mv)
        assert reason is None, f"move {i} {mv} is illegal: {reason}"
        col.apply(mv, check=False)
    return True


@pytest.fixture(scope="module")
def ts1_run():
    sc = ts1(10)
    return sc, plan_astar_controller(sc, seed=0)


def test_reaches_goal_on_ts1(ts1_run):
    sc, res = ts1_run
    assert res.converged and res.gave_up is None
    col = sc.collective()
    for mv in res.moves:
        col.apply(mv)
    assert com_distance(col, sc.goal) <= 2.0
    # The run stops at the first state within 2R: no earlier state is converged.
    d = [float(np.hypot(*(c.mean(axis=0) - sc.goal))) for c in res.centers]
    assert all(x > 2.0 for x in d[:-1]) and d[-1] <= 2.0
    st = res.stats
    assert st["replans"] == len(st["evaluated_per_call"]) >= 2
    assert res.evaluated_states == sum(st["evaluated_per_call"])
    assert res.effective_branching is None
    assert sum(st["moves_per_call"]) + st["livelock_moves"] + st["stuck_moves"] >= len(res.moves)


def test_every_move_is_legal(ts1_run):
    sc, res = ts1_run
    assert replay_is_legal(sc, res.moves)
    sc2 = ts2(10, 1)  # starts with its COM already near the brightest module: live-lock moves
    res2 = plan_astar_controller(sc2, seed=1, max_moves=40, state_cap=2000)
    assert res2.stats["livelock_moves"] > 0
    assert replay_is_legal(sc2, res2.moves)


def test_brightest_module_is_frozen_in_plans(ts1_run):
    """Moves planned by A* never move the intermediate-goal module of that call."""
    sc, res = ts1_run
    st = res.stats
    pos = 0
    for target, n_moves in zip(st["target_per_call"], st["moves_per_call"], strict=False):
        planned = res.moves[pos : pos + n_moves]
        assert all(mv.module != target for mv in planned)
        pos += n_moves
        pos += sum(1 for i in st["livelock_at"] if i == pos)
        if pos >= len(res.moves):
            break


def test_deterministic_per_seed():
    sc = ts2(10, 1)
    kw = dict(max_moves=30, state_cap=1500, light_noise=0.05)
    a = plan_astar_controller(sc, seed=7, **kw)
    b = plan_astar_controller(sc, seed=7, **kw)
    assert a.moves == b.moves
    assert a.stats == b.stats
    assert a.evaluated_states == b.evaluated_states


def test_livelock_escape_in_constructed_case():
    """A 3-module triangle: its COM is always within 2R of the brightest module, so every plan
    converges on the temporary goal after one move, and the paper's rule must fire each time,
    moving a module other than the one just moved."""
    sc = ts1(3)
    res = plan_astar_controller(sc, seed=1, max_moves=6)
    st = res.stats
    assert st["livelock_at"], "no live-lock escape move was made"
    assert st["livelock_moves"] == len(st["livelock_at"])
    for i in st["livelock_at"]:
        assert res.moves[i].module != res.moves[i - 1].module
    assert not res.converged and res.gave_up.startswith("move cap:")
    assert replay_is_legal(sc, res.moves)


def test_random_step_excludes_last_mover():
    col = ts1(10).collective()
    rng = np.random.default_rng(0)
    for _ in range(20):
        mv = random_step(col, rng, exclude=3)
        assert mv is not None and mv.module != 3 and col.block_reason(mv) is None


def test_random_step_none_when_nothing_can_move():
    from planners.world import Collective

    assert random_step(Collective(np.zeros((1, 2))), np.random.default_rng(0), exclude=None) is None


def test_alpha_raises_connections():
    sc = ts1(10)
    kw = dict(seed=0, max_moves=30, state_cap=3000)
    base = plan_astar_controller(sc, alpha=0.0, **kw)
    pen = plan_astar_controller(sc, alpha=4.0, **kw)
    assert pen.stats["mean_connections"] > base.stats["mean_connections"]
    assert pen.stats["mean_connections"] == pytest.approx(mean_connections(sc, pen.moves))


def test_rm_anova_hand_example():
    """3 subjects x 3 treatments, worked by hand.

    data = [[1, 3, 5], [2, 4, 9], [3, 8, 10]]; grand mean 5; treatment means 2, 5, 8; subject means
    3, 5, 7. SS_treat = 3 * (9 + 0 + 9) = 54; SS_subj = 3 * (4 + 0 + 4) = 24;
    SS_total = (16+4+0) + (9+1+16) + (4+9+25) = 84; SS_err = 6; df = (2, 4);
    F = (54/2) / (6/4) = 18; for df1 = 2, P(F > f) = (1 + 2 f / 4)^(-2) = 10^-2.
    """
    from experiments.fig11_redundancy import rm_anova

    a = rm_anova(np.array([[1, 3, 5], [2, 4, 9], [3, 8, 10]]))
    assert a["SS_treatment"] == pytest.approx(54)
    assert a["SS_subjects"] == pytest.approx(24)
    assert a["SS_error"] == pytest.approx(6)
    assert (a["df1"], a["df2"]) == (2, 4)
    assert a["F"] == pytest.approx(18)
    assert a["p"] == pytest.approx(0.01)
    # The paper's design: 20 configurations x 4 alphas gives F(3, 57).
    b = rm_anova(np.random.default_rng(0).normal(size=(20, 4)))
    assert (b["df1"], b["df2"]) == (3, 57)


def test_fig10a_quick(tmp_path):
    from experiments.fig10a_c_sweep import main

    assert main(["--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "fig10a_runs.csv")))
    assert len(rows) == 4 and {r["C"] for r in rows} == {"0.7", "1.0"}
    assert (tmp_path / "fig10a_c_sweep.png").stat().st_size > 1000
    traces = json.loads((tmp_path / "fig10a_traces.json").read_text())
    assert len(traces["runs"]) == 4


def test_fig11_quick(tmp_path):
    from experiments.fig11_redundancy import main

    assert main(["--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "fig11_runs.csv")))
    assert len(rows) == 6
    assert (tmp_path / "fig11_redundancy.png").stat().st_size > 1000
    res = json.loads((tmp_path / "fig11_anova.json").read_text())
    a = res["mean_connections/all_runs"]["anova"]
    assert (a["df1"], a["df2"]) == (1, 2)
    assert res["double_row_connections"] == pytest.approx(3.4)


def test_lookahead_breaks_the_live_lock_the_paper_rule_does_not():
    """ts1(3): the COM is always within 2R of the brightest module, every plan is one move, and the
    paper's random step is undone by the next plan: by the published rules the run cycles until its
    move cap. The look-ahead escape (issue 16) moves the intermediate goal past the brightest module
    when a configuration recurs, and the triangle reaches the goal."""
    from planners.registry import published_kwargs

    sc = ts1(3)
    paper = plan_astar_controller(sc, seed=0, max_moves=300, state_cap=2000, **published_kwargs("astar"))
    assert not paper.converged and paper.stats["livelock_cycles"] > 0
    assert paper.stats["lookahead_escapes"] == 0 and paper.gave_up.startswith("move cap:")
    ours = plan_astar_controller(sc, seed=0, max_moves=300, state_cap=2000)
    assert ours.converged and ours.stats["lookahead_escapes"] >= 1
    assert replay_is_legal(sc, ours.moves)


def test_run_stops_with_a_reason_when_escapes_or_budget_run_out():
    from planners.progress import WatchParams

    sc = ts1(3)
    res = plan_astar_controller(
        sc, seed=0, max_moves=300, state_cap=2000, watch=WatchParams(livelock="escapes", max_escapes=0)
    )
    assert not res.converged and res.gave_up.startswith("live-lock:") and len(res.moves) < 300
    res = plan_astar_controller(ts1(10), seed=0, state_cap=500, run_state_budget=1500)
    assert not res.converged and res.gave_up.startswith("state cap:") and res.evaluated_states >= 1500

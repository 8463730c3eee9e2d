"""Tests of the farthest-first controllers (paper 5.3): planners.faf, planners.perimeter, Fig. 13B."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners.faf import plan_faf1
from planners.geometry import COLLISION_DIST, R
from planners.perimeter import FrozenRest, perimeter_trace
from planners.progress import WatchParams
from planners.registry import get_planner
from planners.scenarios import Scenario, ts1, ts2, ts3
from planners.world import CCW, CW, FREE, Collective

FAF = ("faf0", "faf1", "faf1-i", "faf1-ii")


def replay(sc: Scenario, res) -> Collective:
    """Replay a plan, asserting every move is legal and every recorded state matches."""
    col = sc.collective()
    assert len(res.centers) == len(res.moves)
    for i, mv in enumerate(res.moves):
        reason = col.block_reason(mv)
        assert reason is None, f"move {i} {mv} illegal: {reason}"
        col.apply(mv, check=False)
        np.testing.assert_allclose(col.centers, res.centers[i], atol=1e-12)
    return col


def assert_no_overlap(sc: Scenario, res) -> None:
    col = sc.collective()
    field = col.obstacles
    for i, mv in enumerate(res.moves):
        col.apply(mv, check=False)
        c = col.centers
        d = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        assert d.min() >= COLLISION_DIST - 1e-9, f"overlap after move {i}"
        assert field.overlapping_disc(c[mv.module]) is None, f"mover inside an obstacle after move {i}"
        assert col.is_connected()


@pytest.fixture(scope="module")
def ts1_plans():
    sc = ts1(10)
    return sc, {name: get_planner(name)(sc, seed=0) for name in FAF}


@pytest.mark.parametrize("name", FAF)
def test_reaches_goal_on_ts1(ts1_plans, name):
    sc, plans = ts1_plans
    res = plans[name]
    assert res.converged, res.gave_up
    assert res.gave_up is None
    assert res.planner == name
    col = replay(sc, res)
    assert np.hypot(*(col.com() - sc.goal)) <= 2 * R


def test_faf1_needs_fewer_moves_than_faf0(ts1_plans):
    _, plans = ts1_plans
    assert len(plans["faf1"].moves) < len(plans["faf0"].moves)


@pytest.mark.parametrize("name", ["faf1", "faf0"])
def test_deterministic_per_seed(name):
    sc = ts2(10, 4)
    fn = get_planner(name)
    a = fn(sc, seed=7, max_moves=150, light_noise=0.05)
    b = fn(sc, seed=7, max_moves=150, light_noise=0.05)
    assert a.moves == b.moves
    assert a.stats == b.stats


def test_stochastic_seed_matters_and_plans_stay_legal():
    sc = ts3(10, 2)
    runs = [plan_faf1(sc, seed=s, max_moves=200) for s in range(3)]
    for r in runs:
        replay(sc, r)
    assert len({tuple(r.moves) for r in runs}) > 1
    assert sum(r.stats["random_moves"] for r in runs) > 0


def test_gives_up_after_max_moves():
    res = plan_faf1(ts1(10), variant="i", max_moves=20)
    assert not res.converged and len(res.moves) == 20
    assert res.gave_up.startswith("move cap:") and "20 moves" in res.gave_up


def test_unknown_variant():
    with pytest.raises(ValueError, match="variant"):
        plan_faf1(ts1(4), variant="iii")


# ------------------------------------------------------------------ perimeter trace
def chain(n: int) -> np.ndarray:
    return np.array([[2.0 * i, 0.0] for i in range(n)])


def test_perimeter_trace_straight_chain():
    col = Collective(chain(3))
    # Mover 0 about pivot 1 (1's connector 6 faces it); goal connector 3 (north) of module 2.
    cw = perimeter_trace(col.nb, 0, 1, CW, 2, 3)
    assert cw.reached
    assert cw.entries == [(1, 6), (1, 5), (1, 4), (1, 3), (1, 2), (1, 1), (2, 6), (2, 5), (2, 4), (2, 3)]
    ccw = perimeter_trace(col.nb, 0, 1, CCW, 2, 3)
    assert ccw.reached
    assert ccw.entries == [
        (1, 6),
        (1, 7),
        (1, 8),
        (1, 9),
        (1, 10),
        (1, 11),
        (2, 6),
        (2, 7),
        (2, 8),
        (2, 9),
        (2, 10),
        (2, 11),
        (2, 0),
        (2, 1),
        (2, 2),
        (2, 3),
    ]
    assert cw.rank() == {1: 5, 2: 9}


def test_perimeter_trace_comes_back_to_the_mover():
    col = Collective(chain(3))
    # A target that is not on the boundary walk (the mover's own connector): the walk goes all
    # the way round and stops in front of the mover.
    tr = perimeter_trace(col.nb, 0, 1, CW, 0, 3)
    assert not tr.reached
    assert tr.entries[-1] == (1, 7)
    assert len(tr.entries) == 24
    assert all(mod != 0 for mod, _ in tr.entries)


def test_projection_finds_the_shortcut_and_counts_moves():
    # Mover 0 at the west end of a chain of 4; target: module 3's north connector.
    sc = Scenario(chain(4), np.array([6.0, 4.0]))
    col = sc.collective()
    from planners.faf import plan_sequences

    projs = plan_sequences(col, 0, col.moves_of(0), 3, 3)
    cw, ccw = projs[CW], projs[CCW]
    assert cw.reached and not cw.untenable
    # Rolling over the top of the chain: 4 moves about module 1, then 2 about module 2 ... the
    # projection must need fewer moves than the trace has entries (the shortcut at every hand-over).
    assert cw.best_step < len(cw.trace.entries)
    assert cw.key() < ccw.key()
    # The projected moves are exactly the legal moves the world accepts.
    for piv in cw.pivots:
        mv = type(col.moves_of(0)[0])(0, piv, CW)
        assert col.block_reason(mv) is None
        col.apply(mv)
    assert col.nb[3, 3] == 0


def test_frozen_rest_contacts_match_the_world():
    for sc in (ts1(10), ts2(12, 3)):
        col = sc.collective()
        for mv in col.legal_moves():
            after = col.after(mv)
            m = mv.module
            row, qs = FrozenRest(col, m).contacts(*after.centers[m])
            assert row == after.nb[m].tolist()
            world_qs = {int(o): [int(k) for k in np.flatnonzero(after.nb[o] == m)] for o in set(row) - {FREE}}
            assert {o: sorted(v) for o, v in qs.items()} == world_qs


# ------------------------------------------------------------------ properties
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(3, 15), seed=st.integers(0, 10_000), name=st.sampled_from(FAF), plan_seed=st.integers(0, 99))
def test_property_ts2_moves_legal_no_overlap(n, seed, name, plan_seed):
    sc = ts2(n, seed)
    res = get_planner(name)(sc, seed=plan_seed, max_moves=60)
    replay(sc, res)
    assert_no_overlap(sc, res)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), name=st.sampled_from(FAF))
def test_property_ts3_moves_legal_no_overlap(seed, name):
    sc = ts3(10, seed)
    res = get_planner(name)(sc, seed=seed, max_moves=80)
    replay(sc, res)
    assert_no_overlap(sc, res)


# ------------------------------------------------------------------ experiment
def test_fig13b_quick(tmp_path):
    from experiments.fig13b_obstacles import main

    assert main(["--quick", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for v in ("faf1-i", "faf1-ii", "faf1"):
        assert summary[v]["runs"] == 2
    assert (tmp_path / "fig13b.png").stat().st_size > 1000
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 6


# ------------------------------------------------------------------ clutter recovery (not in the paper)
def test_recovery_converges_where_the_published_rules_live_lock():
    """TS4 clutter (density 0.04, seed 1): faf1_ii by the paper's rules goes round cycles of states
    next to an obstacle and never gets there; with the recovery (hold the blocked module, detour
    to a docking point it can reach) it converges."""
    from planners.registry import published_kwargs
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 1)
    paper = get_planner("faf1-ii")(sc, seed=1, max_moves=700, **published_kwargs("faf1-ii"))
    assert not paper.converged and paper.stats["livelock_cycles"] > 0
    assert paper.gave_up.startswith("move cap:")
    ours = get_planner("faf1-ii")(sc, seed=1, max_moves=700)
    assert ours.converged, ours.gave_up
    assert ours.stats["detours"] > 0 and ours.stats["blocked_holds"] > 0
    replay(sc, ours)


def test_cycles_are_broken_and_runs_stop_with_a_reason():
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 4)
    res = plan_faf1(sc, seed=4, variant="i", max_moves=700)
    assert res.converged and res.stats["livelock_cycles"] > 0
    assert res.stats["tabu_states"] > 0  # the default (tabu) mode made the cycles' states tabu
    stuck = plan_faf1(sc, seed=4, variant="i", max_moves=700, watch=WatchParams(livelock="escapes", max_escapes=0))
    assert not stuck.converged and stuck.gave_up.startswith(("live-lock:", "stuck:"))
    assert len(stuck.moves) < 700


def test_tabu_states_are_never_revisited_and_bound_the_visits():
    """Tabu mode (issue 33): once a configuration has been visited ``revisits`` times it is never
    entered again, so no configuration of the run is visited more often, and a run stops within its
    wall-time bound with the reason."""
    from collections import Counter

    from planners.astar import config_key
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 4)
    res = plan_faf1(sc, seed=4, variant="i", max_moves=700)
    replay(sc, res)
    visits = Counter(config_key(c) for c in res.centers)
    assert res.stats["livelock_cycles"] > 0 and max(visits.values()) <= WatchParams().revisits
    # the escape budget no longer ends the run; the wall-time bound does, with its reason
    quick = plan_faf1(sc, seed=4, variant="i", max_moves=100000, watch=WatchParams(time_limit_s=0.3))
    assert quick.converged or quick.gave_up.startswith("time limit:")
    assert quick.timing["wall_s"] < 3.0


def test_search_escape_leaves_a_jam():
    """TS2 configuration 14 (1.981 R spacing): after 4 moves no faf1_ii module has a tenable
    sequence, and the paper's rules stop there; the recovery's search escape (one A* planning step
    that may move any module) gets the chain moving again and the run converges."""
    from planners.registry import published_kwargs

    sc = ts2(10, 14)
    paper = get_planner("faf1-ii")(sc, seed=14, **published_kwargs("faf1-ii"))
    assert not paper.converged and paper.gave_up.startswith("stuck:") and len(paper.moves) < 10
    ours = get_planner("faf1-ii")(sc, seed=14, max_moves=600)
    assert ours.converged, ours.gave_up
    assert ours.stats["search_escapes"] >= 1 and ours.stats["escape_moves"] > 0
    replay(sc, ours)


@pytest.mark.parametrize("livelock", ["escapes", "tabu"])
def test_search_escapes_escalate_until_progress(monkeypatch, livelock):
    """Escapes made in a row without progress plan further out with more states (ESCAPE_MAX_LEVEL
    levels); progress since the last escape starts again at level 0. In tabu mode (the default)
    the states stay within the escape's budget, ``watch.escape_budget`` (issue 33)."""
    import planners.astar_controller as ac
    from planners import faf
    from planners.plan import Trace
    from planners.progress import RunMonitor

    calls: list[tuple[np.ndarray, int]] = []
    real = ac.plan_step

    def spy(col, target, frozen, C, alpha, cap, *a, **k):
        calls.append((np.asarray(target).copy(), cap))
        return real(col, target, frozen, C, alpha, 50)

    monkeypatch.setattr(ac, "plan_step", spy)
    sc = ts1(6)
    goal = np.asarray(sc.goal, dtype=float)
    watch = WatchParams(livelock=livelock)
    run = faf._Run(Trace(sc.collective()), goal, 2.0, 1000, RunMonitor(watch, goal))
    levels = []
    for _ in range(faf.ESCAPE_MAX_LEVEL + 2):
        run.monitor.best_at = max(run.escape_mark, 0)  # no progress since the last escape
        calls.clear()
        centre = run.col.centers[0].copy()
        faf._search_escape(run, 0)
        levels.append(run.escape_level)
        cap = faf.ESCAPE_STATE_CAP * 2**run.escape_level
        assert calls[0][1] == (min(cap, watch.escape_budget) if watch.tabu else cap)
        assert np.hypot(*(calls[0][0] - centre)) == pytest.approx((1 + run.escape_level) * ac.LOOKAHEAD_STEP)
    assert levels == [*range(faf.ESCAPE_MAX_LEVEL + 1), faf.ESCAPE_MAX_LEVEL]
    run.monitor.best_at = run.escape_mark + 1  # progress after the last escape
    faf._search_escape(run, 0)
    assert run.escape_level == 0


def test_obstacle_aware_docking_and_engulfment():
    from planners.faf import target_connector
    from planners.obstacles import ObstacleField

    # A pair; the goal is east. Module 1's east connector (0) is the closest, but a box sits where a
    # module docked there would be: with obstacle awareness the next connector is chosen.
    box = np.array([[4.6, -0.2], [5.0, -0.2], [5.0, 0.2], [4.6, 0.2]])
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]), ObstacleField([box]))
    goal = np.array([30.0, 0.0])
    assert target_connector(col, 1, goal, mover=0) == 0
    assert target_connector(col, 1, goal, mover=0, obstacle_aware=True) in (1, 11)
    # A ring of eight modules round an obstacle engulfs it, also with gaps of 0.5 R between them
    # (no module passes); opened by one module (a gap of 1.7 R) it does not.
    unit_ring = np.array([[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])
    box = ObstacleField([np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])])
    touching = unit_ring / np.sin(np.pi / 8)
    assert box.enclosed_by(touching) == [0]
    assert box.enclosed_by(unit_ring * 1.25 / np.sin(np.pi / 8)) == [0]
    assert box.enclosed_by(np.delete(touching, 3, axis=0)) == []


_BUDGETS = {
    "oracle": {"state_cap": 200},
    "oracle-h0": {"state_cap": 200},
    "astar": {"state_cap": 200, "max_moves": 40},
}


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(3, 10),
    density=st.floats(0.0, 0.06),
    seed=st.integers(0, 10_000),
    name=st.sampled_from(("oracle", "oracle-h0", "astar", "faf0", "faf1", "faf1-i", "faf1-ii")),
    plan_seed=st.integers(0, 99),
)
def test_property_every_planner_legal_with_a_reason_and_bounded_visits(n, density, seed, name, plan_seed):
    """Issue 33: random connected layouts among random obstacles, every planner with a move cap.
    The plan passes the project's own rule checker (planners.plan.parse_plan replays every move
    through Collective.block_reason), a run that does not converge names its stop kind, and no
    configuration is visited more often than the watch's bound (tabu mode, the default)."""
    from collections import Counter

    from hypothesis import assume

    from planners.astar import config_key
    from planners.errors import ScenarioError
    from planners.plan import parse_plan, plan_to_json
    from planners.progress import STOP_KINDS, stop_kind
    from planners.scenarios import ts4

    try:
        sc = ts4(n, density, np.random.default_rng(seed))
    except ScenarioError:  # a density the generator cannot place for this draw: not a layout
        assume(False)
    res = get_planner(name)(sc, seed=plan_seed, **_BUDGETS.get(name, {"max_moves": 80}))
    parse_plan(plan_to_json(sc, res))  # raises PlanError on an illegal move
    assert res.converged or stop_kind(res.gave_up) in STOP_KINDS, res.gave_up
    if not name.startswith("oracle"):
        visits = Counter(config_key(c) for c in res.centers)
        assert not visits or max(visits.values()) <= WatchParams().visit_bound


def test_astar_passes_penalised_states_it_may_not_avoid():
    """planners.astar.astar (issue 33): configurations in ``avoid`` are a wall (the search is
    exhausted when every child is one), those in ``penalise`` are entered at ``penalty`` extra."""
    from functools import partial

    from planners.astar import astar, config_key, h_com

    col = ts1(4).collective()
    goal = np.array([40.0, 0.0])
    d0 = float(np.hypot(*(col.centers.mean(axis=0) - goal)))
    kids = set()
    for mv in col.legal_moves():
        c = col.centers.copy()
        c[mv.module] = col.projected_center(mv)
        kids.add(config_key(c))

    def is_goal(centers):
        return float(np.hypot(*(centers.mean(axis=0) - goal))) <= d0 - 0.5 and config_key(centers) not in kids

    walled = astar(col.copy(), goal, partial(h_com, scale=0.7), is_goal, state_cap=5000, avoid=kids)
    assert not walled.found and walled.reason.startswith("search exhausted")
    through = astar(col.copy(), goal, partial(h_com, scale=0.7), is_goal, state_cap=5000, penalise=kids, penalty=4.0)
    assert through.found and len(through.moves) >= 2


def test_tabu_escape_boxed_in_passes_through_tabu_states():
    """Issue 33: when every move of the current configuration enters a tabu one, the search
    outside the tabu set is exhausted; the aspiration search passes through tabu states (each at
    most ``visit_bound`` times) to a better non-tabu configuration. With ``aspiration=0`` the run
    stops as live-locked, as before."""
    from planners import faf
    from planners.plan import Trace
    from planners.progress import RunMonitor, stop_kind

    sc = ts1(6)
    goal = np.asarray(sc.goal, dtype=float)
    for aspiration in (2, 0):
        run = faf._Run(Trace(sc.collective()), goal, 2.0, 1000, RunMonitor(WatchParams(aspiration=aspiration), goal))
        col = run.col
        run.monitor.add_tabu([col.after(mv, check=False).centers for mv in col.legal_moves()])
        assert all(run.tabu_hit(mv) for mv in col.legal_moves())
        d0 = float(np.hypot(*(col.centers.mean(axis=0) - goal)))
        out = faf._tabu_escape(run, d0 + run.monitor.params.min_gain_R)
        if aspiration:
            assert out is None and run.stats.aspiration_escapes == 1 and len(run.trace.moves) >= 2
            assert float(np.hypot(*(col.centers.mean(axis=0) - goal))) <= d0
            assert not run.monitor.is_tabu(col.centers)
        else:
            assert stop_kind(out) == "live-lock" and not run.trace.moves


def test_escapes_keep_within_their_wall_time_bound():
    """Issue 33: with the optional wall-time bound ``watch.escape_s`` (not the default), the
    escape's searches end ESCAPE_MARGIN_S before it so that the whole escape (moves made included)
    keeps within it."""
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 10000)
    res = plan_faf1(sc, seed=6, max_moves=600, watch=WatchParams(escape_s=0.25))
    assert res.timing["escapes"] > 0
    # within the bound, with 0.15 s for a loaded CI machine's stalls; a bound per search instead of
    # per escape (the previous code) gives up to twice it
    assert res.timing["escape_max_s"] <= 0.25 + 0.15


def test_escapes_do_not_depend_on_the_clock(monkeypatch):
    """Issue 33: escapes are bounded in states, not seconds, so a plan does not depend on the
    machine's speed: with a clock that runs a second per reading (a machine thousands of times
    slower), and no run time limit, the same moves are planned. The run's time limit alone reads
    the clock (its last-resort stop)."""
    import types

    import planners.astar as astar_mod
    import planners.faf as faf
    import planners.progress as progress
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 10000)
    watch = WatchParams(time_limit_s=0.0)
    fast = plan_faf1(sc, seed=0, watch=watch)
    assert fast.converged and fast.timing["escapes"] > 0  # the plan makes escapes
    ticks = iter(range(10**9))
    slow_clock = types.SimpleNamespace(monotonic=lambda: float(next(ticks)))
    for mod in (astar_mod, faf, progress):
        monkeypatch.setattr(mod, "time", slow_clock)
    slow = plan_faf1(sc, seed=0, watch=watch)
    assert slow.moves == fast.moves
    # the run's time limit does stop a run on that clock, with its reason
    limited = plan_faf1(sc, seed=0, watch=WatchParams(time_limit_s=1000.0))
    assert not limited.converged and limited.gave_up.startswith("time limit:")


def test_escape_searches_share_one_budget_in_states(monkeypatch):
    """Issue 33: all the searches of one escape (recovery's search escape, the tabu escape and its
    aspiration search) together evaluate at most ``watch.escape_budget`` states (one more per
    search: a search stops on the state past its cap), and the bound is reached."""
    import planners.faf as faf
    from planners.scenarios import ts4_seeded

    spent: dict[int, int] = {}
    made: list[faf._Budget] = []
    real_init = faf._Budget.__init__
    real_spend = faf._Budget.spend

    def init(self, left):
        real_init(self, left)
        made.append(self)

    def spend(self, evaluated):
        spent[id(self)] = spent.get(id(self), 0) + evaluated
        real_spend(self, evaluated)

    monkeypatch.setattr(faf._Budget, "__init__", init)
    monkeypatch.setattr(faf._Budget, "spend", spend)
    budget = 300
    sc = ts4_seeded(10, 0.04, 10000)
    res = plan_faf1(sc, seed=6, max_moves=600, watch=WatchParams(escape_budget=budget, time_limit_s=0.0))
    replay(sc, res)
    assert made and res.timing["escapes"] > 0
    assert max(spent.values()) <= budget + 4  # at most four searches per escape
    assert max(spent.values()) >= budget  # some escape used its whole budget


def test_faf1_legs_see_obstacles_in_clutter(monkeypatch):
    """Issue 33: with recovery, faf1 projects a leg's two sequences seeing obstacles when there are
    any (one an obstacle intercepts ranks after a free one), which keeps TS4 chains from hooking
    round an obstacle (layout 10000, seed 12: a time-limit stop before, wedged round the triangle);
    without obstacles, and by the paper's rules, legs are projected as before."""
    import sys

    import planners.faf as faf
    from planners.registry import published_kwargs
    from planners.scenarios import ts4_seeded

    seen: list[bool] = []
    real = faf.plan_sequences

    def spy(*args, detect_obstacles=False, **kw):
        if sys._getframe(1).f_code.co_name == "plan_faf1":  # a leg's projection (step 3)
            seen.append(detect_obstacles)
        return real(*args, detect_obstacles=detect_obstacles, **kw)

    monkeypatch.setattr(faf, "plan_sequences", spy)
    sc = ts4_seeded(10, 0.04, 10000)
    res = plan_faf1(sc, seed=12)
    replay(sc, res)
    assert res.converged, res.gave_up
    assert seen and all(seen)
    seen.clear()
    plan_faf1(ts1(6), seed=0, max_moves=50)
    plan_faf1(sc, seed=12, max_moves=50, **published_kwargs("faf1"))
    assert seen and not any(seen)


def test_in_slot_needs_obstacles_on_opposite_sides_within_a_diameter():
    """Issue 33: a module's position is a slot when obstacles on opposite sides each leave less
    than a module's diameter (faf.SLOT_GAP) free next to its disc."""
    from planners.faf import SLOT_GAP, in_slot

    def box(x0, x1):
        return [[x0, -1.0], [x1, -1.0], [x1, 1.0], [x0, 1.0]]

    def col_with(obstacles):
        return Scenario(np.array([[0.0, 5.0], [2 * R * 0.9905, 5.0]]), np.array([0.0, 20.0]), obstacles).collective()

    edge = R + 0.9 * SLOT_GAP  # the obstacle's edge this far from the centre: a gap under SLOT_GAP
    centre = np.array([0.0, 0.0])
    assert in_slot(col_with([box(edge, edge + 1), box(-edge - 1, -edge)]), centre)
    wide = R + 1.1 * SLOT_GAP
    assert not in_slot(col_with([box(edge, edge + 1), box(-wide - 1, -wide)]), centre)
    assert not in_slot(col_with([box(edge, edge + 1), box(edge + 2, edge + 3)]), centre)  # one side
    assert not in_slot(col_with([]), centre)


def test_faf1_legs_stop_before_a_slot():
    """Issue 33: with recovery, no leg of faf1 moves a module into a slot (the TS4 trap: a chain
    threaded between the obstacles at (7.9, 6.7) and (12.9, 5.6), the rest wound round the latter;
    fresh seeds 22 and 32 ended there, by the time limit and as a live-lock)."""
    from planners.faf import in_slot
    from planners.scenarios import ts4_seeded

    sc = ts4_seeded(10, 0.04, 10000)
    for seed in (22, 32):
        res = plan_faf1(sc, seed=seed)
        replay(sc, res)
        assert res.converged, (seed, res.gave_up)
        assert res.stats["slot_stops"] > 0
    # legs only: the plan's moves into a slot are none of a leg's (escapes and random moves may)
    col = sc.collective()
    into = sum(in_slot(col, c[mv.module]) for mv, c in zip(res.moves, res.centers, strict=True))
    assert into <= res.stats["random_moves"] + res.stats["escape_moves"] + res.stats["forced_random_moves"]

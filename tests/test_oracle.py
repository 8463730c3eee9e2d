"""The Oracle planner (paper 5.1) and the A* core."""

from __future__ import annotations

import numpy as np
import pytest

from planners.astar import config_key, redundancy_penalty
from planners.oracle import plan_oracle
from planners.plan import effective_branching_factor
from planners.scenarios import Scenario, double_row, ts1
from planners.world import Collective


def _replay_legal(sc, result):
    col = sc.collective()
    for mv, centers in zip(result.moves, result.centers, strict=False):
        assert col.block_reason(mv) is None, mv
        col.apply(mv)
        assert np.allclose(col.centers, centers)
    return col


def test_oracle_reaches_goal_on_ts1_with_its_default_budget():
    """The default budget (7000 expanded states, planners.astar.ORACLE_CAP_ON) must reach TS1's goal;
    7000 evaluated states, the other reading of the paper, does not."""
    sc = ts1(10)
    res = plan_oracle(sc)
    assert res.params["state_cap"] == 7000 and res.params["cap_on"] == "expanded"
    assert res.converged and res.gave_up is None
    assert res.stats["expansions"] < 7000 < res.evaluated_states  # 7000 evaluated would stop it short
    short = plan_oracle(sc, cap_on="evaluated")
    assert not short.converged and short.gave_up.startswith("state cap:")
    col = _replay_legal(sc, res)
    assert np.hypot(*(col.com() - sc.goal)) <= 2.0
    # one move shifts the COM by at most 4 sin(15 deg) / N: a lower bound on the plan length
    assert len(res.moves) >= (20.0 - 2.0) / (4 * np.sin(np.radians(15)) / 10)
    assert 1.0 < res.effective_branching < 1.1


def test_oracle_near_goal_and_state_cap():
    mods = double_row(10)
    sc = Scenario(mods, mods.mean(axis=0) + np.array([3.0, 3.0]), [], "near")
    res = plan_oracle(sc)
    assert res.converged and len(res.moves) > 0
    capped = plan_oracle(ts1(10), state_cap=50, cap_on="evaluated")
    assert not capped.converged and "state cap" in capped.gave_up
    assert capped.evaluated_states <= 50 + 20  # stops within one expansion of the cap
    capped = plan_oracle(ts1(10), state_cap=50, cap_on="expanded")
    assert not capped.converged and capped.gave_up.startswith("state cap: 50 expanded")
    assert capped.stats["expansions"] == 51
    with pytest.raises(ValueError, match="cap_on"):
        plan_oracle(ts1(4), cap_on="generated")


def test_h0_needs_more_states_than_h1():
    mods = double_row(10)
    sc = Scenario(mods, mods.mean(axis=0) + np.array([3.0, 3.0]), [], "near")
    h1 = plan_oracle(sc, heuristic="h1", state_cap=20000)
    h0 = plan_oracle(sc, heuristic="h0", state_cap=3000)
    assert h1.converged
    assert h0.evaluated_states > h1.evaluated_states


def test_anonymous_duplicate_key():
    c = double_row(10)
    perm = c[np.random.default_rng(0).permutation(10)]
    assert config_key(c) == config_key(perm)
    moved = c.copy()
    moved[0] += 1.0
    assert config_key(c) != config_key(moved)


def test_redundancy_penalty_eq4():
    assert redundancy_penalty(np.array([1, 2, 3, 3, 3, 1]), alpha=2) == 2 * (2 + 1 + 2)
    assert redundancy_penalty(np.array([1, 2, 1]), alpha=1) == 2  # N < 6: chain ends only
    assert redundancy_penalty(np.array([1, 2, 3, 3, 3, 1]), alpha=0) == 0


def test_effective_branching_factor():
    # 1 + 2 + 4 + 8 = 15
    assert effective_branching_factor(15, 3) == pytest.approx(2.0)
    assert effective_branching_factor(4, 3) == pytest.approx(1.0)
    b = effective_branching_factor(7294, 223)
    assert sum(b**k for k in range(224)) == pytest.approx(7294, rel=1e-6)


def test_oracle_is_deterministic():
    mods = double_row(10)
    sc = Scenario(mods, mods.mean(axis=0) + np.array([3.0, 3.0]), [], "near")
    a, b = plan_oracle(sc), plan_oracle(sc)
    assert a.moves == b.moves and a.evaluated_states == b.evaluated_states
    assert Collective(mods).n == 10

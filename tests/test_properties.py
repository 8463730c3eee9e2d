"""Property tests (hypothesis): every move any planner emits is legal, on random scenarios."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from planners.geometry import COLLISION_DIST
from planners.registry import PLANNER_NAMES, get_planner
from planners.scenarios import ts2, ts3

SMALL_BUDGET = {
    "oracle": {"state_cap": 300},
    "oracle-h0": {"state_cap": 300},
    "astar": {"state_cap": 200, "max_moves": 40},
}


def _check_plan(sc, result):
    col = sc.collective()
    assert len(result.centers) == len(result.moves)
    for mv, centers in zip(result.moves, result.centers, strict=False):
        assert col.block_reason(mv) is None, (mv, col.block_reason(mv))
        col.apply(mv)
        assert np.allclose(col.centers, centers, atol=1e-6)
        assert col.is_connected()
        assert pdist(col.centers).min() >= COLLISION_DIST - 1e-9
        for c in col.centers:
            assert col.obstacles.overlapping_disc(c) is None


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PLANNER_NAMES), st.integers(3, 12), st.integers(0, 10_000))
def test_moves_legal_on_random_ts2(planner, n, seed):
    sc = ts2(n, seed)
    kwargs = SMALL_BUDGET.get(planner, {"max_moves": 60})
    _check_plan(sc, get_planner(planner)(sc, seed=seed, **kwargs))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PLANNER_NAMES), st.integers(0, 10_000))
def test_moves_legal_on_random_ts3(planner, seed):
    sc = ts3(10, seed)
    kwargs = SMALL_BUDGET.get(planner, {"max_moves": 60})
    _check_plan(sc, get_planner(planner)(sc, seed=seed, **kwargs))

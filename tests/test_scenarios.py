"""Scenarios TS1-TS3, scenario files and the refusal of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planners.errors import ScenarioError
from planners.geometry import R
from planners.scenarios import Scenario, load_scenario, make_scenario, save_scenario, ts1, ts2, ts3


def test_ts1_double_row_goal_20R():
    sc = ts1(10)
    assert sc.n == 10
    assert np.hypot(*(sc.goal - sc.modules.mean(axis=0))) == pytest.approx(20.0)
    sc.validate()


@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_any_n(n):
    for sc in (ts1(n), ts2(n, seed=n), ts3(n, seed=n)):
        assert sc.n == n
        sc.validate()


def test_ts2_seeded_and_connected():
    a, b, c = ts2(10, 4), ts2(10, 4), ts2(10, 5)
    assert np.array_equal(a.modules, b.modules)
    assert not np.array_equal(a.modules, c.modules)
    # the original's random walk: consecutive modules touch at botDiam
    d = np.hypot(*np.diff(a.modules, axis=0).T)
    assert np.allclose(d, 208 / 105)


def test_ts3_obstacles_between_start_and_goal():
    sc = ts3(10, seed=2)
    assert len(sc.obstacles) == 5
    for poly in sc.obstacles:
        assert len(poly) == 12
        assert np.all(poly[:, 1] <= sc.goal[1]) and np.all(poly[:, 1] >= sc.modules.mean(axis=0)[1])
        assert np.min(np.hypot(*(poly[:, None, :] - sc.modules[None]).transpose(2, 0, 1))) >= 1.5 * 208 / 105


def test_configuration_1_loads(tmp_path):
    from tests.conftest import DATA

    sc = load_scenario(DATA / "configuration_1.json")
    assert sc.n == 10
    path = tmp_path / "round.json"
    save_scenario(sc, path)
    again = load_scenario(path)
    assert np.allclose(again.modules, sc.modules) and np.allclose(again.goal, sc.goal)


BAD = {
    "overlap": ({"modules": [[0, 0], [0.5, 0]], "goal": [9, 9]}, "overlap"),
    "disconnected": ({"modules": [[0, 0], [5, 0]], "goal": [9, 9]}, "not connected"),
    "goal_in_obstacle": (
        {"modules": [[0, 0], [2, 0]], "goal": [5, 5], "obstacles": [[[4, 4], [6, 4], [6, 6], [4, 6]]]},
        "inside obstacle",
    ),
    "one_module": ({"modules": [[0, 0]], "goal": [9, 9]}, "at least 2 modules"),
    "nan": ({"modules": [[0, 0], [2, float("nan")]], "goal": [9, 9]}, "non-finite"),
    "no_modules_key": ({"goal": [9, 9]}, "missing 'modules'"),
    "bad_obstacle": ({"modules": [[0, 0], [2, 0]], "goal": [9, 9], "obstacles": [[[1, 1], [2, 2]]]}, "obstacle 0"),
    "module_in_obstacle": (
        {"modules": [[0, 0], [2, 0]], "goal": [9, 9], "obstacles": [[[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5]]]},
        "overlaps obstacle",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenarios_refused(tmp_path, case):
    obj, words = BAD[case]
    path = tmp_path / f"{case}.json"
    path.write_text(json.dumps(obj))
    with pytest.raises(ScenarioError, match=words):
        load_scenario(path)


def test_malformed_json_refused(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"modules": [[0, 0], [2, 0]')
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(path)


def test_make_scenario_kinds():
    assert make_scenario("ts1").n == 10
    assert make_scenario("ts2", 12, seed=3).n == 12
    with pytest.raises(ScenarioError):
        make_scenario("ts1", 1)
    assert isinstance(make_scenario("ts3", 10, 1), Scenario)


# ------------------------------------------------------------------ TS4 clutter
def test_ts4_clutter_density_and_clearances():
    from shapely.geometry import Point, Polygon

    from planners.scenarios import ClutterParams, ts4

    params = ClutterParams()
    for density in (0.02, 0.05):
        sc = ts4(10, density, np.random.default_rng(7)).validate()
        com = sc.modules.mean(axis=0)
        length = float(np.hypot(*(sc.goal - com)))
        shapes = [Polygon(p) for p in sc.obstacles]
        covered = sum(s.area for s in shapes) / (length * params.corridor_width_R)
        # placing stops at the first obstacle that reaches the density
        assert density <= covered < density + max(s.area for s in shapes) / (length * params.corridor_width_R)
        for i, s in enumerate(shapes):
            assert s.is_valid and s.convex_hull.area == pytest.approx(s.area)
            assert s.distance(Point(*sc.goal)) >= params.goal_clearance_R
            assert min(s.distance(Point(*m)) for m in sc.modules) >= R + params.start_gap_R
            assert all(s.distance(t) >= params.obstacle_gap_R for t in shapes[i + 1 :])
    more = ts4(10, 0.05, np.random.default_rng(7))
    assert len(more.obstacles) > len(ts4(10, 0.02, np.random.default_rng(7)).obstacles)


def test_ts4_is_seeded_by_an_explicit_generator():
    from planners.scenarios import ts4, ts4_seeded

    a, b = ts4(10, 0.03, np.random.default_rng(3)), ts4_seeded(10, 0.03, 3)
    assert len(a.obstacles) == len(b.obstacles)
    assert all(np.array_equal(p, q) for p, q in zip(a.obstacles, b.obstacles, strict=True))
    assert not all(np.array_equal(p, q) for p, q in zip(a.obstacles, ts4_seeded(10, 0.03, 4).obstacles, strict=False))
    with pytest.raises(TypeError, match="Generator"):
        ts4(10, 0.03, 3)
    assert make_scenario("ts4", seed=3, density=0.03).name == "ts4-n10-d0.03-s3"
    with pytest.raises(ScenarioError, match="ts4 only"):
        make_scenario("ts1", density=0.03)


def test_ts4_unreachable_density_is_refused():
    from planners.scenarios import ClutterParams, ts4

    with pytest.raises(ScenarioError, match="not reachable"):
        ts4(10, 0.5, np.random.default_rng(0), ClutterParams(max_tries=30))
    with pytest.raises(ScenarioError, match="density"):
        ts4(10, 1.5, np.random.default_rng(0))


def test_coordinates_beyond_the_range_are_refused():
    """A goal or module 1e302 R away is finite but overflows distances and the plan file: refused."""
    from planners.scenarios import MAX_COORD_R, validate_scenario

    sc = ts1(4)
    validate_scenario(Scenario(sc.modules, np.array([MAX_COORD_R / 2, 0.0]), [], "far"))
    with pytest.raises(ScenarioError, match="the goal has a coordinate 1.8e\\+302 R beyond"):
        validate_scenario(Scenario(sc.modules, np.array([1.8e302, 0.0]), [], "too far"))
    box = np.array([[3e6, 0.0], [3e6 + 1, 0.0], [3e6, 1.0]])
    with pytest.raises(ScenarioError, match="obstacle 0 has a coordinate"):
        validate_scenario(Scenario(sc.modules, sc.goal, [box], "far box"))

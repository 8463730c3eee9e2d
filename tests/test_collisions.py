"""The exact swept-disc obstacle test (planners.obstacles, planners.geometry.arc_segment_distance).

Checked against an independent reference: shapely distances of densely sampled points of the arc.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon

from planners.geometry import STEP_RAD, R, arc_segment_distance
from planners.obstacles import TOUCH_TOL, ObstacleField
from planners.registry import PLANNER_NAMES, get_planner
from planners.scenarios import ts3, ts4_seeded
from planners.world import CCW, CW, Collective, Move

coord = st.floats(-6.0, 6.0, allow_nan=False)
SAMPLES = 2049
"""Arc samples of the reference, 5.1e-4 R apart on a 30-degree arc of radius 2R. The distance to a
fixed set is 1-Lipschitz along the arc, so the sampled minimum exceeds the true one by at most half
a spacing (2.6e-4 R; much less near a smooth minimum, but a crossing is not smooth)."""
HALF_SPACING = 2 * R * STEP_RAD / (SAMPLES - 1) / 2


def arc_samples(center, radius, a0, a1, n=SAMPLES) -> np.ndarray:
    t = np.linspace(a0, a1, n)
    return np.asarray(center) + radius * np.stack([np.cos(t), np.sin(t)], axis=1)


# shapely warns on a near-degenerate segment (its reference distances stay finite: a NaN would reach
# the minimum and fail both assertions)
@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:invalid value encountered in distance:RuntimeWarning")
@settings(max_examples=200, deadline=None)
@given(
    cx=coord, cy=coord, a0=st.floats(-7, 7), sense=st.sampled_from([CW, CCW]), ax=coord, ay=coord, bx=coord, by=coord
)
def test_arc_segment_distance_matches_a_dense_reference(cx, cy, a0, sense, ax, ay, bx, by):
    a1 = a0 - sense * STEP_RAD
    exact = arc_segment_distance((cx, cy), 2 * R, a0, a1, [(ax, ay, bx, by)])
    pts = arc_samples((cx, cy), 2 * R, a0, a1)
    seg = LineString([(ax, ay), (bx, by)]) if (ax, ay) != (bx, by) else shapely.Point(ax, ay)
    sampled = float(shapely.distance(shapely.points(pts), seg).min())
    # never above the sampled distance (it misses no collision), below it by at most the sampling error
    assert exact <= sampled + 1e-9
    assert exact >= sampled - HALF_SPACING - 1e-9


def test_upper_and_early_stop_only_shorten_the_scan():
    segs = [(3.0, -1.0, 3.0, 1.0), (0.0, 5.0, 1.0, 5.0)]
    full = arc_segment_distance((0.0, 0.0), 2.0, -0.3, 0.3, segs)
    assert full == np.float64(1.0) or math.isclose(full, 1.0, abs_tol=1e-12)
    assert arc_segment_distance((0.0, 0.0), 2.0, -0.3, 0.3, segs, upper=0.5) == 0.5
    assert arc_segment_distance((0.0, 0.0), 2.0, -0.3, 0.3, segs, upper=1.5) == full


def test_a_vertex_between_polygonised_points_blocks_the_move():
    """A vertex 0.005 R inside the true swept disc, midway between the 9 arc points and the buffer
    segments the old polygonised test used, must block the move (the old test missed such hits)."""
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))
    mv = Move(1, 0, CW)
    a0, a1 = col._arc(mv)
    mid = (a0 + a1) / 2 + STEP_RAD / 16
    tip = (2 * R + R - 0.005) * np.array([math.cos(mid), math.sin(mid)])
    out = tip * 1.8
    side = np.array([-tip[1], tip[0]]) * 0.3
    wedge = np.array([tip, out + side, out - side])
    blocked = Collective(col.centers, ObstacleField([wedge]))
    assert blocked.block_reason(mv) == "collision with an obstacle along the path"
    tip2 = (2 * R + R + 0.005) * np.array([math.cos(mid), math.sin(mid)])
    clear = Collective(col.centers, ObstacleField([np.array([tip2, 1.8 * tip2 + side, 1.8 * tip2 - side])]))
    assert clear.block_reason(mv) is None


def test_touching_is_allowed_overlap_is_not():
    # A wall tangent to the mover's disc at its end position: touching (distance exactly R) is legal,
    # 1e-6 R closer is a collision.
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))
    mv = Move(1, 0, CCW)
    end = col.projected_center(mv)
    for gap, legal in ((0.0, True), (-1e-6, False)):
        y = end[1] + R + gap
        wall = np.array([[-5.0, y], [5.0, y], [5.0, y + 1.0], [-5.0, y + 1.0]])
        c = Collective(col.centers, ObstacleField([wall]))
        assert (c.block_reason(mv) is None) is legal, gap


def test_arc_inside_a_large_obstacle_is_a_collision():
    field = ObstacleField([np.array([[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]])])
    d, which = field.sweep_distance(np.zeros(2), 0.0, -STEP_RAD)
    assert d == 0.0 and which == 0
    assert field.overlapping_disc(np.zeros(2)) == 0


def _plan_clearances(sc, result) -> tuple[float, float]:
    """Smallest distance, over every emitted move, from the swept centre arc (sampled) and from the
    resting centres to any obstacle (shapely, 0 inside): an independent check of the exact test."""
    col = sc.collective()
    shapes = [Polygon(p) for p in sc.obstacles]
    sweep_min = rest_min = math.inf
    for mv in result.moves:
        a0, a1 = col._arc(mv)
        pts = shapely.points(arc_samples(col.centers[mv.pivot], 2 * R, a0, a1, 513))
        for shp in shapes:
            sweep_min = min(sweep_min, float(shapely.distance(pts, shp).min()))
        col.apply(mv)
        for shp in shapes:
            rest_min = min(rest_min, float(shapely.distance(shapely.points(col.centers), shp).min()))
    return sweep_min, rest_min


SMALL = {
    "oracle": {"state_cap": 40},
    "oracle-h0": {"state_cap": 40},
    "astar": {"state_cap": 150, "max_moves": 30, "run_state_budget": 3000},
}


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(planner=st.sampled_from(PLANNER_NAMES), seed=st.integers(0, 10_000), clutter=st.booleans())
def test_no_emitted_move_brings_a_module_into_an_obstacle(planner, seed, clutter):
    """Property (issue 16): no emitted move brings a module (disc of radius R) within 1e-6 R of an
    obstacle's interior, along its swept path or at rest, on TS3 and TS4 clutter scenarios."""
    sc = ts4_seeded(10, 0.04, seed) if clutter else ts3(10, seed)
    res = get_planner(planner)(sc, seed=seed, **SMALL.get(planner, {"max_moves": 60}))
    sweep_min, rest_min = _plan_clearances(sc, res)
    assert sweep_min >= R - 1e-6, (planner, seed, sweep_min)
    assert rest_min >= R - 1e-6


def test_touch_tolerance_is_far_below_the_property_tolerance():
    assert 0 < TOUCH_TOL < 1e-6

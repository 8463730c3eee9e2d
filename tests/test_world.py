"""Unit tests of the kinematic rules (paper 4.1, SPEC 2-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.geometry import STEP_RAD
from planners.obstacles import ObstacleField
from planners.scenarios import double_row
from planners.world import CCW, CW, Collective, Move


def test_configuration_1_connection_table(config1, config1_centers):
    col = Collective(config1_centers)
    for i, rec in enumerate(config1["modules"]):
        expected = [k - 1 for k in rec["connected_module_at_position"]]  # 1-based, 0 = free -> -1
        assert col.nb[i].tolist() == expected, f"module {i}"


def test_configuration_1_movable_modules_and_codes(config1, config1_centers):
    col = Collective(config1_centers)
    derived = config1["derived"]
    assert col.movable().astype(int).tolist() == derived["initial_canMove_no_obstacles"]
    codes = col.transition_codes()
    for i in range(10):
        assert codes[i].tolist() == derived["initial_transitions_no_obstacles"][str(i + 1)], f"module {i}"
    assert len(col.legal_moves()) == derived["oracle_root_children"] == 8


def test_chain_interior_blocked_by_connectivity(config1_centers):
    col = Collective(config1_centers)
    # SPEC 9: modules 4-9 (1-based) of the chain cannot move; here 3..8.
    for i in range(3, 9):
        assert col.moves_of(i) == []
    assert col.articulation_points()[3:9].any()


def test_double_row_has_twenty_children_and_3_4_connections(fixed_configs):
    col = Collective(double_row(10))
    assert len(col.legal_moves()) == 20  # paper section 5: "twenty children"
    assert col.degrees().mean() == pytest.approx(3.4)
    assert col.degrees().tolist() == fixed_configs["5x2"]["connections_per_module"]


def test_3x4_cluster_children(fixed_configs):
    col = Collective(np.array(fixed_configs["3x4"]["centers_after_recentering"]))
    assert len(col.legal_moves()) == fixed_configs["3x4"]["oracle_root_children"] == 14
    assert {3, 4, 7} == {i for i in range(10) if not col.moves_of(i)}


def _pair() -> Collective:
    # mover 1 east of pivot 0, touching at the mover's connector 6 (west)
    return Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))


@pytest.mark.parametrize("direction, expected_angle", [(CW, -30.0), (CCW, 30.0)])
def test_move_geometry_both_directions(direction, expected_angle):
    col = _pair()
    mv = Move(1, 0, direction)
    col.apply(mv)
    c = col.centers[1]
    assert np.hypot(*c) == pytest.approx(2.0)
    assert math.degrees(math.atan2(c[1], c[0])) == pytest.approx(expected_angle)
    # magnet-ID map, Eq. 3: CW shifts by +1, CCW by -1; orientation turns by -/+ 30 degrees
    assert col.id_at[1].tolist() == [(k + direction) % 12 for k in range(12)]
    assert col.orientation(1) == pytest.approx((-direction * STEP_RAD) % (2 * math.pi))
    # still connected to the pivot at the opposite connectors
    q = col.pivot_connector(0, 1)
    assert col.nb[1, (q + 6) % 12] == 0


def test_twelve_moves_orbit_back_home():
    col = _pair()
    for _ in range(12):
        col.apply(Move(1, 0, CCW))
    assert col.centers[1] == pytest.approx([2.0, 0.0], abs=1e-9)
    assert col.id_at[1].tolist() == list(range(12))


def test_leading_side_connection_blocks_direction():
    # 0 at origin, 1 east of it, 2 north-east of 0 and touching both: 1 moving CCW about 0
    # would run into 2, which is also its neighbour on the leading side.
    c = np.array([[0.0, 0.0], [2.0, 0.0], [2 * math.cos(math.pi / 3), 2 * math.sin(math.pi / 3)]])
    col = Collective(c)
    assert col.nb[1, 4] == 2  # 2 sits at 120 degrees from 1
    assert "leading side" in col.block_reason(Move(1, 0, CCW))
    assert col.block_reason(Move(1, 0, CW)) is None


def test_connectivity_preservation():
    # a straight chain 0-1-2: the middle module would split it
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]]))
    assert "split" in col.block_reason(Move(1, 0, CW))
    assert col.block_reason(Move(2, 1, CW)) is None
    # after every legal move the collective stays connected
    rng = np.random.default_rng(3)
    col = Collective(double_row(10))
    for _ in range(60):
        moves = col.legal_moves()
        col.apply(moves[rng.integers(len(moves))])
        assert col.is_connected()


def test_collision_with_module_along_path():
    # Part of a TS2-style random configuration (neighbours at botDiam = 1.981): module 0 orbiting
    # module 1 CW would end 1.9645 R from module 2, which is not one of its neighbours.
    c = np.array([[0.0, 0.0], [-1.7156, 0.9905], [-0.7251, -2.706], [-2.4406, -1.7156], [-3.4311, 0.0]])
    col = Collective(c)
    assert col.is_connected()
    assert 2 not in col.neighbours(0)
    assert col.block_reason(Move(0, 1, CW)) == "collision with a module along the path"
    end = col.projected_center(Move(0, 1, CW))
    assert np.hypot(*(end - c[2])) < 1.9715
    # without module 2 (and the chain through it) the same move is free
    assert Collective(c[[0, 1, 4]]).block_reason(Move(0, 1, CW)) is None


def test_collision_with_obstacle_along_path():
    square = np.array([[1.3, -2.6], [2.3, -2.6], [2.3, -1.6], [1.3, -1.6]])
    free = _pair()
    assert free.block_reason(Move(1, 0, CW)) is None
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]), ObstacleField([square]))
    assert col.block_reason(Move(1, 0, CW)) == "collision with an obstacle along the path"
    assert col.block_reason(Move(1, 0, CCW)) is None  # the other way is clear


def test_hand_over_to_second_neighbour():
    # pivot 0; neighbour 2 of the pivot at -90 degrees; mover 1 at 0 degrees moves CW and
    # meets 2 after one step: it may not continue about 0 but may continue CW about 2.
    c = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, -2.0]])
    col = Collective(c)
    col.apply(Move(1, 0, CW))
    assert 2 in col.neighbours(1)
    assert "leading side" in col.block_reason(Move(1, 0, CW))
    assert col.block_reason(Move(1, 2, CW)) is None


def test_copy_is_independent():
    col = Collective(double_row(10))
    other = col.copy()
    other.apply(other.legal_moves()[0])
    assert not np.allclose(col.centers, other.centers)
    assert len(col.legal_moves()) == 20


def test_scalar_arc_distance_matches_vectorised():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from planners.geometry import distance_to_arc
    from planners.world import _arc_distance

    @settings(max_examples=200, deadline=None)
    @given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-7, 7), st.sampled_from([-1, 1]))
    def check(x, y, a0, d):
        a1 = a0 - d * math.pi / 6
        ref = distance_to_arc(np.array([[x, y]]), np.zeros(2), 2.0, a0, a1)[0]
        assert _arc_distance(x, y, 2.0, a0, a1) == pytest.approx(ref, abs=1e-9)

    check()


def test_local_cut_vertex_test_matches_tarjan():
    from planners.scenarios import ts2
    from planners.world import _articulation_points, _separates

    rng = np.random.default_rng(0)
    for seed in range(25):
        col = ts2(int(rng.integers(3, 60)), seed).collective()
        for _ in range(5):
            art = _articulation_points(col.nb)
            assert [_separates(col.nb, i) for i in range(col.n)] == art.tolist()
            moves = col.legal_moves()
            if not moves:
                break
            col.apply(moves[int(rng.integers(len(moves)))])


def test_forbidden_moves_are_refused_only_in_their_state():
    """Collective.forbidden (the executor's memory of physically failed moves): refused in the state
    it failed from, in copies of that state, and by the planners; legal again once the state changes."""
    from planners.registry import get_planner
    from planners.scenarios import ts1

    sc = ts1(4)
    first = get_planner("faf1")(sc, seed=0).moves[0]
    col = sc.collective()
    assert col.block_reason(first) is None
    key = col.state_key()
    sc.forbidden = {key: frozenset({first})}
    col = sc.collective()
    assert col.block_reason(first) == "failed physically from this state (executor)"
    assert col.copy().block_reason(first) is not None  # copies carry the memory
    assert first not in col.legal_moves()
    moved = None
    for other in col.legal_moves():  # another state in which ``first`` is legal: not refused there
        cand = col.after(other)
        if other.module != first.module and Collective(cand.centers).is_legal(first):
            moved = cand
            break
    assert moved is not None and moved.block_reason(first) is None
    replanned = get_planner("faf1")(sc, seed=0)
    assert replanned.moves and replanned.moves[0] != first
    assert Collective(col.centers).block_reason(first) is None  # no memory: legal

"""Physics-aware planning (issue 15, section 2): move classes, the shipped success table, the
experiment's quick variant, the planners' use of the table, and `donuts plan --physics`."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from donuts_mj.cli.main import main as donuts
from planners.astar import astar, config_key
from planners.astar_controller import plan_astar_controller
from planners.errors import PlanError
from planners.faf import plan_faf1
from planners.move_success import (
    P_FLOOR,
    ClassRate,
    LegWeigher,
    MoveClass,
    SuccessTable,
    all_classes,
    available_tables,
    expected_attempts,
    load_table,
    move_class,
    table_from_rows,
)
from planners.scenarios import make_scenario
from planners.world import CCW, CW, Collective, Move


def _at(angle_deg: float, centre=(0.0, 0.0)) -> list[float]:
    a = math.radians(angle_deg)
    return [centre[0] + 2 * math.cos(a), centre[1] + 2 * math.sin(a)]


def _table(rates: dict[str, tuple[int, int]], name: str = "toy") -> SuccessTable:
    rows = {MoveClass.parse(k): ClassRate(n, s, 0.0, 1.0) for k, (s, n) in rates.items()}
    n = sum(r.trials for r in rows.values())
    k = sum(r.successes for r in rows.values())
    return SuccessTable(name, rows, ClassRate(n, k, 0.0, 1.0))


def _uniform(p_successes: int = 19, trials: int = 20) -> SuccessTable:
    return _table({c.label: (p_successes, trials) for c in all_classes()})


# ------------------------------------------------------------------------------ classes
def test_class_of_a_lone_pair():
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))
    assert move_class(col, Move(1, 0, CCW)) == MoveClass(1, 1, 1, "ccw")
    assert move_class(col, Move(1, 0, CW)).label == "m1-p1-a1-cw"


def test_class_counts_the_pivots_bonds_and_the_arrival_contacts():
    # pivot 0 at the origin; mover 1 at -30 deg; module 2 at +60 deg touches the pivot only.
    # CCW takes the mover to 0 deg, next to module 2 (centres 2R apart): it arrives among two.
    col = Collective(np.array([[0.0, 0.0], _at(-30), _at(60)]))
    assert col.neighbours(1) == [0] and sorted(col.neighbours(0)) == [1, 2]
    assert move_class(col, Move(1, 0, CCW)) == MoveClass(1, 2, 2, "ccw")
    assert move_class(col, Move(1, 0, CW)) == MoveClass(1, 2, 1, "cw")  # away from module 2
    # a module touching the mover too: mover bonds 2 (module 3 at the mover's far side)
    m = np.array(_at(-30))
    col4 = Collective(np.array([[0.0, 0.0], _at(-30), _at(60), m + np.array(_at(-90))]))
    assert sorted(col4.neighbours(1)) == [0, 3]
    assert move_class(col4, Move(1, 0, CCW)).mover_bonds == 2


def test_class_caps_and_refuses_a_non_move():
    # a pivot surrounded by six modules: pivot bonds capped at 4
    col = Collective(np.array([[0.0, 0.0]] + [_at(60 * k) for k in range(6)]))
    assert move_class(col, Move(1, 0, CCW)).pivot_bonds == 4
    with pytest.raises(ValueError, match="does not touch"):
        move_class(Collective(np.array([[0.0, 0.0], [2.0, 0.0], [6.0, 0.0]])), Move(2, 0, CW))
    assert MoveClass.parse("m3-p4-a3-cw") == MoveClass(3, 4, 3, "cw")
    with pytest.raises(PlanError, match="not a move class"):
        MoveClass.parse("m1-p1-x")


# ------------------------------------------------------------------------------ the table
def test_the_shipped_table_loads_and_its_rates_lie_in_their_intervals():
    from donuts_mj.primitives.montecarlo import wilson_ci

    assert "gear-tuned" in available_tables()
    t = load_table("gear-tuned")
    assert t.profile == "gear-tuned" and len(t.rates) >= 20
    assert t.pooled.trials == sum(r.trials for r in t.rates.values())
    assert t.pooled.successes == sum(r.successes for r in t.rates.values())
    for cls, r in t.rates.items():
        assert cls in all_classes()
        assert 0 <= r.successes <= r.trials
        assert r.ci95_low - 1e-6 <= r.rate <= r.ci95_high + 1e-6, cls
        lo, hi = wilson_ci(r.successes, r.trials)
        assert (r.ci95_low, r.ci95_high) == pytest.approx((lo, hi), abs=1e-5), cls
    often = [r for r in t.rates.values() if r.trials >= 20]
    assert len(often) >= 25  # the classes that plans meet all have ~20 trials or more


def test_table_lookup_falls_back_to_the_mirror_class_then_the_pool():
    t = _table({"m1-p2-a1-cw": (10, 20), "m1-p2-a2-cw": (5, 10), "m1-p2-a2-ccw": (10, 10), "m2-p2-a1-cw": (1, 5)})
    assert t.class_success(MoveClass.parse("m1-p2-a1-cw")) == 0.5
    assert t.class_success(MoveClass.parse("m1-p2-a2-cw")) == 0.75  # with its mirror: 15 of 20
    assert t.class_success(MoveClass.parse("m2-p2-a1-cw")) == t.pooled.rate  # 5 trials only
    assert expected_attempts(0.5) == 2.0 and expected_attempts(0.0) == 1 / P_FLOOR


def test_bad_tables_are_one_line_errors():
    with pytest.raises(PlanError, match="no move-success table for profile 'nosuch'"):
        load_table("nosuch")
    with pytest.raises(PlanError, match="no move-success table"):
        load_table("../gear-tuned")
    with pytest.raises(PlanError, match="malformed"):
        table_from_rows("x", [{"class": "all", "trials": "3", "successes": "4", "ci95_low": "0", "ci95_high": "1"}])
    with pytest.raises(PlanError, match="no pooled row"):
        table_from_rows("x", [])


# ------------------------------------------------------------------------------ the planners
def test_physics_makes_astar_take_the_longer_but_surer_way():
    """Two modules; the goal is the mover two CCW steps on (A* tests the goal when a child is
    generated, so the costs steer the search only from the second step). With CCW moves predicted
    at 1/20 (20 expected attempts each) and CW at 20/20, A* with the table's step cost goes the
    long way round, CW only, at a cost below one CCW step; with unit costs it takes two CCW steps."""
    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))
    goal = Collective(np.array([[0.0, 0.0], _at(60)])).centers
    goal_key = config_key(goal)
    toy = _table({"m1-p1-a1-ccw": (1, 20), "m1-p1-a1-cw": (20, 20)})

    def run(step_cost):
        return astar(
            col.copy(),
            goal.mean(axis=0),
            lambda c, g: 0.0,
            lambda c: config_key(c) == goal_key,
            state_cap=100_000,
            step_cost=step_cost,
        )

    plain, weighed = run(None), run(toy.step_cost())
    assert plain.found and weighed.found
    assert [m.direction for m in plain.moves] == [CCW, CCW]
    assert len(weighed.moves) > 2 and all(m.direction == CW for m in weighed.moves)
    cost = sum(expected_attempts(toy.success(c, m)) for c, m in _states(col, weighed.moves))
    assert cost < 20


def _states(col: Collective, moves):
    c = col.copy()
    for m in moves:
        yield c.copy(), m
        c.apply(m)


def test_default_plans_are_unchanged_and_a_uniform_table_changes_nothing():
    """No table: today's code path (no ``physics`` in the params). A table that predicts every
    class alike orders moves and sequences exactly as the paper's planners: the same plans."""
    sc = make_scenario("ts2", 6, 0)
    ref = plan_faf1(sc, seed=0)
    assert "physics" not in ref.params
    same = plan_faf1(sc, seed=0, physics=None)
    uni = plan_faf1(sc, seed=0, physics=_uniform())
    assert same.moves == ref.moves and uni.moves == ref.moves
    assert uni.params["physics"] == "toy"
    sc1 = make_scenario("ts2", 6, 1)
    a_ref = plan_astar_controller(sc1, seed=1)
    a_uni = plan_astar_controller(sc1, seed=1, physics=_uniform(20, 20))
    assert "physics" not in a_ref.params and a_uni.moves == a_ref.moves


def _one_direction_bad(bad: str) -> SuccessTable:
    return _table({c.label: ((1, 20) if c.direction == bad else (20, 20)) for c in all_classes()})


def test_faf1_step4_with_physics_gives_way_to_the_surer_direction():
    """TS1's first leg: the CW sequence reaches the target, the CCW one gets within 2R. The paper
    (and a table where CCW fails) take CW; a table where CW moves fail (1/20) takes CCW."""
    from planners.faf import _readings, choose, choose_target, darkest_movable, plan_sequences
    from planners.sensing import LightModel

    sc = make_scenario("ts1", 10, 0)
    col = sc.collective()
    lum = _readings(col, sc.goal, LightModel(), np.random.default_rng(0))
    mover, moves = darkest_movable(col, np.argsort(lum, kind="stable"), set())
    target = choose_target(col, lum, mover, sc.goal, obstacle_aware=True)

    def direction(table):
        projs = plan_sequences(col, mover, moves, *target)
        weigh = None if table is None else LegWeigher(table, col, mover)
        return choose(projs, np.random.default_rng(0), weigh=weigh).projection.direction

    assert direction(None) == CW and direction(_one_direction_bad("ccw")) == CW
    assert direction(_one_direction_bad("cw")) == CCW


def test_faf1_with_physics_plans_more_of_the_surer_direction():
    sc = make_scenario("ts2", 6, 0)
    ref = plan_faf1(sc, seed=0, random_move_prob=0.0)
    phys = plan_faf1(sc, seed=0, random_move_prob=0.0, physics=_one_direction_bad("cw"))
    share = [sum(m.direction == CCW for m in p.moves) / len(p.moves) for p in (ref, phys)]
    assert phys.moves != ref.moves and share[1] > share[0]
    assert phys.converged


# ------------------------------------------------------------------------------ the CLI
def test_plan_with_physics_writes_the_profile_into_the_plan(tmp_path):
    out = tmp_path / "plan.json"
    argv = ["plan", "--scenario", "ts2", "--modules", "6", "--planner", "faf1", "--out", str(out)]
    assert donuts([*argv, "--physics", "gear-tuned"]) == 0
    doc = json.loads(out.read_text())
    assert doc["params"]["physics"] == "gear-tuned" and doc["converged"]
    plain = tmp_path / "plain.json"
    assert donuts([*argv[:-1], str(plain)]) == 0
    assert "physics" not in json.loads(plain.read_text())["params"]


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--planner", "faf1", "--physics", "nosuch"], "unknown profile 'nosuch'"),
        (["--planner", "faf1", "--physics", "nominal"], "no move-success table for profile 'nominal'"),
        (["--planner", "oracle", "--physics", "gear-tuned"], "--physics does not apply to planner oracle"),
    ],
)
def test_bad_physics_input_is_one_line(tmp_path, capsys, extra, words):
    out = tmp_path / "plan.json"
    rc = donuts(["plan", "--scenario", "ts2", "--modules", "6", *extra, "--out", str(out)])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


# ------------------------------------------------------------------------------ the experiment
def test_the_quick_experiment_makes_a_table_the_planners_can_read(tmp_path):
    from experiments.move_success import main

    out = tmp_path / "ms"
    assert main(["--quick", "--out", str(out), "--workers", "1"]) == 0
    with open(out / "move_success.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = table_from_rows("quick", rows)
    assert t.pooled.trials == sum(r.trials for r in t.rates.values()) >= 6
    manifest = json.loads((out / "move_success.json").read_text())
    assert manifest["profile"] == "gear-tuned" and manifest["commit"] and manifest["date_utc"]
    assert manifest["command"].startswith("python -m experiments.move_success")
    assert manifest["mirror"]["pairs"] == 1
    with open(out / "move_success_trials.csv", newline="") as fh:
        trials = list(csv.DictReader(fh))
    assert len(trials) == t.pooled.trials + 1  # and the mirrored one
    from donuts_mj.primitives.outcome import OUTCOMES

    assert all(r["outcome"] in OUTCOMES for r in trials)


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--physics", "nosuch"], "unknown profile 'nosuch'"),
        (["--physics", "nominal"], "no move-success table for profile 'nominal'"),
        (["--planner", "oracle", "--physics", "gear-tuned"], "--physics does not apply to planner oracle"),
    ],
)
def test_run_refuses_bad_physics_before_making_a_folder(tmp_path, capsys, extra, words):
    runs = tmp_path / "runs"
    rc = donuts(["run", "--no-rrd", "--no-progress", "--runs", str(runs), *extra])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not runs.exists()

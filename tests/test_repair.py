"""Plan repair (planners.repair) and the executor's use of it after a failed move."""

from __future__ import annotations

import numpy as np

from planners.faf import plan_faf1
from planners.repair import mover_path
from planners.scenarios import ts1
from planners.world import Move


def _two_step(col, module: int):
    """Two legal moves of ``module`` in a row that do not come back to its start, and where it ends."""
    for first in col.moves_of(module):
        mid = col.after(first)
        for second in mid.moves_of(module):
            end = mid.after(second).centers[module]
            if np.hypot(*(end - col.centers[module])) > 1e-6:
                return first, second, end
    raise AssertionError("no two-step path in the test collective")


def test_mover_path_finds_the_shortest_repair_and_respects_refusals():
    col = ts1(10).collective()
    module = next(i for i in range(col.n) if col.moves_of(i))
    assert mover_path(col, module, col.centers[module], 3) == []
    first, second, end = _two_step(col, module)
    one = col.after(first).centers[module]
    assert mover_path(col, module, one, 1) == [first]
    path = mover_path(col, module, end, 3)
    assert path is not None and len(path) <= 2
    probe = col.copy()
    for mv in path:
        assert probe.is_legal(mv) and mv.module == module
        probe.apply(mv)
    assert np.allclose(probe.centers[module], end)
    others = [i for i in range(col.n) if i != module]
    assert np.array_equal(probe.centers[others], col.centers[others])  # nobody else moved
    if len(path) == 2:
        assert mover_path(col, module, end, 1) is None  # too short a budget
    # refusing the one-move repair from this state forces another way (or none within budget)
    refused = {col.state_key(): {first}}
    other = mover_path(col, module, one, 3, refused=refused)
    assert other is None or (other[0] != first and len(other) > 1)


def test_executor_repairs_a_failed_move_instead_of_re_planning():
    """A move that overshoots (the mover rolls 60 degrees instead of 30, one site too far): with
    repair_moves the mover alone is brought back and the plan goes on (no re-plan); without, the
    executor re-plans."""
    from donuts_mj.execution.executor import Executor
    from donuts_mj.execution.settings import ExecutorSettings
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of

    sc = ts1(10)
    res = plan_faf1(sc, seed=0, max_moves=8)
    moves = res.moves[:8]
    # a partial plan (not converged): no finishing re-plan at its end
    plan = {"planner": "faf1", "params": {"max_moves": 30}, "seed": 0, "converged": False}

    def run(repair_moves: int):
        ex = Executor(
            sc,
            moves,
            plan,
            load_profile("nominal"),
            primitive_of({"primitive": "gear"}),
            ExecutorSettings(repair_moves=repair_moves, max_replans=3),
        )
        failed_once = []

        def fake(mv: Move, version, pos):
            col = ex.col
            ex._planned_centre = col.projected_center(mv)  # as _execute_one keeps it
            planned = np.round(ex._planned_centre, 5)  # the record's copy is rounded
            overshoot = not failed_once and version == 0 and col.after(mv).is_legal(mv)
            if overshoot:  # the first move that can overshoot rolls one site too far, once
                failed_once.append(mv)
                col.apply(mv, check=False)
            col.apply(mv, check=False)
            return {
                "index": len(ex.records),
                "move": mv.to_json(),
                "planned_pose": {"centre_R": planned.tolist()},
                "outcome": "slid" if overshoot else "success",
                "achieved": not overshoot,
                "retries": 0,
                "resync": {"snapped_to": "other", "matches_plan": False} if overshoot else None,
            }

        ex._execute_one = fake
        return ex, ex.run(), failed_once

    ex, doc, failed = run(4)
    assert failed, "no move of the test plan can overshoot"
    assert doc["replans"] == [] and len(doc["repairs"]) == 1
    assert doc["summary"]["repairs"] == 1
    final = sc.collective()
    for mv in moves:
        final.apply(mv)
    assert np.allclose(ex.col.centers, final.centers)  # the plan's own end state
    _, doc0, _ = run(0)
    assert doc0["repairs"] == [] and len(doc0["replans"]) >= 1

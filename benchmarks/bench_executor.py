"""Executor wall time (issue section 4 targets): the TS1 faf1 plan executed whole (< 3 min) and a
100-module faf1 plan (< 5 s of wall time per move).

    python benchmarks/bench_executor.py [--ts1-moves K] [--n100-moves K] [--open-loop] \
        [--out docs/results/bench_executor.json]

Both run the default executor (gear-tuned profile, default neighbourhood hops 2, retries and re-plans on).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def bench(kind: str, n: int, max_moves: int | None, seed: int = 0, open_loop: bool = False) -> dict:
    from donuts_core.fileio import atomic_write_json
    from donuts_mj.execution.run import execute_plan
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario(kind, n, seed)
    t = time.perf_counter()
    res = get_planner("faf1")(sc, seed=seed)
    plan_s = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.json"
        atomic_write_json(plan, plan_to_json(sc, res))
        doc = execute_plan(plan, Path(tmp) / "execution.json", max_moves=max_moves, open_loop=open_loop)
    s = doc["summary"]
    return {
        "scenario": sc.name,
        "plan_moves": len(res.moves),
        "plan_s": round(plan_s, 3),
        "moves_executed": s["moves_executed"],
        "attempts": s["moves_executed"] + s["retries"],
        "wall_time_s": s["wall_time_s"],
        "wall_s_per_move": s["wall_s_per_move"],
        "sim_time_s": s["sim_time_s"],
        "status": s["status"],
        "replans": s["replans"],
        "fraction_achieved": s["fraction_achieved"],
        "goal_reached": s["goal_reached"],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ts1-moves", type=int, default=None, help="cap on executed TS1 moves (default: the whole plan)")
    p.add_argument("--n100-moves", type=int, default=20)
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="also time the whole TS1 plan in open loop (every planned move attempted once)",
    )
    p.add_argument("--out", type=Path, default=Path("docs/results/bench_executor.json"))
    a = p.parse_args()
    out = {"cpus": os.cpu_count(), "load_avg": os.getloadavg()}
    out["ts1"] = bench("ts1", 10, a.ts1_moves)
    print(out["ts1"], flush=True)
    if a.open_loop:
        out["ts1_open_loop"] = bench("ts1", 10, None, open_loop=True)
        print(out["ts1_open_loop"], flush=True)
    out["n100"] = bench("ts1", 100, a.n100_moves)
    print(out["n100"], flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

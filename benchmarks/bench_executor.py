"""Executor wall time and memory (issue 15 targets): the TS1 faf1 plan executed whole (< 3 min), a
100-module faf1 plan (< 2 s of wall time per move), and the memory of large collectives.

    python benchmarks/bench_executor.py [--ts1-moves K] [--n100-moves K] [--open-loop] \
        [--repair-moves 0 4] [--skip-ts1] [--out docs/results/bench_executor.json]
    python benchmarks/bench_executor.py --memory 100 300 1000 [--memory-moves K] \
        [--out docs/results/bench_executor_memory.json]

The timings run the default executor (gear-tuned profile, default neighbourhood hops 2, retries
and re-plans on). ``--memory``: for each size, in a fresh process, the first K moves of a faf1 plan
of TS1 with that many modules are executed open loop (every move once, no re-plan, so that the
measurement is of the local dynamic windows, not of re-planning a large collective); the peak
resident memory of the process (``ru_maxrss``) is recorded after the imports, after planning and
after the execution.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def bench(
    kind: str,
    n: int,
    max_moves: int | None,
    seed: int = 0,
    open_loop: bool = False,
    repair_moves: int = 0,
    overrides: dict[str, str] | None = None,
) -> dict:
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
        doc = execute_plan(
            plan,
            Path(tmp) / "execution.json",
            max_moves=max_moves,
            open_loop=open_loop,
            repair_moves=repair_moves,
            overrides=overrides,
        )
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
        "replan_wall_s": round(sum(r["wall_s"] for r in doc["replans"]), 2),
        "repair_moves": repair_moves,
        "repairs": s.get("repairs", 0),
        "fraction_achieved": s["fraction_achieved"],
        "goal_reached": s["goal_reached"],
    }


def memory_child(n: int, moves: int) -> dict:
    """One size of ``--memory`` (run in its own process: ``ru_maxrss`` is per process)."""
    import resource

    from donuts_core.fileio import atomic_write_json
    from donuts_mj.execution.run import execute_plan
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    def rss_mib() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB

    out: dict = {"modules": n, "moves": moves, "rss_after_imports_MiB": round(rss_mib(), 1)}
    sc = make_scenario("ts1", n, 0)
    res = get_planner("faf1")(sc, seed=0, max_moves=moves)
    out["rss_after_plan_MiB"] = round(rss_mib(), 1)
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.json"
        atomic_write_json(plan, plan_to_json(sc, res))
        t = time.perf_counter()
        doc = execute_plan(plan, Path(tmp) / "execution.json", open_loop=True)
        out["execute_wall_s"] = round(time.perf_counter() - t, 2)
    out["moves_executed"] = doc["summary"]["moves_executed"]
    out["rss_after_execute_MiB"] = round(rss_mib(), 1)
    out["execute_rss_MiB"] = round(out["rss_after_execute_MiB"] - out["rss_after_plan_MiB"], 1)
    return out


def bench_memory(sizes: list[int], moves: int) -> list[dict]:
    """``--memory``: one fresh process per size; each prints its row as JSON."""
    import subprocess
    import sys

    rows = []
    for n in sizes:
        cmd = [sys.executable, __file__, "--memory-child", str(n), "--memory-moves", str(moves)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ts1-moves", type=int, default=None, help="cap on executed TS1 moves (default: the whole plan)")
    p.add_argument("--n100-moves", type=int, default=20)
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="also time the whole TS1 plan in open loop (every planned move attempted once)",
    )
    p.add_argument(
        "--repair-moves", type=int, nargs="+", default=[0], help="executor repair_moves; several: each in turn"
    )
    p.add_argument("--skip-ts1", action="store_true", help="only the 100-module case")
    p.add_argument("--memory", type=int, nargs="+", help="memory mode: these collective sizes (modules)")
    p.add_argument("--memory-moves", type=int, default=10, help="memory mode: moves executed per size")
    p.add_argument("--memory-child", type=int, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, default=None, help="JSON to write (default docs/results/bench_executor*.json)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="profile override for every executed plan, e.g. numerics.table_contact=shared (repeatable)",
    )
    a = p.parse_args()
    sets = dict(kv.split("=", 1) for kv in a.set) or None
    if a.memory_child is not None:
        print(json.dumps(memory_child(a.memory_child, a.memory_moves)), flush=True)
        return 0
    out = {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "overrides": sets or {}}
    if a.memory:
        out["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        out["memory"] = bench_memory(a.memory, a.memory_moves)
        out["load_avg_end"] = os.getloadavg()
        path = a.out or Path("docs/results/bench_executor_memory.json")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1) + "\n")
        return 0
    for k in a.repair_moves:
        tag = "" if k == 0 else f"_repair{k}"
        if not a.skip_ts1:
            out["ts1" + tag] = bench("ts1", 10, a.ts1_moves, repair_moves=k, overrides=sets)
            print(out["ts1" + tag], flush=True)
        out["n100" + tag] = bench("ts1", 100, a.n100_moves, repair_moves=k, overrides=sets)
        print(out["n100" + tag], flush=True)
    if a.open_loop:
        out["ts1_open_loop"] = bench("ts1", 10, None, open_loop=True)
        print(out["ts1_open_loop"], flush=True)
    out["load_avg_end"] = os.getloadavg()
    path = a.out or Path("docs/results/bench_executor.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

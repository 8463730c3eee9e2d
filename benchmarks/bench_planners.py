"""Planner speed benchmark (not a test): prints a table and optionally writes it as JSON.

    python benchmarks/bench_planners.py [--sizes 10 30 100 300 1000] [--moves 200] [--json out.json]

* faf1 on random connected collectives (TS2 generator) of N modules: planning time per move, and
  peak Python memory (tracemalloc, measured in a second identical run so it does not slow the
  timed one), with the number of moves timed. The planner runs
  until it converges or has made ``--moves`` moves, whichever comes first.
* The Oracle (h1) on TS1: wall time, evaluated states and evaluated states per second.

Targets on the 2-core reference machine (issue 2): Oracle TS1 under 2 s; faf1 under 5 ms per move
at N = 100 and under 50 ms per move at N = 1000. Machines are noisy: compare numbers from one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planners.registry import get_planner  # noqa: E402
from planners.scenarios import ts1, ts2  # noqa: E402


def bench_faf1(n: int, max_moves: int, seed: int) -> dict:
    sc = ts2(n, seed)
    planner = get_planner("faf1")
    t0 = time.perf_counter()
    res = planner(sc, seed=seed, max_moves=max_moves)
    wall = time.perf_counter() - t0
    # Memory in a second, identical run: tracemalloc slows Python down several times.
    tracemalloc.start()
    planner(sc, seed=seed, max_moves=max_moves)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    moves = max(len(res.moves), 1)
    return {
        "planner": "faf1",
        "n_modules": n,
        "moves": len(res.moves),
        "converged": res.converged,
        "wall_s": round(wall, 3),
        "ms_per_move": round(1000 * wall / moves, 3),
        "peak_mem_MiB": round(peak / 2**20, 2),
    }


def bench_oracle() -> dict:
    sc = ts1(10)
    planner = get_planner("oracle")
    t0 = time.perf_counter()
    res = planner(sc, state_cap=20000)
    wall = time.perf_counter() - t0
    return {
        "planner": "oracle",
        "scenario": "ts1",
        "converged": res.converged,
        "moves": len(res.moves),
        "evaluated_states": res.evaluated_states,
        "wall_s": round(wall, 3),
        "states_per_s": round(res.evaluated_states / wall, 1),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 30, 100, 300, 1000])
    p.add_argument("--moves", type=int, default=200, help="cap on timed faf1 moves per size")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    load = os.getloadavg()
    print(f"load average before the run: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (2 cores)")
    rows = [bench_oracle()]
    print(
        f"oracle TS1 (h1): {rows[0]['wall_s']} s, {rows[0]['evaluated_states']} states, "
        f"{rows[0]['states_per_s']} states/s, converged={rows[0]['converged']}"
    )
    print(f"{'N':>6} {'moves':>6} {'ms/move':>9} {'peak MiB':>9} converged")
    for n in args.sizes:
        r = bench_faf1(n, args.moves, args.seed)
        rows.append(r)
        print(f"{n:>6} {r['moves']:>6} {r['ms_per_move']:>9.3f} {r['peak_mem_MiB']:>9.2f} {r['converged']}")
    if args.json:
        meta = {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "command": " ".join(sys.argv),
            "load_average": load,
        }
        args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

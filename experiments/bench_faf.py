"""Speed of the farthest-first planners per move on TS2 random configurations (paper 5.3 scaling).

    python -m experiments.bench_faf --sizes 10 100 1000 --moves 300 --planner faf1
    python -m experiments.bench_faf --profile --sizes 1000   # cProfile of the planning loop

Scenario generation is not timed. Prints one line per size: ms per move, moves made.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from planners.registry import get_planner
from planners.scenarios import ts2


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    p.add_argument("--moves", type=int, default=300, help="max_moves per run")
    p.add_argument("--planner", default="faf1")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--profile", action="store_true")
    args = p.parse_args(argv)
    fn = get_planner(args.planner)
    for n in args.sizes:
        for seed in args.seeds:
            sc = ts2(n, seed)
            prof = cProfile.Profile() if args.profile else None
            t0 = time.perf_counter()
            if prof:
                prof.enable()
            res = fn(sc, seed=seed, max_moves=args.moves)
            if prof:
                prof.disable()
            dt = time.perf_counter() - t0
            k = max(len(res.moves), 1)
            print(f"{args.planner} N={n} seed={seed}: {1e3 * dt / k:.2f} ms/move over {len(res.moves)} moves "
                  f"({dt:.2f} s; converged={res.converged}; gave_up={res.gave_up})", flush=True)
            if prof:
                pstats.Stats(prof).sort_stats("tottime").print_stats(18)


if __name__ == "__main__":
    main()

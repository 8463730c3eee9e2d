"""Speed of the farthest-first planners per move on TS2 random configurations (paper 5.3 scaling).

    python -m experiments.bench_faf --sizes 10 100 1000 --moves 300 --planner faf1
    python -m experiments.bench_faf --profile --sizes 1000   # cProfile of the planning loop

Scenario generation is not timed. Prints one line per size: ms per move, moves made.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time

from donuts_core.args import ArgumentParser, nonneg_int, positive_int
from experiments.common import run_main
from planners.registry import PLANNER_NAMES, get_planner
from planners.scenarios import ts2


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m experiments.bench_faf", description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=positive_int, nargs="+", default=[10, 100, 1000], help="collective sizes N")
    p.add_argument("--moves", type=positive_int, default=300, help="max_moves per run")
    p.add_argument("--planner", default="faf1", choices=PLANNER_NAMES, help="which planner")
    p.add_argument("--seeds", type=nonneg_int, nargs="+", default=[0], help="TS2 seeds")
    p.add_argument("--profile", action="store_true", help="print a cProfile of the planning loop")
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
            print(
                f"{args.planner} N={n} seed={seed}: {1e3 * dt / k:.2f} ms/move over {len(res.moves)} moves "
                f"({dt:.2f} s; converged={res.converged}; gave_up={res.gave_up})",
                flush=True,
            )
            if prof:
                pstats.Stats(prof).sort_stats("tottime").print_stats(18)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

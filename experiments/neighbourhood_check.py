"""Local (neighbourhood) against full dynamics on small collectives (issue section 4).

    python -m experiments.neighbourhood_check [--quick] [--out docs/results/neighbourhood]

For the first K moves of faf1 plans on small collectives (TS1 and TS2, 4-6 modules), each move is
executed physically from the same kinematic state (the plan's state before it) three ways: only the
mover dynamic (hops 0, the executor's default), the mover and its touching modules dynamic
(hops 1), and every module dynamic (full). The outcome class and the mover's orbit are compared.
Writes OUT/neighbourhood.csv and OUT/neighbourhood.json and prints the agreement.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from experiments.common import base_parser, run_main, write_csv, write_json

MODES = {"hops0": 0, "hops1": 1, "full": None}


def one_move(sc, move, hops, profile, prim) -> dict:
    from donuts_mj.executor import Executor, ExecutorSettings

    ex = Executor(sc, [move], {"planner": "faf1", "params": {}}, profile, prim,
                  ExecutorSettings(hops=hops, max_retries=0, max_replans=0))
    t = time.perf_counter()
    ex.run()
    r = ex.records[0]
    return {"outcome": r["outcome"], "achieved": r["achieved"], "orbit_deg": r["achieved_pose"]["orbit_deg"],
            "turn_deg": r["achieved_pose"]["turn_deg"], "wall_s": round(time.perf_counter() - t, 3)}


def main(argv: list[str] | None = None) -> int:
    from donuts_mj.params import load_profile
    from donuts_mj.trial import primitive_of
    from planners.registry import get_planner
    from planners.scenarios import Scenario, make_scenario

    p = base_parser(__doc__.splitlines()[0], "docs/results/neighbourhood")
    p.add_argument("--profile", default="gear-tuned")
    p.add_argument("--moves", type=int, default=6)
    args = p.parse_args(argv)
    cases = [("ts1", 4), ("ts1", 6), ("ts2", 5)]
    k = args.moves
    if args.quick:
        cases, k = [("ts1", 4)], 2
    profile = load_profile(args.profile)
    prim = primitive_of({"profile": args.profile})
    rows = []
    for kind, n in cases:
        sc = make_scenario(kind, n, args.seed)
        plan = get_planner("faf1")(sc, seed=args.seed)
        col = sc.collective()
        for i, mv in enumerate(plan.moves[:k]):
            state = Scenario(col.centers.copy(), sc.goal, sc.obstacles, f"{sc.name}-m{i}")
            row = {"scenario": sc.name, "move_index": i, **mv.to_json()}
            for name, hops in MODES.items():
                res = one_move(state, mv, hops, profile, prim)
                row.update({f"{name}_{key}": v for key, v in res.items()})
            row["same_outcome"] = len({row[f"{m}_outcome"] for m in MODES}) == 1
            row["max_orbit_diff_deg"] = round(max(abs(row[f"{m}_orbit_deg"] - row["full_orbit_deg"]) for m in MODES), 3)
            rows.append(row)
            print(row, flush=True)
            col.apply(mv)
    out = Path(args.out)
    write_csv(out / "neighbourhood.csv", rows)
    agree = {m: sum(r[f"{m}_outcome"] == r["full_outcome"] for r in rows) for m in MODES}
    summary = {"moves": len(rows), "same_outcome_as_full": agree,
               "median_orbit_diff_hops0_deg": float(np.median([abs(r["hops0_orbit_deg"] - r["full_orbit_deg"]) for r in rows])),
               "wall_s_mean": {m: float(np.mean([r[f"{m}_wall_s"] for r in rows])) for m in MODES}}
    write_json(out / "neighbourhood.json", {"summary": summary, "rows": rows})
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

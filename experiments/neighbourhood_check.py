"""Local (neighbourhood) against full dynamics on small collectives (issue section 4).

    python -m experiments.neighbourhood_check [--quick] [--seeds 0,1] [--moves 3]
        [--out docs/results/neighbourhood]

For the first K moves of faf1 plans on small collectives (TS1 with 4 and 6 modules, TS2 with 5),
several scenario seeds, each move is executed physically (gear-tuned, no retries) from the same
kinematic state (the plan's state before it, orientations 0, every touching pair bonded) in four
ways: only the mover dynamic (``hops0``, the executor's default), the mover and its touching
modules dynamic (``hops1``), every module dynamic (``full``), and every module dynamic without the
out-of-plane cap (``full_nocap``, the executor before the fix: ``z_cap_m=None``). Per mode: outcome
class, achieved, orbit, the mover's final centre and its highest rise off the table. Compared with
``full``: outcome agreement and the distance between the mover's final centres (R).
Writes OUT/neighbourhood.csv, OUT/neighbourhood.json, OUT/neighbourhood.md and
OUT/neighbourhood.png (``--quick``: TS1 n=4, seed 0, 2 moves, no figure).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from experiments.common import base_parser, run_main, save_figure, write_csv, write_json

#: mode -> (hops, z_cap_m); "cap" is the executor default
MODES = {"hops0": (0, "cap"), "hops1": (1, "cap"), "full": (None, "cap"), "full_nocap": (None, None)}


def one_move(sc, move, hops, z_cap, profile, prim) -> dict:
    from donuts_mj.executor import Executor, ExecutorSettings

    kw = {} if z_cap == "cap" else {"z_cap_m": z_cap}
    ex = Executor(sc, [move], {"planner": "faf1", "params": {}}, profile, prim,
                  ExecutorSettings(hops=hops, max_retries=0, max_replans=0, **kw))
    t = time.perf_counter()
    ex.run()
    r = ex.records[0]
    return {"outcome": r["outcome"], "achieved": r["achieved"], "orbit_deg": r["achieved_pose"]["orbit_deg"],
            "turn_deg": r["achieved_pose"]["turn_deg"], "centre_R": r["achieved_pose"]["centre_R"],
            "lift_mm": r["attempts"][0].get("max_lift_mm", 0.0), "wall_s": round(time.perf_counter() - t, 3)}


def main(argv: list[str] | None = None) -> int:
    from donuts_mj.params import load_profile
    from donuts_mj.trial import primitive_of
    from planners.registry import get_planner
    from planners.scenarios import Scenario, make_scenario

    p = base_parser(__doc__.splitlines()[0], "docs/results/neighbourhood")
    p.add_argument("--profile", default="gear-tuned")
    p.add_argument("--moves", type=int, default=3)
    p.add_argument("--seeds", default="0,1")
    args = p.parse_args(argv)
    cases = [("ts1", 4), ("ts1", 6), ("ts2", 5)]
    k = args.moves
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.quick:
        cases, k, seeds = [("ts1", 4)], 2, [0]
    profile = load_profile(args.profile)
    prim = primitive_of({"profile": args.profile})
    rows = []
    for kind, n in cases:
        for seed in seeds:
            sc = make_scenario(kind, n, seed)
            plan = get_planner("faf1")(sc, seed=seed)
            col = sc.collective()
            for i, mv in enumerate(plan.moves[:k]):
                state = Scenario(col.centers.copy(), sc.goal, sc.obstacles, f"{sc.name}-m{i}")
                row = {"scenario": f"{kind} n={n}", "seed": seed, "move_index": i, **mv.to_json()}
                for name, (hops, cap) in MODES.items():
                    res = one_move(state, mv, hops, cap, profile, prim)
                    c = res.pop("centre_R")
                    row.update({f"{name}_{key}": v for key, v in res.items()})
                    row[f"{name}_x"], row[f"{name}_y"] = c
                for name in MODES:
                    row[f"{name}_dpos_R"] = round(float(np.hypot(row[f"{name}_x"] - row["full_x"],
                                                                 row[f"{name}_y"] - row["full_y"])), 4)
                rows.append(row)
                print({key: row[key] for key in row if not key.endswith(("_x", "_y", "_turn_deg"))}, flush=True)
                col.apply(mv)
    out = Path(args.out)
    write_csv(out / "neighbourhood.csv", rows)
    summary = {"moves": len(rows), "cases": [f"{a} n={b}" for a, b in cases], "seeds": seeds, "moves_per_plan": k}
    lines = ["| mode | same class as full | same achieved as full | median / max mover centre diff vs full (R) "
             "| median / max orbit diff vs full (deg) | max lift (mm) | achieved | mean wall per move (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for m in MODES:
        same = sum(r[f"{m}_outcome"] == r["full_outcome"] for r in rows)
        same_a = sum(r[f"{m}_achieved"] == r["full_achieved"] for r in rows)
        dp = [r[f"{m}_dpos_R"] for r in rows]
        do = [abs(r[f"{m}_orbit_deg"] - r["full_orbit_deg"]) for r in rows]
        lift = max(r[f"{m}_lift_mm"] for r in rows)
        ach = sum(bool(r[f"{m}_achieved"]) for r in rows)
        wall = float(np.mean([r[f"{m}_wall_s"] for r in rows]))
        summary[m] = {"same_outcome_as_full": same, "same_achieved_as_full": same_a,
                      "median_dpos_R": float(np.median(dp)), "max_dpos_R": float(np.max(dp)),
                      "median_orbit_diff_deg": float(np.median(do)), "max_orbit_diff_deg": float(np.max(do)),
                      "max_lift_mm": lift, "achieved": ach, "wall_s_mean": wall}
        lines.append(f"| {m} | {same}/{len(rows)} | {same_a}/{len(rows)} | {np.median(dp):.3f} / {np.max(dp):.3f} | "
                     f"{np.median(do):.1f} / {np.max(do):.1f} | {lift:.2f} | {ach}/{len(rows)} | {wall:.2f} |")
    write_json(out / "neighbourhood.json", {"summary": summary, "rows": rows})
    (out / "neighbourhood.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if not args.quick:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.3))
        lim = 0.0
        for m, col_ in (("hops0", "tab:blue"), ("hops1", "tab:green"), ("full_nocap", "tab:red")):
            xs = [r["full_orbit_deg"] for r in rows]
            ys = [r[f"{m}_orbit_deg"] for r in rows]
            lim = max(lim, *map(abs, xs), *map(abs, ys))
            a1.scatter(xs, ys, s=14, color=col_, label=m, alpha=0.8)
        a1.plot([-lim, lim], [-lim, lim], "k:", lw=0.8)
        a1.set_xlabel("orbit, full dynamics (deg)")
        a1.set_ylabel("orbit, other mode (deg)")
        a1.legend(fontsize=7)
        a1.set_title("mover orbit per move", fontsize=8)
        names = list(MODES)
        a2.bar(range(len(names)), [max(r[f"{m}_lift_mm"] for r in rows) for m in names],
               color=["tab:blue", "tab:green", "tab:gray", "tab:red"])
        a2.set_xticks(range(len(names)), names, fontsize=7)
        a2.set_yscale("log")
        a2.set_ylabel("highest mover rise off the table (mm)")
        a2.set_title("out-of-plane pop-up (cap 0.05 mm)", fontsize=8)
        fig.tight_layout()
        save_figure(fig, Path(args.out) / "neighbourhood.png")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

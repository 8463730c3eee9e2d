"""Seed-robustness study (not in the paper; issue 33): each planner, TS1-TS4 layouts, many planner seeds.

    python -m experiments.seed_robustness [--out out/seed_robustness] [--quick] [--seeds 20]
        [--layouts ts1 ts2 ts3 ts4] [--planners faf1 astar ...] [--layout-seed 0] [--workers 1] [--resume]

A *layout* is one start configuration: ``ts1(10)``; ``ts2(10, L)``; ``ts3(10, L)``;
``ts4_seeded(10, 0.04, 10000 + L)`` (L = ``--layout-seed``). Every planner runs on every layout with
planner seeds ``seed .. seed + seeds - 1`` (the layout stays fixed; only the planner's own random
choices change: ties, random moves, light noise draws). Planners run as shipped (tabu live-lock
handling and the 30 s wall-time bound, :mod:`planners.progress`). The issue's targets, checked per
layout: faf1 and the A*-based controller converge on at least 98 % of the seeds wherever any
planner converges on some seed; faf1's median wall time per move is under 5 ms and its longest
escape at most 2 s; no run takes more than 30 s (plus the planning call in flight).

Every plan is replayed through the project's rule checker (``illegal``: its complaint, "" when
legal). Writes ``runs.csv`` (one row per run, with ``wall_s``, ``ms_per_move``, ``escape_max_s``
and ``illegal``),
``summary.json`` and ``summary.md`` (the seed-robustness table). Wall times depend on the machine
and its load: say which when quoting them.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from donuts_core.args import nonneg_int, positive_int
from donuts_core.fileio import atomic_write_text
from experiments.common import base_parser, run_main, run_trials, write_csv, write_json
from experiments.planner_study import planner_metrics
from planners.registry import PLANNER_NAMES
from planners.scenarios import Scenario, ts1, ts2, ts3, ts4_seeded

LAYOUTS = ("ts1", "ts2", "ts3", "ts4")
TS4_DENSITY = 0.04
TS4_FIRST_SEED = 10000
"""TS4 layouts are held-out clutter scenarios (the recovery rules were developed on seeds 0-99)."""
QUICK_BUDGET: dict[str, dict[str, Any]] = {
    "faf1": {"max_moves": 120},
    "astar": {"state_cap": 150, "max_moves": 25, "run_state_budget": 3000},
}
TARGET_FRACTION = 0.98
TARGET_MS_PER_MOVE = 5.0
TARGET_ESCAPE_S = 2.0
TARGET_RUN_S = 30.0


def layout(name: str, layout_seed: int) -> Scenario:
    """The start configuration named ``name`` (one of :data:`LAYOUTS`)."""
    if name == "ts1":
        return ts1(10)
    if name == "ts2":
        return ts2(10, layout_seed)
    if name == "ts3":
        return ts3(10, layout_seed)
    if name == "ts4":
        return ts4_seeded(10, TS4_DENSITY, TS4_FIRST_SEED + layout_seed)
    raise ValueError(f"unknown layout {name!r}; choose one of {', '.join(LAYOUTS)}")


def trial(params: dict) -> dict:
    """One planner run: the metrics of :func:`experiments.planner_study.planner_metrics` plus wall times."""
    import time

    from planners.registry import get_planner

    sc = layout(params["layout"], params["layout_seed"])
    t0 = time.perf_counter()
    res = get_planner(params["planner"])(sc, seed=params["seed"], **params["budget"])
    wall = time.perf_counter() - t0
    out = planner_metrics(sc, res)
    out["wall_s"] = round(wall, 4)
    out["ms_per_move"] = round(1000 * wall / out["moves"], 3) if out["moves"] else None
    out["escape_max_s"] = round(float(res.timing["escape_max_s"]), 4) if "escape_max_s" in res.timing else None
    out["illegal"] = illegal_move(sc, res)
    return out


def illegal_move(sc: Scenario, res: Any) -> str:
    """The project's rule checker on a plan (:func:`planners.plan.parse_plan` replays every move
    through ``Collective.block_reason``): its one-line complaint, "" when every move is legal."""
    from planners.errors import PlanError
    from planners.plan import parse_plan, plan_to_json

    try:
        parse_plan(plan_to_json(sc, res))
    except PlanError as exc:
        return str(exc)
    return ""


def summarise(rows: list[dict]) -> dict[str, Any]:
    """Per layout and planner: converged seeds, outcomes, wall times; and the issue's targets."""
    cells: dict[str, dict[str, Any]] = {}
    for r in rows:
        cells.setdefault(r["layout"], {}).setdefault(r["planner"], []).append(r)
    table: dict[str, dict[str, Any]] = {}
    targets: list[dict[str, Any]] = []
    for lay, by_planner in cells.items():
        any_conv = any(r["converged"] for rs in by_planner.values() for r in rs)
        table[lay] = {}
        for pl, rs in by_planner.items():
            conv = sum(bool(r["converged"]) for r in rs)
            outcomes: dict[str, int] = {}
            for r in rs:
                outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
            mpm = [r["ms_per_move"] for r in rs if r["ms_per_move"] not in (None, "")]
            esc = [r["escape_max_s"] for r in rs if r["escape_max_s"] not in (None, "")]
            cell = {
                "runs": len(rs),
                "converged": conv,
                "fraction": round(conv / len(rs), 4),
                "outcomes": outcomes,
                "median_ms_per_move": round(float(np.median(mpm)), 3) if mpm else None,
                "max_wall_s": round(max(float(r["wall_s"]) for r in rs), 3),
                "max_escape_s": round(max(float(e) for e in esc), 3) if esc else None,
            }
            table[lay][pl] = cell
            if pl in ("faf1", "astar") and any_conv:
                targets.append(
                    {
                        "layout": lay,
                        "planner": pl,
                        "converged": f"{conv}/{len(rs)}",
                        "met": conv / len(rs) >= TARGET_FRACTION,
                    }
                )
    slow = [r for r in rows if float(r["wall_s"]) > TARGET_RUN_S + 5]
    illegal = [r for r in rows if r.get("illegal")]
    faf1 = [r for r in rows if r["planner"] == "faf1"]
    mpm = [r["ms_per_move"] for r in faf1 if r["ms_per_move"] not in (None, "")]
    esc = [float(r["escape_max_s"]) for r in faf1 if r["escape_max_s"] not in (None, "")]
    return {
        "table": table,
        "convergence_targets": targets,
        "faf1_median_ms_per_move": round(float(np.median(mpm)), 3) if mpm else None,
        "faf1_max_escape_s": round(max(esc), 3) if esc else None,
        "runs_over_35_s": len(slow),
        "illegal_plans": len(illegal),
        "all_targets_met": all(t["met"] for t in targets)
        and not illegal
        and (not mpm or float(np.median(mpm)) < TARGET_MS_PER_MOVE)
        and (not esc or max(esc) <= TARGET_ESCAPE_S)
        and not slow,
    }


def markdown(summary: dict[str, Any], seeds: int) -> str:
    planners = sorted({pl for cells in summary["table"].values() for pl in cells}, key=PLANNER_NAMES.index)
    head = "| layout | " + " | ".join(planners) + " |\n|---|" + "---|" * len(planners) + "\n"
    lines = []
    for lay, cells in summary["table"].items():
        row = [f"{cells[p]['converged']}/{cells[p]['runs']}" if p in cells else "-" for p in planners]
        lines.append(f"| {lay} | " + " | ".join(row) + " |")
    foot = (
        f"\nConverged seeds of {seeds} per layout. faf1: median {summary['faf1_median_ms_per_move']} ms per move, "
        f"longest escape {summary['faf1_max_escape_s']} s; runs over 35 s: {summary['runs_over_35_s']}; "
        f"plans with an illegal move: {summary['illegal_plans']}; "
        f"all targets met: {summary['all_targets_met']}.\n"
    )
    return head + "\n".join(lines) + "\n" + foot


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "seed_robustness")
    p.add_argument("--seeds", type=positive_int, default=20, help="planner seeds per layout (--quick: 2)")
    p.add_argument("--layouts", nargs="+", choices=LAYOUTS, default=list(LAYOUTS), help="layouts (--quick: ts1 ts4)")
    p.add_argument(
        "--planners",
        nargs="+",
        choices=PLANNER_NAMES,
        default=list(PLANNER_NAMES),
        help="planners (--quick: faf1 astar)",
    )
    p.add_argument("--layout-seed", type=nonneg_int, default=0, help="seed L of the TS2/TS3/TS4 layouts")
    args = p.parse_args(argv)
    seeds = 2 if args.quick else args.seeds
    layouts = ["ts1", "ts4"] if args.quick else args.layouts
    planners = ["faf1", "astar"] if args.quick else args.planners
    budget = QUICK_BUDGET if args.quick else {}
    trials = [
        {
            "layout": lay,
            "layout_seed": args.layout_seed,
            "planner": pl,
            "seed": args.seed + k,
            "budget": budget.get(pl, {}),
        }
        for lay in layouts
        for pl in planners
        for k in range(seeds)
    ]
    rows = run_trials(trial, trials, "seed_robustness", args=args, settings={"quick": args.quick})
    write_csv(args.out / "runs.csv", rows)
    summary = summarise(rows)
    summary |= {"seeds": seeds, "layouts": layouts, "planners": planners, "layout_seed": args.layout_seed}
    write_json(args.out / "summary.json", summary)
    text = markdown(summary, seeds)
    atomic_write_text(args.out / "summary.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

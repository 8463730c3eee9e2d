"""Physical against kinematic plan fidelity (issue section 5): every planner on TS1 and TS2, executed
physically under the nominal and the tuned profiles (donuts_mj.execution.executor, its default neighbourhood).

    python -m experiments.fidelity [--quick] [--out docs/results/fidelity] [--workers N] [--resume]
        [--planners faf1,faf0,...] [--max-moves K]

Per (planner, scenario, profile): the plan's length, the fraction of executed moves achieved, the
retries and recoveries (re-syncs) and re-plans needed, and whether the goal was reached physically.
Trials run through the resumable sweep runner (experiments.common.run_trials -> donuts_core.sweep).
Writes OUT/fidelity.csv, OUT/fidelity.json, OUT/fidelity.md (table) and OUT/fidelity.png (the copy
in docs/figures/ is the committed run's).
--quick: faf1 and faf0 on TS1 with 4 modules, 4 moves each, both profiles (< 60 s).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from donuts_core.args import module_count, positive_int
from experiments.common import (
    base_parser,
    raise_if_errors,
    run_main,
    run_trials,
    save_figure,
    write_csv,
    write_json,
)

PLANNERS = ("faf0", "faf1", "faf1-i", "faf1-ii", "astar", "oracle")
PROFILES = ("nominal", "gear-tuned")


def fidelity_trial(params: dict) -> dict:
    from donuts_core.fileio import atomic_write_json
    from donuts_mj.execution.run import execute_plan
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario(params["scenario"], params["modules"], params["seed"])
    kw = {"state_cap": 3000} if params["planner"] in ("oracle", "astar") else {}
    res = get_planner(params["planner"])(sc, seed=params["seed"], **kw)
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.json"
        atomic_write_json(plan, plan_to_json(sc, res))
        doc = execute_plan(
            plan,
            Path(tmp) / "execution.json",
            profile_name=params["profile"],
            max_moves=params.get("max_moves"),
            max_replans=params.get("max_replans", 20),
        )
    s = doc["summary"]
    return {
        "plan_moves": len(res.moves),
        "plan_converged": bool(res.converged),
        "moves_executed": s["moves_executed"],
        "moves_achieved": s["moves_achieved"],
        "fraction_achieved": s["fraction_achieved"],
        "retries": s["retries"],
        "recoveries": s["recoveries"],
        "replans": s["replans"],
        "goal_reached": s["goal_reached"],
        "final_com_distance_R": s["final_com_distance_R"],
        "status": s["status"],
        "outcomes": s["outcomes"],
        "exec_wall_s": s["wall_time_s"],
        "stop_reason": s.get("error") or "",
    }


def plot_fidelity(rows: list[dict], plt):
    """Two panels per scenario: fraction of executed moves achieved, and the final COM distance to
    the goal, one pair of bars (nominal, gear-tuned) per planner."""
    import numpy as np

    ok = [r for r in rows if r.get("fraction_achieved") is not None]
    scens = sorted({r["scenario"] for r in ok})
    fig, axs = plt.subplots(2, len(scens), figsize=(4.2 * len(scens), 5.0), squeeze=False, sharey="row")
    colours = {"nominal": "tab:blue", "gear-tuned": "tab:orange"}
    for c, sc in enumerate(scens):
        planners = [p for p in PLANNERS if any(r["scenario"] == sc and r["planner"] == p for r in ok)]
        x = np.arange(len(planners))
        for k, prof in enumerate(PROFILES):
            got = {r["planner"]: r for r in ok if r["scenario"] == sc and r["profile"] == prof}
            frac = [float(got[p]["fraction_achieved"]) if p in got else np.nan for p in planners]
            com = [float(got[p]["final_com_distance_R"]) if p in got else np.nan for p in planners]
            off = (k - 0.5) * 0.38
            axs[0, c].bar(x + off, frac, 0.36, color=colours.get(prof, "0.5"), label=prof)
            axs[1, c].bar(x + off, com, 0.36, color=colours.get(prof, "0.5"), label=prof)
            for xi, r in zip(x, [got.get(p) for p in planners], strict=False):
                if r is not None:
                    axs[0, c].text(
                        xi + off,
                        float(r["fraction_achieved"]) + 0.02,
                        f"{r['moves_achieved']}/{r['moves_executed']}",
                        ha="center",
                        fontsize=5.5,
                    )
        for row in (0, 1):
            axs[row, c].set_xticks(x, planners, fontsize=7)
        axs[0, c].set_title(f"{sc}: fraction of executed moves achieved", fontsize=8)
        axs[1, c].set_title(f"{sc}: final COM distance to the goal (R)", fontsize=8)
        axs[0, c].set_ylim(0, 1)
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fidelity")
    p.add_argument("--planners", default=",".join(PLANNERS), help="comma-separated planners (--quick: faf1,faf0)")
    p.add_argument(
        "--max-moves",
        type=positive_int,
        default=None,
        help="cap on executed moves per run (default: the executor's, 3 x planned + 50; --quick 4)",
    )
    p.add_argument("--modules", type=module_count, default=10, help="modules of TS1/TS2 (--quick: 4)")
    args = p.parse_args(argv)
    planners = args.planners.split(",")
    from planners.registry import PLANNER_NAMES

    unknown = [pl for pl in planners if pl not in PLANNER_NAMES]
    if unknown:
        from donuts_core.errors import DonutsError

        raise DonutsError(
            f"--planners: unknown planner(s) {', '.join(unknown)}; choose from {', '.join(PLANNER_NAMES)}"
        )
    scenarios, modules, cap = ("ts1", "ts2"), args.modules, args.max_moves
    if args.quick:
        planners, scenarios, modules, cap = ["faf1", "faf0"], ("ts1",), 4, cap or 4
    trials = [
        {
            "planner": pl,
            "scenario": sc,
            "modules": modules,
            "seed": args.seed,
            "profile": pr,
            "max_moves": cap,
            "max_replans": 20,
        }
        for sc in scenarios
        for pl in planners
        for pr in PROFILES
    ]
    rows = run_trials(fidelity_trial, trials, "fidelity", args=args, on_error="keep")
    out = Path(args.out)
    write_csv(out / "fidelity.csv", rows)
    write_json(out / "fidelity.json", rows)
    lines = [
        "| scenario | planner | profile | plan moves | executed | achieved | fraction | retries | recoveries | "
        "re-plans | goal reached | final COM (R) | status | why it stopped |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.get("status") == "error" or "moves_executed" not in r:
            lines.append(f"| {r['scenario']} | {r['planner']} | {r['profile']} | error: {r.get('error', '')} |")
            continue
        lines.append(
            f"| {r['scenario']} | {r['planner']} | {r['profile']} | {r['plan_moves']} | {r['moves_executed']} | "
            f"{r['moves_achieved']} | {r['fraction_achieved']} | {r['retries']} | {r['recoveries']} | "
            f"{r['replans']} | {r['goal_reached']} | {r['final_com_distance_R']} | {r['status']} | "
            f"{r.get('stop_reason', '')} |"
        )
    from donuts_core.fileio import atomic_write_text

    atomic_write_text(out / "fidelity.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    save_figure(plot_fidelity(rows, plt), Path(args.out) / "fidelity.png")
    bad = [r for r in rows if "moves_executed" not in r]  # a trial that raised (no outputs)
    raise_if_errors("fidelity", len(bad), len(rows), bad[0].get("error", "") if bad else "", out / "fidelity.md")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

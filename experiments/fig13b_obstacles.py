"""Fig. 13B: faf1_i, faf1_ii and stochastic faf1 on TS3 (cluster + 5 random obstacles), paper 5.3.

    python -m experiments.fig13b_obstacles --out out/fig13b [--quick] [--configs 20] [--max-moves 3000]
        [--mode published|ours] [--workers 2] [--resume]

Paper: faf1_ii needs the fewest moves but may live-lock; faf1_i needs about 2x the moves of
faf1_ii, stochastic faf1 about 1.5x. Every variant plans the same seeded TS3 scenarios
(``ts3(10, seed)``, planner seed = scenario seed). ``--mode published`` (default) runs the variants
by the paper's rules (planners.registry.published_kwargs), ``--mode ours`` as shipped (clutter
recovery, live-lock escapes, stall stop). A run ends as ``converged`` (COM within 2R), ``livelock``
(the move cap reached, or stopped as live-locked), ``no progress`` or ``stuck`` (no module can move).

Writes ``runs.csv`` (one row per variant and scenario), ``summary.json`` and ``fig13b.png`` (box plot
of moves to the goal per variant over converged runs, and the outcome counts).
"""

from __future__ import annotations

import sys

import numpy as np

from donuts_core.args import positive_int
from experiments.common import (
    base_parser,
    run_main,
    run_trials,
    save_figure,
    write_csv,
    write_json,
)
from planners.progress import stop_kind
from planners.registry import get_planner, published_kwargs
from planners.scenarios import ts3

VARIANTS = ("faf1-i", "faf1-ii", "faf1")
PAPER = {"faf1-i/faf1-ii": 2.0, "faf1/faf1-ii": 1.5}


OUTCOMES = ("converged", "livelock", "no progress", "stuck")


def outcome(converged: bool, gave_up: str | None) -> str:
    if converged:
        return "converged"
    kind = stop_kind(gave_up)
    if kind in ("move cap", "live-lock"):
        return "livelock"
    return "no progress" if kind == "no progress" else "stuck"


def trial(params: dict) -> dict:
    sc = ts3(10, params["scenario_seed"])
    extra = published_kwargs(params["planner"]) if params.get("mode", "published") == "published" else {}
    res = get_planner(params["planner"])(sc, seed=params["scenario_seed"], max_moves=params["max_moves"], **extra)
    st = res.stats
    final = (
        float(np.hypot(*(res.centers[-1].mean(axis=0) - sc.goal)))
        if res.centers
        else float(np.hypot(*(sc.modules.mean(axis=0) - sc.goal)))
    )
    return {
        "outcome": outcome(res.converged, res.gave_up),
        "converged": res.converged,
        "moves": len(res.moves),
        "final_com_distance_R": round(final, 4),
        "gave_up": res.gave_up or "",
        "legs": st.get("legs"),
        "random_moves": st.get("random_moves", 0) + st.get("forced_random_moves", 0),
        "partial": st.get("partial"),
        "reversals": st.get("reversals"),
        "blocked_stops": st.get("blocked_stops"),
        "skips": st.get("skips"),
    }


def summarise(rows: list[dict], configs: int) -> dict:
    out: dict = {
        "configs": configs,
        "paper": "faf1_ii best but may live-lock; faf1_i ~2x the moves of faf1_ii; faf1 ~1.5x",
    }
    for v in VARIANTS:
        rs = [r for r in rows if r["planner"] == v]
        conv = [r["moves"] for r in rs if r["converged"]]
        out[v] = {
            "runs": len(rs),
            "converged": len(conv),
            **{k: sum(r["outcome"] == k for r in rs) for k in OUTCOMES[1:]},
            "moves_mean": float(np.mean(conv)) if conv else None,
            "moves_median": float(np.median(conv)) if conv else None,
        }
    # Ratios over the scenarios that both variants solved (paired, as the paper's comparison).
    by = {(r["planner"], r["scenario_seed"]): r for r in rows}
    seeds = sorted({r["scenario_seed"] for r in rows})
    for num, den in (("faf1-i", "faf1-ii"), ("faf1", "faf1-ii")):
        pairs = [
            (by[(num, s)]["moves"], by[(den, s)]["moves"])
            for s in seeds
            if (num, s) in by and (den, s) in by and by[(num, s)]["converged"] and by[(den, s)]["converged"]
        ]
        out[f"{num}/{den}"] = {
            "paired_runs": len(pairs),
            "ratio_of_means": float(np.mean([a for a, _ in pairs]) / np.mean([b for _, b in pairs])) if pairs else None,
            "paper": PAPER[f"{num}/{den}"],
        }
    return out


def plot(rows: list[dict], summary: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    data = [[r["moves"] for r in rows if r["planner"] == v and r["converged"]] for v in VARIANTS]
    a1.boxplot([d if d else [np.nan] for d in data], tick_labels=VARIANTS)
    for i, d in enumerate(data, 1):
        a1.scatter(
            np.full(len(d), i) + np.linspace(-0.12, 0.12, max(len(d), 1))[: len(d)],
            d,
            s=8,
            color="k",
            alpha=0.5,
            zorder=3,
        )
    a1.set_ylabel("moves to the goal (converged runs)")
    a1.set_title(f"TS3, {summary['configs']} scenarios ({summary.get('mode', 'published')} rules)")
    kinds = OUTCOMES
    colors = ("tab:green", "tab:red", "tab:orange", "tab:grey")
    x = np.arange(len(VARIANTS))
    bottom = np.zeros(len(VARIANTS))
    for kind, col in zip(kinds, colors, strict=False):
        vals = np.array([summary[v][kind] for v in VARIANTS], dtype=float)
        a2.bar(x, vals, bottom=bottom, color=col, label=kind)
        bottom += vals
    a2.set_xticks(x, VARIANTS)
    a2.set_ylabel("runs")
    a2.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    a2.set_title("outcomes")
    save_figure(fig, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fig13b_obstacles")
    p.add_argument("--configs", type=positive_int, default=20, help="TS3 scenarios (--quick: 2)")
    p.add_argument("--max-moves", type=positive_int, default=3000, help="move budget per run (--quick: 400)")
    p.add_argument(
        "--mode",
        choices=("published", "ours"),
        default="published",
        help="the paper's rules (default) or the planners as shipped",
    )
    args = p.parse_args(argv)
    configs = 2 if args.quick else args.configs
    max_moves = 400 if args.quick else args.max_moves
    trials = [
        {"planner": v, "scenario_seed": args.seed + i, "max_moves": max_moves, "mode": args.mode}
        for i in range(configs)
        for v in VARIANTS
    ]
    rows = run_trials(trial, trials, "fig13b", args=args)
    write_csv(args.out / "runs.csv", rows)
    summary = summarise(rows, configs)
    summary["mode"] = args.mode
    write_json(args.out / "summary.json", summary)
    plot(rows, summary, args.out / "fig13b.png")
    print(f"summary -> {args.out / 'summary.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

"""Fig. 9A: evaluated states against distance to the goal, h0 vs h1, TS1; b* of h1 (paper 5.1).

    python -m experiments.fig9a_heuristics --out out/fig9a [--quick]

The TS1 double row is planned by the Oracle toward goals placed at 45 degrees and increasing
distances from its COM. Writes ``fig9a.csv`` (one row per run), ``summary.json`` (b* of h1: mean
and standard deviation over the distances, paper: 1.034 +- 0.0054) and ``fig9a.png``.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from donuts_core.args import positive_int
from experiments.common import base_parser, run_main, run_trials, save_figure, write_csv, write_json
from planners.oracle import plan_oracle
from planners.scenarios import Scenario, double_row

FULL_DISTANCES = [2.5, 3.0, 3.5, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]
QUICK_DISTANCES = [4.0, 6.0]


def trial(params: dict) -> dict:
    mods = double_row(10)
    goal = mods.mean(axis=0) + params["distance_R"] / math.sqrt(2) * np.array([1.0, 1.0])
    sc = Scenario(mods, goal, [], f"ts1-d{params['distance_R']}")
    res = plan_oracle(sc, heuristic=params["heuristic"], state_cap=params["state_cap"])
    return {
        "converged": res.converged,
        "moves": len(res.moves),
        "evaluated_states": res.evaluated_states,
        "effective_branching": res.effective_branching,
        "max_open": res.stats["max_open"],
    }


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fig9a_heuristics")
    p.add_argument(
        "--state-cap",
        type=positive_int,
        default=20000,
        help="evaluated-state cap per run (default 20000: TS1 at 20R needs ~7300 with h1)",
    )
    args = p.parse_args(argv)
    distances = QUICK_DISTANCES if args.quick else FULL_DISTANCES
    cap = 3000 if args.quick else args.state_cap
    trials = [{"heuristic": h, "distance_R": d, "state_cap": cap} for h in ("h1", "h0") for d in distances]
    rows = run_trials(trial, trials, "fig9a", args=args)
    write_csv(args.out / "fig9a.csv", rows)
    h1 = [r for r in rows if r["heuristic"] == "h1" and r["converged"]]
    b = [r["effective_branching"] for r in h1]
    far = [r["effective_branching"] for r in h1 if r["distance_R"] >= 10.0]
    ts1 = [r["effective_branching"] for r in h1 if r["distance_R"] == 20.0]
    summary = {
        "b_star_h1_ts1_20R": ts1[0] if ts1 else None,
        "b_star_h1_mean_d_ge_10R": float(np.mean(far)) if far else None,
        "b_star_h1_std_d_ge_10R": float(np.std(far, ddof=1)) if len(far) > 1 else None,
        "b_star_h1_mean_all": float(np.mean(b)) if b else None,
        "b_star_h1_std_all": float(np.std(b, ddof=1)) if len(b) > 1 else None,
        "b_star_h1_per_distance": {str(r["distance_R"]): r["effective_branching"] for r in h1},
        "b_star_h1_runs": len(b),
        "paper_b_star_h1": [1.034, 0.0054],
        "h0_converged": sum(1 for r in rows if r["heuristic"] == "h0" and r["converged"]),
        "h1_converged": sum(1 for r in rows if r["heuristic"] == "h1" and r["converged"]),
        "runs": len(rows),
        "state_cap": cap,
    }
    write_json(args.out / "summary.json", summary)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for h, style in (("h1", "o-"), ("h0", "s--")):
        rs = [r for r in rows if r["heuristic"] == h]
        ax.plot([r["distance_R"] for r in rs], [r["evaluated_states"] for r in rs], style, label=h)
        capped = [r for r in rs if not r["converged"]]
        if capped:
            ax.plot([r["distance_R"] for r in capped], [r["evaluated_states"] for r in capped], "rx", ms=9)
    ax.set_yscale("log")
    ax.set_xlabel("initial COM distance to goal (R)")
    ax.set_ylabel("evaluated states")
    ax.set_title(f"Oracle on TS1: h0 vs h1 (x = hit the {cap}-state cap)")
    ax.legend()
    save_figure(fig, args.out / "fig9a.png")
    print(
        f"b* (h1) at 20R = {summary['b_star_h1_ts1_20R']}, mean over d >= 10R = "
        f"{summary['b_star_h1_mean_d_ge_10R']} +- {summary['b_star_h1_std_d_ge_10R']}  -> {args.out}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

"""Fig. 13D: how evenly moves (energy) are spread over modules, A* controller vs faf1 (paper 5.4).

    python -m experiments.fig13d_moves_per_module --out out/fig13d [--quick] [--configs 10]

Paper: faf1 distributes power usage more evenly; with the A* controller a few modules move much
more than the others. Writes ``moves_per_module.csv`` (one row per planner, configuration and
module), ``summary.json`` (mean coefficient of variation and max/mean share per planner) and
``fig13d.png`` (distribution of each module's share of the moves).
"""

from __future__ import annotations

import sys

import numpy as np

from donuts_core.args import positive_int
from experiments.common import base_parser, run_main, run_trials, save_figure, write_csv, write_json
from planners.registry import get_planner, published_kwargs
from planners.scenarios import ts2

PLANNERS = ("astar", "faf1")


def trial(params: dict) -> dict:
    sc = ts2(10, params["config_seed"])
    res = get_planner(params["planner"])(
        sc, seed=params["config_seed"], max_moves=params["max_moves"], **published_kwargs(params["planner"])
    )
    return {"converged": res.converged, "moves": len(res.moves), "per_module": res.moves_per_module(sc.n)}


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fig13d_moves_per_module")
    p.add_argument("--configs", type=positive_int, default=10, help="TS2 configurations (--quick: 2)")
    p.add_argument("--max-moves", type=positive_int, default=3000, help="move budget per run (--quick: 300)")
    args = p.parse_args(argv)
    configs = 2 if args.quick else args.configs
    max_moves = 300 if args.quick else args.max_moves
    trials = [
        {"planner": pl, "config_seed": args.seed + i, "max_moves": max_moves} for i in range(configs) for pl in PLANNERS
    ]
    runs = run_trials(trial, trials, "fig13d", args=args)
    rows = []
    for r in runs:
        for m, k in enumerate(r["per_module"]):
            rows.append(
                {
                    "planner": r["planner"],
                    "config_seed": r["config_seed"],
                    "converged": r["converged"],
                    "module": m,
                    "moves": k,
                    "share": k / max(r["moves"], 1),
                }
            )
    write_csv(args.out / "moves_per_module.csv", rows)
    summary: dict = {"configs": configs}
    for pl in PLANNERS:
        per = [np.asarray(r["per_module"], float) for r in runs if r["planner"] == pl and r["moves"] > 0]
        cv = [float(x.std() / x.mean()) for x in per]
        top = [float(x.max() / x.mean()) for x in per]
        summary[pl] = {
            "cv_mean": float(np.mean(cv)) if cv else None,
            "max_over_mean_mean": float(np.mean(top)) if top else None,
            "converged": sum(1 for r in runs if r["planner"] == pl and r["converged"]),
        }
    write_json(args.out / "summary.json", summary)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for pl, color in zip(PLANNERS, ("tab:orange", "tab:blue"), strict=False):
        shares = [r["share"] for r in rows if r["planner"] == pl]
        ax.hist(
            shares,
            bins=np.linspace(0, 0.6, 25),
            alpha=0.6,
            color=color,
            label=f"{pl} (CV {summary[pl]['cv_mean']:.2f})" if summary[pl]["cv_mean"] is not None else pl,
        )
    ax.axvline(0.1, color="k", ls=":", lw=0.8)
    ax.set_xlabel("a module's share of the collective's moves (0.1 = even)")
    ax.set_ylabel("modules")
    ax.legend()
    save_figure(fig, args.out / "fig13d.png")
    print(f"summary -> {args.out / 'summary.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

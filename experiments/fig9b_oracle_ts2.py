"""Fig. 9B: the Oracle (h1) on 55 TS2 configurations: convergence within 7000 states (paper 5.1).

    python -m experiments.fig9b_oracle_ts2 --out out/fig9b [--quick] [--runs 55]

Paper: 47 of 55 converged within the allotted states; the fastest after about 500 evaluated
states, most needed 2-4 times that. The budget is run under both readings of the text: a cap on
evaluated (generated) states and a cap on expanded states (the Oracle's default,
planners.astar.ORACLE_CAP_ON). Writes ``fig9b.csv``, ``summary.json`` and ``fig9b.png``
(evaluated states and the largest frontier per run).
"""

from __future__ import annotations

import sys

import numpy as np

from donuts_core.args import positive_int
from experiments.common import base_parser, run_main, run_trials, save_figure, write_csv, write_json
from planners.oracle import plan_oracle
from planners.scenarios import ts2


def trial(params: dict) -> dict:
    res = plan_oracle(ts2(10, params["config_seed"]), state_cap=params["state_cap"], cap_on=params["cap_on"])
    return {
        "converged": res.converged,
        "moves": len(res.moves),
        "evaluated_states": res.evaluated_states,
        "max_open": res.stats["max_open"],
        "expansions": res.stats["expansions"],
    }


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fig9b_oracle_ts2")
    p.add_argument("--runs", type=positive_int, default=55, help="TS2 configurations per reading (--quick: 3)")
    p.add_argument("--state-cap", type=positive_int, default=7000, help="the Oracle's state budget (--quick: 1500)")
    args = p.parse_args(argv)
    runs = 3 if args.quick else args.runs
    cap = 1500 if args.quick else args.state_cap
    # Two readings of the paper's budget: 7000 evaluated (generated) states, or 7000 expanded ones.
    trials = [
        {"cap_on": on, "config_seed": args.seed + i, "state_cap": cap}
        for on in ("evaluated", "expanded")
        for i in range(runs)
    ]
    rows = run_trials(trial, trials, "fig9b", args=args)
    write_csv(args.out / "fig9b.csv", rows)
    summary: dict = {"runs": runs, "state_cap": cap, "paper_converged": [47, 55]}
    for on in ("evaluated", "expanded"):
        conv = [r for r in rows if r["converged"] and r["cap_on"] == on]
        states = np.array([r["evaluated_states"] for r in conv]) if conv else np.array([])
        summary[f"cap_on_{on}"] = {
            "converged": len(conv),
            "evaluated_states_converged": {
                "min": int(states.min()) if len(states) else None,
                "median": float(np.median(states)) if len(states) else None,
                "max": int(states.max()) if len(states) else None,
            },
            "expansions_converged_median": float(np.median([r["expansions"] for r in conv])) if conv else None,
            "expansions_converged_min": int(min(r["expansions"] for r in conv)) if conv else None,
            "expansions_converged_max": int(max(r["expansions"] for r in conv)) if conv else None,
            "moves_converged_median": float(np.median([r["moves"] for r in conv])) if conv else None,
        }
    write_json(args.out / "summary.json", summary)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for row_axes, on in zip(axes, ("evaluated", "expanded"), strict=False):
        rs = [r for r in rows if r["cap_on"] == on]
        key = "evaluated_states" if on == "evaluated" else "expansions"
        order = sorted(rs, key=lambda r: r[key])
        colors = ["tab:blue" if r["converged"] else "tab:red" for r in order]
        a1, a2 = row_axes
        a1.bar(range(len(order)), [r[key] for r in order], color=colors)
        a1.axhline(cap, color="k", lw=0.8, ls="--")
        a1.set_ylabel(f"{on} states")
        a1.set_title(f"cap on {on} states: {summary['cap_on_' + on]['converged']}/{runs} converged (blue)")
        a2.bar(range(len(order)), [r["max_open"] for r in order], color=colors)
        a2.set_ylabel("largest frontier (open states)")
    for ax in axes[1]:
        ax.set_xlabel("TS2 configuration (sorted)")
    fig.tight_layout()
    save_figure(fig, args.out / "fig9b.png")
    print(
        f"converged: {summary['cap_on_evaluated']['converged']}/{runs} (cap on evaluated), "
        f"{summary['cap_on_expanded']['converged']}/{runs} (cap on expanded) -> {args.out}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

"""Figs. 10B and 13A: moves to the goal for the Oracle, the A* controller, faf0 and faf1 on TS2.

    python -m experiments.fig10b_13a_planners --out out/fig10b_13a [--quick] [--configs 10]

Paper: the A* controller is worse than the Oracle, especially near the goal (Fig. 10B); faf1 needs
about 4x fewer moves than faf0 and is close to the Oracle (Fig. 13A). Every planner plans the same
seeded TS2 configurations. Writes ``planners.csv`` (one row per planner and configuration, with the
COM distance after every move in ``curves.json``), ``summary.json`` and ``fig10b_13a.png``
(distance to goal against moves, and moves to converge per planner).
"""

from __future__ import annotations

import sys

import numpy as np

from donuts_core.args import positive_int
from experiments.common import base_parser, run_main, run_trials, save_figure, write_csv, write_json
from planners.registry import get_planner, published_kwargs
from planners.scenarios import ts2

PLANNERS = ("oracle", "astar", "faf0", "faf1")


def trial(params: dict) -> dict:
    sc = ts2(10, params["config_seed"])
    # The Oracle's 7000-state budget counts expanded states (its default, see planners.astar), so
    # that it can serve as the baseline; the on-board planners run by the paper's rules.
    pl = params["planner"]
    kwargs = {"cap_on": params["oracle_cap_on"]} if pl == "oracle" else {"max_moves": params["max_moves"]}
    res = get_planner(pl)(sc, seed=params["config_seed"], **kwargs, **published_kwargs(pl))
    curve = [float(np.hypot(*(sc.modules.mean(axis=0) - sc.goal)))]
    curve += [float(np.hypot(*(np.asarray(c).mean(axis=0) - sc.goal))) for c in res.centers]
    return {
        "converged": res.converged,
        "moves": len(res.moves),
        "gave_up": res.gave_up or "",
        "evaluated_states": res.evaluated_states,
        "curve": curve,
    }


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "fig10b_13a_planners")
    p.add_argument("--configs", type=positive_int, default=10, help="TS2 configurations (--quick: 2)")
    p.add_argument(
        "--max-moves",
        type=positive_int,
        default=3000,
        help="move budget of the on-board planners and the controller (--quick: 300)",
    )
    p.add_argument(
        "--oracle-cap-on",
        choices=("evaluated", "expanded"),
        default="expanded",
        help="what the Oracle's 7000-state cap counts (default: expanded states)",
    )
    args = p.parse_args(argv)
    configs = 2 if args.quick else args.configs
    max_moves = 300 if args.quick else args.max_moves
    trials = [
        {"planner": pl, "config_seed": args.seed + i, "max_moves": max_moves, "oracle_cap_on": args.oracle_cap_on}
        for i in range(configs)
        for pl in PLANNERS
    ]
    rows = run_trials(trial, trials, "fig10b_13a", args=args)
    curves = {f"{r['planner']}:{r['config_seed']}": r.pop("curve") for r in rows}
    write_csv(args.out / "planners.csv", rows)
    write_json(args.out / "curves.json", curves)
    summary: dict = {
        "configs": configs,
        "paper": "faf1 ~4x fewer moves than faf0 and close to the Oracle; A* controller worse than the Oracle",
    }
    for pl in PLANNERS:
        rs = [r for r in rows if r["planner"] == pl]
        conv = [r["moves"] for r in rs if r["converged"]]
        summary[pl] = {
            "converged": len(conv),
            "runs": len(rs),
            "moves_mean": float(np.mean(conv)) if conv else None,
            "moves_median": float(np.median(conv)) if conv else None,
        }
    both = [
        (a["moves"], b["moves"])
        for a in rows
        if a["planner"] == "faf0" and a["converged"]
        for b in rows
        if b["planner"] == "faf1" and b["converged"] and b["config_seed"] == a["config_seed"]
    ]
    summary["faf0_over_faf1_moves_ratio"] = float(np.mean([a / b for a, b in both])) if both else None
    write_json(args.out / "summary.json", summary)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    colors = dict(zip(PLANNERS, ("k", "tab:orange", "tab:red", "tab:blue"), strict=False))
    for key, curve in curves.items():
        pl = key.split(":")[0]
        a1.plot(np.arange(len(curve)), np.asarray(curve) / 2.0, color=colors[pl], lw=0.8, alpha=0.7)
    for pl in PLANNERS:
        a1.plot([], [], color=colors[pl], label=pl)
    a1.axhline(1.0, color="grey", ls=":", lw=0.8)
    a1.set_xscale("symlog", linthresh=100)
    a1.set_xlim(left=0)
    a1.set_xlabel("moves")
    a1.set_ylabel("COM distance to goal (module diameters)")
    a1.legend()
    data = [[r["moves"] for r in rows if r["planner"] == pl and r["converged"]] for pl in PLANNERS]
    a2.boxplot([d if d else [np.nan] for d in data], tick_labels=PLANNERS)
    a2.set_yscale("log")
    a2.set_ylabel("moves to converge (converged runs)")
    a2.set_title(f"TS2, {configs} configurations")
    fig.tight_layout()
    save_figure(fig, args.out / "fig10b_13a.png")
    print(f"summary -> {args.out / 'summary.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

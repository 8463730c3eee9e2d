"""Fig. 10A: sweep of the heuristic scale C of the A* search-based controller (paper section 5.2).

For every C in {0.6, 0.7, 0.8, 0.9, 1.0} and each of 10 TS2 configurations (seeds
``1000 * --seed + k``), run :func:`planners.astar_controller.plan_astar_controller` to the paper's
2R global test and record: converged?, converged without any capped planning call (the paper's
"within the allotted number of expanded states"), moves, evaluated states, and the moves at which
the COM first came within 4R and 2R of the goal.

Outputs (in --out): ``fig10a_runs.csv`` (one row per run), ``fig10a_traces.json`` (COM distance
after every move) and ``fig10a_c_sweep.png``.

    python -m experiments.fig10a_c_sweep --out results/fig10a          # full study
    python -m experiments.fig10a_c_sweep --quick --out /tmp/fig10a     # 2 configs x 2 C, < 60 s
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.args import nonneg_float, positive_int
from experiments.common import base_parser, config_seeds, run_main, run_trials, save_figure, write_csv, write_json
from planners.astar import DEFAULT_STATE_CAP
from planners.astar_controller import plan_astar_controller
from planners.plan import PlanResult
from planners.registry import published_kwargs
from planners.scenarios import Scenario, ts2

C_VALUES: tuple[float, ...] = (0.6, 0.7, 0.8, 0.9, 1.0)
N_CONFIGS: int = 10
N_MODULES: int = 10

CSV_FIELDS = [
    "C",
    "config_seed",
    "converged",
    "converged_within_cap",
    "moves",
    "evaluated_states",
    "replans",
    "livelock_moves",
    "capped_calls",
    "first_cap_move",
    "exhausted_calls",
    "stuck_moves",
    "moves_to_4R",
    "moves_to_2R",
    "final_distance_R",
    "gave_up",
    "wall_time_s",
]


def com_distances(scenario: Scenario, result: PlanResult) -> np.ndarray:
    """COM distance to the goal (R) of the initial state and after every move."""
    states = [scenario.modules] + list(result.centers)
    return np.array([float(np.hypot(*(np.mean(c, axis=0) - scenario.goal))) for c in states])


def first_within(distances: np.ndarray, radius: float) -> int | None:
    """Number of moves until the COM first lies within ``radius`` of the goal (None: never)."""
    hits = np.flatnonzero(distances <= radius)
    return int(hits[0]) if len(hits) else None


def run_one(params: dict[str, Any], max_moves: int, state_cap: int) -> dict[str, Any]:
    sc = ts2(N_MODULES, params["config_seed"])
    res = plan_astar_controller(
        sc,
        seed=params["config_seed"],
        C=params["C"],
        state_cap=state_cap,
        convergence_radius=2.0,
        max_moves=max_moves,
        **published_kwargs("astar"),
    )
    dist = com_distances(sc, res)
    st = res.stats
    return {
        "converged": res.converged,
        "converged_within_cap": bool(res.converged and st["capped_calls"] == 0),
        "moves": len(res.moves),
        "evaluated_states": res.evaluated_states,
        "replans": st["replans"],
        "livelock_moves": st["livelock_moves"],
        "capped_calls": st["capped_calls"],
        "first_cap_move": st["first_cap_move"],
        "stuck_moves": st["stuck_moves"],
        "exhausted_calls": st["exhausted_calls"],
        "moves_to_4R": first_within(dist, 4.0),
        "moves_to_2R": first_within(dist, 2.0),
        "final_distance_R": round(float(dist[-1]), 4),
        "gave_up": res.gave_up,
        "distances": np.round(dist, 4).tolist(),
    }


def summarise(rows: Sequence[dict[str, Any]], c_values: Sequence[float]) -> list[dict[str, Any]]:
    """Per C: runs, converged, converged within the cap, median moves / moves to 4R and 2R."""
    out = []
    for c in c_values:
        rs = [r for r in rows if r["C"] == c]

        def med(key: str, rs: list[dict[str, Any]] = rs) -> float | None:
            vals = [r[key] for r in rs if r[key] is not None]
            return float(np.median(vals)) if vals else None

        out.append(
            {
                "C": c,
                "runs": len(rs),
                "converged": sum(r["converged"] for r in rs),
                "converged_within_cap": sum(r["converged_within_cap"] for r in rs),
                "median_moves_converged": med("moves") if any(r["converged"] for r in rs) else None,
                "median_moves_to_4R": med("moves_to_4R"),
                "median_moves_to_2R": med("moves_to_2R"),
                "reached_4R": sum(r["moves_to_4R"] is not None for r in rs),
                "median_evaluated_states": med("evaluated_states"),
            }
        )
    return out


def make_figure(rows: Sequence[dict[str, Any]], c_values: Sequence[float], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = summarise(rows, c_values)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    x = np.arange(len(c_values))
    ax.bar(x - 0.2, [s["converged"] for s in summary], 0.4, label="converged (2R)")
    ax.bar(x + 0.2, [s["converged_within_cap"] for s in summary], 0.4, label="... with no capped A* call")
    ax.set_xticks(x, [f"{c:g}" for c in c_values])
    ax.set_xlabel("C")
    ax.set_ylabel(f"runs (of {summary[0]['runs']})")
    ax.legend(fontsize=8)
    ax.set_title("Convergence per C")

    ax = axes[1]
    for i, c in enumerate(c_values):
        for key, off, mk in (("moves_to_4R", -0.12, "o"), ("moves_to_2R", 0.12, "s")):
            vals = [r[key] for r in rows if r["C"] == c and r[key] is not None]
            ax.scatter(
                np.full(len(vals), i + off),
                vals,
                marker=mk,
                s=18,
                color="tab:blue" if key.endswith("4R") else "tab:red",
                label=("to 4R" if key.endswith("4R") else "to 2R") if i == 0 else None,
            )
    ax.set_xticks(x, [f"{c:g}" for c in c_values])
    ax.set_xlabel("C")
    ax.set_ylabel("moves")
    ax.set_title("Moves until the COM is within 4R / 2R")
    ax.legend(fontsize=8)

    ax = axes[2]
    cmap = plt.get_cmap("viridis")
    for i, c in enumerate(c_values):
        for j, r in enumerate(r for r in rows if r["C"] == c):
            ax.plot(
                r["distances"],
                color=cmap(i / max(len(c_values) - 1, 1)),
                lw=0.8,
                alpha=0.7,
                label=f"C = {c:g}" if j == 0 else None,
            )
    ax.axhline(4.0, color="gray", ls=":", lw=0.8)
    ax.axhline(2.0, color="gray", ls="--", lw=0.8)
    ax.set_xlabel("moves")
    ax.set_ylabel("COM distance to goal (R)")
    ax.set_title("Distance to goal per run")
    ax.legend(fontsize=8)
    fig.suptitle("Fig. 10A: A* controller, C sweep on TS2 (N = 10)")
    fig.tight_layout()
    path = save_figure(fig, path)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = base_parser("Fig. 10A: C sweep of the A* search-based controller on TS2.", "fig10a_c_sweep")
    p.add_argument(
        "--configs",
        type=positive_int,
        default=None,
        help=f"number of TS2 configurations (default {N_CONFIGS}; --quick 2)",
    )
    p.add_argument(
        "--C",
        type=nonneg_float,
        nargs="+",
        default=None,
        help="values of C (default 0.6 0.7 0.8 0.9 1.0; --quick 0.7 1.0)",
    )
    p.add_argument(
        "--max-moves", type=positive_int, default=None, help="move budget per run (default 2000; --quick 60)"
    )
    p.add_argument(
        "--state-cap",
        type=positive_int,
        default=None,
        help=f"states per A* call (default {DEFAULT_STATE_CAP}; --quick 2000)",
    )
    args = p.parse_args(argv)
    if args.quick:
        n_cfg, c_values, max_moves, cap = 2, [0.7, 1.0], 60, 2000
    else:
        n_cfg, c_values, max_moves, cap = N_CONFIGS, list(C_VALUES), 2000, DEFAULT_STATE_CAP
    n_cfg = n_cfg if args.configs is None else args.configs
    c_values = c_values if args.C is None else args.C
    max_moves = max_moves if args.max_moves is None else args.max_moves
    cap = cap if args.state_cap is None else args.state_cap
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    trials = [{"C": c, "config_seed": s} for c in c_values for s in config_seeds(args.seed, n_cfg)]
    rows = run_trials(
        lambda t: run_one(t, max_moves, cap),
        trials,
        "fig10a",
        args=args,
        settings={"max_moves": max_moves, "state_cap": cap},
    )
    write_csv(out / "fig10a_runs.csv", rows, CSV_FIELDS)
    write_json(
        out / "fig10a_traces.json",
        {
            "params": {"max_moves": max_moves, "state_cap": cap, "seed": args.seed},
            "summary": summarise(rows, c_values),
            "runs": [{"C": r["C"], "config_seed": r["config_seed"], "distances": r["distances"]} for r in rows],
        },
    )
    make_figure(rows, c_values, out / "fig10a_c_sweep.png")
    for s in summarise(rows, c_values):
        print(s, file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

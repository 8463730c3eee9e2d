"""Figs. 11A/B: the redundancy penalty alpha of the A* search-based controller (paper 5.2, Eq. 4-5).

For alpha in {0, 2, 4, 6} and 20 TS2 configurations (seeds ``1000 * --seed + k``), run the
controller (C = 0.7) until the COM is within 4R of the goal (as the paper reports Fig. 11), and
record the moves and the mean connections per module (mean over plan states, initial state
included, of occupied connectors / N; SPEC 6.8). Both are compared across alpha with a one-way
repeated-measures ANOVA (correlated samples; subjects = configurations, treatment = alpha), the
test the paper reports (F(3,57) = 663 for connections, F(3,57) = 1.32, p = 0.28 for moves).

Outputs (in --out): ``fig11_runs.csv``, ``fig11_anova.json`` and ``fig11_redundancy.png``.

    python -m experiments.fig11_redundancy --out results/fig11
    python -m experiments.fig11_redundancy --quick --out /tmp/fig11     # 3 configs x 2 alphas
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as sps

from donuts_core.args import nonneg_float, positive_int
from experiments.common import base_parser, config_seeds, run_main, run_trials, save_figure, write_csv, write_json
from planners.astar import DEFAULT_STATE_CAP
from planners.astar_controller import connections_per_module, plan_astar_controller
from planners.registry import published_kwargs
from planners.scenarios import ts1, ts2

ALPHAS: tuple[float, ...] = (0.0, 2.0, 4.0, 6.0)
N_CONFIGS: int = 20
N_MODULES: int = 10
CONVERGENCE_4R: float = 4.0

CSV_FIELDS = [
    "alpha",
    "config_seed",
    "converged",
    "moves",
    "mean_connections",
    "evaluated_states",
    "replans",
    "livelock_moves",
    "capped_calls",
    "exhausted_calls",
    "stuck_moves",
    "gave_up",
    "wall_time_s",
]


def rm_anova(data: np.ndarray) -> dict[str, float]:
    """One-way repeated-measures ANOVA (correlated samples).

    ``data`` has one row per subject (configuration) and one column per treatment (alpha).
    With n subjects, k treatments, grand mean M:

    * SS_total     = sum (x_ij - M)^2
    * SS_treatment = n sum_j (mean_j - M)^2          df1 = k - 1
    * SS_subjects  = k sum_i (mean_i - M)^2
    * SS_error     = SS_total - SS_treatment - SS_subjects, df2 = (n - 1)(k - 1)
    * F = (SS_treatment / df1) / (SS_error / df2), p = P(F(df1, df2) > F).
    """
    x = np.asarray(data, dtype=float)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 2:
        raise ValueError("rm_anova needs a (subjects >= 2) x (treatments >= 2) array")
    n, k = x.shape
    grand = x.mean()
    ss_total = float(((x - grand) ** 2).sum())
    ss_treat = float(n * ((x.mean(axis=0) - grand) ** 2).sum())
    ss_subj = float(k * ((x.mean(axis=1) - grand) ** 2).sum())
    ss_err = ss_total - ss_treat - ss_subj
    df1, df2 = k - 1, (n - 1) * (k - 1)
    ms_treat, ms_err = ss_treat / df1, ss_err / df2
    if ms_err > 0:
        f = ms_treat / ms_err
        p = float(sps.f.sf(f, df1, df2))
    else:  # no residual variance: F undefined (0/0) or infinite
        f, p = (float("inf"), 0.0) if ms_treat > 0 else (float("nan"), float("nan"))
    return {
        "F": float(f),
        "df1": df1,
        "df2": df2,
        "p": p,
        "SS_treatment": ss_treat,
        "SS_subjects": ss_subj,
        "SS_error": float(ss_err),
        "SS_total": ss_total,
        "n_subjects": n,
        "n_treatments": k,
    }


def run_one(params: dict[str, Any], max_moves: int, state_cap: int) -> dict[str, Any]:
    sc = ts2(N_MODULES, params["config_seed"])
    res = plan_astar_controller(
        sc,
        seed=params["config_seed"],
        alpha=params["alpha"],
        state_cap=state_cap,
        convergence_radius=CONVERGENCE_4R,
        max_moves=max_moves,
        **published_kwargs("astar"),
    )
    st = res.stats
    return {
        "converged": res.converged,
        "moves": len(res.moves),
        "mean_connections": round(st["mean_connections"], 5),
        "evaluated_states": res.evaluated_states,
        "replans": st["replans"],
        "livelock_moves": st["livelock_moves"],
        "capped_calls": st["capped_calls"],
        "stuck_moves": st["stuck_moves"],
        "exhausted_calls": st["exhausted_calls"],
        "gave_up": res.gave_up,
    }


def matrix(
    rows: Sequence[dict[str, Any]],
    key: str,
    alphas: Sequence[float],
    seeds: Sequence[int],
    converged_only: bool = False,
) -> np.ndarray:
    """Subjects x treatments array of ``key``; with ``converged_only`` drop configurations with a failed run."""
    table = {(r["config_seed"], r["alpha"]): r for r in rows}
    keep = [s for s in seeds if not converged_only or all(table[(s, a)]["converged"] for a in alphas)]
    return np.array([[float(table[(s, a)][key]) for a in alphas] for s in keep]).reshape(len(keep), len(alphas))


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """JSON-safe copy: non-finite floats become None."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def analyse(rows: Sequence[dict[str, Any]], alphas: Sequence[float], seeds: Sequence[int]) -> dict[str, Any]:
    out: dict[str, Any] = {"alphas": list(alphas), "config_seeds": list(seeds)}
    for key in ("mean_connections", "moves"):
        for tag, conv in (("all_runs", False), ("all_converged_configs", True)):
            m = matrix(rows, key, alphas, seeds, conv)
            entry: dict[str, Any] = {
                "means": m.mean(axis=0).tolist() if len(m) else [],
                "sds": m.std(axis=0, ddof=1).tolist() if len(m) > 1 else [],
            }
            entry["anova"] = _finite(rm_anova(m)) if len(m) >= 2 else None
            out[f"{key}/{tag}"] = entry
    out["converged_per_alpha"] = [sum(r["converged"] for r in rows if r["alpha"] == a) for a in alphas]
    out["double_row_connections"] = connections_per_module(ts1(N_MODULES).collective())
    return out


def make_figure(
    rows: Sequence[dict[str, Any]], alphas: Sequence[float], seeds: Sequence[int], result: dict[str, Any], path: Path
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, label, tag in (
        (axes[0], "moves", "moves to 4R", "A"),
        (axes[1], "mean_connections", "mean connections per module", "B"),
    ):
        m = matrix(rows, key, alphas, seeds)
        for row in m:
            ax.plot(alphas, row, color="0.75", lw=0.7, marker=".")
        ax.errorbar(
            alphas,
            m.mean(axis=0),
            yerr=m.std(axis=0, ddof=1) if len(m) > 1 else None,
            color="k",
            lw=2,
            marker="o",
            capsize=4,
            label="mean +- sd",
        )
        a = result[f"{key}/all_runs"]["anova"]
        if a is not None and a["F"] is not None:
            ax.set_title(f"Fig. 11{tag}: F({a['df1']},{a['df2']}) = {a['F']:.3g}, p = {a['p']:.2g}")
        ax.set_xlabel("alpha")
        ax.set_ylabel(label)
        ax.set_xticks(list(alphas))
    axes[1].axhline(
        result["double_row_connections"],
        color="tab:red",
        ls="--",
        lw=1,
        label=f"double row ({result['double_row_connections']:.1f})",
    )
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = save_figure(fig, path)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    p = base_parser("Figs. 11A/B: redundancy penalty alpha of the A* controller on TS2.", "fig11_redundancy")
    p.add_argument(
        "--configs",
        type=positive_int,
        default=None,
        help=f"number of TS2 configurations (default {N_CONFIGS}; --quick 3)",
    )
    p.add_argument(
        "--alpha", type=nonneg_float, nargs="+", default=None, help="values of alpha (default 0 2 4 6; --quick 0 4)"
    )
    p.add_argument(
        "--max-moves", type=positive_int, default=None, help="move budget per run (default 2000; --quick 100)"
    )
    p.add_argument(
        "--state-cap",
        type=positive_int,
        default=None,
        help=f"states per A* call (default {DEFAULT_STATE_CAP}; --quick 2000)",
    )
    args = p.parse_args(argv)
    if args.quick:
        n_cfg, alphas, max_moves, cap = 3, [0.0, 4.0], 100, 2000
    else:
        n_cfg, alphas, max_moves, cap = N_CONFIGS, list(ALPHAS), 2000, DEFAULT_STATE_CAP
    n_cfg = n_cfg if args.configs is None else args.configs
    alphas = alphas if args.alpha is None else args.alpha
    max_moves = max_moves if args.max_moves is None else args.max_moves
    cap = cap if args.state_cap is None else args.state_cap
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    seeds = config_seeds(args.seed, n_cfg)

    trials = [{"alpha": a, "config_seed": s} for a in alphas for s in seeds]
    rows = run_trials(
        lambda t: run_one(t, max_moves, cap),
        trials,
        "fig11",
        args=args,
        settings={"max_moves": max_moves, "state_cap": cap},
    )
    write_csv(out / "fig11_runs.csv", rows, CSV_FIELDS)
    result = analyse(rows, alphas, seeds)
    result["params"] = {
        "max_moves": max_moves,
        "state_cap": cap,
        "seed": args.seed,
        "C": 0.7,
        "convergence_radius": CONVERGENCE_4R,
    }
    write_json(out / "fig11_anova.json", result)
    make_figure(rows, alphas, seeds, result, out / "fig11_redundancy.png")
    for key in ("mean_connections/all_runs", "moves/all_runs"):
        print(key, result[key]["means"], result[key]["anova"], file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

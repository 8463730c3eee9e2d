"""TS4 clutter study (not in the paper): every planner on seeded clutter scenarios at several densities.

    python -m experiments.ts4_clutter [--out out/ts4_clutter] [--quick] [--densities 0.02 0.04 0.06]
        [--scenarios 17] [--first-seed 10000] [--sweeps faf astar oracle] [--rules ours published] [--planners faf1 ...]
        [--workers 1] [--resume]
    python -m experiments.ts4_clutter --combine A/ts4_faf.trials.csv B/ts4_astar.trials.csv ... --out DIR

Scenarios ``ts4_seeded(10, density, seed)`` (planners.scenarios.ClutterParams: convex obstacles
0.6-1.2 R in circumradius, gaps >= 2R, in a 12 R wide corridor from the TS1 cluster to its goal
20 R away), seeds ``first_seed + k``; the recovery rules were developed on seeds 0-99, so the
default seeds (from 10000) are held out. Planners: the Oracle, the A*-based controller, faf0, faf1,
faf1-i, faf1-ii as shipped (mode "ours"), and the faf1 family as published (recovery and escapes
off, see experiments.planner_study). The planner seed is the scenario seed. oracle-h0 is left out:
it does not converge beyond 2.5 R even on TS1 (Fig. 9A).

Three sweeps, each resumable: ``ts4_faf`` (the faf family, seconds per run), ``ts4_astar`` and
``ts4_oracle`` (up to minutes per run). Writes ``runs.csv``, ``summary.json``,
``summary.md``, ``ts4_clutter.png`` (outcomes and moves per density) and ``ts4_scenarios.png``.
``--combine`` runs nothing: it summarises the finished trials of results stores written by
earlier runs (sweeps run at different times, or re-run for one set of rules); where two stores
hold the same planner, rules, density and scenario, the later store on the command line wins.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from donuts_core.args import nonneg_int, positive_float, positive_int
from donuts_core.fileio import atomic_write_text
from experiments.common import (
    base_parser,
    run_main,
    run_trials,
    save_figure,
    write_csv,
    write_json,
)
from experiments.planner_study import (
    label,
    markdown_table,
    paired,
    plot_outcomes,
    run_planner,
    summarise_group,
)
from planners.scenarios import ts4_seeded

FAF = (
    ("faf0", "ours"),
    ("faf1", "ours"),
    ("faf1-i", "ours"),
    ("faf1-ii", "ours"),
    ("faf1", "published"),
    ("faf1-i", "published"),
    ("faf1-ii", "published"),
)
ASTAR = (("astar", "ours"),)
ORACLE = (("oracle", "ours"),)
DENSITIES = (0.02, 0.04, 0.06)
SWEEPS = ("faf", "astar", "oracle")
FULL_BUDGET: dict[str, dict] = {name: {"max_moves": 3000} for name in ("faf0", "faf1", "faf1-i", "faf1-ii")}
"""The faf family stops at 3000 moves (Fig. 13B's cap; converging runs need far fewer); the Oracle
and the A* controller run with their defaults."""
QUICK_BUDGET = {
    "oracle": {"state_cap": 60},
    "astar": {"state_cap": 150, "max_moves": 25, "run_state_budget": 3000},
    "faf0": {"max_moves": 60},
    "faf1": {"max_moves": 120},
    "faf1-i": {"max_moves": 120},
    "faf1-ii": {"max_moves": 120},
}


def trial(params: dict) -> dict:
    sc = ts4_seeded(10, params["density"], params["scenario_seed"])
    out = run_planner(sc, params["planner"], params["mode"], params["scenario_seed"], params["budget"])
    out["obstacles"] = len(sc.obstacles)
    return out


def combine_stores(paths: list[Path]) -> list[dict]:
    """The finished trials of results stores, as run_trials rows (params, result, wall time).

    A later store replaces an earlier one's row for the same planner, rules, density and scenario.
    """
    from donuts_core.errors import DonutsError
    from donuts_core.sweep import ResultStore

    rows: dict[tuple, dict] = {}
    for path in paths:
        if not path.is_file():
            raise DonutsError(f"--combine: no results store {path}")
        for trial in ResultStore(path).load().values():  # trial order; a torn last line is dropped
            if trial.ok:
                row = trial.row()
                rows[(row["planner"], row["mode"], row["density"], row["scenario_seed"])] = row
    if not rows:
        raise DonutsError("--combine: the stores hold no finished trials")
    return sorted(rows.values(), key=lambda r: (r["density"], r["scenario_seed"], r["planner"], r["mode"]))


def plot_scenarios(densities, seed: int, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(densities), figsize=(4.2 * len(densities), 4.2), squeeze=False)
    for ax, d in zip(axes[0], densities, strict=False):
        sc = ts4_seeded(10, d, seed)
        for poly in sc.obstacles:
            ax.fill(*np.asarray(poly).T, color="grey")
        for c in sc.modules:
            ax.add_patch(plt.Circle(c, 1.0, fill=False, color="tab:blue"))
        ax.plot(*sc.goal, "r*", ms=12)
        ax.set_aspect("equal")
        ax.autoscale()
        ax.set_title(f"density {d:g}: {len(sc.obstacles)} obstacles (seed {seed})", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "ts4_clutter")
    p.add_argument(
        "--densities",
        type=positive_float,
        nargs="+",
        default=list(DENSITIES),
        help="obstacle densities (covered fraction of the corridor; --quick: the first)",
    )
    p.add_argument("--scenarios", type=positive_int, default=17, help="scenarios per density (--quick: 2)")
    p.add_argument("--first-seed", type=nonneg_int, default=10000, help="seed of the first scenario")
    p.add_argument(
        "--sweeps",
        nargs="+",
        choices=SWEEPS,
        default=list(SWEEPS),
        help="run only these sweeps (the summary covers the rows present); default all",
    )
    p.add_argument(
        "--rules",
        nargs="+",
        choices=("ours", "published"),
        default=["ours", "published"],
        help="faf sweep: our rules, the paper's as published, or both (default)",
    )
    p.add_argument(
        "--planners",
        nargs="+",
        choices=sorted({pl for pl, _ in FAF}),
        default=None,
        help="faf sweep: only these planners (default all)",
    )
    p.add_argument(
        "--combine",
        type=Path,
        nargs="+",
        metavar="STORE",
        help="summarise the finished trials of these results stores (*.trials.csv) instead of running "
        "(default: run the sweeps)",
    )
    args = p.parse_args(argv)
    densities = [args.densities[0]] if args.quick else args.densities
    n = 2 if args.quick else args.scenarios
    budget = QUICK_BUDGET if args.quick else FULL_BUDGET
    seeds = [args.first_seed + k for k in range(n)]

    def trials(planners):
        return [
            {"planner": pl, "mode": mode, "density": d, "scenario_seed": s, "budget": budget.get(pl, {})}
            for d in densities
            for s in seeds
            for pl, mode in planners
            if (mode in args.rules and (args.planners is None or pl in args.planners)) or pl in ("astar", "oracle")
        ]

    if args.combine:
        rows = combine_stores(args.combine)
        densities = sorted({r["density"] for r in rows})
        seeds = sorted({r["scenario_seed"] for r in rows})
        n = len(seeds)
    else:
        rows = run_trials(trial, trials(FAF), "ts4_faf", args=args) if "faf" in args.sweeps else []
        rows += run_trials(trial, trials(ASTAR), "ts4_astar", args=args) if "astar" in args.sweeps else []
        rows += run_trials(trial, trials(ORACLE), "ts4_oracle", args=args) if "oracle" in args.sweeps else []
    for r in rows:
        r["label"] = label(r)
    write_csv(args.out / "runs.csv", rows)
    labels = list(dict.fromkeys(label(r) for r in rows))
    labels = [x for x in ("oracle", "astar") if x in labels] + [x for x in labels if x not in ("oracle", "astar")]

    def scenario_key(r):
        return (r["density"], r["scenario_seed"])

    summary: dict = {
        "densities": densities,
        "scenarios_per_density": n,
        "seeds": [seeds[0], seeds[-1]],
        "note": "TS4 is not in the paper; see docs/results_kinematic.md",
    }
    groups_by_density = {}
    rows_by_density = {}
    md = []
    for d in densities:
        rs = [r for r in rows if r["density"] == d]
        groups = {name: summarise_group([r for r in rs if label(r) == name]) for name in labels}
        groups_by_density[f"density {d:g}"] = groups
        rows_by_density[f"density {d:g}"] = rs
        summary[f"density_{d:g}"] = groups
        md.append(f"### density {d:g} ({n} scenarios)\n\n" + markdown_table(groups))
    overall = {name: summarise_group([r for r in rows if label(r) == name]) for name in labels}
    summary["all"] = overall
    md.append(f"### all densities ({n * len(densities)} scenarios)\n\n" + markdown_table(overall))
    summary["where_astar_converges"] = {a: paired(rows, scenario_key, a, "astar") for a in labels if a != "astar"}
    lines = [
        "| planner | converged where astar converged | fraction | moves / astar moves (both converged) |",
        "|---|---|---|---|",
    ]
    for a, pr in summary["where_astar_converges"].items():
        lines.append(f"| {a} | {pr['a_also']}/{pr['b_converged']} | {pr['fraction']} | {pr['moves_ratio_of_means']} |")
    md.append("### where the A*-based controller converges\n\n" + "\n".join(lines) + "\n")
    write_json(args.out / "summary.json", summary)
    atomic_write_text(args.out / "summary.md", "\n".join(md))
    plot_outcomes(groups_by_density, rows_by_density, args.out / "ts4_clutter.png", "TS4")
    plot_scenarios(densities, seeds[0], args.out / "ts4_scenarios.png")
    pr = summary["where_astar_converges"].get("faf1", {})
    print(
        f"faf1 converged on {pr.get('a_also')}/{pr.get('b_converged')} of the scenarios where astar did -> {args.out}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

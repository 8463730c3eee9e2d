"""TS2 live-lock study (not in the paper): how often each on-board planner live-locks, with and without escapes.

    python -m experiments.ts2_livelock [--out out/ts2_livelock] [--quick] [--configs 50] [--first-seed 0]
        [--fig9b DIR] [--sweeps faf astar] [--workers 1] [--resume]

Configurations ``ts2(10, k)``, k = first_seed .. first_seed + configs - 1 (the default 0..49 are the
first 50 of Fig. 9B's 55 and include Fig. 10A's ten), planner seed = k. Every on-board planner
(A*-based controller, faf0, faf1, faf1-i, faf1-ii) runs as published (the paper's rules, cycles only
counted) and as shipped (live-lock escapes and the stall stop; experiments.planner_study). The
Oracle is one search and cannot live-lock; with ``--fig9b DIR`` its rows for the same
configurations (7000 expanded states, the default budget) are read from ``DIR/fig9b.csv`` into the
summary. Writes ``runs.csv``, ``summary.json``, ``summary.md`` and ``ts2_livelock.png``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from donuts_core.args import nonneg_int, positive_int
from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_text
from experiments.common import (
    base_parser,
    load_rows,
    run_main,
    run_trials,
    write_csv,
    write_json,
)
from experiments.planner_study import (
    MODES,
    label,
    markdown_table,
    paired,
    plot_outcomes,
    run_planner,
    summarise_group,
)
from planners.scenarios import ts2

FAF = ("faf0", "faf1", "faf1-i", "faf1-ii")
SWEEPS = ("faf", "astar")
QUICK_BUDGET = {
    "astar": {"state_cap": 300, "max_moves": 40},
    "faf0": {"max_moves": 80},
    "faf1": {"max_moves": 150},
    "faf1-i": {"max_moves": 150},
    "faf1-ii": {"max_moves": 150},
}


def trial(params: dict) -> dict:
    sc = ts2(10, params["config_seed"])
    return run_planner(sc, params["planner"], params["mode"], params["config_seed"], params["budget"])


def oracle_rows(folder: Path, seeds: list[int]) -> list[dict]:
    """The Oracle's Fig. 9B runs (cap on expanded states) for ``seeds``, as study rows."""
    path = folder / "fig9b.csv"
    if not path.exists():
        raise DonutsError(f"--fig9b: {path} not found (run python -m experiments.fig9b_oracle_ts2 first)")
    out = []
    for r in load_rows(path):
        if r["cap_on"] == "expanded" and int(r["config_seed"]) in seeds:
            conv = r["converged"] == "True"
            out.append(
                {
                    "planner": "oracle",
                    "mode": "ours",
                    "config_seed": int(r["config_seed"]),
                    "converged": conv,
                    "outcome": "converged" if conv else "state cap",
                    "moves": int(r["moves"]),
                    "final_com_distance_R": None,  # fig9b.csv does not record it
                    "cycles": 0,
                    "ended_livelocked": False,
                }
            )
    return out


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "ts2_livelock")
    p.add_argument("--configs", type=positive_int, default=50, help="TS2 configurations (--quick: 2)")
    p.add_argument("--first-seed", type=nonneg_int, default=0, help="seed of the first configuration")
    p.add_argument(
        "--fig9b", type=Path, default=None, help="folder of a fig9b_oracle_ts2 run (adds the Oracle; default: none)"
    )
    p.add_argument(
        "--sweeps",
        nargs="+",
        choices=SWEEPS,
        default=list(SWEEPS),
        help="run only these sweeps (the summary covers the rows present); default all",
    )
    args = p.parse_args(argv)
    n = 2 if args.quick else args.configs
    budget = QUICK_BUDGET if args.quick else {}
    seeds = [args.first_seed + k for k in range(n)]

    def trials(planners):
        return [
            {"planner": pl, "mode": mode, "config_seed": s, "budget": budget.get(pl, {})}
            for s in seeds
            for pl in planners
            for mode in MODES
        ]

    # --fig9b only adds finished rows to the summary: not a setting the trials depend on
    run_args = argparse.Namespace(**{k: v for k, v in vars(args).items() if k != "fig9b"})
    rows = run_trials(trial, trials(FAF), "ts2_faf", args=run_args) if "faf" in args.sweeps else []
    rows += run_trials(trial, trials(("astar",)), "ts2_astar", args=run_args) if "astar" in args.sweeps else []
    if args.fig9b is not None:
        rows += oracle_rows(args.fig9b, seeds)
    for r in rows:
        r["label"] = label(r)
    write_csv(args.out / "runs.csv", rows)
    labels = list(dict.fromkeys(label(r) for r in rows))
    order = [x for x in ("oracle", "astar", "astar (published)") if x in labels]
    labels = order + [x for x in labels if x not in order]
    groups = {name: summarise_group([r for r in rows if label(r) == name]) for name in labels}
    summary = {
        "configs": n,
        "seeds": [seeds[0], seeds[-1]],
        "planners": groups,
        "note": "cycled: a configuration recurred 3 times at least once; ended live-locked: did not "
        "converge and cycled",
        "where_astar_converges": {
            a: paired(rows, lambda r: r["config_seed"], a, "astar") for a in labels if a != "astar"
        },
    }
    write_json(args.out / "summary.json", summary)
    atomic_write_text(args.out / "summary.md", f"### TS2, {n} configurations\n\n" + markdown_table(groups))
    plot_outcomes(
        {f"TS2, {n} configurations": groups},
        {f"TS2, {n} configurations": rows},
        args.out / "ts2_livelock.png",
        "live-locks",
    )
    print(f"summary -> {args.out / 'summary.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

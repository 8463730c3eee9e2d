"""Shared parts of the planner robustness studies (ts4_clutter, ts2_livelock): one trial, the summary.

A trial runs one planner on one scenario in one *mode*:

* ``"ours"``: the planner as this package ships it: live-lock escapes, the stall stop and, for the
  faf1 family, the clutter recovery (:mod:`planners.progress`, :mod:`planners.faf`);
* ``"published"``: the paper's rules only (:func:`planners.registry.published_kwargs`), with the
  run still watched, so that its live-lock cycles are counted.

The Oracle is a single search and has no modes. Outcomes are the categories of
:data:`planners.progress.STOP_KINDS` (``converged`` when it converged). A run *cycled* when the
monitor saw a configuration recur ``revisits`` times at least once; it *ended live-locked* when it
did not converge and cycled (published mode: nothing broke the cycle; ours: the run stopped as
"live-lock" after its escapes).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from planners.plan import PlanResult
from planners.progress import STOP_KINDS, stop_kind
from planners.registry import get_planner, published_kwargs
from planners.scenarios import Scenario

MODES = ("ours", "published")
OUTCOMES = ("converged", *STOP_KINDS, "other")


def run_planner(sc: Scenario, planner: str, mode: str, seed: int, budget: dict[str, Any]) -> dict[str, Any]:
    """Plan ``sc`` and return the study's metrics (JSON-able)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
    kwargs: dict[str, Any] = dict(budget)
    if mode == "published":
        kwargs.update(published_kwargs(planner))
    res: PlanResult = get_planner(planner)(sc, seed=seed, **kwargs)
    return planner_metrics(sc, res)


def planner_metrics(sc: Scenario, res: PlanResult) -> dict[str, Any]:
    """The study's metrics (JSON-able) of a finished plan ``res`` of ``sc``."""
    st = res.stats
    start = float(np.hypot(*(sc.modules.mean(axis=0) - sc.goal)))
    final = float(np.hypot(*(res.centers[-1].mean(axis=0) - sc.goal))) if res.centers else start
    kind = stop_kind(res.gave_up) if not res.converged else "converged"
    cycles = int(st.get("livelock_cycles", 0) or 0)
    return {
        "converged": bool(res.converged),
        "outcome": kind,
        "moves": len(res.moves),
        "final_com_distance_R": round(final, 4),
        "gave_up": res.gave_up or "",
        "evaluated_states": res.evaluated_states,
        "cycles": cycles,
        "first_cycle_move": st.get("first_cycle_move"),
        "escapes": st.get("livelock_escapes", 0),
        "ended_livelocked": (not res.converged) and cycles > 0,
        "detours": st.get("detours"),
        "blocked_holds": st.get("blocked_holds"),
        "engulfed": st.get("engulfed"),
        "escape_moves": st.get("escape_moves"),
        "search_escapes": st.get("search_escapes"),
        "lookahead_escapes": st.get("lookahead_escapes"),
        "random_moves": (st.get("random_moves") or 0) + (st.get("forced_random_moves") or 0)
        if "random_moves" in st
        else None,
    }


def label(row: dict[str, Any]) -> str:
    """The table label of a row's planner and mode (``faf1`` or ``faf1 (published)``)."""
    return row["planner"] if row.get("mode", "ours") == "ours" else f"{row['planner']} (published)"


def _median_or_none(values: list[float | None]) -> float | None:
    """The median of the known values (None where a planner does not report one, e.g. the Oracle)."""
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def summarise_group(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Convergence, moves, outcomes and live-locks of one planner over its runs."""
    conv = [r["moves"] for r in rows if r["converged"]]
    out: dict[str, Any] = {
        "runs": len(rows),
        "converged": len(conv),
        "moves_mean": round(float(np.mean(conv)), 1) if conv else None,
        "moves_median": float(np.median(conv)) if conv else None,
        "outcomes": {k: sum(r["outcome"] == k for r in rows) for k in OUTCOMES if any(r["outcome"] == k for r in rows)},
        "cycled": sum(int(r["cycles"]) > 0 for r in rows),
        "ended_livelocked": sum(bool(r["ended_livelocked"]) for r in rows),
        "final_distance_median_R": _median_or_none([r.get("final_com_distance_R") for r in rows]),
    }
    return out


def paired(rows: list[dict[str, Any]], key: Callable[[dict[str, Any]], Any], a: str, b: str) -> dict[str, Any]:
    """How often planner label ``a`` converges where ``b`` does, and their moves on common successes."""
    by = {(label(r), key(r)): r for r in rows}
    scen = sorted({key(r) for r in rows}, key=str)
    b_ok = [s for s in scen if (b, s) in by and by[(b, s)]["converged"]]
    both = [s for s in b_ok if (a, s) in by and by[(a, s)]["converged"]]
    moves = [(by[(a, s)]["moves"], by[(b, s)]["moves"]) for s in both]
    return {
        "where": b,
        "planner": a,
        "b_converged": len(b_ok),
        "a_also": len(both),
        "fraction": round(len(both) / len(b_ok), 4) if b_ok else None,
        "moves_ratio_of_means": round(float(np.mean([m for m, _ in moves]) / np.mean([n for _, n in moves])), 3)
        if moves
        else None,
    }


def markdown_table(groups: dict[str, dict[str, Any]]) -> str:
    """The summary as a markdown table (one row per planner label)."""
    head = (
        "| planner | converged | mean moves (conv.) | median | cycled | ended live-locked | stops (kind: runs) |\n"
        "|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for name, g in groups.items():
        stops = ", ".join(f"{k}: {v}" for k, v in g["outcomes"].items() if k != "converged") or "-"
        lines.append(
            f"| {name} | {g['converged']}/{g['runs']} | {g['moves_mean']} | {g['moves_median']} | "
            f"{g['cycled']} | {g['ended_livelocked']} | {stops} |"
        )
    return head + "\n".join(lines) + "\n"


def plot_outcomes(
    groups_by_panel: dict[str, dict[str, dict[str, Any]]], rows_by_panel: dict[str, list[dict]], path, title: str
) -> None:
    """Per panel (e.g. a density): outcome bars per planner, and moves of converged runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.common import save_figure

    panels = list(groups_by_panel)
    fig, axes = plt.subplots(2, len(panels), figsize=(4.6 * len(panels), 7.5), squeeze=False)
    colours = {
        "converged": "tab:green",
        "live-lock": "tab:red",
        "no progress": "tab:orange",
        "stuck": "tab:grey",
        "move cap": "tab:purple",
        "state cap": "tab:brown",
        "search exhausted": "tab:pink",
        "time limit": "tab:olive",
        "other": "k",
    }
    for j, panel in enumerate(panels):
        groups = groups_by_panel[panel]
        names = list(groups)
        x = np.arange(len(names))
        bottom = np.zeros(len(names))
        ax = axes[0, j]
        for kind in OUTCOMES:
            vals = np.array([groups[n]["outcomes"].get(kind, 0) for n in names], dtype=float)
            if vals.any():
                ax.bar(x, vals, bottom=bottom, color=colours[kind], label=kind)
                bottom += vals
        ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
        ax.set_title(f"{title}: {panel}", fontsize=9)
        ax.set_ylabel("runs")
        if j == len(panels) - 1:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax2 = axes[1, j]
        data = [[r["moves"] for r in rows_by_panel[panel] if label(r) == n and r["converged"]] for n in names]
        ax2.boxplot([d if d else [np.nan] for d in data], tick_labels=names)
        ax2.tick_params(axis="x", labelrotation=60, labelsize=7)
        ax2.set_ylabel("moves (converged runs)")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)

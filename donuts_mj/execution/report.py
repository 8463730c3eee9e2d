"""A short human-readable report of one execution: the planned and the actual paths drawn, the
achieved fraction per move type, the failure classes, and where the recording is.

``write_report(execution, plan, folder)`` writes ``report.md`` and ``report_paths.png`` from the
``execution.json`` and ``plan.json`` documents (no MuJoCo: it only reads them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from donuts_core.fileio import atomic_write_text, save_figure


def physical_com_path(execution: Mapping[str, Any], start_R: ArrayLike) -> np.ndarray:
    """(moves + 1, 2) COM after each executed move: the start layout with each record's mover put
    where the physics left it (``achieved_pose``), or where the resync snapped it."""
    centres = np.array(start_R, dtype=float)
    path = [centres.mean(axis=0)]
    for r in execution["moves"]:
        m = int(r["move"]["module"])
        if r.get("achieved"):
            centres[m] = r["achieved_pose"]["centre_R"]
        elif r.get("resync"):
            centres[m] = r["resync"]["centre_R"]
        path.append(centres.mean(axis=0))
    return np.array(path)


def move_type(record: Mapping[str, Any]) -> str:
    """The kind of move, for the per-type table: its direction and how many other modules the mover
    had to release (its contacts besides the pivot before the move)."""
    released = sum(1 for q in record.get("schedule", {}).get("pulses", ()) if q.get("purpose") == "release")
    return f"{record['move']['direction']}, {released} release pulse(s)"


def _rate_table(records: Sequence[Mapping[str, Any]]) -> list[str]:
    kinds: dict[str, list[bool]] = {}
    for r in records:
        kinds.setdefault(move_type(r), []).append(bool(r.get("achieved")))
    lines = ["| move type | moves | achieved | fraction |", "|---|---|---|---|"]
    for k in sorted(kinds):
        v = kinds[k]
        lines.append(f"| {k} | {len(v)} | {sum(v)} | {sum(v) / len(v):.0%} |")
    return lines


def _figure(execution: Mapping[str, Any], plan: Mapping[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenario = plan["scenario"]
    start = np.asarray(scenario["modules"], dtype=float)
    centers = plan.get("centers")  # a plan may leave them out or null (load_plan replays the moves)
    planned = np.array([np.asarray(c, dtype=float).mean(axis=0) for c in (centers if centers is not None else [start])])
    actual = physical_com_path(execution, start)
    fig, ax = plt.subplots(figsize=(6, 6))
    for poly in scenario.get("obstacles", []):
        p = np.asarray(poly, dtype=float)
        ax.fill(p[:, 0], p[:, 1], color="0.6")
    ax.plot(planned[:, 0], planned[:, 1], "--", color="tab:blue", label="planned COM (first plan)")
    ax.plot(actual[:, 0], actual[:, 1], "-", color="tab:red", label="executed COM (physics)")
    for c in start:
        ax.add_patch(plt.Circle(c, 1.0, fill=False, color="0.5", lw=0.5))
    final = np.asarray(execution["final"]["centres_R"], dtype=float)
    for c in final:
        ax.add_patch(plt.Circle(c, 1.0, fill=False, color="tab:red", lw=0.8))
    goal = scenario.get("goal")
    if goal is not None:
        ax.plot(*goal, "*", ms=14, color="gold", mec="k", label="goal")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (R)")
    ax.set_ylabel("y (R)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{execution['plan']['planner']} on {execution['plan']['scenario']}: start (grey), end (red)")
    out = save_figure(fig, path)
    plt.close(fig)
    return out


def write_report(
    execution: Mapping[str, Any],
    plan: Mapping[str, Any],
    folder: str | Path,
    rrd: str | None = None,
    name: str = "report",
) -> Path:
    """Write ``folder/NAME.md`` (and ``NAME_paths.png``); returns the markdown's path."""
    folder = Path(folder)
    s = execution["summary"]
    figure = _figure(execution, plan, folder / f"{name}_paths.png")
    outcomes = ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items(), key=lambda kv: -kv[1])) or "-"
    stop = f" ({s['error']})" if s.get("error") else ""  # why the run stopped, when it says
    lines = [
        f"# Execution of {execution['plan']['planner']} on {execution['plan']['scenario']}",
        "",
        f"Profile `{execution['profile']}`, primitive `{execution['primitive']['name']}`;"
        f" status **{s['status']}**{stop}.",
        "",
        f"* moves: {s['moves_executed']} executed of {s['moves_planned']} planned, **{s['moves_achieved']} achieved"
        f" ({0 if s['fraction_achieved'] is None else 100 * s['fraction_achieved']:.0f} %)**; {s['retries']} retries,"
        f" {s['recoveries']} recoveries, {s['replans']} re-plans",
        f"* final COM {s['final_com_distance_R']:.2f} R from the goal (convergence radius"
        f" {s['convergence_radius_R']:g} R): goal {'reached' if s['goal_reached'] else 'not reached'}",
        f"* outcome classes: {outcomes}",
        f"* {s['total_charges']} capacitor-bank charges, {s['total_energy_J']:.1f} J; "
        f"{s['sim_time_s']:.1f} s simulated,"
        f" {s['wall_time_s']:.1f} s wall",
        f"* recording: `{rrd}` (open with `rerun {rrd}`)" if rrd else "* recording: none",
        "",
        f"![paths]({figure.name})",
        "",
        *_rate_table(execution["moves"]),
        "",
    ]
    return atomic_write_text(folder / f"{name}.md", "\n".join(lines))

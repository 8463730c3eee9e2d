"""Summarise runs/physics_planning/*/ (plan.json, execution.json, load.txt) into summaries.json and summary.md.

python docs/results/physics_planning/summarise.py RUNS_DIR OUT_DIR
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from planners.move_success import load_table, move_class
from planners.plan import load_plan


def predicted(plan_path: Path) -> dict:
    """The table's view of the plan: mean predicted success and expected attempts of its moves."""
    table = load_table("gear-tuned")
    scenario, moves, _ = load_plan(plan_path)
    col = scenario.collective()
    ps = []
    for mv in moves:
        ps.append(table.class_success(move_class(col, mv)))
        col.apply(mv)
    return {
        "mean_predicted_success": round(sum(ps) / len(ps), 4) if ps else None,
        "expected_attempts": round(sum(1 / max(p, 0.05) for p in ps), 2),
    }


def main(runs: Path, out: Path) -> None:
    rows = []
    for d in sorted(p for p in runs.iterdir() if (p / "execution.json").is_file()):
        plan = json.loads((d / "plan.json").read_text())
        ex = json.loads((d / "execution.json").read_text())
        s = ex["summary"]
        rows.append(
            {
                "case": d.name,
                "physics": plan["params"].get("physics"),
                "plan_moves": len(plan["moves"]),
                "plan_wall_s": plan["stats"].get("wall_time_s"),
                **predicted(d / "plan.json"),
                "status": s["status"],
                "moves_executed": s["moves_executed"],
                "moves_achieved": s["moves_achieved"],
                "fraction_achieved": s["fraction_achieved"],
                "retries": s["retries"],
                "replans": s["replans"],
                "goal_reached": s["goal_reached"],
                "final_com_distance_R": s["final_com_distance_R"],
                "wall_time_s": s["wall_time_s"],
                "outcomes": s["outcomes"],
                "load": (d / "load.txt").read_text().strip() if (d / "load.txt").is_file() else None,
            }
        )
    (out / "summaries.json").write_text(json.dumps(rows, indent=1) + "\n")
    head = (
        "| case | --physics | planned moves | mean predicted p | executed | achieved | fraction | retries "
        "| re-plans | goal | final COM (R) | wall (s) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['case']} | {r['physics'] or '-'} | {r['plan_moves']} | {r['mean_predicted_success']} "
        f"| {r['moves_executed']} | {r['moves_achieved']} | {r['fraction_achieved']} | {r['retries']} "
        f"| {r['replans']} | {'yes' if r['goal_reached'] else 'no'} | {r['final_com_distance_R']} "
        f"| {r['wall_time_s']:.0f} |"
        for r in rows
    ]
    (out / "summary.md").write_text(head + "\n".join(lines) + "\n")
    print(head + "\n".join(lines))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))

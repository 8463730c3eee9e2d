"""Local (neighbourhood) against full dynamics on small collectives (issue 5, section 4).

    python -m experiments.neighbourhood_check [--quick] [--moves K] [--workers N] [--resume]
        [--profile gear-tuned] [--out docs/results/neighbourhood]

For the first K moves of faf1 plans on small collectives (TS1 with 4, 5, 6 and 8 modules; TS2 with
5 and 6 modules, two configuration seeds each; TS1 does not depend on the seed), every move is
executed physically (no retries) from the same kinematic state (the plan's state before it,
orientations 0, every touching pair bonded) in these modes:

* ``hops0``: only the mover dynamic, every other module a static ring;
* ``hops1``: the mover and the modules touching it dynamic;
* ``hops2``: also the modules touching those (the pivot's own neighbours; the executor's default
  since this check, ``donuts_mj.execution.settings.DEFAULT_HOPS``);
* ``full``: every module dynamic (the reference);
* ``full_perturbed_a`` / ``full_perturbed_b``: full dynamics with the table friction x1.01 / x0.99
  and the SEP pull x1.005 / x0.995, far below what is known of either (F_max +- 0.15 N = +- 8 %).

Why the perturbed runs: a gear-like move is a threshold event (roll, slide or spin), so full
dynamics does not give "the" outcome of a move either; an unmeasurably small change flips some
moves. A local scene gives the same outcomes as full dynamics when it disagrees with full dynamics
no more often than full dynamics disagrees with itself under such a change, and without a bias
(McNemar's exact test on achieved / not achieved: does the local scene achieve moves that full
dynamics misses more often than the reverse?).

Per move and mode: outcome class, achieved, orbit, the mover's final centre, its highest rise off
the table, wall time. Writes OUT/neighbourhood.csv, .json, .md and .png; the trials run through
the resumable sweep runner (``--workers``, ``--resume``; store OUT/neighbourhood.trials.csv).
``--quick``: TS1 n=4, 2 moves, modes hops0/hops1/full, no figure.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.args import positive_int, profile_name
from experiments.common import base_parser, run_main, run_trials, save_figure, write_csv, write_json

#: mode -> (hops, profile overrides as factors of the profile's values)
MODES: dict[str, tuple[int | None, dict[str, float]]] = {
    "hops0": (0, {}),
    "hops1": (1, {}),
    "hops2": (2, {}),
    "full": (None, {}),
    "full_perturbed_a": (None, {"friction.table": 1.01, "sep.pull_at_contact_N": 1.005}),
    "full_perturbed_b": (None, {"friction.table": 0.99, "sep.pull_at_contact_N": 0.995}),
}
LOCAL = ("hops0", "hops1", "hops2")
BASELINE = ("full_perturbed_a", "full_perturbed_b")
CASES = (
    ("ts1", 4, 0),
    ("ts1", 5, 0),
    ("ts1", 6, 0),
    ("ts1", 8, 0),
    ("ts2", 5, 0),
    ("ts2", 5, 1),
    ("ts2", 6, 0),
    ("ts2", 6, 1),
)


def plan_states(kind: str, n: int, seed: int, k: int):
    """The scenario, the faf1 plan's first k moves and the kinematic centres before each."""
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario(kind, n, seed)
    plan = get_planner("faf1")(sc, seed=seed)
    col = sc.collective()
    out = []
    for mv in plan.moves[:k]:
        out.append((col.centers.copy(), mv))
        col.apply(mv)
    return sc, out


def one_move(params: dict[str, Any]) -> dict[str, Any]:
    """One move of one case in one mode (a sweep trial; re-plans the case, which is cheap)."""
    from donuts_mj.execution.executor import Executor, ExecutorSettings
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of
    from planners.scenarios import Scenario

    hops, factors = MODES[params["mode"]]
    sc, states = plan_states(params["kind"], params["n"], params["seed"], params["move_index"] + 1)
    centres, mv = states[params["move_index"]]
    profile = load_profile(params["profile"])
    if factors:
        sep = profile.sep_params()
        values = {"friction.table": profile.friction.table, "sep.pull_at_contact_N": sep.pull_at_contact_N}
        profile = profile.with_overrides({key: values[key] * f for key, f in factors.items()})
    prim = primitive_of({"profile": params["profile"]})
    state = Scenario(centres, sc.goal, sc.obstacles, f"{sc.name}-m{params['move_index']}")
    ex = Executor(
        state,
        [mv],
        {"planner": "faf1", "params": {}},
        profile,
        prim,
        ExecutorSettings(hops=hops, max_retries=0, max_replans=0),
    )
    ex.run()
    r = ex.records[0]
    c = r["achieved_pose"]["centre_R"]
    return {
        **mv.to_json(),
        "outcome": r["outcome"],
        "achieved": bool(r["achieved"]),
        "orbit_deg": r["achieved_pose"]["orbit_deg"],
        "turn_deg": r["achieved_pose"]["turn_deg"],
        "x_R": float(c[0]),
        "y_R": float(c[1]),
        "lift_mm": r["attempts"][0].get("max_lift_mm", 0.0),
        "move_wall_s": r.get("wall_s", 0.0),
    }


def mcnemar(local: list[bool], ref: list[bool]) -> dict[str, Any]:
    """Exact McNemar test: b = achieved locally only, c = achieved in full dynamics only."""
    from scipy.stats import binomtest

    b = sum(1 for x, y in zip(local, ref, strict=False) if x and not y)
    c = sum(1 for x, y in zip(local, ref, strict=False) if y and not x)
    p = 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5).pvalue)
    return {"local_only": b, "full_only": c, "p_value": p}


def compare(rows_by_move: list[dict[str, dict[str, Any]]], mode: str, ref: str = "full") -> dict[str, Any]:
    from donuts_mj.primitives.montecarlo import wilson_ci

    n = len(rows_by_move)
    same = sum(m[mode]["outcome"] == m[ref]["outcome"] for m in rows_by_move)
    same_a = sum(m[mode]["achieved"] == m[ref]["achieved"] for m in rows_by_move)
    dpos = [float(np.hypot(m[mode]["x_R"] - m[ref]["x_R"], m[mode]["y_R"] - m[ref]["y_R"])) for m in rows_by_move]
    dorb = [abs(m[mode]["orbit_deg"] - m[ref]["orbit_deg"]) for m in rows_by_move]
    lo, hi = wilson_ci(n - same, n)
    return {
        "moves": n,
        "same_outcome": same,
        "different_outcome": n - same,
        "different_outcome_ci95": [lo, hi],
        "same_achieved": same_a,
        "achieved": sum(bool(m[mode]["achieved"]) for m in rows_by_move),
        "mcnemar": mcnemar([m[mode]["achieved"] for m in rows_by_move], [m[ref]["achieved"] for m in rows_by_move]),
        "median_dpos_R": float(np.median(dpos)),
        "max_dpos_R": float(np.max(dpos)),
        "median_orbit_diff_deg": float(np.median(dorb)),
        "max_orbit_diff_deg": float(np.max(dorb)),
        "max_lift_mm": max(float(m[mode]["lift_mm"]) for m in rows_by_move),
        "wall_s_mean": float(np.mean([float(m[mode]["wall_time_s"]) for m in rows_by_move])),
    }


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "neighbourhood_check")
    p.add_argument("--profile", type=profile_name, default="gear-tuned", help="physical profile of every move")
    p.add_argument("--moves", type=positive_int, default=6, metavar="K", help="moves per plan (--quick: 2)")
    args = p.parse_args(argv)
    cases, k, modes = CASES, args.moves, list(MODES)
    if args.quick:
        cases, k, modes = (("ts1", 4, 0),), 2, ["hops0", "hops1", "full"]
    trials = [
        {"kind": kind, "n": n, "seed": seed, "move_index": i, "mode": mode, "profile": args.profile}
        for kind, n, seed in cases
        for i in range(k)
        for mode in modes
    ]
    rows = run_trials(one_move, trials, "neighbourhood", args=args)
    by_move: dict[tuple, dict[str, dict[str, Any]]] = {}
    for r in rows:
        by_move.setdefault((r["kind"], r["n"], r["seed"], r["move_index"]), {})[r["mode"]] = r
    moves = [by_move[key] for key in sorted(by_move)]
    summary: dict[str, Any] = {
        "moves": len(moves),
        "cases": [f"{a} n={b} seed {c}" for a, b, c in cases],
        "moves_per_plan": k,
        "profile": args.profile,
        "perturbations": {m: MODES[m][1] for m in modes if MODES[m][1]},
    }
    for m in modes:
        summary[m] = compare(moves, m)
    base = [m for m in modes if m in BASELINE]
    if base:  # how often full dynamics disagrees with itself (pooled over the perturbations)
        pooled = sum(summary[m]["different_outcome"] for m in base)
        summary["baseline_different_outcome_rate"] = pooled / (len(base) * len(moves))
    out = Path(args.out)
    flat = [
        {
            "case": f"{key[0]} n={key[1]} seed {key[2]}",
            "move_index": key[3],
            **{
                f"{m}_{f}": r[m][f]
                for m in modes
                for f in ("outcome", "achieved", "orbit_deg", "x_R", "y_R", "lift_mm")
            },
        }
        for key, r in sorted(by_move.items())
    ]
    write_csv(out / "neighbourhood.csv", flat)
    write_json(out / "neighbourhood.json", {"summary": summary, "moves": flat})
    lines = [
        "| mode | different outcome class from full (95 % CI) | same achieved as full | achieved "
        "| McNemar: achieved only here / only in full (p) | median / max mover centre diff (R) "
        "| median / max orbit diff (deg) | max lift (mm) | mean wall per move (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in modes:
        s = summary[m]
        lo, hi = s["different_outcome_ci95"]
        mc = s["mcnemar"]
        lines.append(
            f"| {m} | {s['different_outcome']}/{s['moves']} ({lo:.0%}-{hi:.0%}) | {s['same_achieved']}/{s['moves']} "
            f"| {s['achieved']}/{s['moves']} | {mc['local_only']} / {mc['full_only']} ({mc['p_value']:.2g}) "
            f"| {s['median_dpos_R']:.3f} / {s['max_dpos_R']:.3f} | {s['median_orbit_diff_deg']:.1f} / "
            f"{s['max_orbit_diff_deg']:.1f} | {s['max_lift_mm']:.2f} | {s['wall_s_mean']:.2f} |"
        )
    (out / "neighbourhood.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if not args.quick:
        _figure(moves, modes, summary, out / "neighbourhood.png")
    return 0


def _figure(moves, modes, summary, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {
        "hops0": "tab:blue",
        "hops1": "tab:green",
        "hops2": "tab:olive",
        "full_perturbed_a": "tab:red",
        "full_perturbed_b": "tab:pink",
        "full": "k",
    }
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    lim = 0.0
    for m in modes:
        if m == "full":
            continue
        xs = [mv["full"]["orbit_deg"] for mv in moves]
        ys = [mv[m]["orbit_deg"] for mv in moves]
        lim = max(lim, *map(abs, xs), *map(abs, ys))
        a1.scatter(xs, ys, s=12, color=colours.get(m, "gray"), label=m, alpha=0.7)
    a1.plot([-lim, lim], [-lim, lim], "k:", lw=0.8)
    a1.set_xlabel("orbit, full dynamics (deg)")
    a1.set_ylabel("orbit, other mode (deg)")
    a1.legend(fontsize=6)
    a1.set_title("mover orbit per move (kinematic: +-30 deg)", fontsize=8)
    names = [m for m in modes if m != "full"]
    rates = [summary[m]["different_outcome"] / summary[m]["moves"] for m in names]
    err = np.array(
        [
            [r - summary[m]["different_outcome_ci95"][0], summary[m]["different_outcome_ci95"][1] - r]
            for m, r in zip(names, rates, strict=False)
        ]
    ).T
    a2.bar(range(len(names)), rates, yerr=err, capsize=3, color=[colours.get(m, "gray") for m in names])
    a2.set_xticks(
        range(len(names)), [n.replace("full_perturbed_", "full, perturbed ") for n in names], fontsize=6, rotation=20
    )
    a2.set_ylabel("fraction of moves with another outcome class than full")
    a2.set_title("disagreement with full dynamics (95 % CI)", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(run_main(main))

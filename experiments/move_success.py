"""Move-success table: physical success of planned moves per neighbourhood class (issue 15, section 2).

    python -m experiments.move_success --profile gear-tuned --out DIR [--quick] [--per-class K]
        [--seed S] [--workers 1] [--resume]

1. **Pool** (kinematic, cheap): the states visited by faf1 and A*-controller plans of TS1 (10
   modules), TS2 (6 and 10 modules, configuration seeds 0-2) and TS3 (10 modules, seeds 0-1), and
   from each state its planned move plus ``RANDOM_PER_STATE`` random legal moves (an explicit
   ``numpy.random.Generator`` seeded with ``--seed``); duplicates (same state, same move) dropped.
   Each move gets its class, :func:`planners.move_success.move_class`.
2. **Sample**: per class, up to ``--per-class`` moves of the pool, drawn without replacement (a
   class with fewer distinct moves in the pool gets them all: repeating a move repeats the same
   deterministic physics and adds no information).
3. **Physics**: each sampled move is one trial through the resumable sweep runner
   (``experiments.common.run_trials``): the executor itself (``donuts_mj.execution.executor.Executor``,
   the profile's move primitive, as ``donuts execute`` builds it; default local scene, hops 2) runs
   that single move from its kinematic state (orientations 0, every touching pair bonded N-S, as
   the executor starts any plan), with no retry and no re-plan. A trial is a success when the
   executor's verification says ``achieved``.
4. **Mirror check**: ``MIRROR_PAIRS`` sampled moves are also run mirrored (centres reflected
   about the x axis, the direction reversed: the same move seen in a mirror). If the physics is
   mirror-symmetric, each pair gives the same outcome and orbit (up to sign).

Writes OUT/move_success.csv (per class: trials, successes, rate, 95 % Wilson interval; one row
``all`` pooling every trial; the format :func:`planners.move_success.load_table` reads),
OUT/move_success_trials.csv (every trial), OUT/move_success.json (manifest: profile, commit,
command, date, sizes, the CW-CCW comparison, the mirror pairs) and OUT/move_success.md.
Ship a table by copying OUT/move_success.csv to planners/data/move_success_<profile>.csv.
``--quick``: TS2 6 modules seed 0, faf1 only, 2 moves per class, at most 4 classes, 1 mirror pair.
"""

from __future__ import annotations

import datetime as _dt
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.args import positive_int, profile_name
from donuts_core.fileio import atomic_write_text
from experiments.common import base_parser, run_main, run_trials, write_csv, write_json
from planners.move_success import POOLED, TABLE_COLUMNS, MoveClass, move_class
from planners.world import CCW, CW, Move

#: (scenario kind, modules, configuration seed) whose plans' states make the pool
POOL_CASES: tuple[tuple[str, int, int], ...] = (
    ("ts1", 10, 0),
    ("ts2", 6, 0),
    ("ts2", 6, 1),
    ("ts2", 6, 2),
    ("ts2", 10, 0),
    ("ts2", 10, 1),
    ("ts2", 10, 2),
    ("ts3", 10, 0),
    ("ts3", 10, 1),
)
POOL_PLANNERS: tuple[str, ...] = ("faf1", "astar")
RANDOM_PER_STATE: int = 2
"""Random legal moves drawn from each visited state besides the planned one."""
MAX_STATES_PER_PLAN: int = 200
"""States taken from one plan (the first ones; long plans repeat the same neighbourhoods)."""
PER_CLASS: int = 30
"""Trials per class in the full table (a class with fewer distinct pool moves gets all it has)."""
MIRROR_PAIRS: int = 20
QUICK_CLASSES: int = 4


def pool(cases: Sequence[tuple[str, int, int]], planners: Sequence[str], rng: np.random.Generator) -> list[dict]:
    """Candidate moves (JSON-able dicts with their class label) from the plans' visited states."""
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    out: list[dict] = []
    seen: set[tuple[bytes, Move]] = set()
    for kind, n, seed in cases:
        sc = make_scenario(kind, n, seed)
        for name in planners:
            plan = get_planner(name)(sc, seed=seed)
            col = sc.collective()
            for k, planned in enumerate(plan.moves[:MAX_STATES_PER_PLAN]):
                legal = col.legal_moves()
                picks = [planned]
                if legal:
                    for i in rng.choice(len(legal), size=min(RANDOM_PER_STATE, len(legal)), replace=False):
                        picks.append(legal[int(i)])
                key = col.state_key()
                for mv in picks:
                    if (key, mv) in seen:
                        continue
                    seen.add((key, mv))
                    out.append(
                        {
                            "source": f"{kind}-n{n}-s{seed}-{name}-{k}",
                            "centres_R": np.round(col.centers, 9).tolist(),
                            "goal_R": [float(x) for x in sc.goal],
                            "obstacles_R": [np.asarray(o, float).tolist() for o in sc.obstacles],
                            "move": mv.to_json(),
                            "class": move_class(col, mv).label,
                            "planned": mv == planned,
                        }
                    )
                col.apply(planned)
    return out


def sample(
    candidates: list[dict], per_class: int, rng: np.random.Generator, max_classes: int | None = None
) -> list[dict]:
    """Up to ``per_class`` candidates of every class, drawn without replacement, in class order."""
    by: dict[str, list[dict]] = {}
    for c in candidates:
        by.setdefault(c["class"], []).append(c)
    labels = sorted(by, key=lambda s: MoveClass.parse(s))
    if max_classes is not None:  # the quick variant: the most common classes
        labels = sorted(labels, key=lambda s: (-len(by[s]), s))[:max_classes]
    out = []
    for lab in labels:
        group = by[lab]
        idx = rng.choice(len(group), size=min(per_class, len(group)), replace=False)
        out.extend(group[int(i)] for i in sorted(idx))
    return out


def mirrored(trial: dict) -> dict:
    """The same move in a mirror: centres and obstacles reflected about the x axis, direction reversed."""
    flip = np.array([1.0, -1.0])
    mv = Move.from_json(trial["move"])
    return {
        **trial,
        "source": trial["source"] + "-mirror",
        "centres_R": (np.asarray(trial["centres_R"]) * flip).tolist(),
        "goal_R": (np.asarray(trial["goal_R"]) * flip).tolist(),
        "obstacles_R": [(np.asarray(o) * flip).tolist() for o in trial["obstacles_R"]],
        "move": Move(mv.module, mv.pivot, CCW if mv.direction == CW else CW).to_json(),
        "mirror_of": trial["source"],
    }


def one_move(params: dict[str, Any]) -> dict[str, Any]:
    """One sweep trial: the executor runs the single move from its kinematic state (no retry, no re-plan)."""
    from donuts_mj.execution.executor import Executor, ExecutorSettings
    from donuts_mj.execution.run import move_primitive
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of
    from planners.scenarios import Scenario

    name = params["profile"]
    profile = load_profile(name)
    prim = primitive_of({"profile": name, "primitive": move_primitive(name)})
    mv = Move.from_json(params["move"])
    sc = Scenario(
        np.asarray(params["centres_R"], float),
        np.asarray(params["goal_R"], float),
        [np.asarray(o, float) for o in params["obstacles_R"]],
        params["source"],
    )
    ex = Executor(
        sc, [mv], {"planner": "faf1", "params": {}}, profile, prim, ExecutorSettings(max_retries=0, max_replans=0)
    )
    ex.run()
    r = ex.records[0]
    return {
        "outcome": r["outcome"],
        "achieved": bool(r["achieved"]),
        "orbit_deg": r["achieved_pose"]["orbit_deg"],
        "turn_deg": r["achieved_pose"]["turn_deg"],
        "dist_R": r["achieved_pose"]["dist_R"],
        "snapped_to": (r.get("resync") or {}).get("snapped_to", "target" if r["achieved"] else ""),
        "error": r.get("error", ""),
        "move_wall_s": r["wall_s"],
    }


def wilson(k: int, n: int) -> tuple[float, float]:
    from donuts_mj.primitives.montecarlo import wilson_ci

    return wilson_ci(k, n)


def class_table(rows: Sequence[dict]) -> list[dict]:
    """Per class (and pooled): trials, successes, rate, 95 % Wilson interval (rows with a physics
    error are not outcomes and are left out)."""
    by: dict[str, list[bool]] = {}
    for r in rows:
        if r.get("error"):
            continue
        by.setdefault(r["class"], []).append(bool(r["achieved"]))
    out = []
    everything: list[bool] = []
    for lab in sorted(by, key=MoveClass.parse):
        c = MoveClass.parse(lab)
        xs = by[lab]
        everything += xs
        lo, hi = wilson(sum(xs), len(xs))
        out.append(
            {
                "class": lab,
                "mover_bonds": c.mover_bonds,
                "pivot_bonds": c.pivot_bonds,
                "arrival_contacts": c.arrival_contacts,
                "direction": c.direction,
                "trials": len(xs),
                "successes": sum(xs),
                "rate": round(sum(xs) / len(xs), 6),
                "ci95_low": round(lo, 6),
                "ci95_high": round(hi, 6),
            }
        )
    lo, hi = wilson(sum(everything), len(everything))
    out.append(
        {
            "class": POOLED,
            "mover_bonds": "",
            "pivot_bonds": "",
            "arrival_contacts": "",
            "direction": "",
            "trials": len(everything),
            "successes": sum(everything),
            "rate": round(sum(everything) / max(1, len(everything)), 6),
            "ci95_low": round(lo, 6),
            "ci95_high": round(hi, 6),
        }
    )
    return out


def direction_test(rows: Sequence[dict]) -> dict[str, Any]:
    """CW against CCW: the rate of each direction, and Fisher's exact test on the 2x2 table
    (direction x achieved) of the classes measured in both directions."""
    from scipy.stats import fisher_exact

    ok = [r for r in rows if not r.get("error")]
    res: dict[str, Any] = {}
    for d in ("cw", "ccw"):
        xs = [bool(r["achieved"]) for r in ok if r["class"].endswith(f"-{d}")]
        lo, hi = wilson(sum(xs), len(xs))
        res[d] = {"trials": len(xs), "successes": sum(xs), "ci95": [lo, hi]}
    base = {r["class"].rsplit("-", 1)[0] for r in ok}
    both = {b for b in base if any(r["class"] == f"{b}-cw" for r in ok) and any(r["class"] == f"{b}-ccw" for r in ok)}
    table = [[0, 0], [0, 0]]
    for r in ok:
        b, d = r["class"].rsplit("-", 1)
        if b in both:
            table[0 if d == "cw" else 1][0 if r["achieved"] else 1] += 1
    res["matched_classes"] = sorted(both)
    res["matched_2x2_cw_ccw_by_success_failure"] = table
    res["fisher_p"] = float(fisher_exact(table).pvalue) if sum(map(sum, table)) else None
    return res


def mirror_report(rows: Sequence[dict]) -> dict[str, Any]:
    """Each mirrored trial against its original (same state, same module and pivot; a state gives
    several pool moves, so the source alone does not name the original)."""

    def key(r: dict, flip: bool) -> tuple:
        mv = r["move"]
        d = {"cw": "ccw", "ccw": "cw"}[mv["direction"]] if flip else mv["direction"]
        return (r["source"], mv["module"], mv["pivot"], d)

    originals = {key(r, False): r for r in rows if not r.get("mirror_of")}
    pairs = []
    for r in rows:
        src = r.get("mirror_of")
        o = originals.get((src, *key(r, True)[1:])) if src else None
        if o is not None:
            pairs.append(
                {
                    "source": src,
                    "move": o["move"],
                    "class": o["class"],
                    "outcome": o["outcome"],
                    "mirror_outcome": r["outcome"],
                    "orbit_deg": o["orbit_deg"],
                    "mirror_orbit_deg": r["orbit_deg"],
                    "orbit_abs_diff_deg": round(abs(abs(float(o["orbit_deg"])) - abs(float(r["orbit_deg"]))), 4),
                }
            )
    same = sum(p["outcome"] == p["mirror_outcome"] for p in pairs)
    return {
        "pairs": len(pairs),
        "same_outcome": same,
        "max_orbit_abs_diff_deg": max((p["orbit_abs_diff_deg"] for p in pairs), default=None),
        "detail": pairs,
    }


def git_commit() -> str:
    try:
        root = Path(__file__).resolve().parent.parent
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, timeout=10)
        if sha.returncode != 0:
            return "unknown"
        return sha.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def markdown(table: list[dict]) -> str:
    lines = ["| class | mover bonds | pivot bonds | arrival contacts | dir | trials | successes | rate | 95 % CI |"]
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for t in table:
        lines.append(
            f"| {t['class']} | {t['mover_bonds']} | {t['pivot_bonds']} | {t['arrival_contacts']} | {t['direction']} "
            f"| {t['trials']} | {t['successes']} | {t['rate']:.2f} | {t['ci95_low']:.2f}-{t['ci95_high']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "move_success")
    p.add_argument(
        "--profile", type=profile_name, default="gear-tuned", help="physical profile of every move (default gear-tuned)"
    )
    p.add_argument("--per-class", dest="per_class", type=positive_int, default=PER_CLASS, help="trials per class")
    args = p.parse_args(argv)
    from donuts_mj.execution.run import move_primitive
    from donuts_mj.model.params import load_profile

    load_profile(args.profile)  # an unknown profile: one line, before any work
    move_primitive(args.profile)
    rng = np.random.default_rng(args.seed)
    if args.quick:
        cands = pool((("ts2", 6, 0),), ("faf1",), rng)
        chosen = sample(cands, 2, rng, max_classes=QUICK_CLASSES)
        n_mirror = 1
    else:
        cands = pool(POOL_CASES, POOL_PLANNERS, rng)
        chosen = sample(cands, args.per_class, rng)
        n_mirror = MIRROR_PAIRS
    mirror_idx = sorted(rng.choice(len(chosen), size=min(n_mirror, len(chosen)), replace=False).tolist())
    trials = [{**c, "profile": args.profile} for c in chosen] + [
        {**mirrored(chosen[i]), "profile": args.profile} for i in mirror_idx
    ]
    for t in trials:
        t.setdefault("mirror_of", "")
    print(
        f"move_success: {len(cands)} pool moves in {len({c['class'] for c in cands})} classes; "
        f"{len(chosen)} trials + {len(mirror_idx)} mirrored",
        file=sys.stderr,
    )
    rows = run_trials(one_move, trials, "move_success", args=args, settings={"per_class": args.per_class})
    main_rows = [r for r in rows if not r["mirror_of"]]
    table = class_table(main_rows)
    out = Path(args.out)
    pool_counts: dict[str, int] = {}
    for c in cands:
        pool_counts[c["class"]] = pool_counts.get(c["class"], 0) + 1
    write_csv(out / "move_success.csv", table, fields=list(TABLE_COLUMNS))
    keep = (
        "source",
        "class",
        "planned",
        "move",
        "outcome",
        "achieved",
        "orbit_deg",
        "turn_deg",
        "dist_R",
        "snapped_to",
        "error",
        "move_wall_s",
        "mirror_of",
    )
    write_csv(out / "move_success_trials.csv", [{k: r.get(k) for k in keep} for r in rows])
    manifest = {
        "study": "move_success",
        "profile": args.profile,
        "commit": git_commit(),
        "command": "python -m experiments.move_success " + " ".join(sys.argv[1:] if argv is None else argv),
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "quick": bool(args.quick),
        "seed": args.seed,
        "per_class": 2 if args.quick else args.per_class,
        "pool_cases": [list(c) for c in ((("ts2", 6, 0),) if args.quick else POOL_CASES)],
        "pool_planners": list(("faf1",) if args.quick else POOL_PLANNERS),
        "pool_moves": len(cands),
        "pool_per_class": dict(sorted(pool_counts.items(), key=lambda kv: MoveClass.parse(kv[0]))),
        "trials": len(main_rows),
        "errors": sum(1 for r in main_rows if r.get("error")),
        "classes": len(table) - 1,
        "sum_move_wall_s": round(sum(float(r.get("move_wall_s") or 0) for r in rows), 1),
        "sum_trial_wall_s": round(sum(float(r.get("wall_time_s") or 0) for r in rows), 1),
        "direction": direction_test(main_rows),
        "mirror": mirror_report(rows),
        "table": table,
    }
    write_json(out / "move_success.json", manifest)
    text = markdown(table)
    atomic_write_text(out / "move_success.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

"""The three primitives under both SEP force laws: what the magnets do to the mover while it switches.

Usage: python -m experiments.law_mechanism [--trials 10] [--seed 1] --out DIR [--quick] [--resume]

For rotation, rotation-translation and the gear-like move (nominal profile, manufacturing spread
on, pivot fixed) and for each law of ``SEPParams.law`` ("dipole", "table"; docs/sep_model.md
section 7), ``--trials`` traced trials on the seeds of ``donuts primitive --seed`` (trial i =
``trial_seed(seed, i)``: the same trials as the Monte Carlo's first ones). In the switching window
(from the first pulse to the end of the schedule) every 10 ms sample gives the net magnet force on
the mover along the line of centres (``magnet_radial_N``, + pushes it away from the pivot) and the
contact's normal force. Per primitive and law: outcomes, the mean and the most repulsive radial
magnet force over the window, the fraction of the window in which the contact is unloaded (normal
force < 1 mN), and the mean contact normal force. ``DIR/mechanism.md`` tabulates them,
``DIR/cases/<primitive>_<law>.json`` holds every trial's numbers (written as each case finishes;
``--resume`` keeps finished cases).

This is the mechanism half of issue 13's re-measurement; the success rates with >= 50 trials are
``python -m experiments.primitive_targets`` (with ``--set sep.law=...``).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from experiments.common import base_parser, run_main, write_json

PRIMITIVES = ("rotation", "rotation-translation", "gear")
LAWS = ("dipole", "table")
UNLOADED_N = 1e-3  # N, contact normal force below which the contact counts as unloaded


def switching_window_s(prim) -> tuple[float, float]:
    """(first pulse, end of the schedule) in simulated seconds."""
    return min(e.time_s for e in prim.events), prim.schedule_end_s


def trial_mechanism(trace: list[dict], window: tuple[float, float]) -> dict:
    """The window's numbers of one traced trial (see the module docstring)."""
    rows = [r for r in trace if window[0] <= r["t_s"] <= window[1]]
    radial = np.array([r["magnet_radial_N"] for r in rows])
    normal = np.array([r["contact_normal_N"] for r in rows])
    return {
        "samples": len(rows),
        "mean_radial_N": float(radial.mean()),
        "max_radial_N": float(radial.max()),
        "unloaded_frac": float(np.mean(normal < UNLOADED_N)),
        "mean_contact_normal_N": float(normal.mean()),
    }


def run_case(primitive: str, law: str, trials: int, seed: int) -> dict:
    """Traced trials of one primitive under one law."""
    from donuts_core.sweep import trial_seed
    from donuts_mj.primitives.trial import primitive_of, run_trial, trial_params

    params = trial_params(primitive, overrides={"sep.law": law})
    window = switching_window_s(primitive_of(params))
    out = []
    for i in range(trials):
        res = run_trial({**params, "trace": True}, trial_seed(seed, i))
        out.append({"trial": i, "outcome": res["outcome"], **trial_mechanism(res["trace"], window)})
    return {"primitive": primitive, "law": law, "seed": seed, "window_s": list(window), "trials": out}


def summarise(case: dict) -> dict:
    """Means over the trials of one case, and the outcome counts."""
    t = case["trials"]
    keys = ("mean_radial_N", "max_radial_N", "unloaded_frac", "mean_contact_normal_N")
    return {"outcomes": dict(Counter(r["outcome"] for r in t)), **{k: float(np.mean([r[k] for r in t])) for k in keys}}


def table(cases: list[dict]) -> str:
    lines = [
        "| primitive | law | trials | outcomes | mean radial magnet force (N) | most repulsive (N) | "
        "contact unloaded (fraction of window) | mean contact normal (N) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case in cases:
        s = summarise(case)
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items()))
        lines.append(
            f"| {case['primitive']} | {case['law']} | {len(case['trials'])} | {outcomes} | "
            f"{s['mean_radial_N']:+.3f} | {s['max_radial_N']:+.3f} | {s['unloaded_frac']:.2f} | "
            f"{s['mean_contact_normal_N']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from donuts_core.args import positive_int
    from donuts_core.errors import DonutsError
    from donuts_core.fileio import atomic_write_text

    p = base_parser(__doc__.splitlines()[0], "law_mechanism")
    p.add_argument("--trials", type=positive_int, default=10, help="traced trials per primitive and law (--quick: 1)")
    p.set_defaults(seed=1)
    args = p.parse_args(argv)
    trials = 1 if args.quick else args.trials
    prims = ("rotation-translation",) if args.quick else PRIMITIVES
    cases_dir = Path(args.out) / "cases"
    if cases_dir.exists() and any(cases_dir.iterdir()) and not args.resume:
        raise DonutsError(
            f"{cases_dir} holds results of an earlier run; pass --resume to keep them or choose another --out"
        )
    cases_dir.mkdir(parents=True, exist_ok=True)
    cases = []
    for prim in prims:
        for law in LAWS:
            path = cases_dir / f"{prim}_{law}.json"
            if path.exists():
                case = json.loads(path.read_text())
                if case["seed"] != args.seed or len(case["trials"]) != trials:
                    raise DonutsError(
                        f"--resume: {path} was run with seed {case['seed']} and "
                        f"{len(case['trials'])} trials, not {args.seed} and {trials}"
                    )
            else:
                case = run_case(prim, law, trials, args.seed)
                write_json(path, case)
            cases.append(case)
            print(table([case]).splitlines()[-1], flush=True)
    atomic_write_text(Path(args.out) / "mechanism.md", table(cases))
    print(f"wrote {Path(args.out) / 'mechanism.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

"""donuts tune [--trials K] [--popsize P] [--generations G] [--runs DIR] [--resume] [--profile-out FILE]
       donuts tune --refine SEARCH.json [--top M] [--trials K] [--seed S] [--runs DIR] [--profile-out FILE]

Searches SEP strength, module and table friction, module mass and the gear-like switching schedule
for the most reliable gear-like move (``donuts_mj.primitives.tune``: scipy differential evolution on the
Monte Carlo success rate, common random numbers, one resumable sweep per generation), then writes
the best as a named parameter profile (default ``models/profiles/gear-tuned.toml`` plus its
schedule ``gear-tuned.schedule.json``), which ``donuts primitive gear --profile gear-tuned`` loads.

``--refine`` is a second, racing stage against the winner's curse: the ``--top`` best candidates of a
finished search (its ``--out`` JSON) are scored again on ``--trials`` fresh common seeds (``--seed``,
which must differ from the search's), and the best on those seeds is written as the profile.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from donuts_core.errors import DonutsError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from donuts_core.sweep import add_runner_arguments

    parser.add_argument("--trials", type=int, default=6, metavar="K", help="Monte Carlo trials per candidate")
    parser.add_argument("--popsize", type=int, default=1, help="differential evolution popsize multiplier (x 6 parameters)")
    parser.add_argument("--generations", type=int, default=2, help="generations after the initial population")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reading", default="roll", choices=("roll", "same-sep", "translate"))
    parser.add_argument("--hold", default=None, choices=("fixed", "back", "cluster", "free"),
                        help="how the pivot is held in every trial (default fixed; with --refine: the search's)")
    parser.add_argument("--runs", default="runs/tune", metavar="DIR", help="results stores (one per generation)")
    parser.add_argument("--profile-out", default=None, metavar="FILE",
                        help="where to write the tuned profile (default models/profiles/gear-tuned.toml)")
    parser.add_argument("--refine", default=None, metavar="SEARCH.json",
                        help="race the best candidates of this finished search on fresh seeds instead of searching")
    parser.add_argument("--top", type=int, default=20, metavar="M", help="with --refine: how many candidates to race")
    parser.add_argument("--out", default=None, metavar="FILE.json", help="every evaluation and the best, as JSON")
    add_runner_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.tune import noise_band, run_tune, write_profile

    if args.trials < 1 or args.popsize < 1 or args.generations < 0:
        raise DonutsError("--trials and --popsize must be >= 1, --generations >= 0")
    if args.refine:
        return _refine(args)
    res = run_tune(args.runs, trials=args.trials, popsize=args.popsize, maxiter=args.generations, seed=args.seed,
                   reading=args.reading, hold=args.hold or "fixed", options=RunnerOptions.from_args(args))
    lo, hi = noise_band(res.best_rate, args.trials)
    rates = sorted({round(e["success_rate"], 3) for e in res.evaluations})
    print(f"tune: {len(res.evaluations)} candidates x {args.trials} trials in {res.generations} generations")
    print(f"  best: {res.best_rate:.0%} success on {args.trials} common trials (binomial 95 % CI {lo:.0%}-{hi:.0%}: "
          f"differences between candidates smaller than this band are noise)")
    print(f"  best parameters: {json.dumps(res.best_params)}")
    print(f"  distinct candidate rates: {rates}")
    dest = Path(args.profile_out) if args.profile_out else Path(__file__).resolve().parents[2] / "models" / "profiles" / "gear-tuned.toml"
    note = f"DE seed {args.seed}, {len(res.evaluations)} candidates x {args.trials} trials, best {res.best_rate:.0%}"
    write_profile(dest, {**res.best_params}, note)
    print(f"  wrote {dest} and {dest.with_suffix('.schedule.json')}")
    if args.out:
        from donuts_core.fileio import atomic_write_json

        atomic_write_json(args.out, {"best": res.best_params, "best_rate": res.best_rate, "trials": args.trials,
                                     "ci95_of_best": [lo, hi], "evaluations": res.evaluations})
        print(f"  wrote {args.out}")
    return 0


def _refine(args: argparse.Namespace) -> int:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.montecarlo import wilson_ci
    from donuts_mj.primitives.tune import refine_candidates, write_profile

    try:
        search = json.loads(Path(args.refine).read_text())
        evaluations = search["evaluations"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DonutsError(f"--refine {args.refine}: not a `donuts tune --out` file ({exc})") from None
    res = refine_candidates(args.runs, evaluations, top=args.top, trials=args.trials, seed=args.seed,
                            hold=args.hold, options=RunnerOptions.from_args(args))
    best = min(res.evaluations, key=lambda e: e["score"])
    lo, hi = wilson_ci(best["successes"], best["trials"])
    print(f"tune refine: {len(res.evaluations)} candidates of {args.refine} x {args.trials} fresh trials (seed {args.seed})")
    for e in sorted(res.evaluations, key=lambda e: e["score"])[:5]:
        print(f"  {e['successes']}/{e['trials']} (search {e['search_success_rate']:.0%}): {json.dumps(e['params'])}")
    print(f"  chosen: {best['successes']}/{best['trials']} = {best['success_rate']:.0%} (95 % CI {lo:.0%}-{hi:.0%}; "
          f"best of {len(res.evaluations)}, so optimistic: check it on other seeds)")
    dest = Path(args.profile_out) if args.profile_out else Path(__file__).resolve().parents[2] / "models" / "profiles" / "gear-tuned.toml"
    note = (f"refined: top {len(res.evaluations)} of {Path(args.refine).name} raced on {args.trials} fresh trials "
            f"(seed {args.seed}), chosen {best['successes']}/{best['trials']}")
    write_profile(dest, {**best["params"]}, note)
    print(f"  wrote {dest} and {dest.with_suffix('.schedule.json')}")
    if args.out:
        from donuts_core.fileio import atomic_write_json

        atomic_write_json(args.out, {"refine_of": str(args.refine), "seed": args.seed, "trials": args.trials,
                                     "best": best["params"], "best_rate": best["success_rate"], "ci95_of_best": [lo, hi],
                                     "evaluations": res.evaluations})
        print(f"  wrote {args.out}")
    return 0

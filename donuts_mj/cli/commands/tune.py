"""donuts tune [--trials K] [--popsize P] [--generations G] [--out DIR] [--resume] [--install NAME [--force]]
       donuts tune --refine SEARCH.json [--top M] [--trials K] [--seed S] [--out DIR] [--install NAME [--force]]

Searches SEP strength, module and table friction, module mass and the gear-like switching schedule
for the most reliable gear-like move (``donuts_mj.primitives.tune``: scipy differential evolution on the
Monte Carlo success rate, common random numbers, one resumable sweep per generation).

Everything goes into the output folder ``--out DIR`` (default ``out/tune``; ``out/tune-refine``
with ``--refine``): ``search.json`` (every evaluation and the best; ``refine.json`` with
``--refine``), the best candidate as a profile ``tuned.toml`` with its schedule
``tuned.schedule.json`` (``donuts primitive gear --profile DIR/tuned.toml`` loads both), and the
per-generation results stores in ``DIR/runs/`` (``--runs`` puts them elsewhere). A shipped profile
(``models/profiles/``) is written only when asked: ``--install NAME`` also writes
``models/profiles/NAME.toml`` (``--profile NAME`` then loads it), refusing to replace an existing
one without ``--force``; the nominal profile is never replaced.

``--refine`` is a second, racing stage against the winner's curse: the ``--top`` best candidates of a
finished search (its ``search.json``) are scored again on ``--trials`` fresh common seeds (``--seed``,
which must differ from the search's), and the best on those seeds is written as the profile.

A trial that raises counts as a failure of its candidate; the command then writes its results and
exits with status 1 (and installs nothing).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from donuts_core.args import generation_count, nonneg_int, profile_name, search_size, trial_count
from donuts_core.errors import DonutsError, TrialsFailed
from donuts_core.fileio import check_writable

PROFILE_STEM = "tuned"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from donuts_core.sweep import add_runner_arguments

    parser.add_argument("--trials", type=trial_count, default=6, metavar="K", help="Monte Carlo trials per candidate")
    parser.add_argument(
        "--popsize", type=search_size, default=1, help="differential evolution popsize multiplier (x 6 parameters)"
    )
    parser.add_argument(
        "--generations", type=generation_count, default=2, help="generations after the initial population"
    )
    parser.add_argument(
        "--seed", type=nonneg_int, default=0, help="seed of the optimiser and of the common trial seeds"
    )
    parser.add_argument(
        "--reading",
        default="roll",
        choices=("roll", "same-sep", "translate"),
        help="geometric reading of the gear-like move (docs/primitives.md)",
    )
    parser.add_argument(
        "--profile",
        type=profile_name,
        default="bench",
        metavar="NAME",
        help="shipped profile the search starts from (bench: the bench calibration, docs/calibration.md)",
    )
    parser.add_argument(
        "--hold",
        default=None,
        choices=("fixed", "back", "cluster", "free"),
        help="how the pivot is held in every trial (default fixed; with --refine: the search's)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output folder: search.json (refine.json), tuned.toml and tuned.schedule.json, "
        "runs/ (default out/tune; with --refine out/tune-refine)",
    )
    parser.add_argument(
        "--runs", default=None, metavar="DIR", help="results stores, one per generation (default DIR/runs inside --out)"
    )
    parser.add_argument(
        "--install",
        default=None,
        metavar="NAME",
        help="also write the profile as the shipped models/profiles/NAME.toml (default: do not)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace existing outputs: files in --out, and with --install an existing shipped "
        "profile (default: refuse)",
    )
    parser.add_argument(
        "--refine",
        default=None,
        metavar="SEARCH.json",
        help="race the best candidates of this finished search on fresh seeds instead of searching (default: search)",
    )
    parser.add_argument(
        "--top", type=search_size, default=20, metavar="M", help="with --refine: how many candidates to race"
    )
    add_runner_arguments(
        parser,
        resume_help="continue the interrupted search in --out (its stores in runs/); refused if the settings differ",
    )


def _outputs(args: argparse.Namespace) -> tuple[Path, Path, Path, Path | None]:
    """(folder, results JSON, profile, install target), all checked before any trial runs."""
    folder = Path(args.out) if args.out else Path("out") / ("tune-refine" if args.refine else "tune")
    check_writable(folder, "--out", folder=True)
    result = folder / ("refine.json" if args.refine else "search.json")
    profile = folder / f"{PROFILE_STEM}.toml"
    replace = bool(args.force or args.resume)
    for path in (result, profile, profile.with_suffix(".schedule.json")):
        check_writable(path, "--out", force=replace, parents=True)  # in the folder, created
    runs = Path(args.runs) if args.runs else folder / "runs"
    check_writable(runs, "--runs", folder=True)
    args.runs = str(runs)
    if not args.refine:
        from donuts_mj.primitives.tune import profiles_dir

        if not (profiles_dir() / f"{args.profile}.toml").is_file():
            shipped = ", ".join(sorted(p.stem for p in profiles_dir().glob("*.toml")))
            raise DonutsError(f"--profile {args.profile!r}: not a shipped profile (one of {shipped})")
    dest = None
    if args.install is not None:
        from donuts_mj.primitives.tune import install_target

        dest = install_target(args.install, bool(args.force))
    return folder, result, profile, dest


def _write_profiles(best: dict, note: str, profile: Path, dest: Path | None, errors: int) -> None:
    from donuts_mj.primitives.tune import write_profile

    write_profile(profile, {**best}, note)
    print(f"  wrote {profile} and {profile.with_suffix('.schedule.json')} (load with --profile {profile})")
    if dest is not None and not errors:
        write_profile(dest, {**best}, note)
        print(f"  installed {dest} and {dest.with_suffix('.schedule.json')} (load with --profile {dest.stem})")


def _check_errors(errors: int, first: str, result: Path, dest: Path | None) -> None:
    if errors:
        raise TrialsFailed(
            f"{errors} trials raised (first: {first}); counted as failures of their candidates, "
            f"results in {result}" + (f"; {dest} was not installed" if dest is not None else "")
        )


def run(args: argparse.Namespace) -> int:
    from donuts_core.args import check_sweep_size
    from donuts_core.fileio import atomic_write_json
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.tune import SPACE, noise_band, run_tune

    if args.refine:
        check_sweep_size(f"--top {args.top} x --trials {args.trials}", args.top * args.trials)
        return _refine(args)
    per_generation = args.popsize * len(SPACE)  # scipy's differential evolution: popsize x parameters
    check_sweep_size(
        f"--popsize {args.popsize} x {len(SPACE)} parameters x --trials {args.trials}", per_generation * args.trials
    )
    _folder, result, profile, dest = _outputs(args)
    res = run_tune(
        args.runs,
        trials=args.trials,
        popsize=args.popsize,
        maxiter=args.generations,
        seed=args.seed,
        reading=args.reading,
        hold=args.hold or "fixed",
        profile=args.profile,
        options=RunnerOptions.from_args(args),
    )
    lo, hi = noise_band(res.best_rate, args.trials)
    rates = sorted({round(e["success_rate"], 3) for e in res.evaluations})
    print(f"tune: {len(res.evaluations)} candidates x {args.trials} trials in {res.generations} generations")
    print(
        f"  best: {res.best_rate:.0%} success on {args.trials} common trials (binomial 95 % CI {lo:.0%}-{hi:.0%}: "
        f"differences between candidates smaller than this band are noise)"
    )
    print(f"  best parameters: {json.dumps(res.best_params)}")
    print(f"  distinct candidate rates: {rates}")
    atomic_write_json(
        result,
        {
            "best": res.best_params,
            "best_rate": res.best_rate,
            "trials": args.trials,
            "ci95_of_best": [lo, hi],
            "errors": res.errors,
            "evaluations": res.evaluations,
        },
    )
    print(f"  wrote {result}")
    note = f"DE seed {args.seed}, {len(res.evaluations)} candidates x {args.trials} trials, best {res.best_rate:.0%}"
    _write_profiles(res.best_params, note, profile, dest, res.errors)
    _check_errors(res.errors, res.first_error, result, dest)
    return 0


def _refine(args: argparse.Namespace) -> int:
    from donuts_core.fileio import atomic_write_json
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.montecarlo import wilson_ci
    from donuts_mj.primitives.tune import refine_candidates

    try:
        search = json.loads(Path(args.refine).read_text(encoding="utf-8"))  # not UTF-8: a ValueError
        evaluations = search["evaluations"]
        if not isinstance(evaluations, list):
            raise TypeError("'evaluations' is not a list")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DonutsError(f"--refine {args.refine}: not a `donuts tune` search.json file ({exc})") from None
    _folder, result, profile, dest = _outputs(args)
    res = refine_candidates(
        args.runs,
        evaluations,
        top=args.top,
        trials=args.trials,
        seed=args.seed,
        hold=args.hold,
        options=RunnerOptions.from_args(args),
    )
    best = min(res.evaluations, key=lambda e: e["score"])
    lo, hi = wilson_ci(best["successes"], best["trials"])
    print(
        f"tune refine: {len(res.evaluations)} candidates of {args.refine} x {args.trials} fresh trials "
        f"(seed {args.seed})"
    )
    for e in sorted(res.evaluations, key=lambda e: e["score"])[:5]:
        print(f"  {e['successes']}/{e['trials']} (search {e['search_success_rate']:.0%}): {json.dumps(e['params'])}")
    print(
        f"  chosen: {best['successes']}/{best['trials']} = {best['success_rate']:.0%} (95 % CI {lo:.0%}-{hi:.0%}; "
        f"best of {len(res.evaluations)}, so optimistic: check it on other seeds)"
    )
    atomic_write_json(
        result,
        {
            "refine_of": str(args.refine),
            "seed": args.seed,
            "trials": args.trials,
            "best": best["params"],
            "best_rate": best["success_rate"],
            "ci95_of_best": [lo, hi],
            "errors": res.errors,
            "evaluations": res.evaluations,
        },
    )
    print(f"  wrote {result}")
    note = (
        f"refined: top {len(res.evaluations)} of {Path(args.refine).name} raced on {args.trials} fresh trials "
        f"(seed {args.seed}), chosen {best['successes']}/{best['trials']}"
    )
    _write_profiles(best["params"], note, profile, dest, res.errors)
    _check_errors(res.errors, res.first_error, result, dest)
    return 0

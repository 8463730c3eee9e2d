"""donuts calibrate stiffness|magnet|charges|bench [--quick] --out DIR [bench options]

Runs one calibration experiment, ``donuts_mj.calibrate.<name>.run(out_dir, quick)``, which writes
CSV tables, a PNG figure and DIR/summary.json; the summary is printed as ``key = value`` lines.
``bench`` fits the constants the paper does not measure to the bench's rotation-translation result
(docs/calibration.md): its search runs through the sweep runner (``--workers``, ``--scheduler``,
``--resume``) and writes DIR/bench.toml; ``--install`` copies it to the shipped profiles.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from donuts_core.args import nonneg_int, profile_name, search_size, trial_count
from donuts_core.errors import DonutsError
from donuts_mj.calibrate import NAMES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=NAMES, help="which calibration to run")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--quick", action="store_true", help="coarse settings, finishes in seconds")
    from donuts_core.sweep import add_runner_arguments
    from donuts_mj.calibrate.bench import SearchSettings

    d = SearchSettings()
    g = parser.add_argument_group("bench (the calibration against the paper's bench)")
    g.add_argument("--trials", type=trial_count, default=d.trials, help="trials per candidate in the search")
    g.add_argument("--batch", type=search_size, default=d.batch, help="candidates per generation")
    g.add_argument("--generations", type=search_size, default=d.generations, help="generations")
    g.add_argument("--confirm", type=search_size, default=d.confirm, help="best candidates re-run on fresh seeds")
    g.add_argument(
        "--confirm-trials", type=trial_count, default=d.confirm_trials, help="trials per confirmed candidate"
    )
    g.add_argument("--seed", type=nonneg_int, default=d.seed, help="seed of the search and its trials")
    g.add_argument(
        "--profile",
        type=profile_name,
        default=d.profile,
        help="profile calibrated on top of (nominal | gear-tuned | FILE.toml)",
    )
    g.add_argument(
        "--space",
        default=None,
        metavar="FILE.toml",
        help="search space (default: the shipped models/calibration/bench_space.toml)",
    )
    g.add_argument(
        "--install",
        action="store_true",
        help="also write DIR/bench.toml as the shipped models/profiles/bench.toml (refused if it "
        "exists, unless --force)",
    )
    g.add_argument("--force", action="store_true", help="with --install: replace an existing shipped bench.toml")
    add_runner_arguments(parser)


def load(name: str):
    """Import ``donuts_mj.calibrate.<name>`` lazily; a clear DonutsError if it is not there."""
    if name not in NAMES:
        raise DonutsError(f"unknown calibration {name!r}; choose one of {', '.join(NAMES)}")
    module_name = f"donuts_mj.calibrate.{name}"
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name not in (module_name, "donuts_mj.calibrate"):
            raise  # a missing dependency inside the module is a real bug, not a missing module
        raise DonutsError(f"calibration {name!r} is not available: module {module_name} is not installed") from None
    if not callable(getattr(module, "run", None)):
        raise DonutsError(f"calibration {name!r} is not available: {module_name} has no run(out_dir, quick)")
    return module


def check_bench(args: argparse.Namespace, out_dir: Path):
    """The bench calibration's settings, profile, search space and outputs, checked before any
    trial: (settings, install target or None). Bench options given to another calibration are refused."""
    from donuts_mj.calibrate import bench
    from donuts_mj.model.params import load_profile

    d = bench.SearchSettings()
    given = [
        f"--{k.replace('_', '-')}"
        for k in ("trials", "batch", "generations", "confirm", "confirm_trials", "seed", "profile")
        if getattr(args, k) != getattr(d, k)
    ]
    given += [f for f, v in (("--space", args.space), ("--install", args.install), ("--force", args.force)) if v]
    if args.name != "bench":
        if given:
            raise DonutsError(f"{given[0]} is an option of `donuts calibrate bench`, not of {args.name}")
        return None, None
    if args.force and not args.install:
        raise DonutsError("--force only applies with --install (replace the shipped bench profile)")
    settings = bench.SearchSettings(
        trials=args.trials,
        batch=args.batch,
        generations=args.generations,
        confirm=args.confirm,
        confirm_trials=args.confirm_trials,
        seed=args.seed,
        profile=args.profile,
        space=args.space or "",
    )
    settings.check()
    load_profile(args.profile)  # an unknown or invalid profile: one line, before any trial
    bench.load_space(settings.space or None)
    dest = None
    if args.install:
        from donuts_mj.primitives.tune import install_target

        dest = install_target("bench", bool(args.force), option="--install", schedule=False)
    return settings, dest


def _run_bench(args: argparse.Namespace, out_dir: Path, settings, dest: Path | None) -> dict:
    from donuts_core.fileio import atomic_write_text
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.calibrate import bench

    command = "donuts calibrate bench" + (
        "" if settings == bench.SearchSettings() else " (settings in calibration.json)"
    )
    summary = bench.run(out_dir, bool(args.quick), settings, RunnerOptions.from_args(args), command=command)
    if dest is not None:
        atomic_write_text(dest, (out_dir / "bench.toml").read_text(encoding="utf-8"))
        summary["installed"] = str(dest)
    return summary


def run(args: argparse.Namespace) -> int:
    from donuts_core.fileio import check_writable

    module = load(args.name)
    out_dir = Path(args.out)
    check_writable(out_dir, "--out", folder=True)
    settings, dest = check_bench(args, out_dir)
    earlier = out_dir / "summary.json"
    if earlier.exists() and not args.resume:  # an earlier calibration is the user's
        raise DonutsError(
            f"--out {out_dir} holds an earlier calibration ({earlier.name}): choose another --out, or remove it"
            + (" (or --resume to continue it)" if args.name == "bench" else "")
        )
    if args.name == "bench":
        summary = _run_bench(args, out_dir, settings, dest)
    else:
        summary = module.run(out_dir, bool(args.quick))
    print(f"calibrate {args.name}: wrote {out_dir}/summary.json")
    for key, value in summary.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list) and len(value) > 4:
            value = "[" + ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in value) + "]"
        print(f"  {key} = {value}")
    return 0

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
    g.add_argument("--trials", type=int, default=d.trials, help=f"trials per candidate in the search (default {d.trials})")
    g.add_argument("--batch", type=int, default=d.batch, help=f"candidates per generation (default {d.batch})")
    g.add_argument("--generations", type=int, default=d.generations, help=f"generations (default {d.generations})")
    g.add_argument("--confirm", type=int, default=d.confirm,
                   help=f"best candidates re-run on fresh seeds (default {d.confirm})")
    g.add_argument("--confirm-trials", type=int, default=d.confirm_trials,
                   help=f"trials per confirmed candidate (default {d.confirm_trials})")
    g.add_argument("--seed", type=int, default=d.seed, help=f"seed of the search and its trials (default {d.seed})")
    g.add_argument("--profile", default=d.profile, help=f"profile calibrated on top of (default {d.profile})")
    g.add_argument("--space", default=None, metavar="FILE.toml",
                   help="search space (default: the shipped models/calibration/bench_space.toml)")
    g.add_argument("--install", action="store_true",
                   help="copy DIR/bench.toml to the shipped profiles (models/profiles/bench.toml)")
    g.add_argument("--force", action="store_true", help="with --install: replace an existing bench.toml")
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


def _run_bench(args: argparse.Namespace, out_dir: Path) -> dict:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.calibrate import bench

    if args.install:  # refuse before the work, not after
        target = _shipped_profile("bench")
        if target.exists() and not args.force:
            raise DonutsError(f"{target} exists: pass --force with --install to replace the shipped bench profile")
    settings = bench.SearchSettings(trials=args.trials, batch=args.batch, generations=args.generations,
                                    confirm=args.confirm, confirm_trials=args.confirm_trials, seed=args.seed,
                                    profile=args.profile, space=args.space or "")
    command = "donuts calibrate bench" + ("" if settings == bench.SearchSettings() else " (settings in calibration.json)")
    summary = bench.run(out_dir, bool(args.quick), settings, RunnerOptions.from_args(args), command=command)
    if args.install:
        import shutil

        shutil.copyfile(out_dir / "bench.toml", _shipped_profile("bench"))
        summary["installed"] = str(_shipped_profile("bench"))
    return summary


def _shipped_profile(name: str) -> Path:
    from importlib import resources

    return Path(str(resources.files("donuts_mj.models").joinpath("profiles", f"{name}.toml")))


def run(args: argparse.Namespace) -> int:
    module = load(args.name)
    out_dir = Path(args.out)
    summary = _run_bench(args, out_dir) if args.name == "bench" else module.run(out_dir, bool(args.quick))
    print(f"calibrate {args.name}: wrote {out_dir}/summary.json")
    for key, value in summary.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list) and len(value) > 4:
            value = "[" + ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in value) + "]"
        print(f"  {key} = {value}")
    return 0

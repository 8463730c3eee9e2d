"""Shared plumbing for the experiment commands: arguments, result files, progress, figures."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from donuts_core.args import ArgumentParser, nonneg_int, positive_int, profile_name
from donuts_core.errors import DonutsError, TrialsFailed
from donuts_core.fileio import atomic_write_json, check_writable, save_figure, write_csv  # noqa: F401
from donuts_core.sweep import RunnerOptions, Sweep, TrialResult, add_runner_arguments

#: Arguments that say where and how a study runs, not what it computes: left out of the settings
#: that ``--resume`` compares (:func:`study_settings`).
RUN_OPTIONS = frozenset({"out", "figures", "workers", "scheduler", "resume", "force"})


def out_folder(text: str) -> Path:
    """The ``--out`` type: a folder that is not an existing file and can be created or written."""
    try:
        check_writable(text, "--out", folder=True)
    except DonutsError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--out ")) from None
    return Path(text)


def base_parser(description: str, name: str, *, runner: bool = True, seed: int | None = 0) -> argparse.ArgumentParser:
    """The arguments every experiment shares: ``--out`` (default ``out/NAME``, NAME the module's
    name), ``--quick``, ``--seed`` (default ``seed``; None: the study draws nothing at random) and
    (``runner``) the sweep runner's ``--workers``, ``--scheduler`` and ``--resume``. Usage errors
    are one line; ``--help`` shows every default."""
    p = ArgumentParser(prog=f"python -m experiments.{name}", description=description)
    p.add_argument(
        "--out", type=out_folder, default=Path("out") / name, metavar="DIR", help="output folder (created if missing)"
    )
    p.add_argument("--quick", action="store_true", help="a small, fast variant (used by the tests)")
    if seed is not None:
        p.add_argument("--seed", type=nonneg_int, default=seed, help="base seed of the study")
    if runner:
        add_runner_arguments(p)
    return p


def add_profile_argument(parser: argparse.ArgumentParser) -> None:
    """``--profile NAME|FILE.toml`` (default ``nominal``): the physical profile every trial runs on,
    named as for ``donuts primitive --profile``; checked by :func:`check_profile`."""
    parser.add_argument(
        "--profile",
        type=profile_name,
        default="nominal",
        metavar="NAME|FILE.toml",
        help="physical profile: a shipped one (nominal, bench, ...) or a TOML file, as for donuts primitive",
    )


def bench_study_parser(
    description: str, name: str, *, seed: int, trials: int, trials_help: str
) -> argparse.ArgumentParser:
    """The parser of a primitive study on the bench profile: :func:`base_parser`, ``--profile``
    (default ``bench``) and ``--trials``; parse it with :func:`parse_study_args`."""
    parser = base_parser(description, name, seed=seed)
    add_profile_argument(parser)
    parser.set_defaults(profile="bench")
    parser.add_argument("--trials", type=positive_int, default=trials, help=trials_help)
    return parser


def parse_study_args(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """The parsed arguments, the profile checked before anything runs or is written."""
    args = parser.parse_args(argv)
    check_profile(args.profile)
    return args


def check_profile(name: str) -> Any:
    """The :class:`donuts_mj.model.params.Profile` that ``--profile`` names, resolved by
    :func:`~donuts_mj.model.params.load_profile` as ``donuts primitive --profile`` resolves it; an
    unknown name or a missing file is one :class:`DonutsError` line (call it before writing anything)."""
    from donuts_mj.model.params import load_profile

    return load_profile(name)


def study_settings(args: argparse.Namespace | None, **effective: Any) -> dict[str, Any]:
    """What ``--resume`` must find unchanged: every argument except where/how the study runs
    (:data:`RUN_OPTIONS`), plus the ``effective`` values the study resolved from them (a quick
    variant's move budget)."""
    out = {
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in sorted(vars(args or argparse.Namespace()).items())
        if k not in RUN_OPTIONS
    }
    out.update(effective)
    return out


def write_json(path: Path, obj: Any) -> Path:
    return atomic_write_json(path, obj)


def format_counts(counts: Mapping[str, int]) -> str:
    """Outcome counts as "other 3, spun 2" (sorted by class; "-" for none): one table cell."""
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "-"


def primitive_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One primitive trial of a study: ``params`` holds ``mc_seed`` (the trial's seed), ``mu_table``
    (the table friction), ``primitive`` (default the rotation-translation), profile overrides as
    ``set.NAME`` keys (``set.friction.module``: ``--set friction.module=...``; flat, so that the
    results store keeps them as columns) and any other
    :class:`~donuts_mj.primitives.trial.TrialParams` fields (``profile``, ``variant``,
    ``last_charges``, ``free_places``, ``mass_scale``, ...). Returns the outcome and end state."""
    from donuts_mj.primitives.trial import run_trial, trial_params

    p = dict(params)
    seed = int(p.pop("mc_seed"))
    primitive = str(p.pop("primitive", "rotation-translation"))
    overrides = {"friction.table": float(p.pop("mu_table"))}
    for key in [k for k in p if k.startswith("set.")]:
        overrides[key[len("set.") :]] = p.pop(key)
    out = run_trial(trial_params(primitive, overrides=overrides, **p), seed)
    return {k: out[k] for k in ("outcome", "orbit_deg", "turn_deg", "dist_R", "max_tilt_deg")}


def trial_grid(profile: str, seed: int, trials: int, axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """One trial per point of the grid ``axes`` (the first axis outermost) and per Monte Carlo seed
    ``seed + k`` (k < ``trials``, innermost), each a :func:`primitive_trial` parameter dict on
    ``profile``; the same seeds in every cell (common random numbers)."""
    import itertools

    names = list(axes)
    return [
        {"profile": profile, **dict(zip(names, values, strict=True)), "mc_seed": seed + k}
        for values in itertools.product(*(axes[n] for n in names))
        for k in range(trials)
    ]


def run_primitive_study(
    args: argparse.Namespace,
    name: str,
    plist: Sequence[dict[str, Any]],
    summarise: Callable[[list[dict[str, Any]]], list[dict[str, Any]]],
    report: Callable[[str, list[dict[str, Any]]], str],
    trial: Callable[[dict[str, Any]], dict[str, Any]] = primitive_trial,
) -> None:
    """Run a study's trials (``trial``, by default :func:`primitive_trial`, one per entry of
    ``plist``) through the sweep runner, then write OUT/NAME.json (profile, ``summarise``'s cells,
    every trial) and OUT/NAME.md (``report``), and print the report."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_trials(trial, plist, name, args=args, settings={"quick": args.quick})
    cells = summarise(rows)
    write_json(out / f"{name}.json", {"profile": args.profile, "cells": cells, "trials": rows})
    text = report(args.profile, cells)
    (out / f"{name}.md").write_text(text, encoding="utf-8")
    print(text)


def run_trials(
    fn: Callable[[dict[str, Any]], dict[str, Any]],
    trials: Sequence[dict[str, Any]],
    label: str,
    partial_path: Path | None = None,
    *,
    args: argparse.Namespace | None = None,
    out_dir: Path | None = None,
    options: RunnerOptions | None = None,
    seed: int | None = None,
    on_error: str = "raise",
    settings: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Run independent trials with the sweep runner; one row per trial, in trial order.

    Each row merges the trial's parameters and outputs, plus ``wall_time_s``. The trials run on
    local worker processes (``--workers``, default all cores) or a Dask cluster (``--scheduler``);
    every finished trial is appended at once to ``OUT/LABEL.trials.csv``, so a killed study
    continues with ``--resume`` (trials that raised are run again then).

    Args:
        fn: ``fn(params) -> dict``; module-level functions pickle, lambdas travel by cloudpickle.
        trials: the parameter dicts (JSON-able).
        label: the study name: progress label and results-store stem.
        partial_path: if given, the rows finished so far are also rewritten there after every trial
            (the old interface; the results store supersedes it).
        args: the parsed arguments of a :func:`base_parser` parser (``--out``, ``--seed``,
            ``--workers``, ``--scheduler``, ``--resume``).
        out_dir: folder of the results store (default ``args.out``; else ``partial_path``'s folder;
            else a temporary folder, which cannot be resumed).
        options: runner options, overriding those from ``args``.
        seed: sweep seed (default ``args.seed``, else 0); the trials do not receive it.
        on_error: ``"raise"`` (default): after the sweep, raise :class:`TrialsFailed` (exit
            status 1) if any trial failed; ``"keep"``: return error rows too (``status`` and
            ``error`` instead of outputs; the study then calls :func:`raise_if_errors` after
            writing its results).
        settings: the values that change the results but are not trial parameters (a move
            budget the trial function closes over); with ``args``, every study argument is added
            (:func:`study_settings`). Recorded in the manifest: ``--resume`` with other settings
            is refused, naming the setting.
    """
    if on_error not in ("raise", "keep"):
        raise ValueError(f"on_error must be 'raise' or 'keep', not {on_error!r}")
    ns = args
    if out_dir is None and ns is not None and getattr(ns, "out", None) is not None:
        out_dir = Path(ns.out)
    if out_dir is None and partial_path is not None:
        out_dir = Path(partial_path).parent
    if seed is None:
        seed = int(getattr(ns, "seed", 0) or 0) if ns is not None else 0
    if options is None:
        options = RunnerOptions.from_args(ns) if ns is not None else RunnerOptions()
    # A study re-runs its failed trials on --resume (they are bugs to fix, not outcomes).
    options = dataclasses.replace(options, retry_errors=True)
    recorded = study_settings(ns, **dict(settings or {})) if ns is not None else dict(settings or {})

    def write_partial(_: TrialResult, done: Mapping[int, TrialResult]) -> None:
        write_csv(partial_path, [done[i].row() for i in sorted(done) if done[i].ok])

    def go(folder: Path) -> list[TrialResult]:
        sweep = Sweep(
            fn,
            list(trials),
            Path(folder),
            name=label,
            sweep_seed=abs(seed),
            pass_seed=False,
            settings=recorded,
            ephemeral=out_dir is None,
        )
        run = sweep.run(options, label=label, on_result=write_partial if partial_path is not None else None)
        if run.summary.missing:
            raise DonutsError(f"{label}: {run.summary.missing} trials did not run; rerun with --resume")
        bad = run.errors
        if bad and on_error == "raise":
            raise TrialsFailed(
                f"{label}: {len(bad)} of {len(trials)} trials failed (first: trial {bad[0].index}: "
                f"{bad[0].error}); the others are saved in {sweep.where}: fix the cause and "
                "rerun with --resume to run the failed ones again"
            )
        return list(run.results)

    if out_dir is None:
        with tempfile.TemporaryDirectory(prefix=f"{label}-") as tmp:
            results = go(Path(tmp))
    else:
        results = go(Path(out_dir))
    return [r.row() for r in results]


def raise_if_errors(label: str, errors: int, total: int, first: str, where: Path) -> None:
    """After a study wrote its results: exit status 1 (:class:`TrialsFailed`) if trials raised."""
    if errors:
        raise TrialsFailed(
            f"{label}: {errors} of {total} trials raised (first: {first}); they are counted as "
            f"errors, not outcomes, in {where}: fix the cause and rerun with --resume"
        )


def load_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def dump(obj: Any) -> str:
    return json.dumps(obj, indent=1)


def run_main(main: Callable[[], int]) -> int:
    """Run an experiment's ``main``: bad input gives one line on stderr and exit status 2."""
    prog = Path(sys.argv[0]).stem if sys.argv and sys.argv[0] else "experiment"
    try:
        return int(main() or 0)
    except DonutsError as exc:
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; finished trials are kept (rerun with --resume)", file=sys.stderr)
        return 130
    except OSError as exc:  # an unwritable or missing path: one line, not a traceback
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{prog}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2


def config_seeds(seed: int, count: int) -> list[int]:
    """The TS2 configuration seeds of a study with base seed ``seed``: ``1000 * seed + k``."""
    return [1000 * seed + k for k in range(count)]


def calibrate_command(name: str, argv: list[str] | None = None) -> int:
    """``python -m experiments.calibrate_NAME [--out DIR] [--quick]``: the same as ``donuts calibrate NAME``."""
    from donuts_mj.cli.main import main as donuts_main

    parser = base_parser(
        f"the {name} calibration (same as `donuts calibrate {name}`)", f"calibrate_{name}", runner=False, seed=None
    )
    args = parser.parse_args(argv)
    return donuts_main(["calibrate", name, "--out", str(args.out)] + (["--quick"] if args.quick else []))

"""Shared plumbing for the experiment commands: arguments, result files, progress, figures."""

from __future__ import annotations

import argparse
import dataclasses
import csv
import json
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from donuts_core.sweep import RunnerOptions, Sweep, TrialResult, add_runner_arguments
from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json, save_figure, write_csv  # noqa: F401 (the experiments' writers)


def base_parser(description: str, default_out: str) -> argparse.ArgumentParser:
    """--out, --quick, --seed, and the sweep runner's --workers, --scheduler and --resume."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", type=Path, default=Path(default_out), help=f"output folder (default {default_out})")
    p.add_argument("--quick", action="store_true", help="a small, fast variant (used by the tests)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the study")
    add_runner_arguments(p)
    return p


def write_json(path: Path, obj: Any) -> Path:
    return atomic_write_json(path, obj)


def run_trials(fn: Callable[[dict[str, Any]], dict[str, Any]], trials: Sequence[dict[str, Any]], label: str,
               partial_path: Path | None = None, *, args: argparse.Namespace | None = None,
               out_dir: Path | None = None, options: RunnerOptions | None = None, seed: int | None = None,
               on_error: str = "raise") -> list[dict[str, Any]]:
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
        on_error: ``"raise"`` (default): after the sweep, raise a DonutsError if any trial failed;
            ``"keep"``: return error rows too (``status`` and ``error`` instead of outputs).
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

    def write_partial(_: TrialResult, done: Mapping[int, TrialResult]) -> None:
        write_csv(partial_path, [done[i].row() for i in sorted(done) if done[i].ok])

    def go(folder: Path) -> list[TrialResult]:
        sweep = Sweep(fn, list(trials), Path(folder), name=label, sweep_seed=abs(seed), pass_seed=False)
        run = sweep.run(options, label=label, on_result=write_partial if partial_path is not None else None)
        if run.summary.missing:
            raise DonutsError(f"{label}: {run.summary.missing} trials did not run; rerun with --resume")
        bad = run.errors
        if bad and on_error == "raise":
            raise DonutsError(f"{label}: {len(bad)} of {len(trials)} trials failed (first: trial {bad[0].index}: "
                              f"{bad[0].error}); the others are saved in {sweep.store_path}: fix the cause and "
                              "rerun with --resume to run the failed ones again")
        return list(run.results)

    if out_dir is None:
        with tempfile.TemporaryDirectory(prefix=f"{label}-") as tmp:
            results = go(Path(tmp))
    else:
        results = go(Path(out_dir))
    return [r.row() for r in results]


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
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; finished trials are kept (rerun with --resume)", file=sys.stderr)
        return 130


def config_seeds(seed: int, count: int) -> list[int]:
    """The TS2 configuration seeds of a study with base seed ``seed``: ``1000 * seed + k``."""
    return [1000 * seed + k for k in range(count)]


def calibrate_command(name: str, argv: list[str] | None = None) -> int:
    """``python -m experiments.calibrate_NAME --out DIR [--quick]``: the same as ``donuts calibrate NAME``."""
    from donuts_mj.cli.main import main as donuts_main

    parser = argparse.ArgumentParser(prog=f"python -m experiments.calibrate_{name}",
                                     description=f"the {name} calibration (same as `donuts calibrate {name}`)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--quick", action="store_true", help="coarse settings, finishes in seconds")
    args = parser.parse_args(argv)
    return donuts_main(["calibrate", name, "--out", args.out] + (["--quick"] if args.quick else []))

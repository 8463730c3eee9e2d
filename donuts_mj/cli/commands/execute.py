"""donuts execute: run a plan physically in MuJoCo, verify every move, recover from failures.

    donuts execute plan.json [--profile nominal|gear-tuned|FILE.toml] [--set name=value ...]
        [--primitive auto|gear|rotation-translation] [--rrd out.rrd] [--video out.mp4]
        [--out execution.json [--force]] [--seed S] [--no-progress]
        [--hops K|full] [--max-retries N] [--max-replans N] [--max-moves N] [--lookahead K]

Bad input (a malformed plan, an unknown schema, an illegal move, an unknown profile or ``--set``
parameter, an out-of-range value, an output that cannot be written) is refused before any physics
runs and before anything is written. ``--video`` alone writes only the MP4; with ``--rrd`` the
rerun recording carries the video too. The MP4 plays at real time (one second of video per
simulated second). ``execution.json`` is rewritten atomically after every move, so an
interrupted run (Ctrl-C, SIGTERM: the current move is cut short and recorded, the recording
closed; SIGKILL: the last write stands) leaves a valid file covering the moves done so far.
An existing ``--out`` (or its report, ``--rrd``, ``--video``) is refused unless ``--force``. A
progress bar (moves done of the moves known, ETA from the moves still planned) goes to stderr
unless ``--no-progress``. Beside it go the run report ``OUT_report.md`` and its figure
``OUT_report_paths.png``.
Design and file schema: docs/executor.md.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from donuts_core.args import move_count, nonneg_int, profile_name, recovery_count, thread_count
from donuts_core.errors import DonutsError
from donuts_mj.cli.common import parse_sets
from donuts_mj.execution.run import MOVE_PRIMITIVES
from donuts_mj.execution.settings import DEFAULT_HOPS, DEFAULT_PROFILE, ExecutorSettings


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", type=Path, help="plan JSON (schema donuts-plan/1, from donuts plan)")
    add_execution_arguments(p)
    p.add_argument("--out", type=Path, default=Path("execution.json"), help="execution log")
    p.add_argument("--rrd", type=Path, default=None, help="write a rerun recording of the execution (default: none)")
    p.add_argument(
        "--video",
        type=Path,
        default=None,
        help="render an MP4 of the execution, at real time (slow; default: none). Alone it writes "
        "only the MP4; with --rrd the recording also carries the video",
    )
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (default: a bar on stderr, ETA from the moves still planned)",
    )
    p.add_argument("--progress", action="store_true", help=argparse.SUPPRESS)  # the default now; kept for old scripts
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --out execution log, its report, --rrd and --video; default: refuse",
    )


def add_execution_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--profile",
        type=profile_name,
        default=DEFAULT_PROFILE,
        help="physical profile: nominal, gear-tuned or a TOML file",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a profile parameter, e.g. --set sep.pull_at_contact_N=0.05 (repeatable)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed offset of the re-plans")
    p.add_argument(
        "--primitive",
        default="auto",
        choices=MOVE_PRIMITIVES,
        help="the physical move that realises each plan move (auto: the one saved with the profile, else gear)",
    )
    p.add_argument(
        "--hops",
        default=str(DEFAULT_HOPS),
        help="dynamic neighbourhood: modules within K contacts of the mover are simulated, the "
        f"rest near it held static; 'full' simulates the whole collective (default {DEFAULT_HOPS}: "
        "the mover, the pivot and their neighbours, the smallest that matched full dynamics)",
    )
    defaults = ExecutorSettings()
    p.add_argument(
        "--max-retries",
        type=recovery_count,
        default=defaults.max_retries,
        help="retries of a move whose mover stayed put",
    )
    p.add_argument(
        "--max-replans", type=recovery_count, default=defaults.max_replans, help="closed-loop re-plans before giving up"
    )
    p.add_argument(
        "--max-moves", type=move_count, default=None, help="cap on executed moves (default 3 x planned + 50)"
    )
    p.add_argument(
        "--repair-moves",
        type=recovery_count,
        default=defaults.repair_moves,
        help="after a failed move, first look for up to K moves of the mover alone back onto the plan "
        "before re-planning (planners.repair; default %(default)s: always re-plan)",
    )
    p.add_argument(
        "--lookahead",
        type=thread_count,
        default=None,
        help="moves whose first attempts run at once on worker threads (the next one from the state "
        "it finds if the one before is achieved as planned; used only when that state is exactly "
        "reached, so results do not change). Default: 3 with the C SEP plugin and two cores or more, else 1",
    )
    p.add_argument(
        "--repeat-failed",
        action="store_true",
        help="closed loop: let the re-planner choose a move again in the state it failed from "
        "(default: refused there, as a controller that remembers what it tried)",
    )
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="after a failed move (recorded and resynced as usual) put the mover where the plan "
        "says and go on without re-planning: every planned move attempted once from its "
        "planned start",
    )


@contextlib.contextmanager
def closing_bar(bar):
    """Close the progress bar (and its set-up line) however the execution ends."""
    try:
        yield bar
    except BaseException:
        if bar is not None:
            bar.close(ok=False)
        raise
    if bar is not None:
        bar.close()


def parse_hops(text: str) -> int | None:
    if str(text).lower() in ("full", "all", "none"):
        return None
    try:
        k = int(text)
    except ValueError:
        raise DonutsError(f"--hops must be an integer >= 0 or 'full', got {text!r}") from None
    if k < 0:
        raise DonutsError(f"--hops must be >= 0, got {k}")
    return k


def run(args: argparse.Namespace) -> int:
    overrides = parse_sets(args.overrides)
    hops = parse_hops(args.hops)
    if Path(args.out).is_dir():  # --force cannot help: say so first
        raise DonutsError(f"--out {args.out} is a directory; --out names the execution log file")
    if Path(args.out).exists() and not args.force:
        raise DonutsError(
            f"{args.out} exists (an earlier execution log): pass --force to replace it, or choose another --out"
        )
    from donuts_mj.execution.run import (
        MoveProgress,
        StopFlag,
        execute_plan,
        print_summary,
    )

    bar = None if args.no_progress else MoveProgress(prog="donuts execute")
    with StopFlag() as stop, closing_bar(bar):
        doc = execute_plan(
            args.plan,
            args.out,
            profile_name=args.profile,
            overrides=overrides,
            rrd=args.rrd,
            video=args.video,
            seed=args.seed,
            hops=hops,
            max_retries=args.max_retries,
            max_replans=args.max_replans,
            max_moves=args.max_moves,
            repair_moves=args.repair_moves,
            lookahead=args.lookahead,
            progress=bar,
            stop=stop,
            open_loop=args.open_loop,
            avoid_failed=not args.repeat_failed,
            primitive=args.primitive,
            report_name=f"{Path(args.out).stem}_report",
            force=bool(args.force),
        )
    print_summary(doc, args.out)
    if doc["summary"]["status"] == "interrupted":
        print("donuts execute: interrupted; execution log covers the moves done so far", file=sys.stderr)
        return 130
    return 0

"""donuts execute: run a plan physically in MuJoCo, verify every move, recover from failures.

    donuts execute plan.json [--profile nominal|gear-tuned|FILE.toml] [--set name=value ...]
        [--rrd out.rrd] [--video out.mp4] [--out execution.json] [--seed S]
        [--hops K|full] [--max-retries N] [--max-replans N] [--max-moves N]

Bad input (a malformed plan, an unknown schema, an illegal move, an unknown profile) is refused
before any physics runs. ``execution.json`` is rewritten atomically after every move, so an
interrupted run (Ctrl-C, SIGTERM: the current move is cut short and recorded, the recording
closed; SIGKILL: the last write stands) leaves a valid file covering the moves done so far.
Design and file schema: docs/executor.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from donuts_core.errors import DonutsError



from donuts_mj.cli.common import parse_sets
from donuts_mj.execution.settings import DEFAULT_HOPS, DEFAULT_PROFILE, ExecutorSettings


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("plan", type=Path, help="plan JSON (schema donuts-plan/1, from donuts plan)")
    add_execution_arguments(p)
    p.add_argument("--out", type=Path, default=Path("execution.json"), help="execution log (default execution.json)")
    p.add_argument("--rrd", type=Path, default=None, help="write a rerun recording of the execution")
    p.add_argument("--video", type=Path, default=None, help="render an MP4 of the execution (slow)")
    p.add_argument("--progress", action="store_true", help="show a progress bar on stderr")


def add_execution_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=DEFAULT_PROFILE,
                   help=f"physical profile: nominal, gear-tuned or a TOML file (default {DEFAULT_PROFILE})")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME=VALUE",
                   help="override a profile parameter, e.g. --set sep.pull_at_contact_N=0.05 (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed offset of the re-plans (default 0)")
    p.add_argument("--primitive", default="auto", choices=("auto", "gear", "rotation-translation"),
                   help="the physical move that realises each plan move (default auto: the one saved with the "
                        "profile, else gear)")
    p.add_argument("--hops", default=str(DEFAULT_HOPS),
                   help="dynamic neighbourhood: modules within K contacts of the mover are simulated, the "
                        f"rest near it held static; 'full' simulates the whole collective (default {DEFAULT_HOPS}: "
                        "the mover, the pivot and their neighbours, the smallest that matched full dynamics)")
    defaults = ExecutorSettings()
    p.add_argument("--max-retries", type=int, default=defaults.max_retries,
                   help=f"retries of a move whose mover stayed put (default {defaults.max_retries})")
    p.add_argument("--max-replans", type=int, default=defaults.max_replans,
                   help=f"closed-loop re-plans before giving up (default {defaults.max_replans})")
    p.add_argument("--max-moves", type=int, default=None, help="cap on executed moves (3 x planned + 50)")
    p.add_argument("--repeat-failed", action="store_true",
                   help="closed loop: let the re-planner choose a move again in the state it failed from "
                        "(default: refused there, as a controller that remembers what it tried)")
    p.add_argument("--open-loop", action="store_true",
                   help="after a failed move (recorded and resynced as usual) put the mover where the plan "
                        "says and go on without re-planning: every planned move attempted once from its "
                        "planned start")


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
    from donuts_mj.execution.run import MoveProgress, StopFlag, execute_plan, print_summary

    bar = MoveProgress() if args.progress else None
    with StopFlag() as stop:
        doc = execute_plan(args.plan, args.out, profile_name=args.profile, overrides=overrides, rrd=args.rrd,
                           video=args.video, seed=args.seed, hops=hops, max_retries=args.max_retries,
                           max_replans=args.max_replans, max_moves=args.max_moves, progress=bar, stop=stop,
                           open_loop=args.open_loop, avoid_failed=not args.repeat_failed,
                           primitive=args.primitive, report_name=f"{Path(args.out).stem}_report")
    if bar is not None:
        bar.close()
    print_summary(doc, args.out)
    if doc["summary"]["status"] == "interrupted":
        print("donuts execute: interrupted; execution log covers the moves done so far", file=sys.stderr)
        return 130
    return 0

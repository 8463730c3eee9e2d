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
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json

#: = donuts_mj.execution.neighbourhood.DEFAULT_HOPS (kept literal here so that the CLI starts without MuJoCo; tested)
DEFAULT_HOPS = 2

DEFAULT_PROFILE = "gear-tuned"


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
    p.add_argument("--hops", default=str(DEFAULT_HOPS),
                   help="dynamic neighbourhood: modules within K contacts of the mover are simulated, the "
                        f"rest near it held static; 'full' simulates the whole collective (default {DEFAULT_HOPS}: "
                        "the mover, the pivot and their neighbours, the smallest that matched full dynamics)")
    p.add_argument("--max-retries", type=int, default=2, help="retries of a move whose mover stayed put (2)")
    p.add_argument("--max-replans", type=int, default=50, help="closed-loop re-plans before giving up (50)")
    p.add_argument("--max-moves", type=int, default=None, help="cap on executed moves (3 x planned + 50)")
    p.add_argument("--repeat-failed", action="store_true",
                   help="closed loop: let the re-planner choose a move again in the state it failed from "
                        "(default: refused there, as a controller that remembers what it tried)")
    p.add_argument("--open-loop", action="store_true",
                   help="after a failed move (recorded and resynced as usual) put the mover where the plan "
                        "says and go on without re-planning: every planned move attempted once from its "
                        "planned start")


def parse_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise DonutsError(f"--set expects NAME=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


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


def load_inputs(plan_path: Path, profile_name: str, overrides: dict[str, str]):
    """Everything that can be refused, checked before any physics: plan, profile, primitive."""
    from planners.plan import load_plan
    from planners.registry import PLANNER_NAMES

    scenario, moves, plan = load_plan(plan_path)  # malformed / unknown schema / illegal move: PlanError
    if plan.get("planner") not in PLANNER_NAMES:
        raise DonutsError(f"{plan_path}: planner {plan.get('planner')!r} is not one of {', '.join(PLANNER_NAMES)}"
                          " (needed to re-plan after a failed move)")
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of

    profile = load_profile(profile_name)
    if overrides:
        profile = profile.with_overrides(overrides)
    prim = primitive_of({"profile": str(profile_name), "primitive": "gear"})
    return scenario, moves, plan, profile, prim


def open_recording(rrd: Path | None, video: Path | None, app_id: str = "donuts"):
    """A donuts_mj.recording.rerun_log.Recording, or None; a clear error if it is asked for and unavailable."""
    if rrd is None and video is None:
        return None
    try:
        from donuts_mj.recording.rerun_log import Recording
    except ImportError as exc:
        raise DonutsError(f"--rrd/--video need donuts_mj.recording.rerun_log, which is not available here ({exc})") from None
    if rrd is None:
        rrd = Path(video).with_suffix(".rrd")
    return Recording(str(rrd), app_id=app_id, video_path=None if video is None else str(video),
                     render=video is not None)


class StopFlag:
    """SIGINT/SIGTERM set a flag the executor polls; a second signal interrupts at once."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._old: dict[int, Any] = {}

    def __call__(self) -> bool:
        return self.signal is not None

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __enter__(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class ProgressBar:
    """One line on stderr: moves done / total, achieved fraction, ETA."""

    def __init__(self, stream=None, width: int = 28) -> None:
        self.stream = stream or sys.stderr
        self.width = width
        self.t0 = time.monotonic()
        self.achieved = 0

    def __call__(self, done: int, total: int, record: dict) -> None:
        self.achieved += bool(record.get("achieved"))
        total = max(total, done, 1)
        frac = done / total
        el = time.monotonic() - self.t0
        eta = el / done * (total - done) if done else math.nan
        bar = "#" * int(round(frac * self.width))
        line = (f"\r[{bar:<{self.width}}] {done}/{total} moves  achieved {self.achieved}/{done}"
                f"  {el:5.0f}s elapsed  ETA {_hms(eta)}  ")
        self.stream.write(line)
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--"
    s = int(round(s))
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def execute_plan(plan_path: Path, out: Path, *, profile_name: str = DEFAULT_PROFILE,
                 overrides: dict[str, str] | None = None, rrd: Path | None = None, video: Path | None = None,
                 seed: int = 0, hops: int | None = DEFAULT_HOPS, max_retries: int = 2, max_replans: int = 50,
                 max_moves: int | None = None, progress: Callable | None = None,
                 stop: Callable[[], bool] | None = None, meta: dict | None = None, open_loop: bool = False,
                 avoid_failed: bool = True) -> dict:
    """Validate the inputs, then execute the plan; returns the execution document (also at ``out``)."""
    from donuts_mj.execution.executor import Executor, ExecutorSettings

    overrides = dict(overrides or {})
    scenario, moves, plan, profile, prim = load_inputs(Path(plan_path), profile_name, overrides)
    settings = ExecutorSettings(hops=hops, max_retries=max_retries, max_replans=max_replans, max_moves=max_moves,
                                open_loop=open_loop, avoid_failed=avoid_failed)
    rec = open_recording(rrd, video)
    info = {"plan_file": str(plan_path), "profile_overrides": overrides, **(meta or {})}
    if rrd is not None:
        info["rrd"] = str(rrd)

    def write(ex: Executor, record: dict | None) -> None:  # noqa: ARG001
        atomic_write_json(out, ex.document())

    try:
        ex = Executor(scenario, moves, plan, profile, prim, settings, seed=seed, recording=rec,
                      on_record=write, should_stop=stop, meta=info)
        atomic_write_json(out, ex.document())  # valid from the start
        try:
            doc = ex.run(progress)
        except KeyboardInterrupt:
            ex.status = "interrupted"
            doc = ex.document()
        atomic_write_json(out, doc)
        return doc
    finally:
        if rec is not None:
            rec.close()


def print_summary(doc: dict, out: Path, stream=None) -> None:
    s = doc["summary"]
    stream = stream or sys.stdout
    print(f"{doc['plan']['planner']} on {doc['plan']['scenario']}, profile {doc['profile']}: "
          f"{s['moves_achieved']}/{s['moves_executed']} moves achieved "
          f"({0 if s['fraction_achieved'] is None else 100 * s['fraction_achieved']:.0f} %), "
          f"{s['retries']} retries, {s['recoveries']} recoveries, {s['replans']} re-plans; "
          f"final COM {s['final_com_distance_R']:.2f} R from the goal, goal "
          f"{'reached' if s['goal_reached'] else 'not reached'}; status {s['status']}; "
          f"{s['wall_time_s']:.1f} s wall -> {out}", file=stream)


def run(args: argparse.Namespace) -> int:
    overrides = parse_overrides(args.overrides)
    hops = parse_hops(args.hops)
    bar = ProgressBar() if args.progress else None
    with StopFlag() as stop:
        doc = execute_plan(args.plan, args.out, profile_name=args.profile, overrides=overrides, rrd=args.rrd,
                           video=args.video, seed=args.seed, hops=hops, max_retries=args.max_retries,
                           max_replans=args.max_replans, max_moves=args.max_moves, progress=bar, stop=stop,
                           open_loop=args.open_loop, avoid_failed=not args.repeat_failed)
    if bar is not None:
        bar.close()
    print_summary(doc, args.out)
    if doc["summary"]["status"] == "interrupted":
        print("donuts execute: interrupted; execution log covers the moves done so far", file=sys.stderr)
        return 130
    return 0

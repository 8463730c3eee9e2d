"""Executing a plan file end to end: validate the inputs, open the recording, run the
:class:`~donuts_mj.execution.executor.Executor` with the stop flag, and keep ``execution.json``
valid after every move (so an interrupted run covers the moves done so far)."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json
from donuts_core.progress import Progress
from donuts_mj.execution.settings import DEFAULT_HOPS, DEFAULT_PROFILE

if TYPE_CHECKING:
    from donuts_mj.execution.executor import Executor


class MoveProgress:
    """The executor's progress callback as a bar on stderr: moves done of the moves known so far
    (done + still planned), achieved fraction, ETA for the moves still planned. Until the first move
    ends (loading the plan, building the model, JIT compiles, the move itself: 15-25 s) a
    :class:`~donuts_core.progress.Stage` line says so, started with the bar (``prog``)."""

    def __init__(self, stream: TextIO | None = None, prog: str = "donuts execute") -> None:
        from donuts_core.progress import Stage

        stream = stream if stream is not None else sys.stderr
        self.bar = Progress("moves", 0, stream=stream, ok_word="achieved")
        self.setup = Stage(prog, "loading the plan, building the model and running the first move", stream=stream)
        self.setup.start()

    def __call__(self, done: int, total: int, record: dict) -> None:
        self.setup.stop()
        self.bar.set_total(max(total, done))
        self.bar.update(bool(record.get("achieved")))

    def close(self, ok: bool = True) -> None:
        self.setup.stop(ok)
        self.bar.close()


#: Primitives that realise a plan move (30 deg about the pivot, the contact advancing one SEP on
#: both modules): the rolling rotation-translation (paper 3.2, found reliable on the bench) and the
#: gear-like move. "auto": the one saved with the profile (``NAME.schedule.json``), else gear.
MOVE_PRIMITIVES = ("auto", "gear", "rotation-translation")


def move_primitive(profile_name: str, choice: str = "auto") -> str:
    """The primitive that executes plan moves for this profile (see :data:`MOVE_PRIMITIVES`)."""
    from donuts_mj.primitives.trial import profile_schedule

    if choice not in MOVE_PRIMITIVES:
        raise DonutsError(f"unknown move primitive {choice!r}; choose one of {', '.join(MOVE_PRIMITIVES)}")
    if choice != "auto":
        return choice
    saved = profile_schedule(str(profile_name)).get("primitive", "gear")
    if saved not in MOVE_PRIMITIVES[1:]:
        raise DonutsError(
            f"profile {profile_name}: its schedule names primitive {saved!r}, which cannot execute "
            f"a plan move ({', '.join(MOVE_PRIMITIVES[1:])})"
        )
    return saved


def load_inputs(plan_path: Path, profile_name: str, overrides: dict[str, str], primitive: str = "auto"):
    """Everything that can be refused, checked before any physics: plan, profile, primitive."""
    from planners.plan import load_plan
    from planners.registry import PLANNER_NAMES

    scenario, moves, plan = load_plan(plan_path)  # malformed / unknown schema / illegal move: PlanError
    if plan.get("planner") not in PLANNER_NAMES:
        raise DonutsError(
            f"{plan_path}: planner {plan.get('planner')!r} is not one of {', '.join(PLANNER_NAMES)}"
            " (needed to re-plan after a failed move)"
        )
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of

    profile = load_profile(profile_name)
    if overrides:
        profile = profile.with_overrides(overrides)
    prim = primitive_of({"profile": str(profile_name), "primitive": move_primitive(profile_name, primitive)})
    return scenario, moves, plan, profile, prim


def open_recording(rrd: Path | None, video: Path | None, app_id: str = "donuts"):
    """A donuts_mj.recording.rerun_log.Recording, or None; a clear error if it is asked for and unavailable."""
    if rrd is None and video is None:
        return None
    try:
        from donuts_mj.recording.rerun_log import Recording
    except ImportError as exc:
        raise DonutsError(
            f"--rrd/--video need donuts_mj.recording.rerun_log, which is not available here ({exc})"
        ) from None
    # --video alone writes only the MP4 (no .rrd beside it that nobody asked for)
    return Recording(
        rrd,
        app_id=app_id,
        video_path=video,
        render=video is not None,
    )


def check_outputs(
    out: Path,
    rrd: Path | None,
    video: Path | None,
    report_name: str | None = None,
    plan: Path | None = None,
    force: bool | None = None,
) -> None:
    """Refuse unwritable or clashing outputs before any physics runs (nothing is created);
    ``report_name``: the run report ``NAME.md`` and ``NAME_paths.png`` beside ``out``; ``plan``: the
    input, which no output may replace (``--rrd plan.json`` overwrote the plan, then the report
    could not read it: a traceback); ``force``: as ``donuts_core.fileio.check_writable``'s (False:
    an existing output is refused, "pass --force"; None: replaced, for callers that own the folder)."""
    from donuts_core.fileio import check_writable

    named = [("--out", out), ("--rrd", rrd), ("--video", video)]
    if report_name:
        folder = Path(out).parent
        named += [
            ("the run report", folder / f"{report_name}.md"),
            ("the run report's figure", folder / f"{report_name}_paths.png"),
        ]
    given = [(o, Path(p).resolve()) for o, p in named if p is not None]
    if plan is not None:  # before "exists": the plan always does, and --force must not replace it
        for option, resolved in given:
            if resolved == Path(plan).resolve():
                raise DonutsError(f"{option} names the plan file {plan}: choose another path")
    for option, path in named:
        check_writable(path, option, force=force)
    for i, (o1, p1) in enumerate(given):
        for o2, p2 in given[i + 1 :]:
            if p1 == p2:
                raise DonutsError(f"{o1} and {o2} name the same file {p1}")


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

    def __enter__(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


#: execution.json is rewritten after a move only once this many times the last write's duration
#: has passed since it: after every move while the file is small, and at most 2 % of the run's time
#: once hundreds of records make each write slow (one write grows with the records, so writing
#: after every move costs the square of their number).
WRITE_INTERVAL_FACTOR = 50.0


class _ThrottledWriter:
    """The executor's ``on_record``: writes ``execution.json`` atomically after a move, unless the
    last write was less than :data:`WRITE_INTERVAL_FACTOR` write durations ago (the final write,
    after the run, is unconditional)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.next_s = 0.0

    def __call__(self, ex: Executor, record: dict | None) -> None:  # noqa: ARG002
        t0 = time.monotonic()
        if t0 < self.next_s:
            return
        atomic_write_json(self.out, ex.document())
        t1 = time.monotonic()
        self.next_s = t1 + WRITE_INTERVAL_FACTOR * (t1 - t0)


def execute_plan(
    plan_path: Path,
    out: Path,
    *,
    profile_name: str = DEFAULT_PROFILE,
    overrides: dict[str, str] | None = None,
    rrd: Path | None = None,
    video: Path | None = None,
    seed: int = 0,
    hops: int | None = DEFAULT_HOPS,
    max_retries: int = 2,
    max_replans: int = 50,
    max_moves: int | None = None,
    repair_moves: int = 0,
    lookahead: int | None = None,
    progress: Callable | None = None,
    stop: Callable[[], bool] | None = None,
    meta: dict | None = None,
    open_loop: bool = False,
    avoid_failed: bool = True,
    primitive: str = "auto",
    report_name: str | None = None,
    force: bool | None = None,
) -> dict:
    """Validate the inputs, then execute the plan; returns the execution document (also at ``out``).

    ``report_name``: also write ``REPORT_NAME.md`` (and its figure) beside ``out``
    (``donuts_mj.execution.report``); ``force``: False refuses an existing output (``--out``,
    ``--rrd``, ``--video``, the report) in one line, None replaces it (:func:`check_outputs`)."""
    from donuts_mj.execution.executor import Executor, ExecutorSettings

    t0 = time.perf_counter()  # the summary's wall time counts from here (an early stop is not 0 s)
    overrides = dict(overrides or {})
    scenario, moves, plan, profile, prim = load_inputs(Path(plan_path), profile_name, overrides, primitive)
    check_outputs(Path(out), rrd, video, report_name, plan=Path(plan_path), force=force)
    settings = ExecutorSettings(
        hops=hops,
        max_retries=max_retries,
        max_replans=max_replans,
        max_moves=max_moves,
        repair_moves=repair_moves,
        lookahead=lookahead,
        open_loop=open_loop,
        avoid_failed=avoid_failed,
    )
    rec = open_recording(rrd, video)
    info = {"plan_file": str(plan_path), "profile_overrides": overrides, **(meta or {})}
    if rrd is not None:
        info["rrd"] = str(rrd)
    if video is not None:
        info["video"] = str(video)

    write = _ThrottledWriter(Path(out))

    try:
        ex = Executor(
            scenario,
            moves,
            plan,
            profile,
            prim,
            settings,
            seed=seed,
            recording=rec,
            on_record=write,
            should_stop=stop,
            meta=info,
            wall_start=t0,
        )
        atomic_write_json(out, ex.document())  # valid from the start
        try:
            doc = ex.run(progress)
        except KeyboardInterrupt:
            ex.status = "interrupted"
            doc = ex.document()
        import contextlib

        from donuts_core.progress import Stage

        writing = f"writing {out}" + (" and the run report" if report_name else "")
        with Stage("donuts", writing) if progress is not None else contextlib.nullcontext():
            atomic_write_json(out, doc)  # 10 000 modules: a minute with the report's figure
            if report_name:
                import json

                from donuts_mj.execution.report import write_report

                plan_doc = json.loads(Path(plan_path).read_text(encoding="utf-8"))
                write_report(doc, plan_doc, Path(out).parent, rrd=None if rrd is None else str(rrd), name=report_name)
        return doc
    finally:
        if rec is not None:
            rec.close()


def print_summary(doc: dict, out: Path, stream=None) -> None:
    s = doc["summary"]
    stream = stream or sys.stdout
    print(
        f"{doc['plan']['planner']} on {doc['plan']['scenario']}, profile {doc['profile']}: "
        f"{s['moves_achieved']}/{s['moves_executed']} moves achieved "
        f"({0 if s['fraction_achieved'] is None else 100 * s['fraction_achieved']:.0f} %), "
        f"{s['retries']} retries, {s['recoveries']} recoveries, {s['replans']} re-plans; "
        f"final COM {s['final_com_distance_R']:.2f} R from the goal, goal "
        f"{'reached' if s['goal_reached'] else 'not reached'}; status {s['status']}; "
        f"{s['wall_time_s']:.1f} s wall -> {out}",
        file=stream,
    )

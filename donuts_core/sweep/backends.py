"""Where trials run: options and command-line arguments of the runner, and one
``concurrent.futures.Executor`` interface over this process, local worker processes and a Dask
cluster."""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from donuts_core.errors import DonutsError
from donuts_core.sweep.trials import _one_line

#: More local worker processes than this is a typo, not a machine (each is a Python process).
MAX_WORKERS = 1024


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _workers_arg(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--workers must be an integer, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError("--workers must be >= 0 (0 = run in this process)")
    if n > MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"--workers must be <= {MAX_WORKERS}, got {n}")
    return n


def add_runner_arguments(parser: argparse.ArgumentParser, resume_help: str | None = None) -> argparse.ArgumentParser:
    """Add ``--workers N``, ``--scheduler ADDRESS`` and ``--resume`` to a command's parser
    (``resume_help``: where this command keeps its results store, for the help text)."""
    g = parser.add_argument_group("sweep runner")
    g.add_argument(
        "--workers",
        type=_workers_arg,
        default=None,
        metavar="N",
        help=f"local worker processes (default: the cores available, here {default_workers()}; "
        "0 = run the trials in this process)",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the trials on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT, or "
        "the JSON file written by 'dask scheduler --scheduler-file') instead of local processes "
        "(default: local processes)",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help=resume_help
        or "continue the sweep whose results store is in the output folder (--out), "
        "skipping finished trials; refused if the settings differ",
    )
    return parser


@dataclass(frozen=True)
class RunnerOptions:
    """How to run a sweep: local workers or a Dask scheduler, resume or not, progress or not.

    ``threads``: run the trials on this many threads of this process instead of worker processes
    (for trial functions that release the GIL while they compute, e.g. MuJoCo stepping).
    """

    workers: int | None = None
    threads: int | None = None
    scheduler: str | None = None
    resume: bool = False
    progress: bool = True
    retry_errors: bool = False

    @staticmethod
    def from_args(args: argparse.Namespace, **overrides: Any) -> RunnerOptions:
        """Options from a namespace parsed with :func:`add_runner_arguments` (missing ones default)."""
        base = RunnerOptions(
            workers=getattr(args, "workers", None),
            scheduler=getattr(args, "scheduler", None),
            resume=bool(getattr(args, "resume", False)),
        )
        return dataclasses.replace(base, **overrides)


# --------------------------------------------------------------------------------------------
# Executors: one interface
# --------------------------------------------------------------------------------------------


class InlineExecutor(Executor):
    """A ``concurrent.futures.Executor`` that runs each call at once in this process (``--workers 0``)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        fut: Future = Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # pragma: no cover - _execute catches trial errors itself
            fut.set_exception(exc)
        return fut


@dataclass
class ExecutorHandle:
    """An open executor, what it is (for the summary), and whether functions must travel by value."""

    executor: Executor
    description: str
    kind: str  # "inline" | "local" | "threads" | "dask"
    slots: int  # trials that can run at once (for the summary)


def _mp_context() -> multiprocessing.context.BaseContext:
    # forkserver: no fork of a process that may hold threads (a Dask client, a test's LocalCluster),
    # but much cheaper than spawn for each worker.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


@contextmanager
def open_executor(
    workers: int | None = None, scheduler: str | None = None, threads: int | None = None
) -> Iterator[ExecutorHandle]:
    """Open the executor the options ask for; close it (and the Dask client) on exit."""
    if threads is not None and not scheduler:
        if int(threads) < 1:
            raise DonutsError(f"threads must be >= 1, got {threads}")
        tpool = ThreadPoolExecutor(max_workers=int(threads), thread_name_prefix="sweep")
        try:
            yield ExecutorHandle(tpool, f"threads x{int(threads)} in this process", "threads", int(threads))
        finally:
            tpool.shutdown(wait=True, cancel_futures=True)
        return
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise DonutsError("--scheduler needs dask.distributed: pip install 'donuts-sim[dist]'") from None
        # ADDRESS is tcp://HOST:PORT, or the JSON file of ``dask scheduler --scheduler-file PATH``.
        kw = {"scheduler_file": scheduler} if scheduler.endswith(".json") else {"address": scheduler}
        if "scheduler_file" in kw and not Path(scheduler).is_file():
            raise DonutsError(f"Dask scheduler file {scheduler} does not exist (is the scheduler running?)")
        try:
            client = Client(**kw, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise DonutsError(f"cannot reach the Dask scheduler at {scheduler}: {_one_line(exc)}") from None
        try:
            info = client.nthreads()
            slots = sum(info.values())
            ex = client.get_executor(pure=False)
            try:
                yield ExecutorHandle(ex, f"dask {scheduler} ({len(info)} workers, {slots} threads)", "dask", slots)
            finally:
                ex.shutdown(wait=False)
        finally:
            client.close()
        return
    n = default_workers() if workers is None else workers
    if n == 0:
        yield ExecutorHandle(InlineExecutor(), "this process (--workers 0)", "inline", 1)
        return
    pool = ProcessPoolExecutor(max_workers=n, mp_context=_mp_context())
    try:
        yield ExecutorHandle(pool, f"local processes x{n}", "local", n)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

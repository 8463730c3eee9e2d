"""One resumable runner for every sweep and Monte Carlo study.

A *sweep* is a list of independent trials: one function, a list of parameter dicts, and a seed per
trial derived deterministically from the sweep seed and the trial index
(:func:`trial_seed`). :class:`Sweep` runs them through one ``concurrent.futures.Executor``
interface, whatever the backend:

* ``--workers N`` (default: the cores available): a local ``ProcessPoolExecutor``;
* ``--workers 0``: in this process, one trial after the other (debugging, profiling);
* ``--scheduler tcp://HOST:PORT``: a Dask distributed cluster, through
  ``distributed.Client(address).get_executor()``, which is a ``concurrent.futures.Executor``.

Results are never lost. Each finished trial is appended at once, as one line, to the results store
``OUT/NAME.trials.csv`` (parameters, seed, status, error message, metrics, wall time); a killed
sweep loses at most its in-flight trials and continues with ``--resume``, which skips every trial
already in the store. When every trial is done the store is also written, flattened, as
``OUT/NAME.results.parquet`` (if pyarrow is installed). A lock file ``OUT/.sweep.lock`` refuses a
second sweep in the same folder; ``OUT/NAME.manifest.json`` records a hash of the trial list so
that ``--resume`` of a different sweep is refused.

Why CSV and not Parquet for the live store: a Parquet file cannot be appended in place, so a
per-trial Parquet store means one part file per trial and a compaction step; a CSV line per trial,
written with one unbuffered ``write`` to an ``O_APPEND`` descriptor, is already on disk (in the page
cache) when the call returns, so it survives SIGKILL, and a line torn by a power cut is detected (no
trailing newline) and dropped on resume. ``fsync`` is called at most once a second and at the end,
for power loss. Nested values (lists, dicts) travel as JSON, so rows read back from the store are
exactly the rows of a fresh run.

Optimiser-driven studies (``donuts tune``) run one :class:`Sweep` per generation (``name=f"gen{k}"``)
so that every batch is a fixed, hashable trial list and resumes exactly.

dask, distributed, cloudpickle and pyarrow are imported lazily: the planners need only numpy.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime as _dt
import functools
import hashlib
import io
import json
import math
import multiprocessing
import os
import pickle
import socket
import sys
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, wait, FIRST_COMPLETED
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence, TextIO

import numpy as np

from donuts_core.errors import DonutsError

__all__ = [
    "Trial", "TrialResult", "RunnerOptions", "SweepSummary", "SweepRun", "Sweep", "SweepLock",
    "ResultStore", "trial_seed", "add_runner_arguments", "open_executor", "load_results",
    "synthetic_trial", "default_workers",
]

STATUS_OK = "ok"
STATUS_ERROR = "error"
STORE_SUFFIX = ".trials.csv"
MANIFEST_SUFFIX = ".manifest.json"
PARQUET_SUFFIX = ".results.parquet"
LOCK_NAME = ".sweep.lock"
STORE_FIELDS = ("trial", "seed", "status", "wall_time_s", "worker", "finished_at", "error", "params", "result")
FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------------
# Trials and seeds
# --------------------------------------------------------------------------------------------

def trial_seed(sweep_seed: int, index: int) -> int:
    """The seed of trial ``index`` of a sweep seeded ``sweep_seed``: a 63-bit int.

    It is the first 64 bits of ``SeedSequence(sweep_seed, spawn_key=(index,))``, i.e. of the
    ``index``-th child of ``SeedSequence(sweep_seed).spawn(...)``, with the sign bit cleared so that
    it fits an int64 column. Pass it to ``numpy.random.default_rng``.
    """
    if sweep_seed < 0 or index < 0:
        raise DonutsError(f"sweep seed and trial index must be >= 0 (got {sweep_seed}, {index})")
    ss = np.random.SeedSequence(int(sweep_seed), spawn_key=(int(index),))
    return int(ss.generate_state(1, np.uint64)[0]) & (2**63 - 1)


@dataclass(frozen=True)
class Trial:
    """One trial: its index in the sweep, its parameters (JSON-able) and its seed."""

    index: int
    params: Mapping[str, Any]
    seed: int


@dataclass(frozen=True)
class TrialResult:
    """What a finished trial left in the store.

    ``status`` is ``"ok"`` or ``"error"``; on error ``result`` is None and ``error`` holds one line
    (``ExceptionType: message``). ``wall_time_s`` is the trial function's own run time.
    """

    index: int
    seed: int
    status: str
    params: dict[str, Any]
    result: dict[str, Any] | None
    wall_time_s: float
    worker: str = ""
    finished_at: str = ""
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    def row(self) -> dict[str, Any]:
        """The parameters merged with the outputs, plus ``wall_time_s`` (and ``status``/``error`` on error)."""
        if self.ok:
            return {**self.params, **(self.result or {}), "wall_time_s": self.wall_time_s}
        return {**self.params, "status": self.status, "error": self.error, "wall_time_s": self.wall_time_s}

    def outcome(self) -> dict[str, Any]:
        """The reproducible part of the result (no timing, no worker): for comparing two runs."""
        return {"index": self.index, "seed": self.seed, "status": self.status, "params": self.params,
                "result": self.result, "error": self.error}


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _dumps(obj: Any, sort_keys: bool = False) -> str:
    """Compact JSON; floats are written with repr, so they read back bit for bit (NaN included)."""
    return json.dumps(obj, default=_json_default, separators=(",", ":"), sort_keys=sort_keys)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _execute(fn: Callable[..., Any], index: int, params: dict[str, Any], seed: int,
             pass_seed: bool) -> TrialResult:
    """Run one trial (in a worker) and turn whatever happens into a :class:`TrialResult`."""
    t0 = time.perf_counter()
    try:
        out = fn(params, seed) if pass_seed else fn(params)
        if not isinstance(out, Mapping):
            raise TypeError(f"the trial function returned {type(out).__name__}, expected a dict")
        # Normalise through JSON, as the store does: a fresh row equals a row read back on resume.
        result = json.loads(_dumps(dict(out)))
        status, error = STATUS_OK, ""
    except Exception as exc:  # a failing trial is data, not the end of the sweep
        result, status, error = None, STATUS_ERROR, _one_line(exc)
    wall = time.perf_counter() - t0
    return TrialResult(index, seed, status, params, result, round(wall, 6), _worker_id(), _now_iso(), error)


@functools.lru_cache(maxsize=8)
def _load_callable(blob: bytes) -> Callable[..., Any]:
    import cloudpickle

    return cloudpickle.loads(blob)


def _execute_pickled(blob: bytes, index: int, params: dict[str, Any], seed: int,
                     pass_seed: bool) -> TrialResult:
    """:func:`_execute` for a function shipped by value with cloudpickle (lambdas, ``__main__``)."""
    return _execute(_load_callable(blob), index, params, seed, pass_seed)


# --------------------------------------------------------------------------------------------
# Options and CLI arguments
# --------------------------------------------------------------------------------------------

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
    return n


def add_runner_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--workers N``, ``--scheduler ADDRESS`` and ``--resume`` to a command's parser."""
    g = parser.add_argument_group("sweep runner")
    g.add_argument("--workers", type=_workers_arg, default=None, metavar="N",
                   help=f"local worker processes (default: the cores available, here {default_workers()}; "
                        "0 = run the trials in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the trials on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT, or "
                        "the JSON file written by 'dask scheduler --scheduler-file') instead of local processes")
    g.add_argument("--resume", action="store_true",
                   help="continue the sweep whose results store is in the output folder, skipping finished trials")
    return parser


@dataclass(frozen=True)
class RunnerOptions:
    """How to run a sweep: local workers or a Dask scheduler, resume or not, progress or not."""

    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False
    progress: bool = True
    retry_errors: bool = False

    @staticmethod
    def from_args(args: argparse.Namespace, **overrides: Any) -> "RunnerOptions":
        """Options from a namespace parsed with :func:`add_runner_arguments` (missing ones default)."""
        kw = {"workers": getattr(args, "workers", None), "scheduler": getattr(args, "scheduler", None),
              "resume": bool(getattr(args, "resume", False))}
        kw.update(overrides)
        return RunnerOptions(**kw)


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
    kind: str  # "inline" | "local" | "dask"
    slots: int  # trials that can run at once (for the summary)


def _mp_context() -> multiprocessing.context.BaseContext:
    # forkserver: no fork of a process that may hold threads (a Dask client, a test's LocalCluster),
    # but much cheaper than spawn for each worker.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


@contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None) -> Iterator[ExecutorHandle]:
    """Open the executor the options ask for; close it (and the Dask client) on exit."""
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


# --------------------------------------------------------------------------------------------
# Lock
# --------------------------------------------------------------------------------------------

def _proc_start_time(pid: int) -> str | None:
    """Start time of a process (Linux /proc), to tell a live lock holder from a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _pid_alive(pid: int, start_time: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    if start_time is not None:
        now = _proc_start_time(pid)
        if now is not None and now != start_time:
            return False  # the pid was reused by another process
    return True


class SweepLock:
    """``OUT/.sweep.lock``, created with O_EXCL and holding pid, host and sweep name.

    A lock held by a live process, or by any process on another host, refuses the sweep. A lock
    left by a dead process on this host is taken over, with a message.
    """

    def __init__(self, out_dir: Path, name: str, stream: TextIO | None = None) -> None:
        self.path = Path(out_dir) / LOCK_NAME
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self._held = False

    def _info(self) -> dict[str, Any]:
        return {"pid": os.getpid(), "host": socket.gethostname(), "sweep": self.name,
                "start_time": _proc_start_time(os.getpid()), "since": _now_iso()}

    def acquire(self) -> None:
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                self._check_existing()
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps(self._info()) + "\n")
            self._held = True
            return
        raise DonutsError(f"could not take the sweep lock {self.path}")

    def _check_existing(self) -> None:
        try:
            info = json.loads(self.path.read_text() or "{}")
        except FileNotFoundError:
            return  # released meanwhile: try again
        except (OSError, ValueError):
            info = {}
        host, pid = info.get("host"), info.get("pid")
        if not isinstance(pid, int):
            age = time.time() - self.path.stat().st_mtime if self.path.exists() else 0.0
            if age < 30.0:
                raise DonutsError(f"{self.path} is being written by another sweep; try again, or delete it "
                                  "if no sweep is running")
            print(f"sweep: taking over an unreadable lock {self.path}", file=self.stream)
        elif host != socket.gethostname():
            raise DonutsError(f"another sweep ({info.get('sweep')!r}, pid {pid} on {host}) is writing to "
                              f"{self.path.parent}; wait for it, or delete {self.path} if it is dead")
        elif pid == os.getpid() or _pid_alive(pid, info.get("start_time")):
            raise DonutsError(f"another sweep ({info.get('sweep')!r}, pid {pid}) is writing to "
                              f"{self.path.parent}; wait for it or use another output folder")
        else:
            print(f"sweep: taking over the stale lock of dead pid {pid} ({info.get('sweep')!r}) in "
                  f"{self.path.parent}", file=self.stream)
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def release(self) -> None:
        if self._held:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
            self._held = False

    def __enter__(self) -> "SweepLock":
        self.acquire()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()


# --------------------------------------------------------------------------------------------
# Results store
# --------------------------------------------------------------------------------------------

class ResultStore:
    """``OUT/NAME.trials.csv``: one line per finished trial, appended and made durable at once.

    Columns: trial, seed, status, wall_time_s, worker, finished_at, error, params (JSON),
    result (JSON). Every record is a single physical line (JSON and the one-line error message have
    no raw newlines), so a torn last line is recognisable and dropped.
    """

    def __init__(self, path: Path, fsync_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.fsync_interval_s = fsync_interval_s
        self._fd: int | None = None
        self._last_sync = 0.0

    # -- reading --------------------------------------------------------------------------------
    def load(self) -> dict[int, TrialResult]:
        """The recorded trials by index (a later record of an index wins); a torn last line is ignored."""
        if not self.path.exists():
            return {}
        text = self.path.read_text(encoding="utf-8")
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        out: dict[int, TrialResult] = {}
        reader = csv.DictReader(io.StringIO(text))
        if reader.fieldnames is not None and tuple(reader.fieldnames) != STORE_FIELDS:
            raise DonutsError(f"{self.path} is not a sweep results store (columns {reader.fieldnames})")
        for k, rec in enumerate(reader, 2):
            try:
                r = TrialResult(index=int(rec["trial"]), seed=int(rec["seed"]), status=rec["status"],
                                params=json.loads(rec["params"]),
                                result=json.loads(rec["result"]) if rec["result"] else None,
                                wall_time_s=float(rec["wall_time_s"]), worker=rec["worker"],
                                finished_at=rec["finished_at"], error=rec["error"])
            except (TypeError, ValueError, KeyError) as exc:
                raise DonutsError(f"{self.path} line {k} is corrupt ({_one_line(exc)}); remove that line "
                                  "and resume") from None
            out[r.index] = r
        return out

    def count(self) -> int:
        """Number of records (0 if the store is missing or holds only its header)."""
        return len(self.load())

    # -- writing --------------------------------------------------------------------------------
    def open(self, fresh: bool) -> None:
        """Open for appending; ``fresh`` starts a new file, else a torn tail is cut off first."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh or not self.path.exists() or self.path.stat().st_size == 0:
            tmp = self.path.with_name(f".{self.path.name}.tmp")
            tmp.write_text(",".join(STORE_FIELDS) + "\n", encoding="utf-8")
            os.replace(tmp, self.path)
        else:
            data = self.path.read_bytes()
            if not data.endswith(b"\n"):
                with open(self.path, "r+b") as fh:
                    fh.truncate(data.rfind(b"\n") + 1)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        self._last_sync = time.monotonic()

    def append(self, r: TrialResult) -> None:
        if self._fd is None:
            raise RuntimeError("ResultStore.append before open")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([
            r.index, r.seed, r.status, repr(float(r.wall_time_s)), r.worker, r.finished_at, r.error,
            _dumps(r.params), "" if r.result is None else _dumps(r.result)])
        line = buf.getvalue().encode("utf-8")
        n = os.write(self._fd, line)
        while n < len(line):  # pragma: no cover - regular files take it in one write
            n += os.write(self._fd, line[n:])
        now = time.monotonic()
        if now - self._last_sync >= self.fsync_interval_s:
            os.fsync(self._fd)
            self._last_sync = now

    def close(self) -> None:
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            finally:
                os.close(self._fd)
                self._fd = None


def _column(values: list[Any]):
    import pyarrow as pa

    if any(isinstance(v, (list, dict)) for v in values):
        return pa.array([None if v is None else _dumps(v) for v in values], type=pa.string())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
        if all(v is None or isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
        return pa.array([None if v is None else _dumps(v) for v in values], type=pa.string())


def write_parquet(results: Sequence[TrialResult], path: Path) -> Path | None:
    """The results as one flat Parquet table (one column per parameter and scalar metric; nested
    values as JSON text). Returns None without pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    base = ["trial", "seed", "status", "error", "wall_time_s", "worker", "finished_at"]
    pkeys: list[str] = []
    rkeys: list[str] = []
    for r in results:
        pkeys += [k for k in r.params if k not in pkeys]
        rkeys += [k for k in (r.result or {}) if k not in rkeys]
    cols: dict[str, Any] = {
        "trial": pa.array([r.index for r in results], pa.int64()),
        "seed": pa.array([r.seed for r in results], pa.int64()),
        "status": pa.array([r.status for r in results], pa.string()),
        "error": pa.array([r.error for r in results], pa.string()),
        "wall_time_s": pa.array([r.wall_time_s for r in results], pa.float64()),
        "worker": pa.array([r.worker for r in results], pa.string()),
        "finished_at": pa.array([r.finished_at for r in results], pa.string()),
    }
    for k in pkeys:
        cols[k if k not in base else f"param.{k}"] = _column([r.params.get(k) for r in results])
    for k in rkeys:
        name = k if k not in cols else f"result.{k}"
        cols[name] = _column([(r.result or {}).get(k) for r in results])
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.table(cols), tmp)
    os.replace(tmp, path)
    return path


def load_results(out_dir: str | os.PathLike, name: str) -> list[TrialResult]:
    """The recorded trials of sweep ``name`` in ``out_dir``, in trial order."""
    store = ResultStore(Path(out_dir) / f"{name}{STORE_SUFFIX}")
    return [r for _, r in sorted(store.load().items())]


# --------------------------------------------------------------------------------------------
# Progress and summary
# --------------------------------------------------------------------------------------------

def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class Progress:
    """A plain-text progress bar on stderr: done/total, errors, throughput and ETA.

    On a terminal it redraws one line with ``\\r`` (at most 10 times a second); in a log file it
    prints a line at most every 10 s.
    """

    def __init__(self, label: str, total: int, already: int, stream: TextIO | None = None,
                 enabled: bool = True) -> None:
        self.label, self.total, self.already = label, total, already
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled and total > 0
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self.errors = 0
        self.t0 = time.monotonic()
        self._last = -1e9
        self._drawn = -1

    def update(self, ok: bool) -> None:
        self.done += 1
        self.errors += 0 if ok else 1
        self._draw(final=False)

    def _draw(self, final: bool) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        n = self.already + self.done
        if final and self._drawn == n:
            if self.tty:
                print(file=self.stream, flush=True)
            return
        if not final and now - self._last < (0.1 if self.tty else 10.0) and n < self.total:
            return
        self._last = now
        self._drawn = n
        el = now - self.t0
        rate = self.done / el * 60.0 if el > 0 and self.done else float("nan")
        remaining = self.total - n
        eta = remaining / (rate / 60.0) if self.done and rate > 0 else float("nan")
        width = 24
        fill = int(width * n / self.total)
        bar = "#" * fill + "." * (width - fill)
        err = f"  {self.errors} err" if self.errors else ""
        rate_txt = f"{rate:7.1f}/min" if math.isfinite(rate) else "    -/min"
        line = (f"{self.label} [{bar}] {n}/{self.total} {100 * n / self.total:3.0f}%{err}  {rate_txt}  "
                f"{_hms(el)} elapsed  ETA {_hms(eta) if remaining else '00:00'}")
        if self.tty:
            print(f"\r{line}\x1b[K", end="\n" if final else "", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        self._draw(final=True)


@dataclass(frozen=True)
class SweepSummary:
    """Counts and speed of one run of a sweep (``skipped`` = finished before this run)."""

    name: str
    total: int
    ok: int
    error: int
    skipped: int
    missing: int
    wall_s: float
    backend: str
    store: str
    mean_trial_s: float | None
    first_errors: tuple[str, ...] = ()

    @property
    def ran(self) -> int:
        return self.ok + self.error

    @property
    def trials_per_min(self) -> float | None:
        return self.ran / self.wall_s * 60.0 if self.wall_s > 0 and self.ran else None

    def table(self) -> str:
        tpm = self.trials_per_min
        lines = [
            f"sweep {self.name}: {self.total} trials, results in {self.store}",
            f"  {'ok':<10}{self.ok:>8}",
            f"  {'error':<10}{self.error:>8}",
            f"  {'skipped':<10}{self.skipped:>8}   (finished before --resume)",
        ]
        if self.missing:
            lines.append(f"  {'not run':<10}{self.missing:>8}   (interrupted: rerun with --resume)")
        lines += [
            f"  {'wall time':<10}{self.wall_s:>8.1f} s   {'-' if tpm is None else f'{tpm:.1f}'} trials/min"
            + ("" if self.mean_trial_s is None else f"   mean trial {self.mean_trial_s:.3f} s"),
            f"  {'backend':<10}{self.backend}",
        ]
        for e in self.first_errors:
            lines.append(f"  error: {e}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "trials_per_min": self.trials_per_min}


@dataclass(frozen=True)
class SweepRun:
    """The outcome of :meth:`Sweep.run`: every recorded trial in trial order, and the summary."""

    results: tuple[TrialResult, ...]
    summary: SweepSummary

    def rows(self) -> list[dict[str, Any]]:
        return [r.row() for r in self.results]

    @property
    def errors(self) -> list[TrialResult]:
        return [r for r in self.results if not r.ok]


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------

def _check_name(name: str) -> str:
    if not name or any(c in name for c in "/\\\0") or name.startswith("."):
        raise DonutsError(f"sweep name {name!r} must be a plain file-name stem")
    return name


@dataclass
class Sweep:
    """Independent trials ``fn(params, seed) -> dict`` (or ``fn(params)`` with ``pass_seed=False``).

    Args:
        fn: the trial function; a module-level function for the process pool (lambdas and
            ``__main__`` functions are shipped by value with cloudpickle when it is installed).
        params: one JSON-able dict per trial (a grid, or random draws made beforehand).
        out_dir: the run folder: results store, manifest and lock go there.
        name: the stem of the store's file names (``NAME.trials.csv``).
        sweep_seed: the seed from which each trial's seed is derived (:func:`trial_seed`).
        pass_seed: call ``fn(params, seed)`` (True) or ``fn(params)``.
    """

    fn: Callable[..., Any]
    params: Sequence[Mapping[str, Any]]
    out_dir: Path
    name: str = "sweep"
    sweep_seed: int = 0
    pass_seed: bool = True
    trials: list[Trial] = field(init=False)

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        _check_name(self.name)
        if not callable(self.fn):
            raise DonutsError("the trial function is not callable")
        trials = []
        for i, p in enumerate(self.params):
            if not isinstance(p, Mapping):
                raise DonutsError(f"trial {i}: parameters must be a dict, got {type(p).__name__}")
            try:
                clean = json.loads(_dumps(dict(p)))
            except (TypeError, ValueError) as exc:
                raise DonutsError(f"trial {i}: parameters must be JSON-serialisable ({_one_line(exc)})") from None
            trials.append(Trial(i, clean, trial_seed(self.sweep_seed, i)))
        self.trials = trials

    # -- files ----------------------------------------------------------------------------------
    @property
    def store_path(self) -> Path:
        return self.out_dir / f"{self.name}{STORE_SUFFIX}"

    @property
    def manifest_path(self) -> Path:
        return self.out_dir / f"{self.name}{MANIFEST_SUFFIX}"

    @property
    def parquet_path(self) -> Path:
        return self.out_dir / f"{self.name}{PARQUET_SUFFIX}"

    def trials_hash(self) -> str:
        """SHA-256 of the sweep seed and the canonical JSON of every trial's parameters."""
        h = hashlib.sha256()
        h.update(_dumps({"sweep_seed": self.sweep_seed, "pass_seed": self.pass_seed}, sort_keys=True).encode())
        for t in self.trials:
            h.update(_dumps(t.params, sort_keys=True).encode())
            h.update(b"\n")
        return h.hexdigest()

    def manifest(self) -> dict[str, Any]:
        fn = self.fn
        return {"format_version": FORMAT_VERSION, "name": self.name, "n_trials": len(self.trials),
                "sweep_seed": self.sweep_seed, "trials_hash": self.trials_hash(),
                "function": f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}",
                "store": self.store_path.name, "created": _now_iso()}

    # -- resume logic -----------------------------------------------------------------------------
    def _prepare_store(self, resume: bool, store: ResultStore) -> dict[int, TrialResult]:
        """Check the folder against ``resume``; return the trials already finished."""
        done = store.load()
        if not resume:
            if done:
                raise DonutsError(f"{self.store_path} already holds {len(done)} finished trial(s): pass --resume "
                                  "to continue that sweep, or use another output folder (or delete the file)")
            return {}
        if not done:
            return {}
        try:
            old = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError):
            raise DonutsError(f"cannot --resume: {self.manifest_path} is missing or unreadable") from None
        new_hash = self.trials_hash()
        if old.get("trials_hash") != new_hash:
            raise DonutsError(f"cannot --resume: the trial list differs from the one in {self.manifest_path} "
                              f"({old.get('n_trials')} trials, seed {old.get('sweep_seed')}; now "
                              f"{len(self.trials)} trials, seed {self.sweep_seed}); use another output folder")
        return {i: r for i, r in done.items() if i < len(self.trials)}

    def _write_manifest(self) -> None:
        from donuts_core.fileio import atomic_write_json

        atomic_write_json(self.manifest_path, self.manifest())

    # -- running ----------------------------------------------------------------------------------
    def _submitter(self, handle: ExecutorHandle) -> Callable[[Trial], Future]:
        fn, pass_seed, ex = self.fn, self.pass_seed, handle.executor
        by_value = False
        if handle.kind == "local":
            by_value = getattr(fn, "__module__", None) == "__main__" and not _main_importable()
            if not by_value:
                try:
                    pickle.dumps(fn)
                except Exception:
                    by_value = True
        if by_value:
            try:
                import cloudpickle
            except ImportError:
                raise DonutsError("the trial function cannot be pickled for worker processes: define it at "
                                  "module level, install cloudpickle, or use --workers 0") from None
            blob = cloudpickle.dumps(fn)
            return lambda t: ex.submit(_execute_pickled, blob, t.index, dict(t.params), t.seed, pass_seed)
        return lambda t: ex.submit(_execute, fn, t.index, dict(t.params), t.seed, pass_seed)

    def run(self, options: RunnerOptions | None = None, *, label: str | None = None,
            stream: TextIO | None = None,
            on_result: Callable[[TrialResult, Mapping[int, TrialResult]], None] | None = None) -> SweepRun:
        """Run the trials not yet in the store; append each result as it finishes.

        Args:
            options: workers / scheduler / resume / progress (:class:`RunnerOptions`).
            label: the progress bar's label (default: the sweep name).
            stream: where progress and the summary go (default stderr).
            on_result: called in this process after each trial is stored, with it and all
                results so far (by index).

        Raises:
            DonutsError: the folder holds another sweep, ``--resume`` is missing or does not
                match, the scheduler is unreachable, or a worker process died.
        """
        opts = options or RunnerOptions()
        stream = stream if stream is not None else sys.stderr
        label = label or self.name
        self.out_dir.mkdir(parents=True, exist_ok=True)
        store = ResultStore(self.store_path)
        t_start = time.monotonic()
        with SweepLock(self.out_dir, self.name, stream):
            recorded = self._prepare_store(opts.resume, store)
            done = {i: r for i, r in recorded.items() if r.ok} if opts.retry_errors else recorded
            skipped = len(done)
            todo = [t for t in self.trials if t.index not in done]
            store.open(fresh=not recorded)  # a retried error keeps its old record; the new one wins
            if not recorded:
                self._write_manifest()
            results: dict[int, TrialResult] = dict(done)
            bar = Progress(label, len(self.trials), skipped, stream, enabled=opts.progress)
            ok = err = 0
            backend = "none (nothing to run)"
            interrupted: BaseException | None = None
            try:
                if todo:
                    with open_executor(opts.workers, opts.scheduler) as handle:
                        backend = handle.description
                        submit = self._submitter(handle)
                        pending: dict[Future, Trial] = {}
                        queue = iter(todo)
                        # In flight at once: all of them on Dask (an adaptive cluster scales on the
                        # backlog), two per process locally, one in this process.
                        window = {"dask": len(todo), "local": 2 * handle.slots}.get(handle.kind, 1)

                        def top_up() -> None:
                            while len(pending) < window:
                                t = next(queue, None)
                                if t is None:
                                    return
                                pending[submit(t)] = t

                        try:
                            top_up()
                            while pending:
                                finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                                for fut in sorted(finished, key=lambda f: pending[f].index):
                                    t = pending.pop(fut)
                                    r = self._collect(fut, t)
                                    store.append(r)
                                    results[t.index] = r
                                    ok += r.ok
                                    err += not r.ok
                                    bar.update(r.ok)
                                    if on_result is not None:
                                        on_result(r, results)
                                top_up()
                        except BaseException:
                            for fut in pending:
                                fut.cancel()
                            raise
            except KeyboardInterrupt as exc:
                interrupted = exc
            finally:
                bar.close()
                store.close()
            ordered = tuple(results[i] for i in sorted(results))
            walls = [r.wall_time_s for r in ordered if r.index not in done]
            errors = tuple(f"trial {r.index}: {r.error}" for r in ordered if not r.ok and r.index not in done)[:3]
            summary = SweepSummary(
                name=self.name, total=len(self.trials), ok=ok, error=err, skipped=skipped,
                missing=len(self.trials) - len(results), wall_s=round(time.monotonic() - t_start, 3),
                backend=backend, store=str(self.store_path),
                mean_trial_s=round(float(np.mean(walls)), 4) if walls else None, first_errors=errors)
            if opts.progress:
                print(summary.table(), file=stream, flush=True)
            if interrupted is not None:
                print(f"sweep {self.name}: interrupted; {len(results)} finished trials are saved in "
                      f"{self.store_path}; rerun with --resume", file=stream, flush=True)
                raise interrupted
            if not summary.missing:
                write_parquet(ordered, self.parquet_path)
        return SweepRun(ordered, summary)

    def _collect(self, fut: Future, t: Trial) -> TrialResult:
        """The trial's result; infrastructure failures become errors or stop the sweep."""
        try:
            return fut.result()
        except BrokenProcessPool:
            raise DonutsError(f"a worker process died (crash or out of memory) while trials such as {t.index} "
                              f"were running; finished trials are saved in {self.store_path}: rerun with "
                              "--resume (--workers 0 shows the failing trial)") from None
        except Exception as exc:
            if type(exc).__name__ == "KilledWorker":
                # Dask gave up on this trial after it killed several workers: that is the trial's fault.
                return TrialResult(t.index, t.seed, STATUS_ERROR, dict(t.params), None, float("nan"), "",
                                   _now_iso(), _one_line(exc))
            raise DonutsError(f"trial {t.index} could not run on the executor ({_one_line(exc)}); finished "
                              f"trials are saved in {self.store_path}: fix and rerun with --resume") from None


def _main_importable() -> bool:
    """Whether worker processes can re-import ``__main__`` (a script or ``python -m``, not ``-c``/REPL)."""
    main = sys.modules.get("__main__")
    return bool(getattr(main, "__file__", None)) or getattr(getattr(main, "__spec__", None), "name", None) is not None


# --------------------------------------------------------------------------------------------
# A synthetic trial (tests, the benchmark's overhead measurement, the docs' example)
# --------------------------------------------------------------------------------------------

def synthetic_trial(params: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """A stand-in trial: sleeps ``params["sleep_s"]`` (default 0), then draws from its seed.

    Raises ``ValueError`` when ``params.get("fail")`` is true (for error handling). Returns the
    mean of ``params.get("n", 1000)`` normal draws, the first draw, and the seed echoed.
    """
    if params.get("fail"):
        raise ValueError(f"trial asked to fail (x = {params.get('x')})\nsecond line")
    if params.get("sleep_s"):
        time.sleep(float(params["sleep_s"]))
    rng = np.random.default_rng(seed)
    draws = rng.normal(size=int(params.get("n", 1000)))
    return {"mean": float(draws.mean()), "first": float(draws[0]), "seed_echo": seed,
            "x_squared": float(params.get("x", 0.0)) ** 2}

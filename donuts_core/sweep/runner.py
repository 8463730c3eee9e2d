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
second sweep in the same folder; ``OUT/NAME.manifest.json`` records a hash of the trial list and
the sweep's ``settings`` (what changes the results without being a trial parameter, e.g. a move
budget), so that ``--resume`` of a different sweep is refused, naming the setting that differs.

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

import dataclasses
import hashlib
import json
import pickle
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from donuts_core.errors import DonutsError
from donuts_core.progress import Progress, Stage
from donuts_core.sweep.backends import ExecutorHandle, RunnerOptions, open_executor
from donuts_core.sweep.store import (
    FORMAT_VERSION,
    MANIFEST_SUFFIX,
    PARQUET_SUFFIX,
    STORE_SUFFIX,
    ResultStore,
    SweepLock,
    write_parquet,
)
from donuts_core.sweep.trials import (
    STATUS_ERROR,
    Trial,
    TrialResult,
    _dumps,
    _execute,
    _execute_pickled,
    _now_iso,
    _one_line,
    trial_seed,
)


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


def function_name(fn: Any) -> str:
    """The importable name of a trial function, for the manifest: ``module.qualname``.

    A callable object is named by its class, a ``functools.partial`` by the function it wraps, and
    a function of the script run as ``__main__`` (``python -m experiments.NAME``) by that module's
    real name; never an object's address (the field held ``<... object at 0x...>`` for a callable
    object before).
    """
    import functools

    if isinstance(fn, functools.partial):
        return f"functools.partial({function_name(fn.func)})"
    target = fn if hasattr(fn, "__qualname__") else type(fn)
    module = getattr(target, "__module__", None) or "?"
    if module == "__main__":
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        module = getattr(spec, "name", None) or module
    return f"{module}.{getattr(target, '__qualname__', type(fn).__name__)}"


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
        settings: every setting that changes the results but is not in the trial parameters
            (``{"max_moves": 200}``: the trial function closes over it). Recorded in the
            manifest; ``--resume`` with different settings is refused, naming the setting.
        ephemeral: ``out_dir`` is a temporary folder that the caller removes: the messages do
            not point the user at it (nothing there can be resumed).
    """

    fn: Callable[..., Any]
    params: Sequence[Mapping[str, Any]]
    out_dir: Path
    name: str = "sweep"
    sweep_seed: int = 0
    pass_seed: bool = True
    settings: Mapping[str, Any] = field(default_factory=dict)
    ephemeral: bool = False
    trials: list[Trial] = field(init=False)
    _canon: list[str] = field(init=False, repr=False)  # each trial's parameters, canonical JSON

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        _check_name(self.name)
        if not callable(self.fn):
            raise DonutsError("the trial function is not callable")
        trials = []
        canon: list[str] = []
        last: tuple[Any, dict[str, Any], str] | None = None
        # 100 000 trials took 22 s here; the same dict for every trial (a Monte Carlo) is checked
        # and written once, so what remains is the seeds (7 s), shown as a Stage.
        with Stage(self.name, f"preparing {len(self.params)} trials"):
            for i, p in enumerate(self.params):
                if last is not None and p is last[0]:
                    clean, text = dict(last[1]), last[2]
                else:
                    if not isinstance(p, Mapping):
                        raise DonutsError(f"trial {i}: parameters must be a dict, got {type(p).__name__}")
                    try:
                        clean = json.loads(_dumps(dict(p)))
                    except (TypeError, ValueError) as exc:
                        raise DonutsError(
                            f"trial {i}: parameters must be JSON-serialisable ({_one_line(exc)})"
                        ) from None
                    text = _dumps(clean, sort_keys=True)
                    last = (p, clean, text)
                trials.append(Trial(i, clean, trial_seed(self.sweep_seed, i)))
                canon.append(text)
        self.trials = trials
        self._canon = canon
        try:
            self.settings = json.loads(_dumps(dict(self.settings), sort_keys=True))
        except (TypeError, ValueError) as exc:
            raise DonutsError(f"sweep settings must be JSON-serialisable ({_one_line(exc)})") from None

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
        for text in self._canon:  # _dumps(t.params, sort_keys=True) of each trial
            h.update(text.encode())
            h.update(b"\n")
        return h.hexdigest()

    def manifest(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "n_trials": len(self.trials),
            "sweep_seed": self.sweep_seed,
            "settings": self.settings,
            "trials_hash": self.trials_hash(),
            "function": function_name(self.fn),
            "store": self.store_path.name,
            "created": _now_iso(),
        }

    # -- resume logic -----------------------------------------------------------------------------
    def _prepare_store(self, resume: bool, store: ResultStore) -> dict[int, TrialResult]:
        """Check the folder against ``resume``; return the trials already finished."""
        done = store.load()
        if not resume:
            if done:
                raise DonutsError(
                    f"{self.store_path} already holds {len(done)} finished trial(s): pass --resume "
                    "to continue that sweep, or use another output folder (or delete the file)"
                )
            return {}
        if not done:
            return {}
        try:
            old = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError):
            raise DonutsError(f"cannot --resume: {self.manifest_path} is missing or unreadable") from None
        if "settings" not in old and self.settings:
            raise DonutsError(
                f"cannot --resume: {self.manifest_path} records no settings (written before they "
                "were recorded), so it cannot be checked that they match; rerun in another "
                "output folder"
            )
        self._check_settings(old.get("settings", {}))
        new_hash = self.trials_hash()
        if old.get("trials_hash") != new_hash:
            raise DonutsError(
                f"cannot --resume: the trial list differs from the one in {self.manifest_path} "
                f"({old.get('n_trials')} trials, seed {old.get('sweep_seed')}; now "
                f"{len(self.trials)} trials, seed {self.sweep_seed}); use another output folder"
            )
        return {i: r for i, r in done.items() if i < len(self.trials)}

    def _check_settings(self, old: object) -> None:
        """Refuse to resume a run made with other settings, naming each that differs."""
        old = old if isinstance(old, dict) else {}

        def shown(d: Mapping[str, Any], k: str) -> str:
            return json.dumps(d[k]) if k in d else "(not set)"

        diffs = [
            f"{k} {shown(old, k)} -> {shown(self.settings, k)}"
            for k in sorted(set(old) | set(self.settings))
            if k not in old or k not in self.settings or old[k] != self.settings[k]
        ]
        if diffs:
            raise DonutsError(
                f"cannot --resume: the finished trials in {self.store_path} were run with other "
                f"settings ({'; '.join(diffs)}, recorded in {self.manifest_path.name}): rerun "
                "with the recorded settings, or use another output folder"
            )

    @property
    def where(self) -> str:
        """The results store as the user is told about it."""
        return "a temporary folder (not kept)" if self.ephemeral else str(self.store_path)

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
                raise DonutsError(
                    "the trial function cannot be pickled for worker processes: define it at "
                    "module level, install cloudpickle, or use --workers 0"
                ) from None
            blob = cloudpickle.dumps(fn)
            return lambda t: ex.submit(_execute_pickled, blob, t.index, dict(t.params), t.seed, pass_seed)
        return lambda t: ex.submit(_execute, fn, t.index, dict(t.params), t.seed, pass_seed)

    def run(
        self,
        options: RunnerOptions | None = None,
        *,
        label: str | None = None,
        stream: TextIO | None = None,
        on_result: Callable[[TrialResult, Mapping[int, TrialResult]], None] | None = None,
    ) -> SweepRun:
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
        self.out_dir.mkdir(parents=True, exist_ok=True)
        store = ResultStore(self.store_path)
        t_start = time.monotonic()
        with SweepLock(self.out_dir, self.name, stream):
            done = self._open_store(opts, store)
            todo = [t for t in self.trials if t.index not in done]
            state = _RunState(results=dict(done))
            bar = Progress(label or self.name, len(self.trials), len(done), stream, enabled=opts.progress)
            # until the first trial ends (worker start-up, imports, JIT compiles, the trial): 10-30 s
            first = Stage(label or self.name, "starting the trials", stream=stream)
            interrupted: BaseException | None = None
            try:
                if todo:
                    if opts.progress:
                        first.start()
                    self._run_trials(todo, opts, _Sink(store, state, bar, on_result, first))
            except KeyboardInterrupt as exc:
                interrupted = exc
            finally:
                first.stop(ok=False)
                bar.close()
                store.close()
            ordered = tuple(state.results[i] for i in sorted(state.results))
            summary = self._summary(ordered, done, state, time.monotonic() - t_start)
            if opts.progress:
                print(summary.table(), file=stream, flush=True)
            if interrupted is not None:
                self._report_interrupted(len(state.results), stream)
                raise interrupted
            if not summary.missing:
                write_parquet(ordered, self.parquet_path)
        return SweepRun(ordered, summary)

    def _open_store(self, opts: RunnerOptions, store: ResultStore) -> dict[int, TrialResult]:
        """Check the folder, open the store for appending; the trials not to run again (by index)."""
        recorded = self._prepare_store(opts.resume, store)
        done = {i: r for i, r in recorded.items() if r.ok} if opts.retry_errors else recorded
        store.open(fresh=not recorded)  # a retried error keeps its old record; the new one wins
        if not recorded:
            self._write_manifest()
        return done

    def _run_trials(self, todo: list[Trial], opts: RunnerOptions, sink: _Sink) -> None:
        """Run ``todo`` on the options' executor, a window of them in flight, each result to ``sink``."""
        with open_executor(opts.workers, opts.scheduler, opts.threads) as handle:
            sink.state.backend = handle.description
            submit = self._submitter(handle)
            window = _in_flight(handle, len(todo))
            pending: dict[Future, Trial] = {}
            queue = iter(todo)
            try:
                _top_up(pending, queue, submit, window)
                while pending:
                    finished, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                    for fut in sorted(finished, key=lambda f: pending[f].index):
                        t = pending.pop(fut)
                        sink.add(t, self._collect(fut, t))
                    _top_up(pending, queue, submit, window)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise

    def _summary(
        self, ordered: tuple[TrialResult, ...], done: Mapping[int, TrialResult], state: _RunState, wall_s: float
    ) -> SweepSummary:
        """The counts and speed of this run (trials in ``done`` finished before it)."""
        walls = [r.wall_time_s for r in ordered if r.index not in done]
        errors = tuple(f"trial {r.index}: {r.error}" for r in ordered if not r.ok and r.index not in done)[:3]
        return SweepSummary(
            name=self.name,
            total=len(self.trials),
            ok=state.ok,
            error=state.err,
            skipped=len(done),
            missing=len(self.trials) - len(state.results),
            wall_s=round(wall_s, 3),
            backend=state.backend,
            store=self.where,
            mean_trial_s=round(float(np.mean(walls)), 4) if walls else None,
            first_errors=errors,
        )

    def _report_interrupted(self, n_finished: int, stream: TextIO) -> None:
        """Say where the finished trials of an interrupted run are (and how to go on)."""
        if self.ephemeral:
            print(
                f"sweep {self.name}: interrupted after {n_finished} finished trials (kept in no "
                "folder: give an output to make the run resumable)",
                file=stream,
                flush=True,
            )
        else:
            print(
                f"sweep {self.name}: interrupted; {n_finished} finished trials are saved in "
                f"{self.store_path}; rerun with --resume",
                file=stream,
                flush=True,
            )

    def _collect(self, fut: Future, t: Trial) -> TrialResult:
        """The trial's result; infrastructure failures become errors or stop the sweep."""
        try:
            return fut.result()
        except BrokenProcessPool:
            raise DonutsError(
                f"a worker process died (crash or out of memory) while trials such as {t.index} "
                f"were running; finished trials are saved in {self.where}: rerun"
                f"{'' if self.ephemeral else ' with --resume'} (--workers 0 shows the failing "
                "trial)"
            ) from None
        except Exception as exc:
            if type(exc).__name__ == "KilledWorker":
                # Dask gave up on this trial after it killed several workers: that is the trial's fault.
                return TrialResult(
                    t.index, t.seed, STATUS_ERROR, dict(t.params), None, float("nan"), "", _now_iso(), _one_line(exc)
                )
            raise DonutsError(
                f"trial {t.index} could not run on the executor ({_one_line(exc)}); finished "
                f"trials are saved in {self.where}: fix and rerun"
                f"{'' if self.ephemeral else ' with --resume'}"
            ) from None


@dataclass
class _RunState:
    """What one :meth:`Sweep.run` has gathered so far: every result by index, this run's counts."""

    results: dict[int, TrialResult]
    ok: int = 0
    err: int = 0
    backend: str = "none (nothing to run)"


@dataclass
class _Sink:
    """Where each finished trial goes: the store (at once), the run state, the bar, the callback."""

    store: ResultStore
    state: _RunState
    bar: Progress
    on_result: Callable[[TrialResult, Mapping[int, TrialResult]], None] | None
    first: Stage | None = None

    def add(self, t: Trial, r: TrialResult) -> None:
        if self.first is not None:
            self.first.stop()  # the bar takes over
        self.store.append(r)
        self.state.results[t.index] = r
        self.state.ok += r.ok
        self.state.err += not r.ok
        self.bar.update(r.ok)
        if self.on_result is not None:
            self.on_result(r, self.state.results)


def _in_flight(handle: ExecutorHandle, n_todo: int) -> int:
    """Trials in flight at once: all of them on Dask (an adaptive cluster scales on the backlog),
    two per process locally, one per thread, one in this process."""
    return {"dask": n_todo, "local": 2 * handle.slots, "threads": handle.slots}.get(handle.kind, 1)


def _top_up(
    pending: dict[Future, Trial], queue: Iterator[Trial], submit: Callable[[Trial], Future], window: int
) -> None:
    """Submit trials from ``queue`` until ``window`` are pending or the queue is empty."""
    while len(pending) < window:
        t = next(queue, None)
        if t is None:
            return
        pending[submit(t)] = t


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
    return {
        "mean": float(draws.mean()),
        "first": float(draws[0]),
        "seed_echo": seed,
        "x_squared": float(params.get("x", 0.0)) ** 2,
    }

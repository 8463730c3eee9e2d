"""Trials of a sweep: their deterministic seeds, their recorded results, and running one trial
in a worker process (exceptions become error records, never lost)."""

from __future__ import annotations

import datetime as _dt
import functools
import json
import os
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.errors import DonutsError

STATUS_OK = "ok"
STATUS_ERROR = "error"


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
        return {
            "index": self.index,
            "seed": self.seed,
            "status": self.status,
            "params": self.params,
            "result": self.result,
            "error": self.error,
        }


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


def _execute(fn: Callable[..., Any], index: int, params: dict[str, Any], seed: int, pass_seed: bool) -> TrialResult:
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


def _execute_pickled(blob: bytes, index: int, params: dict[str, Any], seed: int, pass_seed: bool) -> TrialResult:
    """:func:`_execute` for a function shipped by value with cloudpickle (lambdas, ``__main__``)."""
    return _execute(_load_callable(blob), index, params, seed, pass_seed)

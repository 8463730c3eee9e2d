"""The results store of a sweep (one appended CSV line per finished trial, Parquet at the end) and
the lock that refuses a second sweep in the same folder."""

from __future__ import annotations

import csv
import io
import json
import os
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from donuts_core.errors import DonutsError
from donuts_core.sweep.trials import TrialResult, _dumps, _now_iso, _one_line

STORE_SUFFIX = ".trials.csv"
MANIFEST_SUFFIX = ".manifest.json"
PARQUET_SUFFIX = ".results.parquet"
LOCK_NAME = ".sweep.lock"
STORE_FIELDS = ("trial", "seed", "status", "wall_time_s", "worker", "finished_at", "error", "params", "result")
FORMAT_VERSION = 1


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
        return {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "sweep": self.name,
            "start_time": _proc_start_time(os.getpid()),
            "since": _now_iso(),
        }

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
                raise DonutsError(
                    f"{self.path} is being written by another sweep; try again, or delete it if no sweep is running"
                )
            print(f"sweep: taking over an unreadable lock {self.path}", file=self.stream)
        elif host != socket.gethostname():
            raise DonutsError(
                f"another sweep ({info.get('sweep')!r}, pid {pid} on {host}) is writing to "
                f"{self.path.parent}; wait for it, or delete {self.path} if it is dead"
            )
        elif pid == os.getpid() or _pid_alive(pid, info.get("start_time")):
            raise DonutsError(
                f"another sweep ({info.get('sweep')!r}, pid {pid}) is writing to "
                f"{self.path.parent}; wait for it or use another output folder"
            )
        else:
            print(
                f"sweep: taking over the stale lock of dead pid {pid} ({info.get('sweep')!r}) in {self.path.parent}",
                file=self.stream,
            )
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

    def __enter__(self) -> SweepLock:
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
                r = TrialResult(
                    index=int(rec["trial"]),
                    seed=int(rec["seed"]),
                    status=rec["status"],
                    params=json.loads(rec["params"]),
                    result=json.loads(rec["result"]) if rec["result"] else None,
                    wall_time_s=float(rec["wall_time_s"]),
                    worker=rec["worker"],
                    finished_at=rec["finished_at"],
                    error=rec["error"],
                )
            except (TypeError, ValueError, KeyError) as exc:
                raise DonutsError(
                    f"{self.path} line {k} is corrupt ({_one_line(exc)}); remove that line and resume"
                ) from None
            out[r.index] = r
        return out

    def count(self) -> int:
        """Number of records (0 if the store is missing or holds only its header)."""
        return len(self.load())

    # -- writing --------------------------------------------------------------------------------
    def open(self, fresh: bool) -> None:
        """Open for appending; ``fresh`` starts a new file, else a torn tail is cut off first."""
        try:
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
        except OSError as exc:  # name the store, not its temporary file
            raise OSError(exc.errno, exc.strerror or str(exc), str(self.path)) from None
        self._last_sync = time.monotonic()

    def append(self, r: TrialResult) -> None:
        if self._fd is None:
            raise RuntimeError("ResultStore.append before open")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(
            [
                r.index,
                r.seed,
                r.status,
                repr(float(r.wall_time_s)),
                r.worker,
                r.finished_at,
                r.error,
                _dumps(r.params),
                "" if r.result is None else _dumps(r.result),
            ]
        )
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

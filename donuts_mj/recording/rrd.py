"""Reading, compacting and repairing ``.rrd`` recordings with rerun's own reader and CLI (no
``rr.dataframe`` in rerun 0.41: ``rerun rrd verify`` / ``rerun rrd print`` from a shell, these
functions from Python).

Analytics: rerun's CLI (not the SDK's file sink) keeps an analytics config and event files under
the user's config and data folders (``~/.config/rerun/analytics.json``,
``~/.local/share/rerun/analytics/``), enabled until someone runs ``rerun analytics disable``, its
documented switch. Every rerun command this package runs (:func:`run_rerun`) therefore runs with
``HOME`` and ``XDG_CONFIG_HOME`` / ``XDG_DATA_HOME`` / ``XDG_CACHE_HOME`` pointing at a private
folder (:func:`rerun_private_home`), in which ``rerun analytics disable`` has been run: nothing is
written into the user's home and the user's own rerun config is left as it is. Set
``DONUTS_RERUN_ANALYTICS=1`` to opt in, i.e. run rerun with the user's own environment and config.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

#: The entity of the recording's H.264 video stream.
E_VIDEO = "video"
#: Environment variable: ``1`` (or on / true / yes) lets rerun's own analytics config decide.
ANALYTICS_OPT_IN = "DONUTS_RERUN_ANALYTICS"
#: The optimisation profile of :func:`compact_rrd` (``rerun rrd optimize --profile``; the one
#: ``rerun rrd stats`` checks a file against).
COMPACT_PROFILE = "object-store"

_analytics_disabled_in: set[Path] = set()


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI that comes with rerun-sdk (beside this interpreter, else PATH)."""
    cand = Path(sys.executable).with_name("rerun")
    if cand.exists():
        return str(cand)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI (installed with rerun-sdk) was not found")
    return found


def analytics_opted_in() -> bool:
    """Whether the user opted in to rerun's analytics (``DONUTS_RERUN_ANALYTICS=1``)."""
    return os.environ.get(ANALYTICS_OPT_IN, "").strip().lower() in ("1", "on", "true", "yes")


def rerun_private_home() -> Path:
    """The folder rerun's CLI runs in as its home: ``$TMPDIR/donuts-rerun-<uid>``."""
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    return Path(tempfile.gettempdir()) / f"donuts-rerun-{uid}"


def _private_env(home: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        HOME=str(home),
        XDG_CONFIG_HOME=str(home / "config"),
        XDG_DATA_HOME=str(home / "data"),
        XDG_CACHE_HOME=str(home / "cache"),
    )
    return env


def rerun_env() -> dict[str, str]:
    """The environment for a rerun CLI process: the user's own (opted in), else one whose home is
    :func:`rerun_private_home` with rerun's analytics disabled there (``rerun analytics disable``,
    run once per process)."""
    if analytics_opted_in():
        return dict(os.environ)
    home = rerun_private_home()
    env = _private_env(home)
    if home not in _analytics_disabled_in:
        home.mkdir(mode=0o700, parents=True, exist_ok=True)
        subprocess.run(
            [rerun_executable(), "analytics", "disable"], env=env, capture_output=True, timeout=60, check=False
        )  # should it fail, the private home still keeps rerun's files out of the user's
        _analytics_disabled_in.add(home)
    return env


def run_rerun(*args: str, **kwargs: Any) -> subprocess.CompletedProcess:
    """Run the rerun CLI with ``args`` in :func:`rerun_env` (``kwargs`` go to ``subprocess.run``)."""
    return subprocess.run([rerun_executable(), *args], env=rerun_env(), **kwargs)


def rrd_chunk_count(path: str | os.PathLike) -> int:
    """Chunks of the file's (first) recording store, from its footer (a closed file only)."""
    from rerun.chunk import RrdReader

    return len(RrdReader(str(path)).store())


def compact_rrd(path: str | os.PathLike) -> dict[str, int]:
    """Compact a closed ``.rrd`` in place (``rerun rrd optimize --profile object-store``).

    The file sink writes many small chunks (one per batcher flush and entity); the optimiser merges
    them. The result is written beside ``path`` and renamed over it, so an interruption leaves the
    original. Returns the recording store's chunk count and the file's size before and after:
    ``chunks_before``, ``chunks_after``, ``bytes_before``, ``bytes_after``.
    """
    path = Path(path)
    before = {"chunks_before": rrd_chunk_count(path), "bytes_before": path.stat().st_size}
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.compacting.rrd")
    try:
        run_rerun(
            "rrd", "optimize", "--profile", COMPACT_PROFILE, str(path), "-o", str(tmp),
            check=True, capture_output=True, timeout=600,
        )  # fmt: skip
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return {**before, "chunks_after": rrd_chunk_count(path), "bytes_after": path.stat().st_size}


def repair_rrd(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Rewrite an ``.rrd`` left without a footer (a killed run) with one (``rerun rrd optimize``).

    A torn last message (the kill hit a write) is dropped. Writes ``out`` (default: ``path`` with
    the suffix ``.repaired.rrd``) and returns it.
    """
    path = Path(path)
    out = Path(out) if out is not None else path.with_suffix(".repaired.rrd")
    run_rerun("rrd", "optimize", str(path), "-o", str(out), check=True, capture_output=True)
    return out


def _rrd_chunks(path: str | os.PathLike) -> list[Any]:
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a footerless (killed) file warns that it is "legacy"
        return RrdReader(str(path)).stream().to_chunks()


def rrd_summary(path: str | os.PathLike) -> dict[str, int]:
    """Entity path -> number of rows logged on a timeline (0: static only), from rerun's reader.

    Blueprint and property entities are left out. For a killed run's file (no footer, maybe a
    torn last message) read :func:`repair_rrd`'s output instead.
    """
    rows: dict[str, int] = {}
    for c in _rrd_chunks(path):
        e = c.entity_path
        if e.startswith("/__"):
            continue
        rows[e] = rows.get(e, 0) + (0 if c.is_static else c.num_rows)
    return rows


def rrd_video_samples(path: str | os.PathLike, entity: str = E_VIDEO) -> list[tuple[int, bytes]]:
    """The video stream's samples as (sim_time in ns, H.264 Annex B bytes), in time order."""
    out: list[tuple[int, bytes]] = []
    want = "/" + entity.strip("/")
    for c in _rrd_chunks(path):
        if c.entity_path != want or c.is_static:
            continue
        rb = c.to_record_batch()
        if "VideoStream:sample" not in rb.schema.names:
            continue  # a compacted file keeps VideoStream:is_keyframe in chunks of its own
        col = rb.column("VideoStream:sample").to_pylist()
        times = rb.column("sim_time").cast("int64").to_pylist()
        for t, sample in zip(times, col, strict=True):
            if sample:
                out.append((int(t), bytes(sample[0])))
    out.sort(key=lambda x: x[0])
    return out

"""Reading and repairing ``.rrd`` recordings with rerun's own reader and CLI (no ``rr.dataframe`` in
rerun 0.41: ``rerun rrd verify`` / ``rerun rrd print`` from a shell, these functions from Python)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

#: The entity of the recording's H.264 video stream.
E_VIDEO = "video"


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI that comes with rerun-sdk (beside this interpreter, else PATH)."""
    cand = Path(sys.executable).with_name("rerun")
    if cand.exists():
        return str(cand)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI (installed with rerun-sdk) was not found")
    return found


def repair_rrd(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Rewrite an ``.rrd`` left without a footer (a killed run) with one (``rerun rrd optimize``).

    A torn last message (the kill hit a write) is dropped. Writes ``out`` (default: ``path`` with
    the suffix ``.repaired.rrd``) and returns it.
    """
    path = Path(path)
    out = Path(out) if out is not None else path.with_suffix(".repaired.rrd")
    subprocess.run([rerun_executable(), "rrd", "optimize", str(path), "-o", str(out)], check=True, capture_output=True)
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
        col = rb.column("VideoStream:sample").to_pylist()
        times = rb.column("sim_time").cast("int64").to_pylist()
        for t, sample in zip(times, col, strict=True):
            if sample:
                out.append((int(t), bytes(sample[0])))
    out.sort(key=lambda x: x[0])
    return out

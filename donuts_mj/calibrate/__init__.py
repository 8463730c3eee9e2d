"""Calibration experiments; each module defines ``run(out_dir: pathlib.Path, quick: bool) -> dict``.

``run`` writes CSV tables, a PNG figure and ``out_dir/summary.json`` (the returned dict) into
``out_dir``. Every file is written to a temporary name and renamed into place, so an interrupted
run never leaves a half-written file. Available: ``stiffness`` (ring model), ``magnet`` and
``charges`` (SEP model, :mod:`donuts_mj.magnets.law`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Iterable, Sequence

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json, atomic_write_text, atomic_write_with

NAMES = ("stiffness", "magnet", "charges")


def prepare_out_dir(out_dir: Path) -> Path:
    """Create ``out_dir`` if needed; refuse a path that exists and is not a folder."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise DonutsError(f"output path {str(out_dir)!r} exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a CSV table atomically (floats with repr precision)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([repr(float(v)) if isinstance(v, float) else v for v in row])
    return atomic_write_text(path, buf.getvalue())


def save_figure(fig: Any, path: Path, dpi: int = 120) -> Path:
    """Save a matplotlib Figure as PNG through a temporary file and a rename."""
    return atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi), suffix=".png")


def write_summary(out_dir: Path, summary: dict) -> Path:
    """Write ``out_dir/summary.json`` atomically."""
    return atomic_write_json(Path(out_dir) / "summary.json", summary)

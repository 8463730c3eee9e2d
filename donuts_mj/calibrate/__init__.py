"""Calibration experiments; each module defines ``run(out_dir: pathlib.Path, quick: bool) -> dict``.

``run`` writes CSV tables, a PNG figure and ``out_dir/summary.json`` (the returned dict) into
``out_dir``. Every file is written to a temporary name and renamed into place, so an interrupted
run never leaves a half-written file. Available: ``stiffness`` (ring model), ``magnet`` and
``charges`` (SEP model, :mod:`donuts_mj.magnets.law`), ``bench`` (the uncertain constants against
the paper's bench result; docs/calibration.md).
"""

from __future__ import annotations

from pathlib import Path

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json, save_figure, write_csv  # noqa: F401 (used by the calibrations)

#: The calibrations of ``donuts calibrate NAME``.
NAMES = ("stiffness", "magnet", "charges", "bench")


def prepare_out_dir(out_dir: Path) -> Path:
    """Create ``out_dir`` if needed; refuse a path that exists and is not a folder."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise DonutsError(f"output path {str(out_dir)!r} exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def write_summary(out_dir: Path, summary: dict) -> Path:
    """Write ``out_dir/summary.json`` atomically."""
    return atomic_write_json(Path(out_dir) / "summary.json", summary)

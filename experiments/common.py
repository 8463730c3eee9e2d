"""Shared plumbing for the experiment commands: arguments, result files, progress, figures."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from planners.fileio import atomic_write_json, atomic_write_text


def base_parser(description: str, default_out: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", type=Path, default=Path(default_out), help=f"output folder (default {default_out})")
    p.add_argument("--quick", action="store_true", help="a small, fast variant (used by the tests)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the study")
    return p


def write_csv(path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str] | None = None) -> Path:
    """Write rows (dicts) as CSV atomically; the header is the union of keys in first-seen order."""
    if fields is None:
        fields = []
        for r in rows:
            for k in r:
                if k not in fields:
                    fields.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    return atomic_write_text(path, buf.getvalue())


def write_json(path: Path, obj: Any) -> Path:
    return atomic_write_json(path, obj)


def save_figure(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically as PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=130, bbox_inches="tight")
    os.replace(tmp, path)
    return path


def progress(items: Iterable[Any], total: int, label: str) -> Iterable[Any]:
    """Yield items while printing a one-line progress counter with ETA to stderr."""
    start = time.monotonic()
    for i, item in enumerate(items, 1):
        yield item
        el = time.monotonic() - start
        eta = el / i * (total - i)
        print(f"\r{label}: {i}/{total}  {el:6.1f}s elapsed  ETA {eta:6.1f}s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)


def run_trials(fn: Callable[[dict[str, Any]], dict[str, Any]], trials: Sequence[dict[str, Any]], label: str,
               partial_path: Path | None = None) -> list[dict[str, Any]]:
    """Run independent trials in order; each result row merges the trial's parameters and outputs.

    With ``partial_path``, the rows finished so far are rewritten there after every trial, so an
    interrupted study keeps what it finished.
    """
    rows: list[dict[str, Any]] = []
    for params in progress(trials, len(trials), label):
        t0 = time.monotonic()
        out = fn(params)
        rows.append({**params, **out, "wall_time_s": round(time.monotonic() - t0, 4)})
        if partial_path is not None:
            write_csv(partial_path, rows)
    return rows


def load_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def dump(obj: Any) -> str:
    return json.dumps(obj, indent=1)

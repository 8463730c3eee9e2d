"""donuts calibrate stiffness|magnet|charges [--quick] --out DIR

Runs one calibration experiment, ``donuts_mj.calibrate.<name>.run(out_dir, quick)``, which writes
CSV tables, a PNG figure and DIR/summary.json; the summary is printed as ``key = value`` lines.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from donuts_core.errors import DonutsError

NAMES = ("stiffness", "magnet", "charges")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=NAMES, help="which calibration to run")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--quick", action="store_true", help="coarse settings, finishes in seconds")


def load(name: str):
    """Import ``donuts_mj.calibrate.<name>`` lazily; a clear DonutsError if it is not there."""
    if name not in NAMES:
        raise DonutsError(f"unknown calibration {name!r}; choose one of {', '.join(NAMES)}")
    module_name = f"donuts_mj.calibrate.{name}"
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name not in (module_name, "donuts_mj.calibrate"):
            raise  # a missing dependency inside the module is a real bug, not a missing module
        raise DonutsError(f"calibration {name!r} is not available: module {module_name} is not installed") from None
    if not callable(getattr(module, "run", None)):
        raise DonutsError(f"calibration {name!r} is not available: {module_name} has no run(out_dir, quick)")
    return module


def run(args: argparse.Namespace) -> int:
    from donuts_core.fileio import check_writable

    module = load(args.name)
    out_dir = Path(args.out)
    check_writable(out_dir, "--out", folder=True)
    summary = module.run(out_dir, bool(args.quick))
    print(f"calibrate {args.name}: wrote {out_dir}/summary.json")
    for key, value in summary.items():
        if isinstance(value, float):
            value = f"{value:.6g}"
        elif isinstance(value, list) and len(value) > 4:
            value = "[" + ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in value) + "]"
        print(f"  {key} = {value}")
    return 0

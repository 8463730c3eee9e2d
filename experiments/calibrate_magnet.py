"""python -m experiments.calibrate_magnet --out DIR [--quick]: the magnet calibration (same as `donuts calibrate magnet`)."""

from __future__ import annotations

import argparse
import sys

from experiments.common import run_main

from donuts_mj.cli import main as donuts_main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.calibrate_magnet", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    parser.add_argument("--quick", action="store_true", help="coarse settings, finishes in seconds")
    args = parser.parse_args(argv)
    return donuts_main(["calibrate", "magnet", "--out", args.out] + (["--quick"] if args.quick else []))


if __name__ == "__main__":
    sys.exit(run_main(main))

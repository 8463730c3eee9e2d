"""donuts magnetics [--mounting NAME] [--quick] [--no-table] [--resume] --out DIR

Finite-element magnetostatics of two SEPs (NGSolve, the optional extra ``magnetics``): calibrates
the rod polarisation against the 1.11 N steel pull, computes the force and torque tables over the
poses of ring-on-ring contact for every level pair, and writes DIR/sep_table_<mounting>.npz (the
table law), DIR/force_vs_gap.png and DIR/summary.json (``donuts_mj.magnetics.pipeline``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from donuts_mj.magnetics.geometry import DEFAULT_MOUNTING, MOUNTINGS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mounting",
        choices=MOUNTINGS,
        default=DEFAULT_MOUNTING,
        help=f"how the rod sits in the ring (default {DEFAULT_MOUNTING}; docs/sep_model.md 6.2)",
    )
    parser.add_argument(
        "--quick", action="store_true", help="coarse mesh, small pose grid, linear steel: a few minutes on 2 cores"
    )
    parser.add_argument(
        "--no-table", action="store_true", help="faces-aligned results and summary only, no pose table / table law"
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in DIR (keeps what it finished)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (must be empty unless --resume)")


def run(args: argparse.Namespace) -> int:
    from donuts_core.fileio import check_writable
    from donuts_mj.magnetics import pipeline

    check_writable(args.out, "--out", folder=True)  # before the FEM starts; nothing is created
    summary = pipeline.run(
        args.mounting,
        Path(args.out),
        quick=bool(args.quick),
        resume=bool(args.resume),
        table=not args.no_table,
        log=lambda s: print(s, flush=True),
    )
    print(f"magnetics: wrote {args.out}/summary.json")
    for key in (
        "mounting",
        "J_full_T",
        "steel_plate_contact_N",
        "ns_contact_N",
        "nn_contact_N",
        "noff_contact_N",
        "ns_at_2mm_N",
        "nn_at_2mm_N",
    ):
        value = summary[key]
        print(f"  {key} = {value:.6g}" if isinstance(value, float) else f"  {key} = {value}")
    return 0

"""python -m experiments.magnetics_verify [--out DIR] [--quick] [--table-run RUN]: FEM verification (issue 13 part 1).

Needs the extra ``magnetics`` (NGSolve). Writes DIR/verify.json; see donuts_mj.magnetics.verify.
With ``--table-run RUN`` (the folder of a ``donuts magnetics`` run) Newton's third law is checked
over that table's poses and every pose's mesh against the current mesh rule. The full run's
output (with the shipped table's run) is committed as docs/results/magnetics/verify.json.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json
from experiments.common import base_parser, run_main


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "magnetics_verify", runner=False, seed=None)
    p.add_argument(
        "--table-run",
        type=Path,
        default=None,
        metavar="RUN",
        help="folder of a `donuts magnetics` run: check the third law over its poses and their meshes"
        " (default: none, solve three poses for the third law instead)",
    )
    args = p.parse_args(argv)
    from donuts_mj.magnetics import fem, verify

    fem.require_ngsolve()  # a DonutsError: one line (run_main), nothing written
    poses_dir = None
    if args.table_run is not None:
        poses_dir = args.table_run / "poses"
        if not any(poses_dir.glob("*.npz")):
            raise DonutsError(f"{str(args.table_run)!r} holds no solved poses (expected {str(poses_dir)!r}/*.npz)")
    load = os.getloadavg()[0]
    t0 = time.time()
    meta = {
        "table_run": None if args.table_run is None else str(args.table_run),
        "started_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "load_at_start": round(load, 2),
    }

    def write(res: dict, complete: bool) -> bool:
        out = dict(res, **meta, complete=complete, wall_s=round(time.time() - t0, 1))
        out["load_now"] = round(os.getloadavg()[0], 2)
        out["all_passed"] = all(v["passed"] for v in res.values() if isinstance(v, dict) and "passed" in v)
        atomic_write_json(args.out / "verify.json", json.loads(json.dumps(out, default=float)))
        return out["all_passed"]

    res = verify.run_all(
        quick=args.quick,
        log=lambda s: print(s, flush=True),
        poses_dir=poses_dir,
        on_result=lambda r: write(r, complete=False),
    )
    all_passed = write(res, complete=True)
    print(f"magnetics_verify: wrote {args.out}/verify.json, all passed: {all_passed}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

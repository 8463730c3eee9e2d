"""python -m experiments.magnetics_verify [--out DIR] [--quick]: FEM verification (issue 13 part 1).

Needs the extra ``magnetics`` (NGSolve). Writes DIR/verify.json; see donuts_mj.magnetics.verify.
The full run's output is committed as docs/results/magnetics/verify.json.
"""

from __future__ import annotations

import json
import os
import sys

from donuts_core.fileio import atomic_write_json
from experiments.common import base_parser, run_main


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__.splitlines()[0], "magnetics_verify", runner=False, seed=None)
    args = p.parse_args(argv)
    from donuts_mj.magnetics import fem, verify

    fem.require_ngsolve()  # a DonutsError: one line (run_main), nothing written
    load = os.getloadavg()[0]
    res = verify.run_all(quick=args.quick, log=lambda s: print(s, flush=True))
    res["load_at_start"] = round(load, 2)
    res["all_passed"] = all(v["passed"] for v in res.values() if isinstance(v, dict) and "passed" in v)
    atomic_write_json(args.out / "verify.json", json.loads(json.dumps(res, default=float)))
    print(f"magnetics_verify: wrote {args.out}/verify.json, all passed: {res['all_passed']}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

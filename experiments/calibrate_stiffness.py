"""Virtual compression test of one DONUT (paper 3.3): k_s from the load-deflection curve.

Usage: python -m experiments.calibrate_stiffness [--out DIR] [--quick] [--profile NAME]
"""

from __future__ import annotations

import json
import sys

from donuts_core.args import profile_name
from experiments.common import base_parser, run_main


def main(argv: list[str] | None = None) -> int:
    from donuts_mj.calibrate import stiffness
    from donuts_mj.model.params import load_profile

    parser = base_parser(__doc__.splitlines()[0], "calibrate_stiffness", runner=False, seed=None)
    parser.add_argument("--profile", type=profile_name, default="nominal", help="profile name or TOML path")
    args = parser.parse_args(argv)
    summary = stiffness.run(args.out, args.quick, profile=load_profile(args.profile))
    print(json.dumps({k: summary[k] for k in ("k_s_N_per_m", "within_paper_sd", "stiffening_ratio")}))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

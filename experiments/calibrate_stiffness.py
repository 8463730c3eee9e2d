"""Virtual compression test of one DONUT (paper 3.3): k_s from the load-deflection curve.

Usage: python -m experiments.calibrate_stiffness --out DIR [--quick] [--profile NAME]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from donuts_mj.calibrate import stiffness
from donuts_mj.model.params import load_profile


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--quick", action="store_true", help="5 load increments, no re-calibration (< 5 s)")
    parser.add_argument("--profile", default="nominal", help="profile name or TOML path")
    args = parser.parse_args(argv)
    summary = stiffness.run(args.out, args.quick, profile=load_profile(args.profile))
    print(json.dumps({k: summary[k] for k in ("k_s_N_per_m", "within_paper_sd", "stiffening_ratio")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

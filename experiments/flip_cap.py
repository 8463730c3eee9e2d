"""The rotation-translation with its last flip stopped part-way: would a flip held back help?

    python -m experiments.flip_cap [--profile bench] [--trials 6] [--seed 1000] [--out DIR] [--quick] [--resume]

Step 3 of the paper's rotation-translation (3.2) flips the mover's bonded SEP from N to S with five
charges, against the pivot's S pole. A flip that the partner's field held back (the knee of
docs/sep_model.md 6.6) would leave it part-way; this study runs the move with that last switch
stopped after 1, 2 or all 5 charges (``TrialParams.last_charges``; levels -0.20, -0.68, -0.98 by
the charge response of docs/sep_model.md 3) at two table frictions, ``--trials`` trials each on the
seeds ``seed + k`` (every cell the same seeds), pivot fixed, manufacturing spread on.

Writes OUT/flip_cap.json (every trial) and OUT/flip_cap.md (outcome counts, mean orbit and turn per
cell); the trials go through the sweep runner (``--resume`` continues). ``--quick``: 1 and 5
charges at table friction 0.15, 2 trials each. The energy budget that explains the outcome is
``experiments.roll_energy`` (docs/calibration.md 3.1).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from experiments.common import (
    bench_study_parser,
    format_counts,
    parse_study_args,
    run_main,
    run_primitive_study,
    trial_grid,
)

CHARGES = (1, 2, 5)
TABLE_FRICTIONS = (0.15, 0.4)


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    cells = []
    for n in sorted({int(r["last_charges"]) for r in rows}):
        for mu in sorted({float(r["mu_table"]) for r in rows}):
            sel = [r for r in rows if int(r["last_charges"]) == n and float(r["mu_table"]) == mu]
            cells.append(
                {
                    "last_charges": n,
                    "mu_table": mu,
                    "trials": len(sel),
                    "counts": dict(Counter(str(r["outcome"]) for r in sel)),
                    "mean_orbit_deg": float(np.mean([float(r["orbit_deg"]) for r in sel])),
                    "mean_turn_deg": float(np.mean([float(r["turn_deg"]) for r in sel])),
                }
            )
    return cells


def report(profile: str, cells: list[dict[str, Any]]) -> str:
    lines = [
        f"# Rotation-translation with its last flip stopped part-way (profile `{profile}`)",
        "",
        "| charges of the last flip | table mu | trials | outcomes | mean orbit (deg) | mean turn (deg) |",
        "|---|---|---|---|---|---|",
    ]
    for c in cells:
        counts = format_counts(c["counts"])
        lines.append(
            f"| {c['last_charges']} | {c['mu_table']:g} | {c['trials']} | {counts} | "
            f"{c['mean_orbit_deg']:.1f} | {c['mean_turn_deg']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    what = "rotation-translation with its last flip stopped part-way"
    parser = bench_study_parser(what, "flip_cap", seed=1000, trials=6, trials_help="trials per cell")
    args = parse_study_args(parser, argv)
    charges, frictions, trials = ((1, 5), (0.15,), 2) if args.quick else (CHARGES, TABLE_FRICTIONS, args.trials)
    plist = trial_grid(args.profile, args.seed, trials, {"last_charges": charges, "mu_table": frictions})
    run_primitive_study(args, "flip_cap", plist, summarise, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

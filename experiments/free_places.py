"""The rotation-translation with the places the paper leaves free ("X") in every state.

    python -m experiments.free_places [--profile bench] [--trials 3] [--seed 5000] [--out DIR] [--quick] [--resume]

The paper's rotation-translation (3.2) is [X-N-S-X; X-S-S-X] -> [X-N-N-X; X-S-S-X] ->
[X-S-N-X; X-S-S-X], "where X corresponds to any state". The primitives start the X places off. This
study tries all 3^4 = 81 states of the four free places (mover places 1 and 4 = SEPs 7 and 4,
pivot places 1 and 4 = SEPs 11 and 2; ``TrialParams.free_places``), each with ``--trials``
trials on the seeds ``seed + k`` (every cell the same seeds), at four table frictions, pivot
fixed, manufacturing spread on. Two of the free places sit next to the bond: pivot SEP 11 and
mover SEP 7 face each other 6.2 mm away on the trailing side, and mover SEP 6 passes pivot SEP 11
when the mover spins in place.

Writes OUT/free_places.json (every trial, and the counts per friction and per state of each free
place) and OUT/free_places.md (the tables); the trials go through the sweep runner (``--resume``
continues). ``--quick``: two states at table friction 0.2, one trial each.
"""

from __future__ import annotations

import itertools
from collections import Counter
from typing import Any

from experiments.common import (
    bench_study_parser,
    format_counts,
    parse_study_args,
    run_main,
    run_primitive_study,
    trial_grid,
)

TABLE_FRICTIONS = (0.06, 0.1, 0.2, 0.4)
STATES = tuple("".join(s) for s in itertools.product("ONS", repeat=4))
#: the free places in the order of ``TrialParams.free_places`` (reading roll)
PLACE_NAMES = ("mover place 1 (SEP 7)", "mover place 4 (SEP 4)", "pivot place 1 (SEP 11)", "pivot place 4 (SEP 2)")


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per table friction: the outcome counts over every state, and split by each free place's state."""
    cells = []
    for mu in sorted({float(r["mu_table"]) for r in rows}):
        sel = [r for r in rows if float(r["mu_table"]) == mu]
        by_place = {
            name: {ch: dict(Counter(str(r["outcome"]) for r in sel if str(r["free_places"])[i] == ch)) for ch in "ONS"}
            for i, name in enumerate(PLACE_NAMES)
        }
        cells.append(
            {
                "mu_table": mu,
                "states": len({str(r["free_places"]) for r in sel}),
                "trials": len(sel),
                "counts": dict(Counter(str(r["outcome"]) for r in sel)),
                "successes": sorted({str(r["free_places"]) for r in sel if r["outcome"] == "success"}),
                "by_place": by_place,
            }
        )
    return cells


def report(profile: str, cells: list[dict[str, Any]]) -> str:
    lines = [
        f"# Rotation-translation with the free places (X) in every state (profile `{profile}`)",
        "",
        "| table mu | states | trials | outcomes | states with a success |",
        "|---|---|---|---|---|",
    ]
    for c in cells:
        ok = ", ".join(c["successes"]) or "none"
        lines.append(f"| {c['mu_table']:g} | {c['states']} | {c['trials']} | {format_counts(c['counts'])} | {ok} |")
    for c in cells:
        lines += [
            "",
            f"## Table mu {c['mu_table']:g}: outcomes by the state of each free place",
            "",
            "| free place | off | N | S |",
            "|---|---|---|---|",
        ]
        for name, split in c["by_place"].items():
            lines.append(f"| {name} | " + " | ".join(format_counts(split[ch]) for ch in "ONS") + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    what = "rotation-translation with the paper's free places in every state"
    parser = bench_study_parser(what, "free_places", seed=5000, trials=3, trials_help="trials per state and friction")
    args = parse_study_args(parser, argv)
    states, frictions, trials = (("OOOO", "OOSO"), (0.2,), 1) if args.quick else (STATES, TABLE_FRICTIONS, args.trials)
    plist = trial_grid(args.profile, args.seed, trials, {"mu_table": frictions, "free_places": states})
    run_primitive_study(args, "free_places", plist, summarise, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

"""The paper's findings held out of the bench calibration, evaluated at the calibrated profile.

Usage: python -m experiments.bench_validation [--profile bench] [--trials 50] [--seed 0]
       [--plausible DIR/calibration.json] --out DIR [--quick] [--workers N] [--resume]

Run only after the calibration (``donuts calibrate bench``) is committed: nothing here feeds back
into the fit. For each finding of ``donuts_mj.calibrate.bench.VALIDATION`` (on-axis rotation works,
the gear-like move fails at nominal weight by spinning, works under a compressive load, works at
half weight) ``--trials`` trials at ``--profile`` on the validation seeds (``--seed`` + 2000, used
by neither the search nor the confirmation) and a verdict: the success rate's 95 % Wilson interval
above 1/2 = works, below = fails, else undecided. With ``--plausible`` also at every plausible
candidate of that calibration (the nominal profile with the candidate's values), so that the
verdict's dependence on the constants the bench does not pin down is visible.
``DIR/validation.md`` and ``DIR/validation.json``; one resumable sweep per finding under
``DIR/runs``.
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments.common import base_parser, run_main, write_json


def _table(blocks: list[tuple[str, list[dict]]]) -> str:
    lines = ["| profile | finding | paper | success | 95 % CI | outcomes | verdict |", "|---|---|---|---|---|---|---|"]
    for label, rows in blocks:
        for r in rows:
            lo, hi = r["ci95"]
            outcomes = ", ".join(f"{k} {v}" for k, v in r["counts"].items() if v)
            lines.append(
                f"| {label} | {r['finding']} | {'works' if r['paper_works'] else 'fails'} | "
                f"{r['successes']}/{r['trials']} | {lo:.0%}-{hi:.0%} | {outcomes} | {r['verdict']} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from donuts_core.args import positive_int, profile_name
    from donuts_core.errors import DonutsError
    from donuts_core.fileio import atomic_write_text
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.calibrate.bench import validate
    from donuts_mj.model.params import load_profile

    p = base_parser(__doc__.splitlines()[0], "bench_validation")
    p.add_argument("--profile", type=profile_name, default="bench", help="profile name or .toml file")
    p.add_argument("--trials", type=positive_int, default=50, help="trials per finding (--quick: 2)")
    p.add_argument(
        "--plausible",
        type=Path,
        default=None,
        metavar="CALIBRATION.json",
        help="also evaluate every plausible candidate of this calibration (default: none)",
    )
    args = p.parse_args(argv)
    trials = 2 if args.quick else args.trials
    load_profile(args.profile)  # an unknown or invalid profile: one line, before any trial
    candidates: list[dict] = []
    if args.plausible is not None:
        try:
            doc = json.loads(args.plausible.read_text(encoding="utf-8"))
            candidates = [e["values"] for e in doc["plausible"]]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DonutsError(f"--plausible {args.plausible}: not a calibration.json ({exc})") from None
    out = Path(args.out)
    options = RunnerOptions.from_args(args)
    blocks = [(str(args.profile), validate(args.profile, out / "runs" / "chosen", trials, args.seed, options))]
    for i, values in enumerate(candidates[:2] if args.quick else candidates):
        blocks.append(
            (
                f"plausible {i}",
                validate("nominal", out / "runs" / f"plausible{i}", trials, args.seed, options, overrides=values),
            )
        )
    write_json(
        out / "validation.json",
        {
            "profile": str(args.profile),
            "trials": trials,
            "seed": args.seed,
            "blocks": [{"profile": label, "findings": rows} for label, rows in blocks],
        },
    )
    atomic_write_text(out / "validation.md", _table(blocks))
    print(_table(blocks), end="")
    print(f"wrote {out / 'validation.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

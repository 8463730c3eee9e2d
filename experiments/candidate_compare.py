"""Does a structural candidate change the outcomes? Two joint-check runs, trial by trial.

    python -m experiments.candidate_compare --ref DIR --other DIR [--stage bench_joint_screen]
        --out DIR

``--ref`` and ``--other`` are output folders of ``python -m experiments.bench_joint`` run on the
same points and seeds (say ``--candidate shared`` and ``--candidate free``: the planar module and
the free one on the same table). The trials of one stage (its runner store,
``DIR/STAGE.trials.csv``, so that a run still under way or stopped early can be compared on what
it finished) are paired by (point, condition, seed): the same point, the same manufacturing
spread and the same start. Per condition: the successes of each, the exact McNemar test of the
discordant pairs (``experiments.feet_equivalence.mcnemar_exact``), how many pairs keep their
outcome class, and each run's largest tilt (median and largest of the trials' ``max_tilt_deg``).

Writes OUT/candidate_compare.json and OUT/candidate_compare.md. Reads only; no trial is run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from donuts_core.errors import DonutsError
from experiments.bench_joint import median_and_largest_tilt
from experiments.common import base_parser, load_rows, run_main, write_json
from experiments.feet_equivalence import mcnemar_exact

Key = tuple[str, str, int]


def stage_trials(folder: Path, stage: str) -> dict[Key, dict[str, Any]]:
    """The finished trials of ``stage`` in ``folder`` by (point, condition, seed): params | result."""
    path = folder / f"{stage}.trials.csv"
    if not path.is_file():
        raise DonutsError(f"no runner store {path} (a bench_joint output folder and its --stage)")
    out: dict[Key, dict[str, Any]] = {}
    for row in load_rows(path):
        if row.get("status") != "ok":
            continue
        params, result = json.loads(row["params"]), json.loads(row["result"])
        out[(str(params["point"]), str(params["finding"]), int(params["mc_seed"]))] = params | result
    return out


def compare(ref: dict[Key, dict[str, Any]], other: dict[Key, dict[str, Any]]) -> dict[str, Any]:
    """Per condition, over the trials both runs finished: successes, McNemar, classes kept, tilt."""
    keys = sorted(set(ref) & set(other))
    if not keys:
        raise DonutsError("the two runs share no trial (same points, conditions and seeds are needed)")
    out: dict[str, Any] = {}
    for cond in sorted({k[1] for k in keys}):
        ks = [k for k in keys if k[1] == cond]
        a = [ref[k]["outcome"] == "success" for k in ks]
        b = [other[k]["outcome"] == "success" for k in ks]
        out[cond] = {
            "ref_successes": sum(a),
            "other_successes": sum(b),
            "mcnemar": mcnemar_exact(a, b),
            "same_class": sum(ref[k]["outcome"] == other[k]["outcome"] for k in ks),
            "ref_tilt_deg": median_and_largest_tilt([ref[k] for k in ks]),
            "other_tilt_deg": median_and_largest_tilt([other[k] for k in ks]),
        }
    return out


def markdown(doc: dict[str, Any]) -> str:
    lines = [
        f"# Candidate against reference, trial by trial (`{doc['other']}` against `{doc['ref']}`, stage "
        f"`{doc['stage']}`)",
        "",
        "Paired by point, condition and seed; exact McNemar on success ('differs' at p < 0.05).",
        "",
        "| condition | pairs | successes (ref) | successes (other) | ref only / other only | McNemar p | differs "
        "| same class | tilt deg (ref): median / max | tilt deg (other) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cond, r in doc["conditions"].items():
        m = r["mcnemar"]
        differs = "**yes**" if m["p_value"] < 0.05 else "no"
        tilt = ["-" if t is None else f"{t[0]:g} / {t[1]:g}" for t in (r["ref_tilt_deg"], r["other_tilt_deg"])]
        lines.append(
            f"| {cond} | {m['pairs']} | {r['ref_successes']} | {r['other_successes']} | "
            f"{m['ref_only']} / {m['other_only']} | {m['p_value']:.3g} | {differs} | "
            f"{r['same_class']}/{m['pairs']} | {tilt[0]} | {tilt[1]} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = base_parser(__doc__.splitlines()[0], "candidate_compare", runner=False, seed=None)
    parser.add_argument("--ref", type=Path, required=True, metavar="DIR", help="the reference bench_joint folder")
    parser.add_argument("--other", type=Path, required=True, metavar="DIR", help="the candidate's bench_joint folder")
    parser.add_argument("--stage", default="bench_joint_screen", help="the runner store compared (default the screen)")
    args = parser.parse_args(argv)
    ref, other = stage_trials(args.ref, args.stage), stage_trials(args.other, args.stage)
    doc = {
        "ref": str(args.ref),
        "other": str(args.other),
        "stage": args.stage,
        "conditions": compare(ref, other),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "candidate_compare.json", doc)
    text = markdown(doc)
    (args.out / "candidate_compare.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

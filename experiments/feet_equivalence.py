"""Outcome equivalence of fewer table feet (issue 17 part 2): each primitive condition run with 12, 6 and 3 feet
on the same seeds, every feet count compared with 12 by a paired exact McNemar test.

Usage: python -m experiments.feet_equivalence --out DIR [--feet 12 6 3] [--only NAME ...] [--trials 50]
       [--seed 1] [--set NAME=VALUE ...] [--workers N] [--resume] [--quick] [--compare-only]

For every feet count N (``geometry.feet``, the support of one module: a foot under every 12/N-th
rigid zone) the conditions of ``experiments.primitive_targets`` (default: :data:`DEFAULT_CONDITIONS`)
run into ``DIR/feetN`` (``NAME.json`` per condition with every trial, ``targets.md``; the resumable
store in ``DIR/feetN/runs``), by ``primitive_targets.run_conditions``. The trials of one condition
have the same seeds for every feet count (same sweep seed and index), so trial k with N feet is
the same draw of the manufacturing spread and start angle as trial k with 12 feet: the comparison
is paired. Per condition and feet count N, against 12:

* success with 12 vs with N on the same seed: b = trials that succeed with 12 only, c = with N
  only; the exact McNemar test is the two-sided binomial test of b in b + c at 1/2
  (``scipy.stats.binomtest``; p = 1 when b + c = 0);
* the outcome classes (success, spun, slid, detached, other) of each count, and the number of
  trials whose class is the same as with 12.

``DIR/equivalence.md`` and ``DIR/equivalence.json`` hold the tables. ``--compare-only`` runs no
trial: it reads the ``DIR/feetN`` folders already there. ``--quick``: the rotation condition,
2 trials, 12 and 6 feet (the tests use it). A non-significant McNemar test (p >= 0.05) means that
the 50 paired trials show no difference in success, not that there is none: the smallest
difference it can detect depends on the discordant pairs (reported).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.common import base_parser, run_main, write_json

DEFAULT_CONDITIONS = (
    "rotation",
    "rotation_cluster",
    "rotation_translation",
    "rotation_translation_load0.3_mu0.1",
    "gear_load0.8_sync_repel",
    "gear_tuned",
    "gear_tuned_cluster",
)
DEFAULT_FEET = (12, 6, 3)
REFERENCE_FEET = 12
ALPHA = 0.05


def mcnemar_exact(ref_success: Sequence[bool], other_success: Sequence[bool]) -> dict[str, Any]:
    """Paired exact McNemar test of two success sequences over the same trials.

    Returns both-success, b (reference only), c (other only), both-failed, and the two-sided p value of
    b in b + c at 1/2 (``scipy.stats.binomtest``; 1.0 without discordant pairs).
    """
    from scipy.stats import binomtest

    if len(ref_success) != len(other_success):
        raise ValueError("mcnemar_exact: the two sequences must pair the same trials")
    pairs = list(zip(map(bool, ref_success), map(bool, other_success), strict=False))
    b = sum(1 for r, o in pairs if r and not o)
    c = sum(1 for r, o in pairs if o and not r)
    p = float(binomtest(b, b + c, 0.5).pvalue) if b + c else 1.0
    return {
        "pairs": len(pairs),
        "both_success": sum(1 for r, o in pairs if r and o),
        "ref_only": b,
        "other_only": c,
        "both_failed": sum(1 for r, o in pairs if not r and not o),
        "p_value": p,
    }


def _load(folder: Path, condition: str) -> dict[str, Any]:
    from donuts_core.errors import DonutsError

    path = folder / f"{condition}.json"
    if not path.is_file():
        raise DonutsError(
            f"{path} is missing: run the study without --compare-only (or choose --only/--feet that were run)"
        )
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        doc["trials"] = list(doc["trials"])
    except (ValueError, KeyError, TypeError) as exc:
        raise DonutsError(f"{path} is not a primitive_targets condition file ({exc})") from None
    return doc


def compare_condition(condition: str, ref: Mapping[str, Any], other: Mapping[str, Any], feet: int) -> dict[str, Any]:
    """One condition, ``feet`` feet against the reference: paired by trial index, the seeds checked equal."""
    from donuts_core.errors import DonutsError
    from donuts_mj.primitives.outcome import OUTCOMES

    a = {int(r["trial"]): r for r in ref["trials"]}
    b = {int(r["trial"]): r for r in other["trials"]}
    common = sorted(set(a) & set(b))
    for k in common:
        if a[k].get("seed") != b[k].get("seed"):
            raise DonutsError(
                f"{condition}: trial {k} has seed {a[k].get('seed')} with {REFERENCE_FEET} feet and "
                f"{b[k].get('seed')} with {feet}: not the same draws, the comparison is not paired"
            )
    ok = [k for k in common if not a[k].get("error") and not b[k].get("error")]
    test = mcnemar_exact([a[k].get("outcome") == "success" for k in ok], [b[k].get("outcome") == "success" for k in ok])

    def counts(rows: Mapping[int, Mapping[str, Any]]) -> dict[str, int]:
        out = {c: 0 for c in OUTCOMES}
        for k in ok:
            cls = rows[k].get("outcome")
            out[cls if cls in out else "other"] += 1
        return out

    cross = {
        f"{x}->{y}": sum(1 for k in ok if a[k].get("outcome") == x and b[k].get("outcome") == y)
        for x in OUTCOMES
        for y in OUTCOMES
    }
    return {
        "condition": condition,
        "feet": feet,
        "reference_feet": REFERENCE_FEET,
        "unpaired": len(set(a) ^ set(b)),
        "errors": len(common) - len(ok),
        "success_ref": test["both_success"] + test["ref_only"],
        "success_other": test["both_success"] + test["other_only"],
        **test,
        "different": test["p_value"] < ALPHA,
        "counts_ref": counts(a),
        "counts_other": counts(b),
        "same_class": sum(1 for k in ok if a[k].get("outcome") == b[k].get("outcome")),
        "classes_ref_to_other": {k: v for k, v in cross.items() if v},
    }


def compare(out: Path, conditions: Sequence[str], feet: Sequence[int]) -> dict[str, Any]:
    """Read ``out/feetN/NAME.json`` of every condition and feet count; compare each count with 12."""
    docs = {n: {c: _load(out / f"feet{n}", c) for c in conditions} for n in feet}
    rows = [
        compare_condition(c, docs[REFERENCE_FEET][c], docs[n][c], n)
        for c in conditions
        for n in feet
        if n != REFERENCE_FEET
    ]
    verdict = {}
    for n in feet:
        if n == REFERENCE_FEET:
            continue
        mine = [r for r in rows if r["feet"] == n]
        verdict[str(n)] = {
            "different_conditions": [r["condition"] for r in mine if r["different"]],
            "min_p_value": min(r["p_value"] for r in mine),
        }
    commands = {str(n): {c: docs[n][c].get("command", "") for c in conditions} for n in feet}
    return {
        "reference_feet": REFERENCE_FEET,
        "feet": list(feet),
        "conditions": list(conditions),
        "alpha": ALPHA,
        "test": "exact McNemar (two-sided binomial test of the discordant pairs, scipy.stats.binomtest)",
        "rows": rows,
        "verdict": verdict,
        "commands": commands,
    }


def markdown(result: Mapping[str, Any]) -> str:
    """``equivalence.md``: the paired table and the outcome classes."""
    from donuts_mj.primitives.outcome import OUTCOMES

    ref = result["reference_feet"]
    lines = [
        f"# Outcome equivalence of fewer table feet (against {ref} feet, same seeds)",
        "",
        (
            f"Test: {result['test']}; 'differs' at p < {result['alpha']}. b = trials that succeed with {ref} feet "
            "only, c = with the fewer feet only."
        ),
        "",
        (
            f"| condition | feet | success ({ref} feet) | success (N feet) | both / b / c / neither | McNemar p | "
            f"differs | same class (of paired) |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lines.append(
            f"| {r['condition']} | {r['feet']} | {r['success_ref']}/{r['pairs']} | "
            f"{r['success_other']}/{r['pairs']} | {r['both_success']} / {r['ref_only']} / {r['other_only']} / "
            f"{r['both_failed']} | {r['p_value']:.3g} | {'**yes**' if r['different'] else 'no'} | "
            f"{r['same_class']}/{r['pairs']} |"
        )
    lines += [
        "",
        "Outcome classes (" + ", ".join(OUTCOMES) + "):",
        "",
        "| condition | " + " | ".join(f"{n} feet" for n in result["feet"]) + " |",
        "|---|" + "---|" * len(result["feet"]),
    ]
    by = {(r["condition"], r["feet"]): r for r in result["rows"]}
    for c in result["conditions"]:
        cells = []
        for n in result["feet"]:
            row = by.get((c, n)) or next(r for r in result["rows"] if r["condition"] == c)
            cnt = row["counts_other"] if n != ref else row["counts_ref"]
            cells.append(" / ".join(str(cnt[k]) for k in OUTCOMES))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Verdict:", ""]
    for n, v in result["verdict"].items():
        diff = ", ".join(v["different_conditions"]) or "none"
        lines.append(f"* {n} feet: differs from {ref} feet in {diff} (smallest p {v['min_p_value']:.3g})")
    lines += ["", "Commands (per feet count, per condition):", ""]
    for n, cmds in result["commands"].items():
        for c, cmd in cmds.items():
            lines.append(f"* {n} feet, {c}: `{cmd}`")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from donuts_core.args import positive_int
    from donuts_core.errors import DonutsError
    from donuts_core.fileio import atomic_write_text
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.cli.common import parse_sets
    from donuts_mj.model.params import FEET_CHOICES
    from experiments.primitive_targets import check_conditions, run_conditions

    p = base_parser(__doc__.splitlines()[0], "feet_equivalence")
    p.add_argument(
        "--feet",
        type=int,
        nargs="+",
        default=list(DEFAULT_FEET),
        help=f"feet counts (default {' '.join(map(str, DEFAULT_FEET))}; {REFERENCE_FEET} is the reference)",
    )
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="NAME",
        help="conditions of experiments.primitive_targets (default: "
        f"{' '.join(DEFAULT_CONDITIONS)}; --quick: rotation)",
    )
    p.add_argument(
        "--trials", type=positive_int, default=50, help="trials per condition and feet count (default 50; --quick: 2)"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="profile override of every condition (repeatable; default none), e.g. sep.law=table",
    )
    p.add_argument("--compare-only", action="store_true", help="run nothing: compare the DIR/feetN folders there")
    p.set_defaults(seed=1)
    args = p.parse_args(argv)
    feet = [REFERENCE_FEET, 6] if args.quick else list(dict.fromkeys(args.feet))
    conditions = ["rotation"] if args.quick else list(args.only or DEFAULT_CONDITIONS)
    trials = 2 if args.quick else args.trials
    check_conditions(conditions)
    bad = [n for n in feet if n not in FEET_CHOICES]
    if bad:
        raise DonutsError(f"--feet {bad}: each must be one of {FEET_CHOICES}")
    if REFERENCE_FEET not in feet or len(feet) < 2:
        raise DonutsError(f"--feet must include the reference {REFERENCE_FEET} and at least one other count")
    extra = parse_sets(args.set)
    if "geometry.feet" in extra:
        raise DonutsError("give the feet counts with --feet, not --set geometry.feet")
    if not args.compare_only:
        options = RunnerOptions.from_args(args)
        for n in feet:
            print(f"== {n} feet", flush=True)
            run_conditions(
                args.out / f"feet{n}", conditions, trials, args.seed, {"geometry.feet": str(n), **extra}, options
            )
    result = compare(args.out, conditions, feet)
    write_json(args.out / "equivalence.json", result)
    atomic_write_text(args.out / "equivalence.md", markdown(result))
    for n, v in result["verdict"].items():
        print(
            f"{n} feet vs {REFERENCE_FEET}: differs in {v['different_conditions'] or 'none'} "
            f"(smallest McNemar p {v['min_p_value']:.3g})"
        )
    print(f"wrote {args.out / 'equivalence.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

"""The >= 50-trial targets of the three motion primitives (paper 3.2), in one command.

Usage: python -m experiments.primitive_targets [--trials 50] [--seed 1] [--only NAME ...]
       [--set NAME=VALUE ...] --out DIR [--quick] [--workers N] [--resume]

Each condition is one ``donuts primitive`` Monte Carlo run (manufacturing spread on, reading A);
its summary and every trial go to ``DIR/NAME.json``, and ``DIR/targets.md`` tabulates success with
the 95 % Wilson interval, the outcome classes and the mean rest orbit / pivot turn. The conditions
are the paper's findings (section 3.2) and the mechanism checks of docs/primitives.md section 2;
the target column states what the paper reports. ``--quick`` runs three conditions with two
trials each (the tests use it).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from donuts_core.args import positive_int
from experiments.common import (
    base_parser,
    raise_if_errors,
    run_main,
    study_settings,
    write_json,
)


@dataclass(frozen=True)
class Condition:
    """One row of the targets table: a primitive run under stated conditions."""

    name: str
    target: str  # what the paper reports, or what the row checks
    primitive: str
    options: dict[str, Any] = field(default_factory=dict)  # trial_params keywords

    def command(self, trials: int, seed: int, extra: dict[str, Any] | None = None) -> str:
        """The equivalent ``donuts primitive`` command line (``extra``: overrides of every condition)."""
        flags = {
            "variant": "--variant",
            "profile": "--profile",
            "load_N": "--load",
            "mass_scale": "--mass-scale",
            "hold": "--hold",
        }
        # the profile always: the command line's default (bench) is not the library's (nominal)
        options = {"profile": "nominal", **self.options}
        parts = [f"donuts primitive {self.primitive}"]
        for key, flag in flags.items():
            if key in options:
                parts.append(f"{flag} {options[key]}")
        for k, v in {**(extra or {}), **self.options.get("overrides", {})}.items():
            parts.append(f"--set {k}={v}")
        parts.append(f"--trials {trials} --seed {seed}")
        return " ".join(parts)


CONDITIONS: tuple[Condition, ...] = (
    Condition("rotation", "paper: works (4-step sequence)", "rotation"),
    Condition(
        "rotation_aligned_start",
        "the arrays read aligned at the start (docs/primitives.md 0.2)",
        "rotation",
        {"variant": "aligned-start"},
    ),
    Condition("rotation_cluster", "pivot held by 3 free modules", "rotation", {"hold": "cluster"}),
    Condition("rotation_translation", "paper: 48/50 = 96 %", "rotation-translation"),
    Condition(
        "rotation_translation_cluster", "pivot held by 3 free modules", "rotation-translation", {"hold": "cluster"}
    ),
    Condition(
        "rotation_translation_mu0.1",
        "mechanism check: slippery table",
        "rotation-translation",
        {"overrides": {"friction.table": 0.1}},
    ),
    Condition(
        "rotation_translation_load0.3_mu0.1",
        "mechanism check: contact kept compressed",
        "rotation-translation",
        {"overrides": {"friction.table": 0.1}, "load_N": 0.3},
    ),
    Condition("gear_nominal", "paper: fails, spins in place", "gear"),
    Condition(
        "gear_load0.3_sync",
        "paper: works under a compressive load (none stated)",
        "gear",
        {"variant": "sync", "load_N": 0.3},
    ),
    Condition(
        "gear_load0.5_sync_repel",
        "compressive load, repelling old bond",
        "gear",
        {"variant": "sync-repel", "load_N": 0.5},
    ),
    Condition(
        "gear_load0.8_sync_repel",
        "compressive load, repelling old bond",
        "gear",
        {"variant": "sync-repel", "load_N": 0.8},
    ),
    Condition("gear_half_mass", "paper: works at about half weight", "gear", {"mass_scale": 0.5}),
    Condition(
        "gear_half_mass_sync", "half weight, synchronised switching", "gear", {"variant": "sync", "mass_scale": 0.5}
    ),
    Condition(
        "gear_sync_cluster",
        "synchronised, pivot held by 3 free modules",
        "gear",
        {"variant": "sync", "hold": "cluster"},
    ),
    Condition("gear_tuned", "profile gear-tuned, pivot welded", "gear", {"profile": "gear-tuned"}),
    Condition(
        "gear_tuned_back",
        "gear-tuned, back half of the pivot welded",
        "gear",
        {"profile": "gear-tuned", "hold": "back"},
    ),
    Condition(
        "gear_tuned_cluster",
        "gear-tuned, pivot held by 3 free modules",
        "gear",
        {"profile": "gear-tuned", "hold": "cluster"},
    ),
    Condition("gear_tuned_free", "gear-tuned, pivot free", "gear", {"profile": "gear-tuned", "hold": "free"}),
)
QUICK = ("rotation", "rotation_translation", "gear_nominal")


def _row(
    cond: Condition, summary: dict[str, Any], rows: list[dict[str, Any]], trials: int, seed: int, extra: dict[str, Any]
) -> str:
    lo, hi = summary["ci95"]
    counts = ", ".join(f"{k} {v}" for k, v in summary["counts"].items() if v and k != "success") or "-"
    turn = [float(r.get("pivot_turn_deg", 0.0)) for r in rows if "pivot_turn_deg" in r]
    pivot = sum(turn) / len(turn) if turn else float("nan")
    return (
        f"| {cond.name} | {cond.target} | `{cond.command(trials, seed, extra)}` | "
        f"**{summary['successes']}/{summary['trials']}** | {lo:.0%}-{hi:.0%} | {counts} | "
        f"{summary.get('mean_orbit_deg', float('nan')):.1f} / {pivot:.1f} |"
    )


def condition_params(chosen: Sequence[str], extra: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each chosen condition's trial parameters with ``extra`` overrides, every profile checked
    (one DonutsError line) before anything is written."""
    from donuts_mj.primitives.trial import trial_params, trial_profile

    out = {}
    for cond in CONDITIONS:
        if cond.name in chosen:
            kwargs = dict(cond.options)
            kwargs["overrides"] = {**extra, **kwargs.get("overrides", {})}
            out[cond.name] = trial_params(cond.primitive, **kwargs)
            trial_profile(out[cond.name], None)
    return out


def run_conditions(
    out: Path,
    chosen: Sequence[str],
    trials: int,
    seed: int,
    extra: dict[str, Any],
    options: Any,
    settings: dict[str, Any] | None = None,
) -> list[str]:
    """Run the ``chosen`` conditions (in :data:`CONDITIONS` order) with ``extra`` profile overrides
    on every one: ``out/NAME.json`` per condition (summary and every trial; the resumable store in
    ``out/runs``, ``settings`` in its manifests), ``out/targets.md``; returns the table's rows.
    Trials that raised are counted as errors and end the study with exit status 1 after writing."""
    from donuts_core.fileio import atomic_write_text
    from donuts_mj.primitives.montecarlo import monte_carlo

    params = condition_params(chosen, extra)
    out.mkdir(parents=True, exist_ok=True)
    errors, first = 0, ""
    lines = [
        (
            "| condition | target / what it checks | command | success | 95 % CI | other outcomes | "
            "mean rest orbit / pivot turn (deg) |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for cond in CONDITIONS:
        if cond.name not in chosen:
            continue
        rows, summary = monte_carlo(
            params[cond.name],
            trials,
            seed,
            out / "runs",
            name=cond.name,
            options=options,
            label=cond.name,
            settings=settings,
        )
        errors, first = errors + summary["errors"], first or next((r["error"] for r in rows if r.get("error")), "")
        write_json(
            out / f"{cond.name}.json",
            {
                "condition": cond.name,
                "target": cond.target,
                "command": cond.command(trials, seed, extra),
                "summary": summary,
                "trials": rows,
            },
        )
        lines.append(_row(cond, summary, rows, trials, seed, extra))
        print(lines[-1], flush=True)
    atomic_write_text(out / "targets.md", "\n".join(lines) + "\n")
    print(f"wrote {out / 'targets.md'}")
    raise_if_errors("primitive_targets", errors, trials * (len(lines) - 2), first, out / "targets.md")
    return lines[2:]


def check_conditions(chosen: Sequence[str]) -> None:
    """A DonutsError naming the unknown condition names, if any."""
    from donuts_core.errors import DonutsError

    names = [c.name for c in CONDITIONS]
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise DonutsError(f"unknown condition(s) {unknown}; choose from {', '.join(names)}")


def main(argv: list[str] | None = None) -> int:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.cli.common import parse_sets

    p = base_parser(__doc__.splitlines()[0], "primitive_targets")
    p.add_argument("--trials", type=positive_int, default=50, help="trials per condition (--quick: 2)")
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="NAME",
        help="run only these conditions (default: all; --quick: a few)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="profile override applied to every condition (repeatable; default none), e.g. geometry.feet=3",
    )
    p.set_defaults(seed=1)
    args = p.parse_args(argv)
    chosen = list(QUICK) if args.quick else (args.only or [c.name for c in CONDITIONS])
    check_conditions(chosen)
    trials = 2 if args.quick else args.trials
    extra = parse_sets(args.set)
    condition_params(chosen, extra)  # every profile checked before the output folder is made
    rows = run_conditions(
        args.out,
        chosen,
        trials,
        args.seed,
        extra,
        RunnerOptions.from_args(args),
        settings=study_settings(args, trials=trials),
    )
    print(json.dumps({"conditions": len(rows), "trials_each": trials}))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

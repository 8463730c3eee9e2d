"""A primitive over a box far wider than the physical one: where does the model roll, where spin?

    python -m experiments.wide_box [--primitive rotation-translation|gear] [--variant V]
        [--profile bench] [--points 256] [--trials 3] [--seed 6000] [--out DIR] [--quick] [--resume]

The calibration box (models/calibration/bench_space.toml) holds no rotation-translation success
(docs/calibration.md 3), and at the bench profile the gear-like move neither rolls nor spins (4).
This study asks where, for any constants, physical or not, the model rolls and where it spins. It
runs scrambled Sobol points (``scipy.stats.qmc``, seeded) over:

* table friction 0.02-0.6 (the physical box: 0.15-0.6);
* module friction 0.1-1.5 (0.15-0.6; 1.0-1.5 stands for friction tape);
* SEP bar pull 0.9-4 N (the paper: 1.11 +- 0.15 N);
* mass scale 0.3-1.2 (the paper's modules: 1; "about half the weight": 0.5);
* the flexible zones' hinge stiffness 0.5e-3 to 8.7e-3 N m/rad, log-uniform (calibrated to
  k_s = 28 N/m: 4.356e-3; k_s scales with it).

``--primitive`` is the rotation-translation (default, the paper's sequence) or the gear-like move
(``--variant``, default sequential: the paper's designed switching). Each point gets ``--trials``
trials on the seeds ``seed + k`` (every point the same seeds), with the pivot fixed and the
manufacturing spread on. The timestep is 0.5 ms (:data:`TIMESTEP_S`): at the profiles' 1 ms, a
first rotation-translation run of 384 trials (the box without the hinge stiffness) had 53 blow up,
all at bar pull / mass scale >= 3.8 N, where the explicit near-contact pull is stiffest. A trial
that still blows up is run again at half that (its ``timestep_s`` says which). The contacts keep
their 2.5 ms.

The report crosses two ratios:

* **drive** = pull / (table mu x mass scale) (N). Every SEP force scales with the bar pull and the
  table friction with mu x mass, so the drive decides whether a path of the energy budget
  (``experiments.roll_energy``, docs/calibration.md 3.1) can start. At the bench profile
  (pull 1.12 N) the rotation-translation's roll can start below table mu 0.073, a drive of 15 N;
  its spin below 0.228, a drive of 5 N. The gear-like roll starts below 0.068-0.073; its spin never
  pays (the magnets do negative work along it).
* **softness** = (pull / the profile's pull) / (hinge stiffness / the profile's): the magnets
  against the ring's bending, 1 at the profile (bench: 1.12 N and 4.356e-3 N m/rad). The budget
  assumes rigid rings; a softer ring (or stronger magnets) lets the next pair pull the rings
  closer before the switch.

Writes OUT/wide_box.json (every trial, the cells) and OUT/wide_box.md. The trials go through the
sweep runner (``--resume`` continues). ``--quick``: 2 points, 1 trial each.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from scipy.stats import qmc

from donuts_core.args import positive_int
from donuts_mj.primitives.schedules import GEAR_VARIANTS
from experiments.common import (
    bench_study_parser,
    format_counts,
    parse_study_args,
    primitive_trial,
    run_main,
    run_primitive_study,
)

#: (trial key, low, high, log-uniform): the box of the Sobol points
BOX = (
    ("mu_table", 0.02, 0.6, False),
    ("set.friction.module", 0.1, 1.5, False),
    ("set.sep.pull_at_contact_N", 0.9, 4.0, False),
    ("mass_scale", 0.3, 1.2, False),
    ("set.stiffness.hinge_Nm_per_rad", 0.0005, 0.0087, True),
)
#: s, the study's timestep (module docstring)
TIMESTEP_S = 0.0005
#: drive bins (N): edges from the energy budget at the bench profile (spin and roll start)
DRIVE_EDGES = (5.0, 15.0)
#: softness bins
SOFTNESS_EDGES = (2.0, 4.0)


def wide_box_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One trial of the study; run again at half the timestep if it blows up."""
    from donuts_mj.sim import PhysicsInstability

    p = dict(params)
    try:
        out = primitive_trial(p)
    except PhysicsInstability:
        p["set.numerics.timestep_s"] = float(p["set.numerics.timestep_s"]) / 2.0
        out = primitive_trial(p)
    return out | {"timestep_s": float(p["set.numerics.timestep_s"])}


def drive_N(row: dict[str, Any]) -> float:
    """pull / (table mu x mass scale): what decides whether a path can start (module docstring)."""
    return float(row["set.sep.pull_at_contact_N"]) / (float(row["mu_table"]) * float(row["mass_scale"]))


def reference(profile: str) -> tuple[float, float]:
    """The profile's own bar pull (N) and hinge stiffness (N m/rad): where the softness is 1."""
    from donuts_mj.model.params import load_profile

    prof = load_profile(profile)
    return float(prof.sep_params().pull_at_contact_N), float(prof.stiffness.hinge_Nm_per_rad)


def softness(row: dict[str, Any], ref: tuple[float, float]) -> float:
    """(pull / the profile's pull) / (hinge stiffness / the profile's): 1 at the profile (:func:`reference`)."""
    pull = float(row["set.sep.pull_at_contact_N"]) / ref[0]
    return pull / (float(row["set.stiffness.hinge_Nm_per_rad"]) / ref[1])


def points(n: int, seed: int) -> list[dict[str, float]]:
    """``n`` scrambled Sobol points of :data:`BOX` (4 significant digits)."""
    unit = qmc.Sobol(d=len(BOX), scramble=True, seed=seed).random(n)
    out = []
    for row in unit:
        pt = {}
        for (key, lo, hi, log), u in zip(BOX, row, strict=True):
            v = lo * (hi / lo) ** u if log else lo + (hi - lo) * u
            pt[key] = float(f"{v:.4g}")
        out.append(pt)
    return out


def _bin(value: float, edges: tuple[float, float]) -> str:
    lo, hi = edges
    return f"< {lo:g}" if value < lo else (f"{lo:g}-{hi:g}" if value < hi else f">= {hi:g}")


def _bins(edges: tuple[float, float]) -> list[str]:
    return [_bin(0.0, edges), _bin(edges[0], edges), _bin(edges[1], edges)]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Outcome counts per (drive, softness) bin; the last cell: all trials, and every point with a
    success (its successes out of its trials)."""
    ref = reference(str(rows[0]["profile"])) if rows else (1.0, 1.0)
    cells = []
    where = [(_bin(drive_N(r), DRIVE_EDGES), _bin(softness(r, ref), SOFTNESS_EDGES)) for r in rows]
    for d in _bins(DRIVE_EDGES):
        for sft in _bins(SOFTNESS_EDGES):
            sel = [r for r, w in zip(rows, where, strict=True) if w == (d, sft)]
            counts = dict(Counter(str(r["outcome"]) for r in sel))
            cells.append({"drive_N": d, "softness": sft, "trials": len(sel), "counts": counts})
    keys = [b[0] for b in BOX]
    by_point: dict[tuple[float, ...], list[str]] = {}
    for r in rows:
        by_point.setdefault(tuple(float(r[k]) for k in keys), []).append(str(r["outcome"]))

    def described(pt: tuple[float, ...]) -> dict[str, float]:
        row = dict(zip(keys, pt, strict=True))
        return row | {"drive_N": round(drive_N(row), 1), "softness": round(softness(row, ref), 2)}

    cells.append(
        {
            "drive_N": "all",
            "softness": "all",
            "primitive": str(rows[0].get("primitive", "rotation-translation")) if rows else "",
            "variant": str(rows[0].get("variant", "paper")) if rows else "",
            "trials": len(rows),
            "counts": dict(Counter(str(r["outcome"]) for r in rows)),
            "halved_timestep": sum(1 for r in rows if float(r["timestep_s"]) < TIMESTEP_S),
            "successes": [
                described(pt) | {"successes": o.count("success"), "trials": len(o)}
                for pt, o in by_point.items()
                if "success" in o
            ],
        }
    )
    return cells


def report(profile: str, cells: list[dict[str, Any]]) -> str:
    lines = [
        f"# {cells[-1]['primitive']} ({cells[-1]['variant']}) over a wide box (profile `{profile}`)",
        "",
        "| drive = pull / (table mu x mass scale) (N) | softness | trials | outcomes |",
        "|---|---|---|---|",
    ]
    for c in cells:
        counts = format_counts(c["counts"])
        lines.append(f"| {c['drive_N']} | {c['softness']} | {c['trials']} | {counts} |")
    won = sorted(cells[-1]["successes"], key=lambda w: (-w["successes"], -w["drive_N"]))
    n = sum(w["successes"] for w in won)
    lines += [
        "",
        f"Trials run again at half the timestep (they blew up at {TIMESTEP_S * 1e3:g} ms): "
        f"{cells[-1]['halved_timestep']}.",
        "",
        f"Successes: {n}, at {len(won)} points (successes / trials, then the point):",
        "",
    ]
    for w in won:
        rest = ", ".join(f"{k} {v:g}" for k, v in w.items() if k not in ("successes", "trials"))
        lines.append(f"* {w['successes']}/{w['trials']}: {rest}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    what = "a primitive over a box far wider than the physical one"
    parser = bench_study_parser(what, "wide_box", seed=6000, trials=3, trials_help="trials per point")
    parser.add_argument(
        "--primitive", choices=("rotation-translation", "gear"), default="rotation-translation", help="which move"
    )
    parser.add_argument("--variant", choices=GEAR_VARIANTS, default=None, help="gear: switching (default sequential)")
    parser.add_argument("--points", type=positive_int, default=256, help="Sobol points (a power of 2 is balanced)")
    args = parse_study_args(parser, argv)
    if args.variant is not None and args.primitive != "gear":
        parser.error("--variant is for --primitive gear (the rotation-translation has the paper's sequence only)")
    move = {"primitive": args.primitive}
    if args.primitive == "gear":
        move["variant"] = args.variant or "sequential"
    n, trials = (2, 1) if args.quick else (args.points, args.trials)
    plist = [
        {"profile": args.profile, **move, **pt, "set.numerics.timestep_s": TIMESTEP_S, "mc_seed": args.seed + k}
        for pt in points(n, args.seed)
        for k in range(trials)
    ]
    run_primitive_study(args, "wide_box", plist, summarise, report, trial=wide_box_trial)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

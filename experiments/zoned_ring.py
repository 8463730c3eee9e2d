"""The structural candidate "a ring of rigid and flexible zones" (issue 29 s. 2): fit and local bending.

    python -m experiments.zoned_ring [--quick] [--profile bench] [--trials 10] [--seed 0]
        [--workers N] [--scheduler ADDR] --out DIR [--resume]

For the uniform ring (one hinge per flexible zone, at the polygon vertex) and each zoned ring of
:data:`CONFIGS` (``geometry.flex_zone_length_m``, ``geometry.flex_zone_hinges``):

1. **Fit** (paper 3.3): the zone stiffness ``stiffness.hinge_Nm_per_rad`` rescaled until the
   virtual compression test (``donuts_mj.calibrate.stiffness``, loads 0.02-0.24 N) gives k_s =
   28.01 N/m on ``--profile``, and the whole load-deflection curve at that stiffness (deflection,
   incremental stiffness, stops engaged); :data:`SENSITIVITY` adds other zone lengths to the fit
   only (how much the length changes the curve).
2. **Local bending** in the rotation-translation (pivot SEP 0 on mover SEP 6, the next pair pivot
   SEP 1 / mover SEP 5), ``--trials`` seeds per ring and pivot hold (:data:`HOLDS`: ``fixed`` as in
   the bench studies, every rigid zone of the pivot welded; ``back``, the pivot's half that meets
   the mover free to bend), on the same seeds (manufacturing spread on), each at its own fitted
   zone stiffness (the spread scales it): the outcome, the gap of the next pair along the roll
   (its least, at the end, and where the mover's orbit first passes 5, 10, 20 deg), and the bends of
   the flexible zones next to the next pair: the pivot's between its SEPs 0 and 1 (``pivot_cw``),
   the mover's between its SEPs 5 and 6 (``mover_ccw``; trace columns of
   ``donuts_mj.primitives.trial``), most inward and most outward over the trial and where the gap
   is least.

The zone length is chosen from the geometry (docs/bench_inference.md 2.3), never from a trial.
Writes OUT/zoned_ring.json (fits, curves, every trial) and OUT/zoned_ring.md (the tables).
``--quick``: the uniform ring and one zoned ring, five loads, one seed, hold fixed, each trial cut
at 0.4 s.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.args import positive_int
from experiments.common import (
    add_profile_argument,
    base_parser,
    format_counts,
    parse_study_args,
    run_main,
    run_trials,
    write_json,
)

#: (label, zone length m, hinges per zone): the uniform ring, then the zoned rings run in trials.
#: 6 mm: the 8.3 mm of board between two 4 mm end caps (pitch 12.33 mm) less about 1 mm at each
#: cap for the SEP's solder pads and the components beside it (Figure 2A's rigid zones: "the
#: components ... spaced to produce rigid zones"), so a rigid zone of 6.2 mm (cap + 1.1 mm a side).
CONFIGS: tuple[tuple[str, float, int], ...] = (("uniform", 0.0, 1), ("L6n2", 0.006, 2), ("L6n3", 0.006, 3))
#: zone lengths fitted and curved but not run in trials (the curve's sensitivity to the length)
SENSITIVITY: tuple[tuple[str, float, int], ...] = (("L4n2", 0.004, 2), ("L8n2", 0.008, 2))
HOLDS = ("fixed", "back")
#: A point where the uniform ring rolls (so the next pair's gap and bends can be read along a roll):
#: the closest point of the joint check (docs/bench_inference.md section 1, f1901: rotation-
#: translation 50/50), its constants as profile keys, its mass scale and the study's 0.5 ms step,
#: pivot fixed. Its hinge stiffness is the uniform ring's; a zoned ring gets it times its own fit
#: over the uniform ring's fit (the same softness relative to k_s).
ROLL_POINT: dict[str, Any] = {
    "label": "f1901",
    "set": {
        "friction.table": 0.08561,
        "friction.module": 0.8113,
        "sep.pull_at_contact_N": 3.466,
        "stiffness.hinge_Nm_per_rad": 0.002741,
        "numerics.timestep_s": 0.0005,
    },
    "mass_scale": 0.5288,
    "holds": ("fixed",),
}
PRIMITIVE = "rotation-translation"
#: the mover's orbit (deg) at which the next pair's gap is read on the way (first crossing)
ORBIT_MARKS_DEG = (5.0, 10.0, 20.0)
QUICK_T_END_S = 0.4


def zone_overrides(length_m: float, hinges: int) -> dict[str, Any]:
    return {"geometry.flex_zone_length_m": length_m, "geometry.flex_zone_hinges": hinges}


def fit(profile_name: str, length_m: float, hinges: int, quick: bool) -> dict[str, Any]:
    """The zone stiffness that gives the paper's k_s, and the curve at it (CPU seconds included)."""
    from donuts_mj.calibrate import stiffness
    from donuts_mj.model.module import stop_angle_rad, zone_stop_angle_rad, zoned
    from donuts_mj.model.params import load_profile

    t0 = time.process_time()
    prof = load_profile(profile_name).with_overrides(zone_overrides(length_m, hinges))
    loads = stiffness.QUICK_LOADS_N if quick else stiffness.FULL_LOADS_N
    k_h, curve = stiffness.calibrate_hinge(prof, loads_N=loads)
    g = prof.geometry
    return {
        "flex_zone_length_m": length_m,
        "flex_zone_hinges": hinges,
        "rigid_zone_mm": g.rigid_zone_m * 1e3,
        "stop_deg": math.degrees(zone_stop_angle_rad(prof) if zoned(prof) else stop_angle_rad(prof)),
        "profile_hinge_Nm_per_rad": prof.stiffness.hinge_Nm_per_rad,
        "fitted_hinge_Nm_per_rad": k_h,
        "k_s_N_per_m": curve.k_s_N_per_m,
        "loads_N": curve.loads_N.tolist(),
        "deflection_mm": (curve.deflection_m * 1e3).tolist(),
        "incremental_N_per_m": curve.incremental_N_per_m.tolist(),
        "stops_engaged": curve.stops_engaged.tolist(),
        "cpu_s": time.process_time() - t0,
    }


def _first_crossing(orbit: list[float], gap: list[float], mark: float) -> float | None:
    for o, g in zip(orbit, gap, strict=True):
        if o >= mark:
            return g
    return None


def zoned_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One traced rotation-translation (``params``: ``mc_seed``, ``profile``, ``hold``,
    ``set.KEY`` overrides, ``t_end_s``); run again at half the timestep if it blows up. Returns the
    outcome, the next pair's gap along the roll and the bends of the zones next to it."""
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import run_trial, trial_params
    from donuts_mj.sim import PhysicsInstability

    p = dict(params)
    seed = int(p.pop("mc_seed"))
    p.pop("ring")
    p.pop("point")
    overrides = {k[len("set.") :]: p.pop(k) for k in [k for k in p if k.startswith("set.")]}
    dt = float(overrides.get("numerics.timestep_s", load_profile(str(p["profile"])).numerics.timestep_s))
    try:
        out = run_trial(trial_params(PRIMITIVE, overrides=overrides, trace=True, **p), seed)
    except PhysicsInstability:
        dt /= 2.0
        overrides["numerics.timestep_s"] = dt
        out = run_trial(trial_params(PRIMITIVE, overrides=overrides, trace=True, **p), seed)
    rows = out["trace"]
    gap = [r["target_pair_face_distance_mm"] for r in rows]
    orbit = [r["orbit_deg"] for r in rows]
    least = int(np.argmin(gap))
    res: dict[str, Any] = {k: out[k] for k in ("outcome", "orbit_deg", "turn_deg", "dist_R", "max_gap_R", "sim_wall_s")}
    res |= {
        "timestep_s": dt,
        "gap_start_mm": gap[0],
        "gap_min_mm": gap[least],
        "gap_end_mm": gap[-1],
        "orbit_at_gap_min_deg": orbit[least],
    }
    for mark in ORBIT_MARKS_DEG:
        res[f"gap_at_orbit_{mark:g}_mm"] = _first_crossing(orbit, gap, mark)
    for zone in ("pivot_cw", "pivot_ccw", "mover_cw", "mover_ccw"):
        series = [r[f"{zone.split('_')[0]}_target_zone_{zone.split('_')[1]}_bend_deg"] for r in rows]
        res[f"{zone}_max_deg"] = max(series)
        res[f"{zone}_min_deg"] = min(series)
        res[f"{zone}_at_gap_min_deg"] = series[least]
    return res


def trial_list(
    profile: str, fits: dict[str, dict[str, Any]], trials: int, seed: int, quick: bool
) -> list[dict[str, Any]]:
    """One trial per point (the profile itself, then :data:`ROLL_POINT`), ring of :data:`CONFIGS`
    (at its fitted zone stiffness, scaled at the roll point), hold and seed."""
    out = []
    points = [("profile", {}, 1.0, HOLDS[:1] if quick else HOLDS)]
    if not quick:
        points.append((ROLL_POINT["label"], ROLL_POINT["set"], ROLL_POINT["mass_scale"], ROLL_POINT["holds"]))
    uniform = fits[CONFIGS[0][0]]["fitted_hinge_Nm_per_rad"]
    for point, keys_at, mass_scale, holds in points:
        for label, length, hinges in CONFIGS[:2] if quick else CONFIGS:
            keys = {f"set.{k}": v for k, v in {**keys_at, **zone_overrides(length, hinges)}.items()}
            fitted = fits[label]["fitted_hinge_Nm_per_rad"]
            at = keys_at.get("stiffness.hinge_Nm_per_rad")
            keys["set.stiffness.hinge_Nm_per_rad"] = fitted if at is None else at * fitted / uniform
            for hold in holds:
                for k in range(trials):
                    trial = {"point": point, "ring": label, "profile": profile, "hold": hold, **keys}
                    trial |= {"mc_seed": seed + k} | ({"mass_scale": mass_scale} if mass_scale != 1.0 else {})
                    if quick:
                        trial["t_end_s"] = QUICK_T_END_S
                    out.append(trial)
    return out


def _stat(values: list[Any]) -> str:
    v = [float(x) for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return "-"
    return f"{np.median(v):.2f} [{min(v):.2f}, {max(v):.2f}]"


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per ring and hold: outcomes, and median (range) over the seeds of every measure."""
    cells = []
    order = [c[0] for c in CONFIGS]
    keys = sorted(
        {(r["point"], r["ring"], r["hold"]) for r in rows},
        key=lambda prh: (prh[0] != "profile", prh[2], order.index(prh[1])),
    )
    for point, ring, hold in keys:
        rs = [r for r in rows if r["point"] == point and r["ring"] == ring and r["hold"] == hold]
        measures = [k for k in rs[0] if k.endswith(("_mm", "_deg")) and not k.startswith("set.")]
        cells.append(
            {
                "point": point,
                "ring": ring,
                "hold": hold,
                "trials": len(rs),
                "outcomes": dict(Counter(str(r["outcome"]) for r in rs)),
                "success": sum(r["outcome"] == "success" for r in rs),
                **{m: _stat([r.get(m) for r in rs]) for m in measures},
                "sim_wall_s_total": float(sum(float(r["sim_wall_s"]) for r in rs)),
            }
        )
    return cells


def report(profile: str, fits: dict[str, dict[str, Any]], cells: list[dict[str, Any]]) -> str:
    lines = [f"# Ring of rigid and flexible zones (profile {profile})", ""]
    lines += ["## Fit to k_s (virtual compression test)", ""]
    loads = next(iter(fits.values()))["loads_N"]
    lines.append(
        "| ring | L mm | hinges | rigid zone mm | stop deg | fitted zone stiffness N m/rad | k_s N/m | "
        + " | ".join(f"{x:g} N" for x in loads)
        + " |"
    )
    lines.append("|" + "---|" * (7 + len(loads)))
    for label, f in fits.items():
        head = (
            f"| {label} | {f['flex_zone_length_m'] * 1e3:g} | {f['flex_zone_hinges']} | {f['rigid_zone_mm']:.2f} | "
            f"{f['stop_deg']:.2f} | {f['fitted_hinge_Nm_per_rad']:.5g} | {f['k_s_N_per_m']:.2f} | "
        )
        lines.append(head + " | ".join(f"{d:.2f} mm" for d in f["deflection_mm"]) + " |")
        lines.append(
            f"| {label} incremental N/m (stops) | | | | | | | "
            + " | ".join(f"{k:.1f} ({s})" for k, s in zip(f["incremental_N_per_m"], f["stops_engaged"], strict=True))
            + " |"
        )
    lines += ["", f"## {PRIMITIVE}: the next pair (pivot SEP 1, mover SEP 5)", ""]
    cols = [
        ("gap_start_mm", "gap at start mm"),
        ("gap_min_mm", "least gap mm"),
        ("gap_end_mm", "gap at end mm"),
        ("orbit_deg", "orbit deg"),
        ("pivot_cw_max_deg", "pivot zone 0-1 most inward deg"),
        ("pivot_cw_min_deg", "pivot zone 0-1 most outward deg"),
        ("mover_ccw_max_deg", "mover zone 5-6 most inward deg"),
        ("mover_ccw_min_deg", "mover zone 5-6 most outward deg"),
        ("mover_ccw_at_gap_min_deg", "mover zone 5-6 at least gap deg"),
        ("mover_cw_max_deg", "mover zone 4-5 most inward deg"),
        *((f"gap_at_orbit_{m:g}_mm", f"gap at orbit {m:g} deg mm") for m in ORBIT_MARKS_DEG),
    ]
    lines.append("| point | ring | hold | outcomes | " + " | ".join(c[1] for c in cols) + " |")
    lines.append("|" + "---|" * (4 + len(cols)))
    for c in cells:
        lines.append(
            f"| {c['point']} | {c['ring']} | {c['hold']} | {format_counts(c['outcomes'])} | "
            + " | ".join(str(c.get(k, "-")) for k, _ in cols)
            + " |"
        )
    lines += [
        "",
        f"Cells: median [least, most] over the seeds; bends beyond rest, + inwards (towards the stop). Point "
        f"'profile': {profile} as it is; {ROLL_POINT['label']}: {ROLL_POINT['set']}, mass x {ROLL_POINT['mass_scale']}"
        " (each zoned ring's hinge stiffness scaled by its fit over the uniform ring's). 'gap at orbit': where the "
        "mover's orbit first passes it (- if never).",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = base_parser(__doc__.splitlines()[0], "zoned_ring", seed=0)
    add_profile_argument(parser)
    parser.set_defaults(profile="bench")
    parser.add_argument("--trials", type=positive_int, default=10, help="seeds per ring and pivot hold")
    args = parse_study_args(parser, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.process_time()
    configs = CONFIGS[:2] if args.quick else CONFIGS + SENSITIVITY
    fits = {label: fit(args.profile, length, hinges, args.quick) for label, length, hinges in configs}
    trials = 1 if args.quick else args.trials
    plist = trial_list(args.profile, fits, trials, args.seed, args.quick)
    rows = run_trials(zoned_trial, plist, "zoned_ring", args=args, settings={"quick": args.quick})
    cells = summarise(rows)
    trial_cpu = float(sum(float(r.get("wall_time_s", 0.0)) for r in rows))
    write_json(
        out / "zoned_ring.json",
        {
            "profile": args.profile,
            "fits": fits,
            "cells": cells,
            "trials": rows,
            "fit_cpu_s": time.process_time() - t0,
            "trials_wall_s_summed": trial_cpu,
        },
    )
    text = report(args.profile, fits, cells)
    (out / "zoned_ring.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

"""A contact that follows the pivot? The next pair's gap along the roll, rings free to deform (issue 29 s. 2)

    python -m experiments.pivot_contact [--quick] [--trials 3] [--seed 6000] [--profile bench]
        [--joint FILE.json] [--workers N] [--scheduler ADDR] --out DIR [--resume]

The energy budget (``experiments.roll_energy``) rolls undeformed rings: the next pair (mover SEP 5,
pivot SEP 1: the rotation-translation's expected contact, roll reading) sits 6.16 mm apart when the
roll starts and closes only as the mover rolls. The candidate "a contact that follows the pivot"
says a compliant band pulled onto its neighbour may flatten and wrap round it, so that the pair
closes to contact early and the magnets pull at their contact strength along the roll. This study
measures, in the dynamic model (rings of 12 rigid zones and flexible hinges), how far the rings'
deformation closes that gap:

* **roll**: rotation-translation trials (``donuts_mj.primitives.trial.run_trial``, traced every
  10 ms) at each point, the pivot ``fixed`` (welded whole) and ``back`` (its front half, SEPs 10-2,
  flexible), one trial without the manufacturing spread and ``--trials`` with it (seeds
  ``seed + k``). Every sample: the next pair's face distance, the same pair's distance between the
  undeformed rings fitted to the modules' measured poses (``readback.ring_shape``), and the rigid
  roll's gap at the same orbit (``roll_energy.rigid_gap_m``); the closure is the fitted rigid gap
  less the measured one (what the deformation alone closes). Also the faces' radial displacement
  and turn against the fitted ring and the bend of the flexible zones beside them.
* **static**: the state before the last switch (step 2: mover SEPs 6 and 5 north, pivot SEPs 0 and
  1 south: the next pair on and attracting, the old bond held), no table friction, the rings free,
  held for :data:`STATIC_S` from rest at the lattice site: the mover free (``free``: it may roll
  towards the next pair too) and with its root held at its start (``held``: root x, y and yaw reset
  after every step, so only the band can close the gap).

Points: ``bench`` (the profile as it is) and the joint check's closest candidate ``f1901`` (its
constants read from ``--joint``, the joint check's committed results: table mu 0.0856, module mu
0.811, SEP pull 3.47 N, mass scale 0.529, hinge 2.74e-3 N m/rad), applied as
``experiments.bench_joint`` applies them (``experiments.wide_box``'s keys, timestep 0.5 ms).

Writes OUT/pivot_contact.json (every trial's series and summary; per point its constants and the
largest closure measured at each orbit, which ``python -m experiments.roll_energy --contact
OUT/pivot_contact.json --point NAME`` budgets) and OUT/pivot_contact.md. ``--quick``: the bench
point, pivot fixed, no spread, one roll and one held static trial.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.errors import DonutsError
from donuts_mj.primitives.trial import PAIR_GAP_COLUMNS
from experiments.common import bench_study_parser, parse_study_args, run_main, run_trials, write_json
from experiments.wide_box import TIMESTEP_S

#: the points measured: "bench" is the profile as it is; the others are read from --joint
POINT_NAMES = ("bench", "f1901")
#: pivot holds of the roll and static trials (donuts_mj.primitives.trial.HOLDS)
HOLDS = ("fixed", "back")
#: s, how long the static scene is held (its levels at full, from rest)
STATIC_S = 1.0
#: deg, width of the orbit bins of the closure handed to the energy budget
ORBIT_BIN_DEG = 1.0
#: the series columns kept per sample (of ``donuts_mj.primitives.trial.TRACE_COLUMNS``)
SERIES = ("t_s", "orbit_deg", "turn_deg", "dist_R", *PAIR_GAP_COLUMNS)


def point_constants(name: str, joint: Path) -> dict[str, float]:
    """A point's constants in ``experiments.wide_box``'s keys ({} for ``bench``: the profile as it is)."""
    if name == "bench":
        return {}
    try:
        doc = json.loads(joint.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DonutsError(f"--joint {joint}: cannot read it ({exc})") from None
    for stage in ("confirm", "screen"):
        if name in doc.get(stage, {}):
            return {k: float(v) for k, v in doc[stage][name]["point"].items()}
    raise DonutsError(f"--joint {joint}: no point {name!r}")


def trial_spec(profile: str, constants: dict[str, float]) -> dict[str, Any]:
    """``TrialParams`` fields of a point: overrides (table friction, ``set.`` keys, the timestep) and mass scale."""
    overrides: dict[str, Any] = {"numerics.timestep_s": TIMESTEP_S}
    for k, v in constants.items():
        if k == "mu_table":
            overrides["friction.table"] = v
        elif k.startswith("set."):
            overrides[k[len("set.") :]] = v
    return {"profile": profile, "overrides": overrides, "mass_scale": float(constants.get("mass_scale", 1.0))}


def rigid_roll_gap_mm(orbit_deg: float, radius_m: float) -> float:
    """The next pair's gap (mm) on the undeformed roll of ``experiments.roll_energy`` at this orbit."""
    from donuts_core.constants import CONNECTOR_PITCH_RAD
    from experiments.roll_energy import rigid_gap_m, roll_path

    return 1e3 * rigid_gap_m(roll_path(radius_m), math.radians(orbit_deg) / CONNECTOR_PITCH_RAD, radius_m)


def _summary(series: list[dict[str, float]], radius_m: float) -> dict[str, Any]:
    """Per trial: the gap when the last switch starts, the largest closure, the smallest gap and the
    deformation there, and the gap at each 5 deg of orbit reached (first time)."""
    gap = np.array([r["target_pair_face_distance_mm"] for r in series])
    fit = np.array([r["target_pair_rigid_gap_mm"] for r in series])
    closure = fit - gap
    k = int(np.argmin(gap))
    j = int(np.argmax(closure))
    out: dict[str, Any] = {
        "gap_start_mm": float(gap[0]),
        "min_gap_mm": float(gap[k]),
        "min_gap_orbit_deg": float(series[k]["orbit_deg"]),
        "min_gap_t_s": float(series[k]["t_s"]),
        "rigid_fit_gap_at_min_mm": float(fit[k]),
        "rigid_roll_gap_at_min_mm": rigid_roll_gap_mm(float(series[k]["orbit_deg"]), radius_m),
        "max_closure_mm": float(closure[j]),
        "max_closure_orbit_deg": float(series[j]["orbit_deg"]),
        "mover_face_radial_at_min_mm": float(series[k]["mover_target_face_radial_mm"]),
        "mover_face_turn_at_min_deg": float(series[k]["mover_target_face_turn_deg"]),
        "pivot_face_radial_at_min_mm": float(series[k]["pivot_target_face_radial_mm"]),
        "max_mover_zone_bend_deg": float(
            max(max(abs(r["mover_target_zone_cw_bend_deg"]), abs(r["mover_target_zone_ccw_bend_deg"])) for r in series)
        ),
        "max_pivot_zone_bend_deg": float(
            max(max(abs(r["pivot_target_zone_cw_bend_deg"]), abs(r["pivot_target_zone_ccw_bend_deg"])) for r in series)
        ),
    }
    at = {}
    for a in range(0, 31, 5):
        hit = next((r for r in series if r["orbit_deg"] >= a - 0.25), None)
        if hit is not None:
            at[str(a)] = {
                "orbit_deg": round(float(hit["orbit_deg"]), 3),
                "gap_mm": round(float(hit["target_pair_face_distance_mm"]), 4),
                "rigid_fit_gap_mm": round(float(hit["target_pair_rigid_gap_mm"]), 4),
                "rigid_roll_gap_mm": round(rigid_roll_gap_mm(float(hit["orbit_deg"]), radius_m), 4),
            }
    out["at_orbit"] = at
    return out


def _keep(row: dict[str, float], radius_m: float) -> dict[str, float]:
    """A sample's :data:`SERIES` columns and the rigid roll's gap at its orbit."""
    out = {c: round(float(row[c]), 5) for c in SERIES}
    out["rigid_roll_gap_mm"] = round(rigid_roll_gap_mm(out["orbit_deg"], radius_m), 5)
    return out


def roll_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One traced rotation-translation: outcome, summary and the series (:data:`SERIES`)."""
    from donuts_mj.primitives.trial import run_trial, trial_params, trial_profile

    p = {k: v for k, v in params.items() if k != "mc_seed"}
    out = run_trial(trial_params("rotation-translation", trace=True, **p), int(params["mc_seed"]))
    prof, _ = trial_profile(trial_params("rotation-translation", **p), None)
    series = [_keep(r, prof.geometry.radius_m) for r in out["trace"]]
    return {
        "outcome": out["outcome"],
        "orbit_deg": out["orbit_deg"],
        "turn_deg": out["turn_deg"],
        **_summary(series, prof.geometry.radius_m),
        "series": series,
    }


def static_trial(params: dict[str, Any]) -> dict[str, Any]:
    """The state before the last switch at full levels, no table friction, held :data:`STATIC_S`
    from rest; ``held``: the mover's root kept at its start (module docstring)."""
    import mujoco

    from donuts_mj.model.readback import module_centres_m, module_orientations_rad
    from donuts_mj.primitives.schedules import MOVER, PIVOT
    from donuts_mj.primitives.trial import (
        MOVER_ID,
        PIVOT_ID,
        SAMPLE_S,
        build_scene,
        pair_gap_readings,
        primitive_of,
        trial_params,
        trial_profile,
    )

    p = trial_params(
        "rotation-translation",
        profile=params["profile"],
        overrides={**params["overrides"], "friction.table": 0.0},
        mass_scale=params["mass_scale"],
        hold=params["hold"],
        spread=False,
    )
    prof, _ = trial_profile(p, None)
    prim = primitive_of(p)
    before = dataclasses.replace(prim, events=prim.events[:-1]).final_levels()  # all but the last switch
    static = dataclasses.replace(
        prim, initial={MOVER: dict(enumerate(before[MOVER])), PIVOT: dict(enumerate(before[PIVOT]))}, events=()
    )
    scene = build_scene(params["hold"], prof, static)
    sim, model = scene.sim, scene.sim.model
    root = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"m{MOVER_ID:02d}_root_{a}") for a in ("x", "y", "yaw")]
    qadr, vadr = model.jnt_qposadr[root], model.jnt_dofadr[root]
    q0 = sim.data.qpos[qadr].copy()
    chunk = max(1, int(round(SAMPLE_S / model.opt.timestep)))

    def pose() -> tuple[np.ndarray, float, float]:
        """(mover - pivot centre vector m, its polar angle, the mover's orientation) rad."""
        c = module_centres_m(sim.data, sim.handles, (PIVOT_ID, MOVER_ID))
        v = c[1] - c[0]
        th = module_orientations_rad(sim.data, sim.handles, (MOVER_ID,))[0]
        return v, math.atan2(v[1], v[0]), float(th)

    _, phi0, th0 = pose()
    series = []
    while sim.time < STATIC_S - 1e-9:
        for _ in range(chunk):
            sim.step(1)
            if params["held"]:
                sim.data.qpos[qadr] = q0
                sim.data.qvel[vadr] = 0.0
        if params["held"]:
            mujoco.mj_forward(model, sim.data)
        v, phi, th = pose()
        row = {
            "t_s": sim.time,
            "orbit_deg": math.degrees(phi - phi0),
            "turn_deg": math.degrees(th - th0),
            "dist_R": float(np.linalg.norm(v)) / prof.geometry.radius_m,
            **pair_gap_readings(sim, prim.expected_contact),
        }
        series.append(_keep(row, prof.geometry.radius_m))
    last = series[-1]
    return {
        "outcome": "static",
        "orbit_deg": last["orbit_deg"],
        "turn_deg": last["turn_deg"],
        **_summary(series, prof.geometry.radius_m),
        "end_gap_mm": last["target_pair_face_distance_mm"],
        "end_rigid_fit_gap_mm": last["target_pair_rigid_gap_mm"],
        "end_rigid_roll_gap_mm": rigid_roll_gap_mm(last["orbit_deg"], prof.geometry.radius_m),
        "series": series,
    }


def contact_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One trial of the study: ``kind`` "roll" or "static" (the bookkeeping keys dropped)."""
    spec = {k: params[k] for k in ("profile", "overrides", "mass_scale", "hold")}
    if params["kind"] == "roll":
        return roll_trial(spec | {"spread": params["spread"], "mc_seed": params["mc_seed"]})
    return static_trial(spec | {"held": params["held"]})


def trial_list(
    profile: str, points: dict[str, dict[str, float]], holds: tuple[str, ...], trials: int, seed: int, quick: bool
) -> list[dict[str, Any]]:
    """Per point and hold: the roll without spread, ``trials`` with it, and the static trials."""
    out = []
    for name, constants in points.items():
        spec = trial_spec(profile, constants)
        for hold in holds:
            base = {"point": name, **spec, "hold": hold}
            out.append(base | {"kind": "roll", "spread": False, "mc_seed": seed})
            out += [base | {"kind": "roll", "spread": True, "mc_seed": seed + k} for k in range(trials)]
            for held in (True,) if quick else (False, True):
                out.append(base | {"kind": "static", "held": held, "mc_seed": seed})
    return out


def closures(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per point: the largest closure against the rigid roll (its gap at the sample's orbit less
    the measured gap, mm: the deformed ring's gap as a function of roll angle, as the budget's rigid
    path sees it) over every roll sample in each :data:`ORBIT_BIN_DEG` bin of orbit 0-30 deg (both
    holds, all seeds: the generous choice for a screen); bins no sample reached are left out (the
    budget holds the nearest bin's closure)."""
    out: dict[str, dict[str, Any]] = {}
    for name in sorted({str(r["point"]) for r in rows}):
        best: dict[int, float] = {}
        for r in rows:
            if r["point"] != name or r["kind"] != "roll":
                continue
            for s in r["series"]:
                b = int(round(s["orbit_deg"] / ORBIT_BIN_DEG))
                if 0 <= b * ORBIT_BIN_DEG <= 30.0:
                    c = s["rigid_roll_gap_mm"] - s["target_pair_face_distance_mm"]
                    best[b] = max(best.get(b, -math.inf), c)
        bins = sorted(best)
        out[name] = {
            "orbit_deg": [b * ORBIT_BIN_DEG for b in bins],
            "closure_mm": [round(max(0.0, best[b]), 4) for b in bins],
        }
    return out


def columnar(row: dict[str, Any]) -> dict[str, Any]:
    """A trial's row with its series as one list per column (the results file stays small)."""
    series = row.get("series") or []
    cols = list(series[0]) if series else []
    return row | {"series": {c: [s[c] for s in series] for c in cols}}


def report(doc: dict[str, Any]) -> str:
    lines = [
        f"# The next pair's gap with deformable rings (profile `{doc['profile']}`)",
        "",
        "Gap: distance between the faces of mover SEP 5 and pivot SEP 1 (mm). Rigid fit: the same pair "
        "on undeformed rings at the modules' measured poses; closure = rigid fit - measured (what "
        "the deformation closes). Rigid roll: roll_energy's undeformed roll at the same orbit.",
        "",
        "## Rotation-translation trials",
        "",
        "| point | hold | spread seed | outcome | end orbit / turn (deg) | gap at start | min gap (at orbit, t) "
        "| rigid fit there | rigid roll there | max closure (at orbit) | mover face radial / turn there "
        "| max zone bend mover / pivot (deg) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["trials"]:
        if r["kind"] != "roll":
            continue
        seed = str(r["mc_seed"]) if r["spread"] else "-"
        lines.append(
            f"| {r['point']} | {r['hold']} | {seed} | {r['outcome']} | {r['orbit_deg']:.1f} / {r['turn_deg']:.1f} | "
            f"{r['gap_start_mm']:.2f} | {r['min_gap_mm']:.2f} ({r['min_gap_orbit_deg']:.1f} deg, "
            f"{r['min_gap_t_s']:.2f} s) | {r['rigid_fit_gap_at_min_mm']:.2f} | {r['rigid_roll_gap_at_min_mm']:.2f} | "
            f"{r['max_closure_mm']:.2f} ({r['max_closure_orbit_deg']:.1f} deg) | "
            f"{r['mover_face_radial_at_min_mm']:.2f} mm / {r['mover_face_turn_at_min_deg']:.1f} deg | "
            f"{r['max_mover_zone_bend_deg']:.2f} / {r['max_pivot_zone_bend_deg']:.2f} |"
        )
    lines += [
        "",
        "Gap at each 5 deg of orbit, first time reached (no-spread trials): measured / rigid fit / rigid roll (mm)",
        "",
        "| point | hold | " + " | ".join(f"{a} deg" for a in range(0, 31, 5)) + " |",
        "|---|---|" + "---|" * 7,
    ]
    for r in doc["trials"]:
        if r["kind"] != "roll" or r["spread"]:
            continue
        cells = []
        for a in range(0, 31, 5):
            h = r["at_orbit"].get(str(a))
            cells.append(
                "-" if h is None else f"{h['gap_mm']:.2f} / {h['rigid_fit_gap_mm']:.2f} / {h['rigid_roll_gap_mm']:.2f}"
            )
        lines.append(f"| {r['point']} | {r['hold']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"## Static: the state before the last switch, no table friction, {STATIC_S:g} s from rest",
        "",
        "| point | hold | mover | end orbit / turn (deg) | end gap | rigid fit | rigid roll at that orbit "
        "| min gap | mover face radial / turn at min | max zone bend mover / pivot (deg) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["trials"]:
        if r["kind"] != "static":
            continue
        lines.append(
            f"| {r['point']} | {r['hold']} | {'root held' if r['held'] else 'free'} | "
            f"{r['orbit_deg']:.2f} / {r['turn_deg']:.2f} | {r['end_gap_mm']:.2f} | {r['end_rigid_fit_gap_mm']:.2f} | "
            f"{r['end_rigid_roll_gap_mm']:.2f} | {r['min_gap_mm']:.2f} | "
            f"{r['mover_face_radial_at_min_mm']:.2f} mm / {r['mover_face_turn_at_min_deg']:.1f} deg | "
            f"{r['max_mover_zone_bend_deg']:.2f} / {r['max_pivot_zone_bend_deg']:.2f} |"
        )
    lines += [
        "",
        "## Largest closure against the rigid roll per orbit bin (deg: mm), handed to roll_energy --contact",
        "",
    ]
    for name, c in doc["closures"].items():
        pairs = ", ".join(f"{a:g}: {v:.2f}" for a, v in zip(c["orbit_deg"], c["closure_mm"], strict=True))
        lines.append(f"* {name}: {pairs or '-'}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = bench_study_parser(
        "the next pair's gap along the roll with deformable rings",
        "pivot_contact",
        seed=6000,
        trials=3,
        trials_help="rotation-translation trials with the manufacturing spread per point and hold",
    )
    parser.add_argument(
        "--joint",
        type=Path,
        default=Path("docs/results/bench_joint/bench_joint.json"),
        metavar="FILE.json",
        help="the joint check's results, where the points other than bench are read",
    )
    args = parse_study_args(parser, argv)
    names = ("bench",) if args.quick else POINT_NAMES
    points = {n: point_constants(n, args.joint) for n in names}
    holds = ("fixed",) if args.quick else HOLDS
    trials = 0 if args.quick else args.trials
    plist = trial_list(args.profile, points, holds, trials, args.seed, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_trials(contact_trial, plist, "pivot_contact", args=args)
    doc = {
        "profile": args.profile,
        "points": {
            n: {k: v for k, v in trial_spec(args.profile, c).items() if k != "profile"} for n, c in points.items()
        },
        "constants": points,
        "closures": closures(rows),
        "trials": [columnar(r) for r in rows],
    }
    write_json(args.out / "pivot_contact.json", doc)
    text = report(doc)
    (args.out / "pivot_contact.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

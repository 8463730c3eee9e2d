"""The joint check: does any one point make all four bench findings emerge together? (issue 29 s. 1)

    python -m experiments.bench_joint [--quick] [--points 128] [--trials 2] [--fine 8]
        [--confirm 50] [--profile bench] [--seed 6000] [--step] [--candidate NAME]
        [--workers N] [--scheduler ADDR] --out DIR [--resume]

The bench (paper 3.2) found four things, each checked here at every candidate point, on the same
seeds (common random numbers), pivot fixed, manufacturing spread on:

* (a) rotation-translation at the point's weight, no external force (bench: 48/50);
* (b) on-axis rotation with the paper's 4-step sequence (bench: works);
* (c) the gear-like move at the point's weight (bench: fails, by spinning);
* (d) the gear-like move under a compressive load of :data:`LOAD_N` and at half the point's
  weight (bench: works in both).

**The gear-like variant is the paper's sequential switching** (:data:`GEAR_VARIANT`), fixed
before any result of this study was seen: it is the sequence the paper designed (Fig. 5, paper
3.2) and the one its planners assume; synchronised switching is one of the paper's remedies, so
it is reported beside it (:data:`BESIDE`, findings c and d only), never instead of it. The load,
0.3 N toward the pivot's centre (a little more than the module's 0.25 N weight), was fixed the
same way: the paper gives none.

Candidate points are the wide box's (``experiments.wide_box``: scrambled Sobol points over table
and module friction, SEP pull, mass scale and hinge stiffness, same seed), each finding with
``--trials`` trials (the screen). Around every point where (a) succeeded in the screen, ``--fine``
points of a finer box (each constant within x/÷ :data:`FINE_FACTOR` of the point, log-uniform)
get the same screen. Every screened point that meets the thresholds below on its screen trials
is then **confirmed** on ``--confirm`` fresh seeds per finding; if none does, the :data:`CLOSEST`
closest points (most findings met, then the smallest shortfall) are confirmed as the closest
candidates. A point **reproduces the bench**
when, on its confirmation trials, (a) >= 90 % (45 of 50), (b) >= 80 %, (c) <= 20 % and both parts
of (d) >= 60 %. Spinning is reported as a failure mode of (c), not required.

Timestep 0.5 ms (as the wide box, which saw blow-ups at strong pulls at 1 ms); a trial that
still blows up is run again at half that. Writes OUT/bench_joint.json (every trial, every
point's rates) and OUT/bench_joint.md (the table of points by finding, the points that reproduce
the bench, the region where each finding holds). ``--quick``: 2 points, 1 trial, no fine box, 2
confirmation trials. ``--step``: the structural candidate "pulse-by-pulse actuation" (issue 29
section 2): each capacitor discharge changes the level as a step at its end (the bank's RC time,
a few ms, is shorter than a step of the study), not as a ramp over the 75 ms. ``--candidate``:
a structural candidate as profile keys (:data:`CANDIDATES`): ``free`` (pitch and roll free, on the
shared table) and its control ``shared`` (planar, on the same table); ``zoned`` (the ring of rigid
and flexible zones, 6 mm zones of 2 hinges).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from donuts_core.args import nonneg_int, positive_int
from experiments.common import bench_study_parser, format_counts, parse_study_args, run_main, run_trials, write_json
from experiments.wide_box import BOX, TIMESTEP_S, drive_N, points, wide_box_trial

#: the gear-like move's switching, fixed before the study ran (module docstring)
GEAR_VARIANT = "sequential"
#: variants reported beside it, for findings (c) and (d)
BESIDE: tuple[str, ...] = ("sync",)
#: N, the compressive load of finding (d), toward the pivot's centre
LOAD_N = 0.3
#: the fine box: each constant within x/÷ this factor of its point
FINE_FACTOR = 1.25
#: seed offset of the confirmation trials (fresh seeds, never used by the screen)
CONFIRM_SEED_OFFSET = 100_000
#: finding -> (threshold on the success rate, True: at least / False: at most)
THRESHOLDS = {"a": (0.9, True), "b": (0.8, True), "c": (0.2, False), "d_load": (0.6, True), "d_half": (0.6, True)}
POINT_KEYS = tuple(b[0] for b in BOX)
#: structural candidates (issue 29 section 2) as the profile keys that switch them on, applied at
#: every point; "none" is the model as it is (section 1). A module free to pitch and roll stands on
#: the shared table (the loaded feet carry a planar module), so "shared" is its control: the
#: planar module on the same table, the same points and seeds.
CANDIDATES: dict[str, dict[str, str]] = {
    "none": {},
    "shared": {"numerics.table_contact": "shared"},
    "free": {"numerics.table_contact": "shared", "numerics.module_dofs": "free"},
    # the ring of rigid and flexible zones (docs/bench_inference.md 2.3): zones of 6 mm (chosen
    # from the geometry) of 2 hinges; the point's hinge stiffness is the zone's (its fit to k_s on
    # bench is 1.2 % above the uniform ring's, experiments.zoned_ring, well inside the box's range)
    "zoned": {"geometry.flex_zone_length_m": "0.006", "geometry.flex_zone_hinges": "2"},
}
#: when no screened point meets every threshold, this many closest points (:func:`closeness`) are
#: confirmed on fresh seeds instead: the closest candidate and the findings it misses
CLOSEST = 2


def tipping_screen(profile: str) -> dict[str, float]:
    """The statics of a free module (candidate ``free``; the screen before the simulation): its
    mass, centre-of-mass height, SEP-plane height and the distance from its centre to the nearest
    tipping edge (the line through two neighbouring feet), all from the compiled model; then

    * ``mu_tip``: the table friction above which an in-plane push at the SEP plane, held by the
      table's friction, would tip the module before it slides (d / h_sep);
    * ``force_tip_N``: the unbalanced in-plane SEP force that lifts a sliding module's trailing
      feet, the table's friction left out (it opposes the tipping): m g d / (h_com - h_sep).
    """
    import mujoco

    from donuts_core.constants import GRAVITY_M_PER_S2
    from donuts_mj.model import probes
    from donuts_mj.model.params import load_profile
    from donuts_mj.model.readback import foot_geoms

    prof = load_profile(profile).with_overrides(CANDIDATES["free"])
    col, data = probes.single_module(prof)
    m = col.model
    mujoco.mj_forward(m, data)
    bodies = np.flatnonzero(col.handles.body_module == 0)
    mass = float(m.body_mass[bodies].sum())
    h_com = float((m.body_mass[bodies] * data.xipos[bodies, 2]).sum() / mass)
    h_sep = float(data.site_xpos[col.handles.sep_site[0], 2].mean())
    feet = data.geom_xpos[foot_geoms(m, 0), :2]
    centre = feet.mean(axis=0)
    order = np.argsort(np.arctan2(*(feet - centre).T[::-1]))
    ring = feet[order] - centre
    d = min(
        abs(float((b - a)[0] * a[1] - (b - a)[1] * a[0])) / float(np.linalg.norm(b - a))
        for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True)
    )
    return {
        "mass_kg": mass,
        "com_height_m": h_com,
        "sep_plane_m": h_sep,
        "tipping_edge_m": d,
        "mu_tip": d / h_sep,
        "force_tip_N": mass * GRAVITY_M_PER_S2 * d / (h_com - h_sep) if h_com > h_sep else math.inf,
    }


def findings(variant: str = GEAR_VARIANT) -> dict[str, dict[str, Any]]:
    """The trial parameters of each finding, apart from the point (mass scale applied by :func:`trial_list`)."""
    gear = {"primitive": "gear", "variant": variant}
    return {
        "a": {"primitive": "rotation-translation"},
        "b": {"primitive": "rotation"},
        "c": dict(gear),
        "d_load": gear | {"load_N": LOAD_N},
        "d_half": gear | {"half_weight": True},
    }


def conditions() -> dict[str, dict[str, Any]]:
    """Every condition run at a point: the four findings with the chosen variant, then (c) and (d)
    with the variants beside it (``c@sync``)."""
    out = findings()
    for v in BESIDE:
        out |= {f"{k}@{v}": p for k, p in findings(v).items() if k.startswith(("c", "d"))}
    return out


def trial_list(
    profile: str,
    pts: list[tuple[str, dict[str, float]]],
    trials: int,
    seed: int,
    step: bool = False,
    candidate: str = "none",
) -> list[dict[str, Any]]:
    """One trial per (named) point, condition and seed ``seed + k`` (the same seeds at every point);
    ``step``: every pulse changes the level as a step (pulse-by-pulse actuation), not a ramp;
    ``candidate``: the structural candidate's profile keys (:data:`CANDIDATES`) at every point."""
    plist = []
    shape: dict[str, Any] = {"ramp": False} if step else {}
    shape |= {f"set.{k}": v for k, v in CANDIDATES[candidate].items()}
    for label, pt in pts:
        for name, cond in conditions().items():
            c = dict(cond)
            mass = float(pt["mass_scale"]) * (0.5 if c.pop("half_weight", False) else 1.0)
            for k in range(trials):
                plist.append(
                    {
                        "profile": profile,
                        **pt,
                        **c,
                        "mass_scale": mass,
                        "point": label,
                        "finding": name,
                        "set.numerics.timestep_s": TIMESTEP_S,
                        **shape,
                        "mc_seed": seed + k,
                    }
                )
    return plist


def joint_trial(params: dict[str, Any]) -> dict[str, Any]:
    """One trial (``wide_box_trial`` without the bookkeeping keys)."""
    p = {k: v for k, v in params.items() if k not in ("point", "finding")}
    return wide_box_trial(p)


def fine_points(centre: dict[str, float], n: int, seed: int) -> list[dict[str, float]]:
    """``n`` points log-uniform within x/÷ FINE_FACTOR of ``centre`` in every constant."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append({k: float(f"{centre[k] * FINE_FACTOR ** rng.uniform(-1.0, 1.0):.4g}") for k in POINT_KEYS})
    return out


def rates(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per point: its constants and, per condition, successes / trials and the outcome counts."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        pt = out.setdefault(str(r["point"]), {"point": {}, "findings": {}})
        if not pt["point"] or r["finding"] == "a":
            pt["point"] = {k: float(r[k]) for k in POINT_KEYS}
        f = pt["findings"].setdefault(str(r["finding"]), {"trials": 0, "successes": 0, "counts": Counter()})
        f["trials"] += 1
        f["successes"] += r["outcome"] == "success"
        f["counts"][str(r["outcome"])] += 1
    for pt in out.values():
        for f in pt["findings"].values():
            f["counts"] = dict(f["counts"])
            f["rate"] = f["successes"] / f["trials"]
    return out


def meets(point: dict[str, Any], finding: str) -> bool:
    """Whether ``point``'s rate for ``finding`` meets its threshold (:data:`THRESHOLDS`)."""
    f = point["findings"].get(finding)
    if f is None:
        return False
    level, at_least = THRESHOLDS[finding]
    return f["rate"] >= level - 1e-12 if at_least else f["rate"] <= level + 1e-12


def reproduces(point: dict[str, Any]) -> bool:
    return all(meets(point, k) for k in THRESHOLDS)


def closeness(point: dict[str, Any]) -> tuple[int, float]:
    """(findings met, minus the summed shortfall of the others below their thresholds): larger is closer."""
    short = 0.0
    for finding, (level, at_least) in THRESHOLDS.items():
        rate = point["findings"].get(finding, {}).get("rate", 0.0 if at_least else 1.0)
        short += max(0.0, level - rate) if at_least else max(0.0, rate - level)
    return sum(meets(point, f) for f in THRESHOLDS), -short


def misses(point: dict[str, Any]) -> list[str]:
    return [f for f in THRESHOLDS if not meets(point, f)]


def regions(pts: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """For every finding: how many points meet it and the range of each constant over them."""
    out = {}
    for finding in THRESHOLDS:
        good = [p["point"] for p in pts.values() if meets(p, finding)]
        out[finding] = {
            "points": len(good),
            "of": len(pts),
            "ranges": {k: [min(g[k] for g in good), max(g[k] for g in good)] for k in POINT_KEYS} if good else {},
        }
    return out


def drive_ranges(pts: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Drive (``wide_box.drive_N``: pull / (table mu x mass scale), N) of the points meeting (a) and
    (b): lowest, median, highest; and how many points lie in the band where both ranges overlap."""
    out: dict[str, Any] = {}
    for finding in ("a", "b"):
        d = sorted(drive_N(p["point"]) for p in pts.values() if meets(p, finding))
        out[finding] = [round(d[0], 1), round(float(np.median(d)), 1), round(d[-1], 1)] if d else []
    if out["a"] and out["b"]:
        lo, hi = out["a"][0], out["b"][2]
        band = [p for p in pts.values() if lo <= drive_N(p["point"]) <= hi]
        out["band_points"] = len(band)
        out["band_both"] = sum(meets(p, "a") and meets(p, "b") for p in band)
    return out


def median_and_largest_tilt(rows: list[dict[str, Any]]) -> list[float] | None:
    """The median and the largest of the trials' largest tilt (``max_tilt_deg``, deg; 0 for planar
    modules), trials stored before the tilt was recorded left out; None if none has it."""
    t = [float(r["max_tilt_deg"]) for r in rows if r.get("max_tilt_deg") is not None]
    return [round(float(np.median(t)), 4), round(max(t), 4)] if t else None


def tilt_summary(rows: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per condition: :func:`median_and_largest_tilt` of its trials (conditions without a tilt left out)."""
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(str(r["finding"]), []).append(r)
    out = {k: median_and_largest_tilt(v) for k, v in sorted(by.items())}
    return {k: v for k, v in out.items() if v is not None}


def report(
    profile: str,
    screen: dict[str, Any],
    confirm: dict[str, Any],
    reg: dict[str, Any],
    step: bool = False,
    candidate: str = "none",
    tilt: dict[str, list[float]] | None = None,
) -> str:
    names = list(conditions())
    pulses = ", pulses as steps" if step else ""
    keys = ", ".join(f"{k} = {v}" for k, v in CANDIDATES[candidate].items())
    cand = f", candidate `{candidate}` ({keys})" if keys else ""
    lines = [
        f"# The joint check (profile `{profile}`{pulses}{cand}; gear-like variant `{GEAR_VARIANT}`, beside it "
        f"{', '.join(BESIDE) or '-'}; load {LOAD_N:g} N)",
        "",
        "## Screened points: successes / trials per finding",
        "",
        "| point | " + " | ".join(POINT_KEYS) + " | " + " | ".join(names) + " |",
        "|---|" + "---|" * (len(POINT_KEYS) + len(names)),
    ]

    def row(name: str, p: dict[str, Any]) -> str:
        cells = [f"{p['point'][k]:g}" for k in POINT_KEYS]
        for c in names:
            f = p["findings"].get(c)
            cells.append("-" if f is None else f"{f['successes']}/{f['trials']}")
        return f"| {name} | " + " | ".join(cells) + " |"

    for name, p in sorted(screen.items()):
        lines.append(row(name, p))
    lines += ["", "## Confirmed on fresh seeds", ""]
    if confirm:
        lines += [lines[4], lines[5]]
        lines += [row(name, p) for name, p in sorted(confirm.items())]
        lines.append("")
        for name, p in sorted(confirm.items()):
            c = p["findings"].get("c", {}).get("counts", {})
            verdict = "REPRODUCES the bench" if reproduces(p) else f"misses {', '.join(misses(p))}"
            lines.append(f"* {name}: {verdict}; (c) {format_counts(c)}")
        if not any(reproduces(p) for p in screen.values()):
            lines.append("")
            lines.append(
                f"No screened point met every threshold on its screen trials; the {len(confirm)} closest "
                "(most findings met, then the smallest shortfall) were confirmed instead."
            )
    won = [n for n, p in confirm.items() if reproduces(p)]
    lines += [
        "",
        f"**Points that reproduce the bench: {', '.join(won) if won else 'none'}.**",
        "",
        "## Where each finding holds (screened points meeting its threshold)",
        "",
        "| finding | threshold | points | " + " | ".join(POINT_KEYS) + " |",
        "|---|---|---|" + "---|" * len(POINT_KEYS),
    ]
    for finding, r in reg.items():
        level, at_least = THRESHOLDS[finding]
        rng = [f"{r['ranges'][k][0]:g}-{r['ranges'][k][1]:g}" if r["ranges"] else "-" for k in POINT_KEYS]
        lines.append(
            f"| {finding} | {'>=' if at_least else '<='} {level:.0%} | {r['points']}/{r['of']} | "
            + " | ".join(rng)
            + " |"
        )
    dr = drive_ranges(screen)
    lines += ["", "## Drive (pull / (table mu x mass scale), N) where (a) and (b) hold: lowest, median, highest", ""]
    lines += [f"* ({f}): {dr[f] or '-'}" for f in ("a", "b")]
    if "band_points" in dr:
        lines.append(
            f"* points between (a)'s lowest and (b)'s highest drive: {dr['band_points']}, both met at {dr['band_both']}"
        )
    if tilt and any(mx > 0.0 for _, mx in tilt.values()):
        lines += ["", "## Tilt off upright (deg): median and largest of each trial's largest, every stage", ""]
        lines += [f"* {k}: {med:g} / {mx:g}" for k, (med, mx) in tilt.items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = bench_study_parser(
        "the joint check of the four bench findings",
        "bench_joint",
        seed=6000,
        trials=2,
        trials_help="screen trials per finding",
    )
    parser.add_argument("--points", type=positive_int, default=128, help="wide-box Sobol points screened")
    parser.add_argument(
        "--fine", type=nonneg_int, default=8, help="fine-box points around each point where (a) succeeded"
    )
    parser.add_argument(
        "--confirm", type=positive_int, default=50, help="fresh-seed trials per finding at a confirmed point"
    )
    parser.add_argument(
        "--candidate",
        choices=sorted(CANDIDATES),
        default="none",
        help="structural candidate (profile keys at every point): free = pitch and roll free on the shared table, "
        "shared = its planar control, zoned = the ring of rigid and flexible zones (6 mm, 2 hinges); "
        "default none, the model as it is",
    )
    parser.add_argument(
        "--step",
        action="store_true",
        help="pulse-by-pulse actuation: each discharge changes the level as a step (default: ramped over 75 ms)",
    )
    args = parse_study_args(parser, argv)
    n, trials, fine, confirm_n = (2, 1, 0, 2) if args.quick else (args.points, args.trials, args.fine, args.confirm)
    args.out.mkdir(parents=True, exist_ok=True)
    pts = [(f"w{i:03d}", pt) for i, pt in enumerate(points(n, args.seed))]
    rows = run_trials(
        joint_trial,
        trial_list(args.profile, pts, trials, args.seed, args.step, args.candidate),
        "bench_joint_screen",
        args=args,
    )
    screen = rates(rows)
    centres = [p["point"] for p in screen.values() if p["findings"]["a"]["successes"] > 0]
    if fine and centres:
        extra = [
            (f"f{i:02d}{j:02d}", q)
            for i, c in enumerate(centres)
            for j, q in enumerate(fine_points(c, fine, args.seed + i))
        ]
        rows_f = run_trials(
            joint_trial,
            trial_list(args.profile, extra, trials, args.seed, args.step, args.candidate),
            "bench_joint_fine",
            args=args,
        )
        rows += rows_f
        screen |= rates(rows_f)
    chosen = [(name, p["point"]) for name, p in sorted(screen.items()) if reproduces(p)]
    if not chosen:  # the closest candidates, confirmed as such (the quick variant: its first point)
        ranked = sorted(screen.items(), key=lambda kv: closeness(kv[1]), reverse=True)
        chosen = [pts[0]] if args.quick else [(name, p["point"]) for name, p in ranked[:CLOSEST]]
    confirm: dict[str, Any] = {}
    if chosen:
        seed = args.seed + CONFIRM_SEED_OFFSET
        rows_c = run_trials(
            joint_trial,
            trial_list(args.profile, chosen, confirm_n, seed, args.step, args.candidate),
            "bench_joint_confirm",
            args=args,
        )
        rows += [r | {"stage": "confirm"} for r in rows_c]
        confirm = rates(rows_c)
    reg = regions(screen)
    tips = tipping_screen(args.profile) if "numerics.module_dofs" in CANDIDATES[args.candidate] else {}
    tilt = tilt_summary(rows)
    write_json(
        args.out / "bench_joint.json",
        {
            "profile": args.profile,
            "gear_variant": GEAR_VARIANT,
            "beside": list(BESIDE),
            "load_N": LOAD_N,
            "pulses": "steps" if args.step else "ramps",
            "candidate": {"name": args.candidate, "profile_keys": CANDIDATES[args.candidate]},
            "tilt_deg": tilt,
            "tipping_screen": tips,
            "thresholds": THRESHOLDS,
            "screen": screen,
            "confirm": confirm,
            "regions": reg,
            "drive": drive_ranges(screen),
            "reproduce": [n for n, p in confirm.items() if reproduces(p)],
            "trials": rows,
        },
    )
    text = report(args.profile, screen, confirm, reg, args.step, args.candidate, tilt)
    if tips:
        text += (
            f"\nTipping statics (the screen; `tipping_screen`): centre of mass {1e3 * tips['com_height_m']:.2f} mm "
            f"above the table, SEP plane {1e3 * tips['sep_plane_m']:.2f} mm, nearest tipping edge "
            f"{1e3 * tips['tipping_edge_m']:.2f} mm from the centre: a push held by friction tips the module only "
            f"above table mu {tips['mu_tip']:.2f}; an unbalanced SEP force lifts a sliding module's trailing feet "
            f"above {tips['force_tip_N']:.2f} N x the mass scale.\n"
        )
    (args.out / "bench_joint.md").write_text(text, encoding="utf-8")
    print(text)
    return 0 if all(math.isfinite(p["findings"]["a"]["rate"]) for p in screen.values()) else 1


if __name__ == "__main__":
    raise SystemExit(run_main(main))

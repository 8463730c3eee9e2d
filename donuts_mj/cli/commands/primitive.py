"""donuts primitive rotation|rotation-translation|gear [options]

Runs a motion primitive physically (``donuts_mj.primitives.trial``), K Monte Carlo trials over the
manufacturing spread, and prints the success rate with its 95 % Wilson interval and the count of
each outcome class. ``--out`` writes the per-trial outcomes and the summary as JSON. Trials run
through ``donuts_core.sweep`` (``--workers``, ``--scheduler``, ``--resume``; the results store goes
to ``--runs DIR``, a temporary folder when not given).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile

from donuts_mj.primitives.schedules import GEAR_VARIANTS, PRIMITIVES, READINGS, ROTATION_VARIANTS
from donuts_core.errors import DonutsError

from donuts_mj.cli.common import parse_sets


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from donuts_core.sweep import add_runner_arguments

    parser.add_argument("primitive", choices=PRIMITIVES)
    parser.add_argument("--reading", choices=READINGS, default=None,
                        help="geometric reading of the move (default roll; see docs/primitives.md)")
    parser.add_argument("--variant", choices=GEAR_VARIANTS + ROTATION_VARIANTS, default=None,
                        help="gear: switching schedule (default sequential); rotation: where the place "
                             "arrays line up (default aligned-end; docs/primitives.md section 0.2)")
    parser.add_argument("--profile", default="nominal", help="nominal | gear-tuned | FILE.toml")
    parser.add_argument("--load", type=float, default=0.0, metavar="NEWTONS",
                        help="compressive load on the mover toward the pivot centre (N)")
    parser.add_argument("--mass-scale", type=float, default=1.0, metavar="X", help="scale every module mass")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a profile parameter, e.g. friction.module=1.0 (repeatable)")
    parser.add_argument("--hold", choices=("fixed", "back", "cluster", "free"), default="fixed",
                        help="how the pivot is held (default fixed: welded rigid)")
    parser.add_argument("--time-scale", type=float, default=1.0, help="stretch the schedule's start times")
    parser.add_argument("--step", action="store_true", help="pulses change the level as steps (default: ramped)")
    parser.add_argument("--no-spread", action="store_true", help="nominal parameters, no manufacturing spread")
    parser.add_argument("--trials", type=int, default=10, metavar="K")
    parser.add_argument("--seed", type=int, default=0, metavar="S")
    parser.add_argument("--rrd", default=None, metavar="FILE", help="rerun recording of trial 0")
    parser.add_argument("--trace", default=None, metavar="FILE.csv",
                        help="time series of trial 0, one row per 10 ms: angles, table and contact forces, "
                             "magnet force and torque, levels of the switched SEPs (donuts_mj.primitives.trial.TRACE_COLUMNS)")
    parser.add_argument("--out", default=None, metavar="result.json")
    parser.add_argument("--runs", default=None, metavar="DIR", help="results store folder (for --resume)")
    add_runner_arguments(parser)


def params_from_args(args: argparse.Namespace) -> dict:
    from donuts_mj.primitives.trial import primitive_of, trial_params, trial_profile

    extra = {}
    if args.time_scale != 1.0:
        extra["time_scale"] = args.time_scale
    if args.step:
        extra["ramp"] = False
    p = trial_params(args.primitive, reading=args.reading, variant=args.variant, profile=args.profile,
                     overrides=parse_sets(args.set), load_N=args.load, mass_scale=args.mass_scale,
                     hold=args.hold, spread=not args.no_spread, **extra)
    trial_profile(p, None)  # validate the profile and overrides before any worker starts
    primitive_of(p)  # and the reading/variant combination
    if args.trials < 1:
        raise DonutsError("--trials must be >= 1")
    if args.mass_scale <= 0:
        raise DonutsError("--mass-scale must be > 0")
    return p


def run(args: argparse.Namespace) -> int:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.montecarlo import monte_carlo
    from donuts_mj.primitives.trial import primitive_of

    params = params_from_args(args)
    prim = primitive_of(params)
    if args.resume and not args.runs:
        raise DonutsError("--resume needs --runs DIR (the folder of the interrupted run)")
    tmp = None
    runs = args.runs
    if runs is None:
        tmp = tempfile.mkdtemp(prefix="donuts-primitive-")
        runs = tmp
    try:
        rows, summary = monte_carlo(params, args.trials, args.seed, runs, name=f"{args.primitive}",
                                    options=RunnerOptions.from_args(args), label=f"primitive {args.primitive}")
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    summary.update({"primitive": prim.name, "reading": prim.reading, "variant": prim.variant,
                    "charges": prim.charges(), "total_charges": prim.total_charges,
                    "energy_J": prim.energy_J(), "moves_per_battery_mover": prim.moves_per_battery(),
                    "params": params, "seed": args.seed})
    lo, hi = summary["ci95"]
    print(f"primitive {prim.name} (reading {prim.reading}, {prim.variant}, profile {args.profile}, "
          f"load {args.load:g} N, mass x{args.mass_scale:g}, pivot {args.hold}): "
          f"success {summary['successes']}/{summary['trials']} = {summary['success_rate']:.0%} "
          f"(95 % CI {lo:.0%}-{hi:.0%})")
    print("  outcomes: " + ", ".join(f"{k} {v}" for k, v in summary["counts"].items()))
    if "success_rate_strict" in summary:
        lo, hi = summary["ci95_strict"]
        print(f"  rigid-disc window (orbit +-7.5 deg, no connector test): {summary['successes_strict']}/"
              f"{summary['trials']} = {summary['success_rate_strict']:.0%} (95 % CI {lo:.0%}-{hi:.0%}); "
              f"mean rest orbit {summary.get('mean_orbit_deg', float('nan')):.1f} deg")
    print(f"  charges: mover {prim.charges()['mover']}, pivot {prim.charges()['pivot']} "
          f"({prim.energy_J()['mover']:.2f} J / {prim.energy_J()['pivot']:.2f} J)")
    if args.out:
        from donuts_core.fileio import atomic_write_json

        atomic_write_json(args.out, {"summary": summary, "trials": rows, "schedule": prim.to_json()})
        print(f"  wrote {args.out}")
    if args.rrd or args.trace:
        from donuts_core.sweep import trial_seed
        from donuts_mj.primitives.trial import run_trial, write_trace_csv

        # the same seed as trial 0 of the sweep: the same trial, bit for bit, now with its trace
        traced = run_trial({**params, "trace": True}, trial_seed(args.seed, 0))
        if args.trace:
            write_trace_csv(args.trace, traced, prim)
            print(f"  wrote {args.trace} (trial 0: {traced['outcome']}, {len(traced['trace'])} rows)")
        if args.rrd:
            write_rrd(args.rrd, traced, prim)
            print(f"  wrote {args.rrd} (trial 0: {traced['outcome']})")
    return 0


def write_rrd(path: str, traced: dict, prim) -> None:
    """A minimal rerun recording: mover/pivot SEP states and the mover pose on a sim-time timeline."""
    import math

    import numpy as np
    try:
        import rerun as rr
    except ImportError:
        raise DonutsError("--rrd needs rerun-sdk (pip install rerun-sdk)") from None
    rec = rr.RecordingStream("donuts_primitive")
    R = 1.0
    ang = np.arange(12) * math.pi / 6
    for row in traced["trace"]:
        if hasattr(rec, "set_time"):
            rec.set_time("sim_time", duration=row["t_s"])
        else:  # pragma: no cover - older rerun
            rec.set_time_seconds("sim_time", row["t_s"])
        # absolute pose: the trace is relative to the (spread-drawn) start angle and orientation
        phi = math.radians(row["orbit_deg"] + traced.get("start_orbit_deg", 0.0))
        th = math.radians(row["turn_deg"] + traced.get("start_theta_deg", 0.0))
        cm = np.array([row["dist_R"] * math.cos(phi), row["dist_R"] * math.sin(phi)])
        for name, centre, theta in (("pivot", np.zeros(2), 0.0), ("mover", cm, th)):
            levels = [row[f"{name}_sep{k:02d}_level"] for k in range(12)]
            pts = centre + R * np.stack([np.cos(ang + theta), np.sin(ang + theta)], axis=1)
            lv = np.asarray(levels)
            colors = np.stack([np.clip(lv, 0, 1) * 255, np.full(12, 80), np.clip(-lv, 0, 1) * 255], axis=1).astype(np.uint8)
            rec.log(f"world/{name}/seps", rr.Points2D(pts, colors=colors, radii=0.08))
            rec.log(f"world/{name}/heading", rr.Arrows2D(origins=[centre], vectors=[[math.cos(theta), math.sin(theta)]]))
    rec.save(path)

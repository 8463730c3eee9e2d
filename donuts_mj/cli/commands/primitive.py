"""donuts primitive rotation|rotation-translation|gear [options]

Runs a motion primitive physically (``donuts_mj.primitives.trial``), K Monte Carlo trials over the
manufacturing spread, and prints the success rate with its 95 % Wilson interval and the count of
each outcome class. ``--out`` writes the per-trial outcomes and the summary as JSON. Trials run
through ``donuts_core.sweep`` (``--workers``, ``--scheduler``, ``--resume``); the per-trial results
store goes next to ``--out`` (``result.json`` -> ``result.runs/``), so that rerunning the same
command with ``--resume`` continues an interrupted run; ``--runs DIR`` puts it elsewhere. Without
``--out`` or ``--runs`` the store is temporary (removed at the end, not resumable). Trials are
batched on threads of this process (``--threads``; the default with the native SEP plugin and no
``--workers``/``--scheduler``).

Every value is checked before the first trial runs (a profile override exactly as a profile file,
the outputs writable). A trial that raises (a simulation that blew up) is an error, not an
outcome: the command writes its result, counting the errors, and exits with status 1.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
from pathlib import Path

from donuts_core.args import (
    finite_float,
    nonneg_int,
    positive_float,
    profile_name,
    thread_count,
    time_scale_factor,
    trial_count,
)
from donuts_core.errors import DonutsError, TrialsFailed
from donuts_core.fileio import check_writable
from donuts_mj.cli.common import parse_sets
from donuts_mj.primitives.schedules import GEAR_VARIANTS, PRIMITIVES, READINGS, ROTATION_VARIANTS
from donuts_mj.primitives.trial import CLI_DEFAULT_PROFILE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from donuts_core.sweep import add_runner_arguments

    parser.add_argument("primitive", choices=PRIMITIVES, help="which motion primitive (paper 3.2)")
    parser.add_argument(
        "--reading",
        choices=READINGS,
        default=None,
        help="geometric reading of the move (default roll; see docs/primitives.md)",
    )
    parser.add_argument(
        "--variant",
        choices=GEAR_VARIANTS + ROTATION_VARIANTS,
        default=None,
        help="gear: switching schedule (default sequential, or the tuned profile's); rotation: "
        "where the place arrays line up (default aligned-end; docs/primitives.md section 0.2)",
    )
    parser.add_argument(
        "--profile",
        type=profile_name,
        default=CLI_DEFAULT_PROFILE,
        help=f"a shipped profile (default {CLI_DEFAULT_PROFILE}, the bench calibration's output; nominal: "
        "the paper's constants only) or FILE.toml",
    )
    parser.add_argument(
        "--load",
        type=finite_float,
        default=0.0,
        metavar="NEWTONS",
        help="compressive load on the mover toward the pivot centre (N)",
    )
    parser.add_argument("--mass-scale", type=positive_float, default=1.0, metavar="X", help="scale every module mass")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a profile parameter, e.g. friction.module=1.0 (repeatable; default none)",
    )
    parser.add_argument(
        "--hold",
        choices=("fixed", "back", "cluster", "free"),
        default="fixed",
        help="how the pivot is held (fixed: welded rigid; docs/primitives.md)",
    )
    parser.add_argument(
        "--time-scale",
        type=time_scale_factor,
        default=1.0,
        help="stretch the schedule's start times (each pulse stays 75 ms)",
    )
    parser.add_argument("--step", action="store_true", help="pulses change the level as steps (default: ramped)")
    parser.add_argument(
        "--free-places",
        default=None,
        metavar="LETTERS",
        help="states of the places the paper's sequence leaves free (X, 'any state'): one of N, S, O "
        "per X place, the mover's array first, e.g. OOSO for the rotation-translation's mover "
        "places 1, 4 and pivot places 1, 4 (default: all off)",
    )
    parser.add_argument("--no-spread", action="store_true", help="nominal parameters, no manufacturing spread")
    parser.add_argument("--trials", type=trial_count, default=10, metavar="K", help="Monte Carlo trials")
    parser.add_argument(
        "--seed",
        type=nonneg_int,
        default=0,
        metavar="S",
        help="seed of the sweep: trial k draws its spread from trial_seed(S, k)",
    )
    parser.add_argument("--rrd", default=None, metavar="FILE", help="rerun recording of trial 0 (default: none)")
    parser.add_argument(
        "--threads",
        type=thread_count,
        default=None,
        metavar="N",
        help="batched: run the trials on N threads of this process (trials whose draws give "
        "the same model share it; the same results as worker processes). Default: the "
        "cores available, when the native SEP plugin runs and neither --workers nor "
        "--scheduler is given",
    )
    parser.add_argument(
        "--trace",
        default=None,
        metavar="FILE.csv",
        help="time series of trial 0, one row per 10 ms: angles, table and contact forces, "
        "magnet force and torque, levels of the switched SEPs (donuts_mj.primitives.trial."
        "TRACE_COLUMNS; default: none)",
    )
    parser.add_argument(
        "--out",
        default=None,
        metavar="result.json",
        help="write the summary and every trial as JSON (default: print only)",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace an existing --out, --rrd or --trace (default: refuse)"
    )
    parser.add_argument(
        "--runs",
        default=None,
        metavar="DIR",
        help="results store folder (default: OUT.runs/ next to --out; without --out a temporary folder)",
    )
    add_runner_arguments(
        parser,
        resume_help="continue the interrupted run of the same command: its results "
        "store is OUT.runs/ (or --runs DIR); refused if the trials differ",
    )


def store_dir(args: argparse.Namespace) -> Path | None:
    """Where the per-trial results store goes: --runs, else OUT.runs/ beside --out, else None (temporary)."""
    if args.runs:
        return Path(args.runs)
    if args.out:
        out = Path(args.out)
        return out.with_name(f"{out.stem}.runs")
    return None


def params_from_args(args: argparse.Namespace) -> dict:
    from donuts_mj.primitives.trial import primitive_of, trial_params, trial_profile

    extra = {}
    if args.time_scale != 1.0:
        extra["time_scale"] = args.time_scale
    if args.step:
        extra["ramp"] = False
    if args.free_places is not None:
        extra["free_places"] = args.free_places
    p = trial_params(
        args.primitive,
        reading=args.reading,
        variant=args.variant,
        profile=args.profile,
        overrides=parse_sets(args.set),
        load_N=args.load,
        mass_scale=args.mass_scale,
        hold=args.hold,
        spread=not args.no_spread,
        **extra,
    )
    trial_profile(p, None)  # validate the profile and overrides before any worker starts
    primitive_of(p)  # and the reading/variant combination
    return p


def print_calibration_caveat(params: dict) -> None:
    """One line when the profile's calibrated constants are not a fit (their sources say so); a
    constant the run overrides (``--set``) is not the profile's any more and is not named."""
    from donuts_mj.model.params import load_profile

    overridden = set(params.get("overrides", {}))
    keys = [k for k in load_profile(params["profile"]).not_plausible() if k not in overridden]
    if keys:
        print(
            f"  note: profile {params['profile']}: {', '.join(keys)} are the best point its calibration "
            "found, not a fit (no point reproduced the bench; docs/calibration.md 3)"
        )


def check_outputs(args: argparse.Namespace) -> Path | None:
    """Refuse, before any trial, outputs that cannot be written or would replace a user's file."""
    runs = store_dir(args)
    if args.resume and runs is None:
        raise DonutsError(
            "--resume needs --out FILE (its results store is FILE.runs/) or --runs DIR: "
            "without them a run keeps no store"
        )
    check_writable(args.out, "--out", force=bool(args.force or args.resume))
    check_writable(runs, "--runs" if args.runs else "the results store (OUT.runs/)", folder=True)
    check_writable(args.rrd, "--rrd", force=bool(args.force))
    check_writable(args.trace, "--trace", force=bool(args.force))
    named = [
        (o, Path(p).resolve())
        for o, p in (("--out", args.out), ("--rrd", args.rrd), ("--trace", args.trace))
        if p is not None
    ]
    for i, (o1, p1) in enumerate(named):
        for o2, p2 in named[i + 1 :]:
            if p1 == p2:
                raise DonutsError(f"{o1} and {o2} name the same file {p1}")
    return runs


def batch_threads(args: argparse.Namespace) -> int | None:
    """Threads of the batched run, or None for worker processes: --threads if given; else, with the
    native SEP plugin (its stepping releases the GIL) and no --workers / --scheduler, the cores
    available (docs/speed.md: faster than worker processes, the same rows)."""
    from donuts_core.sweep.backends import default_workers
    from donuts_mj import native

    if args.threads is not None:
        return int(args.threads)
    if args.workers is not None or args.scheduler is not None:
        return None
    return default_workers() if native.resolve_backend(None) == "native" else None


def run(args: argparse.Namespace) -> int:
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.primitives.montecarlo import monte_carlo
    from donuts_mj.primitives.trial import primitive_of

    params = params_from_args(args)
    prim = primitive_of(params)
    runs = check_outputs(args)
    tmp = None if runs is not None else tempfile.mkdtemp(prefix="donuts-primitive-")
    out_dir: Path | str = runs if runs is not None else str(tmp)
    try:
        rows, summary = monte_carlo(
            params,
            args.trials,
            args.seed,
            out_dir,
            name=f"{args.primitive}",
            options=RunnerOptions.from_args(args),
            label=f"primitive {args.primitive}",
            ephemeral=tmp is not None,
            threads=batch_threads(args),
        )
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    summary.update(
        {
            "primitive": prim.name,
            "reading": prim.reading,
            "variant": prim.variant,
            "charges": prim.charges(),
            "total_charges": prim.total_charges,
            "energy_J": prim.energy_J(),
            # a mover that switches nothing (reading same-sep) spends no charge: no limit, null in
            # JSON (infinity is not JSON; the result file was not written, with a traceback)
            "moves_per_battery_mover": None if math.isinf(prim.moves_per_battery()) else prim.moves_per_battery(),
            "params": params,
            "seed": args.seed,
        }
    )
    lo, hi = summary["ci95"]
    print(
        f"primitive {prim.name} (reading {prim.reading}, {prim.variant}, profile {args.profile}, "
        f"load {args.load:g} N, mass x{args.mass_scale:g}, pivot {args.hold}): "
        f"success {summary['successes']}/{summary['trials']} = "
        f"{'-' if summary['success_rate'] is None else format(summary['success_rate'], '.0%')} "
        f"(95 % CI {lo:.0%}-{hi:.0%})"
    )
    print("  outcomes: " + ", ".join(f"{k} {v}" for k, v in summary["counts"].items()))
    print_calibration_caveat(params)
    if "success_rate_strict" in summary:
        lo, hi = summary["ci95_strict"]
        print(
            f"  rigid-disc window (orbit +-7.5 deg, no connector test): {summary['successes_strict']}/"
            f"{summary['trials']} = {summary['success_rate_strict']:.0%} (95 % CI {lo:.0%}-{hi:.0%}); "
            f"mean rest orbit {summary.get('mean_orbit_deg', float('nan')):.1f} deg"
        )
    print(
        f"  charges: mover {prim.charges()['mover']}, pivot {prim.charges()['pivot']} "
        f"({prim.energy_J()['mover']:.2f} J / {prim.energy_J()['pivot']:.2f} J)"
    )
    if args.out:
        from donuts_core.fileio import atomic_write_json

        atomic_write_json(args.out, {"summary": summary, "trials": rows, "schedule": prim.to_json()})
        print(f"  wrote {args.out} (per-trial store: {runs})")
    if (args.rrd or args.trace) and rows[0].get("error"):
        print(f"  trial 0 raised ({rows[0]['error']}): no --trace / --rrd written")
    elif args.rrd or args.trace:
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
    if summary["errors"]:
        first = next(r["error"] for r in rows if r.get("error"))
        raise TrialsFailed(
            f"{summary['errors']} of {args.trials} trials raised (first: {first}); they are counted "
            f"as errors, not outcomes{f', in {args.out}' if args.out else ''}"
        )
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
        rec.set_time("sim_time", duration=row["t_s"])
        # absolute pose: the trace is relative to the (spread-drawn) start angle and orientation
        phi = math.radians(row["orbit_deg"] + traced.get("start_orbit_deg", 0.0))
        th = math.radians(row["turn_deg"] + traced.get("start_theta_deg", 0.0))
        cm = np.array([row["dist_R"] * math.cos(phi), row["dist_R"] * math.sin(phi)])
        for name, centre, theta in (("pivot", np.zeros(2), 0.0), ("mover", cm, th)):
            levels = [row[f"{name}_sep{k:02d}_level"] for k in range(12)]
            pts = centre + R * np.stack([np.cos(ang + theta), np.sin(ang + theta)], axis=1)
            lv = np.asarray(levels)
            colors = np.stack([np.clip(lv, 0, 1) * 255, np.full(12, 80), np.clip(-lv, 0, 1) * 255], axis=1).astype(
                np.uint8
            )
            rec.log(f"world/{name}/seps", rr.Points2D(pts, colors=colors, radii=0.08))
            rec.log(
                f"world/{name}/heading", rr.Arrows2D(origins=[centre], vectors=[[math.cos(theta), math.sin(theta)]])
            )
    rec.save(path)

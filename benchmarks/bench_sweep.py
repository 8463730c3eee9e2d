"""Sweep-runner benchmark (not a test): trials per minute on 1 and 2 workers, local vs Dask.

    python benchmarks/bench_sweep.py [--trials 16] [--overhead-trials 400] [--json out.json]

* physics trial: two DONUT modules (``planners.scenarios.ts1(2)``, the MuJoCo model of
  ``donuts_mj.model.collective`` stepped by ``donuts_mj.sim``), the second nudged by a seeded random offset,
  the facing SEPs on, simulated for ``--sim-s`` seconds (about 0.4 s of CPU per trial at the default 0.5 s);
* planner trial: faf1 on a seeded TS2 configuration of 10 modules, up to ``--moves`` moves.

Each is swept with the local process pool (``--workers 1`` and ``2``) and on a Dask
``LocalCluster`` of 2 single-threaded worker processes (started once, outside the timing).
Reported: trials/min end to end (pool start or client connection included) and steady state
(between the first and the last result), the 2-worker speed-up, and the per-trial overhead of
each backend, measured with a trial that does nothing: (wall(N) - wall(N/10)) / (0.9 N), which
cancels the start-up cost.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from donuts_core.sweep import RunnerOptions, Sweep, TrialResult, synthetic_trial  # noqa: E402


def physics_trial(params: dict[str, Any], seed: int) -> dict[str, Any]:
    """Two TS1 modules, the second nudged at random, facing SEPs on; simulate and report the gap."""
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.model.collective import Layout, build_collective
    from donuts_mj.model.params import load_profile
    from donuts_mj.model.readback import module_centres_R
    from donuts_mj.sim import Simulation
    from planners.scenarios import ts1

    c0 = time.process_time()
    rng = np.random.default_rng(seed)
    centres = np.array(ts1(2).modules, dtype=float)
    centres[1] += rng.uniform(0.0, 0.05, size=2)  # a gap of up to 0.05 R
    profile = load_profile("nominal")
    col = build_collective(Layout.of(centres), profile)
    d = centres[1] - centres[0]
    k = int(round(math.degrees(math.atan2(d[1], d[0])) / 30.0)) % 12
    levels = np.zeros((2, 12))
    levels[0, k], levels[1, (k + 6) % 12] = 1.0, -1.0
    sim = Simulation(
        col.model,
        col.make_data(),
        profile,
        SEPBank(2, profile.sep_params(), initial_levels=levels),
        handles=col.handles,
    )
    sim.run_until(float(params["sim_s"]))
    c = module_centres_R(sim.data, sim.handles)
    return {
        "distance_R": float(np.hypot(*(c[1] - c[0]))),
        "touching": len(sim.module_state().touching),
        "sim_s": sim.time,
        "cpu_s": time.process_time() - c0,
    }


def planner_trial(params: dict[str, Any], seed: int) -> dict[str, Any]:
    """faf1 on the TS2 configuration ``params['config']`` (10 modules)."""
    from planners.registry import get_planner
    from planners.scenarios import ts2

    c0 = time.process_time()
    sc = ts2(10, int(params["config"]))
    res = get_planner("faf1")(sc, seed=int(params["config"]), max_moves=int(params["moves"]))
    return {"converged": res.converged, "moves": len(res.moves), "cpu_s": time.process_time() - c0}


def timed_sweep(fn: Callable[..., Any], params: list[dict], opts: RunnerOptions) -> dict[str, Any]:
    """Run one sweep in a fresh folder; wall time, end-to-end and steady-state trials/min."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    stamps: list[float] = []

    def stamp(_: TrialResult, __: Any) -> None:
        stamps.append(time.perf_counter())

    try:
        t0 = time.perf_counter()
        run = Sweep(fn, params, tmp, name="bench", sweep_seed=1).run(opts, on_result=stamp)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n = len(params)
    if run.summary.error:
        print(f"  warning: {run.summary.error} trials failed, e.g. {run.errors[0].error}", file=sys.stderr)
    steady = (n - 1) / (stamps[-1] - stamps[0]) * 60.0 if n > 1 and stamps[-1] > stamps[0] else None
    trial_s = [r.wall_time_s for r in run.results]
    cpu_s = [r.result["cpu_s"] for r in run.results if r.ok and "cpu_s" in r.result]
    return {
        "trials": n,
        "errors": run.summary.error,
        "wall_s": round(wall, 3),
        "mean_trial_cpu_s": round(float(np.mean(cpu_s)), 4) if cpu_s else None,
        "trials_per_min": round(n / wall * 60.0, 1),
        "steady_trials_per_min": round(steady, 1) if steady else None,
        "mean_trial_s": round(float(np.mean(trial_s)), 4),
        "backend": run.summary.backend,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=16, help="trials per physics / planner sweep")
    p.add_argument("--sim-s", type=float, default=0.5, help="simulated seconds per physics trial")
    p.add_argument("--moves", type=int, default=400, help="faf1 move budget per planner trial")
    p.add_argument("--overhead-trials", type=int, default=400, help="empty trials for the overhead measurement")
    p.add_argument("--no-dask", action="store_true")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()

    cluster = None
    if not args.no_dask:
        from distributed import LocalCluster

        cluster = LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", protocol="tcp", dashboard_address=None
        )
    quiet = {"progress": False}
    backends: list[tuple[str, RunnerOptions]] = [
        ("local x1", RunnerOptions(workers=1, **quiet)),
        ("local x2", RunnerOptions(workers=2, **quiet)),
    ]
    if cluster is not None:
        backends.append(("dask x2", RunnerOptions(scheduler=cluster.scheduler_address, **quiet)))
    studies = {
        "physics": (physics_trial, [{"sim_s": args.sim_s, "i": i} for i in range(args.trials)]),
        "planner": (planner_trial, [{"config": i, "moves": args.moves} for i in range(args.trials)]),
    }
    report: dict[str, Any] = {
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "loadavg_start": os.getloadavg(),
        },
        "args": {k: str(v) for k, v in vars(args).items()},
        "results": [],
    }
    try:
        print(f"load average at start: {os.getloadavg()[0]:.2f}")
        print(
            f"{'trial':<9}{'backend':<10}{'trials':>7}{'wall s':>9}{'/min':>8}{'steady/min':>12}{'trial s':>9}"
            f"{'cpu s':>8}"
        )
        for study, (fn, params) in studies.items():
            by: dict[str, dict] = {}
            for tag, opts in backends:
                r = timed_sweep(fn, params, opts)
                by[tag] = r
                report["results"].append({"trial": study, "backend": tag, **r})
                print(
                    f"{study:<9}{tag:<10}{r['trials']:>7}{r['wall_s']:>9.2f}{r['trials_per_min']:>8.1f}"
                    f"{r['steady_trials_per_min'] or float('nan'):>12.1f}{r['mean_trial_s']:>9.3f}"
                    f"{r['mean_trial_cpu_s'] or float('nan'):>8.3f}",
                    flush=True,
                )
            sp = by["local x2"]["trials_per_min"] / by["local x1"]["trials_per_min"]
            sps = (by["local x2"]["steady_trials_per_min"] or 0) / (by["local x1"]["steady_trials_per_min"] or 1)
            report.setdefault("speedup_2_over_1", {})[study] = {"end_to_end": round(sp, 2), "steady": round(sps, 2)}
            print(f"{study}: speed-up 2 workers / 1 worker = {sp:.2f} end to end, {sps:.2f} steady")

        n = args.overhead_trials
        big = [{"n": 1} for _ in range(n)]
        small = big[: max(n // 10, 2)]
        print(f"\nper-trial overhead (empty trial, {n} vs {len(small)} trials, 2 workers):")
        for tag, opts in backends[1:]:
            a, b = timed_sweep(synthetic_trial, small, opts), timed_sweep(synthetic_trial, big, opts)
            per = (b["wall_s"] - a["wall_s"]) / (n - len(small))
            report.setdefault("overhead_ms_per_trial", {})[tag] = round(per * 1000, 3)
            report.setdefault("startup_s", {})[tag] = round(a["wall_s"] - per * len(small), 3)
            print(f"  {tag:<10}{1000 * per:8.2f} ms/trial   start-up {a['wall_s'] - per * len(small):6.2f} s")
        o = report["overhead_ms_per_trial"]
        if "dask x2" in o:
            print(f"  dask - local = {o['dask x2'] - o['local x2']:.2f} ms/trial")
    finally:
        if cluster is not None:
            cluster.close()
    report["machine"]["loadavg_end"] = os.getloadavg()
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

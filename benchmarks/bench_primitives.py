"""Trials per minute of the physical primitives on this machine.

    python benchmarks/bench_primitives.py [--trials 4] [--workers 0 2] [--json FILE]

For each primitive, runs --trials Monte Carlo trials through donuts_core.sweep with each worker
count and prints trials/min, the simulated seconds per trial and the real-time factor.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives.montecarlo import monte_carlo
from donuts_mj.primitives.trial import trial_params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    load = os.getloadavg()[0]
    for prim in ("rotation", "rotation-translation", "gear"):
        for w in a.workers:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                res, summ = monte_carlo(trial_params(prim), a.trials, 0, d, name="bench",
                                        options=RunnerOptions(workers=w, progress=False))
                wall = time.perf_counter() - t0
            sim = sum(r.get("sim_s", 0.0) for r in res) / max(1, len(res))
            per = sum(r.get("sim_wall_s", 0.0) for r in res) / max(1, len(res))
            row = {"primitive": prim, "workers": w, "trials": a.trials, "wall_s": round(wall, 2),
                   "trials_per_min": round(a.trials / wall * 60, 1), "sim_s_per_trial": round(sim, 3),
                   "real_time_factor": round(sim / per, 2) if per else None}
            rows.append(row)
            print(f"{prim:22s} workers {w}: {row['trials_per_min']:6.1f} trials/min  "
                  f"({row['sim_s_per_trial']} s simulated per trial, real-time factor {row['real_time_factor']})", flush=True)
    print(f"load average at start: {load:.1f} on {os.cpu_count()} cores")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"load_average": load, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

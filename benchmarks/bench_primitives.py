"""Trials per minute of the physical primitives on this machine.

    python benchmarks/bench_primitives.py [--trials 4] [--workers 0 2] [--backends python native]
        [--json FILE]

For each primitive, runs --trials Monte Carlo trials through donuts_core.sweep with each worker
count and each magnet backend (``DONUTS_SEP_BACKEND``: python = the numba/numpy path, native =
the SEP plugin inside mj_step; default: the auto choice only) and prints trials/min, the
simulated seconds per trial and the real-time factor. The outcomes of the two backends are
compared trial by trial (same seeds).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives.montecarlo import monte_carlo
from donuts_mj.primitives.trial import trial_params


def _set_backend(value: str | None) -> None:
    if value is None:
        os.environ.pop("DONUTS_SEP_BACKEND", None)
    else:
        os.environ["DONUTS_SEP_BACKEND"] = value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    ap.add_argument("--backends", nargs="+", default=[None], choices=["python", "native", "auto"],
                    help="magnet backends to compare (DONUTS_SEP_BACKEND for the trials)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    load = os.getloadavg()[0]
    saved = os.environ.get("DONUTS_SEP_BACKEND")
    outcomes: dict[tuple[str, int], dict[str, list]] = {}
    try:
        for prim in ("rotation", "rotation-translation", "gear"):
            for w in a.workers:
                for backend in a.backends:
                    _set_backend(backend if backend is not None else saved)  # read by the trials and workers
                    with tempfile.TemporaryDirectory() as d:
                        t0 = time.perf_counter()
                        res, summ = monte_carlo(trial_params(prim), a.trials, 0, d, name="bench",
                                                options=RunnerOptions(workers=w, progress=False))
                        wall = time.perf_counter() - t0
                    sim = sum(r.get("sim_s", 0.0) for r in res) / max(1, len(res))
                    per = sum(r.get("sim_wall_s", 0.0) for r in res) / max(1, len(res))
                    row = {"primitive": prim, "workers": w, "backend": backend or "auto", "trials": a.trials,
                           "wall_s": round(wall, 2), "trials_per_min": round(a.trials / wall * 60, 1),
                           "sim_s_per_trial": round(sim, 3), "real_time_factor": round(sim / per, 2) if per else None,
                           "success_rate": summ.get("success_rate"), "counts": summ.get("counts")}
                    rows.append(row)
                    outcomes.setdefault((prim, w), {})[backend or "auto"] = [r.get("outcome") for r in res]
                    print(f"{prim:22s} workers {w} {row['backend']:6s}: {row['trials_per_min']:6.1f} trials/min  "
                          f"({row['sim_s_per_trial']} s simulated per trial, real-time factor "
                          f"{row['real_time_factor']}), success {row['success_rate']}", flush=True)
    finally:
        _set_backend(saved)
    same = {f"{p} workers {w}": sum(x == y for x, y in zip(*v.values())) for (p, w), v in outcomes.items()
            if len(v) == 2}
    if same:
        print(f"trials with the same outcome on both backends (of {a.trials}): {same}")
    print(f"load average at start: {load:.1f} on {os.cpu_count()} cores")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"command": "python benchmarks/bench_primitives.py " + " ".join(sys.argv[1:] if argv is None else argv),
                       "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "load_average": load,
                       "load_average_end": os.getloadavg()[0], "same_outcome": same, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

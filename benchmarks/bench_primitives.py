"""Trials per minute of the physical primitives on this machine.

    python benchmarks/bench_primitives.py [--trials 4] [--workers 0 2] [--threads 2] [--backends python native]
        [--primitives rotation gear] [--rounds R] [--json FILE]

For each primitive, runs --trials Monte Carlo trials through donuts_core.sweep with each worker
count and each magnet backend (``DONUTS_SEP_BACKEND``: python = the numba/numpy path, native =
the SEP plugin inside mj_step; default: the auto choice only) and prints trials/min, the
simulated seconds per trial and the real-time factor. The outcomes of the two backends are
compared trial by trial (same seeds). ``--threads N``: also the batched run (``monte_carlo(...,
threads=N)``: the trials on N threads of one process) of each backend, and whether its rows equal
the first mode's rows exactly (every column but the wall time ``sim_wall_s``). ``--rounds R``: every
mode R times, the order rotated per round, and the median trials/min of each.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives.montecarlo import monte_carlo
from donuts_mj.primitives.trial import trial_params


def _set_backend(value: str | None) -> None:
    if value is None:
        os.environ.pop("DONUTS_SEP_BACKEND", None)
    else:
        os.environ["DONUTS_SEP_BACKEND"] = value


def _run(prim: str, mode: str, backend: str | None, trials: int) -> tuple[dict, list[dict]]:
    """One Monte Carlo run: mode "workers N" (worker processes, 0 = this process) or "threads N" (batched)."""
    kind, n = mode.split()
    threads = int(n) if kind == "threads" else None
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res, summ = monte_carlo(
            trial_params(prim),
            trials,
            0,
            d,
            name="bench",
            options=RunnerOptions(workers=0 if threads else int(n), progress=False),
            threads=threads,
        )
        wall = time.perf_counter() - t0
    sim = sum(r.get("sim_s", 0.0) for r in res) / max(1, len(res))
    per = sum(r.get("sim_wall_s", 0.0) for r in res) / max(1, len(res))
    row = {
        "primitive": prim,
        "mode": mode,
        "backend": backend or "auto",
        "trials": trials,
        "wall_s": round(wall, 2),
        "trials_per_min": round(trials / wall * 60, 1),
        "sim_s_per_trial": round(sim, 3),
        "real_time_factor": round(sim / per, 2) if per else None,
        "success_rate": summ.get("success_rate"),
        "counts": summ.get("counts"),
        "load_average": round(os.getloadavg()[0], 2),
    }
    return row, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    ap.add_argument(
        "--backends",
        nargs="+",
        default=[None],
        choices=["python", "native", "auto"],
        help="magnet backends to compare (DONUTS_SEP_BACKEND for the trials)",
    )
    ap.add_argument("--threads", type=int, nargs="*", default=[], help="batched runs on this many threads")
    ap.add_argument(
        "--primitives",
        nargs="+",
        default=["rotation", "rotation-translation", "gear"],
        choices=["rotation", "rotation-translation", "gear"],
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="repeat every mode this often, the order rotated each round (a shared machine's load "
        "changes: compare modes within a round)",
    )
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = []
    load = os.getloadavg()[0]
    saved = os.environ.get("DONUTS_SEP_BACKEND")
    outcomes: dict[tuple[str, str], dict[str, list]] = {}
    modes = [*(f"workers {w}" for w in a.workers), *(f"threads {t}" for t in a.threads)]
    try:
        for prim in a.primitives:
            first: dict[str, list] = {}
            for rnd in range(a.rounds):
                for mode in modes[rnd % len(modes) :] + modes[: rnd % len(modes)]:
                    for backend in a.backends:
                        _set_backend(backend if backend is not None else saved)  # read by the trials and workers
                        row, res = _run(prim, mode, backend, a.trials)
                        row["round"] = rnd
                        stripped = [{k: v for k, v in r.items() if k != "sim_wall_s"} for r in res]
                        key = backend or "auto"
                        if key in first:
                            row["rows_identical_to_first"] = stripped == first[key]
                        else:
                            first[key] = stripped
                        rows.append(row)
                        outcomes.setdefault((prim, mode), {})[key] = [r.get("outcome") for r in res]
                        print(
                            f"{prim:22s} round {rnd} {mode:9s} {row['backend']:6s}: {row['trials_per_min']:6.1f} "
                            f"trials/min ({row['sim_s_per_trial']} s simulated per trial, real-time factor "
                            f"{row['real_time_factor']}, load {row['load_average']}), success {row['success_rate']}"
                            + (
                                f", rows identical: {row['rows_identical_to_first']}"
                                if "rows_identical_to_first" in row
                                else ""
                            ),
                            flush=True,
                        )
    finally:
        _set_backend(saved)
    same = {
        f"{p} {m}": sum(x == y for x, y in zip(*v.values(), strict=True))
        for (p, m), v in outcomes.items()
        if len(v) == 2
    }
    if same:
        print(f"trials with the same outcome on both backends (of {a.trials}): {same}")
    medians = {}
    for prim in a.primitives:
        for mode in modes:
            for backend in a.backends:
                v = [
                    r["trials_per_min"]
                    for r in rows
                    if (r["primitive"], r["mode"], r["backend"]) == (prim, mode, backend or "auto")
                ]
                medians[f"{prim} {mode} {backend or 'auto'}"] = float(np.median(v))
                print(f"median {prim} {mode} {backend or 'auto'}: {np.median(v):.1f} trials/min (rounds: {v})")
    print(f"load average at start: {load:.1f} on {os.cpu_count()} cores")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                {
                    "command": "python benchmarks/bench_primitives.py "
                    + " ".join(sys.argv[1:] if argv is None else argv),
                    "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "load_average": load,
                    "load_average_end": os.getloadavg()[0],
                    "same_outcome": same,
                    "median_trials_per_min": medians,
                    "rows": rows,
                },
                f,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Throughput of batched primitive trials (donuts_mj.native.batch) against the same trials one by one.

    python benchmarks/bench_batch.py [--primitive gear] [--trials 8] [--threads 1 2] [--seed 0]
        [--json FILE]

One compiled scene of the primitive (``donuts_mj.trial.build_scene``, nominal profile, pivot held
``fixed``, the SEP plugin in the model), K trials that differ only in their SEP strength (pull
factor drawn from N(F_max, 0.15 N) / F_max, paper 3.1) -- the spread one compiled model can carry.
Each trial runs the primitive's schedule (``Primitive.duration_s``) sampled every 10 steps, as
``donuts_mj.trial.run_trial`` steps it:

* one by one: ``Simulation.step(10)`` per sample with the native backend (the unbatched path);
* batched: ``run_trials`` on ``mujoco.batch`` with each thread count of ``--threads``, each trial
  with its own ``SEPBank`` (its schedule turned into controls step by step in Python), and again
  with the trials sharing the schedule's precomputed levels (``schedule_levels``).

Prints trials per minute, simulated seconds per wall second and CPU time (all threads) per
trial-step of each, and checks that every batched trial ends bit-identical to its unbatched run.
Classification (``donuts_mj.primitives.trial``) is not part of it: this measures the stepping
engine.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

import mujoco
import numpy as np

from donuts_mj import native
from donuts_mj.native.batch import BatchTrial, VelocityLimits, run_trials, schedule_levels
from donuts_mj.primitives.trial import FMAX_SD, build_scene, primitive_of, trial_params, trial_profile
from donuts_mj.sim import Simulation

SAMPLE_STEPS = 10


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--primitive", default="gear", choices=["rotation", "rotation-translation", "gear"])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if native.resolve_backend("native") != "native":
        raise SystemExit("the native SEP plugin is needed")
    load0 = os.getloadavg()[0]
    params = trial_params(a.primitive, spread=False)
    profile, _ = trial_profile(params, None)
    prim = primitive_of(params)
    scene = build_scene("fixed", profile, prim)  # the pivot welded, as trial_params(spread=False) holds it
    m = scene.sim.model
    bank0 = copy.deepcopy(scene.sim.sep_bank)  # the schedule, before any step
    nstep = round(prim.duration_s / m.opt.timestep)
    f0 = float(profile.sep_params().pull_at_contact_N)
    rng = np.random.default_rng(a.seed)
    pulls = np.clip(rng.normal(f0, FMAX_SD, a.trials), f0 - 3.5 * FMAX_SD, f0 + 3.5 * FMAX_SD) / f0
    ctl = native.SEPControls.of(m)
    limits = VelocityLimits.of(m, profile)

    # one by one: the unbatched path
    t0, c0 = time.perf_counter(), time.process_time()
    ends = []
    for f in pulls:
        d = mujoco.MjData(m)
        ctl.set_pull_factors(d, f)
        mujoco.mj_forward(m, d)
        sim = Simulation(m, d, profile, copy.deepcopy(bank0), scene.sim.handles)
        for _ in range(nstep // SAMPLE_STEPS):
            sim.step(SAMPLE_STEPS)
            _ = d.site_xpos  # what the trial reads every sample
        ends.append(d.qpos.copy())
    wall_seq, cpu_seq = time.perf_counter() - t0, time.process_time() - c0
    sim_s = a.trials * nstep * m.opt.timestep
    per_step = 1e6 / (a.trials * nstep)
    rows = [
        {
            "mode": "one by one (Simulation.step)",
            "threads": 1,
            "wall_s": round(wall_seq, 3),
            "trials_per_min": round(a.trials / wall_seq * 60, 1),
            "x_real_time": round(sim_s / wall_seq, 2),
            "cpu_us_per_trial_step": round(cpu_seq * per_step, 1),
        }
    ]
    nrun = nstep // SAMPLE_STEPS * SAMPLE_STEPS
    for nthread, shared in [(t, False) for t in a.threads] + [(t, True) for t in a.threads]:
        if shared:  # the trials share one schedule: its levels computed once, no Python per step
            levels = schedule_levels(bank0, nrun, m.opt.timestep)
            trials = [BatchTrial(levels=levels, pull_factor=f) for f in pulls]
        else:
            trials = [BatchTrial(bank=copy.deepcopy(bank0), pull_factor=f) for f in pulls]
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_trials(
            m, trials, nrun, sample_steps=SAMPLE_STEPS, record=("site_xpos",), limits=limits, nthread=nthread
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        same = all(np.array_equal(res.last("qpos")[k], ends[k]) for k in range(a.trials))
        mode = "batched, one shared schedule (levels)" if shared else "batched (run_trials, a bank each)"
        rows.append(
            {
                "mode": mode,
                "threads": nthread,
                "wall_s": round(wall, 3),
                "trials_per_min": round(a.trials / wall * 60, 1),
                "x_real_time": round(sim_s / wall, 2),
                "speedup": round(wall_seq / wall, 2),
                "bit_identical": bool(same),
                "cpu_us_per_trial_step": round(cpu * per_step, 1),
            }
        )
    for r in rows:
        print(json.dumps(r), flush=True)
    print(
        f"{a.trials} {a.primitive} trials of {nstep} steps; load average {load0:.1f} -> {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} cores"
    )
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(
                {
                    "command": "python benchmarks/bench_batch.py " + " ".join(sys.argv[1:] if argv is None else argv),
                    "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "load_average": load0,
                    "load_average_end": os.getloadavg()[0],
                    "nstep": nstep,
                    "rows": rows,
                },
                fh,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

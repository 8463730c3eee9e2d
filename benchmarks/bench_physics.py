"""Speed and numerics benchmarks of the DONUT physics (not a test).

Usage:
  python benchmarks/bench_physics.py [--sizes 1 2 5 10 20 50] [--seconds 1.0] [--set key=value ...]
  python benchmarks/bench_physics.py --numerics     # dt / integrator sweep on a 2-module test

Speed: N modules hex-packed and touching (neighbours 2R apart, connectors facing), every bonded
SEP on (+1 for connectors 0-5, -1 for 6-11, so every facing pair attracts; the rest off), settled for 0.2 s, then timed
over --seconds of simulated time. Reports steps/s and the real-time factor.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from donuts_mj.builder import Layout, build_collective, module_centres_m
from donuts_mj.params import Profile, load_profile
from donuts_mj.sep import SEPBank
from donuts_mj.sim import PhysicsInstability, Simulation


def hex_cluster(n: int) -> np.ndarray:
    """The n hex-lattice points (spacing 2 R, units of R) nearest the origin."""
    pts = []
    k = int(math.ceil(math.sqrt(n))) + 2
    for a in range(-k, k + 1):
        for b in range(-k, k + 1):
            pts.append((2.0 * (a + 0.5 * b), 2.0 * (b * math.sqrt(3) / 2)))
    pts = np.array(pts)
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(np.linalg.norm(pts, axis=1), 6)))
    return pts[order[:n]]


def make_sim(n: int, profile: Profile, magnets: bool = True) -> Simulation:
    centres = hex_cluster(n)
    col = build_collective(Layout.of(centres), profile)
    data = col.make_data()
    bank = None
    if magnets:
        # Bonds: each connector that faces a neighbour is on, +1 on connectors 0-5 and -1 on 6-11,
        # so the facing pair (k, k+6) attracts; the other SEPs are off (their caps still attract).
        levels = np.zeros((n, 12))
        for i, j in zip(*np.nonzero(np.abs(np.linalg.norm(centres[:, None] - centres[None], axis=-1) - 2.0) < 1e-6)):
            d = centres[j] - centres[i]
            k = int(round(math.degrees(math.atan2(d[1], d[0])) / 30.0)) % 12
            levels[i, k] = 1.0 if k < 6 else -1.0
        bank = SEPBank(n, profile.sep_params(), initial_levels=levels)
    return Simulation(col.model, data, profile, bank, handles=col.handles)


def bench_speed(sizes: list[int], profile: Profile, seconds: float) -> list[dict]:
    rows = []
    dt = profile.numerics.timestep_s
    for n in sizes:
        sim = make_sim(n, profile)
        sim.step(int(round(0.2 / dt)))
        steps = max(20, int(round(seconds / dt)))
        if n >= 20:
            steps = max(20, steps // (n // 5))  # keep the slow sizes short
        t0 = time.perf_counter()
        sim.step(steps)
        wall = time.perf_counter() - t0
        sps = steps / wall
        rows.append({"modules": n, "steps_per_s": round(sps, 1), "real_time_factor": round(sps * dt, 3),
                     "ncon": int(sim.data.ncon), "nefc": int(sim.data.nefc),
                     "solver_iter": int(sim.data.solver_niter[0]), "sim_s": round(steps * dt, 3)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def bench_numerics(profile: Profile) -> list[dict]:
    """Two touching modules, magnets on, for 2 s: stability, drift and cost per dt / integrator.

    Accuracy: distance between the module centres compared with a reference run at dt = 0.25 ms
    (RK4 is not used: MuJoCo's RK4 ignores implicit damping and is 4x the cost).
    """
    def run(dt: float, integrator: str, cone: str = "pyramidal", solver: str = "Newton") -> dict:
        tc = max(profile.numerics.contact_timeconst_s, 2 * dt)
        p = profile.with_overrides({"numerics.timestep_s": dt, "numerics.integrator": integrator,
                                    "numerics.cone": cone, "numerics.solver": solver,
                                    "numerics.contact_timeconst_s": tc,
                                    "stiffness.stop_timeconst_s": max(profile.stiffness.stop_timeconst_s, 2 * dt)})
        sim = make_sim(2, p)
        # perturb: push module 1 sideways for 0.1 s, then let the magnets pull it back
        b = sim.handles.root_body[1]
        steps = int(round(2.0 / dt))
        gap, t0 = [], time.perf_counter()
        try:
            for k in range(steps):
                sim.data.xfrc_applied[b, 1] = 0.3 if k * dt < 0.1 else 0.0
                sim.step(1)
                if k % max(1, int(round(0.01 / dt))) == 0:
                    c = module_centres_m(sim.data, sim.handles)
                    gap.append(float(np.linalg.norm(c[1] - c[0])))
            ok = True
        except PhysicsInstability as exc:
            ok = False
            gap.append(float("nan"))
            print(f"  unstable: {exc}", file=sys.stderr)
        wall = time.perf_counter() - t0
        return {"dt_ms": dt * 1e3, "integrator": integrator, "cone": cone, "solver": solver, "stable": ok,
                "gap_mm": np.array(gap) * 1e3, "steps_per_s": round(len(gap) and steps / wall, 1),
                "real_time_factor": round(steps * dt / wall, 2)}

    ref = run(0.00025, "implicitfast")
    rows = []
    for integrator in ("implicitfast", "implicit", "Euler"):
        for dt in (0.0005, 0.001, 0.002, 0.003):
            r = run(dt, integrator)
            rows.append(r)
    for cone, solver in (("elliptic", "Newton"), ("pyramidal", "CG")):
        rows.append(run(profile.numerics.timestep_s, "implicitfast", cone, solver))
    out = []
    for r in rows:
        n = min(len(r["gap_mm"]), len(ref["gap_mm"]))
        err = float(np.nanmax(np.abs(r["gap_mm"][:n] - ref["gap_mm"][:n]))) if r["stable"] else float("nan")
        row = {k: v for k, v in r.items() if k != "gap_mm"}
        row["final_gap_mm"] = round(float(r["gap_mm"][-1]), 3)
        row["max_gap_error_mm_vs_0.25ms"] = round(err, 3)
        out.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"reference_final_gap_mm": round(float(ref["gap_mm"][-1]), 3)}))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 5, 10, 20, 50])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per size")
    parser.add_argument("--profile", default="nominal")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--numerics", action="store_true", help="dt / integrator sweep instead")
    args = parser.parse_args(argv)
    profile = load_profile(args.profile)
    if args.set:
        profile = profile.with_overrides(dict(s.split("=", 1) for s in args.set))
    if args.numerics:
        bench_numerics(profile)
    else:
        bench_speed(args.sizes, profile, args.seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

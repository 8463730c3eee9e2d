"""Speed and numerics benchmarks of the DONUT physics (not a test).

Usage:
  python benchmarks/bench_physics.py [--sizes 1 2 5 10 20 50] [--seconds 1.0] [--set key=value ...]
      [--no-magnets]   # the same clusters without an SEP bank: MuJoCo (and the guard) alone
  python benchmarks/bench_physics.py --numerics [--cases pull cluster5 switch] [--json F]
      # dt / integrator / solver sweep on three cases (see bench_numerics)

Speed: N modules hex-packed and touching (neighbours 2R apart, connectors facing), every bonded
SEP on (+1 for connectors 0-5, -1 for 6-11, so every facing pair attracts; the rest off), settled for 0.2 s, then timed
over --seconds of simulated time. Reports steps/s and the real-time factor.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

import numpy as np

from donuts_mj.model.collective import Layout, build_collective

from donuts_mj.model.readback import module_centres_m, module_orientations_rad
from donuts_mj.model.params import Profile, load_profile
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import NORTH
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


def make_sim(n: int, profile: Profile, magnets: bool = True, centres: np.ndarray | None = None) -> Simulation:
    centres = hex_cluster(n) if centres is None else np.asarray(centres, dtype=float)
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


def bench_speed(sizes: list[int], profile: Profile, seconds: float, magnets: bool = True) -> list[dict]:
    rows = []
    dt = profile.numerics.timestep_s
    for n in sizes:
        sim = make_sim(n, profile, magnets=magnets)
        sim.step(int(round(0.2 / dt)))
        steps = max(20, int(round(seconds / dt)))
        if n >= 20:
            steps = max(20, steps // (n // 5))  # keep the slow sizes short
        t0 = time.perf_counter()
        sim.step(steps)
        wall = time.perf_counter() - t0
        sps = steps / wall
        rows.append({"modules": n, "magnets": magnets, "steps_per_s": round(sps, 1), "real_time_factor": round(sps * dt, 3),
                     "ncon": int(sim.data.ncon), "nefc": int(sim.data.nefc),
                     "solver_iter": int(sim.data.solver_niter[0]), "sim_s": round(steps * dt, 3)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


NUMERICS_CASES = ("pull", "cluster5", "switch")
PAIR_R = np.array([[0.0, 0.0], [2.0, 0.0]])  # module 1 to the right of module 0, touching


def _numerics_case(case: str, p: Profile) -> tuple[Simulation, float, Any]:
    """(simulation, simulated seconds, per-step driver) of one representative case."""
    if case == "pull":
        # magnet-bonded pair; module 1 pushed sideways (0.3 N, 0.1 s), then pulled away (0.1 N)
        sim = make_sim(2, p, centres=PAIR_R)
        body = sim.handles.root_body[1]

        def drive(t: float) -> None:
            sim.data.xfrc_applied[body, :2] = (0.0, 0.3) if t < 0.1 else (0.1, 0.0)
        return sim, 1.0, drive
    if case == "cluster5":
        # five bonded modules at rest with every facing magnet on: contacts plus 1/r^4 pulls
        return make_sim(5, p), 0.5, None
    if case == "switch":
        # a primitive-like switch: module 1's contact SEP goes S -> N over five ramped 75 ms
        # charges (0.375 s) from t = 0.05 s; the facing pair turns from attracting to repelling
        levels = np.zeros((2, 12))
        levels[0, 0], levels[1, 6] = 1.0, -1.0
        col = build_collective(Layout.of(PAIR_R), p)
        bank = SEPBank(2, p.sep_params(), initial_levels=levels, ramp=True)
        bank.schedule(0.05, 1, 6, NORTH, count=5)
        return Simulation(col.model, col.make_data(), p, bank, handles=col.handles), 0.6, None
    raise ValueError(case)


def _numerics_run(case: str, profile: Profile, overrides: dict) -> dict:
    p = profile.with_overrides(overrides)
    sim, seconds, drive = _numerics_case(case, p)
    dt = p.numerics.timestep_s
    steps = int(round(seconds / dt))
    row = {"case": case, **{k.split(".")[-1]: v for k, v in overrides.items()}}
    ok, why = True, ""
    t0 = time.perf_counter()
    try:
        if drive is None:
            sim.step(steps)
        else:
            for _ in range(steps):
                drive(sim.time)
                sim.step(1)
    except PhysicsInstability as exc:
        ok, why = False, f"blew up at t = {exc.time_s:.3f} s"
    wall = time.perf_counter() - t0
    done = int(round(sim.time / dt))
    row.update({"stable": ok, "note": why, "steps_per_s": round(done / wall, 1) if wall > 0 else None,
                "real_time_factor": round(done * dt / wall, 3) if wall > 0 else None})
    if ok:
        row["centres_m"] = module_centres_m(sim.data, sim.handles).copy()
        row["thetas_rad"] = module_orientations_rad(sim.data, sim.handles).copy()
        d = sim.data
        # kinetic energy left at the end (J): spurious energy a resting/settled case should not have
        row["kinetic_J"] = float(0.5 * d.qvel @ _mass_times(sim, d.qvel))
    return row


def _mass_times(sim: Simulation, v: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.zeros_like(v)
    mujoco.mj_mulM(sim.model, sim.data, out, v)
    return out


def numerics_grid(profile: Profile) -> list[dict]:
    """The sweep: dt x integrator with Newton, then solvers and iteration caps at 1 and 0.5 ms."""
    grid = []
    for integrator in ("implicitfast", "implicit", "Euler", "RK4"):
        for dt in (0.00025, 0.0005, 0.001, 0.002):
            grid.append({"numerics.timestep_s": dt, "numerics.integrator": integrator})
    for dt in (0.0005, 0.001):
        for solver in ("CG", "PGS"):
            grid.append({"numerics.timestep_s": dt, "numerics.integrator": "implicitfast",
                         "numerics.solver": solver})
    for it in (3, 5, 10):
        grid.append({"numerics.timestep_s": 0.001, "numerics.integrator": "implicitfast",
                     "numerics.iterations": it})
    grid.append({"numerics.timestep_s": 0.001, "numerics.integrator": "implicitfast", "numerics.tolerance": 1e-6})
    return grid


def bench_numerics(profile: Profile, cases: tuple[str, ...] = NUMERICS_CASES) -> list[dict]:
    """Stability, accuracy against a dt = 0.25 ms implicitfast/Newton reference, and cost.

    Accuracy: after the case's simulated time, the largest difference of a module centre (mm)
    and orientation (deg) from the reference. The stepper writes the SEP forces between
    ``mj_step1`` and ``mj_step2``; MuJoCo's RK4 cannot run in that split (its four stages need
    the forces at each stage), so an "RK4" row shows what that split actually integrates.
    """
    ref_over = {"numerics.timestep_s": 0.00025, "numerics.integrator": "implicitfast"}
    out = []
    for case in cases:
        ref = _numerics_run(case, profile, ref_over)
        if not ref["stable"]:
            raise SystemExit(f"reference run of {case} blew up: {ref['note']}")
        for over in numerics_grid(profile):
            r = ref if over == ref_over else _numerics_run(case, profile, over)
            row = {k: v for k, v in r.items() if k not in ("centres_m", "thetas_rad")}
            row.setdefault("solver", profile.numerics.solver)
            row.setdefault("iterations", profile.numerics.iterations)
            if r["stable"]:
                row["pose_err_mm"] = round(float(np.abs(r["centres_m"] - ref["centres_m"]).max() * 1e3), 4)
                dth = np.angle(np.exp(1j * (r["thetas_rad"] - ref["thetas_rad"])))
                row["turn_err_deg"] = round(float(np.degrees(np.abs(dth).max())), 3)
                row["kinetic_J"] = float(f"{r['kinetic_J']:.3g}")
                if case != "cluster5":
                    row["final_gap_mm"] = round(float((np.linalg.norm(r["centres_m"][1] - r["centres_m"][0])
                                                       - 2 * profile.geometry.radius_m) * 1e3), 3)
            out.append(row)
            print(json.dumps(row), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 5, 10, 20, 50])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per size")
    parser.add_argument("--profile", default="nominal")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--numerics", action="store_true", help="dt / integrator / solver sweep instead")
    parser.add_argument("--cases", nargs="+", default=list(NUMERICS_CASES), choices=NUMERICS_CASES)
    parser.add_argument("--no-magnets", action="store_true",
                        help="speed without an SEP bank (MuJoCo alone), to judge a run on a loaded machine")
    parser.add_argument("--json", help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    profile = load_profile(args.profile)
    if args.set:
        profile = profile.with_overrides(dict(s.split("=", 1) for s in args.set))
    if args.numerics:
        rows = bench_numerics(profile, tuple(args.cases))
    else:
        rows = bench_speed(args.sizes, profile, args.seconds, magnets=not args.no_magnets)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"load_average": os.getloadavg(), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Cost per physics step of the SEP force law (and the pulse scheduler) for 2, 10 and 50 modules.

Usage: python benchmarks/bench_sep.py [--repeats N] [--seed S]

Modules sit on a hexagonal lattice, touching (centre spacing 46 mm), so every module has its
neighbours' SEPs within the cutoff. Levels are drawn from {north, south, off} ("mixed") or all on.
Reports the median wall time of one ``sep_forces`` call (one call per physics step) and of one
``SEPBank.advance`` with a pulse in flight on every module.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from donuts_core.constants import N_CONNECTORS
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import NORTH, OFF, SOUTH, SEPParams, sep_forces

RING_RADIUS_M = 0.023
SPACING_M = 2 * RING_RADIUS_M


def hex_centres(n: int) -> np.ndarray:
    """m, (n, 2) centres of n touching modules, filled row by row on a roughly square hex patch."""
    cols = int(np.ceil(np.sqrt(n)))
    out = []
    for k in range(n):
        r, c = divmod(k, cols)
        out.append(((c + 0.5 * (r % 2)) * SPACING_M, r * SPACING_M * np.sqrt(3) / 2))
    return np.array(out)


def layout(n_modules: int, rng: np.random.Generator, all_on: bool):
    a = 2 * np.pi * np.arange(N_CONNECTORS) / N_CONNECTORS
    normal1 = np.stack([np.cos(a), np.sin(a)], axis=1)
    centres = hex_centres(n_modules)
    pos = (centres[:, None, :] + RING_RADIUS_M * normal1[None]).reshape(-1, 2)
    normal = np.tile(normal1, (n_modules, 1))
    owner = np.repeat(np.arange(n_modules), N_CONNECTORS)
    kinds = [NORTH, SOUTH] if all_on else [NORTH, SOUTH, OFF]
    level = rng.choice(kinds, len(pos)).astype(float)
    return pos, normal, level, owner


def median_time(fn, repeats: int) -> float:
    """s, median wall time of fn() over `repeats` timed batches (after a warm-up)."""
    fn()
    batch = max(1, int(0.02 / max(1e-7, _once(fn))))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return float(np.median(samples))


def _once(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    params = SEPParams()
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.processor() or platform.machine()}")
    print("| modules | SEPs | levels | pairs in cutoff | sep_forces per step [us] | SEPBank.advance [us] |")
    print("|---|---|---|---|---|---|")
    for n in (2, 10, 50):
        for all_on in (False, True):
            pos, normal, level, owner = layout(n, rng, all_on)
            # median_time calls the closures in this iteration only; the defaults bind this iteration's arrays
            t_force = median_time(
                lambda pos=pos, normal=normal, level=level, owner=owner: sep_forces(pos, normal, level, owner, params),
                args.repeats,
            )
            from donuts_mj.magnets.law import _candidate_pairs

            pairs = _candidate_pairs(pos - params.falloff_m * normal, params.cutoff_m)
            n_pairs = int(np.sum(owner[pairs[:, 0]] != owner[pairs[:, 1]]))
            bank = SEPBank(n, params, ramp=True)
            for m in range(n):
                bank.schedule(0.0, m, [0, 1], NORTH, count=1000)
            clock = iter(np.arange(1, 10**7) * 1e-3)
            t_bank = median_time(lambda bank=bank, clock=clock: bank.advance(next(clock)), args.repeats)
            print(
                f"| {n} | {len(pos)} | {'all on' if all_on else 'mixed N/S/off'} | {n_pairs} "
                f"| {t_force * 1e6:.0f} | {t_bank * 1e6:.0f} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

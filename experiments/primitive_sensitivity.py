"""Sensitivity of the paper's two working primitives to the constants the paper does not measure.

    python -m experiments.primitive_sensitivity [--trials K] [--maps NAME ...] [--out DIR]
        [--workers N] [--resume]

Each map: success rate of ``rotation-translation`` (``rt_*``) or on-axis ``rotation`` (``rot_*``)
over a grid of two uncertain constants, K Monte Carlo trials per cell over the manufacturing
spread (``donuts_mj.primitives.trial``), all trials through ``donuts_core.sweep`` (DIR/<map>.trials.csv,
resumable with ``--resume``). Every cell annotates its most common failure class.

* ``*_falloff``: table friction mu x SEP falloff depth (2, 3, 4, 6 mm; the far-field reach);
* ``*_ferrous``: table friction x ferrous_fraction (pull of an on SEP on an off SEP's caps);
* ``rt_module``: table friction x module-module friction;
* ``rt_hold``: table friction x pivot hold (welded ``fixed`` vs the free 4-module ``cluster``);
* ``rt_load``: table friction x compressive load on the mover (a mechanism probe: does keeping the
  contact compressed through the flip of the old bond turn the spin into a roll?).

Uncertain constants and their nominal values: ``models/profiles/nominal.toml``; results and the
reading of them: ``docs/primitives.md`` section "Sensitivity".
"""

from __future__ import annotations

import argparse
from pathlib import Path

from donuts_core.sweep import RunnerOptions, add_runner_arguments
from donuts_mj.primitives.trial import trial_params
from experiments.gear_study import plot_map, run_map
from donuts_core.fileio import atomic_write_json

TABLE = [0.05, 0.1, 0.2, 0.3, 0.4]


def _p(prim, **over):
    hold = over.pop("hold", "fixed")
    load = over.pop("load_N", 0.0)
    return trial_params(prim, overrides=over, hold=hold, load_N=load)


def grids() -> dict:
    g = {}
    for tag, prim in (("rt", "rotation-translation"), ("rot", "rotation")):
        g[f"{tag}_falloff"] = ("friction.table", TABLE, "sep.falloff_m", [0.002, 0.003, 0.004, 0.006],
                               lambda t, f, prim=prim: _p(prim, **{"friction.table": t, "sep.falloff_m": f}))
        g[f"{tag}_ferrous"] = ("friction.table", TABLE, "sep.ferrous_fraction", [0.1, 0.3, 0.5, 0.8],
                               lambda t, f, prim=prim: _p(prim, **{"friction.table": t, "sep.ferrous_fraction": f}))
    g["rt_module"] = ("friction.table", TABLE, "friction.module", [0.1, 0.3, 1.0],
                      lambda t, m: _p("rotation-translation", **{"friction.table": t, "friction.module": m}))
    g["rt_hold"] = ("friction.table", TABLE, "hold", ["fixed", "cluster"],
                    lambda t, h: _p("rotation-translation", **{"friction.table": t, "hold": h}))
    # mechanism probe, not an uncertain constant: keep the contact compressed during the flip
    g["rt_load"] = ("friction.table", TABLE, "load_N", [0.0, 0.1, 0.2, 0.3],
                    lambda t, l: _p("rotation-translation", **{"friction.table": t, "load_N": l}))
    return g


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--seed", type=int, default=31)
    ap.add_argument("--maps", nargs="*", default=None, help=f"subset of: {' '.join(grids())}")
    ap.add_argument("--out", type=Path, default=Path("docs/results/sensitivity"))
    ap.add_argument("--figures", type=Path, default=Path("docs/figures"))
    add_runner_arguments(ap)
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    a.figures.mkdir(parents=True, exist_ok=True)
    opts = RunnerOptions.from_args(a)
    for name, spec in grids().items():
        if a.maps is not None and name not in a.maps:
            continue
        m = run_map(name, spec, a.trials, a.seed, a.out, opts)
        atomic_write_json(a.out / f"map_{name}.json", m)
        prim = "rotation-translation" if name.startswith("rt") else "on-axis rotation"
        plot_map(name, m, a.figures / f"sensitivity_{name}.png",
                 title=f"{prim} success ({m['trials']} trials/cell, spread on): {m['y']} x {m['x']}")
        print(f"map {name}: x {m['x']} {m['xs']}, y {m['y']} {m['ys']}\n  " + "\n  ".join(
            " ".join(f"{v:4.0%}" for v in row) for row in m["rate"]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

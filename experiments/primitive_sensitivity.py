"""Sensitivity of the paper's two working primitives to the constants the paper does not measure.

    python -m experiments.primitive_sensitivity [--profile NAME|FILE.toml] [--trials K] [--maps NAME ...]
        [--out DIR] [--workers N] [--resume]

Each map: success rate of ``rotation-translation`` (``rt_*``) or on-axis ``rotation`` (``rot_*``)
over a grid of two uncertain constants, K Monte Carlo trials per cell over the manufacturing
spread (``donuts_mj.primitives.trial``), all trials through ``donuts_core.sweep`` (DIR/<map>.trials.csv,
resumable with ``--resume``). Every cell annotates its most common failure class.

* ``*_falloff``: table friction mu x SEP falloff depth (2, 3, 4, 6 mm; the far-field reach);
* ``*_ferrous``: table friction x ferrous_fraction (pull of an on SEP on an off SEP's caps);
* ``*_pull``: table friction x SEP pull at contact (0.96, 1.11, 1.26 N: the paper's 1.11 +- 0.15 N),
  the one SEP constant the table law reads;
* ``*_module``: table friction x module-module friction;
* ``rt_hold``: table friction x pivot hold (welded ``fixed`` vs the free 4-module ``cluster``);
* ``rt_load``: table friction x compressive load on the mover (a mechanism probe: does keeping the
  contact compressed through the flip of the old bond turn the spin into a roll?).

Every trial runs on ``--profile`` (default ``nominal``), recorded in the sweeps' settings
(``--resume`` with another profile is refused). The falloff and ferrous maps vary constants of the
point-dipole law only (``donuts_mj.magnets.law.DIPOLE_LAW_ONLY``): on a profile with the table law
(``sep.law = "table"``: nominal and bench today) they would repeat one condition, so they are left
out of the default set and refused by name.

Uncertain constants and their nominal values: ``models/profiles/nominal.toml``; results and the
reading of them: ``docs/gear_study.md`` section 7.
"""

from __future__ import annotations

from typing import Any

from donuts_core.args import positive_int
from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json
from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives.trial import trial_params
from experiments.common import (
    add_profile_argument,
    base_parser,
    check_profile,
    out_folder,
    raise_if_errors,
    run_main,
    study_settings,
)
from experiments.gear_study import pct, plot_map, run_map

TABLE = [0.05, 0.1, 0.2, 0.3, 0.4]
PULL_N = [0.96, 1.11, 1.26]  # paper 3.1: F_max = 1.11 +- 0.15 N


def _p(prim, profile, **over):
    hold = over.pop("hold", "fixed")
    load = over.pop("load_N", 0.0)
    return trial_params(prim, profile=profile, overrides=over, hold=hold, load_N=load)


def grids(profile: str = "nominal") -> dict:
    """The maps (x name, xs, y name, ys, cell -> trial parameters), every cell on ``profile``."""
    g = {}
    for tag, prim in (("rt", "rotation-translation"), ("rot", "rotation")):
        g[f"{tag}_falloff"] = (
            "friction.table",
            TABLE,
            "sep.falloff_m",
            [0.002, 0.003, 0.004, 0.006],
            lambda t, f, prim=prim: _p(prim, profile, **{"friction.table": t, "sep.falloff_m": f}),
        )
        g[f"{tag}_ferrous"] = (
            "friction.table",
            TABLE,
            "sep.ferrous_fraction",
            [0.1, 0.3, 0.5, 0.8],
            lambda t, f, prim=prim: _p(prim, profile, **{"friction.table": t, "sep.ferrous_fraction": f}),
        )
        g[f"{tag}_pull"] = (
            "friction.table",
            TABLE,
            "sep.pull_at_contact_N",
            PULL_N,
            lambda t, f, prim=prim: _p(prim, profile, **{"friction.table": t, "sep.pull_at_contact_N": f}),
        )
        g[f"{tag}_module"] = (
            "friction.table",
            TABLE,
            "friction.module",
            [0.1, 0.3, 1.0],
            lambda t, m, prim=prim: _p(prim, profile, **{"friction.table": t, "friction.module": m}),
        )
    g["rt_hold"] = (
        "friction.table",
        TABLE,
        "hold",
        ["fixed", "cluster"],
        lambda t, h: _p("rotation-translation", profile, **{"friction.table": t, "hold": h}),
    )
    # mechanism probe, not an uncertain constant: keep the contact compressed during the flip
    g["rt_load"] = (
        "friction.table",
        TABLE,
        "load_N",
        [0.0, 0.1, 0.2, 0.3],
        lambda t, load: _p("rotation-translation", profile, **{"friction.table": t, "load_N": load}),
    )
    return g


def inert_maps(profile: Any) -> dict[str, str]:
    """Maps whose varied constant the profile's SEP law does not read (name -> that constant):
    their rows would all run one condition (``SEPParams.ignored_fields``)."""
    ignored = {f"sep.{f}" for f in profile.sep_params().ignored_fields}
    return {name: spec[2] for name, spec in grids().items() if spec[0] in ignored or spec[2] in ignored}


def main(argv=None) -> int:
    ap = base_parser(__doc__.splitlines()[0], "primitive_sensitivity", seed=31)
    ap.add_argument("--trials", type=positive_int, default=6, help="trials per map cell (--quick: 2)")
    ap.add_argument(
        "--maps",
        nargs="*",
        default=None,
        choices=list(grids()),
        metavar="MAP",
        help=f"which maps (default: all of {' '.join(grids())}; --quick: rt_hold)",
    )
    ap.add_argument(
        "--figures",
        type=out_folder,
        default=None,
        metavar="DIR",
        help="also put the PNG maps here (e.g. docs/figures; default: only in --out)",
    )
    add_profile_argument(ap)
    a = ap.parse_args(argv)
    profile = check_profile(a.profile)  # an unknown profile: one line, before anything is written
    inert = inert_maps(profile)
    law = profile.sep_params().law
    for name in a.maps or ():
        if name in inert:
            raise DonutsError(
                f"map {name} varies {inert[name]}, which the {law} SEP law of profile {a.profile!r} does not "
                "read (donuts_mj.magnets.law.DIPOLE_LAW_ONLY): every row would run the same condition; "
                "choose another map or a profile with sep.law = 'dipole'"
            )
    if a.maps is None and not a.quick and inert:
        print(f"left out (the {law} SEP law does not read their constant): {' '.join(inert)}", flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    opts = RunnerOptions.from_args(a)
    trials = 2 if a.quick else a.trials
    maps = ["rt_hold"] if a.quick and a.maps is None else a.maps
    errors, first, total = 0, "", 0
    for name, spec in grids(a.profile).items():
        if (maps is not None and name not in maps) or (maps is None and name in inert):
            continue
        # the settings hold every argument but where/how it runs, --profile included
        settings = study_settings(a, trials=trials)
        m = run_map(name, spec, trials, a.seed, a.out, opts, settings=settings, profile=a.profile)
        errors, first, total = errors + m["errors"], first or m["first_error"], total + len(m["cells"]) * trials
        atomic_write_json(a.out / f"map_{name}.json", m)
        prim = "rotation-translation" if name.startswith("rt") else "on-axis rotation"
        title = f"{prim} success ({m['trials']} trials/cell, spread on, profile {a.profile}): {m['y']} x {m['x']}"
        for folder in [a.out] + ([] if a.figures is None else [a.figures]):
            folder.mkdir(parents=True, exist_ok=True)
            plot_map(name, m, folder / f"sensitivity_{name}.png", title=title)
        print(
            f"map {name}: x {m['x']} {m['xs']}, y {m['y']} {m['ys']}\n  "
            + "\n  ".join(" ".join(pct(v) for v in row) for row in m["rate"]),
            flush=True,
        )
    raise_if_errors("primitive_sensitivity", errors, total, first, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

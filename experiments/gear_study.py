"""Why the gear-like move fails: success-rate maps and the measured mechanism.

    python -m experiments.gear_study [--profile NAME|FILE.toml] [--trials K] [--quick] [--out DIR]
        [--workers N] [--resume] [--maps friction strength_mass load schedule] [--mechanism]

Every trial runs on ``--profile`` (default ``nominal``; ``bench``: the profile of ``donuts calibrate
bench``), with the map's constants overriding it; the profile is recorded in every sweep's settings,
so ``--resume`` with another profile is refused.

Maps (each cell K Monte Carlo trials over the manufacturing spread, donuts_core.sweep stores
DIR/<map>.trials.csv, resumable):

* ``friction``: table friction x module-module friction (friction tape);
* ``strength_mass``: SEP pull at contact (F_max) x module mass scale;
* ``friction_mass``: table friction x module mass scale (the table's friction force and torque on
  the mover go as mu m g: does their product decide whether the move starts?);
* ``load``: compressive load on the mover toward the pivot, for the sync and sequential schedules;
* ``schedule``: switching variant x ramped / step pulses;
* ``load_fine``: compressive load 0.3-1.0 N for the sync and sync-repel schedules (the region where
  ``load`` first succeeds, meant to be run with more trials per cell).

``--mechanism``: one traced trial per condition (gear nominal, 0.3 N load, half mass; rotation-translation
at table mu 0.3 and 0.1) with the
magnet torque about the mover's own axis and about the contact point, the orbit and turn over
time, and I_o against I_o + m R^2 from the MuJoCo model (DIR/mechanism.json, mechanism.png).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from donuts_core.args import positive_int
from donuts_core.fileio import atomic_write_json
from donuts_core.sweep import RunnerOptions, Sweep
from donuts_mj.primitives.montecarlo import summarise
from donuts_mj.primitives.trial import run_trial, trial_params
from experiments.common import (
    add_profile_argument,
    base_parser,
    check_profile,
    out_folder,
    raise_if_errors,
    run_main,
    study_settings,
)

VARIANT = "sync"  # the schedule the maps use (see docs/primitives.md)


def grids(quick: bool, profile: str = "nominal") -> dict[str, tuple[str, list, str, list, callable]]:
    """The maps (x name, xs, y name, ys, cell -> trial parameters), every cell on ``profile``."""

    def fr(t, m):
        return trial_params(
            "gear", variant=VARIANT, profile=profile, overrides={"friction.table": t, "friction.module": m}
        )

    def sm(f, s):
        return trial_params(
            "gear", variant=VARIANT, profile=profile, overrides={"sep.pull_at_contact_N": f}, mass_scale=s
        )

    def fm(t, s):
        return trial_params("gear", variant=VARIANT, profile=profile, overrides={"friction.table": t}, mass_scale=s)

    def ld(load, v):
        return trial_params("gear", variant=v, profile=profile, load_N=load)

    def sc(v, ramp):
        return trial_params("gear", variant=v, profile=profile, ramp=bool(ramp))

    if quick:
        return {"friction": ("friction.table", [0.1, 0.3], "friction.module", [0.3, 1.0], fr)}
    return {
        "friction": ("friction.table", [0.1, 0.2, 0.3, 0.5], "friction.module", [0.1, 0.3, 0.6, 1.0], fr),
        "strength_mass": ("sep.pull_at_contact_N", [0.8, 1.11, 1.5, 2.0], "mass_scale", [0.5, 0.75, 1.0], sm),
        "friction_mass": ("friction.table", [0.05, 0.1, 0.15, 0.2, 0.3], "mass_scale", [0.5, 0.75, 1.0], fm),
        "load": ("load_N", [0.0, 0.1, 0.2, 0.3, 0.5], "variant", ["sequential", "sync", "sync-repel"], ld),
        "schedule": ("variant", ["sequential", "sync", "repel", "sync-repel"], "ramp", [1, 0], sc),
        # the load curve above 0.3 N, where the coarse map first shows successes (run with more trials)
        "load_fine": ("load_N", [0.3, 0.4, 0.5, 0.6, 0.8, 1.0], "variant", ["sync", "sync-repel"], ld),
    }


def pct(rate: float | None) -> str:
    """A map cell's rate for the console (``  - `` where every trial raised)."""
    return "   -" if rate is None else f"{rate:4.0%}"


def map_trial(params, seed):
    """:func:`run_trial` of a map cell: the ``cell`` index is the map's bookkeeping, not a trial parameter."""
    return run_trial({k: v for k, v in params.items() if k != "cell"}, seed)


def run_map(name, spec, trials, seed, out, opts, settings=None, profile="nominal"):
    """One map: K trials per cell through one resumable Sweep (``settings``: recorded in its
    manifest, so that ``--resume`` with other settings is refused; ``profile``: the profile the
    cells ran on, recorded in the map). A trial that raised is an error of its cell (``errors``;
    left out of its rate), never an outcome."""
    xname, xs, yname, ys, fn = spec
    plist = []
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            plist += [{**fn(x, y), "cell": [i, j]}] * trials
    run = Sweep(map_trial, plist, out, name=name, sweep_seed=seed, settings=settings or {}).run(
        opts, label=f"gear map {name}"
    )
    cells = []
    rate = np.full((len(ys), len(xs)), np.nan)
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            rows = [r.result if r.ok else {"error": r.error} for r in run.results if r.params["cell"] == [i, j]]
            s = summarise(rows)
            rate[j, i] = np.nan if s["success_rate"] is None else s["success_rate"]
            cells.append({xname: x, yname: y, **s})
    errors = [r.error for r in run.results if not r.ok]
    rate_json = [[None if np.isnan(v) else float(v) for v in row] for row in rate]  # None: every trial raised
    return {
        "profile": profile,
        "x": xname,
        "xs": xs,
        "y": yname,
        "ys": ys,
        "rate": rate_json,
        "cells": cells,
        "trials": trials,
        "errors": len(errors),
        "first_error": errors[0] if errors else "",
    }


def plot_map(name, m, path, title=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rate = np.array(m["rate"], dtype=float)
    fig, ax = plt.subplots(figsize=(1.3 * len(m["xs"]) + 2.5, 0.9 * len(m["ys"]) + 1.8))
    im = ax.imshow(rate, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for j in range(rate.shape[0]):
        for i in range(rate.shape[1]):
            c = next(c for c in m["cells"] if c[m["x"]] == m["xs"][i] and c[m["y"]] == m["ys"][j])
            top = max((k for k in c["counts"] if k != "success"), key=lambda k: c["counts"][k])
            worst = f"\n{top} {c['counts'][top]}" if c["counts"][top] else ""  # (none when all succeeded)
            ax.text(
                i,
                j,
                f"{rate[j, i]:.0%}{worst}",
                ha="center",
                va="center",
                fontsize=7,
                color="w" if rate[j, i] < 0.6 else "k",
            )
    ax.set_xticks(range(len(m["xs"])), [str(x) for x in m["xs"]])
    ax.set_yticks(range(len(m["ys"])), [str(y) for y in m["ys"]])
    ax.set_xlabel(m["x"])
    ax.set_ylabel(m["y"])
    ax.set_title(
        title or f"gear-like success rate ({m['trials']} trials/cell, profile {m.get('profile', 'nominal')}): {name}",
        fontsize=9,
    )
    fig.colorbar(im, ax=ax, label="success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mechanism(out: Path, figures: Path | None = None, profile: str = "nominal") -> dict:
    """One traced trial without spread per condition, on ``profile`` ("nominal" in the names below
    means the profile's own values: no load, full mass, its table friction)."""
    tp = {"spread": False, "trace": True, "profile": profile}
    conds = {
        "gear nominal": trial_params("gear", variant=VARIANT, **tp),
        "gear load 0.3 N": trial_params("gear", variant=VARIANT, load_N=0.3, **tp),
        "gear half mass": trial_params("gear", variant=VARIANT, mass_scale=0.5, **tp),
        # the paper's rotation-translation at the profile's table friction and on a slippery table
        "rot-trans nominal": trial_params("rotation-translation", **tp),
        "rot-trans table mu 0.1": trial_params("rotation-translation", overrides={"friction.table": 0.1}, **tp),
    }
    res = {}
    for name, p in conds.items():
        r = run_trial(p, 0)
        tr = r.pop("trace")
        t = np.array([row["t_s"] for row in tr])
        own = np.array([row["magnet_torque_Nm"] for row in tr])
        con = np.array([row["magnet_torque_contact_Nm"] for row in tr])
        act = t > 0.2
        fr = np.array([row["magnet_radial_N"] for row in tr])
        res[name] = {
            "profile": profile,
            "min_net_radial_after_0.2s_N": float(np.min(fr[act])),
            "max_net_radial_after_0.2s_N": float(np.max(fr[act])),
            **{k: r[k] for k in ("outcome", "orbit_deg", "turn_deg", "dist_R")},
            "I_o_kgm2": r["I_o_kgm2"],
            "I_contact_kgm2": r["I_contact_kgm2"],
            "mass_kg": r["mass_kg"],
            "ratio_I": r["I_contact_kgm2"] / r["I_o_kgm2"],
            "peak_tau_own_mNm": float(np.max(np.abs(own[act])) * 1e3),
            "peak_tau_contact_mNm": float(np.max(np.abs(con[act])) * 1e3),
            "impulse_own_mNms": float(np.trapezoid(own[act], t[act]) * 1e3),
            "impulse_contact_mNms": float(np.trapezoid(con[act], t[act]) * 1e3),
            "series": {
                "t": t.tolist(),
                "tau_own_mNm": (own * 1e3).tolist(),
                "tau_contact_mNm": (con * 1e3).tolist(),
                "orbit_deg": [row["orbit_deg"] for row in tr],
                "turn_deg": [row["turn_deg"] for row in tr],
                "f_radial_N": [row["magnet_radial_N"] for row in tr],
                "f_tangential_N": [row["magnet_tangential_N"] for row in tr],
            },
        }
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, len(res), figsize=(4.2 * len(res), 6), sharex=True)
    for k, (name, r) in enumerate(res.items()):
        s = r["series"]
        axs[0, k].plot(s["t"], s["tau_own_mNm"], label="magnet torque about mover centre")
        axs[0, k].plot(s["t"], s["tau_contact_mNm"], label="about the contact point")
        axs[0, k].set_title(f"{name}: {r['outcome']}")
        axs[0, k].set_ylabel("mN m")
        axs[1, k].plot(s["t"], s["orbit_deg"], label="orbit about pivot")
        axs[1, k].plot(s["t"], s["turn_deg"], label="mover turn")
        axs[1, k].axhline(30, ls=":", c="k")
        axs[1, k].axhline(60, ls=":", c="k")
        axs[1, k].set_xlabel("t (s)")
        axs[1, k].set_ylabel("deg")
    axs[0, 0].legend(fontsize=7)
    axs[1, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "mechanism.png", dpi=110)
    if figures is not None:
        fig.savefig(figures / "gear_mechanism.png", dpi=110)
    plt.close(fig)
    slim = {k: {kk: vv for kk, vv in v.items() if kk != "series"} for k, v in res.items()}
    atomic_write_json(out / "mechanism.json", res)
    return slim


MAP_NAMES = ("friction", "strength_mass", "friction_mass", "load", "schedule", "load_fine")


def main(argv=None) -> int:
    ap = base_parser(__doc__.splitlines()[0], "gear_study", seed=21)
    ap.add_argument("--trials", type=positive_int, default=6, help="trials per map cell (--quick: 2)")
    ap.add_argument(
        "--maps",
        nargs="*",
        default=None,
        choices=MAP_NAMES,
        metavar="MAP",
        help=f"which maps (default: all of {' '.join(MAP_NAMES)}; --quick: a 2 x 2 friction map)",
    )
    ap.add_argument("--mechanism", action="store_true", help="also the traced mechanism trials")
    add_profile_argument(ap)
    ap.add_argument(
        "--figures",
        type=out_folder,
        default=None,
        metavar="DIR",
        help="also put the PNG figures here (e.g. docs/figures; default: only in --out)",
    )
    a = ap.parse_args(argv)
    check_profile(a.profile)  # an unknown profile: one line, before anything is written
    a.out.mkdir(parents=True, exist_ok=True)
    opts = RunnerOptions.from_args(a)
    trials = 2 if a.quick else a.trials
    summary = {}
    errors, first, total = 0, "", 0
    for name, spec in grids(a.quick, a.profile).items():
        if a.maps is not None and name not in a.maps:
            continue
        # the settings hold every argument but where/how it runs, --profile included
        settings = study_settings(a, trials=trials)
        m = run_map(name, spec, trials, a.seed, a.out, opts, settings=settings, profile=a.profile)
        errors, first, total = errors + m["errors"], first or m["first_error"], total + len(m["cells"]) * trials
        atomic_write_json(a.out / f"map_{name}.json", m)
        plot_map(name, m, a.out / f"map_{name}.png")
        if a.figures is not None:
            a.figures.mkdir(parents=True, exist_ok=True)
            plot_map(name, m, a.figures / f"gear_map_{name}.png")
        summary[name] = m["rate"]
        print(
            f"map {name}: x {m['x']} {m['xs']}, y {m['y']} {m['ys']}\n  "
            + "\n  ".join(" ".join(pct(v) for v in row) for row in m["rate"])
        )
    if a.mechanism:
        mech = mechanism(a.out, a.figures, a.profile)
        print(json.dumps(mech, indent=1))
    raise_if_errors("gear_study", errors, total, first, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

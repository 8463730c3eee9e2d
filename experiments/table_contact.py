"""The table contact options side by side (docs/physics_model.md, "Table contact").

    python -m experiments.table_contact [--quick] [--out out/table_contact]

For each option (a set of profile overrides on ``nominal``), the single-module probes of
``donuts_mj.model.probes``, every step metered: steps with no foot on the table while pushed at
1.05 and 1.5 mu m g for 0.3 s and while spun down from 20 rad/s; the slide at 1.5 mu m g and the
spin-down's turn against Coulomb (and the slide at 1.05 mu m g); the creep of a push at
0.9 mu m g; the lowest and highest share of a foot's load at rest (1 = weight / feet); the
largest foot slip in 0.3 s at 0.9 and 0.95 of the ring's limit wrench for two mixed push-twists
(partial slip). The "gravity x100" option of the issue is
the shared model with gravity scaled up and the table friction scaled down on the compiled model.

Writes OUT/table_contact.json and .md. ``--quick``: the chosen option and the shared one only.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from experiments.common import base_parser, run_main, write_json

OPTIONS: dict[str, dict[str, Any]] = {
    "shared z (previous)": {"numerics.table_contact": "shared", "numerics.impratio": 1.0, "geometry.feet": 12},
    "loaded feet, factor 1": {"numerics.foot_load_factor": 1.0},
    "loaded feet, factor 30": {"numerics.foot_load_factor": 30.0},
    "loaded feet, factor 100, 12 feet": {"geometry.feet": 12},
    "loaded feet, factor 100, 6 feet (chosen)": {},
    "loaded feet, factor 100, 6 feet, impratio 1": {"numerics.impratio": 1.0},
    "loaded feet, factor 100, 3 feet": {"geometry.feet": 3},
}
#: the mixed push-twists of the partial-slip columns (as in tests/test_table_contact.py)
MIXED = ((1.0, 0.0, 40.0), (0.3, 0.5, -20.0))
QUICK = ("shared z (previous)", "loaded feet, factor 100, 6 feet (chosen)")


def measure(overrides: dict[str, Any]) -> dict[str, Any]:
    """The probes of one option."""
    from donuts_core.constants import GRAVITY_M_PER_S2 as G
    from donuts_mj.model import probes
    from donuts_mj.model.params import load_profile

    prof = load_profile("nominal").with_overrides(overrides)
    mu, weight = prof.friction.table, prof.mass.total_kg * G
    t0 = time.perf_counter()
    s105 = probes.slide(prof, 0.3, 1.05 * mu * weight)
    s15 = probes.slide(prof, 0.3, 1.5 * mu * weight)
    creep = probes.slide(prof, 0.0, 0.9 * mu * weight)
    spin = probes.spin_down(prof, 20.0, 200)
    share = probes.foot_loads(prof) / (weight / prof.geometry.feet)
    # partial slip near the limit: the largest foot slip at 0.9 and 0.95 of two mixed push-twists
    partial = {
        f"slip_{k}_mm": round(max(probes.push_and_twist(prof, tw, k).shift_m for tw in MIXED) * 1e3, 3)
        for k in (0.9, 0.95)
    }
    return {
        "overrides": overrides,
        "off_1.05": s105.steps_off,
        "off_1.5": s15.steps_off,
        "off_spin": spin.steps_off,
        "slide_1.05_over_coulomb": round(s105.travel_m / (0.5 * 0.05 * mu * G * 0.09), 4),
        "slide_1.5_over_coulomb": round(s15.travel_m / (0.5 * 0.5 * mu * G * 0.09), 4),
        "spin_turn_over_coulomb": round(spin.turn_rad * 2.0 * spin.predicted_rad_per_s2 / 400.0, 4),
        "creep_0.9_mm": round(creep.travel_m * 1e3, 4),
        "foot_share_at_rest": [round(float(share.min()), 3), round(float(share.max()), 3)],
        **partial,
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def gravity_scaled() -> dict[str, Any]:
    """The shared model with gravity x100 and table friction / 100 (the issue's first option): the
    probes' 1.05 and 1.5 slides, stepped here on the edited compiled model."""
    import mujoco

    from donuts_core.constants import GRAVITY_M_PER_S2 as G
    from donuts_mj.model.module import BIT_FLOOR
    from donuts_mj.model.params import load_profile
    from donuts_mj.model.probes import SEAT_STEPS, single_module

    prof = load_profile("nominal").with_overrides(OPTIONS["shared z (previous)"])
    out: dict[str, Any] = {"overrides": "shared z, gravity x100, table friction / 100 (on the compiled model)"}
    for k in (1.05, 1.5):
        col, d = single_module(prof)
        m = col.model
        m.opt.gravity[:] *= 100.0
        feet = (m.geom_contype == BIT_FLOOR) | (m.geom_conaffinity == BIT_FLOOR)
        m.geom_friction[feet, 0] /= 100.0
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        for _ in range(SEAT_STEPS):
            mujoco.mj_step(m, d)
        bodies = np.nonzero(col.handles.body_module == 0)[0]
        mass = m.body_mass[bodies]
        d.xfrc_applied[bodies, 0] = k * prof.friction.table * mass.sum() * G * mass / mass.sum()
        x0, off = d.subtree_com[bodies[0], 0], 0
        for _ in range(300):
            mujoco.mj_step(m, d)
            off += not any(floor in (int(c.geom[0]), int(c.geom[1])) for c in d.contact[: d.ncon])
        out[f"off_{k}"] = off
        if k == 1.5:
            travel = d.subtree_com[bodies[0], 0] - x0
            out["slide_1.5_over_coulomb"] = round(travel / (0.5 * 0.5 * prof.friction.table * G * 0.09), 4)
    return out


def table_md(rows: dict[str, dict[str, Any]]) -> str:
    cols = (
        "off_1.05",
        "off_1.5",
        "off_spin",
        "slide_1.05_over_coulomb",
        "slide_1.5_over_coulomb",
        "spin_turn_over_coulomb",
        "creep_0.9_mm",
        "foot_share_at_rest",
        "slip_0.9_mm",
        "slip_0.95_mm",
    )
    lines = ["| option | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(str(r.get(c, "-")) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = base_parser(__doc__.splitlines()[0], "table_contact", runner=False, seed=None).parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = QUICK if args.quick else tuple(OPTIONS)
    rows: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(names, 1):
        print(f"[{i}/{len(names)}] {name}", flush=True)
        rows[name] = measure(OPTIONS[name])
    if not args.quick:
        rows["shared z, gravity x100, table friction / 100"] = gravity_scaled()
    write_json(args.out / "table_contact.json", rows)
    (args.out / "table_contact.md").write_text(table_md(rows), encoding="utf-8")
    print(table_md(rows), end="")
    return 0 if all(math.isfinite(float(r.get("slide_1.5_over_coulomb", 0.0))) for r in rows.values()) else 1


if __name__ == "__main__":
    raise SystemExit(run_main(main))

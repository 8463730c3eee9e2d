"""Contact stiffness against the SEP pull: how far docking faces sink into each other (physics).

    python -m experiments.contact_stiffness [--quick] [--moves K] [--numerics TC:DT ...]
        [--out docs/results/contact_stiffness]

The faf1 plan of TS1 with 6 modules, each of its first K moves executed in full dynamics (every
module free, the gear-tuned profile, no retries) from the plan's kinematic state, once per
numerics setting ``TC:DT`` (time constant of every contact, module-module and table alike,
and timestep, ms). After every MuJoCo step the
run reads every contact between two different modules and keeps the deepest penetration, the
largest vertical component of a penetrating contact's normal, and the highest rise of any
module's root off its seated height.

Why: a face that re-closes under the SEP pull (a few newtons on a 3 g rigid zone) has no contact
force during the step in which it flies, so it arrives deep inside its partner; how deep depends
on how fast the contact pushes back (its time constant) and on the step. Deep enough and two rim
capsules cross axes, their normal turns vertical and a module climbs onto its neighbours.

``--probes TC ...`` (ms, dt 1 ms) also measures what limits the stiffness, on single modules
and a bonded pair (the scenes of ``donuts_mj.model.probes``, which the invariant tests use): how high a module rises
while pushed across the table at twice its friction limit for 0.3 s (MuJoCo's convex contact
lifts sliding feet); how a module spun to 20 rad/s decelerates against Coulomb's mu m g r_foot / I;
and, for a magnet-bonded pair started 1 deg off its site and turned -3 deg, the lowest table load
fraction and the largest yaw rate over 2 s after a 0.2 s settle, under both SEP laws.

Writes OUT/contact_stiffness.json and .md. ``--quick``: 1 move, settings 5:1 and 2.5:1, probes at
2.5 ms.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.args import positive_float, positive_int
from experiments.common import base_parser, run_main, write_json

DEFAULT_NUMERICS = ((5.0, 1.0), (3.0, 1.0), (2.5, 1.0), (2.0, 1.0), (1.0, 0.5))
QUICK_NUMERICS = ((5.0, 1.0), (2.5, 1.0))


def _numerics(text: str) -> tuple[float, float]:
    try:
        tc, dt = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected TC:DT in ms, e.g. 2:1") from None
    if not (tc > 0 and dt > 0 and tc >= 2 * dt):
        raise argparse.ArgumentTypeError(f"{text!r}: need DT > 0 and TC >= 2 DT (MuJoCo's stability limit)")
    return tc, dt


class _Monitor:
    """Per-step worst case over the contacts between two different modules."""

    def __init__(self) -> None:
        self.penetration_m = 0.0
        self.normal_z = 0.0
        self.rise_m = 0.0

    def read(self, model: Any, data: Any, qz: np.ndarray) -> None:
        root = model.body_rootid[model.geom_bodyid]
        for i in range(data.ncon):
            c = data.contact[i]
            r1, r2 = root[c.geom1], root[c.geom2]
            if r1 != r2 and r1 != 0 and r2 != 0 and c.dist < 0.0:
                self.penetration_m = max(self.penetration_m, -float(c.dist))
                self.normal_z = max(self.normal_z, abs(float(c.frame[2])))
        self.rise_m = max(self.rise_m, float(np.max(data.qpos[qz], initial=0.0)))


def one_move(move_index: int, tc_ms: float, dt_ms: float) -> dict[str, Any]:
    from donuts_mj.execution.executor import Executor, ExecutorSettings
    from donuts_mj.model.params import load_profile
    from donuts_mj.primitives.trial import primitive_of
    from experiments.neighbourhood_check import plan_states
    from planners.scenarios import Scenario

    sc, states = plan_states("ts1", 6, 0, move_index + 1)
    centres, mv = states[move_index]
    profile = load_profile("gear-tuned").with_overrides(
        {
            "numerics.contact_timeconst_s": tc_ms * 1e-3,
            "numerics.timestep_s": dt_ms * 1e-3,
        }
    )
    monitor = _Monitor()

    class MonitoredExecutor(Executor):  # an experiment-only hook: read the contacts after every step
        def _simulate(self, scene, tracker, t_max, t_min, log_index, **kw):  # type: ignore[no-untyped-def]
            sim = scene.sim
            m = sim.model
            qz = np.array([m.jnt_qposadr[j] for j in range(m.njnt) if m.joint(j).name.endswith("root_z")], dtype=int)
            step = sim.step

            def monitored(n: int = 1) -> None:
                for _ in range(n):
                    step(1)
                    monitor.read(m, sim.data, qz)

            sim.step = monitored  # type: ignore[method-assign]
            try:
                return super()._simulate(scene, tracker, t_max, t_min, log_index, **kw)
            finally:
                sim.step = step  # type: ignore[method-assign]

    ex = MonitoredExecutor(
        Scenario(centres, sc.goal, sc.obstacles, f"{sc.name}-m{move_index}"),
        [mv],
        {"planner": "faf1", "params": {}},
        profile,
        primitive_of({"profile": "gear-tuned"}),
        ExecutorSettings(hops=None, max_retries=0, max_replans=0),
    )
    t0 = time.perf_counter()
    ex.run()
    r = ex.records[0]
    return {
        "move_index": move_index,
        "contact_timeconst_ms": tc_ms,
        "timestep_ms": dt_ms,
        "outcome": r["outcome"],
        "max_penetration_mm": round(monitor.penetration_m * 1e3, 3),
        "max_normal_z": round(monitor.normal_z, 3),
        "max_rise_mm": round(monitor.rise_m * 1e3, 3),
        "wall_s": round(time.perf_counter() - t0, 2),
    }


def _profile_at(tc_ms: float, law: str = "dipole"):
    from donuts_mj.model.params import load_profile

    return load_profile("nominal").with_overrides({"numerics.contact_timeconst_s": tc_ms * 1e-3, "sep.law": law})


def slide_rise(tc_ms: float) -> dict[str, float]:
    """A module pushed at its centre of mass with twice its friction limit for 0.3 s
    (``donuts_mj.model.probes.slide``)."""
    from donuts_core.constants import GRAVITY_M_PER_S2
    from donuts_mj.model.collective import Layout, build_collective
    from donuts_mj.model.probes import slide

    prof = _profile_at(tc_ms)
    mass = build_collective(Layout.of([[0.0, 0.0]]), prof).model.body_mass[1:].sum()
    r = slide(prof, 0.0, 2.0 * prof.friction.table * mass * GRAVITY_M_PER_S2)
    return {"slide_rise_mm": round(r.max_rise_m * 1e3, 3), "slide_speed_m_per_s": round(r.speed_m_per_s, 3)}


def spin_decel(tc_ms: float) -> dict[str, float]:
    """A module given 20 rad/s about its axis: measured deceleration / Coulomb's over 60 ms
    (``donuts_mj.model.probes.spin_down``)."""
    from donuts_mj.model.probes import spin_down

    r = spin_down(_profile_at(tc_ms))
    return {"spin_decel_over_coulomb": round(r.measured_rad_per_s2 / r.predicted_rad_per_s2, 3)}


def bonded_pair(tc_ms: float, law: str) -> dict[str, float]:
    """Pivot SEP 0 north against mover SEP 6 south, the mover 1 deg off its site, turned -3 deg
    (``donuts_mj.model.probes.bonded_pair_at_rest``)."""
    from donuts_mj.model.probes import bonded_pair_at_rest

    r = bonded_pair_at_rest(_profile_at(tc_ms, law), 1.0, -3.0)
    return {
        f"pair_{law}_min_table_frac": round(r.min_table_frac, 3),
        f"pair_{law}_max_yaw_rad_per_s": round(r.max_yaw_rad_per_s, 4),
    }


def probe_row(tc_ms: float) -> dict[str, Any]:
    return {
        "contact_timeconst_ms": tc_ms,
        **slide_rise(tc_ms),
        **spin_decel(tc_ms),
        **bonded_pair(tc_ms, "dipole"),
        **bonded_pair(tc_ms, "table"),
    }


def probes_md(rows: list[dict[str, Any]]) -> str:
    lines = [
        "",
        "## What limits the stiffness (single module, bonded pair; dt 1 ms)",
        "",
        "| contact tc ms | rise while sliding mm (speed m/s) | spin deceleration / Coulomb | bonded pair, dipole law:"
        " min table fraction / max yaw rad/s | bonded pair, table law |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['contact_timeconst_ms']:g} | {r['slide_rise_mm']:.2f} ({r['slide_speed_m_per_s']:.2f}) | "
            f"{r['spin_decel_over_coulomb']:.3f} | {r['pair_dipole_min_table_frac']:.3f} / "
            f"{r['pair_dipole_max_yaw_rad_per_s']:.4f} | {r['pair_table_min_table_frac']:.3f} / "
            f"{r['pair_table_max_yaw_rad_per_s']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def summary_md(rows: list[dict[str, Any]], cmd: str) -> str:
    lines = [
        "# Contact stiffness against the SEP pull (TS1, 6 modules, full dynamics)",
        "",
        f"`{cmd}` ({time.strftime('%Y-%m-%d')}). Worst over each setting's moves.",
        "",
        "| contact tc ms | dt ms | moves | deepest penetration mm | largest normal z | highest rise mm"
        " | moves not achieved | mean wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["contact_timeconst_ms"], r["timestep_ms"]) for r in rows}, reverse=True)
    for tc, dt in keys:
        rs = [r for r in rows if (r["contact_timeconst_ms"], r["timestep_ms"]) == (tc, dt)]
        lines.append(
            f"| {tc:g} | {dt:g} | {len(rs)} | {max(r['max_penetration_mm'] for r in rs):.2f} | "
            f"{max(r['max_normal_z'] for r in rs):.2f} | {max(r['max_rise_mm'] for r in rs):.2f} | "
            f"{sum(r['outcome'] != 'success' for r in rs)} | {np.mean([r['wall_s'] for r in rs]):.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = base_parser(__doc__, "contact_stiffness", runner=False, seed=None)
    p.add_argument("--moves", type=positive_int, default=8, help="moves of the plan")
    p.add_argument(
        "--numerics",
        type=_numerics,
        nargs="+",
        default=list(DEFAULT_NUMERICS),
        metavar="TC:DT",
        help="contact time constant and timestep (ms), e.g. 2:1",
    )
    p.add_argument(
        "--probes",
        type=positive_float,
        nargs="*",
        default=[],
        metavar="TC",
        help="contact time constants (ms) for the table and bonded-pair probes (--quick: 2.5)",
    )
    args = p.parse_args(argv)
    settings = QUICK_NUMERICS if args.quick else args.numerics
    probe_tcs = [2.5] if args.quick else list(args.probes)
    moves = 1 if args.quick else args.moves
    out = Path(args.out)
    rows = []
    for tc, dt in settings:
        for k in range(moves):
            rows.append(one_move(k, tc, dt))
            print(f"  tc {tc:g} ms dt {dt:g} ms move {k}: {rows[-1]}", flush=True)
    probe_rows = []
    for tc in probe_tcs:
        probe_rows.append(probe_row(tc))
        print(f"  probes tc {tc:g} ms: {probe_rows[-1]}", flush=True)
    cmd = "python -m experiments.contact_stiffness " + " ".join(sys.argv[1:] if argv is None else argv)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "contact_stiffness.json", {"command": cmd, "rows": rows, "probes": probe_rows})
    (out / "contact_stiffness.md").write_text(summary_md(rows, cmd) + (probes_md(probe_rows) if probe_rows else ""))
    print(f"  wrote {out}/contact_stiffness.json, .md")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))

"""Speed and numerics benchmarks of the DONUT physics (not a test).

Usage:
  python benchmarks/bench_physics.py [--sizes 1 2 5 10 20 50] [--seconds 1.0] [--set key=value ...]
      [--repeats 3] [--json F] [--law dipole|table]
      [--no-magnets]   # the same clusters without an SEP bank: MuJoCo (and the guard) alone
  python benchmarks/bench_physics.py --law dipole table [--sizes 10] ...
      # the two SEP force laws side by side in one run (per-step cost ratio, see bench_laws)
  python benchmarks/bench_physics.py --feet 12 6 [--sizes 10 50] ...
      # table-feet counts side by side in one run (per-step cost ratio, see bench_feet)
  python benchmarks/bench_physics.py --numerics [--cases pull cluster5 switch] [--json F]
      # dt / integrator / solver sweep on three cases (see bench_numerics)

Speed: N modules hex-packed and touching (neighbours 2R apart, connectors facing), every bonded
SEP on (+1 for connectors 0-5, -1 for 6-11, so every facing pair attracts; the rest off), built
once with the SEP plugin (donuts_mj.native) and settled for 0.2 s with the magnets on. From that
one settled state (mjSTATE_INTEGRATION, warmstart included) the same compiled model is stepped
for --seconds of simulated time by each path on its own MjData, the paths interleaved 10 steps
at a time in a rotating order (a load burst on the shared machine hits them alike), after a
warm-up:

* native: ``Simulation.step`` with the plugin computing the magnets inside ``mj_step`` (per step:
  the bank, one ``mujoco.mj_step``, the guard);
* python: ``Simulation.step`` on the python backend (mj_step1, the numba/numpy magnet kernels
  writing xfrc_applied, mj_step2, the guard); the plugin sees every level at 0;
* bare: ``mujoco.mj_step`` alone, every level 0 (magnets disabled): MuJoCo's own step rate.
  Without the magnets' pull the cluster relaxes and keeps fewer contacts (bare_ncon), so part of
  the difference to "native" is physics, not the magnet computation; hence also
* raw: ``mujoco.mj_step`` with the plugin on (no Simulation, no guard): the same physics as
  native. With the plugin's own cost measured alone (magnet_cpu_us: mj_passive with the levels on
  minus off, best of --repeats; beside it the python path's per-step magnet kernels), raw less
  the plugin is MuJoCo's own work for the magnets' physics (mujoco_own_cpu_us), and
  cpu_ratio_native_same_physics = that / native is the share of a native step that is MuJoCo's.

Each row (and --json) gives modules, steps_per_s (the default backend: native when the plugin
loads), bare_steps_per_s, x_real_time, native/python rates and their ratios to bare, the mean
contacts (per module, table feet vs ring-ring), constraint rows and solver iterations, and
MuJoCo's profiler split of the native step (mjcb_time installed for a separate run, from the
plugin library's clock): collision, constraint making, solver, velocity stage (passive forces,
the plugin among them), the rest.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np

from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import NORTH
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import Profile, load_profile
from donuts_mj.model.readback import module_centres_m, module_orientations_rad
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


def bond_levels(centres: np.ndarray) -> np.ndarray:
    """(N, 12) levels: each connector that faces a neighbour on, +1 on connectors 0-5 and -1 on
    6-11, so the facing pair (k, k+6) attracts; the other SEPs are off (their caps still attract)."""
    n = len(centres)
    levels = np.zeros((n, 12))
    for i, j in zip(
        *np.nonzero(np.abs(np.linalg.norm(centres[:, None] - centres[None], axis=-1) - 2.0) < 1e-6), strict=True
    ):
        d = centres[j] - centres[i]
        k = int(round(math.degrees(math.atan2(d[1], d[0])) / 30.0)) % 12
        levels[i, k] = 1.0 if k < 6 else -1.0
    return levels


def make_sim(
    n: int, profile: Profile, magnets: bool = True, centres: np.ndarray | None = None, backend: str | None = None
) -> Simulation:
    centres = hex_cluster(n) if centres is None else np.asarray(centres, dtype=float)
    col = build_collective(Layout.of(centres), profile, sep_backend=backend)
    data = col.make_data()
    bank = SEPBank(n, profile.sep_params(), initial_levels=bond_levels(centres)) if magnets else None
    return Simulation(col.model, data, profile, bank, handles=col.handles)


_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION.value
_T = mujoco.mjtTimer


def _restore(m: mujoco.MjModel, d: mujoco.MjData, x0: np.ndarray) -> None:
    mujoco.mj_setState(m, d, x0, _INTEGRATION)
    mujoco.mj_forward(m, d)


def _contacts(m: mujoco.MjModel, d: mujoco.MjData, floor: int) -> tuple[int, int]:
    """(table-foot contacts, other contacts) in d."""
    if d.ncon == 0:
        return 0, 0
    g = np.array([d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]])
    feet = int(np.sum((g == floor).any(axis=0)))
    return feet, int(d.ncon) - feet


def _profile(m, d, run, steps: int) -> dict[str, float]:
    """MuJoCo's profiler split of ``run`` (ms per step, shares of mj_step), timer from the plugin lib."""
    import ctypes

    from donuts_mj import native

    if not native.available():
        return {}
    clock = ctypes.CDLL(str(native.library_path())).donuts_timer_ms
    clock.restype = ctypes.c_double
    for t in d.timer:  # timers accumulate: count from here
        t.duration, t.number = 0.0, 0
    mujoco.set_mjcb_time(clock)
    try:
        run(steps)
    finally:
        mujoco.set_mjcb_time(None)
    ms = {
        name: d.timer[getattr(_T, f"mjTIMER_{name.upper()}")].duration / steps
        for name in (
            "step",
            "position",
            "velocity",
            "actuation",
            "constraint",
            "advance",
            "pos_kinematics",
            "pos_inertia",
            "pos_collision",
            "pos_make",
            "pos_project",
        )
    }
    step = ms["step"] or float("nan")
    out = {"step_ms": round(ms["step"], 4)}
    parts = {
        "collision": ms["pos_collision"],
        "make_constraints": ms["pos_make"] + ms["pos_project"],
        "solver": ms["constraint"],
        "velocity_stage": ms["velocity"],
        "kinematics_inertia": ms["pos_kinematics"] + ms["pos_inertia"],
        "actuation": ms["actuation"],
        "integrate": ms["advance"],
    }
    for k, v in parts.items():
        out[f"{k}_share"] = round(v / step, 3)
    out["other_share"] = round(1.0 - sum(parts.values()) / step, 3)
    return out


def _interleaved(
    runs: dict[Any, tuple[mujoco.MjData, Callable[[int], Any]]],
    steps: int,
    observe: Callable[[Any, mujoco.MjData], Sequence[float]] | None = None,
    chunk: int = 10,
) -> tuple[dict[Any, np.ndarray], int]:
    """Step every path of ``runs`` (its MjData, its stepping function) ``steps`` steps in interleaved
    chunks, the order rotating, so that a load burst on the shared machine hits all paths alike.

    Returns per path ``[wall s, CPU s, *observe sums]`` (``observe(path, data)`` after each chunk)
    and the number of chunks.
    """
    names = list(runs)
    width = 2 + (len(observe(names[0], runs[names[0]][0])) if observe else 0)
    acc = {name: np.zeros(width) for name in names}
    nchunk = -(-steps // chunk)
    for c in range(nchunk):
        k = min(chunk, steps - c * chunk)
        for name in names[c % len(names) :] + names[: c % len(names)]:
            dd, run = runs[name]
            t0, c0 = time.perf_counter(), time.thread_time()
            run(k)
            a = acc[name]
            a[0] += time.perf_counter() - t0
            a[1] += time.thread_time() - c0
            if observe:
                a[2:] += observe(name, dd)
    return acc, nchunk


def bench_speed(
    sizes: list[int], profile: Profile, seconds: float, magnets: bool = True, repeats: int = 3
) -> list[dict]:
    from donuts_mj import native

    have_native = native.resolve_backend("auto") == "native"
    rows = []
    for n in sizes:
        rows.append(_speed_row(n, profile, seconds, magnets, repeats, have_native))
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _speed_row(n: int, profile: Profile, seconds: float, magnets: bool, repeats: int, have_native: bool) -> dict:
    """One size of bench_speed (see the module docstring)."""
    from donuts_mj import native

    dt = profile.numerics.timestep_s
    centres = hex_cluster(n)
    col = build_collective(Layout.of(centres), profile, sep_backend="native" if have_native else "python")
    m, h = col.model, col.handles
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    levels = bond_levels(centres) if magnets else np.zeros((n, 12))
    d = col.make_data()
    Simulation(m, d, profile, SEPBank(n, profile.sep_params(), levels), h).step(int(round(0.2 / dt)))
    x0 = np.empty(mujoco.mj_stateSize(m, _INTEGRATION))
    mujoco.mj_getState(m, d, x0, _INTEGRATION)
    steps = max(20, int(round(seconds / dt)))

    def start(backend: str | None):
        """A fresh MjData at the settled state and the stepping function of one path."""
        dd = mujoco.MjData(m)
        _restore(m, dd, x0)
        if backend == "raw":  # mj_step with the plugin on (levels in ctrl), no Simulation around it
            native.SEPControls.of(m).set_levels(dd, levels)
            return dd, lambda k: mujoco.mj_step(m, dd, k)
        if backend is None:
            dd.ctrl[:] = 0.0  # every level 0: the plugin adds nothing
            return dd, lambda k: mujoco.mj_step(m, dd, k)
        sim = Simulation(m, dd, profile, SEPBank(n, profile.sep_params(), levels), h, sep_backend=backend)
        if backend == "python":
            dd.ctrl[:] = 0.0  # the plugin sees every level at 0
        return dd, sim.step

    paths: dict[str, str | None] = {"bare": None}
    if magnets:
        paths["python"] = "python"
        if have_native:
            paths["native"] = "native"
            paths["raw"] = "raw"
    # every path on its own MjData from the same settled state, stepped in interleaved chunks (the
    # order rotating): a load burst on the shared machine hits all paths alike
    for backend in paths.values():  # warm up (numba kernels loaded, first-call costs paid)
        start(backend)[1](10)
    runs = {name: start(backend) for name, backend in paths.items()}
    # wall, cpu, then ncon, feet, ring, nefc, iterations summed over chunks
    acc, nchunk = _interleaved(
        runs, steps, lambda _, dd: (dd.ncon, *_contacts(m, dd, floor), dd.nefc, dd.solver_niter[0])
    )
    rate = {k: steps / v[0] for k, v in acc.items()}
    cpu = {k: v[1] / steps for k, v in acc.items()}  # CPU s per step
    ours = "native" if "native" in rate else ("python" if "python" in rate else "bare")
    stat = {k: v[2:] / nchunk for k, v in acc.items()}
    row = {
        "modules": n,
        "magnets": magnets,
        "backend": ours,
        "steps_per_s": round(rate[ours], 1),
        "bare_steps_per_s": round(rate["bare"], 1),
        "x_real_time": round(rate[ours] * dt, 3),
        "ratio_to_bare": round(rate[ours] / rate["bare"], 3),
    }
    for k in ("native", "python"):
        if k in rate:
            row[f"{k}_steps_per_s"] = round(rate[k], 1)
            row[f"ratio_{k}_bare"] = round(rate[k] / rate["bare"], 3)
            row[f"cpu_ratio_{k}_bare"] = round(cpu["bare"] / cpu[k], 3)
    row["cpu_us_per_step"] = {k: round(v * 1e6, 1) for k, v in cpu.items()}
    st = stat[ours]
    row.update(
        {
            "bare_x_real_time": round(rate["bare"] * dt, 3),
            "ncon": round(st[0], 1),
            "contacts_per_module": round(st[0] / n, 2),
            "table_contacts": round(st[1], 1),
            "module_contacts": round(st[2], 1),
            "nefc": round(st[3], 1),
            "solver_iter": round(st[4], 2),
            "bare_ncon": round(stat["bare"][0], 1),
            "bare_nefc": round(stat["bare"][3], 1),
            "bare_solver_iter": round(stat["bare"][4], 2),
            "sim_s": round(steps * dt, 3),
        }
    )
    if magnets:
        row["magnet_cpu_us"] = cost = _magnet_cost(m, x0, profile, levels, h, have_native, repeats)
        if "raw" in cpu:
            # the same physics (the magnets' contacts) without our work: the raw mj_step less the plugin
            own = cpu["raw"] * 1e6 - cost["plugin"]
            row["mujoco_own_cpu_us"] = round(own, 1)
            row["cpu_ratio_native_same_physics"] = round(own / (cpu["native"] * 1e6), 3)
            row["cpu_ratio_python_same_physics"] = round(own / (cpu["python"] * 1e6), 3)
    if have_native:
        nprof = min(steps, 500)
        if magnets:
            row["profile_native"] = _profile(m, *start("native"), nprof)
        row["profile_bare"] = _profile(m, *start(None), nprof)
    return row


def _magnet_cost(m, x0, profile: Profile, levels: np.ndarray, h, have_native: bool, repeats: int) -> dict:
    """CPU us per evaluation of the magnets alone at the settled state, best of ``repeats``.

    plugin: mj_passive with the levels on minus off (the plugin's compute); kernels: the python
    path's per-step magnet work (Simulation._apply_sep_forces: gather, numba pair kernel, wrench).
    """
    from donuts_mj import native

    d = mujoco.MjData(m)
    _restore(m, d, x0)
    n = 2000 if m.nbody < 200 else 200
    out: dict[str, float] = {}
    sim = Simulation(m, d, profile, SEPBank(len(levels), profile.sep_params(), levels), h, sep_backend="python")
    mujoco.mj_step1(m, d)
    best = {"kernels": np.inf, "plugin_on": np.inf, "plugin_off": np.inf}
    for _ in range(repeats):
        c0 = time.thread_time()
        for _ in range(n):
            sim._apply_sep_forces()
        best["kernels"] = min(best["kernels"], (time.thread_time() - c0) / n)
        if have_native:
            ctl = native.SEPControls.of(m)
            for key, lv in (("plugin_on", levels), ("plugin_off", np.zeros_like(levels))):
                ctl.set_levels(d, lv)
                c0 = time.thread_time()
                for _ in range(n):
                    mujoco.mj_passive(m, d)
                best[key] = min(best[key], (time.thread_time() - c0) / n)
    out["kernels"] = round(best["kernels"] * 1e6, 1)
    if have_native:
        out["plugin"] = round((best["plugin_on"] - best["plugin_off"]) * 1e6, 1)
    return out


def bench_laws(sizes: list[int], profile: Profile, laws: list[str], seconds: float, repeats: int = 3) -> list[dict]:
    """Per-step cost of the SEP force laws side by side, in one run.

    For each size: one compiled collective per law (``sep.law`` overridden; the same layout and
    levels as bench_speed), all started from one state settled for 0.2 s with the first law; the
    native and the python path of every law stepped on its own MjData in interleaved chunks of 10
    steps (rotating order), as bench_speed does. Reported per law: steps per second and CPU
    microseconds per step of each path, and the magnets alone (``_magnet_cost``: plugin and
    numba kernels); then the ratios of every law to the first (CPU per step, > 1 = slower).
    """
    from donuts_mj import native

    have_native = native.resolve_backend("auto") == "native"
    rows = []
    for n in sizes:
        rows.append(_law_row(n, profile, laws, seconds, repeats, have_native))
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _law_row(n: int, profile: Profile, laws: list[str], seconds: float, repeats: int, have_native: bool) -> dict:
    """One size of bench_laws."""
    dt = profile.numerics.timestep_s
    centres = hex_cluster(n)
    levels = bond_levels(centres)
    profs = {law: profile.with_overrides({"sep.law": law}) for law in laws}
    cols = {
        law: build_collective(Layout.of(centres), profs[law], sep_backend="native" if have_native else "python")
        for law in laws
    }
    first = laws[0]
    m0 = cols[first].model
    d = cols[first].make_data()
    Simulation(m0, d, profs[first], SEPBank(n, profs[first].sep_params(), levels), cols[first].handles).step(
        int(round(0.2 / dt))
    )
    x0 = np.empty(mujoco.mj_stateSize(m0, _INTEGRATION))
    mujoco.mj_getState(m0, d, x0, _INTEGRATION)
    steps = max(20, int(round(seconds / dt)))

    def start(law: str, backend: str):
        m, prof = cols[law].model, profs[law]
        dd = mujoco.MjData(m)
        _restore(m, dd, x0)
        sim = Simulation(m, dd, prof, SEPBank(n, prof.sep_params(), levels), cols[law].handles, sep_backend=backend)
        if backend == "python":
            dd.ctrl[:] = 0.0  # the plugin sees every level at 0
        return dd, sim.step

    backends = ["native", "python"] if have_native else ["python"]
    paths = [(law, b) for law in laws for b in backends]
    for path in paths:  # warm up (numba kernels loaded, first-call costs paid)
        start(*path)[1](10)
    acc, _ = _interleaved({path: start(*path) for path in paths}, steps)
    wall = {path: a[0] for path, a in acc.items()}
    cpu = {path: a[1] for path, a in acc.items()}
    row: dict[str, Any] = {"modules": n, "laws": laws, "steps": steps}
    for law in laws:
        entry: dict[str, Any] = {}
        for b in backends:
            entry[f"{b}_steps_per_s"] = round(steps / wall[(law, b)], 1)
            entry[f"{b}_cpu_us_per_step"] = round(cpu[(law, b)] / steps * 1e6, 1)
        entry["magnet_cpu_us"] = _magnet_cost(
            cols[law].model, x0, profs[law], levels, cols[law].handles, have_native, repeats
        )
        row[law] = entry
    for law in laws[1:]:
        ratio = {
            f"{b}_step_cpu": round(row[law][f"{b}_cpu_us_per_step"] / row[first][f"{b}_cpu_us_per_step"], 3)
            for b in backends
        }
        for key in row[law]["magnet_cpu_us"]:
            ratio[f"magnets_{key}"] = round(
                row[law]["magnet_cpu_us"][key] / max(row[first]["magnet_cpu_us"][key], 1e-9), 3
            )
        row[f"ratio_{law}_to_{first}"] = ratio
    return row


def bench_feet(sizes: list[int], profile: Profile, feet: list[int], seconds: float) -> list[dict]:
    """Per-step cost of table-feet counts (``geometry.feet``) side by side, in one run
    (:func:`bench_variants` with one variant per count)."""
    return bench_variants(sizes, profile, {str(f): {"geometry.feet": f} for f in feet}, seconds)


#: ``--table``: the table contacts of docs/physics_model.md side by side (the previous one first).
TABLE_VARIANTS: dict[str, dict[str, Any]] = {
    "shared": {"numerics.table_contact": "shared", "numerics.impratio": 1.0, "geometry.feet": 12},
    "loaded_12": {"geometry.feet": 12},
    "loaded_6": {"geometry.feet": 6},
}


def bench_variants(
    sizes: list[int], profile: Profile, variants: dict[str, dict[str, Any]], seconds: float
) -> list[dict]:
    """Per-step cost of profile variants (label -> overrides) side by side, in one run.

    For each size: one compiled collective per variant (the same layout and levels as
    bench_speed), each settled for 0.2 s with the magnets on, then every variant's ``Simulation.step``
    (the default backend) on its own MjData in interleaved chunks of 10 steps (rotating order), as
    bench_speed does. Reported per variant: steps per second, CPU microseconds per step, the mean
    contacts (table feet, ring-ring), constraint rows and solver iterations; then each variant's CPU
    per step over the first one's (< 1 = cheaper).
    """
    rows = []
    for n in sizes:
        rows.append(_variants_row(n, profile, variants, seconds))
        print(json.dumps(rows[-1]), flush=True)
    return rows


def _variants_row(n: int, profile: Profile, variants: dict[str, dict[str, Any]], seconds: float) -> dict:
    """One size of bench_variants."""
    dt = profile.numerics.timestep_s
    centres = hex_cluster(n)
    levels = bond_levels(centres)
    steps = max(20, int(round(seconds / dt)))
    runs: dict[str, tuple[mujoco.MjData, Callable[[int], Any]]] = {}
    floors: dict[str, tuple[mujoco.MjModel, int]] = {}
    for label, overrides in variants.items():
        prof = profile.with_overrides(overrides)
        col = build_collective(Layout.of(centres), prof)
        d = col.make_data()
        sim = Simulation(col.model, d, prof, SEPBank(n, prof.sep_params(), levels), col.handles)
        sim.step(int(round(0.2 / dt)))
        runs[label] = (d, sim.step)
        floors[label] = (col.model, mujoco.mj_name2id(col.model, mujoco.mjtObj.mjOBJ_GEOM, "floor"))

    def observe(label: str, d: mujoco.MjData) -> tuple[float, ...]:
        return (d.ncon, *_contacts(*floors[label][:1], d, floors[label][1]), d.nefc, d.solver_niter[0])

    # wall, cpu, then ncon, table feet, ring, nefc, iterations summed over chunks
    acc, nchunk = _interleaved(runs, steps, observe)
    labels = list(variants)
    row: dict[str, Any] = {"modules": n, "variants": labels, "steps": steps}
    for label in labels:
        a = acc[label]
        st = a[2:] / nchunk
        row[label] = {
            "steps_per_s": round(steps / a[0], 1),
            "cpu_us_per_step": round(a[1] / steps * 1e6, 1),
            "ncon": round(st[0], 1),
            "table_contacts": round(st[1], 1),
            "module_contacts": round(st[2], 1),
            "nefc": round(st[3], 1),
            "solver_iter": round(st[4], 2),
        }
    for label in labels[1:]:
        mine, ref = row[label], row[labels[0]]
        row[f"cpu_ratio_{label}_to_{labels[0]}"] = round(mine["cpu_us_per_step"] / ref["cpu_us_per_step"], 3)
        row[f"wall_ratio_{label}_to_{labels[0]}"] = round(ref["steps_per_s"] / mine["steps_per_s"], 3)
    return row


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
    row.update(
        {
            "stable": ok,
            "note": why,
            "steps_per_s": round(done / wall, 1) if wall > 0 else None,
            "real_time_factor": round(done * dt / wall, 3) if wall > 0 else None,
        }
    )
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
            grid.append({"numerics.timestep_s": dt, "numerics.integrator": "implicitfast", "numerics.solver": solver})
    for it in (3, 5, 10):
        grid.append({"numerics.timestep_s": 0.001, "numerics.integrator": "implicitfast", "numerics.iterations": it})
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
                    row["final_gap_mm"] = round(
                        float(
                            (np.linalg.norm(r["centres_m"][1] - r["centres_m"][0]) - 2 * profile.geometry.radius_m)
                            * 1e3
                        ),
                        3,
                    )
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
    parser.add_argument(
        "--no-magnets",
        action="store_true",
        help="speed without an SEP bank (MuJoCo alone), to judge a run on a loaded machine",
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="speed: best of this many runs of the magnet-cost timing"
    )
    parser.add_argument("--json", help="also write the rows to this JSON file")
    parser.add_argument(
        "--feet",
        type=int,
        nargs="+",
        default=None,
        help="table-feet counts side by side in one run (bench_feet), e.g. --feet 12 6",
    )
    parser.add_argument(
        "--table",
        action="store_true",
        help="the table contacts side by side in one run (previous shared z, loaded feet 12 and 6)",
    )
    parser.add_argument(
        "--law",
        nargs="+",
        choices=("dipole", "table"),
        help="SEP force law(s); two: both side by side in one run (bench_laws)",
    )
    args = parser.parse_args(argv)
    load0 = os.getloadavg()
    profile = load_profile(args.profile)
    if args.set:
        profile = profile.with_overrides(dict(s.split("=", 1) for s in args.set))
    if args.law and len(args.law) == 1:
        profile = profile.with_overrides({"sep.law": args.law[0]})
    if args.table:
        rows = bench_variants(args.sizes, profile, TABLE_VARIANTS, args.seconds)
    elif args.feet:
        rows = bench_feet(args.sizes, profile, list(dict.fromkeys(args.feet)), args.seconds)
    elif args.law and len(args.law) > 1 and not args.numerics:
        rows = bench_laws(args.sizes, profile, list(dict.fromkeys(args.law)), args.seconds, repeats=args.repeats)
    elif args.numerics:
        rows = bench_numerics(profile, tuple(args.cases))
    else:
        rows = bench_speed(args.sizes, profile, args.seconds, magnets=not args.no_magnets, repeats=args.repeats)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {
                    "command": "python benchmarks/bench_physics.py "
                    + " ".join(argv if argv is not None else sys.argv[1:]),
                    "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "load_average_start": load0,
                    "load_average": os.getloadavg(),
                    "rows": rows,
                },
                fh,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

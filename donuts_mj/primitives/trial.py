"""Running a motion primitive physically: the pivot + mover scene, one trial, its class, Monte Carlo.

Scene: pivot module 0 at the origin, mover module 1 at 2R on +x (pivot SEP 0 touches mover SEP 6),
both with orientation 0, on the table. The move goes CCW about the pivot (see
``donuts_mj.primitives.schedules``). How the pivot is held (paper 3.2 assumes "connected to many other
modules keeping it relatively stationary"):

* ``fixed``: every body of the pivot (root and its 12 rigid zones) welded to the world: a rigid,
  immovable pivot (the paper's assumption taken literally);
* ``back``: the root and the seven rigid zones facing away from the mover (SEPs 3..9) welded; the
  half that meets the mover stays flexible (a module held by neighbours behind it);
* ``cluster``: three more modules bonded behind the pivot (at 120, 180, 240 deg, pivot SEPs 4, 6, 8
  north against their south SEPs), everything free on the table (the paper's picture, physically);
* ``free``: the pivot alone and free on the table (a control: nothing holds it).

Classification of one trial against the kinematic expectation (``planners.world``: the mover centre
at 2R from the pivot, 30 deg further CCW; the orientation the reading gives), after the schedule,
its settling time and then until the mover is at rest (orbit steady within 0.5 deg and orientation
within 1 deg over 0.2 s; at most 1.5 s after the schedule's end), with the pivot's actual centre
as reference:

* ``detached``: the centres are more than 2.25 R apart (a gap of 5.75 mm: no magnet bond holds);
* ``success``: the connector state of the kinematic model: the mover touches the pivot with the
  expected SEP pair and no longer with the start pair, and rests nearer the target site than any
  other (orbit within +-15 deg, half a pitch, of the target); the pair fixes the orientation. Orbit
  and turn are world angles about the pivot's actual centre: a pivot that turns under the mover
  (``cluster``, ``free``) does not count as travel (its turn is recorded). For on-axis rotation the centre stays (orbit within
  +-7.5 deg of 0) and the mover's next SEP takes over the contact (variant ``aligned-end``: the
  start pair released and the mover SEP one pitch away, in either sense, touching the pivot's SEP;
  variant ``aligned-start``, whose expected pair is the start pair: a turn of 30 +- 15 deg in either
  sense; the sense found is reported). ``outcome_strict`` applies the
  earlier rigid-disc window instead (orbit within +-7.5 deg of the target, no connector test): bonded
  flexible rings rest 6-7 deg short of the rigid-disc site (docs/primitives.md section 2), so that
  window splits trials that ended in the same connector state;
* ``spun``: spun in place: orbit within +-7.5 deg of 0, turned by more than 15 deg;
* ``slid``: slid off: still attached, but the orbit is more than 7.5 deg from both 0 and the target
  (or at the target with the wrong orientation);
* ``other``: anything else: no motion (orbit and turn small), or a physics blow-up (``error``).

Monte Carlo: each trial draws its manufacturing spread from its own ``numpy.random.Generator``
(seeded by ``donuts_core.sweep.runner.trial_seed``): F_max ~ N(profile value, 0.15) N clipped at +-3.5 SD (paper 3.1; 1.11 N nominal), k_s ~ N(28.01,
2.85) N/m (paper 3.3; the hinge stiffness scales with it), table and module friction x U(0.8, 1.2),
module mass x N(1, 0.02), and the mover's start angle N(0, 0.5 deg). The success rate carries a
95 % Wilson interval (``scipy.stats.binomtest``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import mujoco
import numpy as np

from donuts_mj.model.collective import Layout, build_collective, module_handles, sep_positions_m
from donuts_mj.model.params import N_SEGMENTS, Profile, load_profile
from donuts_mj.primitives.schedules import MOVER, PIVOT, Primitive, build
from donuts_mj.model.readback import ContactProbe, module_inertia_z, split_pair_force
from donuts_mj.magnets.law import SEPBank, sep_forces
from donuts_mj.sim import PhysicsInstability, Simulation
from donuts_core.errors import DonutsError

HOLDS = ("fixed", "back", "cluster", "free")
OUTCOMES = ("success", "spun", "slid", "detached", "other")
ORBIT_TOL_DEG = 7.5
ARRIVAL_TOL_DEG = 15.0  # half a pitch: nearer the target site than the start (with the connector test)
START_CONTACT = (0, 6)  # (pivot SEP, mover SEP) touching at the start of every primitive scene
TURN_TOL_DEG = 15.0
DETACH_R = 2.25
SAMPLE_S = 0.01  # s, trace sampling period
REST_WINDOW_S = 0.2  # s: the mover is at rest when its orbit and turn stay within
REST_ORBIT_DEG = 0.5  # these ranges over the window
REST_TURN_DEG = 1.0
REST_MAX_S = 1.5  # s: at most this long after the schedule's end (settle included)
NOMINAL_KS = 28.01  # N/m, paper 3.3
KS_SD = 2.85
FMAX_SD = 0.15  # N, paper 3.1
PIVOT_ID, MOVER_ID = 0, 1


# ------------------------------------------------------------------------------------------------
# Parameters -> profile
# ------------------------------------------------------------------------------------------------

def trial_profile(params: Mapping[str, Any], rng: np.random.Generator | None) -> tuple[Profile, dict[str, float]]:
    """The profile of one trial: base profile, --set overrides, mass scale, and (if ``rng``) the spread."""
    base = load_profile(params.get("profile", "nominal"))
    ov: dict[str, Any] = dict(params.get("overrides", {}))
    prof = base.with_overrides(ov) if ov else base
    scale = float(params.get("mass_scale", 1.0))
    drawn: dict[str, float] = {}
    if rng is not None and params.get("spread", True):
        # clipped at +-3.5 SD about the profile's own value (a fixed [0.6, 1.6] N window used to
        # clip every profile stronger than 1.6 N down to 1.6 N: docs/primitives.md section 5)
        f0 = float(prof.sep.get("pull_at_contact_N", 1.11))
        fmax = float(np.clip(rng.normal(f0, FMAX_SD), f0 - 3.5 * FMAX_SD, f0 + 3.5 * FMAX_SD))
        ks = float(np.clip(rng.normal(NOMINAL_KS, KS_SD), 18.0, 38.0))
        ft = float(rng.uniform(0.8, 1.2))
        fm = float(rng.uniform(0.8, 1.2))
        ms = float(np.clip(rng.normal(1.0, 0.02), 0.9, 1.1))
        drawn = {"pull_at_contact_N": fmax, "k_s_N_per_m": ks, "table_friction_x": ft,
                 "module_friction_x": fm, "mass_x": ms}
        scale *= ms
        prof = prof.with_overrides({
            "sep.pull_at_contact_N": fmax,
            "stiffness.hinge_Nm_per_rad": prof.stiffness.hinge_Nm_per_rad * ks / NOMINAL_KS,
            "friction.table": prof.friction.table * ft,
            "friction.module": prof.friction.module * fm,
        })
    if scale != 1.0:
        m = prof.mass
        prof = prof.with_overrides({
            "mass.module_without_battery_kg": m.module_without_battery_kg * scale,
            "mass.sep_kg": m.sep_kg * scale,
            "mass.battery_kg": m.battery_kg * scale,
        })
    return prof, drawn


def profile_schedule(profile: str) -> dict[str, Any]:
    """The schedule saved next to a tuned profile (``NAME.schedule.json``), or {}."""
    import json
    from importlib import resources
    from pathlib import Path

    p = Path(profile)
    if p.suffix == ".toml":
        side = p.with_suffix(".schedule.json")
        return json.loads(side.read_text()) if side.is_file() else {}
    res = resources.files("donuts_mj.models").joinpath("profiles", f"{profile}.schedule.json")
    return json.loads(res.read_text()) if res.is_file() else {}


def primitive_of(params: Mapping[str, Any]) -> Primitive:
    """The primitive of a trial; a tuned profile's saved schedule fills in variant and time_scale."""
    params = dict(params)
    if params.get("primitive", "gear") == "gear":
        sched = profile_schedule(str(params.get("profile", "nominal")))
        for key in ("variant", "reading", "time_scale"):
            if params.get(key) is None and sched.get(key) is not None:
                params[key] = sched[key]
    prim = build(params.get("primitive", "gear"), params.get("reading"), params.get("variant"))
    ts = float(params.get("time_scale", 1.0))
    ramp = params.get("ramp")
    settle = params.get("settle_s")
    if ts != 1.0 or ramp is not None or settle is not None:
        prim = prim.scaled(ts, settle_s=None if settle is None else float(settle),
                           ramp=None if ramp is None else bool(ramp))
    return prim


# ------------------------------------------------------------------------------------------------
# Scene
# ------------------------------------------------------------------------------------------------

@dataclass
class Scene:
    sim: Simulation
    profile: Profile
    primitive: Primitive
    mover_bodies: np.ndarray
    mover_body_mass: np.ndarray
    hold: str


def build_scene(params: Mapping[str, Any], profile: Profile, prim: Primitive, start_deg: float = 0.0) -> Scene:
    hold = params.get("hold", "fixed")
    if hold not in HOLDS:
        raise DonutsError(f"unknown pivot hold {hold!r}; choose one of {', '.join(HOLDS)}")
    a = math.radians(start_deg)
    centres = [[0.0, 0.0], [2.0 * math.cos(a), 2.0 * math.sin(a)]]
    thetas = [0.0, a]
    if hold == "cluster":
        for deg in (120.0, 180.0, 240.0):
            centres.append([2.0 * math.cos(math.radians(deg)), 2.0 * math.sin(math.radians(deg))])
            thetas.append(0.0)
    col = build_collective(Layout.of(centres, thetas), profile, compile=False)
    spec = col.spec
    if hold in ("fixed", "back"):
        segs = range(N_SEGMENTS) if hold == "fixed" else range(3, 10)
        for name in ["m00_donut", *[f"m00_seg_{p:02d}" for p in segs]]:
            spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                              name1=name, name2="world", solref=[0.002, 1.0],
                              # MuJoCo's default weld impedance (0.9, 0.95) let the 1.1 N bond pull
                              # the "fixed" pivot 2-3 mm; the contact solimp of the profile holds it
                              # to 0.5 mm (docs/primitives.md, verification)
                              solimp=[0.99, 0.999, 0.0005, 0.5, 2.0])
    model = spec.compile()
    handles = module_handles(model, profile.geometry.radius_m)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = handles.n_modules
    levels = np.zeros((n, N_SEGMENTS))
    lv = prim.initial_levels()
    levels[PIVOT_ID] = lv[PIVOT]
    levels[MOVER_ID] = lv[MOVER]
    if hold == "cluster":
        for k, (psep, nsep) in enumerate(((4, 10), (6, 0), (8, 2))):
            levels[PIVOT_ID, psep] = 1.0
            levels[2 + k, nsep] = -1.0
    bank = SEPBank(n, profile.sep_params(), levels, ramp=prim.ramp)
    for e in prim.events:
        bank.schedule(e.time_s, MOVER_ID if e.role == MOVER else PIVOT_ID, e.seps, e.kind, e.count)
    sim = Simulation(model, data, profile, bank, handles)
    bodies = np.nonzero(handles.body_module == MOVER_ID)[0]
    return Scene(sim, profile, prim, bodies, model.body_mass[bodies].copy(), hold)


# ------------------------------------------------------------------------------------------------
# One trial
# ------------------------------------------------------------------------------------------------

def _relative(sim: Simulation) -> tuple[np.ndarray, float, float, float]:
    """(mover - pivot) centre vector (m), its polar angle, the mover's and the pivot's orientation (rad)."""
    h = sim.handles
    sep = sep_positions_m(sim.data, h)
    c = sep.mean(axis=1)
    steps = (2 * math.pi / N_SEGMENTS) * np.arange(N_SEGMENTS)

    def heading(k: int) -> float:
        rel = sep[k] - c[k]
        ang = np.arctan2(rel[:, 1], rel[:, 0]) - steps
        return math.atan2(np.sin(ang).mean(), np.cos(ang).mean())

    v = c[MOVER_ID] - c[PIVOT_ID]
    return v, math.atan2(v[1], v[0]), heading(MOVER_ID), heading(PIVOT_ID)


def _unwrap(prev: float, new: float) -> float:
    return prev + (new - prev + math.pi) % (2 * math.pi) - math.pi


def _magnet_on_mover(sim: Simulation) -> dict[str, float]:
    """Net magnet force on the mover split along the line of centres (``magnet_radial_N``, + pushes
    the mover away from the pivot) and across it (``magnet_tangential_N``, + CCW about the pivot),
    and the magnet torque on the mover about its own centre and about the contact point (N m)."""
    h, d = sim.handles, sim.data
    pos = sep_positions_m(d, h).reshape(-1, 2)
    normal = d.site_xmat[h.sep_site.reshape(-1)][:, [0, 3]]
    level = np.asarray(sim.sep_bank.levels).reshape(-1)
    owner = np.repeat(np.arange(h.n_modules), N_SEGMENTS)
    F, tau = sep_forces(pos, normal, level, owner, sim._sep_params)
    rows = slice(MOVER_ID * N_SEGMENTS, (MOVER_ID + 1) * N_SEGMENTS)
    c = pos.reshape(h.n_modules, N_SEGMENTS, 2).mean(axis=1)
    cm, cp = c[MOVER_ID], c[PIVOT_ID]
    contact = cp + (cm - cp) * 0.5
    f, t, p = F[rows], tau[rows], pos[rows]

    def about(o: np.ndarray) -> float:
        r = p - o
        return float(np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]) + t.sum())

    u = (cm - cp) / max(np.linalg.norm(cm - cp), 1e-12)
    ftot = f.sum(axis=0)
    return {"magnet_radial_N": float(ftot @ u), "magnet_tangential_N": float(ftot[0] * -u[1] + ftot[1] * u[0]),
            "magnet_torque_Nm": about(cm), "magnet_torque_contact_Nm": about(contact)}


def _trace_row(sim: Simulation, probe: ContactProbe, angles: tuple[float, float, float], dist_R: float) -> dict[str, float]:
    """One sample of a traced trial (the columns of ``donuts primitive --trace``)."""
    orbit, turn, pivot_turn = angles
    contact = probe.read(sim.data, pair=(PIVOT_ID, MOVER_ID))
    frac = contact.table_normal_frac
    normal, tangential, vertical = split_pair_force(sim.data, sim.handles, PIVOT_ID, MOVER_ID, contact.pair_force_N)
    row = {"t_s": sim.time, "orbit_deg": orbit, "turn_deg": turn, "pivot_turn_deg": pivot_turn, "dist_R": dist_R,
           "mover_table_normal_frac": float(frac[MOVER_ID]), "pivot_table_normal_frac": float(frac[PIVOT_ID]),
           "max_foot_lift_m": float(np.nanmax(contact.foot_lift_m[[PIVOT_ID, MOVER_ID]])),
           "contact_normal_N": normal, "contact_tangential_N": tangential, "contact_vertical_N": vertical,
           **_magnet_on_mover(sim), "mover_yaw_rate_rad_s": float(_mover_yaw_rate(sim))}
    levels = sim.sep_bank.levels
    for role, module in (("pivot", PIVOT_ID), ("mover", MOVER_ID)):
        for k in range(N_SEGMENTS):
            row[f"{role}_sep{k:02d}_level"] = float(levels[module, k])
    return row


def run_trial(params: Mapping[str, Any], seed: int = 0) -> dict[str, Any]:
    """One physical trial of a primitive; returns the outcome class and the measured end state.

    ``params`` (JSON-able): primitive, reading, variant, profile, overrides {dotted: value},
    mass_scale, load_N (compressive load on the mover toward the pivot centre), hold, spread
    (bool, manufacturing spread drawn from ``seed``), time_scale, ramp, settle_s, trace (bool:
    return a sampled time series, with magnet torques).
    """
    rng = np.random.default_rng(seed)
    profile, drawn = trial_profile(params, rng)
    prim = primitive_of(params)
    start_deg = float(rng.normal(0.0, 0.5)) if params.get("spread", True) else 0.0
    scene = build_scene(params, profile, prim, start_deg)
    sim = scene.sim
    load = float(params.get("load_N", 0.0))
    trace = bool(params.get("trace", False))
    probe = ContactProbe(sim.model, sim.handles) if trace else None
    w = scene.mover_body_mass / scene.mover_body_mass.sum()
    xf = sim.data.xfrc_applied
    user = np.zeros((len(scene.mover_bodies), 3))
    chunk = max(1, int(round(SAMPLE_S / sim.model.opt.timestep)))
    v, phi0, th0, ps0 = _relative(sim)
    phi, th, ps = phi0, th0, ps0
    series: list[dict[str, float]] = []
    pivot0 = sim.module_state().centres_m[PIVOT_ID].copy()
    err = ""
    t_end = min(prim.duration_s, float(params.get("t_end_s", math.inf)))
    max_gap = 0.0
    t0 = time.perf_counter()
    # After the schedule, keep simulating until the mover is at rest (orbit and turn steady over
    # REST_WINDOW_S), at most REST_MAX_S more: a mover still ringing about its end pose must not be
    # classified by the phase of the ringing at an arbitrary instant (docs/primitives.md section 2).
    to_rest = bool(params.get("to_rest", True)) and not math.isfinite(float(params.get("t_end_s", math.inf)))
    t_hard = t_end + (REST_MAX_S if to_rest else 0.0)
    window = max(2, int(round(REST_WINDOW_S / SAMPLE_S)))
    recent: list[tuple[float, float]] = []
    at_rest = False
    try:
        while sim.time < t_hard - 1e-9:
            if sim.time >= t_end - 1e-9:
                if not to_rest:
                    break
                if len(recent) >= window:
                    o = [a for a, _ in recent[-window:]]
                    r = [b for _, b in recent[-window:]]
                    if max(o) - min(o) < REST_ORBIT_DEG and max(r) - min(r) < REST_TURN_DEG:
                        at_rest = True
                        break
            if load:
                u = -v / max(np.linalg.norm(v), 1e-12)
                new = np.zeros_like(user)
                new[:, 0] = load * w * u[0]
                new[:, 1] = load * w * u[1]
                xf[scene.mover_bodies, :3] += new - user
                user = new
            if probe is not None:
                angles = (math.degrees(phi - phi0), math.degrees(th - th0), math.degrees(ps - ps0))
                series.append(_trace_row(sim, probe, angles, float(np.linalg.norm(v) / profile.geometry.radius_m)))
            sim.step(chunk)
            v, p_new, t_new, s_new = _relative(sim)
            phi, th, ps = _unwrap(phi, p_new), _unwrap(th, t_new), _unwrap(ps, s_new)
            recent.append((math.degrees(phi), math.degrees(th)))
            if len(recent) > window:
                del recent[0]
            max_gap = max(max_gap, float(np.linalg.norm(v)) / profile.geometry.radius_m - 2.0)
    except PhysicsInstability as exc:
        err = str(exc)
    wall = time.perf_counter() - t0
    R = profile.geometry.radius_m
    dist_R = float(np.linalg.norm(v) / R)
    pivot_turn = math.degrees(ps - ps0)
    # In the world frame, about the pivot's actual centre: the kinematic model keeps the pivot
    # where it is, so a pivot (or cluster) that turns under the mover does not count as travel
    # of the mover (recorded as pivot_turn_deg, with pivot_shift_mm).
    orbit = math.degrees(phi - phi0)
    turn = math.degrees(th - th0)
    state = sim.module_state()
    touching = [(k, l) for (i, k, j, l) in state.touching if (i, j) == (PIVOT_ID, MOVER_ID)]
    outcome = classify(prim, orbit, turn, dist_R, bool(err), contacts=touching)
    strict = classify(prim, orbit, turn, dist_R, bool(err))
    out: dict[str, Any] = {
        "outcome": outcome, "outcome_strict": strict, "orbit_deg": round(orbit, 3), "turn_deg": round(turn, 3), "dist_R": round(dist_R, 4),
        "max_gap_R": round(max_gap, 4), "pivot_shift_mm": round(float(np.linalg.norm(state.centres_m[PIVOT_ID] - pivot0)) * 1e3, 3),
        "contacts": touching, "expected_contact": list(prim.expected_contact),
        "charges_mover": prim.charges()[MOVER], "charges_pivot": prim.charges()[PIVOT],
        "pivot_turn_deg": round(pivot_turn, 3), "at_rest": at_rest, "rest_extra_s": round(max(0.0, sim.time - t_end), 4),
        "sim_s": round(sim.time, 4), "sim_wall_s": round(wall, 3), "error": err, **drawn,
    }
    if trace:
        I_o, m = module_inertia_z(sim.model, sim.data, sim.handles, MOVER_ID)
        out["trace"] = series
        out["start_orbit_deg"] = math.degrees(phi0)  # the trace's orbit/turn are relative to these
        out["start_theta_deg"] = math.degrees(th0)
        out["I_o_kgm2"] = I_o
        out["mass_kg"] = m
        out["I_contact_kgm2"] = I_o + m * R * R
    return out


#: Columns of ``donuts primitive --trace`` before the SEP levels (units in the names; _frac = over
#: the module's weight; forces on the mover: + normal pushes it away from the pivot, + tangential
#: is counter-clockwise about the pivot).
TRACE_COLUMNS = ("t_s", "orbit_deg", "turn_deg", "pivot_turn_deg", "dist_R", "mover_table_normal_frac",
                 "pivot_table_normal_frac", "max_foot_lift_m", "contact_normal_N", "contact_tangential_N",
                 "contact_vertical_N", "magnet_radial_N", "magnet_tangential_N", "magnet_torque_Nm",
                 "magnet_torque_contact_Nm", "mover_yaw_rate_rad_s")


def switched_seps(prim: Primitive) -> list[tuple[str, int]]:
    """(role, SEP) of every SEP the schedule pulses, pivot first, in SEP order."""
    keys = {(e.role, k) for e in prim.events for k in e.seps}
    return sorted(keys, key=lambda rk: (rk[0] != PIVOT, rk[1]))


def write_trace_csv(path: Any, traced: Mapping[str, Any], prim: Primitive) -> None:
    """Write a traced trial (``run_trial(..., trace=True)``) as CSV: one row per sample (10 ms),
    :data:`TRACE_COLUMNS` then the level of every SEP the schedule switches (``mover_sep07_level``)."""
    import csv
    import io

    from donuts_core.fileio import atomic_write_text

    cols = [*TRACE_COLUMNS, *(f"{role}_sep{k:02d}_level" for role, k in switched_seps(prim))]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for row in traced["trace"]:
        writer.writerow([f"{row[c]:.6g}" for c in cols])
    atomic_write_text(path, buf.getvalue())


def _mover_yaw_rate(sim: Simulation) -> float:
    j = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_JOINT, f"m{MOVER_ID:02d}_root_yaw")
    return float(sim.data.qvel[sim.model.jnt_dofadr[j]]) if j >= 0 else 0.0


def classify(prim: Primitive, orbit_deg: float, turn_deg: float, dist_R: float, error: bool = False,
             contacts: Sequence[Sequence[int]] | None = None) -> str:
    """The outcome class (tolerances: the module docstring).

    ``contacts``: the touching (pivot SEP, mover SEP) pairs at the end. The on-axis rotation
    succeeds when the centre stays (orbit within the quarter pitch) and, given ``contacts`` and an
    expected pair other than the start pair (variant ``aligned-end``), the start pair is released
    and the mover SEP one pitch away on either side touches the pivot's SEP (either sense, as the
    turn window; the reading's sense is ``expected_contact``, the found one is in ``contacts``);
    for ``aligned-start`` (expected = start pair) |turn| = 30 +- 15 deg.
    Given ``contacts``, a move succeeds when the mover is attached, rests nearer the target site than any
    other (orbit within half a pitch of it) and touches the pivot with the expected SEP pair and no
    longer with the start pair (0, 6): the connector state of the kinematic model. Which mover SEP
    faces the pivot fixes the orientation, so no separate turn window applies (bonded flexible
    rings rest with turns of 44-50 deg for the roll's rigid-disc 60). Without ``contacts`` the rigid-disc window (orbit within
    +-7.5 deg of the target) is used instead (``strict``; reported beside it).
    """
    if error or not all(map(math.isfinite, (orbit_deg, turn_deg, dist_R))):
        return "other"
    if dist_R > DETACH_R:
        return "detached"
    at_start = abs(orbit_deg) <= ORBIT_TOL_DEG
    turn_ok = abs(turn_deg - prim.expected_turn_deg) <= TURN_TOL_DEG
    if prim.name == "rotation":
        if contacts is not None and tuple(prim.expected_contact) != START_CONTACT:
            # the connector state: the centre stays, the start pair is released and the mover's
            # next SEP on either side holds the pivot's SEP (one pitch in either sense, as the
            # turn window; the sense is reported)
            pairs = {tuple(int(v) for v in c) for c in contacts}
            p0, m0 = START_CONTACT
            spun_pairs = {(p0, (m0 + 1) % 12), (p0, (m0 - 1) % 12)}
            if at_start and pairs & spun_pairs and START_CONTACT not in pairs:
                return "success"
        elif at_start and abs(abs(turn_deg) - abs(prim.expected_turn_deg)) <= TURN_TOL_DEG:
            return "success"
    elif contacts is None:
        if abs(orbit_deg - prim.expected_orbit_deg) <= ORBIT_TOL_DEG and turn_ok:
            return "success"
    else:
        pairs = {tuple(int(v) for v in c) for c in contacts}
        if (abs(orbit_deg - prim.expected_orbit_deg) <= ARRIVAL_TOL_DEG
                and tuple(prim.expected_contact) in pairs and START_CONTACT not in pairs):
            return "success"
    if at_start:
        return "spun" if abs(turn_deg) > TURN_TOL_DEG else "other"
    return "slid"


# ------------------------------------------------------------------------------------------------
# Monte Carlo
# ------------------------------------------------------------------------------------------------

def wilson_ci(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials (scipy.stats.binomtest)."""
    if n <= 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def summarise(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Summary of per-trial outcome dicts: trials, success_rate, ci95, counts per class, means."""
    n = len(results)
    counts = {c: 0 for c in OUTCOMES}
    for r in results:
        counts[r.get("outcome", "other") if r.get("outcome") in counts else "other"] += 1
    k = counts["success"]
    lo, hi = wilson_ci(k, n)
    out: dict[str, Any] = {"trials": n, "successes": k, "success_rate": (k / n) if n else float("nan"),
                           "ci95": [lo, hi], "counts": counts}
    if n and all("outcome_strict" in r for r in results):  # the rigid-disc +-7.5 deg window, for comparison
        ks = sum(1 for r in results if r["outcome_strict"] == "success")
        out.update({"successes_strict": ks, "success_rate_strict": ks / n, "ci95_strict": list(wilson_ci(ks, n))})
    if n and any("at_rest" in r for r in results):
        out["at_rest"] = sum(1 for r in results if r.get("at_rest"))
    for key in ("orbit_deg", "turn_deg", "dist_R", "sim_wall_s"):
        vals = [float(r[key]) for r in results if key in r and r[key] is not None]
        if vals:
            out[f"mean_{key}"] = float(np.mean(vals))
    return out


def trial_params(primitive: str = "gear", *, reading: str | None = None, variant: str | None = None,
                 profile: str = "nominal", overrides: Mapping[str, Any] | None = None, load_N: float = 0.0,
                 mass_scale: float = 1.0, hold: str = "fixed", spread: bool = True, **extra: Any) -> dict[str, Any]:
    """A JSON-able parameter dict for :func:`run_trial` (None values dropped)."""
    p = {"primitive": primitive, "reading": reading, "variant": variant, "profile": str(profile),
         "overrides": dict(overrides or {}), "load_N": float(load_N), "mass_scale": float(mass_scale),
         "hold": hold, "spread": bool(spread), **extra}
    return {k: v for k, v in p.items() if v is not None}


def monte_carlo(params: Mapping[str, Any], trials: int, seed: int, out_dir: Any, *, name: str = "trials",
                options: Any = None, label: str | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``trials`` runs of :func:`run_trial` through ``donuts_core.sweep.runner.Sweep`` (resumable store in out_dir)."""
    from donuts_core.sweep.runner import Sweep

    sweep = Sweep(run_trial, [dict(params) for _ in range(int(trials))], out_dir, name=name, sweep_seed=int(seed))
    run = sweep.run(options, label=label)
    rows = []
    for r in run.results:
        if r.ok:
            rows.append({"trial": r.index, "seed": r.seed, **(r.result or {})})
        else:
            rows.append({"trial": r.index, "seed": r.seed, "outcome": "other", "error": r.error})
    return rows, summarise(rows)

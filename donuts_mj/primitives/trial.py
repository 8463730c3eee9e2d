"""Running a motion primitive physically: the pivot + mover scene and one trial (its trace, its class).

Scene: pivot module 0 at the origin, mover module 1 at 2R on +x (pivot SEP 0 touches mover SEP 6),
both with orientation 0, on the table. The move goes CCW about the pivot (see
``donuts_mj.primitives.schedules``). How the pivot is held (paper 3.2 assumes "connected to many other
modules keeping it relatively stationary"):

* ``fixed``: every body of the pivot (root and its 12 rigid zones, and the links of its flexible
  zones where they have a length) welded to the world: a rigid, immovable pivot (the paper's
  assumption taken literally);
* ``back``: the root and the seven rigid zones facing away from the mover (SEPs 3..9) welded, and
  the links of the flexible zones between two of them; the half that meets the mover stays
  flexible (a module held by neighbours behind it);
* ``cluster``: three more modules bonded behind the pivot (at 120, 180, 240 deg, pivot SEPs 4, 6, 8
  north against their south SEPs), everything free on the table (the paper's picture, physically);
* ``free``: the pivot alone and free on the table (a control: nothing holds it).

A trial runs the schedule, its settling time and then until the mover is at rest (orbit steady
within 0.5 deg and orientation within 1 deg over 0.2 s; at most 1.5 s after the schedule's end),
and is classified by ``donuts_mj.primitives.outcome.classify`` (with the connector test; the
rigid-disc window without it is ``outcome_strict``). A simulation that blows up raises: that is
an error of the trial (recorded by the sweep runner), never an outcome class.

Spread: each trial draws its manufacturing spread from its own ``numpy.random.Generator``
(seeded by ``donuts_core.sweep.trial_seed``): F_max ~ N(profile value, 0.15) N clipped at
+-3.5 SD (paper 3.1; 1.11 N nominal), k_s ~ N(28.01, 2.85) N/m (paper 3.3; the hinge stiffness
scales with it), table and module friction x U(0.8, 1.2),
module mass x N(1, 0.02), and the mover's start angle N(0, 0.5 deg). Monte Carlo over many trials:
``donuts_mj.primitives.montecarlo``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import mujoco
import numpy as np

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import sep_forces
from donuts_mj.model.collective import CompiledCollective, Layout, collective_spec, compile_collective
from donuts_mj.model.module import table_load
from donuts_mj.model.params import Profile, load_profile
from donuts_mj.model.readback import (
    ContactProbe,
    module_inertia_z,
    orientations_of,
    ring_shape,
    sep_positions_m,
    split_pair_force,
    zone_bends_rad,
)
from donuts_mj.primitives.outcome import classify
from donuts_mj.primitives.schedules import MOVER, PIVOT, PRIMITIVES, Primitive, build
from donuts_mj.sim import Simulation

HOLDS = ("fixed", "back", "cluster", "free")
SAMPLE_S = 0.01  # s, trace sampling period
REST_WINDOW_S = 0.2  # s: the mover is at rest when its orbit and turn stay within
REST_ORBIT_DEG = 0.5  # these ranges over the window
REST_TURN_DEG = 1.0
REST_MAX_S = 1.5  # s: at most this long after the schedule's end (settle included)
NOMINAL_KS = 28.01  # N/m, paper 3.3
KS_SD = 2.85
FMAX_SD = 0.15  # N, paper 3.1
PIVOT_ID, MOVER_ID = 0, 1
# The profile ``donuts primitive`` runs unless told otherwise: the bench calibration's output
# (issue 14). Its calibration found no plausible point (docs/calibration.md 3), so its four
# CALIBRATED constants are a point inside their physical ranges, not a fit. Library calls
# (:class:`TrialParams`) default to ``nominal``, the paper-only profile, which the studies name.
CLI_DEFAULT_PROFILE = "bench"


@dataclass(frozen=True)
class TrialParams:
    """Everything that defines one trial except its seed (JSON-able through :meth:`to_json`).

    ``time_scale``, ``reading`` and ``variant`` left None take the values saved with a tuned
    profile (``NAME.schedule.json``), else the primitive's defaults. ``t_end_s`` cuts the trial
    short (then it is not run to rest); ``trace`` records a sample every 10 ms.
    """

    primitive: str = "gear"
    reading: str | None = None
    variant: str | None = None
    profile: str = "nominal"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    load_N: float = 0.0  # N, compressive load on the mover toward the pivot centre
    mass_scale: float = 1.0
    hold: str = "fixed"
    spread: bool = True
    time_scale: float | None = None
    ramp: bool | None = None
    settle_s: float | None = None
    t_end_s: float | None = None
    to_rest: bool = True
    trace: bool = False
    # the primitive's last pulse event stops after this many charges: a switch left part-way (the
    # rotation-translation's flip held back, docs/calibration.md 3.1); None: as scheduled
    last_charges: int | None = None
    # the states of the places the paper leaves free ("X"), one letter N/S/O per place
    # (Primitive.with_free_places); None: off
    free_places: str | None = None

    def __post_init__(self) -> None:
        if self.primitive not in PRIMITIVES:
            raise DonutsError(f"unknown primitive {self.primitive!r}; choose one of {', '.join(PRIMITIVES)}")
        if self.hold not in HOLDS:
            raise DonutsError(f"unknown pivot hold {self.hold!r}; choose one of {', '.join(HOLDS)}")
        for name in ("load_N", "mass_scale", "time_scale", "settle_s", "t_end_s"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(float(value)):
                raise DonutsError(f"trial parameter {name} must be a finite number, got {value!r}")
        if self.mass_scale <= 0:
            raise DonutsError(f"trial parameter mass_scale must be > 0, got {self.mass_scale}")
        if self.time_scale is not None and self.time_scale <= 0:
            raise DonutsError(f"trial parameter time_scale must be > 0, got {self.time_scale}")
        lc = self.last_charges
        if lc is not None and (isinstance(lc, bool) or not isinstance(lc, int) or lc < 1):
            raise DonutsError(f"trial parameter last_charges must be an integer >= 1, got {lc!r}")
        if self.free_places is not None and not isinstance(self.free_places, str):
            raise DonutsError(f"trial parameter free_places must be letters N, S, O, got {self.free_places!r}")

    @classmethod
    def from_mapping(cls, params: TrialParams | Mapping[str, Any]) -> TrialParams:
        """From a parameter dict (a sweep's trial); unknown keys are refused by name."""
        if isinstance(params, TrialParams):
            return params
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(params) - names)
        if unknown:
            raise DonutsError(f"unknown trial parameter(s) {unknown}; known: {', '.join(sorted(names))}")
        return cls(**{k: v for k, v in params.items() if v is not None})

    def to_json(self) -> dict[str, Any]:
        """The JSON-able dict a sweep stores (None values dropped)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["overrides"] = dict(self.overrides)
        return {k: v for k, v in out.items() if v is not None}


def trial_params(primitive: str = "gear", **options: Any) -> dict[str, Any]:
    """A JSON-able parameter dict for :func:`run_trial` (:class:`TrialParams` fields, validated)."""
    return TrialParams(primitive=primitive, **options).to_json()


# ------------------------------------------------------------------------------------------------
# Parameters -> profile
# ------------------------------------------------------------------------------------------------


def trial_profile(
    params: TrialParams | Mapping[str, Any], rng: np.random.Generator | None
) -> tuple[Profile, dict[str, float]]:
    """The profile of one trial: base profile, --set overrides, mass scale, and (if ``rng``) the spread."""
    p = TrialParams.from_mapping(params)
    base = load_profile(p.profile)
    prof = base.with_overrides(p.overrides) if p.overrides else base
    scale = float(p.mass_scale)
    drawn: dict[str, float] = {}
    if rng is not None and p.spread:
        # clipped at +-3.5 SD about the profile's own value (a fixed [0.6, 1.6] N window used to
        # clip every profile stronger than 1.6 N down to 1.6 N)
        f0 = float(prof.sep.get("pull_at_contact_N", 1.11))
        fmax = float(np.clip(rng.normal(f0, FMAX_SD), f0 - 3.5 * FMAX_SD, f0 + 3.5 * FMAX_SD))
        ks = float(np.clip(rng.normal(NOMINAL_KS, KS_SD), 18.0, 38.0))
        ft = float(rng.uniform(0.8, 1.2))
        fm = float(rng.uniform(0.8, 1.2))
        ms = float(np.clip(rng.normal(1.0, 0.02), 0.9, 1.1))
        drawn = {
            "pull_at_contact_N": fmax,
            "k_s_N_per_m": ks,
            "table_friction_x": ft,
            "module_friction_x": fm,
            "mass_x": ms,
        }
        scale *= ms
        prof = prof.with_overrides(
            {
                "sep.pull_at_contact_N": fmax,
                "stiffness.hinge_Nm_per_rad": prof.stiffness.hinge_Nm_per_rad * ks / NOMINAL_KS,
                "friction.table": prof.friction.table * ft,
                "friction.module": prof.friction.module * fm,
            }
        )
    if scale != 1.0:
        m = prof.mass
        prof = prof.with_overrides(
            {
                "mass.module_without_battery_kg": m.module_without_battery_kg * scale,
                "mass.sep_kg": m.sep_kg * scale,
                "mass.battery_kg": m.battery_kg * scale,
            }
        )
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
    res = resources.files("donuts_mj.models").joinpath("profiles").joinpath(f"{profile}.schedule.json")
    return json.loads(res.read_text()) if res.is_file() else {}


def primitive_of(params: TrialParams | Mapping[str, Any]) -> Primitive:
    """The primitive of a trial; a tuned profile's saved schedule fills in variant and time_scale."""
    p = TrialParams.from_mapping(params)
    reading, variant, time_scale = p.reading, p.variant, p.time_scale
    sched = profile_schedule(str(p.profile))
    if sched.get("primitive", "gear") == p.primitive:  # the schedule saved with a tuned profile
        reading = reading if reading is not None else sched.get("reading")
        variant = variant if variant is not None else sched.get("variant")
        time_scale = time_scale if time_scale is not None else sched.get("time_scale")
    prim = build(p.primitive, reading, variant)
    if p.free_places is not None:
        prim = prim.with_free_places(p.free_places)
    if p.last_charges is not None:
        prim = prim.with_last_charges(int(p.last_charges))
    ts = 1.0 if time_scale is None else float(time_scale)
    if ts != 1.0 or p.ramp is not None or p.settle_s is not None:
        prim = prim.scaled(
            ts,
            settle_s=None if p.settle_s is None else float(p.settle_s),
            ramp=None if p.ramp is None else bool(p.ramp),
        )
    return prim


# ------------------------------------------------------------------------------------------------
# Scene
# ------------------------------------------------------------------------------------------------


@dataclass
class Scene:
    """One trial's scene: its simulation, the parameters it was built from, the mover's bodies."""

    sim: Simulation
    profile: Profile
    primitive: Primitive
    mover_bodies: np.ndarray
    mover_body_mass: np.ndarray
    hold: str
    #: the compiled scene (model, handles): another trial on the same model runs on it (scene_on)
    collective: CompiledCollective


def build_scene(hold: str, profile: Profile, prim: Primitive, start_deg: float = 0.0) -> Scene:
    """The primitive's scene: pivot at the origin, mover at 2R at ``start_deg``, the pivot held as
    ``hold`` says (module docstring), SEP levels and the schedule in one bank."""
    if hold not in HOLDS:
        raise DonutsError(f"unknown pivot hold {hold!r}; choose one of {', '.join(HOLDS)}")
    a = math.radians(start_deg)
    centres = [[0.0, 0.0], [2.0 * math.cos(a), 2.0 * math.sin(a)]]
    thetas = [0.0, a]
    if hold == "cluster":
        for deg in (120.0, 180.0, 240.0):
            centres.append([2.0 * math.cos(math.radians(deg)), 2.0 * math.sin(math.radians(deg))])
            thetas.append(0.0)
    layout = Layout.of(centres, thetas)
    spec = collective_spec(layout, profile)
    if hold in ("fixed", "back"):
        segs = range(N_CONNECTORS) if hold == "fixed" else range(3, 10)
        # a flexible zone's links (zone k lies between rigid zones k - 1 and k) go with its rigid zones
        prefix = "m00_flex_"
        zones = {b.name: int(b.name[len(prefix) :][:2]) for b in spec.bodies if b.name.startswith(prefix)}
        held = [name for name, k in zones.items() if k in segs and (k - 1) % N_CONNECTORS in segs]
        for name in ["m00_donut", *[f"m00_seg_{p:02d}" for p in segs], *held]:
            spec.add_equality(
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1=name,
                name2="world",
                solref=[0.002, 1.0],
                # MuJoCo's default weld impedance (0.9, 0.95) let the 1.1 N bond pull
                # the "fixed" pivot 2-3 mm; the contact solimp of the profile holds it
                # to 0.5 mm (docs/primitives.md, verification)
                solimp=[0.99, 0.999, 0.0005, 0.5, 2.0],
            )
    col = compile_collective(spec, layout, profile)
    return scene_on(col, hold, profile, prim)


def scene_on(col: CompiledCollective, hold: str, profile: Profile, prim: Primitive) -> Scene:
    """A fresh trial scene on the compiled scene ``col`` of :func:`build_scene` (its own ``MjData``,
    SEP bank and schedule): trials that share a model run on one compiled model."""
    model, handles, data = col.model, col.handles, col.make_data()
    n = handles.n_modules
    levels = np.zeros((n, N_CONNECTORS))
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
    return Scene(sim, profile, prim, bodies, model.body_mass[bodies].copy(), hold, col)


# ------------------------------------------------------------------------------------------------
# One trial
# ------------------------------------------------------------------------------------------------


def _relative(sim: Simulation) -> tuple[np.ndarray, float, float, float]:
    """(mover - pivot) centre vector (m), its polar angle, the mover's and the pivot's orientation (rad)."""
    sep = sep_positions_m(sim.data, sim.handles)  # every 10 ms: the sites gathered once
    c, th = sep.mean(axis=1), orientations_of(sep)
    v = c[MOVER_ID] - c[PIVOT_ID]
    return v, math.atan2(v[1], v[0]), float(th[MOVER_ID]), float(th[PIVOT_ID])


def _unwrap(prev: float, new: float) -> float:
    return prev + (new - prev + math.pi) % (2 * math.pi) - math.pi


def _magnet_on_mover(sim: Simulation) -> dict[str, float]:
    """Net magnet force on the mover split along the line of centres (``magnet_radial_N``, + pushes
    the mover away from the pivot) and across it (``magnet_tangential_N``, + CCW about the pivot),
    and the magnet torque on the mover about its own centre and about the contact point (N m)."""
    h, d = sim.handles, sim.data
    pos = sep_positions_m(d, h).reshape(-1, 2)
    normal = d.site_xmat[h.sep_site.reshape(-1)][:, [0, 3]]
    assert sim.sep_bank is not None  # a trial's scene always has its bank (scene_on)
    level = np.asarray(sim.sep_bank.levels).reshape(-1)
    owner = np.repeat(np.arange(h.n_modules), N_CONNECTORS)
    F, tau = sep_forces(pos, normal, level, owner, sim.sep_params)
    rows = slice(MOVER_ID * N_CONNECTORS, (MOVER_ID + 1) * N_CONNECTORS)
    c = pos.reshape(h.n_modules, N_CONNECTORS, 2).mean(axis=1)
    cm, cp = c[MOVER_ID], c[PIVOT_ID]
    contact = cp + (cm - cp) * 0.5
    f, t, p = F[rows], tau[rows], pos[rows]

    def about(o: np.ndarray) -> float:
        r = p - o
        return float(np.sum(r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]) + t.sum())

    u = (cm - cp) / max(np.linalg.norm(cm - cp), 1e-12)
    ftot = f.sum(axis=0)
    return {
        "magnet_radial_N": float(ftot @ u),
        "magnet_tangential_N": float(ftot[0] * -u[1] + ftot[1] * u[0]),
        "magnet_torque_Nm": about(cm),
        "magnet_torque_contact_Nm": about(contact),
    }


def pair_gap_readings(sim: Simulation, target: tuple[int, int]) -> dict[str, float]:
    """The gap of the (pivot SEP, mover SEP) pair ``target`` and the rings' deformation there: the
    trace's columns from ``target_pair_face_distance_mm`` to ``mover_target_zone_ccw_bend_deg``
    (:data:`TRACE_COLUMNS` says what each is)."""
    shape = ring_shape(sim.data, sim.handles, (PIVOT_ID, MOVER_ID))
    faces, rigid = shape.faces_m, shape.rigid_faces_m
    row = {
        "target_pair_face_distance_mm": 1e3 * float(np.linalg.norm(faces[1, target[1]] - faces[0, target[0]])),
        "target_pair_rigid_gap_mm": 1e3 * float(np.linalg.norm(rigid[1, target[1]] - rigid[0, target[0]])),
    }
    bends = zone_bends_rad(sim.data, sim.handles, (PIVOT_ID, MOVER_ID))
    for role, row_k in (("pivot", 0), ("mover", 1)):
        k = target[row_k]
        row[f"{role}_target_face_radial_mm"] = 1e3 * float(shape.radial_m[row_k, k])
        row[f"{role}_target_face_turn_deg"] = math.degrees(float(shape.turn_rad[row_k, k]))
        row[f"{role}_target_zone_cw_bend_deg"] = math.degrees(float(bends[row_k, k]))
        row[f"{role}_target_zone_ccw_bend_deg"] = math.degrees(float(bends[row_k, (k + 1) % N_CONNECTORS]))
    return row


def _trace_row(
    sim: Simulation, probe: ContactProbe, angles: tuple[float, float, float], dist_R: float, target: tuple[int, int]
) -> dict[str, float]:
    """One sample of a traced trial (the columns of ``donuts primitive --trace``); ``target``: the
    (pivot SEP, mover SEP) pair the move should end on (``Primitive.expected_contact``)."""
    orbit, turn, pivot_turn = angles
    contact = probe.read(sim.data, pair=(PIVOT_ID, MOVER_ID))
    normal, tangential, vertical = split_pair_force(sim.data, sim.handles, PIVOT_ID, MOVER_ID, contact.pair_force_N)
    row = {
        "t_s": sim.time,
        "orbit_deg": orbit,
        "turn_deg": turn,
        "pivot_turn_deg": pivot_turn,
        "dist_R": dist_R,
        "max_foot_lift_m": float(np.nanmax(contact.foot_lift_m[[PIVOT_ID, MOVER_ID]])),
        "contact_normal_N": normal,
        "contact_tangential_N": tangential,
        "contact_vertical_N": vertical,
        **_magnet_on_mover(sim),
        "mover_yaw_rate_rad_s": float(_mover_yaw_rate(sim)),
        **pair_gap_readings(sim, target),
    }
    assert sim.sep_bank is not None  # a trial's scene always has its bank (scene_on)
    levels = sim.sep_bank.levels
    for role, module in (("pivot", PIVOT_ID), ("mover", MOVER_ID)):
        for k in range(N_CONNECTORS):
            row[f"{role}_sep{k:02d}_level"] = float(levels[module, k])
    return row


@dataclass
class _Run:
    """The state of a trial's stepping loop (angles unwrapped, in rad; trace rows)."""

    v: np.ndarray  # (mover - pivot) centre vector, m
    phi0: float
    th0: float
    ps0: float
    phi: float
    th: float
    ps: float
    series: list[dict[str, float]] = field(default_factory=list)
    recent: list[tuple[float, float]] = field(default_factory=list)  # (orbit, turn) deg, last window
    max_gap_R: float = 0.0
    max_tilt_deg: float = 0.0  # the pivot's and mover's largest tilt off upright (0: a planar module)
    at_rest: bool = False

    def angles_deg(self) -> tuple[float, float, float]:
        """(orbit, turn, pivot turn) since the start, deg."""
        return (math.degrees(self.phi - self.phi0), math.degrees(self.th - self.th0), math.degrees(self.ps - self.ps0))


def _at_rest(recent: Sequence[tuple[float, float]], window: int) -> bool:
    """The orbit and turn have stayed within REST_ORBIT_DEG / REST_TURN_DEG over the last window."""
    if len(recent) < window:
        return False
    o = [a for a, _ in recent[-window:]]
    r = [b for _, b in recent[-window:]]
    return max(o) - min(o) < REST_ORBIT_DEG and max(r) - min(r) < REST_TURN_DEG


class _Load:
    """A compressive load on the mover toward the pivot centre, spread over its bodies by mass."""

    def __init__(self, scene: Scene, load_N: float) -> None:
        self.load_N = load_N
        self.bodies = scene.mover_bodies
        self.share = scene.mover_body_mass / scene.mover_body_mass.sum()
        self.applied = np.zeros((len(self.bodies), 3))

    def update(self, xfrc: np.ndarray, v: np.ndarray) -> None:
        if not self.load_N:
            return
        u = -v / max(np.linalg.norm(v), 1e-12)
        new = np.zeros_like(self.applied)
        new[:, :2] = self.load_N * self.share[:, None] * u[None, :]
        xfrc[self.bodies, :3] += new - self.applied
        self.applied = new


def _step_to_rest(scene: Scene, p: TrialParams, t_end: float, probe: ContactProbe | None) -> _Run:
    """Step the scene through the schedule, then until the mover rests (at most REST_MAX_S more):
    a mover still ringing about its end pose must not be classified by the phase of the ringing.
    Raises :class:`PhysicsInstability` if the simulation blows up."""
    sim = scene.sim
    R = scene.profile.geometry.radius_m
    chunk = max(1, int(round(SAMPLE_S / sim.model.opt.timestep)))
    v, phi0, th0, ps0 = _relative(sim)
    run = _Run(v, phi0, th0, ps0, phi0, th0, ps0)
    to_rest = p.to_rest and p.t_end_s is None
    t_hard = t_end + (REST_MAX_S if to_rest else 0.0)
    window = max(2, int(round(REST_WINDOW_S / SAMPLE_S)))
    load = _Load(scene, float(p.load_N))
    while sim.time < t_hard - 1e-9:
        if sim.time >= t_end - 1e-9 and (not to_rest or _at_rest(run.recent, window)):
            run.at_rest = to_rest
            break
        load.update(sim.data.xfrc_applied, run.v)
        if probe is None:
            sim.step(chunk)
        else:  # traced: the table is read after every step of the sample and averaged
            dist_R = float(np.linalg.norm(run.v) / R)
            row = _trace_row(sim, probe, run.angles_deg(), dist_R, scene.primitive.expected_contact)
            for _ in range(chunk):
                sim.step(1)
                probe.table.accumulate(sim.data)
            table = probe.table.take()
            for role, module in (("mover", MOVER_ID), ("pivot", PIVOT_ID)):
                row[f"{role}_table_normal_frac"] = float(table.normal_frac[module])
                row[f"{role}_steps_off_table"] = float(table.steps_off[module])
            run.series.append(row)
        run.v, p_new, t_new, s_new = _relative(sim)
        run.phi, run.th, run.ps = _unwrap(run.phi, p_new), _unwrap(run.th, t_new), _unwrap(run.ps, s_new)
        run.recent.append((math.degrees(run.phi), math.degrees(run.th)))
        del run.recent[:-window]
        run.max_gap_R = max(run.max_gap_R, float(np.linalg.norm(run.v)) / R - 2.0)
        run.max_tilt_deg = max(run.max_tilt_deg, _tilt_deg(sim))
    return run


def _tilt_deg(sim: Simulation) -> float:
    """The larger tilt (deg) of the pivot's and the mover's root off upright: the angle between
    its z axis and the world's (``numerics.module_dofs = "free"``; 0 for a planar module)."""
    roots = sim.handles.root_body[[PIVOT_ID, MOVER_ID]]
    cos = np.clip(sim.data.xmat[roots, 8], -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


@dataclass(frozen=True)
class TrialSetup:
    """What a trial's seed draws, before its scene is built: the trial's profile (spread drawn), the
    drawn values, its primitive and the mover's start angle. Trials with equal ``model_key`` have
    the same compiled model (:class:`SceneCache`)."""

    params: TrialParams
    profile: Profile
    drawn: dict[str, float]
    primitive: Primitive
    start_deg: float

    @property
    def model_key(self) -> tuple[Any, ...]:
        return (self.profile, self.params.hold, self.primitive, self.start_deg)


def trial_setup(params: TrialParams | Mapping[str, Any], seed: int = 0) -> TrialSetup:
    """The draws of trial ``seed`` (manufacturing spread, start angle; module docstring)."""
    p = TrialParams.from_mapping(params)
    rng = np.random.default_rng(seed)
    profile, drawn = trial_profile(p, rng)
    prim = primitive_of(p)
    start_deg = float(rng.normal(0.0, 0.5)) if p.spread else 0.0
    return TrialSetup(p, profile, drawn, prim, start_deg)


class SceneCache:
    """Compiled trial scenes by :attr:`TrialSetup.model_key`, shared by the trials of one Monte Carlo
    run (threads included): trials whose draws give the same model (no spread, or a spread that
    leaves the model as it is) compile it once and each run on its own ``MjData``. Holds the last
    ``maxsize`` models; a model compiled from equal inputs is the same model, so a trial gives the
    same result with or without the cache."""

    def __init__(self, maxsize: int = 8) -> None:
        import threading

        self.maxsize = int(maxsize)
        self._models: list[tuple[tuple[Any, ...], CompiledCollective]] = []  # (key, collective); keys compare by ==
        self._lock = threading.Lock()
        self.compiled = 0  # models compiled (for tests and benchmarks)
        self.reused = 0

    def scene(self, setup: TrialSetup) -> Scene:
        """A fresh scene of ``setup``: on its cached model, else compiled (and cached)."""
        key = setup.model_key
        with self._lock:  # compiled under the lock: two threads never compile the same model twice
            col = next((c for k, c in self._models if k == key), None)
            if col is None:
                scene = build_scene(setup.params.hold, setup.profile, setup.primitive, setup.start_deg)
                self.compiled += 1
                self._models.append((key, scene.collective))
                del self._models[: -self.maxsize]
                return scene
            self.reused += 1
        return scene_on(col, setup.params.hold, setup.profile, setup.primitive)


def run_trial(
    params: TrialParams | Mapping[str, Any], seed: int = 0, scenes: SceneCache | None = None
) -> dict[str, Any]:
    """One physical trial of a primitive; returns the outcome class and the measured end state.

    ``params``: a :class:`TrialParams` or its JSON dict (a sweep's trial). ``seed`` draws the
    manufacturing spread and the mover's start angle. ``scenes``: a :class:`SceneCache` shared
    with other trials (the compiled model reused where the draws give the same model; the result
    is the same). A simulation that blows up raises :class:`~donuts_mj.sim.PhysicsInstability`: it
    is an error of the trial, not an outcome.
    """
    setup = trial_setup(params, seed)
    p, prim = setup.params, setup.primitive
    scene = build_scene(p.hold, setup.profile, prim, setup.start_deg) if scenes is None else scenes.scene(setup)
    sim = scene.sim
    scale = table_load(setup.profile).normal_scale
    probe = ContactProbe(sim.model, sim.handles, normal_scale=scale) if p.trace else None
    pivot0 = sim.module_state().centres_m[PIVOT_ID].copy()
    t_end = min(prim.duration_s, math.inf if p.t_end_s is None else float(p.t_end_s))
    t0 = time.perf_counter()
    run = _step_to_rest(scene, p, t_end, probe)
    wall = time.perf_counter() - t0
    R = setup.profile.geometry.radius_m
    out = _end_state(prim, run, sim, pivot0, R)
    out.update(
        {
            "rest_extra_s": round(max(0.0, sim.time - t_end), 4),
            "sim_s": round(sim.time, 4),
            "sim_wall_s": round(wall, 3),
            **setup.drawn,
        }
    )
    if p.trace:
        out.update(_trace_fields(sim, run, R))
    return out


def _end_state(prim: Primitive, run: _Run, sim: Simulation, pivot0: np.ndarray, R: float) -> dict[str, Any]:
    """The outcome class and the measured end state of a finished trial (``R``: module radius, m)."""
    dist_R = float(np.linalg.norm(run.v) / R)
    # In the world frame, about the pivot's actual centre: the kinematic model keeps the pivot
    # where it is, so a pivot (or cluster) that turns under the mover does not count as travel
    # of the mover (recorded as pivot_turn_deg, with pivot_shift_mm).
    orbit, turn, pivot_turn = run.angles_deg()
    state = sim.module_state()
    touching = [(ki, kj) for (i, ki, j, kj) in state.touching if (i, j) == (PIVOT_ID, MOVER_ID)]
    return {
        "outcome": classify(prim, orbit, turn, dist_R, contacts=touching),
        "outcome_strict": classify(prim, orbit, turn, dist_R),
        "orbit_deg": round(orbit, 3),
        "turn_deg": round(turn, 3),
        "dist_R": round(dist_R, 4),
        "max_gap_R": round(run.max_gap_R, 4),
        "max_tilt_deg": round(run.max_tilt_deg, 4),
        "pivot_shift_mm": round(float(np.linalg.norm(state.centres_m[PIVOT_ID] - pivot0)) * 1e3, 3),
        "contacts": touching,
        "expected_contact": list(prim.expected_contact),
        "charges_mover": prim.charges()[MOVER],
        "charges_pivot": prim.charges()[PIVOT],
        "pivot_turn_deg": round(pivot_turn, 3),
        "at_rest": run.at_rest,
    }


def _trace_fields(sim: Simulation, run: _Run, R: float) -> dict[str, Any]:
    """A traced trial's series, start angles and the mover's inertia (about its centre and the contact)."""
    I_o, m = module_inertia_z(sim.model, sim.data, sim.handles, MOVER_ID)
    return {
        "trace": run.series,
        "start_orbit_deg": math.degrees(run.phi0),
        "start_theta_deg": math.degrees(run.th0),  # the trace's angles are relative to these
        "I_o_kgm2": I_o,
        "mass_kg": m,
        "I_contact_kgm2": I_o + m * R * R,
    }


#: The trace's columns of the pair the move should end on (:func:`pair_gap_readings`).
PAIR_GAP_COLUMNS = (
    # distance between the face points of the pair the move should end on (expected_contact):
    # the next pair's gap, 6.16 mm between undeformed rings at the start of a one-pitch move
    "target_pair_face_distance_mm",
    # the same pair's gap between undeformed rings at the modules' measured poses (each ring fitted
    # to its faces: centre their mean, orientation their circular mean; readback.ring_shape): the
    # measured gap less this is what the rings' deformation closes
    "target_pair_rigid_gap_mm",
    # each module's face of that pair against its fitted undeformed ring: displaced along the
    # undeformed normal (< 0: pulled in, the band flattened) and its normal turned (+ CCW); and the
    # bend of the flexible zones either side of it (cw: zone between SEPs k - 1 and k, ccw: between
    # k and k + 1; + bent inwards, - opened; readback.zone_bends_rad)
    "pivot_target_face_radial_mm",
    "pivot_target_face_turn_deg",
    "pivot_target_zone_cw_bend_deg",
    "pivot_target_zone_ccw_bend_deg",
    "mover_target_face_radial_mm",
    "mover_target_face_turn_deg",
    "mover_target_zone_cw_bend_deg",
    "mover_target_zone_ccw_bend_deg",
)

#: Columns of ``donuts primitive --trace`` before the SEP levels (units in the names; _frac = over
#: the module's weight; forces on the mover: + normal pushes it away from the pivot, + tangential
#: is counter-clockwise about the pivot).
TRACE_COLUMNS = (
    "t_s",
    "orbit_deg",
    "turn_deg",
    "pivot_turn_deg",
    "dist_R",
    # the table's normal force over the module's weight, averaged over every step of the sample
    # (the 10 ms after t_s), and the steps of the sample in which no foot of the module touched it
    "mover_table_normal_frac",
    "pivot_table_normal_frac",
    "mover_steps_off_table",
    "pivot_steps_off_table",
    "max_foot_lift_m",
    "contact_normal_N",
    "contact_tangential_N",
    "contact_vertical_N",
    "magnet_radial_N",
    "magnet_tangential_N",
    "magnet_torque_Nm",
    "magnet_torque_contact_Nm",
    "mover_yaw_rate_rad_s",
    *PAIR_GAP_COLUMNS,
)


def switched_seps(prim: Primitive) -> list[tuple[str, int]]:
    """(role, SEP) of every SEP the schedule pulses, pivot first, in SEP order."""
    keys = {(e.role, k) for e in prim.events for k in e.seps}
    return sorted(keys, key=lambda rk: (rk[0] != PIVOT, rk[1]))


def write_trace_csv(path: str | os.PathLike, traced: Mapping[str, Any], prim: Primitive) -> None:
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

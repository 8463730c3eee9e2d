"""Executing a kinematic plan physically: per-move loop, verification, retries, resync, re-plan.

A plan (``planners.plan``, schema ``donuts-plan/1``) is a list of kinematic moves (mover, pivot,
direction). :class:`Executor` runs them one by one in MuJoCo:

1. **Schedule** (:func:`move_pulses`): the gear-like primitive (``donuts_mj.primitives.schedules``, the
   variant/reading/time scale saved with the profile, ``donuts_mj.primitives.trial.primitive_of``) is written
   for a CCW move of a mover at +x of a pivot, in each module's own SEP numbering. For a plan move
   it is rotated onto the SEPs that actually face each other (from the modules' orientations and
   the contact angle), mirrored for a CW move, and its polarity flipped if the existing bond is
   S-N instead of N-S. Before it, the mover's other bonds are released (its on SEPs and its other
   neighbours' facing SEPs switched off, one charge per module) and the pivot bond is made N-S if
   it is not (five charges per side). Every pulse goes into one :class:`~donuts_mj.magnets.law.SEPBank`.
2. **Physics** (:mod:`donuts_mj.execution.neighbourhood`): a local scene, the mover dynamic and the rest of
   its surroundings static (``hops`` sets how many contacts around the mover are dynamic;
   ``hops=None`` simulates the whole collective). The scene is built from the kinematic (lattice)
   state, so every move starts from a seated collective.
3. **Verification**: after the schedule and a settle (stopped early once the mover rests), the
   mover's centre, orientation and touching connectors are compared with the kinematic
   expectation (``Collective.projected_center``; the orientation change the primitive's reading
   gives; the kinematic connection table after the move). The outcome class is
   ``donuts_mj.primitives.trial.classify`` (its tolerances). A move is **achieved** when the plan's connector
   state is reached: the mover still bonded to the pivot (centres within 2.25 R, ``trial.DETACH_R``),
   touching it with the SEP pair the move brings together and no longer with the start pair, and
   resting nearer the planned site than any other (orbit within half a pitch, 15 deg,
   ``trial.ARRIVAL_TOL_DEG``, of the planned 30 deg). Bonded flexible rings rest a few degrees
   short of the rigid-disc site, so a centre window alone misjudges moves (docs/primitives.md
   section 2). The planners' state is the module centres only, so an achieved move with an
   orientation off by more than the class tolerance (class ``slid``) still leaves the collective
   in the planned kinematic state; its orientation is measured and used for the next move's SEP
   choice.
4. **Failure**: the mover's physical centre is snapped to the nearest valid kinematic position
   (:func:`snap_module`: a lattice point 2R from a module at a multiple of 30 deg, not overlapping,
   keeping the collective connected) and its orientation to the nearest 30 deg. If that is the
   start position (the mover did not get away) the same move is retried, up to ``max_retries``
   times. Otherwise, or when the retries are spent, the kinematic state is re-synchronised to the
   snapped one and, unless it equals the plan's expected state, the same planner (name and
   parameters from the plan) re-plans from there towards the same goal (closed loop), at most
   ``max_replans`` times.

Every move leaves one record (planned and achieved pose, class, retries, charges and energy per
module); :meth:`Executor.document` is the ``execution.json`` object (schema in docs/executor.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from donuts_mj.model.params import N_SEGMENTS, Profile
from donuts_mj.primitives.schedules import MOVER, PIVOT, Primitive, PULSE_S, CAPACITANCE_F, BANK_VOLTAGE_V
from donuts_mj.magnets.law import NORTH, OFF, SOUTH
from donuts_mj.sim import PhysicsInstability
from donuts_core.errors import DonutsError
from planners.geometry import COLLISION_DIST, R as R_PLAN
from planners.plan import CONVERGENCE_RADIUS
from planners.scenarios import Scenario
from planners.world import CCW, CW, Collective, Move

SCHEMA = "donuts-execution/1"
STEP = 2.0 * math.pi / N_SEGMENTS
SAMPLE_S = 0.01  # s, how often the mover is measured during a move
ENERGY_PER_CHARGE_J = 0.5 * CAPACITANCE_F * BANK_VOLTAGE_V**2


# ------------------------------------------------------------------------------------------------
# Move -> pulses
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Pulse:
    """``count`` pulses of ``kind`` into ``seps`` of collective module ``module`` from ``t_s``."""

    t_s: float
    module: int
    seps: tuple[int, ...]
    kind: int
    count: int
    purpose: str = "move"  # "release", "bond" or "move"

    def to_json(self) -> dict:
        return {"t_s": round(self.t_s, 6), "module": self.module, "seps": list(self.seps),
                "kind": {NORTH: "N", SOUTH: "S", OFF: "O"}[self.kind], "count": self.count,
                "purpose": self.purpose}


def facing_sep(theta_rad: float, angle_rad: float) -> int:
    """The SEP of a module with orientation ``theta_rad`` whose face points closest to ``angle_rad``."""
    return int(round((angle_rad - theta_rad) / STEP)) % N_SEGMENTS


def move_pulses(prim: Primitive, move: Move, centres_R: np.ndarray, thetas_rad: np.ndarray,
                levels: np.ndarray, neighbours: Sequence[int], *, lead_s: float = 0.1,
                gap_s: float = 0.05) -> tuple[list[Pulse], dict[str, Any]]:
    """The concrete pulses of the gear-like primitive for a kinematic ``move``.

    Args:
        prim: the primitive, written for a CCW move, pivot SEP 0 touching mover SEP 6.
        move: mover, pivot, direction (CW = +1, CCW = -1).
        centres_R, thetas_rad: the collective's kinematic centres (R) and module orientations.
        levels: (N, 12) current SEP levels (each module's own numbering).
        neighbours: the mover's other touching modules (their bonds are released first).
        lead_s: earliest start of the primitive's own pulses (s; its built-in 0.2 s x time_scale
            settling lead is replaced by this: the scene starts seated).
    Returns:
        (pulses, info): the pulses in time order and the mapping used (facing SEPs, mirror sign,
        polarity, expected orbit and turn in degrees, schedule end).
    """
    m, p = move.module, move.pivot
    sgn = +1 if move.direction == CCW else -1  # +1: the primitive as written; -1: mirrored
    v = centres_R[m] - centres_R[p]
    a0 = math.atan2(v[1], v[0])
    kp = facing_sep(thetas_rad[p], a0)
    km = facing_sep(thetas_rad[m], a0 + math.pi)

    def map_sep(role: str, s: int) -> int:
        return (kp + sgn * s) % N_SEGMENTS if role == PIVOT else (km + sgn * (s - 6)) % N_SEGMENTS

    lp, lm = float(levels[p, kp]), float(levels[m, km])
    polarity = 1 if lp > 0.1 else -1 if lp < -0.1 else (-1 if lm > 0.1 else 1)
    out: list[Pulse] = []
    busy: dict[int, float] = {}

    def add(t: float, module: int, seps: tuple[int, ...], kind: int, count: int, purpose: str) -> None:
        start = max(t, busy.get(module, 0.0))
        out.append(Pulse(start, module, seps, kind, count, purpose))
        busy[module] = start + count * PULSE_S

    # release: the mover's other on SEPs, and the on SEPs of other neighbours that face the mover
    mine = tuple(int(s) for s in np.flatnonzero(np.abs(levels[m]) > 1e-6) if s != km)
    if mine:
        add(0.0, m, mine, OFF, 1, "release")
    for q in neighbours:
        if q == p:
            continue
        w = centres_R[m] - centres_R[q]
        kq = facing_sep(thetas_rad[q], math.atan2(w[1], w[0]))
        if abs(levels[q, kq]) > 1e-6:
            add(0.0, q, (kq,), OFF, 1, "release")
    # bond: the primitive starts from pivot N / mover S (times the polarity)
    init = prim.initial_levels()
    for role, module in ((PIVOT, p), (MOVER, m)):
        for s, lv in enumerate(init[role]):
            if lv == 0.0:
                continue
            k = map_sep(role, s)
            want = polarity * lv
            if abs(levels[module, k] - want) > 0.1:
                add(0.0, module, (k,), NORTH if want > 0 else SOUTH, 5, "bond")
    t_prep = max(busy.values(), default=0.0)
    t0 = max(lead_s, t_prep + (gap_s if out else 0.0))
    first = min((e.time_s for e in prim.events), default=0.0)
    for e in sorted(prim.events, key=lambda e: e.time_s):
        module = p if e.role == PIVOT else m
        seps = tuple(map_sep(e.role, s) for s in e.seps)
        kind = e.kind if e.kind == OFF else (NORTH if polarity * e.kind > 0 else SOUTH)
        add(t0 + e.time_s - first, module, seps, kind, e.count, "move")
    end = max(busy.values(), default=0.0)
    info = {"pivot_sep": kp, "mover_sep": km, "mirror": sgn, "polarity": polarity,
            "expected_orbit_deg": sgn * prim.expected_orbit_deg, "expected_turn_deg": sgn * prim.expected_turn_deg,
            "schedule_end_s": end, "contact_angle_rad": a0}
    return sorted(out, key=lambda q: q.t_s), info


def initial_bond_levels(col: Collective, thetas_rad: np.ndarray) -> np.ndarray:
    """(N, 12) levels with every touching pair bonded: lower id north, higher id south."""
    lv = np.zeros((col.n, N_SEGMENTS))
    for i, j in col.edges():
        v = col.centers[j] - col.centers[i]
        a = math.atan2(v[1], v[0])
        lv[i, facing_sep(thetas_rad[i], a)] = 1.0
        lv[j, facing_sep(thetas_rad[j], a + math.pi)] = -1.0
    return lv


# ------------------------------------------------------------------------------------------------
# Snapping a physical pose back onto the kinematic lattice
# ------------------------------------------------------------------------------------------------

def snap_module(col: Collective, module: int, position_R: np.ndarray) -> np.ndarray:
    """The valid kinematic position of ``module`` nearest to its measured ``position_R``.

    Candidates: 2R from any other module at a multiple of 30 deg (where a module's connector
    touches another's in the kinematic model), at least ``COLLISION_DIST`` from every other
    module, outside every obstacle, and such that the collective stays connected. The module's
    current kinematic position is always a candidate (it was valid), so there is always an answer.
    """
    others = np.delete(np.arange(col.n), module)
    oc = col.centers[others]
    pos = np.asarray(position_R, dtype=float)
    cands = [col.centers[module].copy()]
    near = others[np.linalg.norm(oc - pos, axis=1) < 6.0 * R_PLAN]
    angles = np.arange(N_SEGMENTS) * STEP
    ring = 2.0 * R_PLAN * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for j in near:
        cands.extend(col.centers[j] + ring)
    cands_arr = np.array(cands)
    order = np.argsort(np.linalg.norm(cands_arr - pos, axis=1), kind="stable")
    for idx in order:
        c = cands_arr[idx]
        if idx != 0:
            if np.min(np.linalg.norm(oc - c, axis=1)) < COLLISION_DIST:
                continue
            if _in_obstacle(col, c):
                continue
            trial = col.copy()
            trial.centers = col.centers.copy()
            trial.centers[module] = c
            if not Collective(trial.centers, col.obstacles).is_connected():
                continue
        return c.copy()
    return col.centers[module].copy()  # pragma: no cover - index 0 always qualifies


def _in_obstacle(col: Collective, c: np.ndarray) -> bool:
    if not len(col.obstacles):
        return False
    return col.obstacles.overlapping_disc(np.asarray(c, dtype=float), R_PLAN) is not None


def snap_angle(theta_rad: float) -> float:
    """Nearest multiple of 30 deg, wrapped to (-pi, pi]."""
    t = round(theta_rad / STEP) * STEP
    return math.atan2(math.sin(t), math.cos(t))


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------------------------------------
# The executor
# ------------------------------------------------------------------------------------------------

@dataclass
class ExecutorSettings:
    """How moves are run and how failures are handled (all recorded in execution.json)."""

    hops: int | None = 2  # dynamic neighbourhood: contacts around the mover (neighbourhood.DEFAULT_HOPS); None = full
    static_reach_R: float = 6.0
    max_retries: int = 2  # retries of the same move when the mover stays at its start
    max_replans: int = 20
    max_moves: int | None = None  # cap on move records (default: 3 x planned + 50)
    lead_s: float = 0.1  # s before the primitive's first pulse (after release/bond pulses)
    settle_min_s: float = 0.15  # s after the last pulse before the early stop may end the move
    rest_speed_m_per_s: float = 0.002  # mover centre speed below which it counts as resting
    rest_spin_rad_per_s: float = 0.05
    early_stop: bool = True
    bond_new_contacts: bool = True  # bond the mover's new contacts (N-S) after an achieved move
    # open loop: after a failed move (retries spent) put the mover where the plan says and go on with
    # the plan, instead of re-synchronising from the physical state and re-planning; every move of
    # the plan is then attempted once from its planned start (per-move physics along a whole plan)
    open_loop: bool = False
    # closed loop: a move that failed (retries spent) is refused to the re-planner in the state it
    # failed from (Collective.forbidden), as a controller remembers what it tried; False: re-plan
    # blind, which with a deterministic planner repeats the same failing move
    avoid_failed: bool = True

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class MoveResult:
    outcome: str
    achieved: bool
    centre_R: np.ndarray
    theta_rad: float
    orbit_deg: float
    turn_deg: float
    dist_R: float
    touching: list[int]
    moved: dict[int, np.ndarray]  # global id -> measured centre (R) of every dynamic module
    thetas: dict[int, float]
    sim_s: float
    wall_s: float
    compile_s: float
    error: str = ""
    interrupted: bool = False
    max_lift_mm: float = 0.0  # highest rise of the mover's root above its seated height


class Interrupted(Exception):
    """Raised inside a move when the stop flag is set (the executor records it and returns)."""


class Executor:
    """Runs a plan physically; see the module docstring for the policy.

    Args:
        scenario: the plan's scenario (start centres, goal, obstacles).
        moves: the plan's moves.
        plan: the plan object (``planner``, ``params``, ``seed`` for re-planning; ``centers``).
        profile: the physical profile; ``primitive``: the gear-like primitive to execute.
        settings: :class:`ExecutorSettings`.
        recording: an object with ``log_scene/log_sim/log_event/log_frame`` or None.
        on_record: called with (executor, record) after every move record (write execution.json).
        should_stop: polled during physics; True ends the run ("interrupted").
    """

    def __init__(self, scenario: Scenario, moves: Sequence[Move], plan: Mapping[str, Any], profile: Profile,
                 primitive: Primitive, settings: ExecutorSettings | None = None, *, seed: int = 0,
                 recording: Any = None, on_record: Callable[["Executor", dict], None] | None = None,
                 should_stop: Callable[[], bool] | None = None, meta: Mapping[str, Any] | None = None) -> None:
        self.scenario = scenario
        self.plan_moves = list(moves)
        self.plan = dict(plan)
        self.profile = profile
        self.prim = primitive
        self.settings = settings or ExecutorSettings()
        self.seed = int(seed)
        self.recording = recording
        self.on_record = on_record
        self.should_stop = should_stop or (lambda: False)
        self.meta = dict(meta or {})
        self.col = scenario.collective()
        n = self.col.n
        self.thetas = np.zeros(n)
        self.levels = initial_bond_levels(self.col, self.thetas)
        self.setup_charges = int(np.count_nonzero(self.levels)) * 5
        self.phys_centres = self.col.centers.copy()
        self.charges = np.zeros(n, dtype=np.int64)
        self.records: list[dict] = []
        self.replans: list[dict] = []
        self.failed: dict[bytes, set[Move]] = {}  # state_key -> moves that failed from that state
        self.status = "pending"
        self.error = ""
        self.wall_start = time.perf_counter()
        self.wall_s = 0.0
        self.sim_s = 0.0
        self.radius = float(self.plan.get("params", {}).get("convergence_radius", CONVERGENCE_RADIUS))
        self.sample_every = 1

    # -- one physical attempt --------------------------------------------------------------------
    def _attempt(self, move: Move, log_index: int, scene: Any = None,
                 ref: tuple[float, float, float, float] | None = None):
        """One physical try of ``move``: a new local scene, or (a retry) the previous one, continued.

        Returns (result, pulses, info, charges per module, scene, reference angles).
        """
        from donuts_mj.model.collective import sep_positions_m, touching_connectors
        from donuts_mj.execution.neighbourhood import build_local_scene, choose_modules
        from donuts_mj.primitives.trial import ARRIVAL_TOL_DEG, DETACH_R, START_CONTACT, classify

        s = self.settings
        col = self.col
        m, p = move.module, move.pivot
        adjacency = [col.neighbours(i) for i in range(col.n)]
        pulses, info = move_pulses(self.prim, move, col.centers, self.thetas, self.levels, adjacency[m],
                                   lead_s=s.lead_s)
        if scene is None:
            dyn, static = choose_modules(col.centers, adjacency, m, p, s.hops, s.static_reach_R)
            scene = build_local_scene(col.centers, self.thetas, self.levels, self.profile, dyn, static,
                                      self.scenario.obstacles, ramp=self.prim.ramp)
            scene.sim.data.time = self.sim_s  # one continuous simulated timeline over the execution
            scene.bank.advance(self.sim_s)
            compile_s = scene.compile_s
        else:
            compile_s = 0.0
        sim, bank = scene.sim, scene.bank
        sim.module_ids = list(scene.global_ids)  # for the recording: scene module -> collective id
        local = scene.local_of
        t_off = float(sim.time)
        charges0 = bank.charges_per_module
        for q in pulses:
            bank.schedule(t_off + q.t_s, local[q.module], q.seps, q.kind, q.count)
        h = sim.handles
        Rm = self.profile.geometry.radius_m
        lm, lp = local[m], local[p]
        chunk = max(1, int(round(SAMPLE_S / sim.model.opt.timestep)))
        t_sched = t_off + info["schedule_end_s"]
        t_max = t_sched + self.prim.settle_s
        t_min = t_sched + s.settle_min_s

        def measure() -> tuple[np.ndarray, float]:
            sep = sep_positions_m(sim.data, h)
            c = sep.mean(axis=1)
            rel = sep[lm] - c[lm]
            ang = np.arctan2(rel[:, 1], rel[:, 0]) - STEP * np.arange(N_SEGMENTS)
            return c, math.atan2(np.sin(ang).mean(), np.cos(ang).mean())

        c, th = measure()
        v = c[lm] - c[lp]
        phi = math.atan2(v[1], v[0])
        th_u = th
        if ref is None:
            phi0, th0 = phi, th_u
        else:  # a retry: angles measured from the first try's start, unwrapped from its end
            phi0, th0, phi_end, th_end = ref
            phi = phi_end + (phi - phi_end + math.pi) % (2 * math.pi) - math.pi
            th_u = th_end + (th_u - th_end + math.pi) % (2 * math.pi) - math.pi
        prev_c, prev_th = c[lm].copy(), th_u
        try:  # the mover's rise off the table (diagnostic: out-of-plane motion)
            qz = int(sim.model.joint(f"m{lm:02d}_root_z").qposadr[0])
        except KeyError:
            qz = -1
        lift = 0.0
        err = ""
        interrupted = False
        t_wall = time.perf_counter()
        k = 0
        rec = self.recording
        try:
            while sim.time < t_max - 1e-9:
                if self.should_stop():
                    interrupted = True
                    break
                sim.step(chunk)
                k += 1
                c, th_new = measure()
                if qz >= 0:
                    lift = max(lift, float(sim.data.qpos[qz]))
                v = c[lm] - c[lp]
                phi = phi + (math.atan2(v[1], v[0]) - phi + math.pi) % (2 * math.pi) - math.pi
                th_u = th_u + (th_new - th_u + math.pi) % (2 * math.pi) - math.pi
                if rec is not None and k % 5 == 0:
                    rec.log_sim(sim, move_index=log_index, goal_R=self.scenario.goal)
                    if hasattr(rec, "log_frame"):
                        rec.log_frame(sim)
                if s.early_stop and sim.time >= t_min:
                    speed = float(np.linalg.norm(c[lm] - prev_c)) / (chunk * sim.model.opt.timestep)
                    spin = abs(th_u - prev_th) / (chunk * sim.model.opt.timestep)
                    if speed < s.rest_speed_m_per_s and spin < s.rest_spin_rad_per_s:
                        break
                prev_c, prev_th = c[lm].copy(), th_u
        except PhysicsInstability as exc:
            err = str(exc)
        wall = time.perf_counter() - t_wall
        sgn = info["mirror"]
        orbit = math.degrees(phi - phi0)
        turn = math.degrees(th_u - th0)
        dist_R = float(np.linalg.norm(v)) / Rm
        # the mover-pivot touching pairs in the primitive's frame (pivot SEP s = kp + sgn s, mover
        # SEP s = km + sgn (s - 6)), so that trial.classify's connector test applies unchanged
        kp, km = info["pivot_sep"], info["mover_sep"]
        pairs = set()
        for (i, k, j, l) in touching_connectors(sim.data, h):
            if {i, j} == {lp, lm}:
                kpv, kmv = (k, l) if i == lp else (l, k)
                pairs.add(((sgn * (kpv - kp)) % N_SEGMENTS, (6 + sgn * (kmv - km)) % N_SEGMENTS))
        outcome = classify(self.prim, sgn * orbit, sgn * turn, dist_R, bool(err), contacts=sorted(pairs))
        if interrupted:
            outcome = "interrupted"
        # achieved: the plan's connector state (the success test without the orientation part)
        achieved = (not err and not interrupted and dist_R <= DETACH_R
                    and abs(sgn * orbit - self.prim.expected_orbit_deg) <= ARRIVAL_TOL_DEG
                    and tuple(self.prim.expected_contact) in pairs and START_CONTACT not in pairs)
        # positions in the collective frame: the scene is built in world coordinates (R units)
        centres_R = c / Rm
        moved = {g: centres_R[local[g]].copy() for g in scene.dynamic}
        thetas = {}
        from donuts_mj.model.collective import module_orientations_rad

        th_all = module_orientations_rad(sim.data, h)
        for g in scene.dynamic:
            thetas[g] = float(th_all[local[g]])
        touch = sorted({scene.global_ids[j if i == lm else i] for (i, _, j, _) in touching_connectors(sim.data, h)
                        if lm in (i, j)})
        # magnet state and charges back into the collective's
        lv = bank.levels
        for li, g in enumerate(scene.global_ids):
            self.levels[g] = lv[li]
        dq = np.zeros(col.n, dtype=np.int64)
        ch = bank.charges_per_module - charges0
        for li, g in enumerate(scene.global_ids):
            dq[g] += int(ch[li])
        dt_sim = float(sim.time) - t_off
        self.sim_s += dt_sim
        res = MoveResult(outcome, bool(achieved), centres_R[lm].copy(), float(th_all[lm]), orbit, turn, dist_R,
                         touch, moved, thetas, dt_sim, wall, compile_s, err, interrupted, lift * 1000.0)
        return res, pulses, info, dq, scene, (phi0, th0, phi, th_u)

    # -- the loop --------------------------------------------------------------------------------
    def run(self, progress: Callable[[int, int, dict], None] | None = None) -> dict:
        """Execute the plan; returns :meth:`document`. Never raises for a physical failure."""
        s = self.settings
        queue = list(self.plan_moves)
        planned_total = len(queue)
        cap = s.max_moves if s.max_moves is not None else 3 * planned_total + 50
        version = 0
        pos_in_plan = 0
        self.status = "running"
        if self.recording is not None:
            try:
                self.recording.log_scene(self.scenario, planned_centers=self.plan.get("centers"))
            except Exception as exc:  # a recording problem must not stop the execution
                self.error = f"recording: {exc}"
        try:
            while queue:
                if len(self.records) >= cap:
                    self.status = "gave_up"
                    self.error = f"move cap {cap} reached"
                    break
                if self.should_stop():
                    self.status = "interrupted"
                    break
                move = queue.pop(0)
                reason = self.col.block_reason(move)
                if reason is not None:  # cannot happen for a validated plan unless resync changed things
                    if not self._replan(queue, f"move {move.to_json()} illegal: {reason}"):
                        break
                    queue = self._queue
                    version += 1
                    pos_in_plan = 0
                    continue
                state_before = self.col.state_key()
                record = self._execute_one(move, version, pos_in_plan)
                pos_in_plan += 1
                self._emit(record)
                if progress is not None:
                    progress(len(self.records), len(self.records) + len(queue), record)
                if record["outcome"] == "interrupted":
                    self.status = "interrupted"
                    break
                if record["achieved"] or record.get("resync", {}) and record["resync"].get("matches_plan"):
                    continue
                if s.open_loop:
                    continue
                if s.avoid_failed and not record.get("error"):
                    self.failed.setdefault(state_before, set()).add(move)
                if self._replan(queue, "move failed"):
                    queue = self._queue
                    version += 1
                    pos_in_plan = 0
                    record["replanned"] = True
                    self._emit(None)
                else:
                    break
            else:
                self.status = "complete"
        except Exception as exc:
            self.status = "error"
            self.error = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            self.wall_s = time.perf_counter() - self.wall_start
            self._emit(None)
        return self.document()

    def _execute_one(self, move: Move, version: int, pos_in_plan: int) -> dict:
        s = self.settings
        col = self.col
        m = move.module
        planned_centre = col.projected_center(move)
        after = col.after(move, check=False)
        planned_nb = sorted(after.neighbours(m))
        start_centre = col.centers[m].copy()
        theta_before = float(self.thetas[m])
        attempts = []
        charges = np.zeros(col.n, dtype=np.int64)
        retries = 0
        wall = 0.0
        sim_s = 0.0
        rec_index = len(self.records)
        if self.recording is not None:
            self._log_event(f"move {rec_index}: module {m} about {move.pivot} {'cw' if move.direction == CW else 'ccw'}")
        scene = ref = None
        while True:
            res, pulses, info, dq, scene, ref = self._attempt(move, rec_index, scene, ref)
            charges += dq
            wall += res.wall_s + res.compile_s
            sim_s += res.sim_s
            attempts.append({"outcome": res.outcome, "orbit_deg": round(res.orbit_deg, 3),
                             "turn_deg": round(res.turn_deg, 3), "dist_R": round(res.dist_R, 4),
                             "centre_error_R": round(float(np.linalg.norm(res.centre_R - planned_centre)), 4),
                             "sim_s": round(res.sim_s, 3), "wall_s": round(res.wall_s + res.compile_s, 3),
                             "charges": int(dq.sum()), "max_lift_mm": round(res.max_lift_mm, 4),
                             "error": res.error})
            for g, c in res.moved.items():
                self.phys_centres[g] = c
            if res.achieved or res.interrupted:
                break
            at_start = self._at_start(res)
            if at_start and retries < s.max_retries and not self.should_stop() and not res.error:
                # retry from the current physical state: same scene, continued; the schedule is
                # re-mapped onto the SEPs that now face the pivot (measured orientation)
                retries += 1
                self.thetas[m] = res.theta_rad
                self._log_event(f"move {rec_index}: {res.outcome}, retry {retries}", "WARN")
                continue
            break
        self.charges += charges
        expected_theta = theta_before + math.radians(info["expected_turn_deg"])
        record: dict[str, Any] = {
            "index": rec_index, "plan_version": version, "plan_index": pos_in_plan,
            "move": move.to_json(),
            "planned_pose": {"centre_R": _r(planned_centre), "theta_deg": round(math.degrees(expected_theta), 3),
                        "connections": planned_nb},
            "achieved_pose": {"centre_R": _r(res.centre_R), "theta_deg": round(math.degrees(res.theta_rad), 3),
                         "connections": res.touching, "orbit_deg": round(res.orbit_deg, 3),
                         "turn_deg": round(res.turn_deg, 3), "dist_R": round(res.dist_R, 4)},
            "centre_error_R": round(float(np.linalg.norm(res.centre_R - planned_centre)), 4),
            "orientation_error_deg": round(_wrap_deg(math.degrees(res.theta_rad - expected_theta)), 3),
            "connections_match": res.touching == planned_nb,
            "outcome": res.outcome, "achieved": res.achieved, "retries": retries, "attempts": attempts,
            "resync": None, "replanned": False,
            "schedule": {"pivot_sep": info["pivot_sep"], "mover_sep": info["mover_sep"],
                         "mirror": info["mirror"], "polarity": info["polarity"],
                         "pulses": [q.to_json() for q in pulses]},
            "charges": {str(i): int(c) for i, c in enumerate(charges) if c},
            "energy_J": {str(i): round(float(c) * ENERGY_PER_CHARGE_J, 4) for i, c in enumerate(charges) if c},
            "sim_s": round(sim_s, 3), "wall_s": round(wall, 3),
        }
        if res.error:
            record["error"] = res.error
        if res.interrupted:
            return record
        if res.achieved:
            col.apply(move, check=False)
            self.thetas[m] = snap_angle(res.theta_rad)
            if s.bond_new_contacts:
                self._bond_contacts(m, move.pivot, record)
        else:
            # the mover within the class tolerance of its start stays at its start; otherwise the
            # nearest valid lattice position
            snapped = start_centre.copy() if self._at_start(res) else snap_module(col, m, res.centre_R)
            where = ("target" if np.linalg.norm(snapped - planned_centre) < 1e-6 else
                     "start" if np.linalg.norm(snapped - start_centre) < 1e-6 else "other")
            forced = s.open_loop and where != "target"  # open loop: the plan's state, whatever the physics did
            if where == "target" or forced:
                col.apply(move, check=False)
            elif where == "other":
                self._set_centre(m, snapped)
            self.thetas[m] = snap_angle(res.theta_rad)
            record["resync"] = {"snapped_to": where, "centre_R": _r(snapped),
                                "snap_distance_R": round(float(np.linalg.norm(snapped - res.centre_R)), 4),
                                "theta_deg": round(math.degrees(self.thetas[m]), 3),
                                "matches_plan": where == "target"}
            if forced:
                record["resync"]["open_loop_forced"] = True
            self._log_event(f"move {rec_index}: {res.outcome} after {retries} retries; snapped to {where}", "WARN")
        return record

    @staticmethod
    def _at_start(res: MoveResult) -> bool:
        from donuts_mj.primitives.trial import DETACH_R, ORBIT_TOL_DEG

        return bool(not res.error and res.dist_R <= DETACH_R and abs(res.orbit_deg) <= ORBIT_TOL_DEG)

    def _set_centre(self, m: int, c: np.ndarray) -> None:
        centres = self.col.centers.copy()
        centres[m] = c
        self.col = Collective(centres, self.col.obstacles)

    def _bond_contacts(self, m: int, pivot: int, record: dict) -> None:
        """Bond the mover's new kinematic contacts N-S (bookkeeping: 5 charges per SEP set)."""
        extra = np.zeros(self.col.n, dtype=np.int64)
        for q in self.col.neighbours(m):
            if q == pivot:
                continue
            v = self.col.centers[q] - self.col.centers[m]
            a = math.atan2(v[1], v[0])
            km, kq = facing_sep(self.thetas[m], a), facing_sep(self.thetas[q], a + math.pi)
            lo, hi = (m, q) if m < q else (q, m)
            for mod, k, want in ((lo, km if lo == m else kq, 1.0), (hi, kq if hi == q else km, -1.0)):
                if abs(self.levels[mod, k] - want) > 0.1:
                    self.levels[mod, k] = want * 0.98
                    extra[mod] += 5
        if extra.any():
            self.charges += extra
            for i in np.flatnonzero(extra):
                key = str(int(i))
                record["charges"][key] = record["charges"].get(key, 0) + int(extra[i])
                record["energy_J"][key] = round(record["charges"][key] * ENERGY_PER_CHARGE_J, 4)
            record["bond_charges"] = int(extra.sum())

    def _replan(self, queue: list[Move], why: str) -> bool:
        from planners.registry import get_planner

        s = self.settings
        if len(self.replans) >= s.max_replans:
            self.status = "gave_up"
            self.error = f"re-plan limit {s.max_replans} reached ({why})"
            return False
        name = self.plan.get("planner")
        params = dict(self.plan.get("params") or {})
        sc = Scenario(self.col.centers.copy(), self.scenario.goal, self.scenario.obstacles,
                      f"{self.scenario.name}-replan{len(self.replans) + 1}",
                      forbidden={k: frozenset(v) for k, v in self.failed.items()})
        refused = sorted(self.failed.get(self.col.state_key(), ()))  # refused in the state re-planned from
        seed = int(self.plan.get("seed", 0)) + 1000 * (len(self.replans) + 1) + self.seed
        t0 = time.perf_counter()
        try:
            result = get_planner(name)(sc, seed=seed, **params)
        except Exception as exc:  # a planner failing on the snapped state: stop, honestly
            self.status = "gave_up"
            self.error = f"re-plan with {name} failed: {type(exc).__name__}: {exc}"
            return False
        self.replans.append({"after_record": len(self.records) - 1, "why": why, "planner": name, "seed": seed,
                             "moves": len(result.moves), "converged": bool(result.converged),
                             "gave_up": result.gave_up, "wall_s": round(time.perf_counter() - t0, 3),
                             "refused_here": [mv.to_json() for mv in refused],
                             "failed_states": len(self.failed)})
        self._log_event(f"re-plan {len(self.replans)} with {name}: {len(result.moves)} moves")
        self._queue = list(result.moves)
        if not self._queue:
            self.status = "complete" if result.converged else "gave_up"
            if not result.converged:
                if refused and set(self.col.legal_moves()) <= set(refused):  # self.col forbids nothing
                    self.error = (f"every legal move from this state failed physically ({len(refused)} tried); "
                                  f"re-plan found no moves")
                else:
                    self.error = f"re-plan found no moves ({result.gave_up}; {len(refused)} failed moves refused here)"
            return False
        return True

    # -- output ----------------------------------------------------------------------------------
    def _log_event(self, text: str, level: str = "INFO") -> None:
        if self.recording is not None:
            try:
                self.recording.log_event(text, level)
            except Exception:
                pass

    def _emit(self, record: dict | None) -> None:
        if record is not None:
            self.records.append(record)
        self.wall_s = time.perf_counter() - self.wall_start
        if self.on_record is not None:
            self.on_record(self, record)

    def summary(self) -> dict:
        goal = np.asarray(self.scenario.goal, dtype=float)
        com_phys = self.phys_centres.mean(axis=0)
        com_kin = self.col.com()
        n_rec = len(self.records)
        achieved = sum(1 for r in self.records if r["achieved"])
        energy = self.charges.astype(float) * ENERGY_PER_CHARGE_J
        d_phys = float(np.hypot(*(com_phys - goal)))
        outcomes: dict[str, int] = {}
        for r in self.records:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        return {
            "status": self.status,
            "moves_planned": len(self.plan_moves),
            "moves_executed": n_rec,
            "moves_achieved": achieved,
            "fraction_achieved": round(achieved / n_rec, 4) if n_rec else None,
            "outcomes": outcomes,
            "retries": sum(r["retries"] for r in self.records),
            "recoveries": sum(1 for r in self.records if r["resync"] is not None),
            "replans": len(self.replans),
            "final_com_distance_R": round(d_phys, 4),
            "final_com_distance_kinematic_R": round(float(np.hypot(*(com_kin - goal))), 4),
            "convergence_radius_R": self.radius,
            "goal_reached": bool(d_phys <= self.radius),
            "total_charges": int(self.charges.sum()),
            "total_energy_J": round(float(energy.sum()), 4),
            "setup_charges": self.setup_charges,
            "charges_per_module": self.charges.tolist(),
            "energy_J_per_module": [round(float(e), 4) for e in energy],
            "sim_time_s": round(self.sim_s, 3),
            "wall_time_s": round(self.wall_s, 3),
            "wall_s_per_move": round(self.wall_s / n_rec, 4) if n_rec else None,
            "error": self.error or None,
        }

    def document(self) -> dict:
        """The execution.json object."""
        return {
            "schema": SCHEMA,
            **self.meta,
            "plan": {"planner": self.plan.get("planner"), "params": self.plan.get("params"),
                     "seed": self.plan.get("seed"), "moves": len(self.plan_moves),
                     "scenario": self.scenario.name, "converged": self.plan.get("converged")},
            "profile": self.profile.name,
            "primitive": {"name": self.prim.name, "reading": self.prim.reading, "variant": self.prim.variant,
                          "settle_s": self.prim.settle_s, "ramp": self.prim.ramp,
                          "charges": self.prim.charges(), "duration_s": round(self.prim.duration_s, 4)},
            "settings": self.settings.to_json(),
            "summary": self.summary(),
            "moves": self.records,
            "replans": self.replans,
            "final": {"centres_R": _r(self.phys_centres), "kinematic_centres_R": _r(self.col.centers),
                      "thetas_deg": [round(math.degrees(t), 3) for t in self.thetas]},
        }


def _r(a: Any) -> Any:
    return np.round(np.asarray(a, dtype=float), 5).tolist()

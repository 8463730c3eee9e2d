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
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np

from donuts_core.constants import ENERGY_PER_CHARGE_J, N_CONNECTORS
from donuts_mj.execution.lattice import _wrap_deg, snap_angle, snap_module
from donuts_mj.execution.neighbourhood import LocalScene, build_local_scene, choose_modules
from donuts_mj.execution.pulses import PlannedPulses, facing_sep, initial_bond_levels, move_pulses
from donuts_mj.execution.settings import ExecutorSettings
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.model.params import Profile
from donuts_mj.model.readback import (
    module_centres_m,
    module_orientations_rad,
    orientations_of,
    sep_positions_m,
    touching_connectors,
)
from donuts_mj.primitives.outcome import DETACH_R, ORBIT_TOL_DEG, classify
from donuts_mj.primitives.schedules import Primitive
from donuts_mj.sim import PhysicsInstability, Simulation
from planners.plan import CONVERGENCE_RADIUS
from planners.scenarios import Scenario
from planners.world import CW, Collective, Move

SCHEMA = "donuts-execution/1"
SAMPLE_S = 0.01  # s, how often the mover is measured during a move
RECORD_EVERY = 5  # samples between two recorded frames (50 ms of simulated time)


class RunRecorder(Protocol):
    """What the executor logs a run to (``donuts_mj.recording.rerun_log.Recording`` is one)."""

    def log_scene(self, scenario: Any, planned_centers: Sequence[np.ndarray] | None = None) -> None: ...

    def log_sim(
        self,
        sim: Simulation,
        move_index: int | None = None,
        goal_R: np.ndarray | None = None,
        module_ids: Sequence[int] | None = None,
    ) -> None: ...

    def log_event(self, text: str, level: str = "INFO") -> None: ...

    def log_frame(self, sim: Simulation) -> None: ...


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
    max_lift_mm: float = (
        0.0  # highest rise of the mover's root above its seated height (0: the loaded feet have no root z)
    )


class _MoveTracker:
    """The mover's angles during one attempt: orbit about the pivot and turn, unwrapped, from the
    start of the move's first try (a retry continues them), its speed and spin, and its rise."""

    def __init__(self, sim: Simulation, mover: int, pivot: int, phi0: float, th0: float, phi: float, th: float) -> None:
        self.mover, self.pivot = mover, pivot
        self.phi0, self.th0, self.phi, self.th = phi0, th0, phi, th
        c = module_centres_m(sim.data, sim.handles)
        self.prev_c = c[mover].copy()
        self.prev_th = th
        self.dist_m = float(np.linalg.norm(c[mover] - c[pivot]))
        try:  # the mover's rise off the table (diagnostic: out-of-plane motion)
            self._qz = int(sim.model.joint(f"m{mover:02d}_root_z").qposadr[0])
        except KeyError:
            self._qz = -1
        self.lift_m = 0.0

    @staticmethod
    def start(sim: Simulation, mover: int, pivot: int, ref: tuple[float, float, float, float] | None) -> _MoveTracker:
        c = module_centres_m(sim.data, sim.handles)
        th = float(module_orientations_rad(sim.data, sim.handles)[mover])
        v = c[mover] - c[pivot]
        phi = math.atan2(v[1], v[0])
        if ref is None:
            return _MoveTracker(sim, mover, pivot, phi, th, phi, th)
        phi0, th0, phi_end, th_end = ref  # a retry: from the first try's start, unwrapped from its end
        return _MoveTracker(sim, mover, pivot, phi0, th0, _unwrap(phi_end, phi), _unwrap(th_end, th))

    def update(self, sim: Simulation, dt: float) -> tuple[float, float]:
        """Read the new state; returns the mover's speed (m/s) and spin (rad/s) over ``dt``."""
        # read every 10 ms: only the two modules it needs, their sites gathered once
        sep = sep_positions_m(sim.data, sim.handles, (self.mover, self.pivot))
        c_mover, c_pivot = sep.mean(axis=1)
        th_new = float(orientations_of(sep[:1])[0])
        if self._qz >= 0:
            self.lift_m = max(self.lift_m, float(sim.data.qpos[self._qz]))
        v = c_mover - c_pivot
        self.dist_m = float(np.linalg.norm(v))
        self.phi = _unwrap(self.phi, math.atan2(v[1], v[0]))
        self.th = _unwrap(self.th, th_new)
        speed = float(np.linalg.norm(c_mover - self.prev_c)) / dt
        spin = abs(self.th - self.prev_th) / dt
        self.prev_c, self.prev_th = c_mover.copy(), self.th
        return speed, spin

    def orbit_turn_deg(self) -> tuple[float, float]:
        return math.degrees(self.phi - self.phi0), math.degrees(self.th - self.th0)

    def reference(self) -> tuple[float, float, float, float]:
        """(start orbit, start turn, end orbit, end turn) rad: where a retry continues from."""
        return (self.phi0, self.th0, self.phi, self.th)


def finishing_radius(radius: float, com_phys: np.ndarray, com_kin: np.ndarray) -> float:
    """Convergence radius (R) of a finishing re-plan: the plan is done kinematically but the
    physical centre of mass is outside ``radius``. The physical COM sits ``|com_phys - com_kin|``
    from the kinematic one (modules rest slightly off their lattice sites), so a kinematic COM
    within ``radius`` less that offset puts the physical one inside, if the offset stays; at least
    half the radius, so that a large offset does not ask the planner for the impossible."""
    offset = float(np.hypot(*(np.asarray(com_phys, float) - np.asarray(com_kin, float))))
    return max(0.5 * radius, radius - offset)


def _unwrap(prev: float, new: float) -> float:
    return prev + (new - prev + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Attempt:
    """One physical try of a move: its result, the pulses and mapping used, the charges per
    collective module, the scene (a retry continues it) and the angles a retry continues from."""

    result: MoveResult
    pulses: list[PlannedPulses]
    info: dict[str, Any]
    charges: np.ndarray
    scene: LocalScene
    reference: tuple[float, float, float, float]
    levels_after: np.ndarray  # (N, 12) the collective's SEP levels after the attempt
    frames: list[_Frame] = field(default_factory=list)  # for the recording, replayed in order


@dataclass(frozen=True)
class _State:
    """What a move's scene is built from: kinematic centres (R), orientations (rad), SEP levels."""

    centres_R: np.ndarray
    thetas_rad: np.ndarray
    levels: np.ndarray

    def same(self, other: _State) -> bool:
        return (
            np.array_equal(self.centres_R, other.centres_R)
            and np.array_equal(self.thetas_rad, other.thetas_rad)
            and np.array_equal(self.levels, other.levels)
        )


class _BankView:
    """The recorder's view of a scene's SEP bank while its frames are replayed (one per scene, so
    the recorder sees one bank per scene, as when it logged live)."""

    def __init__(self) -> None:
        self.levels = np.zeros(0)
        self.charges_per_module = np.zeros(0)


@dataclass
class _Frame:
    """One recorded instant of a scene: enough to restore its MuJoCo state and what the recorder
    reads from a :class:`Simulation` (``model``, ``data``, ``handles``, ``sep_bank``,
    ``last_sep_force_N``)."""

    scene: LocalScene
    time_s: float  # scene time
    qpos: np.ndarray
    qvel: np.ndarray
    levels: np.ndarray
    charges: np.ndarray
    force_N: np.ndarray

    @staticmethod
    def capture(scene: LocalScene) -> _Frame:
        sim = scene.sim
        return _Frame(
            scene,
            float(sim.data.time),
            sim.data.qpos.copy(),
            sim.data.qvel.copy(),
            np.array(scene.bank.levels, dtype=float),
            np.array(scene.bank.charges_per_module, dtype=float),
            np.array(sim.last_sep_force_N, dtype=float),
        )


class _Replay:
    """A scene restored to a recorded frame, shaped like the :class:`Simulation` the recorder reads."""

    def __init__(self, scene: LocalScene) -> None:
        import mujoco

        self.model = scene.sim.model
        self.data = mujoco.MjData(self.model)
        self.handles = scene.sim.handles
        self.sep_bank = _BankView()
        self.last_sep_force_N = np.zeros((0, 2))

    def show(self, frame: _Frame, timeline_s: float) -> None:
        import mujoco

        d = self.data
        d.qpos[:] = frame.qpos
        d.qvel[:] = frame.qvel
        mujoco.mj_forward(self.model, d)
        d.time = timeline_s
        self.sep_bank.levels = frame.levels
        self.sep_bank.charges_per_module = frame.charges
        self.last_sep_force_N = frame.force_N

    @property
    def time(self) -> float:
        return float(self.data.time)


@dataclass
class _Speculation:
    """A move's first attempt running on a worker thread from a given (possibly predicted) state."""

    move: Move
    start: _State
    after: _State | None  # the state it leaves when achieved as planned (None: not predictable)
    cancel: threading.Event
    future: Future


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
        recording: a :class:`RunRecorder` (``log_scene/log_sim/log_event/log_frame``) or None.
        on_record: called with (executor, record) after every move record (write execution.json);
            record is None when the run's state changed without a new move record.
        should_stop: polled during physics; True ends the run ("interrupted").
        wall_start: the ``time.perf_counter()`` the run's wall time counts from (default: now);
            :func:`~donuts_mj.execution.run.execute_plan` passes its own start, so that the
            summary's ``wall_time_s`` covers loading the inputs and the set-up too.
    """

    def __init__(
        self,
        scenario: Scenario,
        moves: Sequence[Move],
        plan: Mapping[str, Any],
        profile: Profile,
        primitive: Primitive,
        settings: ExecutorSettings | None = None,
        *,
        seed: int = 0,
        recording: RunRecorder | None = None,
        on_record: Callable[[Executor, dict | None], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
        meta: Mapping[str, Any] | None = None,
        wall_start: float | None = None,
    ) -> None:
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
        self.repairs: list[dict] = []  # plan repairs (the mover alone back onto the plan), see _repair
        self._repair_streak = 0  # repairs since the last achieved move
        self._planned_centre: np.ndarray | None = None  # of the move executed last
        self.failed: dict[bytes, set[Move]] = {}  # state_key -> moves that failed from that state
        self.status = "pending"
        self.error = ""
        self.wall_start = time.perf_counter() if wall_start is None else float(wall_start)
        self.wall_s = time.perf_counter() - self.wall_start
        self.sim_s = 0.0
        self.radius = float(self.plan.get("params", {}).get("convergence_radius", CONVERGENCE_RADIUS))
        self._plan_converged = bool(self.plan.get("converged", True))  # of the plan executed now (re-plans update it)
        self.sample_every = 1
        self.lookahead = resolve_lookahead(self.settings.lookahead)
        self._pool: ThreadPoolExecutor | None = None
        self._specs: deque[_Speculation] = deque()
        self._replay_view: tuple[LocalScene, _Replay] | None = None  # the scene replayed last
        self._upcoming: Sequence[Move] = ()
        self.speculations = {"used": 0, "discarded": 0}  # first attempts run ahead (lookahead > 1)

    # -- one physical attempt --------------------------------------------------------------------
    def _state(self) -> _State:
        return _State(self.col.centers.copy(), self.thetas.copy(), self.levels.copy())

    def _pulses(self, move: Move, state: _State) -> tuple[list[PlannedPulses], dict[str, Any]]:
        col = Collective(state.centres_R, self.col.obstacles)
        return move_pulses(
            self.prim,
            move,
            state.centres_R,
            state.thetas_rad,
            state.levels,
            col.neighbours(move.module),
            lead_s=self.settings.lead_s,
            pulse_s=self.profile.sep_params().pulse_s,
        )

    def _attempt(
        self,
        move: Move,
        log_index: int,
        scene: LocalScene | None = None,
        ref: tuple[float, float, float, float] | None = None,
        *,
        state: _State | None = None,
        cancel: threading.Event | None = None,
    ) -> Attempt:
        """One physical try of ``move`` from ``state`` (default: the executor's): a new local scene,
        whose simulated time starts at 0, or (a retry) the previous one, continued. A pure function
        of the state, the move and the settings (it changes nothing of the executor), so that it can
        run on a worker thread (:meth:`_speculate`) with the same result as in line."""
        s = self.settings
        state = state or self._state()
        m, p = move.module, move.pivot
        pulses, info = self._pulses(move, state)
        compile_s = 0.0
        if scene is None:
            col = Collective(state.centres_R, self.col.obstacles)
            adjacency = [col.neighbours(i) for i in range(col.n)]
            dyn, static = choose_modules(state.centres_R, adjacency, m, p, s.hops, s.static_reach_R)
            scene = build_local_scene(
                state.centres_R,
                state.thetas_rad,
                state.levels,
                self.profile,
                dyn,
                static,
                self.scenario.obstacles,
                ramp=self.prim.ramp,
            )
            compile_s = scene.compile_s
        sim, bank, local = scene.sim, scene.bank, scene.local_of
        t_off = float(sim.time)
        charges0 = bank.charges_per_module
        for q in pulses:
            bank.schedule(t_off + q.t_s, local[q.module], q.seps, q.kind, q.count)
        tracker = _MoveTracker.start(sim, local[m], local[p], ref)
        t_sched = t_off + info["schedule_end_s"]
        frames: list[_Frame] = []
        err, interrupted, wall = self._simulate(
            scene,
            tracker,
            t_sched + self.prim.settle_s,
            t_sched + s.settle_min_s,
            log_index,
            cancel=cancel,
            frames=frames if self.recording is not None else None,
        )
        res = self._move_result(scene, tracker, info, err, interrupted, wall, compile_s, t_off)
        levels_after, dq = self._take_back_levels(scene, charges0, state.levels)
        return Attempt(res, pulses, info, dq, scene, tracker.reference(), levels_after, frames)

    def _simulate(
        self,
        scene: LocalScene,
        tracker: _MoveTracker,
        t_max: float,
        t_min: float,
        log_index: int,
        *,
        cancel: threading.Event | None = None,
        frames: list[_Frame] | None = None,
    ) -> tuple[str, bool, float]:
        """Step the scene until ``t_max`` (or, after ``t_min``, until the mover rests); returns
        (physics error or "", interrupted, wall seconds). ``frames``: collect the instants the
        recording shows (replayed by :meth:`_replay` once the attempt is taken); ``cancel``: a
        discarded speculation stops (as interrupted)."""
        s, sim = self.settings, scene.sim
        chunk = max(1, int(round(SAMPLE_S / sim.model.opt.timestep)))
        dt = chunk * sim.model.opt.timestep
        t_wall = time.perf_counter()
        k = 0
        try:
            while sim.time < t_max - 1e-9:
                if self.should_stop() or (cancel is not None and cancel.is_set()):
                    return "", True, time.perf_counter() - t_wall
                sim.step(chunk)
                k += 1
                speed, spin = tracker.update(sim, dt)
                if frames is not None and k % RECORD_EVERY == 0:
                    frames.append(_Frame.capture(scene))
                if s.early_stop and sim.time >= t_min and speed < s.rest_speed_m_per_s and spin < s.rest_spin_rad_per_s:
                    break
        except PhysicsInstability as exc:
            return str(exc), False, time.perf_counter() - t_wall
        return "", False, time.perf_counter() - t_wall

    def _move_result(
        self,
        scene: LocalScene,
        tracker: _MoveTracker,
        info: Mapping[str, Any],
        err: str,
        interrupted: bool,
        wall: float,
        compile_s: float,
        t_off: float,
    ) -> MoveResult:
        """Classify the attempt (the trials' test, in the primitive's frame) and read the poses."""
        sim, h, local = scene.sim, scene.sim.handles, scene.local_of
        lm, lp = tracker.mover, tracker.pivot
        sgn = info["mirror"]
        orbit, turn = tracker.orbit_turn_deg()
        Rm = self.profile.geometry.radius_m
        dist_R = tracker.dist_m / Rm
        # the mover-pivot touching pairs in the primitive's frame (pivot SEP s = kp + sgn s, mover
        # SEP s = km + sgn (s - 6)), so that the trials' connector test applies unchanged
        kp, km = info["pivot_sep"], info["mover_sep"]
        touching = touching_connectors(sim.data, h)
        pairs = set()
        for i, ki, j, kj in touching:
            if {i, j} == {lp, lm}:
                kpv, kmv = (ki, kj) if i == lp else (kj, ki)
                pairs.add(((sgn * (kpv - kp)) % N_CONNECTORS, (6 + sgn * (kmv - km)) % N_CONNECTORS))
        outcome = classify(self.prim, sgn * orbit, sgn * turn, dist_R, bool(err), contacts=sorted(pairs))
        if interrupted:
            outcome = "interrupted"
        # achieved: the plan's connector state, the trials' success test (primitives.outcome)
        achieved = not err and not interrupted and outcome == "success"
        centres_R = module_centres_m(sim.data, h) / Rm  # the scene is built in world coordinates
        th_all = module_orientations_rad(sim.data, h)
        moved = {g: centres_R[local[g]].copy() for g in scene.dynamic}
        thetas = {g: float(th_all[local[g]]) for g in scene.dynamic}
        touch = sorted({scene.global_ids[j if i == lm else i] for (i, _, j, _) in touching if lm in (i, j)})
        dt_sim = float(sim.time) - t_off
        return MoveResult(
            outcome,
            bool(achieved),
            centres_R[lm].copy(),
            float(th_all[lm]),
            orbit,
            turn,
            dist_R,
            touch,
            moved,
            thetas,
            dt_sim,
            wall,
            compile_s,
            err,
            interrupted,
            tracker.lift_m * 1000.0,
        )

    @staticmethod
    def _take_back_levels(scene: LocalScene, charges0: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The collective's ``levels`` with the scene's SEP levels put back, and the charges per
        collective module the attempt used."""
        bank = scene.bank
        lv = bank.levels
        out = np.array(levels, dtype=float, copy=True)
        dq = np.zeros(len(out), dtype=np.int64)
        ch = bank.charges_per_module - charges0
        for li, g in enumerate(scene.global_ids):
            out[g] = lv[li]
            dq[g] += int(ch[li])
        return out, dq

    # -- recording -------------------------------------------------------------------------------
    def _replay(self, att: Attempt, timeline0_s: float, log_index: int) -> None:
        """Log an attempt's frames to the recording, its scene time shifted onto the execution's
        timeline (``timeline0_s`` = the timeline at scene time 0)."""
        rec = self.recording
        if rec is None or not att.frames:
            return
        if self._replay_view is None or self._replay_view[0] is not att.scene:
            self._replay_view = (att.scene, _Replay(att.scene))  # a retry continues the same scene
        replay = self._replay_view[1]
        for fr in att.frames:
            replay.show(fr, timeline0_s + fr.time_s)
            sim = cast(Simulation, replay)  # duck-typed: what the recorder reads of a Simulation
            rec.log_sim(sim, move_index=log_index, goal_R=self.scenario.goal, module_ids=att.scene.global_ids)
            rec.log_frame(sim)
        att.frames.clear()

    # -- speculation: the next moves' first attempts on worker threads ---------------------------
    def _predict(self, move: Move, state: _State) -> _State | None:
        """The state ``move`` leaves when it is achieved as planned: the kinematic move applied,
        the mover turned by the primitive's expected turn (snapped, as :meth:`_execute_one` does),
        the SEP levels after its pulses (the bank is deterministic bookkeeping: it needs no
        physics) and the new contacts bonded. None when the move is not legal from ``state``."""
        col = Collective(state.centres_R, self.col.obstacles)
        if col.block_reason(move) is not None:
            return None
        pulses, info = self._pulses(move, state)
        bank = SEPBank(col.n, self.profile.sep_params(), state.levels, ramp=self.prim.ramp)
        for q in pulses:
            bank.schedule(q.t_s, q.module, q.seps, q.kind, q.count)
        bank.advance(info["schedule_end_s"] + self.settings.settle_min_s)
        levels = np.array(bank.levels, dtype=float)
        after = col.after(move, check=False)
        thetas = state.thetas_rad.copy()
        m = move.module
        thetas[m] = snap_angle(thetas[m] + math.radians(info["expected_turn_deg"]))
        if self.settings.bond_new_contacts:
            levels, _ = bonded_levels(after, thetas, levels, m, move.pivot)
        return _State(after.centers.copy(), thetas, levels)

    def _launch(self, move: Move, state: _State) -> _Speculation:
        assert self._pool is not None
        cancel = threading.Event()
        future = self._pool.submit(self._attempt, move, -1, state=state, cancel=cancel)
        return _Speculation(move, state, self._predict(move, state), cancel, future)

    def _cancel_speculations(self) -> None:
        for spec in self._specs:
            spec.cancel.set()
        self.speculations["discarded"] += len(self._specs)
        self._specs.clear()

    def _claim(self, move: Move, queue: Sequence[Move]) -> Attempt | None:
        """The first attempt of ``move`` from the current state, run on a worker thread while the
        next ``lookahead - 1`` moves of ``queue`` start from the states they would find if the
        moves before them are achieved as planned. A speculation is used only when it started from
        exactly the current state (so the result is the one an in-line attempt gives); the others
        are cancelled. None with ``lookahead`` 1 (the attempt runs in line)."""
        if self._pool is None:
            return None
        cur = self._state()
        if self._specs and self._specs[0].move == move and self._specs[0].start.same(cur):
            spec = self._specs.popleft()
            self.speculations["used"] += 1
        else:
            self._cancel_speculations()
            spec = self._launch(move, cur)
        state = self._specs[-1].after if self._specs else spec.after
        i = len(self._specs)
        while len(self._specs) < self.lookahead - 1 and i < len(queue) and state is not None:
            nxt = self._launch(queue[i], state)
            self._specs.append(nxt)
            state = nxt.after
            i += 1
        return cast(Attempt, spec.future.result())

    # -- the loop --------------------------------------------------------------------------------
    def run(self, progress: Callable[[int, int, dict], None] | None = None) -> dict:
        """Execute the plan; returns :meth:`document`. Never raises for a physical failure."""
        s = self.settings
        queue = list(self.plan_moves)
        planned_total = len(queue)
        cap = s.max_moves if s.max_moves is not None else 3 * planned_total + 50
        version = 0
        pos_in_plan = 0
        visits: dict[bytes, int] = {}  # kinematic state -> times an achieved move led to it
        self.status = "running"
        if self.lookahead > 1:
            self._pool = ThreadPoolExecutor(self.lookahead, thread_name_prefix="donuts-move")
        if self.recording is not None:
            try:
                self.recording.log_scene(self.scenario, planned_centers=self.plan.get("centers"))
            except Exception as exc:  # a recording problem must not stop the execution
                self.error = f"recording: {exc}"
        try:
            while True:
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
                    if visits.get(state_before, 0) > s.max_state_visits:
                        # a live-lock: achieved moves keep bringing the collective back to this state;
                        # refuse the move the plan takes from it (as a failed one) and re-plan
                        self.failed.setdefault(state_before, set()).add(move)
                        visits[state_before] = 0
                        if not self._replan(queue, f"live-lock: state reached {s.max_state_visits + 1} times"):
                            break
                        queue = self._queue
                        version += 1
                        pos_in_plan = 0
                        continue
                    self._upcoming = queue  # the moves after this one, for the lookahead
                    record = self._execute_one(move, version, pos_in_plan)
                    if record["achieved"]:
                        reached = self.col.state_key()
                        visits[reached] = visits.get(reached, 0) + 1
                        self._repair_streak = 0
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
                    repair = self._repair(move, record)
                    if repair is not None:
                        queue = repair + queue
                        continue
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
                    if self._finish():
                        queue = self._queue
                        version += 1
                        pos_in_plan = 0
                        continue
                break
        except Exception as exc:
            self.status = "error"
            self.error = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            self._cancel_speculations()
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None
            self.wall_s = time.perf_counter() - self.wall_start
            self._emit(None)
        return self.document()

    def _execute_one(self, move: Move, version: int, pos_in_plan: int) -> dict:
        """Execute ``move`` with its retries (its first attempt on a worker thread when the
        lookahead is on, :meth:`_claim`) and leave its record; the state (kinematic, levels,
        orientations) is updated."""
        s = self.settings
        col = self.col
        m = move.module
        planned_centre = col.projected_center(move)
        self._planned_centre = planned_centre  # exact (the record's copy is rounded), for _repair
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
            self._log_event(
                f"move {rec_index}: module {m} about {move.pivot} {'cw' if move.direction == CW else 'ccw'}"
            )
        scene = ref = None
        timeline0 = self.sim_s  # the execution's simulated timeline at the scene's time 0
        first = self._claim(move, self._upcoming)
        while True:
            if first is not None:
                att, first = first, None
            else:
                att = self._attempt(move, rec_index, scene, ref)
            res, pulses, info, dq, scene, ref = att.result, att.pulses, att.info, att.charges, att.scene, att.reference
            self.levels = att.levels_after
            self.sim_s += res.sim_s
            self._replay(att, timeline0, rec_index)
            if not res.achieved:
                self._cancel_speculations()  # they assumed this move achieved
            charges += dq
            wall += res.wall_s + res.compile_s
            sim_s += res.sim_s
            attempts.append(
                {
                    "outcome": res.outcome,
                    "orbit_deg": round(res.orbit_deg, 3),
                    "turn_deg": round(res.turn_deg, 3),
                    "dist_R": round(res.dist_R, 4),
                    "centre_error_R": round(float(np.linalg.norm(res.centre_R - planned_centre)), 4),
                    "sim_s": round(res.sim_s, 3),
                    "wall_s": round(res.wall_s + res.compile_s, 3),
                    "charges": int(dq.sum()),
                    "max_lift_mm": round(res.max_lift_mm, 4),
                    "error": res.error,
                }
            )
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
            "index": rec_index,
            "plan_version": version,
            "plan_index": pos_in_plan,
            "move": move.to_json(),
            "planned_pose": {
                "centre_R": _r(planned_centre),
                "theta_deg": round(math.degrees(expected_theta), 3),
                "connections": planned_nb,
            },
            "achieved_pose": {
                "centre_R": _r(res.centre_R),
                "theta_deg": round(math.degrees(res.theta_rad), 3),
                "connections": res.touching,
                "orbit_deg": round(res.orbit_deg, 3),
                "turn_deg": round(res.turn_deg, 3),
                "dist_R": round(res.dist_R, 4),
            },
            "centre_error_R": round(float(np.linalg.norm(res.centre_R - planned_centre)), 4),
            "orientation_error_deg": round(_wrap_deg(math.degrees(res.theta_rad - expected_theta)), 3),
            "connections_match": res.touching == planned_nb,
            "outcome": res.outcome,
            "achieved": res.achieved,
            "retries": retries,
            "attempts": attempts,
            "resync": None,
            "replanned": False,
            "schedule": {
                "pivot_sep": info["pivot_sep"],
                "mover_sep": info["mover_sep"],
                "mirror": info["mirror"],
                "polarity": info["polarity"],
                "pulses": [q.to_json() for q in pulses],
            },
            "charges": {str(i): int(c) for i, c in enumerate(charges) if c},
            "energy_J": {str(i): round(float(c) * ENERGY_PER_CHARGE_J, 4) for i, c in enumerate(charges) if c},
            "sim_s": round(sim_s, 3),
            "wall_s": round(wall, 3),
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
            where = (
                "target"
                if np.linalg.norm(snapped - planned_centre) < 1e-6
                else "start"
                if np.linalg.norm(snapped - start_centre) < 1e-6
                else "other"
            )
            forced = s.open_loop and where != "target"  # open loop: the plan's state, whatever the physics did
            if where == "target" or forced:
                col.apply(move, check=False)
            elif where == "other":
                self._set_centre(m, snapped)
            self.thetas[m] = snap_angle(res.theta_rad)
            record["resync"] = {
                "snapped_to": where,
                "centre_R": _r(snapped),
                "snap_distance_R": round(float(np.linalg.norm(snapped - res.centre_R)), 4),
                "theta_deg": round(math.degrees(self.thetas[m]), 3),
                "matches_plan": where == "target",
            }
            if forced:
                record["resync"]["open_loop_forced"] = True
            self._log_event(f"move {rec_index}: {res.outcome} after {retries} retries; snapped to {where}", "WARN")
        return record

    @staticmethod
    def _at_start(res: MoveResult) -> bool:
        return bool(not res.error and res.dist_R <= DETACH_R and abs(res.orbit_deg) <= ORBIT_TOL_DEG)

    def _set_centre(self, m: int, c: np.ndarray) -> None:
        centres = self.col.centers.copy()
        centres[m] = c
        self.col = Collective(centres, self.col.obstacles)

    def _bond_contacts(self, m: int, pivot: int, record: dict) -> None:
        """Bond the mover's new kinematic contacts N-S (bookkeeping: 5 charges per SEP set)."""
        self.levels, extra = bonded_levels(self.col, self.thetas, self.levels, m, pivot)
        if extra.any():
            self.charges += extra
            for i in np.flatnonzero(extra):
                key = str(int(i))
                record["charges"][key] = record["charges"].get(key, 0) + int(extra[i])
                record["energy_J"][key] = round(record["charges"][key] * ENERGY_PER_CHARGE_J, 4)
            record["bond_charges"] = int(extra.sum())

    def _finish(self) -> bool:
        """The plan is done kinematically: if the physical centre of mass is still outside the
        convergence radius, re-plan toward a radius tightened by the physical-kinematic offset
        (:func:`finishing_radius`). Not in open loop, and not when the plan last executed (the
        given one or the latest re-plan) did not converge kinematically (a partial plan, a
        planner's move budget). True when that re-plan gave moves to execute."""
        goal = np.asarray(self.scenario.goal, dtype=float)
        com_phys, com_kin = self.phys_centres.mean(axis=0), self.col.com()
        d_phys = float(np.hypot(*(com_phys - goal)))
        if self.settings.open_loop or not self._plan_converged:
            return False  # open loop re-plans nothing; a plan that did not reach the goal is not extended
        if d_phys <= self.radius or len(self.replans) >= self.settings.max_replans:
            return False
        target = finishing_radius(self.radius, com_phys, com_kin)
        if float(np.hypot(*(com_kin - goal))) <= target:
            return False  # the offset is as large as the margin: nothing a kinematic plan can add
        error = self.error
        why = f"plan done, physical COM {d_phys:.2f} R from the goal: finishing to {target:.2f} R"
        if self._replan([], why, radius=target):
            return True
        self.status, self.error = "complete", error  # the plan was completed; the finishing re-plan added nothing
        return False

    def _repair(self, move: Move, record: dict) -> list[Move] | None:
        """After ``move`` failed: the mover's own moves back to where it should be (None: re-plan).

        The rest of the collective is where the plan expects it, so once the mover stands at the
        failed move's planned centre the plan's remaining moves apply again
        (:func:`planners.repair.mover_path`, moves that failed from a state refused there).
        """
        from planners.repair import mover_path

        s = self.settings
        target = self._planned_centre  # exact, set by _execute_one (the record's copy is rounded)
        if s.repair_moves <= 0 or self._repair_streak >= s.max_repairs_in_a_row or target is None:
            return None
        t0 = time.perf_counter()
        path = mover_path(self.col, move.module, target, s.repair_moves, refused=self.failed)
        if not path:
            return None
        self._repair_streak += 1
        self.repairs.append(
            {
                "after_record": len(self.records) - 1,
                "module": move.module,
                "moves": [mv.to_json() for mv in path],
                "wall_s": round(time.perf_counter() - t0, 4),
            }
        )
        record["repaired"] = len(path)
        self._log_event(f"repair: module {move.module} back onto the plan in {len(path)} moves")
        self._emit(None)
        return path

    def _replan(self, queue: list[Move], why: str, radius: float | None = None) -> bool:
        from planners.registry import get_planner

        s = self.settings
        if len(self.replans) >= s.max_replans:
            self.status = "gave_up"
            self.error = f"re-plan limit {s.max_replans} reached ({why})"
            return False
        name = self.plan.get("planner")
        params = dict(self.plan.get("params") or {})
        if radius is not None:
            params["convergence_radius"] = radius
        sc = Scenario(
            self.col.centers.copy(),
            self.scenario.goal,
            self.scenario.obstacles,
            f"{self.scenario.name}-replan{len(self.replans) + 1}",
            forbidden={k: frozenset(v) for k, v in self.failed.items()},
        )
        refused = sorted(self.failed.get(self.col.state_key(), ()))  # refused in the state re-planned from
        seed = int(self.plan.get("seed", 0)) + 1000 * (len(self.replans) + 1) + self.seed
        t0 = time.perf_counter()
        try:
            result = get_planner(str(name))(sc, seed=seed, **params)
        except Exception as exc:  # a planner failing on the snapped state: stop, honestly
            self.status = "gave_up"
            self.error = f"re-plan with {name} failed: {type(exc).__name__}: {exc}"
            return False
        self.replans.append(
            {
                "after_record": len(self.records) - 1,
                "why": why,
                "planner": name,
                "seed": seed,
                "moves": len(result.moves),
                "converged": bool(result.converged),
                "convergence_radius": params.get("convergence_radius", self.radius),
                "gave_up": result.gave_up,
                "wall_s": round(time.perf_counter() - t0, 3),
                "refused_here": [mv.to_json() for mv in refused],
                "failed_states": len(self.failed),
            }
        )
        self._log_event(f"re-plan {len(self.replans)} with {name}: {len(result.moves)} moves")
        self._queue = list(result.moves)
        self._plan_converged = bool(result.converged)
        if not self._queue:
            self.status = "complete" if result.converged else "gave_up"
            if not result.converged:
                if refused and set(self.col.legal_moves()) <= set(refused):  # self.col forbids nothing
                    self.error = (
                        f"every legal move from this state failed physically ({len(refused)} tried); "
                        f"re-plan found no moves"
                    )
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
            "repairs": len(self.repairs),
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
            "plan": {
                "planner": self.plan.get("planner"),
                "params": self.plan.get("params"),
                "seed": self.plan.get("seed"),
                "moves": len(self.plan_moves),
                "scenario": self.scenario.name,
                "converged": self.plan.get("converged"),
            },
            "profile": self.profile.name,
            "primitive": {
                "name": self.prim.name,
                "reading": self.prim.reading,
                "variant": self.prim.variant,
                "settle_s": self.prim.settle_s,
                "ramp": self.prim.ramp,
                "charges": self.prim.charges(),
                "duration_s": round(self.prim.duration_s, 4),
            },
            "settings": {**self.settings.to_json(), "lookahead": self.lookahead},
            "speculations": dict(self.speculations),
            "summary": self.summary(),
            "moves": self.records,
            "replans": self.replans,
            "repairs": self.repairs,
            "final": {
                "centres_R": _r(self.phys_centres),
                "kinematic_centres_R": _r(self.col.centers),
                "thetas_deg": [round(math.degrees(t), 3) for t in self.thetas],
            },
        }


def resolve_lookahead(value: int | None) -> int:
    """Moves whose first attempts run at once (:meth:`Executor._claim`): ``value``, or by default
    :data:`DEFAULT_LOOKAHEAD` when the C SEP plugin steps the physics (it releases the GIL, so
    scenes step on several cores) and two cores are available, else 1 (in line)."""
    if value is not None:
        return int(value)
    from donuts_mj import native

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return DEFAULT_LOOKAHEAD if cores >= 2 and native.available() else 1


#: One move more in flight than two cores: while the main thread replays a finished move into the
#: recording and writes the log, two scenes still step (``donuts run`` on 2 cores, back to back:
#: 198 s with 2, 183 s with 3; docs/executor.md "Timing with the lookahead").
DEFAULT_LOOKAHEAD = 3


def bonded_levels(
    col: Collective, thetas_rad: np.ndarray, levels: np.ndarray, m: int, pivot: int
) -> tuple[np.ndarray, np.ndarray]:
    """``levels`` with the mover's kinematic contacts other than the pivot bonded N-S (the lower
    module id north), and the charges that costs per module (5 per SEP set)."""
    out = np.array(levels, dtype=float, copy=True)
    extra = np.zeros(col.n, dtype=np.int64)
    for q in col.neighbours(m):
        if q == pivot:
            continue
        v = col.centers[q] - col.centers[m]
        a = math.atan2(v[1], v[0])
        km, kq = facing_sep(thetas_rad[m], a), facing_sep(thetas_rad[q], a + math.pi)
        lo, hi = (m, q) if m < q else (q, m)
        for mod, k, want in ((lo, km if lo == m else kq, 1.0), (hi, kq if hi == q else km, -1.0)):
            if abs(out[mod, k] - want) > 0.1:
                out[mod, k] = want * 0.98
                extra[mod] += 5
    return out, extra


def _r(a: Any) -> Any:
    return np.round(np.asarray(a, dtype=float), 5).tolist()

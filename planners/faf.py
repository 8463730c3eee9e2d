"""The naive, iterative farthest-first controllers faf0 and faf1 (paper section 5.3; SPEC 6.5-6.7).

Both controllers repeat the paper's four steps:

1. *Initialise*: the brightest module B is the intermediate goal; its connector closest to the
   light is ``c_G`` (the next closest free one while it is occupied). The mover ``m_0`` is the
   darkest module that has a legal move (modules that could not move are skipped until the
   configuration changes). If B itself is the mover, the next brightest module is the target.
2. *Perimeter sequences* S_CW and S_CCW from m_0's pivot to B's ``c_G``
   (:func:`planners.perimeter.perimeter_trace`).
3. *Shortcut optimisation*: m_0 is projected along each sequence; touching a module later in the
   sequence cuts the intermediate entries, and overlapping a module makes the sequence untenable
   (:class:`planners.perimeter.Projection`).
4. *Move along the shorter* tenable sequence (ties: 50/50 from the seeded generator).

faf0 re-plans (steps 1-4) before every move. faf1 re-plans only when the mover arrives: it touches
the target connector, or, once some module has reached the goal (``c_G`` within 0.99 R of it),
it is inside the circle of radius ``0.75 botDiam sqrt(N)`` about ``c_G`` (SPEC 6.7); or when it
has made the projected number of moves (the closest approach to ``c_G``).

Obstacle variants of faf1 (paper 5.3, last paragraph). The path is *blocked* when the mover's next
move along it is no longer legal (an obstacle in the swept area, in practice; SPEC 6.7's reading,
the original's ShortestPath obstacle logic being disabled, SPEC 8.1 item 6):

* ``"i"`` (faf1_i): reverse once and go the other way round (re-planned from where the mover
  is); blocked again: stop, and the next module is chosen.
* ``"ii"`` (faf1_ii): stop there, i.e. as close to the obstacle as possible, and choose the next
  module.
* ``"stochastic"`` (faf1): at every blockage act as faf1_i with probability ``toggle_prob`` and as
  faf1_ii otherwise; and before each leg, with probability ``random_move_prob``, move a random
  movable module (other than the chosen mover) one step CW. Where no module can move CW, a random
  movable module makes one of its legal moves instead. After the random move the controller
  re-plans (the paper's reading; the original then ran a full leg with the random module, SPEC 8.1
  item 7). When every module is skipped, the stochastic variant makes such a random move instead of
  giving up.

Not in the paper (issue 16; docs/results_faf.md says what each rule is for):

* *Live-lock cycles and stalls* (:mod:`planners.progress`, every faf planner): a configuration
  recurring ``watch.revisits`` times closes a cycle; the modules that went round it are held (not
  chosen as mover) until the COM has made progress or nothing else can move; the run stops as
  "live-lock" once ``watch.max_escapes`` escapes are used, as "no progress" after
  ``watch.stall_moves`` moves without progress.
* *Clutter recovery* (faf1 variants, ``recover=True``): (1) the docking connector ``c_G`` must be
  one where a module could sit, not overlapping an obstacle; (2) a leg stopped by an obstacle
  (after the variant's own rule) re-targets the mover to the most advanced docking point it can
  reach with no obstacle on the way (:func:`_detour`), and if there is none, the module is held
  until another module has moved (the paper's "move another module", made to stick); (3) when
  every module is skipped or held, every variant makes faf1's random CW move (an escape) instead
  of giving up; (4) an obstacle lying in a hole of the collective when it blocks a leg is counted
  as engulfed (``stats["engulfed"]``); (5) in clutter a leg's sequences are projected seeing
  obstacles (a sequence an obstacle intercepts ranks after a free one, faf0's rule), and a leg
  stops before a move that would put the mover in a *slot* (:func:`in_slot`: obstacles on
  opposite sides of it, each leaving less than a module's diameter free), so that no leg threads
  the collective through a gap its other modules cannot pass (issue 33, ``stats["slot_stops"]``).

* *Tabu states* (issue 33; the default ``watch.livelock="tabu"``): when a configuration recurs
  ``watch.revisits`` times, the configurations of the cycle just gone round become tabu for the
  rest of the run (:attr:`planners.progress.RunMonitor.tabu`). No move of a leg or random move
  ever enters a tabu configuration (a leg stops before one, :meth:`_Run.tabu_hit`), so the cycle
  cannot be gone round again. With recovery the escape is first the search escape below (outside
  the tabu set); when it makes no move, or without recovery, a local search (:func:`_tabu_escape`):
  A* over every module's moves, avoiding the tabu configurations, for a configuration whose COM is
  ``watch.min_gain_R`` closer to the goal than the cycle's best, bounded by
  ``watch.escape_states`` evaluated states. When the tabu set boxes the run in (that search finds
  none), an *aspiration* search may pass through tabu states at ``watch.tabu_penalty`` moves each
  (tabu as a penalty, not a wall) to a better non-tabu configuration; it is the only way into a
  tabu state, and none is entered once visited ``watch.visit_bound`` (``revisits + aspiration``)
  times, which bounds every configuration's visits. The same escape is made when every module is
  held or skipped in a boxed-in configuration. All searches of one escape share one budget of
  ``watch.escape_budget`` evaluated states (:class:`_Budget`), so an escape's work, and the plan,
  are the same on every machine; ``watch.escape_s`` > 0 adds a wall-time bound (not the default:
  it makes plans depend on the machine's speed). Both searches
  exhausted without finding one end the run ("live-lock", a proof that none exists within the
  moves' reach and the visit bound); so do ``watch.max_tabu`` tabu states and, as the last
  resort, the run's wall time ``watch.time_limit_s`` ("time limit", the only clock a default
  run reads). ``watch.livelock="escapes"`` is issue 16's rule above.

``recover=False`` and ``watch=planners.progress.PUBLISHED`` give the paper's rules exactly
(:func:`planners.registry.published_kwargs`).

Every random choice (ties, toggles, random moves, light noise) comes from
``np.random.default_rng(seed)``: plans are deterministic per seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np

from .astar import h_com
from .geometry import BOT_DIAM, UNIT, R
from .move_success import LegWeigher, SuccessTable, as_table
from .perimeter import FrozenRest, Projection, perimeter_trace, project_pair
from .plan import CONVERGENCE_RADIUS, PlanResult, Trace, com_distance, converged
from .progress import Cycle, RunMonitor, WatchParams, as_watch, cap_reason, stop_reason
from .scenarios import Scenario
from .sensing import LightModel, module_intensities
from .world import CCW, CW, FREE, Collective, Move

VARIANTS = ("stochastic", "i", "ii")
GOAL_REACHED_DIST: float = 0.99
"""SPEC 6.7: a module has reached the goal when B's target connector is this close to it (R)."""

ARRIVAL_FACTOR: float = 0.75
"""SPEC 6.7: after that, a mover arrives inside ``ARRIVAL_FACTOR * botDiam * sqrt(N)`` of ``c_G``."""


# ----------------------------------------------------------------- step 1
def target_connector(
    col: Collective, module: int, goal: np.ndarray, mover: int, obstacle_aware: bool = False
) -> int | None:
    """``module``'s connector closest to the goal that is free (or held by the mover); None if all are taken.

    With ``obstacle_aware`` a connector also counts as taken when a module docked there (its
    centre 2R out along the connector) would overlap an obstacle: no mover can ever arrive there.
    """
    pts = col.centers[module] + R * UNIT
    for k in np.argsort(np.hypot(*(pts - goal).T), kind="stable"):
        if col.nb[module, k] not in (FREE, mover):
            continue
        if (
            obstacle_aware
            and len(col.obstacles)
            and col.obstacles.overlapping_disc(col.centers[module] + 2 * R * UNIT[k]) is not None
        ):
            continue
        return int(k)
    return None


def choose_target(
    col: Collective, lum: np.ndarray, mover: int, goal: np.ndarray, obstacle_aware: bool = False
) -> tuple[int, int] | None:
    """The intermediate goal (brightest module other than the mover) and its connector c_G."""
    for t in np.argsort(-lum, kind="stable"):
        t = int(t)
        if t == mover:
            continue
        k = target_connector(col, t, goal, mover, obstacle_aware)
        if k is not None:
            return t, k
    return None


def darkest_movable(col: Collective, order: np.ndarray, skip: set[int]) -> tuple[int, list[Move]] | None:
    """The first module in darkness order that is not skipped and has a legal move, with its moves.

    Only the modules examined are asked for their moves (no full legal-move scan).
    """
    for i in order:
        i = int(i)
        if i in skip:
            continue
        moves = col.moves_of(i)
        if moves:
            return i, moves
    return None


# ------------------------------------------------------------- steps 2, 3
def plan_sequences(
    col: Collective, mover: int, moves: list[Move], target: int, tc: int, detect_obstacles: bool = False
) -> dict[int, Projection | None]:
    """Steps 2-3 for both directions: trace, then project (in lock step; the loser may be truncated).

    A direction with no legal first move has no sequence (None).
    """
    rest = FrozenRest(col, mover)
    row = col.nb[mover].tolist()
    qs = {int(o): [int(k) for k in np.flatnonzero(col.nb[o] == mover)] for o in set(row) - {FREE}}
    out: dict[int, Projection | None] = {}
    rows = col.nb.tolist()  # traces are built lazily, when a projection first needs one
    for d in (CW, CCW):
        pivots = [mv.pivot for mv in moves if mv.direction == d]
        if not pivots:
            out[d] = None
            continue
        trace = partial(perimeter_trace, rows, mover, pivots[0], d, target, tc)
        out[d] = Projection(rest, d, trace, target, tc, row, qs, col.centers[mover], detect_obstacles)
    a, b = out[CW], out[CCW]
    if a is not None and b is not None and not detect_obstacles:
        project_pair(a, b)
    else:
        for p in (a, b):
            if p is not None:
                p.run()
    return out


# ----------------------------------------------------------------- step 4
@dataclass
class Choice:
    projection: Projection
    steps: int
    partial: bool = False
    """True when both sequences are untenable and the mover only goes as close as the better one gets."""


def shorter(
    projs: dict[int, Projection | None],
    rng: np.random.Generator,
    prefer: int | None = None,
    weigh: LegWeigher | None = None,
) -> Projection | None:
    """The better tenable sequence (step 4); exact ties go to ``prefer`` or a fair coin.

    Sequences projected with obstacle detection rank an intercepted one after a free one.
    ``weigh`` (physics-aware planning, :class:`planners.move_success.LegWeigher`): fewer expected
    physical attempts replaces fewer moves; None is the paper's rule.
    """
    cands = [p for p in (projs[CW], projs[CCW]) if p is not None and not p.untenable]
    if not cands:
        return None
    if len(cands) == 1:
        return cands[0]
    a, b = cands
    ka, kb = (a.obstructed, *a.key()), (b.obstructed, *b.key())
    if weigh is not None:
        ka, kb = weigh.rank_key(a, ka), weigh.rank_key(b, kb)
    if ka == kb:
        if prefer in (CW, CCW):
            return projs[prefer]
        return a if rng.random() < 0.5 else b
    return a if ka < kb else b


def choose(
    projs: dict[int, Projection | None],
    rng: np.random.Generator,
    prefer: int | None = None,
    weigh: LegWeigher | None = None,
) -> Choice | None:
    """Step 4: the shorter tenable sequence; None means: move another module.

    If both sequences are untenable (the projection wedges between modules, frequent in the
    chain-like TS2 configurations), the mover goes as close to ``c_G`` as the better projection
    gets, when that is closer than where it is (the paper leaves this case open; skipping the
    module instead stalls many collectives). ``weigh``: see :func:`shorter`; a winner whose first
    move is predicted to fail often gives way to the other direction (``LegWeigher.avoid_bad_first``).
    """
    win = shorter(projs, rng, prefer, weigh)
    if weigh is not None and win is not None:
        win = weigh.avoid_bad_first(win, projs[-win.direction])
    if win is None:
        part = [p for p in (projs[CW], projs[CCW]) if p is not None and p.best_step > 0]
        if not part:
            return None
        best = min(part, key=lambda p: (round(p.best_dist, 6), p.best_step, p.direction))
        return Choice(best, best.best_step, partial=True)
    return Choice(win, win.best_step) if win.best_step > 0 else None


# ------------------------------------------------------------------ helpers
@dataclass
class _Stats:
    legs: int = 0
    replans: int = 0
    skips: int = 0
    random_moves: int = 0
    forced_random_moves: int = 0
    partial: int = 0
    reversals: int = 0
    blocked_stops: int = 0
    one_bot_reach_at: int | None = None
    blocked_holds: int = 0
    """Recovery: legs stopped by an obstacle whose module is then held until another module moves."""
    engulfed: int = 0
    """Recovery: blocked legs whose obstacle lay inside the collective (in a hole of its discs)."""
    escape_moves: int = 0
    """Moves made to leave a live-lock cycle or a jam (recovery: search escapes and random moves)."""
    search_escapes: int = 0
    """Recovery: A* planning steps made to leave a live-lock cycle or a jam."""
    detours: int = 0
    """Recovery: blocked movers re-targeted to a docking point they can reach around the obstacle."""
    tabu_escapes: int = 0
    """Tabu mode: local searches made to leave a live-lock cycle (:func:`_tabu_escape`)."""
    tabu_stops: int = 0
    """Tabu mode: legs stopped because their next move would enter a tabu configuration."""
    aspiration_escapes: int = 0
    """Tabu mode: aspiration searches (through tabu states, :func:`_tabu_escape`) made."""
    slot_stops: int = 0
    """Recovery in clutter: legs stopped before a move into a slot (:func:`in_slot`)."""
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "extra"} | self.extra


def _readings(col: Collective, goal: np.ndarray, light: LightModel, rng: np.random.Generator) -> np.ndarray:
    return module_intensities(col.centers, goal, light, rng if light.noise_std > 0 else None)


@dataclass
class _Run:
    """One run's moves, its watch for live-lock cycles and stalls, and its budget."""

    trace: Trace
    goal: np.ndarray
    radius: float
    max_moves: int
    monitor: RunMonitor
    stats: _Stats = field(default_factory=_Stats)
    cycle: Cycle | None = None
    """Set when the last recorded move closed a live-lock cycle (cleared by the main loop)."""
    escape_level: int = 0
    """Recovery: how many search escapes in a row have been made without progress since (0: none)."""
    escape_mark: int = -1
    """Recovery: the move index at which the last search escape started."""
    escape_times: list[float] = field(default_factory=list)
    """Wall time of each escape (a live-lock escape with all its searches, or a jam's search
    escape), seconds: ``PlanResult.timing``, not stats."""
    aspiration_misses: int = 0
    """Tabu mode: aspiration searches of this run that found nothing (each doubles the next one's
    state bound, :func:`_tabu_escape`)."""

    @property
    def col(self) -> Collective:
        return self.trace.col

    def done(self) -> bool:
        return converged(self.trace.col, self.goal, self.radius)

    def out_of_moves(self) -> bool:
        return len(self.trace.moves) >= self.max_moves

    def record(self, move: Move) -> None:
        """Apply a move already checked legal, record it and show it to the monitor."""
        col = self.trace.col
        col.apply(move, check=False)
        self.trace.moves.append(move)
        self.trace.centers.append(col.centers.copy())
        cyc = self.monitor.observe(col.state_key(), col.centers, len(self.trace.moves))
        if cyc is not None:
            self.cycle = cyc

    def tabu_hit(self, move: Move) -> bool:
        """Whether the legal ``move`` would enter a tabu configuration (tabu mode, issue 33)."""
        if not self.monitor.tabu:
            return False
        child = self.col.centers.copy()
        child[move.module] = self.col.projected_center(move)
        return self.monitor.is_tabu(child)

    def allowed(self, move: Move) -> bool:
        return not self.tabu_hit(move)

    def cycle_movers(self, cyc: Cycle) -> set[int]:
        """The modules that moved while the run went round ``cyc`` (since its state's first visit)."""
        return {mv.module for mv in self.trace.moves[cyc.since :]}

    def stop_check(self) -> str | None:
        """The reason to stop before the next leg (budget used up, no progress), or None."""
        n = len(self.trace.moves)
        if n >= self.max_moves:
            return cap_reason(self.max_moves, self.monitor, com_distance(self.col, self.goal))
        if self.monitor.stalled(n):
            return self.monitor.stall_reason(n)
        if self.monitor.out_of_time():
            return self.monitor.time_reason(n, com_distance(self.col, self.goal))
        if self.monitor.tabu_full():
            return self.monitor.tabu_reason()
        return None


def random_cw_move(
    col: Collective,
    rng: np.random.Generator,
    exclude: int | set[int],
    ok: Callable[[Move], bool] | None = None,
) -> Move | None:
    """A uniformly random module (not in ``exclude``) that can move CW, and its first CW move.

    The first module of a random permutation with a legal CW move is uniform over those modules;
    if no module can move CW, the first movable one makes its first legal move. ``ok`` (tabu
    mode): only moves it accepts count (None: every legal move).
    """
    excluded = {exclude} if isinstance(exclude, int) else exclude
    fallback: Move | None = None
    for i in rng.permutation(col.n):
        i = int(i)
        if i in excluded:
            continue
        moves = col.moves_of(i)
        if ok is not None:
            moves = [mv for mv in moves if ok(mv)]
        for mv in moves:
            if mv.direction == CW:
                return mv
        if moves and fallback is None:
            fallback = moves[0]
    return fallback


def _result(name: str, params: dict, seed: int, run: _Run, gave_up: str | None) -> PlanResult:
    done = run.done()
    return PlanResult(
        planner=name,
        params=params,
        seed=seed,
        converged=done,
        moves=run.trace.moves,
        centers=run.trace.centers,
        gave_up=None if done else gave_up,
        stats=run.stats.as_dict() | run.monitor.stats(),
        timing={
            "wall_s": run.monitor.elapsed(),
            "escapes": len(run.escape_times),
            "escape_max_s": max(run.escape_times, default=0.0),
        },
    )


@dataclass
class _Holds:
    """Modules the mover choice passes over, and until when (see :func:`plan_faf1`).

    ``skip``: nothing to do in this configuration (cleared by any move); ``blocked``: stopped by an
    obstacle (cleared when a module outside the set moves); ``cycling``: moved round a live-lock
    cycle (cleared once the COM has made progress since, or when nothing else can move).
    """

    skip: set[int] = field(default_factory=set)
    blocked: set[int] = field(default_factory=set)
    cycling: set[int] = field(default_factory=set)
    cycling_since: int = 0

    def all(self) -> set[int]:
        return self.skip | self.blocked | self.cycling

    def moved(self, mover: int, run: _Run) -> None:
        self.skip.clear()
        if mover not in self.blocked:
            self.blocked.clear()
        if self.cycling and run.monitor.progressed_since(self.cycling_since):
            self.cycling.clear()

    def release(self) -> bool:
        """Free the held modules when nothing else can move; False if none was held."""
        held = bool(self.blocked or self.cycling)
        self.blocked.clear()
        self.cycling.clear()
        return held


ESCAPE_STATE_CAP: int = 2000
"""Recovery: evaluated states of the one A* planning step that a faf run uses to leave a
live-lock cycle or a jam (the A*-based controller's call, paper 5.2, with a small budget)."""

ESCAPE_MAX_LEVEL: int = 3
"""Recovery: escalation of search escapes made in a row without progress. Escape ``k`` (0-based,
at most this) plans toward a goal ``1 + k`` look-ahead steps beyond the brightest module with
``ESCAPE_STATE_CAP * 2**k`` states, as the A*-based controller moves its look-ahead goal further
out at each cycle (paper 5.2's controller with our live-lock escape). In tabu mode (the default)
the states are at most the escape's budget, ``watch.escape_budget`` (4000: levels 2 and 3 keep
that many and only move the goal further out)."""


ESCAPE_MARGIN_S: float = 0.1
"""Tabu mode with a wall-time bound on escapes (``watch.escape_s`` > 0, not the default): the
searches of one escape end this long before ``watch.escape_s`` is up, leaving the time to make the
found moves (measured overshoot of a 1.95 s bound: up to 63 ms on the loaded 2-core machine)."""


def _escape_bound(watch: WatchParams) -> float | None:
    """Seconds the searches of one escape may take (None: no wall-time bound, the default):
    ``watch.escape_s`` less :data:`ESCAPE_MARGIN_S`."""
    if watch.escape_s <= 0:
        return None
    return max(watch.escape_s - ESCAPE_MARGIN_S, 0.5 * watch.escape_s)


@dataclass
class _Budget:
    """Evaluated states left to the searches of one escape (tabu mode: ``watch.escape_budget``).

    Each search is capped at what is left and its evaluated states are then taken off, so an
    escape's work is bounded in states, the same on every machine."""

    left: int

    def cap(self, own: int) -> int:
        """A search's state cap: its own ``own``, at most what is left (0: no search)."""
        return max(min(own, self.left), 0)

    def spend(self, evaluated: int) -> None:
        self.left -= evaluated


def _escape_budget(run: _Run) -> _Budget | None:
    """A fresh budget for one escape (tabu mode), None without one (issue 16's rule)."""
    p = run.monitor.params
    return _Budget(p.escape_budget) if p.tabu else None


def _search_escape(run: _Run, lead: int, deadline: float | None = None, budget: _Budget | None = None) -> int:
    """Recovery: leave a cycle or a jam with one planning step of the A*-based controller (5.2).

    The step plans toward a point 2R beyond the brightest module ``lead`` along its connector
    closest to the light (the controller's look-ahead goal), ``lead`` frozen, with at most
    ``ESCAPE_STATE_CAP`` evaluated states; the moves of its plan (or of its partial path to the
    best state it found) are made. Escapes in a row with no progress in between escalate
    (:data:`ESCAPE_MAX_LEVEL`): each goes one look-ahead step further out with twice the states,
    since a repeated cycle means the last escape's goal was too close to move the jam.
    In tabu mode the searches' states come out of the escape's ``budget`` (a fresh one of
    ``watch.escape_budget`` states when None). When only ``lead`` can move (the search finds no move with it
    frozen) the step is planned again with every module free. Unlike the perimeter rule it may
    move any module, in any order, which is what a chain jammed between obstacles needs. Returns
    the moves made.
    """
    from .astar_controller import (  # astar_controller imports faf
        DEFAULT_C,
        intermediate_goal,
        plan_step,
    )

    col = run.col
    if run.escape_mark < 0 or run.monitor.progressed_since(run.escape_mark):
        run.escape_level = 0
    else:
        run.escape_level = min(run.escape_level + 1, ESCAPE_MAX_LEVEL)
    run.escape_mark = len(run.trace.moves)
    level = run.escape_level
    target = intermediate_goal(col, lead, run.goal, 1 + level)
    cap = ESCAPE_STATE_CAP * 2**level
    t0 = time.monotonic()
    mon = run.monitor
    avoid = mon.tabu if mon.params.tabu else frozenset()
    if deadline is None:
        deadline = mon.deadline(_escape_bound(mon.params) if mon.params.tabu else None)
    if budget is None:
        budget = _escape_budget(run)
    moves: list[Move] = []
    for frozen in (lead, None):  # every module free when only the lead can move
        own = cap if budget is None else budget.cap(cap)
        if own <= 0:
            break
        res = plan_step(col, target, frozen, DEFAULT_C, 0.0, own, avoid=avoid, deadline=deadline)
        if budget is not None:
            budget.spend(res.evaluated_states)
        moves = res.moves
        if moves:
            break
    made = _follow(run, moves)
    run.stats.search_escapes += 1
    run.stats.escape_moves += made
    run.escape_times.append(time.monotonic() - t0)
    return made


def _follow(run: _Run, moves: list[Move], through_tabu: bool = False) -> int:
    """Make ``moves`` while each is legal and enters no tabu configuration; the number made.

    ``through_tabu`` (an aspiration escape, :func:`_tabu_escape`): tabu configurations may be
    entered, but none visited ``watch.visit_bound`` times."""
    made = 0
    worn = run.monitor.worn_out() if through_tabu else set()
    for mv in moves:
        if run.out_of_moves() or run.done() or run.col.block_reason(mv) is not None:
            break
        if through_tabu:
            from .astar import config_key

            child = run.col.centers.copy()
            child[mv.module] = run.col.projected_center(mv)
            if config_key(child) in worn:
                break
        elif run.tabu_hit(mv):
            break
        run.record(mv)
        made += 1
    return made


def _tabu_escape(
    run: _Run, cycle_best: float, deadline: float | None = None, budget: _Budget | None = None
) -> str | None:
    """Tabu mode (issue 33): leave a live-lock cycle by a bounded local search outside the tabu set.

    A* from the current configuration over every module's legal moves (the search of paper 5.1,
    with h = C h1 toward the goal, C = 0.7 as the controller of 5.2), never entering a tabu
    configuration, for one whose COM is ``watch.min_gain_R`` closer to the goal than ``cycle_best``
    (the cycle's closest) or within the convergence radius; bounded by ``watch.escape_states``
    evaluated states and the escape's deadline. When that search finds none (the tabu states box
    the run in), an *aspiration* search follows (not in the paper; tabu search's aspiration
    criterion): the same A*, but tabu configurations may be passed at ``watch.tabu_penalty`` extra
    moves each (a penalty, not a wall), none visited ``watch.visit_bound`` times, to a non-tabu
    configuration passing the same test; its state bound doubles with each aspiration search of
    the run that found nothing, up to 8 times ``watch.escape_states``. The moves of the search that
    found one (or those toward the best configuration the first search found) are made; if there
    are none, the one non-tabu move that brings the COM closest is. Returns the ``gave_up`` text
    when both searches exhausted every configuration within their reach (none passes, so the cycle
    cannot be left for the better) or no module has a move; else None. Both searches' states come
    out of the escape's ``budget`` (a fresh one of ``watch.escape_budget`` states when None).
    """
    from .astar import astar, config_key
    from .astar_controller import DEFAULT_C

    col, mon, goal = run.col, run.monitor, run.goal
    p = mon.params
    want = max(cycle_best - p.min_gain_R, run.radius)
    end = mon.deadline(_escape_bound(p)) if deadline is None else deadline
    if budget is None:
        budget = _Budget(p.escape_budget)
    heuristic = partial(h_com, scale=DEFAULT_C)

    def is_goal(centers: np.ndarray) -> bool:
        return float(np.hypot(*(centers.mean(axis=0) - goal))) <= want

    res: Any = None
    if budget.cap(p.escape_states) > 0:
        res = astar(
            col.copy(), goal, heuristic, is_goal, state_cap=budget.cap(p.escape_states), avoid=mon.tabu, deadline=end
        )
        budget.spend(res.evaluated_states)
    through = False
    asp = None
    if res is not None and not res.found and p.aspiration > 0 and mon.tabu and budget.cap(p.escape_states) > 0:
        worn = mon.worn_out()

        def aspires(centers: np.ndarray) -> bool:
            return is_goal(centers) and config_key(centers) not in mon.tabu

        cap = budget.cap(p.escape_states * 2 ** min(run.aspiration_misses, 3))
        asp = astar(
            col.copy(),
            goal,
            heuristic,
            aspires,
            state_cap=cap,
            avoid=worn,
            penalise=mon.tabu,
            penalty=p.tabu_penalty,
            deadline=end,
        )
        budget.spend(asp.evaluated_states)
        run.stats.aspiration_escapes += 1
        if asp.found:
            res, through = asp, True
        else:
            run.aspiration_misses += 1
    moves = [] if res is None else res.moves
    if not moves:
        options = [mv for mv in col.legal_moves() if not run.tabu_hit(mv)]
        if options:
            moves = [min(options, key=lambda mv: com_distance(col.after(mv, check=False), goal))]
    run.stats.tabu_escapes += 1
    made = _follow(run, moves, through_tabu=through)
    run.stats.escape_moves += made

    def exhausted(r: Any) -> bool:
        return r is not None and not r.found and r.reason is not None and r.reason.startswith("search exhausted")

    if exhausted(res) and (asp is None or exhausted(asp)):
        within = "" if asp is None else f" or through them (each at most {p.visit_bound} times)"
        return stop_reason(
            "live-lock",
            f"a complete local search of the {res.evaluated_states} configurations reachable outside "
            f"{len(mon.tabu)} tabu ones{within} finds none {p.min_gain_R:g} R closer than the cycle's best "
            f"({cycle_best:.2f} R)",
        )
    if made == 0:
        return stop_reason("live-lock", f"no module has a move outside the {len(mon.tabu)} tabu configurations")
    return None


def _break_cycle(run: _Run, watch: WatchParams, holds: _Holds, lead: Callable[[], int] | None) -> str | None:
    """React to the cycle the monitor reported: hold the modules that went round it.

    They are not chosen as mover again until the COM has made progress (another module's moves
    got it ``watch.min_gain_R`` closer) or nothing else can move. With recovery (``lead`` given:
    it names the brightest module) one search escape (:func:`_search_escape`) is made too.
    Returns the ``gave_up`` text once the escapes allowed by ``watch`` are used up, else None.
    With ``watch.break_cycles`` False: nothing (the cycle is only counted).
    """
    cyc, run.cycle = run.cycle, None
    if cyc is None or not watch.break_cycles:
        return None
    if watch.tabu:
        run.monitor.escape_allowed()  # counted; tabu mode has no budget
        lo = max(cyc.at_move - cyc.period, 1)
        states = [*run.trace.centers[lo - 1 : cyc.at_move], run.col.centers.copy()]
        run.monitor.add_tabu(states)
        holds.cycling |= {mv.module for mv in run.trace.moves[lo - 1 : cyc.at_move]}
        holds.cycling_since = len(run.trace.moves)
        # One budget of watch.escape_budget evaluated states for every search of this escape (and
        # the run's wall-time limit; watch.escape_s, if set, as a further bound).
        t0, first = time.monotonic(), len(run.escape_times)
        end = run.monitor.deadline(_escape_bound(watch))
        budget = _escape_budget(run)
        best = min(float(np.hypot(*(c.mean(axis=0) - run.goal))) for c in states)
        # Recovery's escalating search escape first (outside the tabu set); the tabu escape, with
        # its aspiration search through tabu states, when that makes no move (issue 33: tried
        # first, it converged on fewer TS4 seeds, 18/20 against 19/20).
        if lead is not None and _search_escape(run, lead(), end, budget):
            out = None
        else:
            out = _tabu_escape(run, best, end, budget)
        del run.escape_times[first:]  # the searches' own times: this escape counts as one
        run.escape_times.append(time.monotonic() - t0)
        return out
    if not run.monitor.escape_allowed():
        return run.monitor.livelock_reason()
    holds.cycling |= run.cycle_movers(cyc)
    holds.cycling_since = len(run.trace.moves)
    if lead is not None:
        _search_escape(run, lead())
        run.cycle = None  # the escape's own moves may revisit a state: judge it by the next cycle
    return None


# --------------------------------------------------------------------- faf0
def plan_faf0(
    scenario: Scenario,
    seed: int = 0,
    light_noise: float = 0.0,
    max_moves: int = 5000,
    convergence_radius: float = CONVERGENCE_RADIUS,
    recover: bool = True,
    watch: WatchParams | Mapping[str, Any] | None = None,
) -> PlanResult:
    """faf0 (paper 5.3): re-plan steps 1-4 before every single move.

    Exact ties between the two sequences keep the previous direction while the same module stays
    the mover (the original keeps it unconditionally, SPEC 6.6). Because faf0 re-plans at every
    step, it must see obstacles while planning (otherwise it steps away from a blocked way and
    straight back): its projections detect obstacles and a sequence intercepted before its end
    ranks after a free one, as faf1_i's "take the opposite way". If the first move of the chosen
    sequence is blocked anyway, the other way is tried; if both are, the next module moves.

    Not in the paper (:mod:`planners.progress`): a configuration recurring ``watch.revisits``
    times closes a live-lock cycle; the modules that went round it are held (not chosen) until
    the COM has made progress or nothing else can move. The run stops as "live-lock" after
    ``watch.max_escapes`` such escapes, as "no progress" after ``watch.stall_moves`` moves
    without progress, as "stuck" when no module can move, as "move cap" at ``max_moves``. With
    ``recover``, when every module is skipped one random CW move (faf1's random move) is made
    instead of giving up, counted as an escape.
    """
    watch = as_watch(watch)
    rng = np.random.default_rng(seed)
    goal = np.asarray(scenario.goal, dtype=float)
    light = LightModel(noise_std=light_noise)
    run = _Run(Trace(scenario.collective()), goal, convergence_radius, max_moves, RunMonitor(watch, goal))
    col, stats = run.col, run.stats
    holds = _Holds()

    def brightest_now() -> int:
        return int(np.argmax(_readings(col, goal, light, rng)))

    prev: tuple[int, int] | None = None
    gave_up: str | None = None
    while not run.done():
        gave_up = run.stop_check() or _break_cycle(run, watch, holds, brightest_now if recover else None)
        if gave_up is not None:
            break
        lum = _readings(col, goal, light, rng)
        pick = darkest_movable(col, np.argsort(lum, kind="stable"), holds.all())
        if pick is None and holds.release():
            continue  # the held cycle movers are all that can move: let them
        if pick is None and recover and holds.skip and run.monitor.escape_allowed():
            if _search_escape(run, int(np.argmax(lum))):
                holds.skip.clear()
                continue
            rmv = random_cw_move(col, rng, exclude=-1, ok=run.allowed)
            if rmv is not None:
                run.record(rmv)
                stats.escape_moves += 1
                holds.skip.clear()
                continue
        if pick is None:
            gave_up = stop_reason("stuck", "no module can move (every module is immobile or has no useful path)")
            break
        mover, moves = pick
        tgt = choose_target(col, lum, mover, goal)
        if tgt is None:
            holds.skip.add(mover)
            stats.skips += 1
            continue
        stats.replans += 1
        projs = plan_sequences(col, mover, moves, *tgt, detect_obstacles=True)
        prefer = prev[1] if prev is not None and prev[0] == mover else None
        choice = choose(projs, rng, prefer)
        mv = None
        if choice is not None:
            p = choice.projection
            mv = Move(mover, p.pivots[0], p.direction)
            if col.block_reason(mv) is not None:  # blocked (an obstacle): the other way, as faf1_i
                other = projs[-p.direction]
                mv = None
                if other is not None and other.pivots and not other.untenable:
                    alt = Move(mover, other.pivots[0], other.direction)
                    if col.block_reason(alt) is None:
                        mv, p = alt, other
                        stats.reversals += 1
        if mv is not None and run.tabu_hit(mv):
            mv = None
            stats.tabu_stops += 1
        if mv is None:
            holds.skip.add(mover)
            stats.skips += 1
            continue
        run.record(mv)
        holds.moved(mover, run)
        prev = (mover, p.direction)
    params = {
        "light_noise": light_noise,
        "max_moves": max_moves,
        "convergence_radius": convergence_radius,
        "recover": recover,
        "watch": asdict(watch),
    }
    return _result("faf0", params, seed, run, gave_up)


# --------------------------------------------------------------------- faf1
def plan_faf1(
    scenario: Scenario,
    seed: int = 0,
    variant: str = "stochastic",
    light_noise: float = 0.0,
    max_moves: int = 5000,
    convergence_radius: float = CONVERGENCE_RADIUS,
    random_move_prob: float = 0.2,
    toggle_prob: float = 0.5,
    recover: bool = True,
    watch: WatchParams | Mapping[str, Any] | None = None,
    physics: str | SuccessTable | None = None,
) -> PlanResult:
    """faf1 (paper 5.3) and its obstacle variants faf1_i (``"i"``), faf1_ii (``"ii"``), stochastic faf1.

    Plans a leg (steps 1-4) for the darkest movable module and executes it until the mover
    arrives, the leg's projected moves are done, an obstacle stops it (faf1_ii) or it is blocked.
    See the module docstring for the variant rules, and for what ``recover`` adds in clutter
    (obstacle-aware docking, holding a blocked module, escapes from jams); ``recover=False`` with
    ``watch=WatchParams(break_cycles=False, stall_moves=0)`` is the paper's controller as published.
    ``physics`` (not in the paper): a profile name or :class:`planners.move_success.SuccessTable`;
    step 4 then weighs the two sequences by predicted physical success (:func:`choose`); None is
    the paper's step 4.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown faf1 variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    table = as_table(physics)
    watch = as_watch(watch)
    rng = np.random.default_rng(seed)
    goal = np.asarray(scenario.goal, dtype=float)
    light = LightModel(noise_std=light_noise)
    run = _Run(Trace(scenario.collective()), goal, convergence_radius, max_moves, RunMonitor(watch, goal))
    col, stats = run.col, run.stats
    arrival_radius = ARRIVAL_FACTOR * BOT_DIAM * math.sqrt(col.n)
    holds = _Holds()

    def brightest_now() -> int:
        return int(np.argmax(_readings(col, goal, light, rng)))

    one_reach = False
    gave_up: str | None = None
    stochastic = variant == "stochastic"
    while not run.done():
        gave_up = run.stop_check() or _break_cycle(run, watch, holds, brightest_now if recover else None)
        if gave_up is not None:
            break
        lum = _readings(col, goal, light, rng)
        pick = darkest_movable(col, np.argsort(lum, kind="stable"), holds.all())
        if pick is None and recover and holds.release():
            continue  # only held modules can move: let them (recovery)
        jam_escape = pick is None and recover and bool(holds.skip) and run.monitor.escape_allowed()
        if jam_escape and _search_escape(run, int(np.argmax(lum))):
            # Every module is immobile or has no useful path: with recovery, a search escape first.
            holds.skip.clear()
            continue
        if pick is None and (stochastic and random_move_prob > 0 or jam_escape):
            # Every module is immobile or has no useful path. The stochastic variant's random move
            # is the only way on (the paper's deterministic variants give up here); with recovery
            # every variant makes one when the search escape found nothing (the same jam escape).
            rmv = random_cw_move(col, rng, exclude=-1, ok=run.allowed)
            if rmv is not None and (stochastic or jam_escape):
                run.record(rmv)
                if stochastic:
                    stats.forced_random_moves += 1
                else:
                    stats.escape_moves += 1
                holds.skip.clear()
                continue
        if pick is None and recover and watch.tabu and run.monitor.tabu:
            # Boxed in by tabu states (no move outside them helps): the tabu escape's aspiration
            # search may pass through them (issue 33); its gave_up text if even that finds nothing.
            t0 = time.monotonic()
            gave_up = _tabu_escape(run, com_distance(col, goal) + watch.min_gain_R)
            run.escape_times.append(time.monotonic() - t0)
            holds.skip.clear()
            if gave_up is None:
                continue
            break
        if pick is None:
            tried = f", {run.monitor.escapes} escapes tried" if recover and run.monitor.escapes else ""
            gave_up = stop_reason(
                "stuck", f"no module can move (every module is immobile or has no useful path{tried})"
            )
            break
        mover, moves = pick
        if stochastic and rng.random() < random_move_prob:
            rmv = random_cw_move(col, rng, exclude=mover, ok=run.allowed)
            if rmv is not None:
                run.record(rmv)
                stats.random_moves += 1
                holds.moved(rmv.module, run)
                continue
        tgt = choose_target(col, lum, mover, goal, obstacle_aware=recover)
        if tgt is None:
            holds.skip.add(mover)
            stats.skips += 1
            continue
        target, tc = tgt
        touch_point = col.centers[target] + R * UNIT[tc]
        if not one_reach and float(np.hypot(*(touch_point - goal))) <= GOAL_REACHED_DIST:
            one_reach = True
            stats.one_bot_reach_at = len(run.trace.moves)
        stats.legs += 1
        weigh = None if table is None else LegWeigher(table, col, mover)
        # With recovery in clutter the sequences are projected seeing obstacles, so that one an
        # obstacle intercepts ranks after a free one (issue 33; faf0's rule): taking the shorter
        # sequence into an obstacle hooked TS4 chains round it (docs/results_kinematic.md).
        see = recover and len(col.obstacles) > 0
        choice = choose(plan_sequences(col, mover, moves, target, tc, detect_obstacles=see), rng, weigh=weigh)
        if choice is None:
            holds.skip.add(mover)
            stats.skips += 1
            continue
        stats.partial += choice.partial
        made, obstacle = _execute_leg(
            run, mover, choice, target, tc, touch_point, one_reach, arrival_radius, variant, rng, toggle_prob, see
        )
        if made:
            holds.moved(mover, run)
        else:
            holds.skip.add(mover)
            stats.skips += 1
        if recover and obstacle is not None and run.cycle is None and not run.done():
            # Blocked by an obstacle (after the variant's own rule). Re-target the mover to the most
            # advanced docking point it can reach around the obstacle; if there is none, hold it
            # until another module has moved (the paper's "move another module", made to stick).
            if obstacle in col.obstacles.enclosed_by(col.centers):
                stats.engulfed += 1
            detour = _detour(col, mover, lum, goal)
            if detour is not None:
                stats.detours += 1
                dt, dk = detour.projection.target, detour.projection.target_connector
                made, obstacle = _execute_leg(
                    run,
                    mover,
                    detour,
                    dt,
                    dk,
                    col.centers[dt] + R * UNIT[dk],
                    one_reach,
                    arrival_radius,
                    variant,
                    rng,
                    toggle_prob,
                    see,
                )
                if made:
                    holds.moved(mover, run)
            if obstacle is not None or detour is None:
                holds.blocked.add(mover)
                stats.blocked_holds += 1
    params = {
        "variant": variant,
        "light_noise": light_noise,
        "max_moves": max_moves,
        "convergence_radius": convergence_radius,
        "random_move_prob": random_move_prob,
        "toggle_prob": toggle_prob,
        "recover": recover,
        "watch": asdict(watch),
    }
    if table is not None:
        params["physics"] = table.profile  # only when given: default plans are unchanged
    return _result("faf1", params, seed, run, gave_up)


SLOT_GAP: float = 2 * R
"""Recovery in clutter: an obstacle closer than this to a module's disc leaves no room for another
module to pass between them (a module's diameter, 2R)."""


def in_slot(col: Collective, center: np.ndarray) -> bool:
    """Whether a module at ``center`` would sit in a slot: two obstacles on opposite sides of it
    (the directions to their nearest points more than 90 degrees apart), each closer than
    :data:`SLOT_GAP` to its disc. No other module can pass it there on either side, so a chain
    threaded through it can only be followed through the slot itself (issue 33: the TS4 chains
    that ended wedged round an obstacle had a module there)."""
    rel = [q - center for q in col.obstacles.nearest_points(center, R + SLOT_GAP)]
    return any(float(a @ b) < 0 for i, a in enumerate(rel) for b in rel[i + 1 :])


DETOUR_TARGETS: int = 8
"""Recovery: docking points (one per module, brightest first) a blocked mover may be re-targeted to."""

DETOUR_GAIN: float = 0.5
"""Recovery: a detour must bring the mover at least this much closer to the goal (R units)."""


def _detour(col: Collective, mover: int, lum: np.ndarray, goal: np.ndarray) -> Choice | None:
    """Recovery: a leg for a blocked ``mover`` to the most advanced docking point it can reach.

    Candidates are the best obstacle-free connector of each of the ``DETOUR_TARGETS`` brightest
    modules (brightest first), kept when docking there brings the mover ``DETOUR_GAIN`` closer to
    the goal. Each is projected both ways with obstacle detection (paper step 2: "identify
    external obstacles"); the first candidate with a sequence that reaches its docking point and
    meets no obstacle on the way is taken. None: no such detour (the mover is held).
    """
    moves = col.moves_of(mover)
    if not moves:
        return None
    here = float(np.hypot(*(col.centers[mover] - goal)))
    tried = 0
    for t in np.argsort(-lum, kind="stable"):
        t = int(t)
        if t == mover:
            continue
        if tried >= DETOUR_TARGETS:
            break
        tried += 1
        k = target_connector(col, t, goal, mover, obstacle_aware=True)
        if k is None:
            continue
        dock = col.centers[t] + 2 * R * UNIT[k]
        if float(np.hypot(*(dock - goal))) > here - DETOUR_GAIN:
            continue
        projs = plan_sequences(col, mover, moves, t, k, detect_obstacles=True)
        ok = [p for p in (projs[CW], projs[CCW]) if p is not None and p.reached and p.obstacle_step is None]
        if ok:
            best = min(ok, key=lambda p: (p.best_step, p.direction))
            return Choice(best, best.best_step)
    return None


def _blocking_obstacle(col: Collective, mv: Move) -> int | None:
    """The obstacle that blocks ``mv`` along its swept path, if an obstacle is what blocks it."""
    if not len(col.obstacles) or col.pivot_connector(mv.pivot, mv.module) is None:
        return None
    a0, a1 = col._arc(mv)
    return col.obstacles.blocks_sweep(col.centers[mv.pivot], a0, a1)


def _execute_leg(
    run: _Run,
    mover: int,
    choice: Choice,
    target: int,
    tc: int,
    touch_point: np.ndarray,
    one_reach: bool,
    arrival_radius: float,
    variant: str,
    rng: np.random.Generator,
    toggle_prob: float,
    slots: bool = False,
) -> tuple[int, int | None]:
    """Move ``mover`` along the chosen projection until it arrives or stops.

    Returns the moves made and the obstacle that stopped the leg for good (None: not stopped by
    an obstacle). A leg also ends at once when a move closes a live-lock cycle (unless the run
    only watches cycles, ``WatchParams.break_cycles`` False), and, with ``slots`` (recovery in
    clutter), before a move that would put the mover in a slot (:func:`in_slot`).
    """
    col, stats = run.col, run.stats
    proj, steps = choice.projection, choice.steps
    made = 0
    reversed_once = False
    idx = 0
    while idx < steps:
        if run.out_of_moves() or run.done() or (run.cycle is not None and run.monitor.params.break_cycles):
            return made, None
        mv = Move(mover, proj.pivots[idx], proj.direction)
        if col.block_reason(mv) is not None:
            # The direction is blocked: faf1_i reverses once, faf1_ii stops (stochastic: coin).
            obstacle = _blocking_obstacle(col, mv)
            mode = variant if variant != "stochastic" else ("i" if rng.random() < toggle_prob else "ii")
            if mode == "ii" or reversed_once:
                stats.blocked_stops += 1
                return made, obstacle
            reversed_once = True
            stats.reversals += 1
            nxt = _replan_direction(col, mover, -proj.direction, target, tc)
            if nxt is None:
                stats.blocked_stops += 1
                return made, obstacle
            proj, steps, idx = nxt, nxt.best_step, 0
            continue
        if run.tabu_hit(mv):
            stats.tabu_stops += 1
            return made, None
        if slots and in_slot(col, col.projected_center(mv)):
            stats.slot_stops += 1
            return made, None
        run.record(mv)
        made += 1
        idx += 1
        if col.nb[target, tc] == mover:
            return made, None
        if one_reach and float(np.hypot(*(col.centers[mover] - touch_point))) <= arrival_radius:
            return made, None
    return made, None


def _replan_direction(col: Collective, mover: int, direction: int, target: int, tc: int) -> Projection | None:
    """Steps 2-3 for one direction from the mover's current position (faf1_i's reversal)."""
    moves = [mv for mv in col.moves_of(mover) if mv.direction == direction]
    if not moves:
        return None
    projs = plan_sequences(col, mover, moves, target, tc)
    p = projs[direction]
    if p is None or p.untenable or p.best_step == 0:
        return None
    return p


__all__ = [
    "VARIANTS",
    "choose",
    "choose_target",
    "darkest_movable",
    "in_slot",
    "plan_faf0",
    "plan_faf1",
    "plan_sequences",
    "random_cw_move",
    "target_connector",
]

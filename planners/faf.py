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

Every random choice (ties, toggles, random moves, light noise) comes from
``np.random.default_rng(seed)``: plans are deterministic per seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .geometry import BOT_DIAM, R, UNIT
from .perimeter import FrozenRest, Projection, perimeter_trace, project_pair
from .plan import CONVERGENCE_RADIUS, PlanResult, Trace, converged
from .scenarios import Scenario
from .sensing import LightModel, module_intensities
from .world import CCW, CW, FREE, Collective, Move

VARIANTS = ("stochastic", "i", "ii")
GOAL_REACHED_DIST: float = 0.99
"""SPEC 6.7: a module has reached the goal when B's target connector is this close to it (R)."""

ARRIVAL_FACTOR: float = 0.75
"""SPEC 6.7: after that, a mover arrives inside ``ARRIVAL_FACTOR * botDiam * sqrt(N)`` of ``c_G``."""


# ----------------------------------------------------------------- step 1
def target_connector(col: Collective, module: int, goal: np.ndarray, mover: int) -> int | None:
    """``module``'s connector closest to the goal that is free (or held by the mover); None if all are taken."""
    pts = col.centers[module] + R * UNIT
    for k in np.argsort(np.hypot(*(pts - goal).T), kind="stable"):
        if col.nb[module, k] in (FREE, mover):
            return int(k)
    return None


def choose_target(col: Collective, lum: np.ndarray, mover: int, goal: np.ndarray) -> tuple[int, int] | None:
    """The intermediate goal (brightest module other than the mover) and its connector c_G."""
    for t in np.argsort(-lum, kind="stable"):
        t = int(t)
        if t == mover:
            continue
        k = target_connector(col, t, goal, mover)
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
def plan_sequences(col: Collective, mover: int, moves: list[Move], target: int, tc: int,
                   detect_obstacles: bool = False) -> dict[int, Projection | None]:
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


def shorter(projs: dict[int, Projection | None], rng: np.random.Generator, prefer: int | None = None) -> Projection | None:
    """The better tenable sequence (step 4); exact ties go to ``prefer`` or a fair coin.

    Sequences projected with obstacle detection rank an intercepted one after a free one.
    """
    cands = [p for p in (projs[CW], projs[CCW]) if p is not None and not p.untenable]
    if not cands:
        return None
    if len(cands) == 1:
        return cands[0]
    a, b = cands
    ka, kb = (a.obstructed, *a.key()), (b.obstructed, *b.key())
    if ka == kb:
        if prefer in (CW, CCW):
            return projs[prefer]
        return a if rng.random() < 0.5 else b
    return a if ka < kb else b


def choose(projs: dict[int, Projection | None], rng: np.random.Generator, prefer: int | None = None) -> Choice | None:
    """Step 4: the shorter tenable sequence; None means: move another module.

    If both sequences are untenable (the projection wedges between modules, frequent in the
    chain-like TS2 configurations), the mover goes as close to ``c_G`` as the better projection
    gets, when that is closer than where it is (the paper leaves this case open; skipping the
    module instead stalls many collectives).
    """
    win = shorter(projs, rng, prefer)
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
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "extra"} | self.extra


def _readings(col: Collective, goal: np.ndarray, light: LightModel, rng: np.random.Generator) -> np.ndarray:
    return module_intensities(col.centers, goal, light, rng if light.noise_std > 0 else None)


def _record(trace: Trace, move: Move) -> None:
    """Apply a move already checked legal, and record it."""
    trace.col.apply(move, check=False)
    trace.moves.append(move)
    trace.centers.append(trace.col.centers.copy())


def random_cw_move(col: Collective, rng: np.random.Generator, exclude: int) -> Move | None:
    """A uniformly random module (not ``exclude``) that can move CW, and its first CW move.

    The first module of a random permutation with a legal CW move is uniform over those modules;
    if no module can move CW, the first movable one makes its first legal move.
    """
    fallback: Move | None = None
    for i in rng.permutation(col.n):
        i = int(i)
        if i == exclude:
            continue
        moves = col.moves_of(i)
        for mv in moves:
            if mv.direction == CW:
                return mv
        if moves and fallback is None:
            fallback = moves[0]
    return fallback


def _result(name: str, params: dict, seed: int, trace: Trace, goal: np.ndarray, radius: float,
            gave_up: str | None, stats: _Stats) -> PlanResult:
    done = converged(trace.col, goal, radius)
    return PlanResult(planner=name, params=params, seed=seed, converged=done, moves=trace.moves,
                      centers=trace.centers, gave_up=None if done else gave_up, stats=stats.as_dict())


# --------------------------------------------------------------------- faf0
def plan_faf0(scenario: Scenario, seed: int = 0, light_noise: float = 0.0, max_moves: int = 5000,
              convergence_radius: float = CONVERGENCE_RADIUS) -> PlanResult:
    """faf0 (paper 5.3): re-plan steps 1-4 before every single move.

    Exact ties between the two sequences keep the previous direction while the same module stays
    the mover (the original keeps it unconditionally, SPEC 6.6). Because faf0 re-plans at every
    step, it must see obstacles while planning (otherwise it steps away from a blocked way and
    straight back): its projections detect obstacles and a sequence intercepted before its end
    ranks after a free one, as faf1_i's "take the opposite way". If the first move of the chosen
    sequence is blocked anyway, the other way is tried; if both are, the next module moves.
    """
    rng = np.random.default_rng(seed)
    goal = np.asarray(scenario.goal, dtype=float)
    light = LightModel(noise_std=light_noise)
    trace = Trace(scenario.collective())
    col = trace.col
    stats = _Stats()
    skip: set[int] = set()
    prev: tuple[int, int] | None = None
    gave_up: str | None = None
    while not converged(col, goal, convergence_radius):
        if len(trace.moves) >= max_moves:
            gave_up = f"max_moves ({max_moves}) reached"
            break
        lum = _readings(col, goal, light, rng)
        pick = darkest_movable(col, np.argsort(lum, kind="stable"), skip)
        if pick is None:
            gave_up = "no module can move (every module is immobile or has no useful path)"
            break
        mover, moves = pick
        tgt = choose_target(col, lum, mover, goal)
        if tgt is None:
            skip.add(mover)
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
        if mv is None:
            skip.add(mover)
            stats.skips += 1
            continue
        _record(trace, mv)
        skip.clear()
        prev = (mover, p.direction)
    params = {"light_noise": light_noise, "max_moves": max_moves, "convergence_radius": convergence_radius}
    return _result("faf0", params, seed, trace, goal, convergence_radius, gave_up, stats)


# --------------------------------------------------------------------- faf1
def plan_faf1(scenario: Scenario, seed: int = 0, variant: str = "stochastic", light_noise: float = 0.0,
              max_moves: int = 5000, convergence_radius: float = CONVERGENCE_RADIUS,
              random_move_prob: float = 0.2, toggle_prob: float = 0.5) -> PlanResult:
    """faf1 (paper 5.3) and its obstacle variants faf1_i (``"i"``), faf1_ii (``"ii"``), stochastic faf1.

    Plans a leg (steps 1-4) for the darkest movable module and executes it until the mover
    arrives, the leg's projected moves are done, an obstacle stops it (faf1_ii) or it is blocked.
    See the module docstring for the variant rules.
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown faf1 variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    rng = np.random.default_rng(seed)
    goal = np.asarray(scenario.goal, dtype=float)
    light = LightModel(noise_std=light_noise)
    trace = Trace(scenario.collective())
    col = trace.col
    n = col.n
    arrival_radius = ARRIVAL_FACTOR * BOT_DIAM * math.sqrt(n)
    stats = _Stats()
    skip: set[int] = set()
    one_reach = False
    gave_up: str | None = None
    stochastic = variant == "stochastic"

    def done() -> bool:
        return converged(col, goal, convergence_radius)

    while not done():
        if len(trace.moves) >= max_moves:
            gave_up = f"max_moves ({max_moves}) reached"
            break
        lum = _readings(col, goal, light, rng)
        pick = darkest_movable(col, np.argsort(lum, kind="stable"), skip)
        if pick is None and stochastic and random_move_prob > 0:
            # Every module is immobile or has no useful path: the stochastic variant's random
            # move is the only way on (the deterministic variants give up here).
            rmv = random_cw_move(col, rng, exclude=-1)
            if rmv is not None:
                _record(trace, rmv)
                stats.forced_random_moves += 1
                skip.clear()
                continue
        if pick is None:
            gave_up = "no module can move (every module is immobile or has no useful path)"
            break
        mover, moves = pick
        if stochastic and rng.random() < random_move_prob:
            rmv = random_cw_move(col, rng, exclude=mover)
            if rmv is not None:
                _record(trace, rmv)
                stats.random_moves += 1
                skip.clear()
                continue
        tgt = choose_target(col, lum, mover, goal)
        if tgt is None:
            skip.add(mover)
            stats.skips += 1
            continue
        target, tc = tgt
        touch_point = col.centers[target] + R * UNIT[tc]
        if not one_reach and float(np.hypot(*(touch_point - goal))) <= GOAL_REACHED_DIST:
            one_reach = True
            stats.one_bot_reach_at = len(trace.moves)
        stats.legs += 1
        choice = choose(plan_sequences(col, mover, moves, target, tc), rng)
        if choice is None:
            skip.add(mover)
            stats.skips += 1
            continue
        stats.partial += choice.partial
        made = _execute_leg(trace, mover, choice, target, tc, touch_point, one_reach, arrival_radius, variant,
                            rng, toggle_prob, max_moves, done, stats)
        if made:
            skip.clear()
        else:
            skip.add(mover)
            stats.skips += 1
    params = {"variant": variant, "light_noise": light_noise, "max_moves": max_moves,
              "convergence_radius": convergence_radius, "random_move_prob": random_move_prob,
              "toggle_prob": toggle_prob}
    return _result("faf1", params, seed, trace, goal, convergence_radius, gave_up, stats)


def _execute_leg(trace: Trace, mover: int, choice: Choice, target: int, tc: int, touch_point: np.ndarray,
                 one_reach: bool, arrival_radius: float, variant: str, rng: np.random.Generator,
                 toggle_prob: float, max_moves: int, done, stats: _Stats) -> int:
    """Move ``mover`` along the chosen projection until it arrives or stops; returns the moves made."""
    col = trace.col
    proj, steps = choice.projection, choice.steps
    made = 0
    reversed_once = False
    idx = 0
    while idx < steps:
        if len(trace.moves) >= max_moves or done():
            return made
        mv = Move(mover, proj.pivots[idx], proj.direction)
        if col.block_reason(mv) is not None:
            # The direction is blocked: faf1_i reverses once, faf1_ii stops (stochastic: coin).
            mode = variant if variant != "stochastic" else ("i" if rng.random() < toggle_prob else "ii")
            if mode == "ii" or reversed_once:
                stats.blocked_stops += 1
                return made
            reversed_once = True
            stats.reversals += 1
            nxt = _replan_direction(col, mover, -proj.direction, target, tc)
            if nxt is None:
                stats.blocked_stops += 1
                return made
            proj, steps, idx = nxt, nxt.best_step, 0
            continue
        _record(trace, mv)
        made += 1
        idx += 1
        if col.nb[target, tc] == mover:
            return made
        if one_reach and float(np.hypot(*(col.centers[mover] - touch_point))) <= arrival_radius:
            return made
    return made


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


__all__ = ["VARIANTS", "choose", "choose_target", "darkest_movable", "plan_faf0", "plan_faf1", "plan_sequences",
           "random_cw_move", "target_connector"]

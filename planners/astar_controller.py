"""The A* search-based on-board controller (paper section 5.2; the original's ``CenA``, SPEC 6.4).

The collective repeatedly

1. senses which module is brightest (closest to the light; :func:`planners.sensing.brightest`,
   optionally with seeded noise) and takes that module's centre as the *intermediate goal*;
2. plans with A* (:func:`planners.astar.astar`) toward the intermediate goal with the heuristic
   h2 = C h1 = C * 4 N D_COM / botDiam (paper section 5.2; scaling as in SPEC 6.1) plus the
   redundancy penalty P of Eq. 4-5 (``alpha``), the brightest module frozen (never moved, as the
   original does);
3. executes the plan and re-plans ("re-plan loop") until the global test
   |COM - goal| <= ``convergence_radius`` holds.

Choices (paper vs. original code, SPEC 6.4 and 8.1; see docs/results_astar_controller.md):

* **Inner convergence** (end of one A* call): COM within ``inner_radius`` = 2R of the
  intermediate goal, the paper's convergence test of section 5.1. The original uses botDiam
  (1.981 R); the difference is below one percent.
* **Global convergence** is tested after every executed move, and the run stops at the first
  state within ``convergence_radius`` (default 2R, as section 5.2 states; pass 4.0 for the "within
  4R" variant of Fig. 11 and of the original's effective botDiam^2 threshold). The original tests
  only after a whole plan has been executed.
* **Live lock** (paper section 5.2, Fig. 10C): whenever one planning call converges on the
  intermediate goal after moving just one module, a random movable module other than the one just
  moved makes one random legal step. This follows the paper; the original counts one-move plans
  cumulatively and acts only on the second one, and then takes the first legal connector (CW on
  ties) instead of a random move.
* **State cap** (paper section 5: ~7,000 states; SPEC 6.4: per planning call). The unit is
  explicit (``cap_on``, :data:`planners.astar.CONTROLLER_CAP_ON`): evaluated states per call, as
  SPEC 6.4 suggests (the paper's "expanded states" would let one call generate some twenty times
  more, see docs/results_kinematic.md). When one A* call exceeds ``state_cap`` states, the
  controller executes the partial path to the best state the search found (smallest COM +
  farthest-module distance to the intermediate goal, which is what the original returns when it
  gives up) and counts a ``capped_call``; the move index of the first capped call is recorded, so
  "converged within the allotted states" (the paper's Fig. 10A criterion, where such a run is
  aborted) is ``converged and capped_calls == 0``. If the partial path is empty, a random step as
  for live lock is taken instead (counted as ``stuck_moves``). The same happens when a call
  exhausts the whole search space (with the intermediate-goal module frozen, the reachable
  configurations can be few and none within the inner radius; counted as ``exhausted_calls``).
* **Live-lock cycles** (not in the paper; :mod:`planners.progress`). The paper's random step does
  not break every live lock (a chain whose two ends alone can move, its COM within 2R of the frozen
  brightest module: each random step is undone by the next one-move plan). The controller watches
  the configurations it passes through; one that recurs ``watch.revisits`` times closes a cycle.
  Its escape is a *look-ahead* intermediate goal: the target moves ``2R`` further out, beyond the
  brightest module along its connector closest to the light (the connector faf's c_G uses), once
  more for every further cycle while the same module stays the brightest, so that plans must move
  modules past it. The look-ahead is dropped when another module becomes the brightest. After
  ``watch.max_escapes`` escapes one more cycle ends the run as "live-lock".
* The run stops with a one-line ``gave_up`` (its category first, :data:`planners.progress.STOP_KINDS`):
  "move cap" after ``max_moves`` moves, "state cap" once its planning calls together have
  evaluated ``run_state_budget`` states, "no progress" after ``watch.stall_moves`` moves without
  the COM getting ``watch.min_gain_R`` closer to the goal, "stuck" when no module can move.
* ``evaluated_states`` is the sum over all planning calls; ``effective_branching`` is ``None``
  (b* is an Oracle metric, SPEC 6.8); the per-call values are in ``stats``.

Every random choice draws from ``np.random.default_rng(seed)``: the run is deterministic per seed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from collections.abc import Set as AbstractSet
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np

from .astar import CONTROLLER_CAP_ON, CONTROLLER_STATE_CAP, SearchResult, astar, h_com
from .geometry import UNIT, R
from .move_success import SuccessTable, as_table
from .plan import (
    CONVERGENCE_RADIUS,
    PlanResult,
    Trace,
    com_distance,
    effective_branching_factor,
)
from .progress import RunMonitor, WatchParams, as_watch, cap_reason, stop_reason
from .scenarios import Scenario
from .sensing import LightModel, brightest
from .world import Collective, Move

DEFAULT_C: float = 0.7
"""The paper's best heuristic scale (section 5.2, Fig. 10A)."""

INNER_RADIUS: float = CONVERGENCE_RADIUS
"""Inner convergence: COM within 2R of the intermediate goal (the original: botDiam)."""

RUN_STATE_BUDGET: int = 500_000
"""Evaluated states all planning calls of one run may use together (about 50 times the median of
a TS2 run, Fig. 10A); then the run stops as "state cap"."""

LOOKAHEAD_STEP: float = 2 * R
"""How much further out the intermediate goal moves at each live-lock escape."""


@dataclass
class _RunLog:
    """Book-keeping of one controller run (turned into ``PlanResult.stats``)."""

    replans: int = 0
    livelock_moves: int = 0
    capped_calls: int = 0
    stuck_moves: int = 0
    exhausted_calls: int = 0
    """Calls whose whole search space (the frozen module held still) held no goal state."""
    lookahead_escapes: int = 0
    """Live-lock escapes: the intermediate goal moved further out after a detected cycle."""
    first_cap_move: int | None = None
    livelock_at: list[int] = field(default_factory=list)
    """Indices (into the move list) of the live-lock escape moves."""
    evaluated_per_call: list[int] = field(default_factory=list)
    moves_per_call: list[int] = field(default_factory=list)
    found_per_call: list[bool] = field(default_factory=list)
    target_per_call: list[int] = field(default_factory=list)
    b_star_per_call: list[float | None] = field(default_factory=list)
    connections: list[float] = field(default_factory=list)
    """Occupied connectors / N of every plan state, the initial state included (SPEC 6.8)."""

    def stats(self) -> dict[str, Any]:
        return {
            "replans": self.replans,
            "livelock_moves": self.livelock_moves,
            "capped_calls": self.capped_calls,
            "stuck_moves": self.stuck_moves,
            "exhausted_calls": self.exhausted_calls,
            "lookahead_escapes": self.lookahead_escapes,
            "first_cap_move": self.first_cap_move,
            "livelock_at": self.livelock_at,
            "evaluated_per_call": self.evaluated_per_call,
            "moves_per_call": self.moves_per_call,
            "found_per_call": self.found_per_call,
            "target_per_call": self.target_per_call,
            "b_star_per_call": self.b_star_per_call,
            "mean_connections": float(np.mean(self.connections)) if self.connections else None,
        }


def connections_per_module(col: Collective) -> float:
    """Total occupied connectors divided by N (the per-state quantity of paper Fig. 11B, SPEC 6.8)."""
    return float(col.degrees().sum()) / col.n


def mean_connections(scenario: Scenario, moves: list[Move]) -> float:
    """Mean over plan states (initial state included) of occupied connectors / N (Fig. 11B)."""
    col = scenario.collective()
    values = [connections_per_module(col)]
    for mv in moves:
        col.apply(mv, check=False)
        values.append(connections_per_module(col))
    return float(np.mean(values))


def random_step(
    col: Collective,
    rng: np.random.Generator,
    exclude: int | None,
    ok: Callable[[Move], bool] | None = None,
) -> Move | None:
    """The live-lock escape of section 5.2: one random legal step of a random module != ``exclude``.

    The module is drawn uniformly among those with at least one legal move, then the move
    uniformly among its legal moves. Falls back to ``exclude`` itself if it is the only movable
    module; None if nothing can move. ``ok`` (tabu mode, issue 33): only the moves it accepts
    count (None: every legal move).
    """

    def moves(i: int) -> list[Move]:
        out = col.moves_of(i)
        return out if ok is None else [mv for mv in out if ok(mv)]

    movable = [i for i in range(col.n) if i != exclude and moves(i)]
    if not movable:
        movable = [i for i in range(col.n) if moves(i)]
        if not movable:
            return None
    module = movable[int(rng.integers(len(movable)))]
    options = moves(module)
    return options[int(rng.integers(len(options)))]


def intermediate_goal(col: Collective, lead: int, goal: np.ndarray, lookahead: int) -> np.ndarray:
    """The brightest module's centre, moved ``lookahead`` times ``LOOKAHEAD_STEP`` toward the light.

    The direction is that of the module's connector closest to the light (12 directions), what a
    module senses; ``lookahead`` 0 is the paper's intermediate goal.
    """
    centre = col.centers[lead]
    if lookahead <= 0:
        return centre.copy()
    k = int(np.argmin(np.hypot(*(centre + R * UNIT - goal).T)))
    return centre + lookahead * LOOKAHEAD_STEP * UNIT[k]


def plan_step(
    col: Collective,
    target: np.ndarray,
    frozen: int | None,
    C: float,
    alpha: float,
    state_cap: int,
    inner_radius: float = INNER_RADIUS,
    cap_on: str = "evaluated",
    step_cost: Callable[[Collective, Move], float] | None = None,
    avoid: AbstractSet[bytes] = frozenset(),
    deadline: float | None = None,
) -> SearchResult:
    """One planning call: A* with h2 = C h1 toward ``target``, module ``frozen`` held still (None: none);
    ``step_cost``: the cost of a move (None: 1, the paper's); ``avoid``: tabu configurations never
    entered and ``deadline``: a wall-time bound (issue 33, :func:`planners.astar.astar`)."""

    def is_goal(centers: np.ndarray) -> bool:
        return float(np.hypot(*(centers.mean(axis=0) - target))) <= inner_radius

    return astar(
        col.copy(),
        target,
        partial(h_com, scale=C),
        is_goal,
        alpha=alpha,
        state_cap=state_cap,
        frozen=frozenset() if frozen is None else frozenset({frozen}),
        cap_on=cap_on,
        step_cost=step_cost,
        avoid=avoid,
        deadline=deadline,
    )


def plan_astar_controller(
    scenario: Scenario,
    seed: int = 0,
    C: float = DEFAULT_C,
    alpha: float = 0.0,
    state_cap: int = CONTROLLER_STATE_CAP,
    cap_on: str = CONTROLLER_CAP_ON,
    convergence_radius: float = CONVERGENCE_RADIUS,
    light_noise: float = 0.0,
    max_moves: int = 2000,
    inner_radius: float = INNER_RADIUS,
    run_state_budget: int | None = RUN_STATE_BUDGET,
    watch: WatchParams | Mapping[str, Any] | None = None,
    physics: str | SuccessTable | None = None,
) -> PlanResult:
    """Run the A* search-based controller of paper section 5.2 on ``scenario``.

    Args:
        C: heuristic scale of h2 = C N D_COM (paper 5.2; 0.7 is the paper's choice).
        alpha: redundancy penalty coefficient (Eq. 4-5).
        state_cap: state budget of each planning call, counted in ``cap_on`` units.
        cap_on: ``"evaluated"`` (generated) or ``"expanded"`` states (see docs/results_kinematic.md).
        convergence_radius: global stop, |COM - goal| <= this (R units; 2R per 5.2, 4R for Fig. 11).
        light_noise: std of the Gaussian noise on each light reading (relative; 0 = noise free).
        max_moves: give up after this many executed moves.
        inner_radius: convergence radius of one planning call around the intermediate goal.
        run_state_budget: evaluated states of all planning calls together after which the run stops
            (None: no such budget).
        watch: live-lock and stall watch (:class:`planners.progress.WatchParams`);
            ``WatchParams(break_cycles=False, stall_moves=0)`` is the paper's controller as published.
        physics: not in the paper: a profile name or :class:`planners.move_success.SuccessTable`;
            each move's A* step cost is then its expected physical attempts 1/p
            (:mod:`planners.move_success` says why 1/p); None: cost 1 per move, the paper's.
    """
    table = as_table(physics)
    step_cost = None if table is None else table.step_cost()
    watch = as_watch(watch)
    rng = np.random.default_rng(seed)
    light = LightModel(noise_std=light_noise)
    goal = np.asarray(scenario.goal, dtype=float)
    trace = Trace(scenario.collective())
    col = trace.col
    log = _RunLog(connections=[connections_per_module(col)])
    monitor = RunMonitor(watch, goal)
    # A* is deterministic in (configuration, frozen module, target): repeated calls from the same
    # state (live lock, exhausted searches) are answered from this per-run memo. It only saves
    # simulation time; the collective itself has no memory, so evaluated states are counted as if
    # recomputed.
    memo: dict[tuple[bytes, int, int, int], SearchResult] = {}
    gave_up: str | None = None
    total_evaluated = 0
    lookahead, lookahead_lead = 0, -1
    cycle = None

    def execute(mv: Move) -> bool:
        """Execute one move; True when the global test now holds."""
        nonlocal cycle
        trace.step(mv)
        log.connections.append(connections_per_module(col))
        cycle = monitor.observe(col.state_key(), col.centers, len(trace.moves)) or cycle
        return com_distance(col, goal) <= convergence_radius

    def enters_tabu(mv: Move) -> bool:
        """Tabu mode (issue 33): whether ``mv`` would enter a tabu configuration."""
        if not monitor.tabu:
            return False
        child = col.centers.copy()
        child[mv.module] = col.projected_center(mv)
        return monitor.is_tabu(child)

    done = com_distance(col, goal) <= convergence_radius
    while not done:
        n_moves = len(trace.moves)
        if n_moves >= max_moves:
            gave_up = cap_reason(max_moves, monitor, com_distance(col, goal))
            break
        if run_state_budget is not None and total_evaluated >= run_state_budget:
            gave_up = stop_reason(
                "state cap",
                f"{total_evaluated} states evaluated in {log.replans} planning "
                f"calls (budget {run_state_budget}), "
                f"{com_distance(col, goal):.2f} R from the goal",
            )
            break
        if monitor.stalled(n_moves):
            gave_up = monitor.stall_reason(n_moves)
            break
        if monitor.out_of_time():
            gave_up = monitor.time_reason(n_moves, com_distance(col, goal))
            break
        if monitor.tabu_full():
            gave_up = monitor.tabu_reason()
            break
        lead = brightest(col.centers, goal, light, rng)
        if lead != lookahead_lead:
            lookahead, lookahead_lead = 0, lead
        if cycle is not None and watch.break_cycles:
            if not monitor.escape_allowed():
                gave_up = monitor.livelock_reason()
                break
            lookahead += 1
            log.lookahead_escapes += 1
        cycle = None
        target = intermediate_goal(col, lead, goal, lookahead)
        key = (col.centers.tobytes(), lead, lookahead, len(monitor.tabu))
        if key not in memo:
            memo[key] = plan_step(
                col,
                target,
                lead,
                C,
                alpha,
                state_cap,
                inner_radius,
                cap_on,
                step_cost,
                avoid=monitor.tabu,
                deadline=monitor.deadline(),
            )
        res = memo[key]
        log.replans += 1
        total_evaluated += res.evaluated_states
        log.evaluated_per_call.append(res.evaluated_states)
        log.moves_per_call.append(len(res.moves))
        log.found_per_call.append(res.found)
        log.target_per_call.append(lead)
        log.b_star_per_call.append(
            effective_branching_factor(res.evaluated_states, len(res.moves)) if res.found else None
        )
        capped = not res.found and res.reason is not None and "cap" in res.reason
        if not res.found and not capped:
            log.exhausted_calls += 1
        if capped:
            log.capped_calls += 1
            if log.first_cap_move is None:
                log.first_cap_move = len(trace.moves)
        for mv in res.moves:
            if len(trace.moves) >= max_moves or enters_tabu(mv):
                break
            done = execute(mv)
            if done:
                break
        if done or len(trace.moves) >= max_moves:
            continue
        one_move_plan = res.found and len(res.moves) == 1
        if one_move_plan or not res.moves:
            last = trace.moves[-1].module if trace.moves else None
            step = random_step(col, rng, exclude=last, ok=None if not monitor.tabu else lambda m: not enters_tabu(m))
            if step is None:
                gave_up = stop_reason("stuck", "no module can move")
                break
            if one_move_plan:
                log.livelock_moves += 1
                log.livelock_at.append(len(trace.moves))
            else:
                log.stuck_moves += 1
            done = execute(step)

    params: dict[str, Any] = {
        "C": C,
        "alpha": alpha,
        "state_cap": state_cap,
        "cap_on": cap_on,
        "convergence_radius": convergence_radius,
        "light_noise": light_noise,
        "max_moves": max_moves,
        "inner_radius": inner_radius,
        "run_state_budget": run_state_budget,
        "watch": asdict(watch),
    }
    if table is not None:
        params["physics"] = table.profile  # only when given: default plans are unchanged
    return PlanResult(
        planner="astar",
        params=params,
        seed=seed,
        converged=done,
        moves=trace.moves,
        centers=trace.centers,
        evaluated_states=total_evaluated,
        effective_branching=None,
        gave_up=None if done else gave_up,
        stats=log.stats() | monitor.stats(),
        timing={"wall_s": monitor.elapsed()},
    )

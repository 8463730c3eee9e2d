"""Watching a planner run: live-lock cycles, lack of progress, and why a run stopped.

Not in the paper. Section 5 meets live lock twice: the A*-based controller's "temporary live
lock" (5.2, one-move plans, broken by a random step) and faf1_ii's U-shaped chains whose ends move
"back and forth along the collective, without making actual progress" (5.3). Neither planner there
notices a live lock that its own rule does not break; these helpers let every planner notice one
and stop with a reason rather than run silently into its move cap:

* :class:`RunMonitor` counts how often each configuration has been visited. A configuration
  visited :attr:`WatchParams.revisits` times means the run is going round a cycle of states (a
  live lock); the monitor reports it once, with the cycle's period, and starts counting afresh so
  that the planner's escape can be judged. It also tracks the best COM distance to the goal and
  reports a stall when it has not improved by ``min_gain_R`` in ``stall_moves`` moves.
* In the default ``livelock="tabu"`` mode (issue 33) the monitor also keeps the run's *tabu
  states*: the configurations of every cycle it reported (anonymous keys,
  :func:`planners.astar.config_key`). A planner never moves into a tabu state again, and the visit
  counts are never reset, so no configuration is visited more than ``revisits`` times in a run
  and no reported cycle can be gone round again; the run needs no budget of escapes. It stops
  when the tabu set reaches ``max_tabu`` states or, as the last resort, the run's wall time
  ``time_limit_s`` is used up ("time limit"); escapes themselves are bounded in evaluated states
  (``escape_budget``), so a run's plan does not depend on the machine's speed unless it hits
  that limit. When the tabu states box the run in (the local search outside them is
  exhausted or finds nothing), the escape may pass *through* tabu states at a cost
  (``tabu_penalty`` moves each: tabu as a penalty, not a wall) to a non-tabu configuration that is
  better than the cycle's best (the aspiration criterion of tabu search). Such passes are the only
  way into a tabu state, and a state visited ``visit_bound`` = ``revisits + aspiration`` times is
  never entered again, so that bound holds for every configuration of the run.
  ``livelock="escapes"`` is issue 16's rule (a budget of ``max_escapes``).
* :func:`stop_reason` formats the one-line ``gave_up`` text, with a leading category (see
  :data:`STOP_KINDS`) so that studies can count outcomes without parsing prose.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

STOP_KINDS = ("live-lock", "no progress", "stuck", "move cap", "state cap", "search exhausted", "time limit")
"""Categories of ``PlanResult.gave_up``: the text before the first ':'.

* ``live-lock``: the run kept returning to the same configurations and its escapes did not help;
* ``no progress``: the COM came no closer to the goal for a long stretch of moves;
* ``stuck``: no module can make a useful move;
* ``move cap`` / ``state cap``: the budget was used up while the run was still progressing;
* ``search exhausted``: the Oracle's search space holds no goal state;
* ``time limit``: the run's wall-time bound (``WatchParams.time_limit_s``) was used up.
"""


def stop_kind(gave_up: str | None) -> str:
    """The category of a ``gave_up`` text ("converged" for None)."""
    if gave_up is None:
        return "converged"
    head = gave_up.split(":", 1)[0].strip()
    return head if head in STOP_KINDS else "other"


def stop_reason(kind: str, detail: str) -> str:
    """One line ``"KIND: detail"`` for ``PlanResult.gave_up``."""
    if kind not in STOP_KINDS:
        raise ValueError(f"unknown stop kind {kind!r}")
    return f"{kind}: {detail}"


@dataclass(frozen=True)
class WatchParams:
    """When a run counts as live-locked or stalled (R units, moves).

    Attributes:
        revisits: a configuration visited this many times closes a live-lock cycle.
        max_escapes: live-lock escapes a planner may try; one more cycle after that ends the run.
        stall_moves: moves without the best COM distance improving by ``min_gain_R`` that end the
            run as "no progress" (0 = never).
        min_gain_R: the improvement that counts as progress.
        break_cycles: False watches only (counts cycles, never escapes or stops for them): the
            paper's planners as published, for comparison.
        livelock: ``"tabu"`` (default, issue 33): a cycle's states become tabu and the planner
            escapes by a bounded local search that avoids them (see the module docstring);
            ``"escapes"``: issue 16's rule, at most ``max_escapes`` escapes (counts reset per cycle).
        escape_states: evaluated states of one tabu escape search (its bound in states).
        escape_budget: evaluated states of all the searches of one live-lock escape together (tabu
            mode): the escape's bound, counted in states so that a plan does not depend on the
            machine's speed or load.
        escape_s: an optional wall-time bound on one escape's searches (seconds; 0, the default:
            none, escapes are bounded in states only). A positive value makes plans depend on the
            machine's speed.
        max_tabu: tabu states after which a run stops as "live-lock" (tabu mode).
        aspiration: visits beyond ``revisits`` that aspiration escapes may make into a tabu state
            (tabu mode; 0: tabu states are a wall). ``visit_bound`` is the sum.
        tabu_penalty: extra cost, in moves, of each tabu state an aspiration escape passes.
        time_limit_s: wall time after which a run stops as "time limit" (0 = none; the published
            rules have none, so that the paper's figures do not depend on the machine).
    """

    revisits: int = 3
    max_escapes: int = 20
    stall_moves: int = 2000
    min_gain_R: float = 0.25
    break_cycles: bool = True
    livelock: str = "tabu"
    escape_states: int = 3000
    escape_budget: int = 4000
    escape_s: float = 0.0
    max_tabu: int = 20000
    time_limit_s: float = 30.0
    aspiration: int = 2
    tabu_penalty: float = 4.0

    def __post_init__(self) -> None:
        if self.revisits < 2:
            raise ValueError("revisits must be at least 2 (a first visit is no cycle)")
        if self.max_escapes < 0 or self.stall_moves < 0 or self.min_gain_R < 0:
            raise ValueError("max_escapes, stall_moves and min_gain_R must be non-negative")
        if self.livelock not in LIVELOCK_MODES:
            raise ValueError(f"livelock must be one of {', '.join(LIVELOCK_MODES)}, not {self.livelock!r}")
        if self.escape_states < 1 or self.escape_budget < 1 or self.max_tabu < 1:
            raise ValueError("escape_states, escape_budget and max_tabu must be positive")
        if not (self.escape_s >= 0 and self.time_limit_s >= 0):
            raise ValueError("escape_s and time_limit_s must be non-negative")
        if self.aspiration < 0 or not self.tabu_penalty >= 0:
            raise ValueError("aspiration and tabu_penalty must be non-negative")

    @property
    def visit_bound(self) -> int:
        """Tabu mode: the most visits any configuration of a run gets (``revisits + aspiration``)."""
        return self.revisits + (self.aspiration if self.tabu else 0)

    @property
    def tabu(self) -> bool:
        """Whether cycles are broken by tabu states (issue 33) rather than by a budget of escapes."""
        return self.break_cycles and self.livelock == "tabu"


def as_watch(watch: WatchParams | Mapping[str, Any] | None) -> WatchParams:
    """``watch`` as WatchParams: None gives the defaults, a mapping (a plan file's ``params``) is read."""
    if watch is None:
        return WatchParams()
    if isinstance(watch, WatchParams):
        return watch
    if isinstance(watch, Mapping):
        return WatchParams(**watch)
    raise TypeError(f"watch must be WatchParams or a mapping, not {type(watch).__name__}")


LIVELOCK_MODES = ("tabu", "escapes")
"""How a run that breaks cycles does it: tabu states and a bounded local search (issue 33), or
issue 16's budget of escapes."""

PUBLISHED = WatchParams(break_cycles=False, stall_moves=0, time_limit_s=0.0)
"""Watch only: the planners as the paper publishes them (cycles are counted, never acted on)."""


@dataclass
class Cycle:
    """A detected live lock: the move index at which the configuration recurred, its last period,
    and the move index of its first visit (the moves since then went round the cycle)."""

    at_move: int
    period: int
    since: int


@dataclass
class RunMonitor:
    """Visit counts of configurations and the best COM distance of one run (see the module docstring)."""

    params: WatchParams
    goal: np.ndarray
    visits: dict[bytes, int] = field(default_factory=dict)
    first_seen: dict[bytes, int] = field(default_factory=dict)
    last_seen: dict[bytes, int] = field(default_factory=dict)
    cycles: list[Cycle] = field(default_factory=list)
    best_dist: float = np.inf
    anchor_dist: float = np.inf
    """The COM distance when the stall clock last restarted."""
    best_at: int = 0
    """Move index of the last progress (an improvement of ``min_gain_R`` on ``anchor_dist``)."""
    escapes: int = 0
    tabu: set[bytes] = field(default_factory=set)
    """Tabu mode: anonymous keys (:func:`planners.astar.config_key`) of the reported cycles' states."""
    anon_visits: dict[bytes, int] = field(default_factory=dict)
    """Tabu mode: visits per anonymous key (:func:`planners.astar.config_key`), for ``visit_bound``."""
    started: float = field(default_factory=lambda: time.monotonic())  # this module's clock, read now
    """When the run started (``time.monotonic``), for ``time_limit_s``."""

    def observe(self, key: bytes, centers: np.ndarray, move_index: int) -> Cycle | None:
        """Record the configuration reached after ``move_index`` moves; a :class:`Cycle` if one closed."""
        dist = float(np.hypot(*(centers.mean(axis=0) - self.goal)))
        self.best_dist = min(self.best_dist, dist)
        if dist < self.anchor_dist - self.params.min_gain_R or not np.isfinite(self.anchor_dist):
            self.anchor_dist, self.best_at = dist, move_index  # progress: restart the stall clock
        anon = None
        if self.params.tabu:
            from .astar import config_key

            anon = config_key(centers)
            self.anon_visits[anon] = self.anon_visits.get(anon, 0) + 1
        count = self.visits.get(key, 0) + 1
        period = move_index - self.last_seen.get(key, move_index)
        self.visits[key] = count
        self.last_seen[key] = move_index
        since = self.first_seen.setdefault(key, move_index)
        if count >= self.params.revisits:
            if anon is not None and anon in self.tabu:
                return None  # an aspiration escape passing a tabu state: that cycle was reported
            cyc = Cycle(move_index, period, since)
            self.cycles.append(cyc)
            if self.params.tabu:
                self.add_tabu([centers])  # counts are kept: this state is never entered again
                return cyc
            self.visits.clear()  # count afresh: the next report means the escape did not help
            self.first_seen.clear()
            self.last_seen.clear()
            return cyc
        return None

    def progressed_since(self, move_index: int) -> bool:
        """Whether the COM has made progress (``min_gain_R``) after move ``move_index``."""
        return self.best_at > move_index

    def stalled(self, move_index: int) -> bool:
        """Whether the best COM distance has not improved by ``min_gain_R`` in ``stall_moves`` moves."""
        return self.params.stall_moves > 0 and move_index - self.best_at >= self.params.stall_moves

    def escape_allowed(self) -> bool:
        """Whether the planner may try one more escape (it counts it); False: give up as live-locked.

        Tabu mode has no budget of escapes: every escape is allowed (the tabu bound and the wall
        time end a run that cannot converge)."""
        if self.params.tabu:
            self.escapes += 1
            return True
        if self.escapes >= self.params.max_escapes:
            return False
        self.escapes += 1
        return True

    def add_tabu(self, states: list[np.ndarray]) -> None:
        """Make the configurations ``states`` (centre arrays) tabu."""
        from .astar import config_key

        self.tabu.update(config_key(c) for c in states)

    def worn_out(self) -> set[bytes]:
        """Tabu mode: configurations visited ``visit_bound`` times (never entered again, even by an
        aspiration escape)."""
        bound = self.params.visit_bound
        return {k for k, v in self.anon_visits.items() if v >= bound}

    def is_tabu(self, centers: np.ndarray) -> bool:
        """Whether the configuration ``centers`` is tabu."""
        if not self.tabu:
            return False
        from .astar import config_key

        return config_key(centers) in self.tabu

    def tabu_full(self) -> bool:
        return self.params.tabu and len(self.tabu) >= self.params.max_tabu

    def tabu_reason(self) -> str:
        return stop_reason(
            "live-lock",
            f"{len(self.tabu)} tabu configurations (bound {self.params.max_tabu}) after "
            f"{len(self.cycles)} cycles and {self.escapes} escapes; best {self.best_dist:.2f} R",
        )

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def out_of_time(self) -> bool:
        return self.params.time_limit_s > 0 and self.elapsed() >= self.params.time_limit_s

    def deadline(self, seconds: float | None = None) -> float | None:
        """``time.monotonic()`` by which a search must end: in ``seconds`` (None: the run's limit),
        never later than the run's own limit; None if there is no limit at all."""
        ends = []
        if self.params.time_limit_s > 0:
            ends.append(self.started + self.params.time_limit_s)
        if seconds is not None:
            ends.append(time.monotonic() + seconds)
        return min(ends) if ends else None

    def time_reason(self, move_index: int, final_dist: float) -> str:
        return stop_reason(
            "time limit",
            f"{self.params.time_limit_s:g} s of wall time used up after {move_index} moves, "
            f"{final_dist:.2f} R from the goal (best {self.best_dist:.2f} R)",
        )

    def stall_reason(self, move_index: int) -> str:
        return stop_reason(
            "no progress",
            f"the COM came no more than {self.params.min_gain_R:g} R closer to the "
            f"goal in the last {move_index - self.best_at} moves (best "
            f"{self.best_dist:.2f} R)",
        )

    def livelock_reason(self) -> str:
        last = self.cycles[-1]
        return stop_reason(
            "live-lock",
            f"configurations keep recurring (cycle of {last.period} moves at move "
            f"{last.at_move}, {len(self.cycles)} cycles, {self.escapes} escapes tried)",
        )

    def stats(self) -> dict:
        return {
            "livelock_cycles": len(self.cycles),
            "livelock_escapes": self.escapes,
            "tabu_states": len(self.tabu),
            "first_cycle_move": self.cycles[0].at_move if self.cycles else None,
            "cycle_periods": [c.period for c in self.cycles],
            "best_com_distance_R": round(float(self.best_dist), 4) if np.isfinite(self.best_dist) else None,
        }


def cap_reason(max_moves: int, monitor: RunMonitor | None, final_dist: float) -> str:
    """The ``gave_up`` text of a run that used up its move budget while still progressing."""
    best = f", best {monitor.best_dist:.2f} R" if monitor is not None and np.isfinite(monitor.best_dist) else ""
    return stop_reason("move cap", f"{max_moves} moves used up {final_dist:.2f} R from the goal{best}")


__all__ = [
    "LIVELOCK_MODES",
    "PUBLISHED",
    "STOP_KINDS",
    "Cycle",
    "RunMonitor",
    "WatchParams",
    "as_watch",
    "cap_reason",
    "stop_kind",
    "stop_reason",
]

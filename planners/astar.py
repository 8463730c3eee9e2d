"""A* search over collective configurations, shared by the Oracle and the A*-based controller.

Paper section 5.1 (Oracle) and 5.2 (controller); the original's search loop is described in
SPEC 6.1. Nodes are configurations, edges single-module moves of cost 1.

Heuristics, expressed in module moves as the original does ("4 moves per module diameter",
SPEC 6.1), with D the Euclidean distance to the (current) goal in R units:

* h0 = 4 N D_min / botDiam   (paper h0 = N D_min: D_min = closest module)
* h1 = 4 N D_COM / botDiam   (paper h1 = N D_COM)
* h2 = C h1                  (paper h2 = C N D_COM, the controller, C = 0.7)

These are not admissible (one move shifts the COM by at most 1.035/N), as SPEC 6.1 shows;
the paper calls them admissible. We keep the original scaling so that b* and the evaluated-state
counts are comparable, and document the discrepancy (docs/kinematics.md).

Redundancy penalty (Eq. 4-5): P = alpha * sum_i p(x_i), p = 1 for 2 connections and 2 for 1
(N >= 6; for N < 6 only chain ends, p = 1), as Eq. 4 states; the paper's prose reverses it.

Duplicate detection treats modules as anonymous: the key is the sorted list of centres rounded
to 0.01 R, so two configurations that differ only by which module sits where are the same state.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field

import numpy as np

from .geometry import BOT_DIAM
from .progress import stop_reason
from .world import Collective, Move

MOVES_PER_DIAMETER: float = 4.0
"""The original's conversion of distance to moves (SPEC 6.1)."""

DEFAULT_STATE_CAP: int = 7000
"""The paper aborts runs exceeding ~7,000 states (section 5)."""

CAP_UNITS = ("evaluated", "expanded")
"""What a state cap counts: generated states (duplicates included, the root counting as one) or
states taken off the open list and expanded."""

ORACLE_STATE_CAP: int = DEFAULT_STATE_CAP
ORACLE_CAP_ON: str = "expanded"
"""The Oracle's default budget: 7000 *expanded* states. The paper names the unit twice, both times
"expanded" (5.1: "converged within the allotted number of expanded states"; 5.2: "rarely converged
in the allotted number of expanded states"), and Fig. 9A counts "expanded states in the tree". Its
"the fastest searches converged after evaluating about 500 states" fits our expansion counts of
converged TS2 runs (median 474) and not our evaluated counts (at least 1270). With evaluated
states the Oracle does not reach the TS1 goal (its 20R path takes ~7300 evaluated, ~1500 expanded
states). docs/results_kinematic.md has both readings."""

CONTROLLER_STATE_CAP: int = DEFAULT_STATE_CAP
CONTROLLER_CAP_ON: str = "evaluated"
"""The A*-based controller's default budget: 7000 *evaluated* states per planning call (SPEC 6.4).
The paper's text would read "expanded" here too; per call that lets one re-plan generate about
twenty times more states, which makes the controller's runs far slower without changing Figs.
10A/11 in kind, so the SPEC's per-call evaluated cap is kept, and named."""


def config_key(centers: np.ndarray) -> bytes:
    """Anonymous-module key of a configuration: sorted centres rounded to 0.01 R."""
    q = np.rint(centers * 100.0).astype(np.int64)
    order = np.lexsort((q[:, 1], q[:, 0]))
    return q[order].tobytes()


def h_com(centers: np.ndarray, goal: np.ndarray, scale: float = 1.0) -> float:
    """h1 (scale = 1) or h2 (scale = C): 4 N D_COM / botDiam, in moves."""
    n = len(centers)
    d = float(np.hypot(*(centers.mean(axis=0) - goal)))
    return scale * MOVES_PER_DIAMETER * n * d / BOT_DIAM


def h_min(centers: np.ndarray, goal: np.ndarray, scale: float = 1.0) -> float:
    """h0: 4 N D_min / botDiam, in moves (D_min = the module closest to the goal)."""
    n = len(centers)
    d = float(np.min(np.hypot(*(centers - goal).T)))
    return scale * MOVES_PER_DIAMETER * n * d / BOT_DIAM


def redundancy_penalty(degrees: np.ndarray, alpha: float) -> float:
    """Eq. 4-5: P = alpha * sum p(x_i), p(2) = 1 and p(1) = 2 for N >= 6; p(1) = 1 for N < 6."""
    if alpha == 0:
        return 0.0
    if len(degrees) >= 6:
        p = np.where(degrees == 1, 2, np.where(degrees == 2, 1, 0))
    else:
        p = (degrees == 1).astype(int)
    return float(alpha * p.sum())


@dataclass(order=True)
class _Entry:
    f: float
    tie: int
    g: float = field(compare=False)  # an int when every move costs 1
    node: int = field(compare=False)


@dataclass
class SearchResult:
    """Outcome of one A* search."""

    moves: list[Move]
    found: bool
    evaluated_states: int
    expansions: int
    max_open: int
    final: Collective
    open_sizes: list[int] = field(default_factory=list)
    """Open-list size after each expansion (paper Figs. 9B-D)."""
    reason: str | None = None


def astar(
    root: Collective,
    goal: np.ndarray,
    heuristic: Callable[[np.ndarray, np.ndarray], float],
    is_goal: Callable[[np.ndarray], bool],
    alpha: float = 0.0,
    state_cap: int = DEFAULT_STATE_CAP,
    frozen: frozenset[int] = frozenset(),
    cap_on: str = "evaluated",
    step_cost: Callable[[Collective, Move], float] | None = None,
    avoid: AbstractSet[bytes] = frozenset(),
    deadline: float | None = None,
    penalise: AbstractSet[bytes] = frozenset(),
    penalty: float = 0.0,
) -> SearchResult:
    """A* from ``root`` until a generated child satisfies ``is_goal(centers)``.

    Args:
        heuristic: h(centers, goal) in moves.
        is_goal: goal test on a child's centres, applied when the child is generated (as the
            original does; the root itself is not tested).
        alpha: redundancy penalty coefficient (Eq. 4-5).
        state_cap: abort when more than this many states have been evaluated (generated,
            duplicates included, the root counting as one).
        frozen: module ids that may not move (the controller's intermediate-goal module).
        cap_on: what the state cap counts: ``"evaluated"`` (generated states, the reading of
            SPEC 6.1) or ``"expanded"`` (states taken off the open list; the paper's "converged
            within the allotted number of expanded states", section 5.1).
        step_cost: cost of a move from a state (not in the paper: physics-aware planning,
            ``planners.move_success.SuccessTable.step_cost``, the expected physical attempts);
            None: every move costs 1 (the paper's edges).
        avoid: configuration keys (:func:`config_key`) never entered (not in the paper: the tabu
            states of a live-locked run, issue 33); the root may be one of them.
        deadline: ``time.monotonic()`` after which the search stops as at its state cap (None:
            no wall-time bound). The clock is read after every generated child (avoided ones
            too) and every expansion, so a search ends within one child's work of its deadline.
        penalise: configuration keys that may be entered at ``penalty`` extra cost each (not in
            the paper: tabu states as a penalty rather than a wall, the aspiration escape of a
            live-locked run boxed in by its tabu states, issue 33).

    Returns the move sequence to the first goal child, or, if the search gives up, to the
    evaluated state closest to the goal (smallest COM distance + farthest-module distance, as the
    original returns when its open list empties).
    """
    nodes: list[tuple[Collective | None, int, Move | None, np.ndarray]] = []  # (state, parent, move, centers)
    nodes.append((root, -1, None, root.centers))
    best_g: dict[bytes, float] = {config_key(root.centers): 0}
    tie = itertools.count()
    open_heap: list[_Entry] = []

    def f_of(centers: np.ndarray, g: float, degrees: np.ndarray) -> float:
        return g + heuristic(centers, goal) + redundancy_penalty(degrees, alpha)

    heapq.heappush(open_heap, _Entry(f_of(root.centers, 0, root.degrees()), next(tie), 0, 0))
    evaluated = 1
    expansions = 0
    max_open = 1
    open_sizes: list[int] = []

    def closeness(centers: np.ndarray) -> float:
        rel = centers - goal
        return float(np.sqrt((rel.mean(axis=0) ** 2).sum()) + np.sqrt((rel**2).sum(axis=1).max()))

    best_seen = 0
    best_close = closeness(root.centers)

    def path_to(idx: int) -> list[Move]:
        out: list[Move] = []
        while idx > 0:
            _, parent, mv, _ = nodes[idx]
            out.append(mv)  # type: ignore[arg-type]
            idx = parent
        return out[::-1]

    def materialise(idx: int) -> Collective:
        state, parent, mv, _ = nodes[idx]
        if state is None:
            state = materialise(parent).after(mv, check=False)  # type: ignore[arg-type]
            nodes[idx] = (state, parent, mv, state.centers)
        return state

    if cap_on not in CAP_UNITS:
        raise ValueError(f"cap_on must be 'evaluated' or 'expanded', not {cap_on!r}")
    by_expansions = cap_on == "expanded"

    def late() -> bool:
        if deadline is not None and time.monotonic() > deadline:
            timed_out[0] = True
        return timed_out[0]

    def over_cap() -> bool:
        return late() or (expansions if by_expansions else evaluated) > state_cap

    timed_out = [False]

    reason = None
    while open_heap:
        entry = heapq.heappop(open_heap)
        key = config_key(nodes[entry.node][3])
        if best_g.get(key, entry.g) < entry.g:
            continue  # a cheaper copy of this configuration was found after this one was queued
        state = materialise(entry.node)
        expansions += 1
        for mv in state.legal_moves():
            if mv.module in frozen:
                continue
            evaluated += 1
            child_centers = state.centers.copy()
            child_centers[mv.module] = state.projected_center(mv)
            g = entry.g + 1 if step_cost is None else entry.g + step_cost(state, mv)
            ck = config_key(child_centers)
            if ck in avoid:
                if late():
                    break
                continue
            if penalty and ck in penalise:
                g += penalty
            if best_g.get(ck, g + 1) <= g:
                if over_cap():
                    break
                continue
            best_g[ck] = g
            nodes.append((None, entry.node, mv, child_centers))
            idx = len(nodes) - 1
            if is_goal(child_centers):
                final = materialise(idx)
                return SearchResult(
                    path_to(idx), True, evaluated, expansions, max(max_open, len(open_heap)), final, open_sizes
                )
            close = closeness(child_centers)
            if close < best_close:
                best_seen, best_close = idx, close
            if alpha:
                degrees = materialise(idx).degrees()
            else:
                degrees = np.zeros(0, dtype=int)
            heapq.heappush(open_heap, _Entry(f_of(child_centers, g, degrees), next(tie), g, idx))
            if over_cap():
                break
        max_open = max(max_open, len(open_heap))
        open_sizes.append(len(open_heap))
        if over_cap():
            used = "the wall-time bound reached" if timed_out[0] else f"{state_cap} {cap_on} states used up"
            reason = stop_reason("state cap", f"{used} ({evaluated} evaluated, {expansions} expanded)")
            break
    else:
        reason = stop_reason(
            "search exhausted", f"no reachable configuration passes the goal test ({evaluated} evaluated)"
        )
    final = materialise(best_seen)
    return SearchResult(path_to(best_seen), False, evaluated, expansions, max_open, final, open_sizes, reason)

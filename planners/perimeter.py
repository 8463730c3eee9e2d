"""Perimeter sequences and the shortcut projection of the farthest-first controllers.

Implements paper section 5.3, steps 2 and 3 (Wilson et al. 2020), used by :mod:`planners.faf`:

* :func:`perimeter_trace` (step 2, SPEC 6.5 ``ShortestPath``): the sequence of connection points
  along the collective's boundary from the mover's pivot to the intermediate goal connector
  ``c_G`` of the brightest module, walking CW (connector index - 1) or CCW (index + 1) and hopping
  to the next module whenever the next connector is occupied.
* :class:`Projection` (step 3, the paper's [INTENDED] reading of SPEC 6.5 ``CalculatePath``): the
  mover is projected step by step along the sequence, with everyone else frozen. After every
  projected 30-degree step the connectors that the projection touches are detected; if it touches
  a module that comes later in the sequence (a shortcut across a concavity, module m_B in the
  paper's Fig. 12B), the projection hands over to the latest such module, which deletes the
  skipped entries. The projection applies the same motion rules as the world
  (:meth:`planners.world.Collective.block_reason`: five free leading connectors, no module along
  the swept arc), so its length is the number of moves the mover needs. If no module allows the
  next step (the projection would overlap a module) the sequence is *untenable*. With
  ``detect_obstacles`` the first projected move whose swept disc hits an obstacle is recorded
  (``obstacle_step``; the paper's "identify external obstacles"); the projection goes on through
  it so that the nominal length is known. faf0 uses it to prefer an unobstructed way; the faf1
  variants react to obstacles only when a move is blocked while executing (see :mod:`planners.faf`).

The sequence length compared in step 4 is the number of projected moves to the point of closest
approach to ``c_G`` (the mover touching ``c_G`` when it can fit there).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .geometry import COLLISION_DIST, CONNECT_TOL, N_CONNECTORS, STEP_RAD, UNIT, R
from .world import FREE, Collective

_CONTACT_RADIUS = 2 * R + 1.5 * CONNECT_TOL + 0.001
"""Centre distance beyond which two connectors cannot coincide within the connection box."""

_SWEEP_RADIUS = 2 * R + COLLISION_DIST + 0.1
"""Modules within this distance of the pivot may be hit by a move about it (as the world)."""

_REACHED_TOL = 0.1
"""The projection touches the target connector when its centre is this close to the touching point."""


@dataclass(frozen=True)
class PerimeterTrace:
    """A perimeter sequence S_CW or S_CCW: connection points (module, connector), in walking order.

    ``reached`` is False when the walk came back to the mover before meeting the target connector.
    ``ranks`` maps each module to the index of its last entry (later = closer to the goal along
    the sequence).
    """

    direction: int
    entries: list[tuple[int, int]]
    reached: bool
    ranks: dict[int, int]

    def rank(self) -> dict[int, int]:
        return self.ranks


def perimeter_trace(
    nb: np.ndarray | list[list[int]],
    mover: int,
    pivot: int,
    direction: int,
    target: int,
    target_connector: int,
    max_steps: int | None = None,
) -> PerimeterTrace:
    """Walk the boundary from ``pivot``'s connector facing ``mover`` to ``target``'s ``target_connector``.

    Paper 5.3 step 2; SPEC 6.5 trace. ``direction`` CW (+1) steps connector indices down, CCW (-1)
    up, as the mover's orbit about a pivot does. The walk stops at the target connector, when the
    next module is the mover itself (the walk went all the way round), or after ``max_steps``.
    ``nb`` is the neighbour table (an (N, 12) array or its ``tolist()``, which is faster).
    """
    rows = nb.tolist() if isinstance(nb, np.ndarray) else nb
    prow = rows[pivot]
    if mover not in prow:
        raise ValueError(f"module {mover} does not touch pivot {pivot}")
    pbot, pmag = int(pivot), N_CONNECTORS - 1 - prow[::-1].index(mover)
    entries = [(pbot, pmag)]
    ranks = {pbot: 0}
    limit = max_steps if max_steps is not None else 2 * N_CONNECTORS * (len(rows) + 1)
    reached = False
    row = rows[pbot]
    for _ in range(limit):
        if pbot == target and pmag == target_connector:
            reached = True
            break
        nxt = (pmag - direction) % N_CONNECTORS
        occupant = row[nxt]
        if occupant == FREE:
            pmag = nxt
        else:
            if occupant == mover:
                break
            pbot, pmag = occupant, (nxt + 6) % N_CONNECTORS
            row = rows[pbot]
        ranks[pbot] = len(entries)
        entries.append((pbot, pmag))
    else:
        reached = pbot == target and pmag == target_connector
    return PerimeterTrace(direction, entries, reached, ranks)


class FrozenRest:
    """The collective as the mover sees it during one leg: every other module stays where it is.

    Pure-Python geometry with a uniform grid and caches (the per-step numpy overhead dominated the
    projection otherwise). Replicates the world's rules exactly; the executor still re-checks every
    move with :meth:`planners.world.Collective.block_reason`.
    """

    _CELL = 4.2

    def __init__(self, col: Collective, mover: int):
        self.col = col
        self.mover = mover
        self.centers = col.centers.copy()
        self.xs: list[float] = self.centers[:, 0].tolist()
        self.ys: list[float] = self.centers[:, 1].tolist()
        self.grid: dict[tuple[int, int], list[int]] = {}
        c = self._CELL
        for i, (x, y) in enumerate(zip(self.xs, self.ys, strict=False)):
            if i != mover:
                self.grid.setdefault((math.floor(x / c), math.floor(y / c)), []).append(i)
        self._sweep_cache: dict[tuple[int, int, int], bool] = {}
        self._contact_cache: dict[tuple[int, int], tuple[list[int], dict[int, list[int]]]] = {}

    def near(self, x: float, y: float, radius: float, exclude: int = -2) -> list[int]:
        """Ids (not the mover, not ``exclude``) with centre within ``radius`` (<= 4.2) of (x, y)."""
        c = self._CELL
        cx, cy = math.floor(x / c), math.floor(y / c)
        r2 = radius * radius
        out = []
        xs, ys = self.xs, self.ys
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in self.grid.get((gx, gy), ()):
                    if j != exclude and (xs[j] - x) ** 2 + (ys[j] - y) ** 2 <= r2:
                        out.append(j)
        return out

    def contacts(self, x: float, y: float) -> tuple[list[int], dict[int, list[int]]]:
        """The mover's neighbour row at (x, y) and, per touched module, its connectors touching the mover.

        Same rule and tie-breaks as :meth:`Collective._detect` (SPEC 2): connector k of the mover
        touches module o when some connector q of o coincides with it within ``CONNECT_TOL`` on
        both axes. Other modules are never closer than ``COLLISION_DIST`` to the mover, so only
        q in k+5..k+7 can match, and only for k within 15 degrees (+1 step) of the bearing of o.
        """
        row = [FREE] * N_CONNECTORS
        qs: dict[int, list[int]] = {}
        nb = self.col.nb
        tol = CONNECT_TOL + 1e-9
        for o in sorted(self.near(x, y, _CONTACT_RADIUS)):
            dx, dy = x - self.xs[o], y - self.ys[o]
            k0 = round(math.atan2(-dy, -dx) / STEP_RAD)
            for k in sorted({(k0 + t) % N_CONNECTORS for t in (-1, 0, 1)}):
                ux, uy = _UX[k], _UY[k]
                qmatch = [
                    q
                    for q in sorted({(k + t) % N_CONNECTORS for t in (5, 6, 7)})
                    if abs(dx + ux - _UX[q]) <= tol and abs(dy + uy - _UY[q]) <= tol
                ]
                if not qmatch:
                    continue
                if row[k] == FREE:
                    row[k] = o
                q = qmatch[0]
                if nb[o, q] == FREE or nb[o, q] == self.mover:
                    qs.setdefault(o, []).append(q)
        return row, qs

    def contacts_at(self, pivot: int, k: int) -> tuple[list[int], dict[int, list[int]]]:
        """Contacts of the mover at ``pivot``'s lattice position ``k`` (cached)."""
        key = (pivot, k)
        hit = self._contact_cache.get(key)
        if hit is None:
            x = self.xs[pivot] + 2 * R * _UX[k]
            y = self.ys[pivot] + 2 * R * _UY[k]
            hit = self._contact_cache[key] = self.contacts(x, y)
        return hit

    def sweep_hits_module(self, pivot: int, q: int, direction: int) -> bool:
        """The world's swept-arc module test for an orbit about ``pivot`` from its connector ``q``."""
        key = (pivot, q, direction)
        hit = self._sweep_cache.get(key)
        if hit is None:
            a0 = q * STEP_RAD
            a1 = a0 - direction * STEP_RAD
            px, py = self.xs[pivot], self.ys[pivot]
            hit = any(
                _dist_to_arc(self.xs[o], self.ys[o], px, py, 2 * R, a0, a1) < COLLISION_DIST
                for o in self.near(px, py, _SWEEP_RADIUS, exclude=pivot)
            )
            self._sweep_cache[key] = hit
        return hit

    def step_blocked(self, row: list[int], pivot: int, q: int, direction: int) -> bool:
        """Whether the mover (neighbour row ``row``, at ``pivot``'s connector ``q``) cannot orbit ``pivot``.

        The world's property 2 (five free leading connectors) and swept-arc module collision test.
        Property 3 never blocks: the others stay connected without the mover during its leg.
        """
        a = N_CONNECTORS - 1 - row[::-1].index(pivot)
        for s in range(1, 6):
            if row[(a + direction * s) % N_CONNECTORS] != FREE:
                return True
        return self.sweep_hits_module(pivot, q, direction)


_UX: list[float] = UNIT[:, 0].tolist()
_UY: list[float] = UNIT[:, 1].tolist()


def _dist_to_arc(x: float, y: float, cx: float, cy: float, radius: float, a0: float, a1: float) -> float:
    """Scalar twin of :func:`planners.geometry.distance_to_arc`."""
    rx, ry = x - cx, y - cy
    lo, span = (a0, a1 - a0) if a1 >= a0 else (a1, a0 - a1)
    ang = (math.atan2(ry, rx) - lo) % (2.0 * math.pi)
    if ang <= span:
        return abs(math.hypot(rx, ry) - radius)
    e0 = math.hypot(x - (cx + radius * math.cos(a0)), y - (cy + radius * math.sin(a0)))
    e1 = math.hypot(x - (cx + radius * math.cos(a1)), y - (cy + radius * math.sin(a1)))
    return min(e0, e1)


class Projection:
    """Step 3: the mover projected along one perimeter sequence (see the module docstring).

    Attributes after :meth:`run`:
        pivots: the pivot of each projected move (the direction is ``direction`` throughout).
        best_step: number of moves to the closest approach to the target touching point.
        best_dist: that closest distance (0 when the target connector is reached).
        reached: the projection touched the target connector.
        untenable: the projection got wedged (would overlap a module) before reaching it.
        obstacle_step: with ``detect_obstacles``, the index of the first projected move whose swept
            disc hits an obstacle (None: none before the end of the projection).
    """

    def __init__(
        self,
        rest: FrozenRest,
        direction: int,
        trace: PerimeterTrace | Callable[[], PerimeterTrace],
        target: int,
        target_connector: int,
        start_row: list[int],
        start_qs: dict[int, list[int]],
        start_pos: np.ndarray,
        detect_obstacles: bool = False,
    ):
        self.rest = rest
        self.detect_obstacles = detect_obstacles and len(rest.col.obstacles) > 0
        self.obstacle_step: int | None = None
        self.direction = direction
        self._trace = trace
        self.target = target
        self.target_connector = target_connector
        self.gx = rest.xs[target] + 2 * R * _UX[target_connector]
        self.gy = rest.ys[target] + 2 * R * _UY[target_connector]
        self.row, self.qs = list(start_row), start_qs
        self.x, self.y = float(start_pos[0]), float(start_pos[1])
        self.pivots: list[int] = []
        self.best_step = 0
        self.best_dist = math.hypot(self.x - self.gx, self.y - self.gy)
        self.reached = self._touches_target()
        self.untenable = False
        self.done = self.reached
        self.truncated = False

    @property
    def trace(self) -> PerimeterTrace:
        """The perimeter sequence (built on first use: a projection that never has to choose between
        two touched modules nor runs long needs no trace)."""
        if callable(self._trace):
            self._trace = self._trace()
        return self._trace

    @property
    def cap(self) -> int:
        """Projected moves after which the projection stops: the trace overestimates the moves."""
        return len(self.trace.entries) + 2 * N_CONNECTORS

    def _touches_target(self) -> bool:
        return (
            self.target_connector in self.qs.get(self.target, ())
            or math.hypot(self.x - self.gx, self.y - self.gy) < _REACHED_TOL
        )

    @property
    def cost(self) -> float:
        return math.inf if self.untenable else float(self.best_step)

    def key(self) -> tuple[bool, float, int]:
        """Sort key of step 4: tenable first, then closest approach, then fewest moves."""
        return (self.untenable, round(self.best_dist, 6), self.best_step)

    def advance(self) -> None:
        """Project one more move (no-op once done)."""
        if self.done:
            return
        d = self.direction
        row = self.row
        cands = [o for o in self.qs if o in row]
        if len(cands) > 1:
            rank = self.trace.ranks
            cands.sort(key=lambda o: (-rank.get(o, -1), row.index(o)))
        chosen = None
        for o in cands:
            q = max(self.qs[o])
            if not self.rest.step_blocked(row, o, q, d):
                chosen = (o, q)
                break
        if chosen is None:
            self.untenable = True
            self.done = True
            return
        o, q = chosen
        k1 = (q - d) % N_CONNECTORS
        if self.detect_obstacles and self.obstacle_step is None:
            a0 = q * STEP_RAD
            if self.rest.col.obstacles.blocks_sweep(self.rest.centers[o], a0, a0 - d * STEP_RAD) is not None:
                self.obstacle_step = len(self.pivots)
        self.pivots.append(o)
        self.x = self.rest.xs[o] + 2 * R * _UX[k1]
        self.y = self.rest.ys[o] + 2 * R * _UY[k1]
        self.row, self.qs = self.rest.contacts_at(o, k1)
        dist = math.hypot(self.x - self.gx, self.y - self.gy)
        if dist < self.best_dist - 1e-9:
            self.best_dist, self.best_step = dist, len(self.pivots)
        if self._touches_target():
            self.reached = True
            self.best_dist, self.best_step = 0.0, len(self.pivots)
            self.done = True
        elif len(self.pivots) >= N_CONNECTORS and len(self.pivots) >= self.cap:
            self.done = True

    def run(self, max_steps: int | None = None) -> Projection:
        """Advance until done (or until ``max_steps`` moves are projected); resumes a truncated one."""
        if self.truncated:
            self.truncated = False
            self.done = False
        while not self.done and (max_steps is None or len(self.pivots) < max_steps):
            self.advance()
        return self

    @property
    def obstructed(self) -> bool:
        """An obstacle lies on the way before the closest approach to the target."""
        return self.obstacle_step is not None and self.obstacle_step < self.best_step


def project_pair(a: Projection, b: Projection) -> None:
    """Project two sequences in lock step, stopping the other once one reaches the target.

    A sequence that has not reached the target after as many moves as the winner needed cannot
    be shorter, so its projection stops there (resume it with :meth:`Projection.run`).
    """
    while not (a.done and b.done):
        a.advance()
        b.advance()
        for p, other in ((a, b), (b, a)):
            if p.reached and not other.done and len(other.pivots) >= len(p.pivots):
                other.done = True
                other.truncated = True


__all__ = ["FrozenRest", "PerimeterTrace", "Projection", "perimeter_trace", "project_pair"]

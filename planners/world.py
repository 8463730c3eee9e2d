"""The grid-free kinematic world: a collective of DONUT modules, its connections and legal moves.

Implements paper section 4.1 (Wilson et al. 2020):

* connection detection between modules (the original simulator's connector-coincidence rule,
  SPEC section 2);
* the three motion restrictions of section 4.1.1, checked per pivot and direction:
  (1) the mover is connected to at least one module (its pivot);
  (2) connections within 180 degrees: the five connectors on the mover's leading side are free
      (SPEC 3.2's per-direction reading of "five consecutive free connections");
  (3) global connectivity is preserved: the mover is not an articulation point of the
      connection graph (an exact graph test, where the original used a local search, SPEC 3.3);
* collisions along the swept path: the mover's centre runs along a 30-degree arc of radius 2R
  about its pivot; no other module centre may come closer than ``COLLISION_DIST`` to that arc and
  no obstacle may intersect the swept disc (the original tested only the end point, SPEC 3.4);
* one move (paper Eq. 2): the mover orbits its pivot by 30 degrees at centre distance 2R, and its
  magnet-ID map shifts by u (Eq. 3: +1 CW, -1 CCW).

All ids are 0-based. The state is small and array-based so that search planners can copy it
cheaply, and it is updated incrementally after a move (only the mover's connections change) so
that iterative planners scale to thousands of modules.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import (
    COLLISION_DIST,
    CONNECT_TOL,
    N_CONNECTORS,
    STEP_RAD,
    UNIT,
    R,
)
from .obstacles import ObstacleField

CW: int = +1
CCW: int = -1
FREE: int = -1
"""Value of a free connector in the neighbour table."""

_SEARCH_RADIUS = 2 * R + 2 * CONNECT_TOL + 0.2
"""Centre distance within which two modules can possibly touch (R units)."""

_BRUTE_FORCE_N = 48
"""Below this many modules, neighbour queries scan all centres instead of building a KD-tree."""


@dataclass(frozen=True, order=True)
class Move:
    """One kinematic move: ``module`` orbits ``pivot`` by 30 degrees in ``direction``."""

    module: int
    pivot: int
    direction: int  # CW = +1, CCW = -1

    def to_json(self) -> dict:
        return {"module": int(self.module), "pivot": int(self.pivot), "direction": direction_name(self.direction)}

    @staticmethod
    def from_json(obj: dict) -> Move:
        return Move(int(obj["module"]), int(obj["pivot"]), parse_direction(obj["direction"]))


def direction_name(direction: int) -> str:
    return "cw" if direction == CW else "ccw"


def parse_direction(text: str) -> int:
    text = str(text).lower()
    if text == "cw":
        return CW
    if text == "ccw":
        return CCW
    raise ValueError(f"direction must be 'cw' or 'ccw', not {text!r}")


class Collective:
    """Module centres, magnet-ID maps and the connection table of a DONUT collective.

    Attributes:
        centers: (N, 2) module centres, R units.
        id_at: (N, 12) physical magnet ID sitting at inertial connector position k (paper Eq. 3;
            initially the identity).
        nb: (N, 12) id of the module touching connector k, or ``FREE``.
        obstacles: the static obstacles (shared between copies, never modified).
    """

    def __init__(
        self,
        centers: np.ndarray,
        obstacles: ObstacleField | None = None,
        id_at: np.ndarray | None = None,
        forbidden: Mapping[bytes, frozenset[Move]] | None = None,
    ):
        self.centers = np.array(centers, dtype=float).reshape(-1, 2)
        # moves that failed physically from a given state (key: state_key()), refused by
        # block_reason in that state; set by the executor's closed loop, shared between copies
        self.forbidden: Mapping[bytes, frozenset[Move]] = dict(forbidden) if forbidden else {}
        self._key: bytes | None = None
        n = len(self.centers)
        self.id_at = np.tile(np.arange(N_CONNECTORS), (n, 1)) if id_at is None else np.array(id_at, dtype=np.int64)
        self.obstacles = obstacles if obstacles is not None else ObstacleField([])
        self.nb = np.full((n, N_CONNECTORS), FREE, dtype=np.int64)
        self._tree: cKDTree | None = None
        self._art: np.ndarray | None = None
        self._cut: dict[int, bool] = {}
        self._rebuild_connections()

    # ------------------------------------------------------------------ basics
    @property
    def n(self) -> int:
        return len(self.centers)

    def copy(self) -> Collective:
        new = Collective.__new__(Collective)
        new.centers = self.centers.copy()
        new.id_at = self.id_at.copy()
        new.nb = self.nb.copy()
        new.obstacles = self.obstacles
        new.forbidden = self.forbidden
        new._key = self._key
        new._tree = None
        new._art = self._art  # invalidated by apply(); shared read-only until then
        new._cut = self._cut
        return new

    def com(self) -> np.ndarray:
        return self.centers.mean(axis=0)

    def state_key(self) -> bytes:
        """The module centres rounded to 1e-6 R, as bytes: the key of :attr:`forbidden`."""
        if self._key is None:
            self._key = (np.round(self.centers, 6) + 0.0).tobytes()  # + 0.0: -0.0 and 0.0 alike
        return self._key

    def neighbours(self, i: int) -> list[int]:
        """Distinct modules touching module ``i`` (ordered by connector)."""
        seen: list[int] = []
        for j in self.nb[i]:
            if j != FREE and j not in seen:
                seen.append(int(j))
        return seen

    def degree(self, i: int) -> int:
        """Number of occupied connectors of module ``i`` (its connection count)."""
        return int(np.count_nonzero(self.nb[i] != FREE))

    def degrees(self) -> np.ndarray:
        return np.count_nonzero(self.nb != FREE, axis=1)

    def edges(self) -> list[tuple[int, int]]:
        """Undirected connection graph edges (i < j)."""
        out = set()
        for i in range(self.n):
            for j in self.nb[i]:
                if j != FREE:
                    out.add((min(i, int(j)), max(i, int(j))))
        return sorted(out)

    def orientation(self, i: int) -> float:
        """Module orientation (rad): the angle of the position holding magnet ID 0 (SPEC 1.4)."""
        p = int(np.flatnonzero(self.id_at[i] == 0)[0])
        return p * STEP_RAD

    def connector_positions(self, i: int) -> np.ndarray:
        return self.centers[i] + R * UNIT

    # ------------------------------------------------------------ connections
    def _kdtree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.centers)
        return self._tree

    def _near(self, i: int, radius: float) -> list[int]:
        """Modules (other than i) whose centres lie within ``radius`` of module i's centre."""
        if self.n <= _BRUTE_FORCE_N:  # a KD-tree costs more to build than a scan of a few modules
            d2 = ((self.centers - self.centers[i]) ** 2).sum(axis=1)
            return [j for j in np.flatnonzero(d2 < radius * radius).tolist() if j != i]
        return [j for j in self._kdtree().query_ball_point(self.centers[i], radius) if j != i]

    def _detect(self, i: int, candidates: Sequence[int]) -> None:
        """Set the connections of module ``i`` to any of ``candidates`` (symmetric update).

        Rule (SPEC 2): connector k of i touches module o if some connector of o coincides with it
        within ``CONNECT_TOL`` on both axes; the lowest id wins if several do.
        """
        pts_i = self.centers[i] + UNIT
        for o in sorted(candidates):
            pts_o = self.centers[o] + UNIT
            close = np.all(np.abs(pts_i[:, None, :] - pts_o[None, :, :]) <= CONNECT_TOL + 1e-9, axis=2)
            for k in np.flatnonzero(close.any(axis=1)):
                if self.nb[i, k] == FREE:
                    self.nb[i, k] = o
                q = int(np.flatnonzero(close[k])[0])
                if self.nb[o, q] == FREE:
                    self.nb[o, q] = i

    def _rebuild_connections(self) -> None:
        self.nb[:] = FREE
        self._tree = None
        self._art = None
        self._cut = {}
        if self.n < 2:
            return
        pairs = self._kdtree().query_pairs(_SEARCH_RADIUS)
        partners: dict[int, list[int]] = {}
        for a, b in pairs:
            partners.setdefault(min(a, b), []).append(max(a, b))
        # _detect(a, bs) for every a, vectorised (10 000 modules: 3 s -> 0.3 s): the same writes in
        # the same order (a as listed, o ascending, connector k ascending; a connector already set
        # keeps its first module), so that even a layout where several modules claim a connector
        # gets the same table.
        order = [(a, o) for a, bs in partners.items() for o in sorted(bs)]
        if not order:
            return
        pa, po = np.array(order, dtype=np.int64).T
        cells: list[np.ndarray] = []
        values: list[np.ndarray] = []
        for lo in range(0, len(pa), 4096):  # (chunk, 12, 12, 2) differences: bounded memory
            a_, o_ = pa[lo : lo + 4096], po[lo : lo + 4096]
            pts_a = self.centers[a_][:, None, :] + UNIT[None, :, :]
            pts_o = self.centers[o_][:, None, :] + UNIT[None, :, :]
            close = np.all(np.abs(pts_a[:, :, None, :] - pts_o[:, None, :, :]) <= CONNECT_TOL + 1e-9, axis=3)
            p, k = np.nonzero(close.any(axis=2))  # row-major: pair, then connector k ascending
            q = np.argmax(close[p, k], axis=1)  # the first connector of o that touches k
            cell = np.empty(2 * len(p), dtype=np.int64)
            value = np.empty(2 * len(p), dtype=np.int64)
            cell[0::2], value[0::2] = a_[p] * N_CONNECTORS + k, o_[p]  # nb[a, k] = o
            cell[1::2], value[1::2] = o_[p] * N_CONNECTORS + q, a_[p]  # then nb[o, q] = a
            cells.append(cell)
            values.append(value)
        cell = np.concatenate(cells)
        value = np.concatenate(values)
        _, first = np.unique(cell, return_index=True)  # the first write of each connector wins
        np.put(self.nb, cell[first], value[first])

    def is_connected(self) -> bool:
        """Whether the connection graph is one component."""
        if self.n == 0:
            return True
        seen = np.zeros(self.n, dtype=bool)
        stack = [0]
        seen[0] = True
        while stack:
            i = stack.pop()
            for j in self.nb[i]:
                if j != FREE and not seen[j]:
                    seen[j] = True
                    stack.append(int(j))
        return bool(seen.all())

    # ------------------------------------------------------ articulation points
    def articulation_points(self) -> np.ndarray:
        """Boolean mask of modules whose removal disconnects the collective (Tarjan, iterative)."""
        if self._art is None:
            self._art = _articulation_points(self.nb)
        return self._art

    def is_cut_vertex(self, i: int) -> bool:
        """Whether removing module ``i`` disconnects the collective (property 3).

        Small collectives use the cached articulation points of the whole graph. Large ones run a
        local test per module: breadth-first searches from each of i's neighbours, avoiding i,
        expanded in turn until they all meet (not a cut vertex) or one group runs out of modules
        (a cut vertex). Its cost is that of the smallest side, usually a few modules, instead of
        a full graph traversal after every move.
        """
        if self.n <= _BRUTE_FORCE_N:
            return bool(self.articulation_points()[i])
        hit = self._cut.get(i)
        if hit is None:
            hit = self._cut[i] = _separates(self.nb, i)
        return hit

    # ----------------------------------------------------------------- moves
    def pivot_connector(self, module: int, pivot: int) -> int | None:
        """The connector of ``module`` touching ``pivot`` (the last such, as the original)."""
        row = self.nb[module].tolist()
        for k in range(N_CONNECTORS - 1, -1, -1):
            if row[k] == pivot:
                return k
        return None

    def _arc(self, move: Move) -> tuple[float, float]:
        """Polar angles of the mover about its pivot before and after the move."""
        q = self.pivot_connector(move.pivot, move.module)
        if q is None:
            raise ValueError(f"module {move.module} does not touch pivot {move.pivot}")
        a0 = q * STEP_RAD
        return a0, a0 - move.direction * STEP_RAD

    def projected_center(self, move: Move) -> np.ndarray:
        """Centre of the mover after ``move`` (paper Eq. 2, with CW = +1 decreasing the angle)."""
        _, a1 = self._arc(move)
        return self.centers[move.pivot] + 2 * R * np.array([math.cos(a1), math.sin(a1)])

    def block_reason(self, move: Move) -> str | None:
        """Why ``move`` is illegal (one short phrase), or None if it is legal."""
        m, j, d = move.module, move.pivot, move.direction
        if not (0 <= m < self.n and 0 <= j < self.n) or m == j:
            return "module or pivot id out of range"
        if d not in (CW, CCW):
            return "direction must be CW (+1) or CCW (-1)"
        if self.forbidden and move in self.forbidden.get(self.state_key(), ()):
            return "failed physically from this state (executor)"
        a = self.pivot_connector(m, j)
        if a is None:
            return "mover does not touch the pivot"
        # Property 2: the five connectors on the leading side are free. CW about the pivot moves
        # the centre toward decreasing angle, so the leading half holds connectors a+1 .. a+5.
        row = self.nb[m].tolist()
        if any(row[(a + d * s) % N_CONNECTORS] != FREE for s in range(1, 6)):
            return "a connection on the leading side (property 2)"
        # Property 3: the rest of the collective stays connected without the mover.
        if self.is_cut_vertex(m):
            return "moving would split the collective (property 3)"
        a0, a1 = self._arc(move)
        pivot_c = self.centers[j]
        # The mover's current neighbours are all on its trailing side (property 2) and it moves
        # away from them; they are left out, since a mover placed at botDiam (1.981 R) would
        # otherwise "collide" with them at the 2R start of its arc.
        skip = set(row)
        others = [o for o in self._near(j, 2 * R + COLLISION_DIST + 0.1) if o != m and o not in skip]
        if others:
            px, py = float(pivot_c[0]), float(pivot_c[1])
            for o in others:
                ox, oy = self.centers[o].tolist()
                if _arc_distance(ox - px, oy - py, 2 * R, a0, a1) < COLLISION_DIST:
                    return "collision with a module along the path"
        if self.obstacles.blocks_sweep(pivot_c, a0, a1) is not None:
            return "collision with an obstacle along the path"
        return None

    def is_legal(self, move: Move) -> bool:
        return self.block_reason(move) is None

    def moves_of(self, module: int) -> list[Move]:
        """All legal moves of ``module``: for each pivot connector (in connector order), CW then CCW."""
        if self.is_cut_vertex(module):
            return []
        out: list[Move] = []
        seen_pivots: set[int] = set()
        for k in range(N_CONNECTORS):
            j = int(self.nb[module, k])
            if j == FREE or j in seen_pivots:
                continue
            seen_pivots.add(j)
            for d in (CW, CCW):
                mv = Move(module, j, d)
                if self.block_reason(mv) is None:
                    out.append(mv)
        return out

    def legal_moves(self) -> list[Move]:
        out: list[Move] = []
        for i in range(self.n):
            out.extend(self.moves_of(i))
        return out

    def movable(self) -> np.ndarray:
        """Boolean mask: modules with at least one legal move."""
        return np.array([bool(self.moves_of(i)) for i in range(self.n)])

    def transition_codes(self) -> np.ndarray:
        """(N, 12) codes as in the original (SPEC 1.6): 0 none, 1 CW, -1 CCW, 2 both, per pivot connector."""
        codes = np.zeros((self.n, N_CONNECTORS), dtype=np.int64)
        for i in range(self.n):
            for mv in self.moves_of(i):
                k = self.pivot_connector(i, mv.pivot)
                codes[i, k] = 2 if codes[i, k] not in (0, mv.direction) else mv.direction
        return codes

    def apply(self, move: Move, check: bool = True) -> None:
        """Execute ``move`` in place: orbit, magnet-ID update (Eq. 3), connection update."""
        if check:
            reason = self.block_reason(move)
            if reason is not None:
                raise ValueError(f"illegal move {move.to_json()}: {reason}")
        m = move.module
        new_c = self.projected_center(move)
        # Drop the mover's old connections on both sides.
        for k in range(N_CONNECTORS):
            o = self.nb[m, k]
            if o != FREE:
                self.nb[o][self.nb[o] == m] = FREE
        self.nb[m] = FREE
        self.centers[m] = new_c
        self.id_at[m] = (self.id_at[m] + move.direction) % N_CONNECTORS
        self._key = None
        self._tree = None
        self._art = None
        self._cut = {}
        self._detect(m, self._near(m, _SEARCH_RADIUS))

    def after(self, move: Move, check: bool = True) -> Collective:
        """A copy with ``move`` applied."""
        new = self.copy()
        new.apply(move, check=check)
        return new

    def iter_moves(self) -> Iterator[Move]:
        yield from self.legal_moves()


def _arc_distance(x: float, y: float, radius: float, a0: float, a1: float) -> float:
    """Distance from (x, y) to the arc of ``radius`` about the origin between angles a0 and a1.

    Scalar twin of :func:`planners.geometry.distance_to_arc` (tested against it) for the hot path.
    """
    lo, span = (a0, a1 - a0) if a1 >= a0 else (a1, a0 - a1)
    ang = (math.atan2(y, x) - lo) % (2.0 * math.pi)
    if ang <= span:
        return abs(math.hypot(x, y) - radius)
    return min(
        math.hypot(x - radius * math.cos(a0), y - radius * math.sin(a0)),
        math.hypot(x - radius * math.cos(a1), y - radius * math.sin(a1)),
    )


def _separates(nb: np.ndarray, v: int) -> bool:
    """Whether removing ``v`` splits its neighbours into different components (local search).

    One breadth-first search per neighbour of v, never entering v, expanded one module at a time
    in turn; searches that meet are merged (union-find). All merged: v is not a cut vertex. A
    group whose frontier empties before meeting the others: v separates it from them.
    """
    starts = sorted({int(j) for j in nb[v] if j != FREE})
    if len(starts) <= 1:
        return False
    parent = list(range(len(starts)))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner = {s: k for k, s in enumerate(starts)}
    owner[v] = -1
    queues: dict[int, list[int]] = {k: [s] for k, s in enumerate(starts)}
    heads: dict[int, int] = {k: 0 for k in queues}
    groups = len(starts)
    while True:
        for g in list(queues):
            if g not in queues:
                continue  # merged away during this round
            q = queues[g]
            if heads[g] >= len(q):
                return True  # this group is exhausted without reaching the others
            u = q[heads[g]]
            heads[g] += 1
            for w in nb[u]:
                w = int(w)
                if w == FREE or w == v:
                    continue
                o = owner.get(w)
                if o is None:
                    owner[w] = g
                    q.append(w)
                    continue
                a, b = find(o), find(g)
                if a != b:
                    parent[a] = b
                    # move a's pending frontier into b
                    queues[b].extend(queues[a][heads[a] :])
                    del queues[a], heads[a]
                    groups -= 1
                    if groups == 1:
                        return False
                    g = b
                    q = queues[b]


def _articulation_points(nb: np.ndarray) -> np.ndarray:
    """Articulation points of the undirected graph given by a neighbour table (iterative Tarjan)."""
    n = len(nb)
    adj = [sorted({int(j) for j in row if j != FREE}) for row in nb]
    disc = [-1] * n
    low = [0] * n
    art = np.zeros(n, dtype=bool)
    timer = 0
    for root in range(n):
        if disc[root] != -1:
            continue
        disc[root] = low[root] = timer
        timer += 1
        root_children = 0
        stack = [(root, -1, iter(adj[root]))]
        while stack:
            v, parent, it = stack[-1]
            advanced = False
            for w in it:
                if disc[w] == -1:
                    disc[w] = low[w] = timer
                    timer += 1
                    if v == root:
                        root_children += 1
                    stack.append((w, v, iter(adj[w])))
                    advanced = True
                    break
                if w != parent:
                    low[v] = min(low[v], disc[w])
            if advanced:
                continue
            stack.pop()
            if parent != -1:
                low[parent] = min(low[parent], low[v])
                if parent != root and low[v] >= disc[parent]:
                    art[parent] = True
        if root_children > 1:
            art[root] = True
    return art

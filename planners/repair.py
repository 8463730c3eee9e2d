"""Plan repair: bring one module back onto a plan by moving it alone (not in the paper).

When a planned move fails physically, the executor re-synchronises the kinematic state to where
the mover actually came to rest (docs/executor.md). Every other module is where the plan expects
it, so the plan's remaining moves are legal again as soon as the mover stands where the failed
move should have put it. :func:`mover_path` looks for the shortest such sequence of moves of that
one module (the rest of the collective held still, every move legal by the paper's properties
1-3, moves refused in a state skipped), by breadth-first search over its positions. It is a
repair, not a planner: it costs a few hundred legal-move tests where re-planning a 100-module
collective from scratch costs seconds (docs/speed.md).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from .world import Collective, Move

REPAIR_TOL_R: float = 1e-6
"""The mover is back on the plan when its centre is this close to the planned one (R units)."""


def mover_path(
    col: Collective,
    mover: int,
    target: np.ndarray,
    max_moves: int,
    refused: Mapping[bytes, set[Move] | frozenset[Move]] | None = None,
) -> list[Move] | None:
    """The fewest moves of ``mover`` alone that bring its centre to ``target``, or None.

    Args:
        col: the collective now (not modified).
        mover: the module to move; every other module stays where it is.
        target: the centre (R units) the mover must reach.
        max_moves: the longest repair looked for (0: only "already there").
        refused: moves refused per state (``Collective.state_key()``), e.g. those that failed
            physically from it, on top of ``col.forbidden``.

    Returns [] when the mover already stands at ``target``; None when no repair of at most
    ``max_moves`` moves exists.
    """
    target = np.asarray(target, dtype=float)
    if float(np.hypot(*(col.centers[mover] - target))) <= REPAIR_TOL_R:
        return []
    refused = refused or {}
    start = col.copy()
    seen = {start.state_key()}  # only the mover moves: the state is its position
    frontier: deque[tuple[Collective, list[Move]]] = deque([(start, [])])
    while frontier:
        state, path = frontier.popleft()
        if len(path) >= max_moves:
            continue
        banned = refused.get(state.state_key(), ())
        for mv in state.moves_of(mover):
            if mv in banned:
                continue
            nxt = state.after(mv, check=False)
            here = nxt.centers[mover]
            if float(np.hypot(*(here - target))) <= REPAIR_TOL_R:
                return [*path, mv]
            k = nxt.state_key()
            if k not in seen:
                seen.add(k)
                frontier.append((nxt, [*path, mv]))
    return None


__all__ = ["REPAIR_TOL_R", "mover_path"]

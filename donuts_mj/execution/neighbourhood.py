"""The local dynamic scene of one move: the mover (and optionally its neighbourhood) simulated,
the rest of the collective held static.

Executing a plan move by move with the whole collective in MuJoCo costs ~N times the physics of one
module per simulated second; a gear-like move lasts 1-2 s simulated. Most of the collective does
nothing during a move, so each move gets its own small scene (``build_local_scene``):

* **dynamic** modules: full DONUT models (12 rigid zones, flexible hinges, table feet), free on
  the table. Which ones is the ``hops`` setting: ``0`` the mover only (the same situation as
  ``donuts_mj.primitives.trial``'s ``fixed`` pivot hold that the gear primitive was tuned in), ``1`` the
  mover and every module touching it (the pivot included), ``k`` those within k contacts of the
  mover, ``None`` (``"full"``) every module of the collective (reference dynamics). The default,
  :data:`DEFAULT_HOPS` = 2, also frees the pivot's own neighbours: it is the smallest neighbourhood
  that gave the same outcomes as full dynamics in ``experiments.neighbourhood_check`` (hops 0 and 1
  hold the pivot too still and achieve moves that full dynamics does not; docs/executor.md);
* **static** modules: every other module whose ring can touch a dynamic module or reach its magnets
  during the move (centre within ``static_reach_R`` of a dynamic module), built as a rigid, jointless
  ring fixed to the world at its rest shape (``builder.static_module_spec``: the same collision
  geometry and 12 SEP sites as a dynamic module), so contacts and magnet forces on the dynamic
  modules are unchanged, but no degrees of freedom and no floor contact. Static-static pairs cost
  nothing (MuJoCo skips bodies welded to the world);
* every other module is left out (it can neither touch nor pull a dynamic module).

SEP levels of all scene modules go into one ``SEPBank``; static modules keep theirs. Module ids in
the scene are local (``m00`` = the mover, ``m01`` = the pivot, then the other dynamic modules,
then the static ones); ``LocalScene.global_ids`` maps them back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.execution.settings import DEFAULT_STATIC_REACH_R
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import Profile
from donuts_mj.sim import Simulation


@dataclass
class LocalScene:
    """A compiled local scene: the simulation, and which collective module each scene module is."""

    sim: Simulation
    bank: SEPBank
    global_ids: list[int]  # scene module i is collective module global_ids[i]
    dynamic: list[int]  # global ids of the dynamic modules (mover first, then pivot if dynamic)
    compile_s: float

    @property
    def local_of(self) -> dict[int, int]:
        return {g: i for i, g in enumerate(self.global_ids)}


def contact_hops(adjacency: Sequence[Sequence[int]], start: int, hops: int) -> list[int]:
    """Modules within ``hops`` contacts of ``start`` (breadth-first; ``start`` first)."""
    seen = [start]
    frontier = [start]
    for _ in range(max(0, hops)):
        nxt = []
        for i in frontier:
            for j in adjacency[i]:
                if j not in seen:
                    seen.append(j)
                    nxt.append(j)
        frontier = nxt
    return seen


def choose_modules(
    centres_R: np.ndarray,
    adjacency: Sequence[Sequence[int]],
    mover: int,
    pivot: int,
    hops: int | None,
    static_reach_R: float = DEFAULT_STATIC_REACH_R,
) -> tuple[list[int], list[int]]:
    """(dynamic, static) global ids for a move of ``mover`` about ``pivot``.

    ``hops=None``: every module dynamic. Otherwise the modules within ``hops`` contacts of the
    mover are dynamic (mover first; the pivot second when it is among them) and every other
    module within ``static_reach_R`` of a dynamic one is static.
    """
    n = len(centres_R)
    if hops is None:
        dyn = [mover] + ([pivot] if pivot != mover else []) + [i for i in range(n) if i not in (mover, pivot)]
        return dyn, []
    dyn = contact_hops(adjacency, mover, hops)
    if pivot in dyn:
        dyn.remove(pivot)
        dyn.insert(1, pivot)
    d = np.linalg.norm(centres_R[:, None, :] - centres_R[None, dyn, :], axis=-1).min(axis=1)
    static = [i for i in np.flatnonzero(d < static_reach_R).tolist() if i not in dyn]
    if pivot not in dyn and pivot not in static:
        static.insert(0, pivot)
    return dyn, static


def build_local_scene(
    centres_R: np.ndarray,
    thetas_rad: np.ndarray,
    levels: np.ndarray,
    profile: Profile,
    dynamic: Sequence[int],
    static: Sequence[int],
    obstacles_R: Sequence[np.ndarray] = (),
    *,
    ramp: bool = True,
) -> LocalScene:
    """Compile the scene of ``dynamic`` (free) and ``static`` (fixed) modules of a collective.

    ``centres_R`` (N, 2) R, ``thetas_rad`` (N,) and ``levels`` (N, 12) are the whole collective's;
    only the listed modules are built. No overlap check: the caller's kinematic state is valid
    (centres >= 1.9715 R apart, the kinematic collision distance).
    """
    import time

    t0 = time.perf_counter()
    ids = list(dynamic) + list(static)
    if len(set(ids)) != len(ids) or not ids:
        raise DonutsError("a local scene needs distinct modules")
    owner = None
    if static:
        # Static-static magnet pairs move nothing: give every static module one shared group so
        # the force field skips them (SEPs of one group do not interact); dynamic-static pairs stay.
        owner = np.repeat(np.arange(len(ids)), N_CONNECTORS)
        owner[len(dynamic) * N_CONNECTORS :] = len(ids)
    layout = Layout.of(np.asarray(centres_R, dtype=float)[ids], np.asarray(thetas_rad, dtype=float)[ids], obstacles_R)
    col = build_collective(layout, profile, frozen=range(len(dynamic), len(ids)), check=False, sep_groups=owner)
    model, handles = col.model, col.handles
    data = col.make_data()
    lv = np.asarray(levels, dtype=float)[ids]
    bank = SEPBank(len(ids), profile.sep_params(), lv, ramp=ramp)
    sim = Simulation(model, data, profile, bank, handles, owner=owner)
    return LocalScene(sim, bank, ids, list(dynamic), time.perf_counter() - t0)

"""From a kinematic move to SEP pulses: the gear-like primitive rotated onto the SEPs that face each
other, mirrored for a clockwise move, polarity-matched to the existing bond, after the pulses that
release the mover's other bonds and make the pivot bond N-S (docs/executor.md, "Move -> pulses")."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, N_CONNECTORS, PULSE_S
from donuts_mj.magnets.law import NORTH, OFF, SOUTH
from donuts_mj.primitives.schedules import MOVER, PIVOT, Primitive
from planners.world import CCW, Collective, Move

SCHEMA = "donuts-execution/1"
SAMPLE_S = 0.01  # s, how often the mover is measured during a move


@dataclass(frozen=True)
class PlannedPulses:
    """``count`` pulses of ``kind`` into ``seps`` of collective module ``module`` from ``t_s``."""

    t_s: float
    module: int
    seps: tuple[int, ...]
    kind: int
    count: int
    purpose: str = "move"  # "release", "bond" or "move"

    def to_json(self) -> dict:
        return {
            "t_s": round(self.t_s, 6),
            "module": self.module,
            "seps": list(self.seps),
            "kind": {NORTH: "N", SOUTH: "S", OFF: "O"}[self.kind],
            "count": self.count,
            "purpose": self.purpose,
        }


def facing_sep(theta_rad: float, angle_rad: float) -> int:
    """The SEP of a module with orientation ``theta_rad`` whose face points closest to ``angle_rad``."""
    return int(round((angle_rad - theta_rad) / CONNECTOR_PITCH_RAD)) % N_CONNECTORS


def move_pulses(
    prim: Primitive,
    move: Move,
    centres_R: np.ndarray,
    thetas_rad: np.ndarray,
    levels: np.ndarray,
    neighbours: Sequence[int],
    *,
    lead_s: float = 0.1,
    gap_s: float = 0.05,
    pulse_s: float = PULSE_S,
) -> tuple[list[PlannedPulses], dict[str, Any]]:
    """The concrete pulses of the gear-like primitive for a kinematic ``move``.

    Args:
        prim: the primitive, written for a CCW move, pivot SEP 0 touching mover SEP 6.
        move: mover, pivot, direction (CW = +1, CCW = -1).
        centres_R, thetas_rad: the collective's kinematic centres (R) and module orientations.
        levels: (N, 12) current SEP levels (each module's own numbering).
        neighbours: the mover's other touching modules (their bonds are released first).
        lead_s: earliest start of the primitive's own pulses (s; its built-in 0.2 s x time_scale
            settling lead is replaced by this: the scene starts seated).
        pulse_s: one bank charge (s): the profile's ``sep.pulse_s``, as the bank that runs them.
    Returns:
        (pulses, info): the pulses in time order and the mapping used (facing SEPs, mirror sign,
        polarity, expected orbit and turn in degrees, schedule end).
    """
    m, p = move.module, move.pivot
    sgn = +1 if move.direction == CCW else -1  # +1: the primitive as written; -1: mirrored
    v = centres_R[m] - centres_R[p]
    a0 = math.atan2(v[1], v[0])
    kp = facing_sep(thetas_rad[p], a0)
    km = facing_sep(thetas_rad[m], a0 + math.pi)

    def map_sep(role: str, s: int) -> int:
        return (kp + sgn * s) % N_CONNECTORS if role == PIVOT else (km + sgn * (s - 6)) % N_CONNECTORS

    init = prim.initial_levels()
    polarity = bond_polarity(float(levels[p, kp]), float(levels[m, km]), init[PIVOT][0], init[MOVER][6])
    out: list[PlannedPulses] = []
    busy: dict[int, float] = {}

    def add(t: float, module: int, seps: tuple[int, ...], kind: int, count: int, purpose: str) -> None:
        start = max(t, busy.get(module, 0.0))
        out.append(PlannedPulses(start, module, seps, kind, count, purpose))
        busy[module] = start + count * pulse_s

    # release: the mover's other on SEPs, and the on SEPs of other neighbours that face the mover
    mine = tuple(int(s) for s in np.flatnonzero(np.abs(levels[m]) > 1e-6) if s != km)
    if mine:
        add(0.0, m, mine, OFF, 1, "release")
    for q in neighbours:
        if q == p:
            continue
        w = centres_R[m] - centres_R[q]
        kq = facing_sep(thetas_rad[q], math.atan2(w[1], w[0]))
        if abs(levels[q, kq]) > 1e-6:
            add(0.0, q, (kq,), OFF, 1, "release")
    # bond: the primitive's initial levels (times the polarity that matches the existing bond)
    for role, module in ((PIVOT, p), (MOVER, m)):
        for s, lv in enumerate(init[role]):
            if lv == 0.0:
                continue
            k = map_sep(role, s)
            want = polarity * lv
            if abs(levels[module, k] - want) > 0.1:
                add(0.0, module, (k,), NORTH if want > 0 else SOUTH, 5, "bond")
    t_prep = max(busy.values(), default=0.0)
    t0 = max(lead_s, t_prep + (gap_s if out else 0.0))
    first = min((e.time_s for e in prim.events), default=0.0)
    for e in sorted(prim.events, key=lambda e: e.time_s):
        module = p if e.role == PIVOT else m
        seps = tuple(map_sep(e.role, s) for s in e.seps)
        kind = e.kind if e.kind == OFF else (NORTH if polarity * e.kind > 0 else SOUTH)
        add(t0 + e.time_s - first, module, seps, kind, e.count, "move")
    end = max(busy.values(), default=0.0)
    info = {
        "pivot_sep": kp,
        "mover_sep": km,
        "mirror": sgn,
        "polarity": polarity,
        "expected_orbit_deg": sgn * prim.expected_orbit_deg,
        "expected_turn_deg": sgn * prim.expected_turn_deg,
        "schedule_end_s": end,
        "contact_angle_rad": a0,
    }
    return sorted(out, key=lambda q: q.t_s), info


def bond_polarity(pivot_level: float, mover_level: float, prim_pivot: float, prim_mover: float) -> int:
    """+1 or -1: the sign that maps the primitive's contact pair (pivot SEP 0, mover SEP 6 as written)
    onto the bond the collective has there, so that the bond is kept, not flipped. Dipole forces
    are unchanged by a global sign flip, so the mirrored polarity is the same move."""
    for have, want in ((pivot_level, prim_pivot), (mover_level, prim_mover)):
        if abs(have) > 0.1 and want != 0.0:
            return 1 if (have > 0) == (want > 0) else -1
    return 1


def initial_bond_levels(col: Collective, thetas_rad: np.ndarray) -> np.ndarray:
    """(N, 12) levels with every touching pair bonded: lower id north, higher id south."""
    lv = np.zeros((col.n, N_CONNECTORS))
    for i, j in col.edges():
        v = col.centers[j] - col.centers[i]
        a = math.atan2(v[1], v[0])
        lv[i, facing_sep(thetas_rad[i], a)] = 1.0
        lv[j, facing_sep(thetas_rad[j], a + math.pi)] = -1.0
    return lv

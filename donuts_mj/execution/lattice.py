"""Snapping a physical pose back onto the kinematic lattice (the planners' state after a failed move)."""

from __future__ import annotations

import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, N_CONNECTORS
from planners.geometry import COLLISION_DIST
from planners.geometry import R as R_PLAN
from planners.world import Collective

SCHEMA = "donuts-execution/1"
SAMPLE_S = 0.01  # s, how often the mover is measured during a move


def snap_module(col: Collective, module: int, position_R: np.ndarray) -> np.ndarray:
    """The valid kinematic position of ``module`` nearest to its measured ``position_R``.

    Candidates: 2R from any other module at a multiple of 30 deg (where a module's connector
    touches another's in the kinematic model), at least ``COLLISION_DIST`` from every other
    module, outside every obstacle, and such that the collective stays connected. The module's
    current kinematic position is always a candidate (it was valid), so there is always an answer.
    """
    others = np.delete(np.arange(col.n), module)
    oc = col.centers[others]
    pos = np.asarray(position_R, dtype=float)
    cands = [col.centers[module].copy()]
    near = others[np.linalg.norm(oc - pos, axis=1) < 6.0 * R_PLAN]
    angles = np.arange(N_CONNECTORS) * CONNECTOR_PITCH_RAD
    ring = 2.0 * R_PLAN * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for j in near:
        cands.extend(col.centers[j] + ring)
    cands_arr = np.array(cands)
    order = np.argsort(np.linalg.norm(cands_arr - pos, axis=1), kind="stable")
    for idx in order:
        c = cands_arr[idx]
        if idx != 0:
            if np.min(np.linalg.norm(oc - c, axis=1)) < COLLISION_DIST:
                continue
            if _in_obstacle(col, c):
                continue
            trial = col.copy()
            trial.centers = col.centers.copy()
            trial.centers[module] = c
            if not Collective(trial.centers, col.obstacles).is_connected():
                continue
        return c.copy()
    return col.centers[module].copy()  # pragma: no cover - index 0 always qualifies


def _in_obstacle(col: Collective, c: np.ndarray) -> bool:
    if not len(col.obstacles):
        return False
    return col.obstacles.overlapping_disc(np.asarray(c, dtype=float), R_PLAN) is not None


def snap_angle(theta_rad: float) -> float:
    """Nearest multiple of 30 deg, wrapped to (-pi, pi]: k * 30 deg with k in -5..6, so that
    angles a turn apart snap to the same float (the executor's lookahead compares states exactly)."""
    k = round(theta_rad / CONNECTOR_PITCH_RAD) % N_CONNECTORS
    return (k - N_CONNECTORS if k > N_CONNECTORS // 2 else k) * CONNECTOR_PITCH_RAD


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0

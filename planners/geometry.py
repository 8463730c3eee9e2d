"""Geometry constants and pure geometric helpers of the kinematic DONUT world.

Units: lengths in module radii R (R = 1 planning unit = 23 mm on the hardware, paper section 3.1:
46 mm diameter). Angles in radians unless a name ends in ``_deg``.

Conventions (see docs/kinematics.md):

* Connector ``k`` (0-based, 0..11) of every module sits at the **inertial** angle ``k * 30 deg``
  counted counter-clockwise from +x, at distance R from the module centre. Connector 0 = east,
  3 = north, 6 = west, 9 = south. The original simulator numbers them 1..12 (SPEC 1.3); add one.
* CW and CCW are meant in the usual y-up world frame: a CW move decreases the mover's polar angle
  about its pivot. ``direction = +1`` is CW and ``-1`` is CCW, matching the paper's control input
  ``u`` (Eq. 2-3: u = +1 CW, u = -1 CCW).
"""

from __future__ import annotations

import math

import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, N_CONNECTORS

R: float = 1.0
"""Module radius in planning units."""

HARDWARE_RADIUS_MM: float = 22.9183
"""Module radius of the hardware, mm (the original simulator's ``botRad`` = 144 mm / 2 pi)."""

STEP_RAD: float = CONNECTOR_PITCH_RAD
"""One move orbits the mover 30 degrees about its pivot (paper Eq. 2); N_CONNECTORS = 12."""

CONNECT_TOL: float = 0.05
"""Two connectors touch when they coincide within this box half-width (SPEC 2; R units)."""

COLLISION_DIST: float = 1.9715
"""Centre distance below which two modules overlap (SPEC 1.1 uses 1.971497; R units).

Modules of a random configuration sit at ``BOT_DIAM`` = 1.981 from each other, so a threshold
just below that treats them as touching, not overlapping."""

BOT_DIAM: float = 208.0 / 105.0
"""The original simulator's module diameter (SPEC 1.2): the spacing of random configurations."""

OVERLAP_REFUSE_DIST: float = 1.9
"""A scenario whose module centres are closer than this is refused as overlapping (R units)."""

CONNECTOR_ANGLES = np.arange(N_CONNECTORS) * STEP_RAD
UNIT = np.stack([np.cos(CONNECTOR_ANGLES), np.sin(CONNECTOR_ANGLES)], axis=1)
"""Unit vectors of the 12 connector directions, shape (12, 2)."""


def wrap(k: int) -> int:
    """Cyclic connector index in 0..11."""
    return k % N_CONNECTORS


def opposite(k: int) -> int:
    """The connector facing ``k`` on a touching partner."""
    return (k + 6) % N_CONNECTORS


def unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def arc_points(center: np.ndarray, radius: float, a0: float, a1: float, n: int = 16) -> np.ndarray:
    """Points of the arc about ``center`` from angle ``a0`` to ``a1`` (either order), shape (n, 2)."""
    t = np.linspace(a0, a1, n)
    return center + radius * np.stack([np.cos(t), np.sin(t)], axis=1)


def distance_to_arc(points: np.ndarray, center: np.ndarray, radius: float, a0: float, a1: float) -> np.ndarray:
    """Euclidean distance of each of ``points`` (M, 2) to the circular arc from ``a0`` to ``a1``.

    The arc is the short way between the two angles (|a1 - a0| < pi), as a 30-degree move is.
    """
    points = np.atleast_2d(points)
    rel = points - center
    lo, span = (a0, a1 - a0) if a1 >= a0 else (a1, a0 - a1)
    ang = np.mod(np.arctan2(rel[:, 1], rel[:, 0]) - lo, 2.0 * math.pi)
    on_arc = ang <= span
    radial = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - radius)
    e0 = center + radius * unit(a0)
    e1 = center + radius * unit(a1)
    ends = np.minimum(np.hypot(*(points - e0).T), np.hypot(*(points - e1).T))
    return np.where(on_arc, radial, ends)

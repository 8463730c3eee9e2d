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
from collections.abc import Sequence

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


def _on_arc(x: float, y: float, lo: float, span: float) -> bool:
    """Whether the direction (x, y) lies within the arc's angles [lo, lo + span] (mod 2 pi)."""
    return (math.atan2(y, x) - lo) % (2.0 * math.pi) <= span


def _point_arc(
    px: float,
    py: float,
    cx: float,
    cy: float,
    radius: float,
    lo: float,
    span: float,
    e: tuple[float, float, float, float],
) -> float:
    """Distance of point (px, py) to the arc (centre c, ``radius``, angles lo..lo+span, end points e)."""
    rx, ry = px - cx, py - cy
    if _on_arc(rx, ry, lo, span):
        return abs(math.hypot(rx, ry) - radius)
    return min(math.hypot(px - e[0], py - e[1]), math.hypot(px - e[2], py - e[3]))


def _point_segment(px: float, py: float, ax: float, ay: float, dx: float, dy: float, len2: float) -> float:
    t = ((px - ax) * dx + (py - ay) * dy) / len2 if len2 > 0 else 0.0
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


def arc_segment_distance(
    center: Sequence[float] | np.ndarray,
    radius: float,
    a0: float,
    a1: float,
    segments: Sequence[Sequence[float]],
    stop_below: float = -1.0,
    upper: float = math.inf,
) -> float:
    """Exact Euclidean distance between a circular arc and the nearest of ``segments``.

    The arc is the short way from angle ``a0`` to ``a1`` about ``center`` (|a1 - a0| < pi);
    ``segments`` are (ax, ay, bx, by) tuples. The minimum distance between a segment and an arc is
    attained (i) at a segment end point, (ii) at an arc end point, (iii) where they cross
    (distance 0), or (iv) at an interior pair whose connecting line is normal to both: the
    segment point is then the foot F of the perpendicular from the arc's centre, the arc point on
    the line through the centre and F. Every candidate is the distance of an actual pair of
    points, so the minimum over them is exact (no polygonised arc or swept disc).

    For a collision test: distances of ``upper`` or more are reported as ``upper`` (segments that
    cannot come nearer are skipped cheaply), and the scan stops once one is below ``stop_below``.
    """
    cx, cy = float(center[0]), float(center[1])
    lo, span = (a0, a1 - a0) if a1 >= a0 else (a1, a0 - a1)
    e = (cx + radius * math.cos(a0), cy + radius * math.sin(a0), cx + radius * math.cos(a1), cy + radius * math.sin(a1))
    r2 = radius * radius
    best = upper
    for ax, ay, bx, by in segments:
        dx, dy = bx - ax, by - ay
        len2 = dx * dx + dy * dy
        # Every point p of the segment is at least | |p - c| - radius | from the arc: skip a segment
        # wholly outside the annulus radius +- best (it cannot improve on the best so far).
        near_c = _point_segment(cx, cy, ax, ay, dx, dy, len2)
        if near_c >= radius + best or max(math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy)) <= radius - best:
            continue
        # (i) segment end points to the arc, (ii) arc end points to the segment
        d = min(
            _point_arc(ax, ay, cx, cy, radius, lo, span, e),
            _point_arc(bx, by, cx, cy, radius, lo, span, e),
            _point_segment(e[0], e[1], ax, ay, dx, dy, len2),
            _point_segment(e[2], e[3], ax, ay, dx, dy, len2),
        )
        if len2 > 0 and d > 0:
            rx, ry = ax - cx, ay - cy
            qb = rx * dx + ry * dy
            # (iii) crossings |a + t (b - a) - c| = radius with t in [0, 1], on the arc
            disc = qb * qb - len2 * (rx * rx + ry * ry - r2)
            if disc >= 0:
                root = math.sqrt(disc)
                for t in ((-qb - root) / len2, (-qb + root) / len2):
                    if 0.0 <= t <= 1.0 and _on_arc(rx + t * dx, ry + t * dy, lo, span):
                        d = 0.0
            # (iv) the foot of the perpendicular from the centre, inside the segment
            t = -qb / len2
            if d > 0 and 0.0 < t < 1.0:
                fx, fy = rx + t * dx, ry + t * dy
                rf = math.hypot(fx, fy)
                if rf > 0 and _on_arc(fx, fy, lo, span):
                    d = min(d, abs(rf - radius))
                if rf > 0 and _on_arc(-fx, -fy, lo, span):
                    d = min(d, rf + radius)
        if d < best:
            best = d
            if best < stop_below:
                return best
    return best

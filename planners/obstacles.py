"""Static polygonal obstacles and the exact swept-disc collision test of a move.

A move orbits the mover's centre along a circular arc (radius 2R about its pivot, paper Eq. 2);
the area its disc sweeps is every point within R of that arc. The swept disc meets an obstacle
exactly when the distance from the arc to the obstacle is below R, or the arc lies inside it.
That distance is computed in closed form from the arc to every edge of the polygon
(:func:`planners.geometry.arc_segment_distance`), with no polygonised disc or sampled arc; shapely
is kept for validity, point-in-polygon and the distance of a point (a module at rest).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import Point, Polygon
from shapely.strtree import STRtree

from .errors import ScenarioError
from .geometry import R, arc_segment_distance

TOUCH_TOL: float = 1e-9
"""A module whose disc comes within this distance (R units) of an obstacle touches it; only a
deeper overlap is a collision. Touching is allowed, so a module resting against an obstacle may
still move along or away from it."""


def _rings(shape) -> list[np.ndarray]:
    """Vertex rings (closed, first vertex repeated) of a polygon or of every part of a multi-polygon."""
    parts = getattr(shape, "geoms", [shape])
    out = []
    for part in parts:
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        out.append(np.asarray(part.exterior.coords, dtype=float))
        out.extend(np.asarray(h.coords, dtype=float) for h in part.interiors)
    return out


@dataclass
class ObstacleField:
    """A set of static polygons in R units, with their edges and bounding circles for collision queries."""

    polygons: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.shapes: list = []
        for i, poly in enumerate(self.polygons):
            arr = np.asarray(poly, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
                raise ScenarioError(f"obstacle {i} must be a list of at least 3 [x, y] vertices")
            if not np.all(np.isfinite(arr)):
                raise ScenarioError(f"obstacle {i} has a non-finite vertex")
            shape = Polygon(arr)
            if not shape.is_valid:
                shape = shapely.make_valid(shape)
            if shape.area <= 0:
                raise ScenarioError(f"obstacle {i} has zero area")
            self.shapes.append(shape)
        self.polygons = [np.asarray(p, dtype=float) for p in self.polygons]
        self._tree = STRtree(self.shapes) if self.shapes else None
        # per obstacle: edge start and end points, and a bounding circle (centre, radius)
        self._edges: list[list[tuple[float, float, float, float]]] = []
        self._circles = np.zeros((len(self.shapes), 3))
        for i, shape in enumerate(self.shapes):
            rings = _rings(shape)
            a = np.concatenate([r[:-1] for r in rings])
            b = np.concatenate([r[1:] for r in rings])
            self._edges.append([tuple(v) for v in np.concatenate([a, b], axis=1).tolist()])
            lo, hi = a.min(axis=0), a.max(axis=0)
            mid = (lo + hi) / 2
            self._circles[i] = (mid[0], mid[1], float(np.hypot(*(a - mid).T).max()))
        for shape in self.shapes:
            shapely.prepare(shape)

    def __len__(self) -> int:
        return len(self.shapes)

    def contains_point(self, xy: Sequence[float] | np.ndarray) -> int | None:
        """Index of an obstacle containing the point (boundary included), or None."""
        if self._tree is None:
            return None
        pt = Point(float(xy[0]), float(xy[1]))
        for i in self._tree.query(pt, predicate="intersects"):
            return int(i)
        return None

    def _near(self, xy: np.ndarray, reach: float) -> np.ndarray:
        """Indices of obstacles whose bounding circle comes within ``reach`` of point ``xy``."""
        c = self._circles
        return np.flatnonzero(np.hypot(c[:, 0] - xy[0], c[:, 1] - xy[1]) <= reach + c[:, 2])

    def overlapping_disc(self, center: np.ndarray, radius: float = R) -> int | None:
        """Index of an obstacle overlapping a disc (a module at rest), or None (touching is no overlap)."""
        xy = np.asarray(center, dtype=float)
        pt = Point(float(xy[0]), float(xy[1]))
        for i in self._near(xy, radius):
            if float(shapely.distance(pt, self.shapes[int(i)])) < radius - TOUCH_TOL:
                return int(i)
        return None

    def nearest_points(self, center: np.ndarray, reach: float) -> list[np.ndarray]:
        """The nearest point of each obstacle that comes within ``reach`` of the point ``center``."""
        xy = np.asarray(center, dtype=float)
        pt = Point(float(xy[0]), float(xy[1]))
        out = []
        for i in self._near(xy, reach):
            shape = self.shapes[int(i)]
            if float(shapely.distance(pt, shape)) < reach:
                q = shapely.ops.nearest_points(shape, pt)[0]
                out.append(np.array([q.x, q.y]))
        return out

    def sweep_distance(
        self,
        pivot_center: np.ndarray,
        a0: float,
        a1: float,
        orbit: float = 2 * R,
        reach: float = R,
        stop_below: float = -1.0,
        upper: float = math.inf,
    ) -> tuple[float, int | None]:
        """Distance from a mover's centre arc to the nearest obstacle, and that obstacle's index.

        The arc has radius ``orbit`` about ``pivot_center``, from polar angle ``a0`` to ``a1``. The
        distance is 0 when the arc starts inside an obstacle. Obstacles farther than ``reach`` from
        the whole orbit circle are not looked at (``(inf, None)`` if none is nearer). The scan
        stops at the first obstacle nearer than ``stop_below``; distances of ``upper`` or more are
        reported as ``upper`` (see :func:`planners.geometry.arc_segment_distance`).
        """
        pc = np.asarray(pivot_center, dtype=float)
        best, which = np.inf, None
        for i in self._near(pc, orbit + reach):
            i = int(i)
            d = arc_segment_distance(pc, orbit, a0, a1, self._edges[i], stop_below, upper)
            if d > 0:  # no edge crossed: the arc is wholly inside or outside; test its start point
                sx, sy = pc[0] + orbit * math.cos(a0), pc[1] + orbit * math.sin(a0)
                cx, cy, cr = self._circles[i]
                if (sx - cx) ** 2 + (sy - cy) ** 2 <= cr * cr and shapely.contains_xy(self.shapes[i], sx, sy):
                    d = 0.0
            if d < best:
                best, which = d, i
                if best < stop_below:
                    break
        return best, which

    def blocks_sweep(
        self, pivot_center: np.ndarray, a0: float, a1: float, orbit: float = 2 * R, radius: float = R
    ) -> int | None:
        """Index of an obstacle hit by a module disc (``radius``) swept along an orbit arc, or None.

        Exact: hit when the distance from the centre's arc to the obstacle is below ``radius`` (by
        more than :data:`TOUCH_TOL`), or the arc lies inside it.
        """
        if self._tree is None:
            return None
        limit = radius - TOUCH_TOL
        d, which = self.sweep_distance(pivot_center, a0, a1, orbit, reach=radius, stop_below=limit, upper=limit)
        return which if d < limit else None

    def enclosed_by(self, centers: np.ndarray, radius: float = R) -> list[int]:
        """Obstacles engulfed by a collective: reaching into a hole of the union of its module discs.

        A topological test, not a collision test: the discs are polygonised and grown to 1.5 module
        radii, so that a gap of less than one radius between two modules (which no module can pass)
        closes a ring, while a ring round an obstacle one module across still leaves a hole. An
        obstacle in such a hole is surrounded by modules that have flowed round it: the collective
        has engulfed it.
        """
        if not self.shapes or len(centers) < 3:
            return []
        from shapely.ops import unary_union

        union = unary_union([Point(float(x), float(y)).buffer(1.5 * radius, quad_segs=8) for x, y in centers])
        holes = [Polygon(ring) for part in getattr(union, "geoms", [union]) for ring in part.interiors]
        if not holes:
            return []
        return [i for i, shape in enumerate(self.shapes) if any(h.intersects(shape) for h in holes)]

    def to_json(self) -> list[list[list[float]]]:
        return [np.asarray(p).round(6).tolist() for p in self.polygons]

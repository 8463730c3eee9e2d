"""Static polygonal obstacles and the swept-area collision test of a move (shapely)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.strtree import STRtree

from .errors import ScenarioError
from .geometry import R, arc_points

SWEEP_CLEARANCE: float = 0.0143
"""The swept disc is shrunk by this much (R units) so that a module resting against an obstacle
(touching, as modules touch each other at 1.9715 < d <= 2) may still move along it."""


@dataclass
class ObstacleField:
    """A set of static polygons in R units, with a spatial index for collision queries."""

    polygons: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.shapes: list[Polygon] = []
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

    def __len__(self) -> int:
        return len(self.shapes)

    def contains_point(self, xy: Sequence[float]) -> int | None:
        """Index of an obstacle containing the point, or None."""
        if self._tree is None:
            return None
        pt = Point(float(xy[0]), float(xy[1]))
        for i in self._tree.query(pt, predicate="intersects"):
            return int(i)
        return None

    def overlapping_disc(self, center: np.ndarray, radius: float = R) -> int | None:
        """Index of an obstacle overlapping a disc (a module at rest), or None."""
        if self._tree is None:
            return None
        disc = Point(float(center[0]), float(center[1])).buffer(radius - SWEEP_CLEARANCE, quad_segs=8)
        for i in self._tree.query(disc, predicate="intersects"):
            return int(i)
        return None

    def blocks_sweep(self, pivot_center: np.ndarray, a0: float, a1: float, orbit: float = 2 * R) -> int | None:
        """Index of the first obstacle hit by a module disc swept along an orbit arc, or None.

        The mover's centre runs along the arc of radius ``orbit`` about ``pivot_center`` from polar
        angle ``a0`` to ``a1``; the swept area is that arc buffered by the module radius.
        """
        if self._tree is None:
            return None
        # Cheap reject: nothing within reach of the whole orbit circle.
        reach = Point(float(pivot_center[0]), float(pivot_center[1])).buffer(orbit + R, quad_segs=4)
        if len(self._tree.query(reach, predicate="intersects")) == 0:
            return None
        sweep = LineString(arc_points(pivot_center, orbit, a0, a1, 9)).buffer(R - SWEEP_CLEARANCE, quad_segs=8)
        hits = self._tree.query(sweep, predicate="intersects")
        return int(hits[0]) if len(hits) else None

    def to_json(self) -> list[list[list[float]]]:
        return [np.asarray(p).round(6).tolist() for p in self.polygons]

"""Sensing: light intensity (gradient tracking) and the four IR obstacle cones (paper 3.6).

Light: the original simulator does not model intensity; its "brightest module" is the module
closest to the goal (SPEC 1.7). We model intensity as a monotone decreasing function of the
distance to the source, optionally with seeded Gaussian noise, so that the noise-free brightest
module is exactly the original's closest module.

IR cones: each module has four IR sensors whose field of view was measured on the bench
(``data/ir_sensor_table.csv``, a copy of the original ``IRSensorData.xlsx`` sheet 2). The cone is
rebuilt from that table as the original does (SPEC 7.2): every cell with a reading > 0 becomes a
point at radius ``distance + 7 mm + R_hw`` and polar angle = bearing, and the boundary is MATLAB's
``boundary(x, y, 0.9)``, an alpha shape whose alpha is picked from the alpha spectrum.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np
from scipy.spatial import Delaunay
from shapely import affinity
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from .geometry import HARDWARE_RADIUS_MM, R

SENSOR_OFFSET_MM: float = 7.0
"""The original adds 7 mm between the module rim and the table's distance origin (SPEC 7.2)."""

BOUNDARY_SHRINK: float = 0.9
"""MATLAB boundary() shrink factor used by the original (SPEC 7.2)."""


# --------------------------------------------------------------------- light
@dataclass(frozen=True)
class LightModel:
    """Intensity I(d) = I0 / (1 + (d / d_half)^2): monotone in distance d (R units) to the source.

    ``noise_std`` is the standard deviation of additive Gaussian noise on each reading, relative
    to I0 (0 = noise free).
    """

    i0: float = 1.0
    d_half: float = 10.0
    noise_std: float = 0.0

    def intensity(self, distance: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        d = np.asarray(distance, dtype=float)
        out = self.i0 / (1.0 + (d / self.d_half) ** 2)
        if self.noise_std > 0:
            if rng is None:
                raise ValueError("a noisy light model needs an explicit numpy Generator")
            out = out + rng.normal(0.0, self.noise_std * self.i0, size=out.shape)
        return out


def module_intensities(
    centers: np.ndarray, goal: np.ndarray, light: LightModel | None = None, rng: np.random.Generator | None = None
) -> np.ndarray:
    light = light or LightModel()
    return light.intensity(np.hypot(*(np.asarray(centers) - goal).T), rng)


def brightest(
    centers: np.ndarray,
    goal: np.ndarray,
    light: LightModel | None = None,
    rng: np.random.Generator | None = None,
    exclude: set[int] | None = None,
) -> int:
    """Id of the brightest module (ties: lowest id), optionally excluding some ids."""
    lum = module_intensities(centers, goal, light, rng)
    if exclude:
        lum = lum.copy()
        lum[list(exclude)] = -np.inf
    return int(np.argmax(lum))


def darkness_order(
    centers: np.ndarray, goal: np.ndarray, light: LightModel | None = None, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Module ids from darkest (farthest) to brightest; ties by lowest id (stable sort)."""
    lum = module_intensities(centers, goal, light, rng)
    return np.argsort(lum, kind="stable")


# ------------------------------------------------------------------- IR cones
def ir_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bearings_deg (37,), distances_mm (11,), readings (37, 11)) of the measured IR table."""
    text = resources.files("planners").joinpath("data/ir_sensor_table.csv").read_text(encoding="utf-8")
    rows = list(csv.reader(text.splitlines()))
    distances = np.array([float(v) for v in rows[0][1:]])
    bearings = np.array([float(r[0]) for r in rows[1:]])
    values = np.array([[float(v) for v in r[1:]] for r in rows[1:]])
    return bearings, distances, values


def _circumradii(pts: np.ndarray, simplices: np.ndarray) -> np.ndarray:
    a, b, c = (pts[simplices[:, i]] for i in range(3))
    la = np.hypot(*(b - c).T)
    lb = np.hypot(*(a - c).T)
    lc = np.hypot(*(a - b).T)
    area2 = np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    with np.errstate(divide="ignore"):
        return np.where(area2 > 0, la * lb * lc / (2.0 * area2), np.inf)


def alpha_boundary(points: np.ndarray, shrink: float = BOUNDARY_SHRINK) -> Polygon:
    """MATLAB ``boundary(x, y, shrink)`` as the original simulator uses it (SPEC 7.2).

    Alpha shape = union of Delaunay triangles whose circumradius <= alpha. The critical alpha is
    the smallest one giving a single region covering every point; the distinct circumradii at or
    above it, sorted ascending, are indexed at ``max(ceil((1 - shrink) * count), 1)``. Holes are
    filled and the outer boundary is returned.
    """
    pts = np.asarray(points, dtype=float)
    tri = Delaunay(pts)
    radii = _circumradii(pts, tri.simplices)
    spectrum = np.unique(radii[np.isfinite(radii)])

    def shape(alpha: float):
        keep = tri.simplices[radii <= alpha + 1e-12]
        return unary_union([Polygon(pts[s]) for s in keep]) if len(keep) else Polygon()

    def covers_all(alpha: float) -> bool:
        shp = shape(alpha)
        if shp.is_empty or shp.geom_type != "Polygon":
            return False
        used = np.unique(tri.simplices[radii <= alpha + 1e-12])
        return len(used) == len(pts)

    lo, hi = 0, len(spectrum) - 1  # binary search for the critical alpha (monotone property)
    while lo < hi:
        mid = (lo + hi) // 2
        if covers_all(spectrum[mid]):
            hi = mid
        else:
            lo = mid + 1
    usable = spectrum[lo:]
    idx = max(math.ceil((1.0 - shrink) * len(usable)), 1) - 1
    poly = shape(usable[idx])
    return Polygon(poly.exterior)


@lru_cache(maxsize=1)
def ir_cone_local_mm() -> Polygon:
    """The field-of-view polygon of one IR sensor in its frame (axis = +y), in mm from the module centre."""
    bearings, distances, values = ir_table()
    pts = []
    for i, b in enumerate(bearings):
        for j, dist in enumerate(distances):
            if values[i, j] > 0:
                rad = dist + SENSOR_OFFSET_MM + HARDWARE_RADIUS_MM
                pts.append((rad * math.cos(math.radians(b)), rad * math.sin(math.radians(b))))
    return alpha_boundary(np.array(pts))


@lru_cache(maxsize=1)
def ir_cone_local() -> Polygon:
    """The cone in R units (local frame, sensor axis = +y)."""
    return affinity.scale(ir_cone_local_mm(), 1 / HARDWARE_RADIUS_MM, 1 / HARDWARE_RADIUS_MM, origin=(0, 0))


def ir_cones(center: np.ndarray, orientation: float = 0.0) -> list[Polygon]:
    """The four sensor cones of a module at ``center`` (R units) with ``orientation`` (rad).

    Sensor s (0..3) is the local cone rotated by 45 + 90 s degrees plus the orientation, so the
    sensor axes point at 135, 225, 315 and 45 degrees for orientation 0 (SPEC 1.5, 7.2).
    """
    local = ir_cone_local()
    out = []
    for s in range(4):
        rot = affinity.rotate(local, 45.0 + 90.0 * s + math.degrees(orientation), origin=(0, 0))
        out.append(affinity.translate(rot, float(center[0]), float(center[1])))
    return out


def sense(col, module: int) -> dict[str, list[int]]:
    """What the four IR cones of ``module`` see: ids of obstacles and of other modules (any overlap).

    ``col`` is a :class:`planners.world.Collective`. A module counts as seen when its disc
    intersects a cone.
    """
    cones = ir_cones(col.centers[module], col.orientation(module))
    union = unary_union(cones)
    seen_obs = [i for i, shp in enumerate(col.obstacles.shapes) if union.intersects(shp)]
    d = np.hypot(*(col.centers - col.centers[module]).T)
    seen_mod = []
    for j in np.flatnonzero((d > 0) & (d < 4.4 + R)):
        if union.intersects(Point(*col.centers[j]).buffer(R, quad_segs=8)):
            seen_mod.append(int(j))
    return {"obstacles": seen_obs, "modules": seen_mod}


def cone_points(poly: Polygon) -> np.ndarray:
    return np.asarray(poly.exterior.coords)[:-1]


__all__ = [
    "LightModel",
    "alpha_boundary",
    "brightest",
    "darkness_order",
    "ir_cone_local",
    "ir_cones",
    "sense",
    "module_intensities",
    "cone_points",
]

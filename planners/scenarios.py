"""Scenarios: the paper's test scenarios TS1-TS3 (section 5) for any N, a clutter family TS4, and scenario files.

A scenario file is JSON, lengths in units of R::

    {"name": "optional", "modules": [[x, y], ...], "goal": [x, y],
     "obstacles": [[[x, y], ...], ...]}

The original simulator's configuration files (``{"modules": [{"center": [x, y]}, ...]}``, as in
``configuration_1.json``) load too; without a ``goal`` the goal is placed by the default rule
(:func:`default_goal`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from donuts_core.args import MAX_MODULES

from .errors import ScenarioError
from .geometry import BOT_DIAM, OVERLAP_REFUSE_DIST, UNIT, R
from .obstacles import ObstacleField
from .world import Collective

SCENARIO_KINDS = ("ts1", "ts2", "ts3", "ts4")


@dataclass
class Scenario:
    """Module centres, goal (light source) and obstacles, in R units."""

    modules: np.ndarray
    goal: np.ndarray
    obstacles: list[np.ndarray] = field(default_factory=list)
    name: str = "scenario"
    # moves that failed physically, per state (Collective.forbidden); the executor's closed loop
    # sets it for a re-plan; not part of the scenario file
    forbidden: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.modules = np.asarray(self.modules, dtype=float)
        self.goal = np.asarray(self.goal, dtype=float)
        self.obstacles = [np.asarray(o, dtype=float) for o in self.obstacles]

    @property
    def n(self) -> int:
        return len(self.modules)

    def field(self) -> ObstacleField:
        return ObstacleField(self.obstacles)

    def collective(self) -> Collective:
        return Collective(self.modules, self.field(), forbidden=self.forbidden)

    def validate(self) -> Scenario:
        """Refuse bad input with one clear line (raises ScenarioError); returns self."""
        validate_scenario(self)
        return self

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "modules": np.round(self.modules, 6).tolist(),
            "goal": np.round(self.goal, 6).tolist(),
            "obstacles": [np.round(o, 6).tolist() for o in self.obstacles],
        }

    @staticmethod
    def from_json(obj: object, source: str = "scenario") -> Scenario:
        return scenario_from_json(obj, source)


# ----------------------------------------------------------------- validation
MAX_COORD_R: float = 1e6
"""Coordinates beyond this (R units, about 23 km) are refused: distances and light intensities
computed from them overflow, and no table holds such a collective."""


def _check_range(values: np.ndarray, what: str) -> None:
    big = np.abs(values) > MAX_COORD_R
    if np.any(big):
        raise ScenarioError(f"{what} has a coordinate {float(values[big].flat[0]):g} R beyond +-{MAX_COORD_R:g} R")


def validate_scenario(sc: Scenario) -> None:
    mods = sc.modules
    if mods.ndim != 2 or mods.shape[1] != 2:
        raise ScenarioError("'modules' must be a list of [x, y] pairs")
    if len(mods) < 2:
        raise ScenarioError(f"a collective needs at least 2 modules, got {len(mods)}")
    if len(mods) > MAX_MODULES:  # before any work that grows with N
        raise ScenarioError(f"{len(mods)} modules is more than the {MAX_MODULES} a scenario may have")
    if not np.all(np.isfinite(mods)):
        bad = int(np.flatnonzero(~np.isfinite(mods).all(axis=1))[0])
        raise ScenarioError(f"module {bad} has a non-finite coordinate")
    if sc.goal.shape != (2,) or not np.all(np.isfinite(sc.goal)):
        raise ScenarioError("'goal' must be a finite [x, y] pair")
    for i, c in enumerate(mods):
        _check_range(c, f"module {i}")
    _check_range(sc.goal, "the goal")
    for i, poly in enumerate(sc.obstacles):
        _check_range(np.asarray(poly, dtype=float), f"obstacle {i}")
    from scipy.spatial import cKDTree

    pairs = sorted(cKDTree(mods).query_pairs(OVERLAP_REFUSE_DIST))
    if pairs:
        a, b = pairs[0]
        d = float(np.hypot(*(mods[a] - mods[b])))
        raise ScenarioError(f"modules {a} and {b} overlap (centre distance {d:.3f} R < {OVERLAP_REFUSE_DIST} R)")
    field_ = sc.field()  # validates the polygons
    hit = field_.contains_point(sc.goal)
    if hit is not None:
        raise ScenarioError(f"the goal {sc.goal.tolist()} lies inside obstacle {hit}")
    for i, c in enumerate(mods):
        hit = field_.overlapping_disc(c)
        if hit is not None:
            raise ScenarioError(f"module {i} overlaps obstacle {hit}")
    col = Collective(mods, field_)
    if not col.is_connected():
        lonely = [i for i in range(col.n) if col.degree(i) == 0]
        detail = f" (module {lonely[0]} touches no other)" if lonely else ""
        raise ScenarioError(f"the collective is not connected{detail}")


def _as_xy_list(value: object, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{what} must be numbers") from None
    return arr


def scenario_from_json(obj: object, source: str = "scenario") -> Scenario:
    if not isinstance(obj, dict):
        raise ScenarioError(f"{source}: a scenario must be a JSON object")
    if "modules" not in obj:
        raise ScenarioError(f"{source}: missing 'modules'")
    raw = obj["modules"]
    if not isinstance(raw, list):
        raise ScenarioError(f"{source}: 'modules' must be a list")
    if raw and isinstance(raw[0], dict):  # the original simulator's configuration format
        try:
            raw = [m["center"] for m in raw]
        except (KeyError, TypeError):
            raise ScenarioError(f"{source}: every module record needs a 'center'") from None
    mods = _as_xy_list(raw, f"{source}: 'modules'")
    if mods.ndim != 2 or (mods.size and mods.shape[1] != 2):
        raise ScenarioError(f"{source}: 'modules' must be a list of [x, y] pairs")
    if "goal" in obj:
        goal = _as_xy_list(obj["goal"], f"{source}: 'goal'")
    else:
        goal = default_goal(mods) if len(mods) and np.all(np.isfinite(mods)) else np.array([np.nan, np.nan])
    obstacles_raw = obj.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise ScenarioError(f"{source}: 'obstacles' must be a list of polygons")
    obstacles = []
    for i, poly in enumerate(obstacles_raw):
        arr = _as_xy_list(poly, f"{source}: obstacle {i}")
        if arr.ndim != 2 or arr.shape[-1] != 2 or len(arr) < 3:
            raise ScenarioError(f"{source}: obstacle {i} must be a list of at least 3 [x, y] vertices")
        obstacles.append(arr)
    name = obj.get("name", Path(source).stem if source else "scenario")
    return Scenario(mods, goal, obstacles, str(name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError with one clear line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    sc = scenario_from_json(obj, str(path))
    try:
        return sc.validate()
    except ScenarioError as exc:  # a NaN, an overlap, a split collective: name the file too
        raise ScenarioError(f"{path}: {exc}") from None


def save_scenario(sc: Scenario, path: str | Path) -> None:
    from donuts_core.fileio import atomic_write_json

    atomic_write_json(path, sc.to_json())


# ------------------------------------------------------------------ generators
def default_goal(modules: np.ndarray, distance: float | None = None) -> np.ndarray:
    """Goal straight up-right (45 degrees) of the COM, ``N * 2R`` away by default.

    The paper: ten modules start "10 module diameters (20R) from the goal". The original code uses
    N * botDiam (19.81 for N = 10, SPEC 1.7); we follow the paper's 2R per module.
    """
    modules = np.asarray(modules, dtype=float)
    if distance is None:
        distance = len(modules) * 2 * R
    return modules.mean(axis=0) + distance / math.sqrt(2.0) * np.array([1.0, 1.0])


def double_row(n: int) -> np.ndarray:
    """The original FixedBotConfig cluster, filled row by row from the bottom (SPEC 5.2).

    Two rows (``ceil(n/2)`` slots each) for TS1; the 5x2 double row for n = 10. Horizontal pitch
    207/104 R, odd rows shifted by botDiam/2 * 61/60, row pitch sqrt(3); recentred on the COM.
    """
    if n < 2:
        raise ScenarioError(f"a collective needs at least 2 modules, got {n}")
    nx = math.ceil(n / 2)
    pts: list[tuple[float, float]] = []
    for j in range(2):
        for i in range(nx):
            if len(pts) < n:
                pts.append((207 / 104 * i + (j % 2) * (BOT_DIAM / 2) * (61 / 60), math.sqrt(3) * j))
    arr = np.round(np.array(pts), 4)
    return arr - np.round(arr.mean(axis=0), 4)


def ts1(n: int = 10) -> Scenario:
    """TS1: the double-row cluster, goal 2R*N away at 45 degrees, no obstacles."""
    mods = double_row(n)
    return Scenario(mods, default_goal(mods), [], f"ts1-n{n}")


def random_configuration(n: int, rng: np.random.Generator, faithful_window: bool = True) -> np.ndarray:
    """TS2 configurations, made the way the original RandomBotInitialConfig makes them (SPEC 5.3).

    A self-avoiding random walk on the 12 connector directions with step botDiam, each new module
    attached to the previously added one. A placement direction r (0..11) is rejected unless the
    previous module's connectors in a three-wide window are free (the original's off-by-one window
    r-2, r-1, r with ``faithful_window``; the centred window r-1, r, r+1 otherwise) and the
    candidate is at least botDiam from every module. Where the original would loop forever (the walk
    end enclosed), we attach to the most recent module that still has a valid placement.
    """
    if n < 2:
        raise ScenarioError(f"a collective needs at least 2 modules, got {n}")
    centers = [np.zeros(2)]
    # Occupied-connector bookkeeping without recomputing connections: a module's connector k is
    # occupied when a module sits at direction k within the connection box.
    cells: dict[tuple[int, int], list[int]] = {(0, 0): [0]}

    def key(p: np.ndarray) -> tuple[int, int]:
        return (int(math.floor(p[0] / 2.0)), int(math.floor(p[1] / 2.0)))

    def near(p: np.ndarray, radius: float) -> list[int]:
        kx, ky = key(p)
        out = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for idx in cells.get((kx + dx, ky + dy), ()):
                    if np.hypot(*(centers[idx] - p)) < radius:
                        out.append(idx)
        return out

    # occ[i][k]: connector k of module i touches another module (kept up to date on placement)
    occ: list[list[bool]] = [[False] * 12]

    def mark_contacts(idx: int) -> None:
        pts = centers[idx] + UNIT
        for o in near(centers[idx], 2.3):
            if o == idx:
                continue
            close = np.all(np.abs(pts[:, None, :] - (centers[o] + UNIT)[None, :, :]) <= 0.05, axis=2)
            for k, q in zip(*np.nonzero(close), strict=False):
                occ[idx][int(k)] = True
                occ[o][int(q)] = True

    def occupied(idx: int, k: int) -> bool:
        return occ[idx][k % 12]

    def try_place(prev: int) -> np.ndarray | None:
        for r in rng.permutation(12):
            window = (r - 2, r - 1, r) if faithful_window else (r - 1, r, r + 1)
            if any(occupied(prev, k) for k in window):
                continue
            cand = centers[prev] + BOT_DIAM * UNIT[r]
            if near(cand, BOT_DIAM - 1e-9):
                continue
            return cand
        return None

    prev = 0
    while len(centers) < n:
        cand = try_place(prev)
        back = len(centers) - 1
        while cand is None:
            back -= 1
            if back < 0:
                raise ScenarioError("random configuration generator got stuck")  # pragma: no cover
            cand = try_place(back)
        centers.append(cand)
        occ.append([False] * 12)
        cells.setdefault(key(cand), []).append(len(centers) - 1)
        prev = len(centers) - 1
        mark_contacts(prev)
    return np.array(centers)


def ts2(n: int = 10, seed: int = 0) -> Scenario:
    """TS2: a seeded random connected configuration, goal 2R*N away at 45 degrees."""
    rng = np.random.default_rng(seed)
    mods = random_configuration(n, rng)
    return Scenario(mods, default_goal(mods), [], f"ts2-n{n}-s{seed}")


def random_obstacles(
    modules: np.ndarray, goal: np.ndarray, count: int, rng: np.random.Generator, max_tries: int = 100000
) -> list[np.ndarray]:
    """Random 12-gons inscribed in a unit circle, placed as RandomObstacleGeneration does (SPEC 5.4).

    Centre uniform in [-L, L]^2 with L = |goal| + 7.5 (the [INTENDED] limits); resampled until no
    vertex lies within 1.5 botDiam of a module centre, above the goal, below the start COM, farther
    than N*botDiam/2 sideways from the COM or beyond goal.x + N*botDiam. We also refuse a polygon
    containing the goal (the original did not check).
    """
    # For N < 10 the band of a 10-module scenario is used, otherwise five unit obstacles with a
    # 1.5 botDiam clearance cannot fit between a tiny collective and its nearby goal.
    n = max(len(modules), 10)
    com = modules.mean(axis=0)
    top = max(goal[1], com[1] + n * 2 * R / math.sqrt(2.0))
    lim = np.abs(goal) + 7.5
    out: list[np.ndarray] = []
    from shapely.geometry import Point, Polygon

    for _ in range(count):
        for _try in range(max_tries):
            angles = np.sort(rng.uniform(0.0, 2 * math.pi, 12))
            verts = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            centre = rng.uniform(-lim, lim)
            verts = verts + centre
            d = np.hypot(*(verts[:, None, :] - modules[None, :, :]).transpose(2, 0, 1))
            if np.any(d < 1.5 * BOT_DIAM):
                continue
            if np.any(verts[:, 1] > top) or np.any(verts[:, 1] < com[1]):
                continue
            if np.any(np.abs(verts[:, 0] - com[0]) > n * BOT_DIAM / 2):
                continue
            if np.any(verts[:, 0] > goal[0] + n * BOT_DIAM):
                continue
            if Polygon(verts).buffer(0).contains(Point(goal)):
                continue
            out.append(np.round(verts, 6))
            break
        else:
            raise ScenarioError(f"could not place obstacle {len(out)} within the TS3 constraints")
    return out


def ts3(n: int = 10, seed: int = 0, n_obstacles: int = 5) -> Scenario:
    """TS3: the TS1 cluster plus ``n_obstacles`` seeded random obstacles between it and the goal."""
    rng = np.random.default_rng(seed)
    mods = double_row(n)
    goal = default_goal(mods)
    return Scenario(mods, goal, random_obstacles(mods, goal, n_obstacles, rng), f"ts3-n{n}-s{seed}")


@dataclass(frozen=True)
class ClutterParams:
    """The TS4 clutter family: random convex polygons in the corridor from the collective to the goal.

    Not one of the paper's scenarios: the paper's TS3 has five unit 12-gons kept 1.5 botDiam from
    the start; TS4 fills the corridor to a chosen area ``density`` with obstacles about one module
    across, as the "cluttered environments" of its abstract and section 5.3 suggest.

    Attributes:
        density: obstacle area / corridor area (the control knob).
        corridor_width_R: width of the corridor, centred on the line from the start COM to the goal;
            its length is that distance.
        radius_R: (min, max) circumradius of one obstacle; 0.6-1.2 R is about one module across.
        vertices: (min, max) vertex count of one obstacle (a jittered regular polygon: convex).
        start_gap_R: least gap between an obstacle and any module disc at the start.
        goal_clearance_R: least distance from an obstacle to the goal (room to gather there).
        obstacle_gap_R: least gap between two obstacles; 2R (one module diameter) keeps every gap
            passable for a single module, so the family has no impassable walls by construction.
        max_tries: rejection-sampling attempts per obstacle before the density is declared unreachable.
    """

    density: float = 0.05
    corridor_width_R: float = 12.0
    radius_R: tuple[float, float] = (0.6, 1.2)
    vertices: tuple[int, int] = (3, 8)
    start_gap_R: float = 1.0
    goal_clearance_R: float = 5.0
    obstacle_gap_R: float = 2.0
    max_tries: int = 5000

    def validate(self) -> ClutterParams:
        if not 0.0 <= self.density < 1.0:
            raise ScenarioError(f"clutter density must be in [0, 1), got {self.density}")
        lo, hi = self.radius_R
        if not 0 < lo <= hi:
            raise ScenarioError(f"obstacle radius range must satisfy 0 < min <= max, got {self.radius_R}")
        if not 3 <= self.vertices[0] <= self.vertices[1]:
            raise ScenarioError(f"obstacle vertex range must satisfy 3 <= min <= max, got {self.vertices}")
        if self.corridor_width_R <= 0:
            raise ScenarioError(f"corridor width must be positive, got {self.corridor_width_R}")
        return self


def random_convex_polygon(center: np.ndarray, radius: float, k: int, rng: np.random.Generator) -> np.ndarray:
    """A jittered regular k-gon inscribed in a circle of ``radius`` about ``center`` (convex, CCW)."""
    step = 2 * math.pi / k
    angles = rng.uniform(0, 2 * math.pi) + step * (np.arange(k) + rng.uniform(-0.3, 0.3, k))
    return center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def clutter_obstacles(
    modules: np.ndarray, goal: np.ndarray, params: ClutterParams, rng: np.random.Generator
) -> list[np.ndarray]:
    """Obstacles of the TS4 family (see :class:`ClutterParams`), drawn with the explicit ``rng``.

    Obstacles are placed one by one, centre uniform in the corridor, radius and vertex count
    uniform in their ranges, and kept only when they respect every clearance; placing stops once
    the covered area reaches ``density`` times the corridor area. Raises ScenarioError when an
    obstacle cannot be placed in ``max_tries`` attempts (the density is too high for the gaps).
    """
    from shapely.geometry import Point, Polygon

    params.validate()
    modules = np.asarray(modules, dtype=float)
    com = modules.mean(axis=0)
    axis = np.asarray(goal, dtype=float) - com
    length = float(np.hypot(*axis))
    if length <= 0:
        raise ScenarioError("the goal coincides with the collective's centre: no corridor for clutter")
    u = axis / length
    v = np.array([-u[1], u[0]])
    corridor_area = length * params.corridor_width_R
    target = params.density * corridor_area
    goal_pt = Point(float(goal[0]), float(goal[1]))
    starts = [Point(float(x), float(y)) for x, y in modules]
    # Only modules and obstacles near a candidate can be too close to it: a candidate lies in the
    # disc of its radius about its centre, so one farther than that radius plus the gap cannot be
    # within the gap. The exact test (shapely's distance) runs on those only, which keeps the
    # obstacles drawn identical and the cost linear in N (all pairs: 15 s at 2000 modules).
    from scipy.spatial import cKDTree

    start_tree = cKDTree(modules)
    cell = 2 * params.radius_R[1] + params.obstacle_gap_R  # one cell holds every obstacle in reach
    grid: dict[tuple[int, int], list[int]] = {}
    placed: list[Polygon] = []
    placed_at: list[tuple[np.ndarray, float]] = []
    out: list[np.ndarray] = []
    area = 0.0

    def near_placed(centre: np.ndarray, radius: float) -> list[int]:
        gx, gy = int(math.floor(centre[0] / cell)), int(math.floor(centre[1] / cell))
        found = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in grid.get((gx + dx, gy + dy), ()):
                    c_j, r_j = placed_at[j]
                    if math.hypot(*(c_j - centre)) < radius + r_j + params.obstacle_gap_R + 1e-9:
                        found.append(j)
        return found

    while area < target:
        for _ in range(params.max_tries):
            s = rng.uniform(0.0, length)
            t = rng.uniform(-params.corridor_width_R / 2, params.corridor_width_R / 2)
            radius = rng.uniform(*params.radius_R)
            k = int(rng.integers(params.vertices[0], params.vertices[1] + 1))
            centre = com + s * u + t * v
            verts = random_convex_polygon(centre, radius, k, rng)
            poly = Polygon(verts)
            if poly.distance(goal_pt) < params.goal_clearance_R:
                continue
            reach = radius + R + params.start_gap_R + 1e-9
            if any(
                poly.distance(starts[i]) < R + params.start_gap_R for i in start_tree.query_ball_point(centre, reach)
            ):
                continue
            if any(poly.distance(placed[j]) < params.obstacle_gap_R for j in near_placed(centre, radius)):
                continue
            grid.setdefault((int(math.floor(centre[0] / cell)), int(math.floor(centre[1] / cell))), []).append(
                len(placed)
            )
            placed.append(poly)
            placed_at.append((centre, radius))
            out.append(np.round(verts, 6))
            area += poly.area
            break
        else:
            raise ScenarioError(
                f"clutter density {params.density} not reachable: obstacle {len(out)} could not be "
                f"placed in {params.max_tries} tries (covered {area / corridor_area:.3f})"
            )
    return out


def ts4(n: int, density: float, rng: np.random.Generator, params: ClutterParams | None = None) -> Scenario:
    """TS4 (not in the paper): the TS1 cluster and its goal, with clutter of area ``density`` in between.

    ``rng`` (an explicit numpy Generator) draws every obstacle; ``params`` sets the other knobs
    (:class:`ClutterParams`; its density is replaced by ``density``).
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("ts4 needs an explicit numpy.random.Generator")
    params = replace(params or ClutterParams(), density=density)
    mods = double_row(n)
    goal = default_goal(mods)
    return Scenario(mods, goal, clutter_obstacles(mods, goal, params, rng), f"ts4-n{n}-d{density:g}")


def ts4_seeded(n: int = 10, density: float = ClutterParams.density, seed: int = 0) -> Scenario:
    """:func:`ts4` with ``np.random.default_rng(seed)``, named with the seed (used by studies and the CLI)."""
    sc = ts4(n, density, np.random.default_rng(seed))
    sc.name = f"{sc.name}-s{seed}"
    return sc


def make_scenario(kind_or_path: str, n: int | None = None, seed: int = 0, density: float | None = None) -> Scenario:
    """Build ``ts1|ts2|ts3|ts4`` (with ``n`` modules, default 10) or load a scenario file, validated.

    ``density`` is the TS4 clutter density (default :attr:`ClutterParams.density`).
    """
    kind = kind_or_path.lower()
    if density is not None and kind != "ts4":
        raise ScenarioError("a clutter density applies to ts4 only")
    if kind in SCENARIO_KINDS:
        if n is not None and n < 2:
            raise ScenarioError(f"a collective needs at least 2 modules, got {n}")
        if n is not None and n > MAX_MODULES:  # before generating it
            raise ScenarioError(f"{n} modules is more than the {MAX_MODULES} a scenario may have")
        n = 10 if n is None else n
        dens = ClutterParams.density if density is None else density
        sc = {
            "ts1": lambda: ts1(n),
            "ts2": lambda: ts2(n, seed),
            "ts3": lambda: ts3(n, seed),
            "ts4": lambda: ts4_seeded(n, dens, seed),
        }[kind]()
        return sc.validate()
    if n is not None:
        raise ScenarioError("--modules applies to ts1|ts2|ts3|ts4 only, not to a scenario file")
    return load_scenario(kind_or_path)


__all__ = [
    "ClutterParams",
    "Scenario",
    "clutter_obstacles",
    "default_goal",
    "double_row",
    "load_scenario",
    "make_scenario",
    "random_configuration",
    "random_obstacles",
    "save_scenario",
    "ts1",
    "ts2",
    "ts3",
    "ts4",
    "ts4_seeded",
]

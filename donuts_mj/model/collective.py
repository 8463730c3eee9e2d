"""A collective of DONUTs as one compiled MuJoCo model, built with MjSpec from a kinematic layout.

``build_collective(layout, profile)`` attaches one module spec (``donuts_mj.model.module``) per
DONUT with the prefix ``m{i:02d}_`` at its centre and orientation, adds obstacles (one box per
polygon edge, lying inside the polygon) and a goal marker, and compiles. Connector k of module i is
the site ``m{i:02d}_sep_{k:02d}`` at angle theta_i + k * 30 deg: the planners' numbering.

To look at a model in MuJoCo's viewer: ``donuts model --scenario ts1 --out ts1.xml`` then
``python -m mujoco.viewer --mjcf ts1.xml``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from donuts_core.constants import GRAVITY_M_PER_S2, N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.mjlog import route_mujoco_log
from donuts_mj.model.module import BIT_FLOOR, BIT_RING, quat_z, render_module_xml, static_module_spec, table_load
from donuts_mj.model.params import Profile, load_profile

route_mujoco_log()  # MuJoCo's warnings never land in MUJOCO_LOG.TXT of the working directory

#: Two module centres closer than 2R (1 - this) overlap; 1 % of 2R is 0.46 mm, beyond contact softness.
OVERLAP_TOLERANCE = 0.01
#: Thickness of an obstacle wall box (m): thicker than any contact penetration.
OBSTACLE_WALL_M = 0.004


class BuildError(DonutsError):
    """A layout cannot be built (overlapping modules, a module inside an obstacle, bad input)."""


@dataclass(frozen=True)
class Layout:
    """A kinematic state: module centres (units of R), orientations (rad), obstacles, goal."""

    centres_R: np.ndarray  # (N, 2)
    thetas_rad: np.ndarray  # (N,)
    obstacles_R: tuple[np.ndarray, ...] = ()  # each (K, 2) polygon, units of R
    goal_R: np.ndarray | None = None  # (2,)

    @staticmethod
    def of(centres_R: Any, thetas_rad: Any = None, obstacles_R: Iterable[Any] = (), goal_R: Any = None) -> Layout:
        c = np.asarray(centres_R, dtype=float).reshape(-1, 2)
        th = np.zeros(len(c)) if thetas_rad is None else np.asarray(thetas_rad, dtype=float).reshape(-1)
        if len(th) != len(c):
            raise BuildError(f"{len(c)} module centres but {len(th)} orientations")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(th))):
            raise BuildError("module centres and orientations must be finite numbers")
        obs = tuple(np.asarray(o, dtype=float).reshape(-1, 2) for o in obstacles_R)
        for k, o in enumerate(obs):
            if len(o) < 3 or not np.all(np.isfinite(o)):
                raise BuildError(f"obstacle {k} must be a polygon of at least 3 finite vertices")
        goal = None if goal_R is None else np.asarray(goal_R, dtype=float).reshape(2)
        return Layout(c, th, obs, goal)


def layout_from_state(state: Any) -> Layout:
    """A :class:`Layout` from a planner scenario or plan state (duck-typed).

    Accepts a mapping or object with module positions under one of ``centres``/``positions``/
    ``modules`` (N x 2, units of R), orientations under ``thetas``/``orientations`` (rad, optional),
    and optional ``obstacles`` (polygons in R) and ``goal`` (x, y in R).
    """

    def get(*names: str) -> Any:
        for n in names:
            if isinstance(state, dict) and n in state:
                return state[n]
            if hasattr(state, n):
                return getattr(state, n)
        return None

    centres = get("centres_R", "centres", "positions", "modules")
    if centres is None:
        raise BuildError("state has no module centres (expected centres / positions / modules)")
    obstacles = get("obstacles_R", "obstacles") or ()
    obstacles = [getattr(o, "vertices", o) for o in obstacles]
    return Layout.of(centres, get("thetas_rad", "thetas", "orientations"), obstacles, get("goal_R", "goal", "light"))


def check_layout(layout: Layout) -> None:
    """Refuse overlapping modules and modules inside obstacles with a :class:`BuildError`."""
    c = layout.centres_R
    n = len(c)
    if n == 0:
        raise BuildError("a collective needs at least one module")
    if n > 1:
        # A KD-tree finds the close pairs in O(N log N) time and O(N) memory (all pairs: N^2 floats).
        from scipy.spatial import cKDTree

        limit = 2.0 * (1.0 - OVERLAP_TOLERANCE)
        pairs = cKDTree(c).query_pairs(limit, output_type="ndarray")
        if len(pairs):
            d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=-1)
            pairs = pairs[d < limit]  # query_pairs includes the distance itself
        if len(pairs):
            i, j = sorted(map(tuple, pairs.tolist()))[0]
            dist = float(np.linalg.norm(c[i] - c[j]))
            raise BuildError(
                f"modules {i} and {j} overlap: centres {dist:.3f} R apart, "
                f"less than 2 R (tolerance {OVERLAP_TOLERANCE:.0%})"
            )
    if layout.obstacles_R:
        from shapely.geometry import Point, Polygon

        for k, poly in enumerate(layout.obstacles_R):
            shape = Polygon(poly)
            if not shape.is_valid:
                raise BuildError(f"obstacle {k} is not a simple polygon")
            for i, (x, y) in enumerate(c):
                # Module disc radius 1 R; allow the same small tolerance as between modules.
                if shape.distance(Point(x, y)) < 1.0 - 2.0 * OVERLAP_TOLERANCE or shape.contains(Point(x, y)):
                    raise BuildError(f"module {i} overlaps obstacle {k}")


@dataclass(frozen=True)
class Handles:
    """Index arrays into the compiled model, per module and connector (precomputed for hot loops)."""

    n_modules: int
    radius_m: float
    sep_site: np.ndarray  # (N, 12) site ids
    sep_body: np.ndarray  # (N, 12) body ids of the segment carrying each SEP
    root_body: np.ndarray  # (N,) body id of each module's root
    dof_module: np.ndarray  # (nv,) module index of each dof, -1 for none
    body_module: np.ndarray  # (nbody,) module index of each body, -1 for world/obstacles


def module_handles(model: mujoco.MjModel, radius_m: float | None = None) -> Handles:
    """Find the modules of a compiled collective by name (``m00_sep_00`` ...)."""
    sep_site, sep_body, roots = [], [], []
    i = 0
    while True:
        root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"m{i:02d}_donut")
        if root < 0:
            break
        sites = [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"m{i:02d}_sep_{p:02d}") for p in range(N_CONNECTORS)
        ]
        if min(sites) < 0:
            raise BuildError(f"module {i} lacks SEP sites")
        roots.append(root)
        sep_site.append(sites)
        sep_body.append([int(model.site_bodyid[s]) for s in sites])
        i += 1
    if not roots:
        raise BuildError("the model has no DONUT modules (no body named m00_donut)")
    body_module = np.full(model.nbody, -1, dtype=int)
    for b in range(1, model.nbody):
        top = b
        while model.body_parentid[top] != 0:
            top = int(model.body_parentid[top])
        if top in roots:
            body_module[b] = roots.index(top)
    if radius_m is None:
        # SEP face of segment 0 at rest lies at R from the module centre.
        radius_m = float(np.linalg.norm(model.site_pos[sep_site[0][0]][:2] - _vertex_offset(model, sep_site[0][0])))
    return Handles(
        n_modules=len(roots),
        radius_m=float(radius_m),
        sep_site=np.array(sep_site, dtype=int),
        sep_body=np.array(sep_body, dtype=int),
        root_body=np.array(roots, dtype=int),
        dof_module=body_module[model.dof_bodyid],
        body_module=body_module,
    )


def _vertex_offset(model: mujoco.MjModel, site: int) -> np.ndarray:
    # seg_00's frame is at the vertex before SEP 0; the module centre is at -(body_pos) in it.
    body = model.site_bodyid[site]
    return -model.body_pos[body][:2]


@dataclass
class CompiledCollective:
    """A compiled collective: the spec it came from, the model, and the per-module handles."""

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    handles: Handles
    layout: Layout
    profile: Profile = field(repr=False)

    def make_data(self) -> mujoco.MjData:
        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        return data


def world_spec(profile: Profile, floor: bool = True) -> mujoco.MjSpec:
    """An empty world with the profile's numerics, a floor and a light (no modules)."""
    n = profile.numerics
    spec = mujoco.MjSpec()
    spec.modelname = "donuts"
    spec.compiler.degree = False
    spec.option.timestep = n.timestep_s
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{n.integrator.upper()}")
    spec.option.solver = getattr(mujoco.mjtSolver, f"mjSOL_{n.solver.upper()}")
    spec.option.cone = getattr(mujoco.mjtCone, f"mjCONE_{n.cone.upper()}")
    spec.option.iterations = n.iterations
    spec.option.ls_iterations = n.ls_iterations
    spec.option.tolerance = n.tolerance
    spec.option.impratio = n.impratio
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_PER_S2]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    if floor:
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.0, 0.0, 0.05],
            contype=0,
            conaffinity=BIT_FLOOR,
            condim=3,
            friction=[table_load(profile).contact_friction, 0.005, 0.0001],
            solref=[n.contact_timeconst_s, n.contact_dampratio],
            solimp=[*n.contact_solimp, 0.5, 2.0],
            rgba=[0.85, 0.85, 0.8, 1.0],
        )
    spec.worldbody.add_light(name="top", pos=[0.0, 0.0, 1.0], dir=[0.0, 0.0, -1.0])
    return spec


def add_obstacle(spec: mujoco.MjSpec, k: int, poly_R: np.ndarray, profile: Profile) -> None:
    """One box per polygon edge, lying inside the polygon, as tall as a module (extruded polygon)."""
    n = profile.numerics
    R, H = profile.geometry.radius_m, profile.geometry.board_height_m
    pts = poly_R * R
    x, y = pts[:, 0], pts[:, 1]
    ccw = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)) > 0.0
    body = spec.worldbody.add_body(name=f"obstacle_{k:02d}")
    for e in range(len(pts)):
        a, b = pts[e], pts[(e + 1) % len(pts)]
        d = b - a
        length = float(np.linalg.norm(d))
        if length < 1e-9:
            continue
        u = d / length
        inward = np.array([-u[1], u[0]]) if ccw else np.array([u[1], -u[0]])
        centre = 0.5 * (a + b) + inward * OBSTACLE_WALL_M / 2
        angle = math.atan2(u[1], u[0])
        body.add_geom(
            name=f"obstacle_{k:02d}_edge_{e:02d}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2 + OBSTACLE_WALL_M / 2, OBSTACLE_WALL_M / 2, H / 2],
            pos=[centre[0], centre[1], H / 2],
            quat=list(quat_z(angle)),
            contype=0,
            conaffinity=BIT_RING,
            condim=3,
            priority=1,
            friction=[profile.friction.obstacle, 0.005, 0.0001],
            solref=[n.contact_timeconst_s, n.contact_dampratio],
            solimp=[*n.contact_solimp, 0.5, 2.0],
            rgba=[0.45, 0.35, 0.3, 1.0],
        )


def collective_spec(
    layout: Layout | Any,
    profile: Profile | None = None,
    *,
    floor: bool = True,
    frozen: Sequence[int] = (),
    check: bool = True,
) -> mujoco.MjSpec:
    """The MjSpec of a layout: module i at its centre (R units) and orientation (rad) with the prefix
    ``m{i:02d}_`` (those in ``frozen`` built jointless in their rest shape, ``static_module_spec``),
    the obstacles and the goal. ``check``: refuse overlapping modules and modules in obstacles."""
    profile = profile or load_profile("nominal")
    profile.validate()
    if not isinstance(layout, Layout):
        layout = layout_from_state(layout)
    if check:
        check_layout(layout)
    R = profile.geometry.radius_m
    spec = world_spec(profile, floor=floor)
    # One template of each kind, copied per module: parsing (and, for a frozen module, deleting
    # its joints) costs ~30 ms a module, a copy ~0.5 ms; the executor rebuilds a scene every move.
    frozen_set = set(frozen)
    dynamic_template = mujoco.MjSpec.from_string(render_module_xml(profile))
    static_template = static_module_spec(profile) if frozen_set else None
    for i, ((cx, cy), th) in enumerate(zip(layout.centres_R, layout.thetas_rad, strict=True)):
        if i in frozen_set and static_template is not None:
            child = static_template.copy()
        else:
            child = dynamic_template.copy()
        frame = spec.worldbody.add_frame(pos=[cx * R, cy * R, 0.0], quat=list(quat_z(float(th))))
        spec.attach(child, prefix=f"m{i:02d}_", frame=frame)
    for k, poly in enumerate(layout.obstacles_R):
        add_obstacle(spec, k, poly, profile)
    if layout.goal_R is not None:
        gx, gy = layout.goal_R * R
        spec.worldbody.add_site(
            name="goal",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[0.2 * R, 0, 0],
            pos=[gx, gy, profile.geometry.board_height_m],
            rgba=[1.0, 0.85, 0.1, 0.8],
        )
        spec.worldbody.add_light(name="goal_light", pos=[gx, gy, 0.3], dir=[0.0, 0.0, -1.0], diffuse=[1.0, 0.9, 0.5])
    return spec


def build_collective(
    layout: Layout | Any,
    profile: Profile | None = None,
    *,
    floor: bool = True,
    frozen: Sequence[int] = (),
    check: bool = True,
    sep_backend: str | None = None,
    sep_groups: Sequence[int] | np.ndarray | None = None,
) -> CompiledCollective:
    """The compiled MuJoCo model of a layout (:func:`collective_spec`, then :func:`compile_collective`)."""
    profile = profile or load_profile("nominal")
    if not isinstance(layout, Layout):
        layout = layout_from_state(layout)
    spec = collective_spec(layout, profile, floor=floor, frozen=frozen, check=check)
    return compile_collective(spec, layout, profile, sep_backend=sep_backend, sep_groups=sep_groups)


def compile_collective(
    spec: mujoco.MjSpec,
    layout: Layout,
    profile: Profile,
    *,
    sep_backend: str | None = None,
    sep_groups: Sequence[int] | np.ndarray | None = None,
) -> CompiledCollective:
    """Compile a collective's spec (possibly edited: welds, loads) with its module handles.

    ``sep_backend``: "native" adds the SEP plugin (``donuts_mj.native.add_sep_plugin``: the magnets
    inside ``mj_step``), "python" leaves it out (``Simulation`` then applies them from Python),
    "auto" or None (the environment variable ``DONUTS_SEP_BACKEND``, default auto): native when
    the plugin library loads. ``sep_groups``: the plugin's interaction group of every SEP (as
    ``Simulation``'s ``owner``; default: its module).
    """
    from donuts_mj import native  # lazy: loads the plugin library

    if native.resolve_backend(sep_backend) == "native":
        native.add_sep_plugin(spec, profile.sep_params(), n_modules=len(layout.centres_R), groups=sep_groups)
    model = spec.compile()
    return CompiledCollective(
        spec=spec, model=model, handles=module_handles(model, profile.geometry.radius_m), layout=layout, profile=profile
    )


def save_xml(spec_or_collective: mujoco.MjSpec | CompiledCollective, path: str | Path) -> Path:
    """Write the (compiled) spec as MJCF; open it with ``python -m mujoco.viewer --mjcf=PATH``."""
    spec = spec_or_collective.spec if isinstance(spec_or_collective, CompiledCollective) else spec_or_collective
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(spec.to_xml(), encoding="utf-8")
    return path

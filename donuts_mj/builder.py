"""Build the MuJoCo model of one DONUT and of a collective of N DONUTs with MjSpec.

Module model (see ``models/README.md`` for the derivation of every number)
---------------------------------------------------------------------------
* 12 rigid zones ("segments"), one per SEP, each a body; the flexible zones between them are hinge
  joints about z at the vertices of the 12-gon whose chord midpoints (the SEP faces) lie at R.
* The loop is an open chain seg_00 -> seg_01 -> ... -> seg_11 closed by an equality ``connect``
  from seg_11's far end back to seg_00's origin. The twelfth flexible zone has no joint of its own:
  its angle is minus the sum of the other eleven, so a fixed tendon over hinge_01..hinge_11 carries
  its spring, damping and end-cap stop.
* End-cap stops: each SEP is mounted radially (outer cap = docking face at R, inner cap 12.5 mm
  further in). Bending a flexible zone inwards brings two inner caps together; the hinge range is
  limited at the angle where they touch (:func:`stop_angle_rad`), a joint-limit constraint.
* The module root body ``donut`` sits at the module centre with slide x, y, z and a yaw hinge (no
  tipping). It carries the battery. Table friction comes from one small sphere under each rigid
  zone touching the floor (``friction.table_model = "feet"``) or, in the planar variant, from
  friction loss on the root joints.

Collective
----------
``build_collective(layout, profile)`` attaches one module spec per DONUT with the prefix
``m{i:02d}_`` at its centre and orientation, adds obstacles (one box per polygon edge, lying inside
the polygon) and a goal marker, and compiles. Connector k of module i is the site
``m{i:02d}_sep_{k:02d}`` at angle theta_i + k * 30 deg: the planners' numbering.

To look at a model in MuJoCo's viewer: ``save_xml(collective.spec, "c.xml")`` then
``python -m mujoco.viewer --mjcf=c.xml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Sequence

import mujoco
import numpy as np

from donuts_mj.params import N_SEGMENTS, Profile, load_profile
from planners.errors import DonutsError

STEP_RAD = 2.0 * math.pi / N_SEGMENTS  # angle between neighbouring SEPs (30 deg)
GRAVITY_M_PER_S2 = 9.81
#: Two module centres closer than 2R (1 - this) overlap; 1 % of 2R is 0.46 mm, beyond contact softness.
OVERLAP_TOLERANCE = 0.01
#: Two connectors of different modules "touch" when their SEP faces are closer than this many R.
#: Contacting faces sit within ~0.1 mm; the next connector pair of two touching circles is 0.27 R away.
TOUCH_TOLERANCE_R = 0.1
#: Inward bending beyond which a flexible zone is considered folded (never reached: the caps stop it).
OPEN_LIMIT_RAD = 1.2
#: Thickness of an obstacle wall box (m): thicker than any contact penetration.
OBSTACLE_WALL_M = 0.004

# Collision bits (contype/conaffinity): ring capsules touch capsules and obstacles; feet touch the floor only.
BIT_RING, BIT_FLOOR = 1, 2


class BuildError(DonutsError):
    """A layout cannot be built (overlapping modules, a module inside an obstacle, bad input)."""


# --------------------------------------------------------------------------------------------
# Module geometry (pure functions of the profile)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SegmentGeometry:
    """Where things sit in a segment's own frame (metres).

    Frame: origin at the flexible zone before the segment (polygon vertex), x radial outwards
    along the segment's SEP, y tangential (CCW), z up; the SEP face centre is at (0, half_pitch, 0).
    """

    half_pitch_m: float
    capsule_from: tuple[float, float, float]
    capsule_to: tuple[float, float, float]
    stop_rad: float


def stop_angle_rad(profile: Profile) -> float:
    """Inward bend of one flexible zone (rad) at which two neighbouring inner end caps touch.

    Both segments turn about the shared vertex H towards the mirror line through H and the centre;
    a cap corner C touches the mirror image of its neighbour when it reaches that line, after
    turning by beta = asin(dist(C, line) / |HC|); the bend is 2 beta for the first corner that touches.
    """
    g = profile.geometry
    half = g.radius_m * math.tan(STEP_RAD / 2)
    hinge = np.array([g.radius_m, half])  # vertex in a frame centred on the module, x along the SEP
    line = -hinge / np.linalg.norm(hinge)
    best = math.inf
    r_inner = g.radius_m - g.sep_length_m
    for r in (r_inner, r_inner + g.end_cap_thickness_m):
        corner = np.array([r, 0.5 * g.end_cap_width_m])
        hc = corner - hinge
        dist = abs(hc[0] * line[1] - hc[1] * line[0])
        best = min(best, 2.0 * math.asin(dist / np.linalg.norm(hc)))
    return best


def segment_geometry(profile: Profile) -> SegmentGeometry:
    g = profile.geometry
    half = g.radius_m * math.tan(STEP_RAD / 2)
    # Capsule axis: a chord at distance R - r_c from the centre so its outer surface touches R at the
    # SEP; it spans +-capsule_half_angle around the SEP direction.
    a = g.radius_m - g.capsule_radius_m
    dy = a * math.tan(math.radians(g.capsule_half_angle_deg))
    return SegmentGeometry(
        half_pitch_m=half,
        capsule_from=(-g.capsule_radius_m, half - dy, 0.0),
        capsule_to=(-g.capsule_radius_m, half + dy, 0.0),
        stop_rad=stop_angle_rad(profile),
    )


def _f(x: float) -> str:
    """Format a number for MJCF without conversion noise (6 significant digits)."""
    s = f"{x:.6g}"
    return "0" if s in ("-0", "0") else s


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def _option_xml(profile: Profile) -> str:
    n = profile.numerics
    return (f'  <option timestep="{_f(n.timestep_s)}" integrator="{n.integrator}" solver="{n.solver}" '
            f'cone="{n.cone}"\n          iterations="{n.iterations}" ls_iterations="{n.ls_iterations}" '
            f'tolerance="{_f(n.tolerance)}"/>')


def lift_limit_params(profile: Profile) -> tuple[tuple[float, float], tuple[float, float, float]]:
    """solref and solimp of the root-z lift limit: as stiff as MuJoCo allows (time constant 2 dt).

    A limit as soft as a contact (5 ms) still let rings wedged together by high module friction
    rise 0.3-0.7 mm, six times the cap; at 2 dt and impedance 0.99-0.999 they stay at the cap.
    """
    return (2.0 * profile.numerics.timestep_s, 1.0), (0.99, 0.999, 1e-4)


def render_module_xml(profile: Profile) -> str:
    """The MJCF text of one module for ``profile`` (``models/donut.xml`` is this for 'nominal')."""
    g, m, s, f, n = profile.geometry, profile.mass, profile.stiffness, profile.friction, profile.numerics
    seg = segment_geometry(profile)
    half = seg.half_pitch_m
    H = g.board_height_m
    feet = f.table_model == "feet"
    total_kg = m.total_kg
    # Masses: each SEP = rod+coil (0.65 g) + two end caps (0.15 g each, paper 3.1: caps 0.30 g);
    # the rest of the 20.9 g (board, electronics) is spread evenly over the rigid zones.
    cap_kg = 0.30 / 0.95 * m.sep_kg / 2.0
    rod_kg = m.sep_kg - 2.0 * cap_kg
    board_kg = m.board_kg / N_SEGMENTS
    L, t, w = g.sep_length_m, g.end_cap_thickness_m, g.end_cap_width_m
    board_t = 0.001  # board + components depth behind the face (m), visual and mass carrier
    contact = (f'solref="{_v(n.contact_timeconst_s, n.contact_dampratio)}" '
               f'solimp="{_v(*n.contact_solimp)}"')
    stop = seg.stop_rad if s.stop_enabled else OPEN_LIMIT_RAD
    limit = (f'limited="true" range="{_v(-OPEN_LIMIT_RAD, stop)}" '
             f'solreflimit="{_v(s.stop_timeconst_s, 1.0)}" '
             f'solimplimit="{_v(s.stop_dmin, 0.95, s.stop_width_rad)}"')
    root_joints: list[str] = []
    mu_mg = f.table * total_kg * GRAVITY_M_PER_S2
    if feet:
        for axis, name in (("1 0 0", "x"), ("0 1 0", "y")):
            root_joints.append(f'      <joint name="root_{name}" type="slide" axis="{axis}"/>')
        # The module may settle onto the table but not rise more than lift_cap_m above where it
        # stands: two pressed rings of horizontal capsules at slightly different heights get a
        # tilted contact normal that pushes one up, an instability real flat, vertical faces do not
        # have (docs/executor.md). The limit is as stiff as a contact.
        lift_ref, lift_imp = lift_limit_params(profile)
        root_joints.append(f'      <joint name="root_z" type="slide" axis="0 0 1" limited="true" '
                           f'range="{_v(-0.01, f.lift_cap_m)}" solreflimit="{_v(*lift_ref)}" '
                           f'solimplimit="{_v(*lift_imp)}"/>')
        root_joints.append('      <joint name="root_yaw" type="hinge" axis="0 0 1"/>')
    else:
        # Planar variant: no z freedom; sliding friction mu m g on x and y, rim friction mu m g R on yaw.
        for axis, name in (("1 0 0", "x"), ("0 1 0", "y")):
            root_joints.append(f'      <joint name="root_{name}" type="slide" axis="{axis}" '
                               f'frictionloss="{_f(mu_mg)}"/>')
        root_joints.append(f'      <joint name="root_yaw" type="hinge" axis="0 0 1" '
                           f'frictionloss="{_f(mu_mg * g.radius_m)}"/>')

    lines: list[str] = []
    add = lines.append
    add('<mujoco model="donut">')
    add('  <!-- One DONUT module (Wilson et al. 2020, DONUts, sections 3.1-3.3 and 3.7).')
    add(f'       Generated by donuts_mj.builder.render_module_xml from profile "{profile.name}";')
    add('       every number comes from models/profiles/<profile>.toml (see models/README.md). -->')
    add('  <compiler angle="radian" autolimits="true"/>')
    add('')
    add(_option_xml(profile))
    add('')
    add('  <default>')
    add('    <default class="donut">')
    add(f'      <joint type="hinge" axis="0 0 1" stiffness="{_f(s.hinge_Nm_per_rad)}" '
        f'damping="{_f(s.hinge_damping_Nms_per_rad)}"/>')
    add('      <default class="visual">')
    add('        <geom group="2" contype="0" conaffinity="0"/>')
    add('      </default>')
    add('      <default class="collision">')
    add(f'        <geom group="3" density="0" condim="3" friction="{_v(f.module, 0.005, 0.0001)}" {contact}/>')
    add('        <default class="ring">')
    add(f'          <geom type="capsule" size="{_f(g.capsule_radius_m)}" contype="{BIT_RING}" '
        f'conaffinity="{BIT_RING}" rgba="0.2 0.6 0.3 0.4"/>')
    add('        </default>')
    add('        <default class="foot">')
    add(f'          <geom type="sphere" size="{_f(g.foot_radius_m)}" contype="{BIT_FLOOR}" conaffinity="0" '
        f'friction="{_v(f.table, 0.005, 0.0001)}"/>')
    add('        </default>')
    add('      </default>')
    add('      <site group="4" type="sphere" size="0.001" rgba="1 0 0 1"/>')
    add('    </default>')
    add('  </default>')
    add('')
    add('  <asset>')
    add('    <material name="pcb" rgba="0.1 0.45 0.2 1"/>')
    add('    <material name="steel" rgba="0.65 0.65 0.7 1"/>')
    add('    <material name="coil" rgba="0.8 0.45 0.2 1"/>')
    add('    <material name="battery" rgba="0.15 0.15 0.5 1"/>')
    add('  </asset>')
    add('')
    add('  <worldbody>')
    add(f'    <body name="donut" pos="0 0 {_f(H / 2)}" childclass="donut">')
    lines.extend(root_joints)
    if m.with_battery:
        bx, by, bz = m.battery_size_m
        # Mounting not given in the paper: upright at the centre (only I_z matters in a planar model).
        # Its 45 mm length stands along z, bottom level with the board's lower edge.
        add(f'      <geom name="battery" class="visual" type="box" size="{_v(by / 2, bz / 2, bx / 2)}" '
            f'pos="0 0 {_f(bx / 2 - H / 2)}" mass="{_f(m.battery_kg)}" material="battery"/>')
    else:
        # A body with joints needs mass: a token 0.1 mg marker, well below the 0.1 g budget rounding.
        add('      <geom name="hub" class="visual" type="sphere" size="0.001" mass="1e-7"/>')
    add('      <site name="centre" pos="0 0 0"/>')

    def segment(p: int, indent: str) -> None:
        vertex_angle = (p - 0.5) * STEP_RAD
        if p == 0:
            # Welded to the root: frame at the vertex before SEP 0, x along SEP 0.
            vx, vy = g.hinge_radius_m * math.cos(vertex_angle), g.hinge_radius_m * math.sin(vertex_angle)
            add(f'{indent}<body name="seg_00" pos="{_v(vx, vy, 0.0)}">')
        else:
            q = quat_z(STEP_RAD)
            add(f'{indent}<body name="seg_{p:02d}" pos="{_v(0.0, 2 * half, 0.0)}" quat="{_v(*q)}">')
            add(f'{indent}  <joint name="hinge_{p:02d}" {limit}/>')
        i2 = indent + "  "
        add(f'{i2}<geom name="board_{p:02d}" class="visual" type="box" size="{_v(board_t / 2, half, H / 2)}" '
            f'pos="{_v(-board_t / 2, half, 0.0)}" mass="{_f(board_kg)}" material="pcb"/>')
        add(f'{i2}<geom name="cap_out_{p:02d}" class="visual" type="box" size="{_v(t / 2, w / 2, w / 2)}" '
            f'pos="{_v(-t / 2, half, 0.0)}" mass="{_f(cap_kg)}" material="steel"/>')
        add(f'{i2}<geom name="rod_{p:02d}" class="visual" type="cylinder" size="{_v(g.sep_rod_diameter_m / 2, L / 2 - t)}" '
            f'pos="{_v(-L / 2, half, 0.0)}" quat="0.707107 0 0.707107 0" mass="{_f(rod_kg)}" material="coil"/>')
        add(f'{i2}<geom name="cap_in_{p:02d}" class="visual" type="box" size="{_v(t / 2, w / 2, w / 2)}" '
            f'pos="{_v(-L + t / 2, half, 0.0)}" mass="{_f(cap_kg)}" material="steel"/>')
        add(f'{i2}<geom name="shell_{p:02d}" class="ring" fromto="{_v(*seg.capsule_from, *seg.capsule_to)}"/>')
        if feet:
            add(f'{i2}<geom name="foot_{p:02d}" class="foot" pos="{_v(-g.foot_radius_m, half, -H / 2 + g.foot_radius_m)}"/>')
        add(f'{i2}<site name="sep_{p:02d}" pos="{_v(0.0, half, 0.0)}"/>')
        if p + 1 < N_SEGMENTS:
            segment(p + 1, i2)
        add(f'{indent}</body>')

    segment(0, "      ")
    add('    </body>')
    add('  </worldbody>')
    add('')
    add('  <contact>')
    add('    <!-- seg_11 and seg_00 meet at the closing flexible zone but are not parent and child. -->')
    add('    <exclude body1="seg_11" body2="seg_00"/>')
    add('  </contact>')
    add('')
    add('  <equality>')
    add('    <!-- Close the loop: the far vertex of seg_11 coincides with the origin of seg_00. -->')
    add(f'    <connect name="closure" body1="seg_11" body2="seg_00" anchor="{_v(0.0, 2 * half, 0.0)}" '
        f'solref="0.002 1"/>')
    add('  </equality>')
    add('')
    add('  <tendon>')
    add('    <!-- The closing flexible zone bends by minus the sum of the eleven hinges: this tendon')
    add('         gives it the same spring, damping and end-cap stop (range sign flipped). -->')
    add(f'    <fixed name="closing_zone" stiffness="{_f(s.hinge_Nm_per_rad)}" '
        f'damping="{_f(s.hinge_damping_Nms_per_rad)}" springlength="0"')
    add(f'           limited="true" range="{_v(-stop, OPEN_LIMIT_RAD)}" '
        f'solreflimit="{_v(s.stop_timeconst_s, 1.0)}" solimplimit="{_v(s.stop_dmin, 0.95, s.stop_width_rad)}">')
    for p in range(1, N_SEGMENTS):
        add(f'      <joint joint="hinge_{p:02d}" coef="1"/>')
    add('    </fixed>')
    add('  </tendon>')
    add('')
    add('  <keyframe>')
    nq = (4 if feet else 3) + N_SEGMENTS - 1
    add(f'    <key name="home" qpos="{" ".join(["0"] * nq)}"/>')
    add('  </keyframe>')
    add('</mujoco>')
    return "\n".join(lines) + "\n"


def module_spec(profile: Profile | None = None) -> mujoco.MjSpec:
    """One module as an MjSpec (root body ``donut`` at the origin, resting on z = 0)."""
    profile = profile or load_profile("nominal")
    return mujoco.MjSpec.from_string(render_module_xml(profile))


def template_path(name: str = "donut.xml") -> Path:
    """Path of an installed MJCF file in ``donuts_mj.models``."""
    return Path(str(resources.files("donuts_mj.models").joinpath(name)))


# --------------------------------------------------------------------------------------------
# Collective
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Layout:
    """A kinematic state: module centres (units of R), orientations (rad), obstacles, goal."""

    centres_R: np.ndarray  # (N, 2)
    thetas_rad: np.ndarray  # (N,)
    obstacles_R: tuple[np.ndarray, ...] = ()  # each (K, 2) polygon, units of R
    goal_R: np.ndarray | None = None  # (2,)

    @staticmethod
    def of(centres_R: Any, thetas_rad: Any = None, obstacles_R: Iterable[Any] = (),
           goal_R: Any = None) -> "Layout":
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
    return Layout.of(centres, get("thetas_rad", "thetas", "orientations"), obstacles,
                     get("goal_R", "goal", "light"))


def check_layout(layout: Layout) -> None:
    """Refuse overlapping modules and modules inside obstacles with a :class:`BuildError`."""
    c = layout.centres_R
    n = len(c)
    if n == 0:
        raise BuildError("a collective needs at least one module")
    if n > 1:
        d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
        iu = np.triu_indices(n, 1)
        bad = np.nonzero(d[iu] < 2.0 * (1.0 - OVERLAP_TOLERANCE))[0]
        if len(bad):
            i, j = iu[0][bad[0]], iu[1][bad[0]]
            raise BuildError(f"modules {i} and {j} overlap: centres {d[i, j]:.3f} R apart, "
                             f"less than 2 R (tolerance {OVERLAP_TOLERANCE:.0%})")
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
        sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"m{i:02d}_sep_{p:02d}")
                 for p in range(N_SEGMENTS)]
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
class Collective:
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
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_PER_S2]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    if floor:
        spec.worldbody.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
            contype=0, conaffinity=BIT_FLOOR, condim=3,
            friction=[profile.friction.table, 0.005, 0.0001],
            solref=[n.contact_timeconst_s, n.contact_dampratio], solimp=[*n.contact_solimp, 0.5, 2.0],
            rgba=[0.85, 0.85, 0.8, 1.0])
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
            name=f"obstacle_{k:02d}_edge_{e:02d}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2 + OBSTACLE_WALL_M / 2, OBSTACLE_WALL_M / 2, H / 2],
            pos=[centre[0], centre[1], H / 2], quat=list(quat_z(angle)),
            contype=0, conaffinity=BIT_RING, condim=3, priority=1,
            friction=[profile.friction.obstacle, 0.005, 0.0001],
            solref=[n.contact_timeconst_s, n.contact_dampratio], solimp=[*n.contact_solimp, 0.5, 2.0],
            rgba=[0.45, 0.35, 0.3, 1.0])


def build_collective(layout: Layout | Any, profile: Profile | None = None, *, floor: bool = True,
                     compile: bool = True, sep_backend: str | None = None) -> Collective:
    """The MuJoCo model of N modules at the layout's centres (R units) and orientations (rad).

    ``sep_backend``: "native" adds the SEP plugin (``donuts_mj.native.add_sep_plugin``: the magnets
    inside ``mj_step``), "python" leaves it out (``Simulation`` then applies them from Python),
    "auto" or None (the environment variable ``DONUTS_SEP_BACKEND``, default auto): native when
    the plugin library loads.
    """
    profile = profile or load_profile("nominal")
    profile.validate()
    if not isinstance(layout, Layout):
        layout = layout_from_state(layout)
    check_layout(layout)
    R = profile.geometry.radius_m
    spec = world_spec(profile, floor=floor)
    module_xml = render_module_xml(profile)
    for i, ((cx, cy), th) in enumerate(zip(layout.centres_R, layout.thetas_rad)):
        child = mujoco.MjSpec.from_string(module_xml)
        frame = spec.worldbody.add_frame(pos=[cx * R, cy * R, 0.0], quat=list(quat_z(float(th))))
        spec.attach(child, prefix=f"m{i:02d}_", frame=frame)
    for k, poly in enumerate(layout.obstacles_R):
        add_obstacle(spec, k, poly, profile)
    if layout.goal_R is not None:
        gx, gy = layout.goal_R * R
        spec.worldbody.add_site(name="goal", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.2 * R, 0, 0],
                                pos=[gx, gy, profile.geometry.board_height_m], rgba=[1.0, 0.85, 0.1, 0.8])
        spec.worldbody.add_light(name="goal_light", pos=[gx, gy, 0.3], dir=[0.0, 0.0, -1.0],
                                 diffuse=[1.0, 0.9, 0.5])
    from donuts_mj import native  # lazy: loads the plugin library

    if native.resolve_backend(sep_backend) == "native":
        native.add_sep_plugin(spec, profile.sep_params(), n_modules=len(layout.centres_R))
    model = spec.compile() if compile else None
    handles = module_handles(model, R) if model is not None else None
    return Collective(spec=spec, model=model, handles=handles, layout=layout, profile=profile)


def save_xml(spec_or_collective: mujoco.MjSpec | Collective, path: str | Path) -> Path:
    """Write the (compiled) spec as MJCF; open it with ``python -m mujoco.viewer --mjcf=PATH``."""
    spec = spec_or_collective.spec if isinstance(spec_or_collective, Collective) else spec_or_collective
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(spec.to_xml(), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Reading the physical state back in the planners' terms
# --------------------------------------------------------------------------------------------

def sep_positions_m(data: mujoco.MjData, handles: Handles) -> np.ndarray:
    """World xy of every SEP face, (N, 12, 2) in metres, indexed [module, connector]."""
    return data.site_xpos[handles.sep_site][..., :2]


def module_centres_m(data: mujoco.MjData, handles: Handles) -> np.ndarray:
    """Module centres (N, 2) m: the mean of the 12 SEP faces (robust to ring deformation)."""
    return sep_positions_m(data, handles).mean(axis=1)


def module_centres_R(data: mujoco.MjData, handles: Handles) -> np.ndarray:
    return module_centres_m(data, handles) / handles.radius_m


def module_orientations_rad(data: mujoco.MjData, handles: Handles) -> np.ndarray:
    """Orientation theta (N,) in (-pi, pi]: circular mean of (angle of SEP p) - p * 30 deg."""
    sep = sep_positions_m(data, handles)
    rel = sep - sep.mean(axis=1, keepdims=True)
    ang = np.arctan2(rel[..., 1], rel[..., 0]) - STEP_RAD * np.arange(N_SEGMENTS)
    return np.arctan2(np.sin(ang).mean(axis=1), np.cos(ang).mean(axis=1))


def touching_connectors(data: mujoco.MjData, handles: Handles,
                        tolerance_R: float = TOUCH_TOLERANCE_R) -> list[tuple[int, int, int, int]]:
    """(i, k, j, l) with i < j for every connector k of module i within tolerance of connector l of j."""
    sep = sep_positions_m(data, handles).reshape(-1, 2)
    owner = np.repeat(np.arange(handles.n_modules), N_SEGMENTS)
    d = np.linalg.norm(sep[:, None, :] - sep[None, :, :], axis=-1)
    close = (d < tolerance_R * handles.radius_m) & (owner[:, None] < owner[None, :])
    a, b = np.nonzero(close)
    return [(int(owner[x]), int(x % N_SEGMENTS), int(owner[y]), int(y % N_SEGMENTS)) for x, y in zip(a, b)]

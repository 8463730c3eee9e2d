"""One DONUT module as MJCF (Menagerie style, ``models/donut.xml`` is its nominal rendering) and as an
MjSpec, dynamic or frozen (see ``models/README.md`` for the derivation of every number).

* 12 rigid zones ("segments"), one per SEP, each a body; the flexible zones between them are hinge
  joints about z (class ``flex``, the only joints with a spring) at the vertices of the 12-gon whose
  chord midpoints (the SEP faces) lie at R.
* The loop is an open chain seg_00 -> seg_01 -> ... -> seg_11 closed by an equality ``connect``
  from seg_11's far end back to seg_00's origin. The twelfth flexible zone has no joint of its own:
  its angle is minus the sum of the other eleven, so a fixed tendon over hinge_01..hinge_11 carries
  its spring, damping and end-cap stop.
* End-cap stops: each SEP is mounted radially (outer cap = docking face at R, inner cap 12.5 mm
  further in). Bending a flexible zone inwards brings two inner caps together; the hinge range is
  limited at the angle where they touch (:func:`stop_angle_rad`), a joint-limit constraint.
* Collision shape of a rigid zone: the outer end cap as a flat box (the docking face) and the board
  beside it as two rim capsules on the circle R (:class:`SegmentGeometry`).
* The root body ``donut`` sits at the module centre with slide x, y and a yaw hinge (:func:`root_dofs`:
  a slide z on the shared table, pitch and roll too for ``numerics.module_dofs = "free"``; no
  spring). It carries the battery and stands on the table through small spheres (feet) under its
  rigid zones (:func:`table_load`); elliptic friction cones make the table's friction isotropic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, GRAVITY_M_PER_S2, N_CONNECTORS
from donuts_mj.model.params import Profile, load_profile

#: Inward bending beyond which a flexible zone is considered folded (never reached: the caps stop it).
OPEN_LIMIT_RAD = 1.2
#: The feet start this far (m) into the table, about where the soft table contact seats them
#: (0.9 um under a module's weight): a foot exactly at the surface has no contact yet, so the
#: module would fall freely for its first step and bounce.
FOOT_SEAT_M = 1e-6
#: A loaded foot's preload spring is stretched this far (m), so its force varies by 1e-6 over the
#: foot's micrometre travel: a constant load in effect.
PRELOAD_STRETCH_M = 1.0
#: The loaded feet's contact reaches this far (m) above the table (the foot geom's margin): a foot
#: lifted a little is pulled back at once instead of falling free for a step under its preload.
FOOT_MARGIN_M = 0.001
#: A loaded foot can slide this far (m) up or down from its seat (a stop if the table is taken away).
FOOT_TRAVEL_M = 0.001
# Collision bits (contype/conaffinity): ring geoms touch ring geoms and obstacles; feet touch the floor only.
BIT_RING, BIT_FLOOR = 1, 2


@dataclass(frozen=True)
class TableLoad:
    """How a module stands on the table (``numerics.table_contact``; docs/physics_model.md, table).

    ``loaded_feet`` (the default): the module has no vertical degree of freedom. Each foot rides on
    a vertical slide of its own and is pressed onto the table by a preload spring, so every foot
    carries exactly ``weight / feet``: a load split uniform along the band, which is what statics
    gives for a module whose centre of mass is at its centre. MuJoCo's convex contact lifts a
    sliding contact in proportion to its friction coefficient, so the contact is written with the
    load ``foot_load_factor`` times larger and the coefficient as many times smaller: the Coulomb
    limit mu x load is the physical one and the lift is negligible (no foot leaves the table).
    ``shared``: the previous model, all feet on the module's one z joint (the solver splits the load).
    """

    loaded: bool
    feet: int
    foot_kg: float  # each foot's own mass (taken out of the board's)
    foot_weight_N: float  # the physical load on each foot: module weight / feet
    normal_scale: float  # contact normal force / physical load (foot_load_factor, or 1)
    contact_friction: float  # the coefficient written into the foot-table contacts: mu / normal_scale
    preload_spring_N_per_m: float  # stiffness of the preload spring, stretched PRELOAD_STRETCH_M
    seat_depth_m: float  # how far the contact sinks under its load at rest (the foot is built there)


def table_load(profile: Profile) -> TableLoad:
    """The table contact of ``profile``'s module (one definition, used by the module, the floor and
    the readback)."""
    g, m, n = profile.geometry, profile.mass, profile.numerics
    loaded = n.table_contact == "loaded_feet"
    weight = m.total_kg * GRAVITY_M_PER_S2 / g.feet
    scale = n.foot_load_factor if loaded else 1.0
    foot_kg = m.total_kg * n.foot_mass_fraction / g.feet if loaded else 0.0
    # The spring supplies the contact load less the foot's own weight.
    spring = (scale * weight - foot_kg * GRAVITY_M_PER_S2) / PRELOAD_STRETCH_M if loaded else 0.0
    seat = seat_depth_m(scale * weight, 1.0 / (3.0 * foot_kg), profile) if loaded else 0.0
    return TableLoad(loaded, g.feet, foot_kg, weight, scale, profile.friction.table / scale, spring, seat)


def _impedance(depth_m: float, solimp: tuple[float, float, float]) -> float:
    """MuJoCo's constraint impedance at ``depth_m`` (solimp d0, dwidth, width; midpoint 0.5, power 2)."""
    d0, dw, width = solimp
    x = min(depth_m / width, 1.0)
    y = 2.0 * x * x if x <= 0.5 else 1.0 - 2.0 * (1.0 - x) ** 2
    return d0 + y * (dw - d0)


def seat_depth_m(load_N: float, inv_mass: float, profile: Profile) -> float:
    """Depth at which MuJoCo's soft contact carries ``load_N`` at rest: load = k d^2 r / ((1 - d) A)
    (the reference acceleration k d r over the regulariser (1 - d) / d A; k = 1 / (dwidth tc
    dampratio)^2, d the impedance at r, A the contact's inverse mass, MuJoCo's computation chapter);
    the carried load grows with r, so it is solved by bisection."""
    n = profile.numerics
    k = 1.0 / (n.contact_solimp[1] * n.contact_timeconst_s * n.contact_dampratio) ** 2

    def carried(r: float) -> float:
        d = _impedance(r, n.contact_solimp)
        return k * d * d * r / ((1.0 - d) * inv_mass)

    lo, hi = 0.0, 0.1
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if carried(mid) < load_N else (lo, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class SegmentGeometry:
    """Where things sit in a segment's own frame (metres).

    Frame: origin at the flexible zone before the segment (polygon vertex), x radial outwards
    along the segment's SEP, y tangential (CCW), z up; the SEP face centre is at (0, half_pitch, 0)
    and the module centre at (-R, half_pitch, 0) in the rest shape.

    Collision shape of a rigid zone: the outer end cap as a box whose outer face is the docking
    face at R (flat: two bonded modules touch face to face), and the board on each side of it as
    a rim capsule from the cap's edge to the flexible zone whose surface touches the circle of
    radius R at both ends (so the rim never stands proud of the caps).
    """

    half_pitch_m: float
    cap_centre: tuple[float, float, float]
    cap_half_size: tuple[float, float, float]
    rim_radius_m: float
    rims: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]  # (from, to) per side
    stop_rad: float


def stop_angle_rad(profile: Profile) -> float:
    """Inward bend of one flexible zone (rad) at which two neighbouring inner end caps touch.

    Both segments turn about the shared vertex H towards the mirror line through H and the centre;
    a cap corner C touches the mirror image of its neighbour when it reaches that line, after
    turning by beta = asin(dist(C, line) / |HC|); the bend is 2 beta for the first corner that touches.
    """
    g = profile.geometry
    half = g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2)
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
    R, half, r_rim = g.radius_m, g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2), g.rim_radius_m
    t, w = g.end_cap_thickness_m, g.end_cap_width_m
    # Rim capsules on the circle of radius R - r_rim about the module centre (-R, half): their
    # surface reaches R at the cap's edge (angle psi_cap from the SEP axis) and at the flexible
    # zone (15 deg), and dips by the sagitta (~0.08 mm) between.
    psi_cap = math.atan2(0.5 * w, R)
    rho = R - r_rim

    def on_circle(psi: float) -> tuple[float, float, float]:
        return (-R + rho * math.cos(psi), half + rho * math.sin(psi), 0.0)

    rims = tuple((on_circle(side * psi_cap), on_circle(side * CONNECTOR_PITCH_RAD / 2)) for side in (-1.0, 1.0))
    return SegmentGeometry(
        half_pitch_m=half,
        cap_centre=(-t / 2, half, 0.0),
        cap_half_size=(t / 2, w / 2, w / 2),
        rim_radius_m=r_rim,
        rims=rims,
        stop_rad=stop_angle_rad(profile),
    )


def root_dofs(profile: Profile) -> tuple[tuple[str, str, str], ...]:
    """The root joints of a module as (name, type, axis), in order (``numerics.module_dofs``).

    Planar: slide x, y and a yaw hinge, plus a slide z on the shared table (where the module
    rests on the table through its rigid feet, so the table's normal force and every foot's
    Coulomb friction come out of the contact solve); the loaded feet carry their load on their own
    slides. Free: also a pitch (y) and a roll (x) hinge after the yaw, so the yaw stays the
    heading and the module can tip and rock on its feet. No spring and no damping on a root
    joint (the flexible zones' spring belongs to the hinges, class "flex")."""
    dofs = [("x", "slide", "1 0 0"), ("y", "slide", "0 1 0")]
    if not table_load(profile).loaded:
        dofs.append(("z", "slide", "0 0 1"))
    dofs.append(("yaw", "hinge", "0 0 1"))
    if profile.numerics.module_dofs == "free":
        dofs += [("pitch", "hinge", "0 1 0"), ("roll", "hinge", "1 0 0")]
    return tuple(dofs)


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
    return (
        f'  <option timestep="{_f(n.timestep_s)}" integrator="{n.integrator}" solver="{n.solver}" '
        f'cone="{n.cone}"\n          iterations="{n.iterations}" ls_iterations="{n.ls_iterations}" '
        f'tolerance="{_f(n.tolerance)}" impratio="{_f(n.impratio)}"/>'
    )


def render_module_xml(profile: Profile) -> str:
    """The MJCF text of one module for ``profile`` (``models/donut.xml`` is this for 'nominal')."""
    g, m, s, f, n = profile.geometry, profile.mass, profile.stiffness, profile.friction, profile.numerics
    seg = segment_geometry(profile)
    half = seg.half_pitch_m
    H = g.board_height_m
    # Masses: each SEP = rod+coil (0.65 g) + two end caps (0.15 g each, paper 3.1: caps 0.30 g);
    # the rest of the 20.9 g (board, electronics) is spread evenly over the rigid zones.
    cap_kg = 0.30 / 0.95 * m.sep_kg / 2.0
    rod_kg = m.sep_kg - 2.0 * cap_kg
    board_kg = m.board_kg / N_CONNECTORS
    L, t, w = g.sep_length_m, g.end_cap_thickness_m, g.end_cap_width_m
    board_t = 0.001  # board + components depth behind the face (m), visual and mass carrier
    contact = f'solref="{_v(n.contact_timeconst_s, n.contact_dampratio)}" solimp="{_v(*n.contact_solimp)}"'
    stop = seg.stop_rad if s.stop_enabled else OPEN_LIMIT_RAD
    table = table_load(profile)
    loaded = table.loaded
    limit = (
        f'limited="true" range="{_v(-OPEN_LIMIT_RAD, stop)}" '
        f'solreflimit="{_v(s.stop_timeconst_s, 1.0)}" '
        f'solimplimit="{_v(s.stop_dmin, 0.95, s.stop_width_rad)}"'
    )
    root_joints = [
        f'      <joint name="root_{name}" type="{kind}" axis="{axis}"/>' for name, kind, axis in root_dofs(profile)
    ]

    lines: list[str] = []
    add = lines.append
    add('<mujoco model="donut">')
    add("  <!-- One DONUT module (Wilson et al. 2020, DONUts, sections 3.1-3.3 and 3.7).")
    add(f'       Generated by donuts_mj.model.collective.render_module_xml from profile "{profile.name}";')
    add("       every number comes from models/profiles/<profile>.toml (see models/README.md). -->")
    add('  <compiler angle="radian" autolimits="true"/>')
    add("")
    add(_option_xml(profile))
    add("")
    add("  <default>")
    add('    <default class="donut">')
    add('      <joint type="hinge" axis="0 0 1"/>')
    add('      <default class="flex">')
    add(f'        <joint stiffness="{_f(s.hinge_Nm_per_rad)}" damping="{_f(s.hinge_damping_Nms_per_rad)}" {limit}/>')
    add("      </default>")
    add('      <default class="visual">')
    add('        <geom group="2" contype="0" conaffinity="0"/>')
    add("      </default>")
    add('      <default class="collision">')
    add(f'        <geom group="3" density="0" condim="3" friction="{_v(f.module, 0.005, 0.0001)}" {contact}/>')
    add('        <default class="cap">')
    add(
        f'          <geom type="box" size="{_v(*seg.cap_half_size)}" contype="{BIT_RING}" '
        f'conaffinity="{BIT_RING}" rgba="0.6 0.6 0.65 0.5"/>'
    )
    add("        </default>")
    add('        <default class="rim">')
    add(
        f'          <geom type="capsule" size="{_f(seg.rim_radius_m)}" contype="{BIT_RING}" '
        f'conaffinity="{BIT_RING}" rgba="0.2 0.6 0.3 0.4"/>'
    )
    add("        </default>")
    add('        <default class="foot">')
    add(
        f'          <geom type="sphere" size="{_f(g.foot_radius_m)}" contype="{BIT_FLOOR}" conaffinity="0" '
        f'friction="{_v(table.contact_friction, 0.005, 0.0001)}"/>'
    )
    add("        </default>")
    add("      </default>")
    add('      <site group="4" type="sphere" size="0.001" rgba="1 0 0 1"/>')
    add("    </default>")
    add("  </default>")
    add("")
    add("  <asset>")
    add('    <material name="pcb" rgba="0.1 0.45 0.2 1"/>')
    add('    <material name="steel" rgba="0.65 0.65 0.7 1"/>')
    add('    <material name="coil" rgba="0.8 0.45 0.2 1"/>')
    add('    <material name="battery" rgba="0.15 0.15 0.5 1"/>')
    add("  </asset>")
    add("")
    add("  <worldbody>")
    add(f'    <body name="donut" pos="0 0 {_f(H / 2 - FOOT_SEAT_M)}" childclass="donut">')
    lines.extend(root_joints)
    if m.with_battery:
        bx, by, bz = m.battery_size_m
        # Mounting not given in the paper: upright at the centre (only I_z matters in a planar model).
        # Its 45 mm length stands along z, bottom level with the board's lower edge.
        add(
            f'      <geom name="battery" class="visual" type="box" size="{_v(by / 2, bz / 2, bx / 2)}" '
            f'pos="0 0 {_f(bx / 2 - H / 2)}" mass="{_f(m.battery_kg)}" material="battery"/>'
        )
    else:
        # A body with joints needs mass: a token 0.1 mg marker, well below the 0.1 g budget rounding.
        add('      <geom name="hub" class="visual" type="sphere" size="0.001" mass="1e-7"/>')
    add('      <site name="centre" pos="0 0 0"/>')

    def segment(p: int, indent: str) -> None:
        vertex_angle = (p - 0.5) * CONNECTOR_PITCH_RAD
        if p == 0:
            # Welded to the root: frame at the vertex before SEP 0, x along SEP 0.
            vx, vy = g.hinge_radius_m * math.cos(vertex_angle), g.hinge_radius_m * math.sin(vertex_angle)
            add(f'{indent}<body name="seg_00" pos="{_v(vx, vy, 0.0)}">')
        else:
            q = quat_z(CONNECTOR_PITCH_RAD)
            add(f'{indent}<body name="seg_{p:02d}" pos="{_v(0.0, 2 * half, 0.0)}" quat="{_v(*q)}">')
            add(f'{indent}  <joint name="hinge_{p:02d}" class="flex"/>')
        i2 = indent + "  "
        has_foot = p % (N_CONNECTORS // g.feet) == 0
        foot_here = table.foot_kg if has_foot and loaded else 0.0  # a foot's mass comes out of its zone's board
        add(
            f'{i2}<geom name="board_{p:02d}" class="visual" type="box" size="{_v(board_t / 2, half, H / 2)}" '
            f'pos="{_v(-board_t / 2, half, 0.0)}" mass="{_f(board_kg - foot_here)}" material="pcb"/>'
        )
        add(
            f'{i2}<geom name="cap_out_{p:02d}" class="visual" type="box" size="{_v(t / 2, w / 2, w / 2)}" '
            f'pos="{_v(-t / 2, half, 0.0)}" mass="{_f(cap_kg)}" material="steel"/>'
        )
        add(
            f'{i2}<geom name="rod_{p:02d}" class="visual" type="cylinder" '
            f'size="{_v(g.sep_rod_diameter_m / 2, L / 2 - t)}" '
            f'pos="{_v(-L / 2, half, 0.0)}" quat="0.707107 0 0.707107 0" mass="{_f(rod_kg)}" material="coil"/>'
        )
        add(
            f'{i2}<geom name="cap_in_{p:02d}" class="visual" type="box" size="{_v(t / 2, w / 2, w / 2)}" '
            f'pos="{_v(-L + t / 2, half, 0.0)}" mass="{_f(cap_kg)}" material="steel"/>'
        )
        add(f'{i2}<geom name="cap_{p:02d}" class="cap" pos="{_v(*seg.cap_centre)}"/>')
        for side, (a, b) in zip("ab", seg.rims, strict=True):
            add(f'{i2}<geom name="rim_{p:02d}{side}" class="rim" fromto="{_v(*a, *b)}"/>')
        foot_z = -H / 2 + g.foot_radius_m
        if has_foot and loaded:
            # The foot rides on its own vertical slide, pressed down by a preload spring (see table_load),
            # built where its contact (margin FOOT_MARGIN_M) carries its load at rest.
            seated = foot_z + FOOT_SEAT_M + FOOT_MARGIN_M - table.seat_depth_m
            add(f'{i2}<body name="foot_body_{p:02d}" pos="{_v(-g.foot_radius_m, half, seated)}">')
            add(
                f'{i2}  <joint name="foot_z_{p:02d}" type="slide" axis="0 0 1" '
                f'range="{_v(-FOOT_TRAVEL_M, FOOT_TRAVEL_M)}" '
                f'stiffness="{table.preload_spring_N_per_m:.9g}" springref="{-PRELOAD_STRETCH_M:.9g}"/>'
            )
            add(
                f'{i2}  <geom name="foot_{p:02d}" class="foot" mass="{table.foot_kg:.9g}" '
                f'margin="{_f(FOOT_MARGIN_M)}"/>'
            )
            add(f"{i2}</body>")
        elif has_foot:
            add(f'{i2}<geom name="foot_{p:02d}" class="foot" pos="{_v(-g.foot_radius_m, half, foot_z)}"/>')
        add(f'{i2}<site name="sep_{p:02d}" pos="{_v(0.0, half, 0.0)}"/>')
        if p + 1 < N_CONNECTORS:
            segment(p + 1, i2)
        add(f"{indent}</body>")

    segment(0, "      ")
    add("    </body>")
    add("  </worldbody>")
    add("")
    add("  <contact>")
    add("    <!-- seg_11 and seg_00 meet at the closing flexible zone but are not parent and child. -->")
    add('    <exclude body1="seg_11" body2="seg_00"/>')
    add("  </contact>")
    add("")
    add("  <equality>")
    add("    <!-- Close the loop: the far vertex of seg_11 coincides with the origin of seg_00. -->")
    add(
        f'    <connect name="closure" body1="seg_11" body2="seg_00" anchor="{_v(0.0, 2 * half, 0.0)}" '
        f'solref="0.002 1"/>'
    )
    add("  </equality>")
    add("")
    add("  <tendon>")
    add("    <!-- The closing flexible zone bends by minus the sum of the eleven hinges: this tendon")
    add("         gives it the same spring, damping and end-cap stop (range sign flipped). -->")
    add(
        f'    <fixed name="closing_zone" stiffness="{_f(s.hinge_Nm_per_rad)}" '
        f'damping="{_f(s.hinge_damping_Nms_per_rad)}" springlength="0"'
    )
    add(
        f'           limited="true" range="{_v(-stop, OPEN_LIMIT_RAD)}" '
        f'solreflimit="{_v(s.stop_timeconst_s, 1.0)}" solimplimit="{_v(s.stop_dmin, 0.95, s.stop_width_rad)}">'
    )
    for p in range(1, N_CONNECTORS):
        add(f'      <joint joint="hinge_{p:02d}" coef="1"/>')
    add("    </fixed>")
    add("  </tendon>")
    add("")
    add("  <keyframe>")
    nq = len(root_joints) + (table.feet if loaded else 0) + N_CONNECTORS - 1
    add(f'    <key name="home" qpos="{" ".join(["0"] * nq)}"/>')
    add("  </keyframe>")
    add("</mujoco>")
    return "\n".join(lines) + "\n"


def module_spec(profile: Profile | None = None) -> mujoco.MjSpec:
    """One module as an MjSpec (root body ``donut`` at the origin, resting on z = 0)."""
    profile = profile or load_profile("nominal")
    return mujoco.MjSpec.from_string(render_module_xml(profile))


def static_module_spec(profile: Profile) -> mujoco.MjSpec:
    """One module frozen in its rest shape: :func:`module_spec` without its joints, feet, loop
    closure, closing-zone tendon and keyframe. Same collision geometry and SEP sites as a dynamic
    module, so what touches it or feels its magnets is unchanged; attached to the world it has no
    degree of freedom (MuJoCo skips contacts between bodies welded to the world)."""
    spec = module_spec(profile)
    for element in [
        *spec.joints,
        *spec.equalities,
        *spec.tendons,
        *spec.keys,
        *[g for g in spec.geoms if g.name.startswith("foot_")],
        *[b for b in spec.bodies if b.name.startswith("foot_body_")],
    ]:
        spec.delete(element)
    return spec


def template_path(name: str = "donut.xml") -> Path:
    """Path of an installed MJCF file in ``donuts_mj.models``."""
    return Path(str(resources.files("donuts_mj.models").joinpath(name)))

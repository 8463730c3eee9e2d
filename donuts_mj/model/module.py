"""One DONUT module as MJCF (Menagerie style, ``models/donut.xml`` is its nominal rendering) and as an
MjSpec, dynamic or frozen (see ``models/README.md`` for the derivation of every number).

* 12 rigid zones ("segments"), one per SEP, each a body; the flexible zones between them are hinge
  joints about z (class ``flex``, the only joints with a spring) at the vertices of the 12-gon whose
  chord midpoints (the SEP faces) lie at R.
* The loop is an open chain seg_00 -> seg_01 -> ... -> seg_11 closed by an equality ``connect``
  from seg_11's far end back to seg_00's origin. The twelfth flexible zone has no joint of its own:
  its angle is minus the sum of the other eleven, so a fixed tendon over hinge_01..hinge_11 carries
  its spring, damping and end-cap stop.
* Flexible zones of a length (``geometry.flex_zone_length_m`` > 0, ``flex_zone_hinges`` = n >= 2;
  off in every shipped profile): each zone is centred on its vertex and split into n hinges
  joined by n - 1 links of board (:func:`zone_pose`, :func:`zone_layout`), each hinge n x the
  zone's stiffness; a fixed tendon per zone carries its end-cap stop on the zone's bend
  (:func:`zone_stop_angle_rad`), the closure ties the closing zone's last link to seg_00 and the
  tendon ``closing_hinge`` carries that last hinge's spring.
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
from collections.abc import Callable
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
#: Each hinge of a zoned ring (geometry.flex_zone_length_m > 0) carries the rotor inertia
#: (armature) on which its spring alone would ring at this omega x timestep: a link of board is so
#: light (0.2 g, 3 mm) that its hinges' own modes lie beyond what MuJoCo's explicit spring can step
#: (omega dt < 2); without it a zoned ring at rest blew up within 0.2 s at 1 ms and 0.5 ms steps
#: (docs/bench_inference.md, rigid and flexible zones). The armature is k_hinge dt^2, 1e-8 kg m^2 at
#: 1 ms, against 6e-8 of a rigid zone about its hinge.
HINGE_OMEGA_DT = 1.0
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


def _u(angle: float) -> np.ndarray:
    """The unit vector along a frame's y axis (the board's direction) turned by ``angle`` about z."""
    return np.array([-math.sin(angle), math.cos(angle)])


@dataclass(frozen=True)
class ZonePose:
    """One flexible zone of length > 0 in the frame of the rigid zone after it (seg_p; origin at
    the polygon vertex V, x along SEP p), bent by ``bend_rad`` beyond its rest shape, spread evenly
    over its hinges (:func:`zone_pose`)."""

    hinges: tuple[tuple[float, float], ...]  # hinge j's position; the last one sits on seg_p
    link_angles: tuple[float, ...]  # frame angle of link j (the board piece carrying hinge j), j < n - 1
    prev_origin: tuple[float, float]  # seg_(p-1)'s frame origin (its polygon vertex)
    prev_angle: float  # seg_(p-1)'s frame angle (minus one pitch angle at rest)


def zone_pose(profile: Profile, bend_rad: float = 0.0) -> ZonePose:
    """The flexible zone before a rigid zone (``geometry.flex_zone_length_m`` > 0): n hinges at the
    midpoints of n equal pieces of board (L / n long; the end half-pieces belong to the rigid
    zones), each turning (30 deg + ``bend_rad``) / n, so that at rest the zone reaches
    ``Geometry.flex_zone_reach_m`` along both chords from the vertex and the rigid zones lie on the
    12-gon whose chord midpoints (the SEP faces) lie at R."""
    g = profile.geometry
    n = g.flex_zone_hinges
    piece = g.flex_zone_length_m / n
    turn = (CONNECTOR_PITCH_RAD + bend_rad) / n
    h = [np.array([0.0, g.flex_zone_reach_m - piece / 2])]  # on seg_p's chord, half a piece before Q
    for j in range(n - 2, -1, -1):
        h.insert(0, h[0] - piece * _u(-(n - 1 - j) * turn))
    prev_angle = -n * turn
    start = h[0] - piece / 2 * _u(prev_angle)  # where seg_(p-1)'s rigid zone ends
    prev_origin = start - (g.pitch_m - g.flex_zone_reach_m) * _u(prev_angle)
    return ZonePose(
        hinges=tuple((float(x), float(y)) for x, y in h),
        link_angles=tuple(-(n - 1 - j) * turn for j in range(n - 1)),
        prev_origin=(float(prev_origin[0]), float(prev_origin[1])),
        prev_angle=prev_angle,
    )


def zone_stop_angle_rad(profile: Profile) -> float:
    """Inward bend of one flexible zone (rad; its hinges' sum) at which two neighbouring inner end
    caps touch, for a zone of length > 0 bent evenly over its hinges (:func:`zone_pose`).

    The evenly bent zone is symmetric about the perpendicular bisector of its two SEP faces, so the
    caps touch when the first inner-cap corner of seg_p reaches that line (as :func:`stop_angle_rad`,
    which is this for a zone of zero length); found by bisection on the bend.
    """
    g = profile.geometry
    half = g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2)
    r_inner = -g.sep_length_m
    corners = [np.array([x, half - 0.5 * g.end_cap_width_m]) for x in (r_inner, r_inner + g.end_cap_thickness_m)]

    def clearance(bend: float) -> float:
        z = zone_pose(profile, bend)
        face = np.array([0.0, half])
        prev_face = np.array(z.prev_origin) + half * _u(z.prev_angle)
        normal = (face - prev_face) / np.linalg.norm(face - prev_face)
        mid = 0.5 * (face + prev_face)
        return min(float((c - mid) @ normal) for c in corners)

    lo, hi = 0.0, OPEN_LIMIT_RAD
    if clearance(hi) > 0.0:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clearance(mid) > 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def zoned(profile: Profile) -> bool:
    """The ring of rigid and flexible zones (``geometry.flex_zone_length_m`` > 0), not one hinge per zone."""
    return profile.geometry.flex_zone_length_m > 0.0


def segment_geometry(profile: Profile) -> SegmentGeometry:
    g = profile.geometry
    R, half, r_rim = g.radius_m, g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2), g.rim_radius_m
    t, w = g.end_cap_thickness_m, g.end_cap_width_m
    # Rim capsules on the circle of radius R - r_rim about the module centre (-R, half): their
    # surface reaches R at the cap's edge (angle psi_cap from the SEP axis) and at the flexible
    # zone (15 deg), and dips by the sagitta (~0.08 mm) between.
    psi_cap = math.atan2(0.5 * w, R)

    def on_circle(psi: float) -> tuple[float, float, float]:
        return (*rim_point(profile, psi), 0.0)

    # The rim ends where the rigid zone's board does: at the vertex (15 deg), or at the first hinge
    # of a flexible zone of length > 0 (the zone's links carry the rim on to the next rigid zone).
    psi_end = math.atan2(half - zone_pose(profile).hinges[-1][1], R) if zoned(profile) else CONNECTOR_PITCH_RAD / 2
    rims = tuple((on_circle(side * psi_cap), on_circle(side * psi_end)) for side in (-1.0, 1.0))
    return SegmentGeometry(
        half_pitch_m=half,
        cap_centre=(-t / 2, half, 0.0),
        cap_half_size=(t / 2, w / 2, w / 2),
        rim_radius_m=r_rim,
        rims=rims,
        stop_rad=zone_stop_angle_rad(profile) if zoned(profile) else stop_angle_rad(profile),
    )


def rim_point(profile: Profile, psi: float) -> tuple[float, float]:
    """The point of the rim capsules' axis circle (radius R - rim radius about the module centre) at
    ``psi`` (rad) from SEP p's axis, in seg_p's frame."""
    g = profile.geometry
    half, rho = g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2), g.radius_m - g.rim_radius_m
    return (-g.radius_m + rho * math.cos(psi), half + rho * math.sin(psi))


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


@dataclass(frozen=True)
class ZoneLayout:
    """A flexible zone of length > 0 as bodies (:func:`zone_layout`): n - 1 links (the board between
    its n hinges) in a chain from seg_(p-1) to seg_p, every position in its parent's frame."""

    hinges: int
    link_m: float  # length of a link (hinge to hinge) = the zone's length / hinges
    turn_rad: float  # each hinge's share of the 30 deg at rest (the quat between two bodies)
    first_link_pos: tuple[float, float]  # link 0's origin (its hinge) in seg_(p-1)'s frame
    segment_pos: tuple[float, float]  # seg_p's origin (the polygon vertex) in the last link's frame
    segment_joint_pos: tuple[float, float]  # the zone's last hinge in seg_p's frame
    link_rims: tuple[tuple[tuple[float, float], tuple[float, float]], ...]  # link j's rim capsule, its frame
    rigid_board_m: float  # board length on a rigid zone (hinge to hinge)


def _local(point: np.ndarray, origin: np.ndarray, angle: float) -> tuple[float, float]:
    """``point`` in the frame at ``origin`` turned by ``angle`` (rounding noise below 1 fm set to 0)."""
    c, s = math.cos(angle), math.sin(angle)
    d = point - origin
    x, y = float(c * d[0] + s * d[1]), float(-s * d[0] + c * d[1])
    return (0.0 if abs(x) < 1e-15 else x, 0.0 if abs(y) < 1e-15 else y)


def zone_layout(profile: Profile) -> ZoneLayout:
    """The rest pose of :func:`zone_pose` as nested bodies (``geometry.flex_zone_length_m`` > 0)."""
    g = profile.geometry
    z = zone_pose(profile)
    n = g.flex_zone_hinges
    h = [np.array(x) for x in z.hinges]
    psi = [math.atan2(hj[1] - g.radius_m * math.tan(CONNECTOR_PITCH_RAD / 2), hj[0] + g.radius_m) for hj in h]
    rims = tuple(
        (
            _local(np.array(rim_point(profile, psi[j])), h[j], z.link_angles[j]),
            _local(np.array(rim_point(profile, psi[j + 1])), h[j], z.link_angles[j]),
        )
        for j in range(n - 1)
    )
    return ZoneLayout(
        hinges=n,
        link_m=g.flex_zone_length_m / n,
        turn_rad=CONNECTOR_PITCH_RAD / n,
        first_link_pos=_local(h[0], np.array(z.prev_origin), z.prev_angle),
        segment_pos=_local(np.zeros(2), h[-2], z.link_angles[-1]),
        segment_joint_pos=z.hinges[-1],
        link_rims=rims,
        rigid_board_m=g.rigid_zone_m + g.flex_zone_length_m / n,
    )


def hinge_names(profile: Profile) -> tuple[tuple[str, ...], ...]:
    """The hinge joints of each flexible zone, zone k first (the zone before rigid zone k; one
    definition of the names). The closing zone 0 lacks its last hinge: the loop closure stands for it."""
    n = profile.geometry.flex_zone_hinges
    if not zoned(profile):
        return ((),) + tuple((f"hinge_{k:02d}",) for k in range(1, N_CONNECTORS))
    return tuple(tuple(f"hinge_{k:02d}_{j}" for j in range(n - (k == 0))) for k in range(N_CONNECTORS))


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
    soft_stop = f'solreflimit="{_v(s.stop_timeconst_s, 1.0)}" solimplimit="{_v(s.stop_dmin, 0.95, s.stop_width_rad)}"'
    # A zone of n hinges in series: each n times the zone's stiffness and damping, so the zone's
    # small-bend stiffness is the profile's. Its end-cap stop acts on the zone's bend (the sum of
    # its hinges, a tendon per zone); a hinge alone is only kept from folding (OPEN_LIMIT_RAD).
    zl = zone_layout(profile) if zoned(profile) else None
    k_hinge = s.hinge_Nm_per_rad * g.flex_zone_hinges
    c_hinge = s.hinge_damping_Nms_per_rad * g.flex_zone_hinges
    hinge_stop = stop if zl is None else OPEN_LIMIT_RAD
    limit = f'limited="true" range="{_v(-OPEN_LIMIT_RAD, hinge_stop)}" {soft_stop}'
    zone_hinges = hinge_names(profile)
    root_joints = [
        f'      <joint name="root_{name}" type="{kind}" axis="{axis}"/>' for name, kind, axis in root_dofs(profile)
    ]

    if zl is not None:
        rigid_share = zl.rigid_board_m / (g.rigid_zone_m + g.flex_zone_length_m)
        link_share = zl.link_m / (g.rigid_zone_m + g.flex_zone_length_m)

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
    armature = "" if zl is None else f' armature="{_f(k_hinge * (n.timestep_s / HINGE_OMEGA_DT) ** 2)}"'
    add(f'        <joint stiffness="{_f(k_hinge)}" damping="{_f(c_hinge)}"{armature} {limit}/>')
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
        elif zl is None:
            q = quat_z(CONNECTOR_PITCH_RAD)
            add(f'{indent}<body name="seg_{p:02d}" pos="{_v(0.0, 2 * half, 0.0)}" quat="{_v(*q)}">')
            add(f'{indent}  <joint name="hinge_{p:02d}" class="flex"/>')
        else:  # after the links of its flexible zone; the zone's last hinge sits on this rigid zone
            q = quat_z(zl.turn_rad)
            add(f'{indent}<body name="seg_{p:02d}" pos="{_v(*zl.segment_pos, 0.0)}" quat="{_v(*q)}">')
            add(f'{indent}  <joint name="{zone_hinges[p][-1]}" class="flex" pos="{_v(*zl.segment_joint_pos, 0.0)}"/>')
        i2 = indent + "  "
        has_foot = p % (N_CONNECTORS // g.feet) == 0
        foot_here = table.foot_kg if has_foot and loaded else 0.0  # a foot's mass comes out of its zone's board
        # The board's mass per pitch spread along its length: the links of a zoned ring carry theirs.
        rigid_board, rigid_kg = (half, board_kg) if zl is None else (zl.rigid_board_m / 2, board_kg * rigid_share)
        add(
            f'{i2}<geom name="board_{p:02d}" class="visual" type="box" size="{_v(board_t / 2, rigid_board, H / 2)}" '
            f'pos="{_v(-board_t / 2, half, 0.0)}" mass="{_f(rigid_kg - foot_here)}" material="pcb"/>'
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
        nxt = p + 1 if p + 1 < N_CONNECTORS else None
        if zl is not None:  # the next flexible zone's links (after seg_11: the closing zone's)
            i3 = i2
            for j in range(zl.hinges - 1):
                k = (p + 1) % N_CONNECTORS
                pos = zl.first_link_pos if j == 0 else (0.0, zl.link_m)
                add(f'{i3}<body name="flex_{k:02d}_{j}" pos="{_v(*pos, 0.0)}" quat="{_v(*quat_z(zl.turn_rad))}">')
                add(f'{i3}  <joint name="{zone_hinges[k][j]}" class="flex"/>')
                add(
                    f'{i3}  <geom name="board_{k:02d}_{j}" class="visual" type="box" '
                    f'size="{_v(board_t / 2, zl.link_m / 2, H / 2)}" pos="{_v(-board_t / 2, zl.link_m / 2, 0.0)}" '
                    f'mass="{_f(board_kg * link_share)}" material="pcb"/>'
                )
                r0, r1 = zl.link_rims[j]
                add(f'{i3}  <geom name="rim_{k:02d}_{j}" class="rim" fromto="{_v(*r0, 0.0, *r1, 0.0)}"/>')
                i3 += "  "
            if nxt is not None:
                segment(nxt, i3)
            for _ in range(zl.hinges - 1):
                i3 = i3[:-2]
                add(f"{i3}</body>")
        elif nxt is not None:
            segment(nxt, i2)
        add(f"{indent}</body>")

    segment(0, "      ")
    add("    </body>")
    add("  </worldbody>")
    add("")
    if zl is None:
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
        add(f'           limited="true" range="{_v(-stop, OPEN_LIMIT_RAD)}" {soft_stop}>')
        for p in range(1, N_CONNECTORS):
            add(f'      <joint joint="hinge_{p:02d}" coef="1"/>')
        add("    </fixed>")
        add("  </tendon>")
    else:
        _zoned_closure(add, zl, zone_hinges, k_hinge, c_hinge, stop, soft_stop)
    add("")
    add("  <keyframe>")
    nq = len(root_joints) + (table.feet if loaded else 0) + sum(len(z) for z in zone_hinges)
    add(f'    <key name="home" qpos="{" ".join(["0"] * nq)}"/>')
    add("  </keyframe>")
    add("</mujoco>")
    return "\n".join(lines) + "\n"


def _zoned_closure(
    add: Callable[[str], None],
    zl: ZoneLayout,
    zone_hinges: tuple[tuple[str, ...], ...],
    k_hinge: float,
    c_hinge: float,
    stop: float,
    soft_stop: str,
) -> None:
    """The contact exclusions, loop closure and tendons of a zoned ring (:func:`render_module_xml`)."""
    n = zl.hinges
    add("  <contact>")
    add("    <!-- The bodies of one flexible zone (rigid zone, links, rigid zone) overlap at their hinges")
    add("         but are not all parent and child. -->")
    for k in range(N_CONNECTORS):
        group = [f"seg_{(k - 1) % N_CONNECTORS:02d}", *(f"flex_{k:02d}_{j}" for j in range(n - 1)), f"seg_{k:02d}"]
        for i, a in enumerate(group):
            for b in group[i + 1 :]:
                parent_child = group.index(b) == i + 1 and not (k == 0 and b == "seg_00")
                if not parent_child:
                    add(f'    <exclude body1="{a}" body2="{b}"/>')
    add("  </contact>")
    add("")
    add("  <equality>")
    add("    <!-- Close the loop: the far end of the closing zone's last link sits on seg_00's first hinge. -->")
    add(
        f'    <connect name="closure" body1="flex_00_{n - 2}" body2="seg_00" anchor="{_v(0.0, zl.link_m, 0.0)}" '
        f'solref="0.002 1"/>'
    )
    add("  </equality>")
    add("")
    add("  <tendon>")
    every = [name for zone in zone_hinges for name in zone]
    add("    <!-- The closing zone's last hinge bends by minus the sum of all the others: this tendon")
    add("         gives it a hinge's spring and damping. -->")
    add(f'    <fixed name="closing_hinge" stiffness="{_f(k_hinge)}" damping="{_f(c_hinge)}" springlength="0">')
    for name in every:
        add(f'      <joint joint="{name}" coef="1"/>')
    add("    </fixed>")
    add("    <!-- Each zone's end-cap stop on its bend, the sum of its hinges; the closing zone bends by")
    add("         minus the sum of every hinge outside it (range sign flipped). -->")
    for k in range(N_CONNECTORS):
        members = zone_hinges[k] if k else [name for zone in zone_hinges[1:] for name in zone]
        lo, hi = (-OPEN_LIMIT_RAD, stop) if k else (-stop, OPEN_LIMIT_RAD)
        add(f'    <fixed name="zone_{k:02d}" limited="true" range="{_v(lo, hi)}" {soft_stop}>')
        for name in members:
            add(f'      <joint joint="{name}" coef="1"/>')
        add("    </fixed>")
    add("  </tendon>")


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

"""The energy budget of the primitives' roll: can the magnets pay for the roll the bench saw?

    python -m experiments.roll_energy [--profile bench] [--contact FILE.json [--point NAME]] [--out DIR] [--quick]

The mover starts bonded to the pivot (pivot at the origin, orientation 0; mover at 2R on +x,
orientation 0: pivot SEP 0 faces mover SEP 6, docs/primitives.md) with the SEP levels around the
last switch of a primitive (:func:`cases`, roll reading): the paper's rotation-translation (3.2;
mover places 1..4 = SEPs 7, 6, 5, 4, pivot places 11, 0, 1, 2), whose step 3 flips mover SEP 6
from N to S, and the gear-like move, whose last charge releases the old bond (``sequential``:
pivot SEP 0 off; ``sync``: both). Two rigid-body paths, each at fixed SEP levels:

* the **roll** the bench found for the rotation-translation (48/50) and the planners assume for
  the gear-like move: the mover rolls on the pivot's rim, its centre orbiting alpha = 0..30 deg at
  2R while it turns 2 alpha, so that mover SEP 5 lands on pivot SEP 1;
* the **spin** about the mover's own axis (the model's rotation-translation failures, the paper's
  gear-like failure): the mover turns beta = 0..30 deg in place, so that mover SEP 5 lands on pivot
  SEP 0.

Along each path, with undeformed rings (SEP faces on the circle of radius R):

* the magnets' work ``W_mag`` on the mover (the force and torque of the profile's SEP law,
  ``donuts_mj.magnets.law.sep_forces``, integrated along the path; at fixed levels the law is a
  potential, so this is the potential drop from start to end);
* the table friction's work, ``mu_table x m g / n x sum of the feet's path lengths`` (Coulomb, each
  of the n feet carrying m g / n, the feet where the compiled model has them);
* for the spin, the module friction on the contact it would slide if the rings stayed touching,
  ``mu_module x N x R x 30 deg`` with N the magnets' mean pull of the mover onto the pivot (the
  rolling contact does not slide). It is reported, not counted in mu*: the model's spins start
  with the contact pushed open (docs/gear_study.md 3), so the table term is the lower bound.

Energy conservation with the mover at rest at both ends: the path can be completed only if the
magnets' work exceeds the friction's, whatever the dynamics (inertia and kicks redistribute energy
in time, they do not add to it). The levels change while the old bond switches; the upper bound
``W_mag_max`` is the magnets' work for the most favourable timing of the switch: the levels it
passes through (the charge response of docs/sep_model.md 3) follow one another in their order,
each held over a stretch of the path chosen to maximise the work.

Three table frictions per path, case and law (levels after the last switch): **mu*** = W_mag / (friction work per unit
mu), the largest at which the magnets could pay for the path at all; **mu_start**, the largest at
which the magnets' generalised force at the start of the path exceeds the table's (below it the
mover can begin the path from rest); **mu_pass**, the largest at which it does so all along the path
(a quasi-static passage).

The candidate "a contact that follows the pivot" (issue 29 s. 2, :func:`contact_budget`): the roll
again, with the next pair's gap (:func:`next_pair`: mover SEP 5, pivot SEP 1) as a deformed band
would hold it: ``rigid`` (the above), ``measured`` (the rigid gap less the closure that
``experiments.pivot_contact`` measured with deformable rings at the same orbit: ``--contact
FILE.json --point NAME``, whose constants the budget then takes too) and ``wrap`` (the pair at
contact, facing, along the whole roll). The pull at that gap reaches the mover's body whole (the
most a band can pass on), which gives mu_start and mu_pass; the work is capped at the rigid roll's,
since a band undeformed at both ends adds no energy. For the wrap, the least elastic energy of the
band wrapped at both pairs (:func:`wrap_band_energy_J`) against the most the pair's pull can store
closing its gap (:func:`pair_closing_work_J`): the wrap can form from rest only if the second
exceeds the first.

Writes OUT/roll_energy.json and OUT/roll_energy.md: per law (the profile's and the other one) and
case, W_mag of the roll and of the spin, the friction work per unit mu, mu*, mu_start and
mu_pass, and the generalised forces along the path; then the roll per contact. ``--quick``: 31
points per path instead of 301.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, GRAVITY_M_PER_S2, N_CONNECTORS
from experiments.common import add_profile_argument, base_parser, check_profile, run_main, write_json

Levels = dict[tuple[int, int], float]  # {(module, SEP): level}; module 0 = mover, 1 = pivot


def flip_levels(params: Any) -> tuple[float, ...]:
    """The levels a fully north SEP passes through while five charges flip it to south (+1 first,
    then after each charge): the charge response of docs/sep_model.md 3, as the bank applies it
    (``donuts_mj.calibrate.charges.level_after``, by symmetry of north and south)."""
    from donuts_core.constants import CHARGES_TO_FLIP
    from donuts_mj.calibrate.charges import level_after

    return tuple(-level_after(n, params)[0] for n in range(CHARGES_TO_FLIP + 1))


@dataclass(frozen=True)
class Case:
    """A primitive's last switch: the levels before it and every state it passes through, the last
    of them the levels after it (unnamed SEPs are off: the paper's "X", left alone, starts off)."""

    name: str
    before: Levels
    passes: tuple[Levels, ...]

    @property
    def after(self) -> Levels:
        return self.passes[-1]


def rotation_translation_case(flip: Sequence[float]) -> Case:
    """Paper 3.2, roll reading: step 2 [X-N-N-X; X-S-S-X], then step 3 flips mover SEP 6 (place 2)
    to S through the levels ``flip``: [X-S-N-X; X-S-S-X]."""
    step2 = {(0, 6): 1.0, (0, 5): 1.0, (1, 0): -1.0, (1, 1): -1.0}
    return Case("rotation-translation", step2, tuple({**step2, (0, 6): lv} for lv in flip))


def gear_case(variant: str, flip: Sequence[float]) -> Case:
    """The gear-like move (docs/primitives.md, ``donuts_mj.primitives.schedules.gear``, roll
    reading): the new pair (pivot SEP 1 N, mover SEP 5 S) is on, then the old bond (pivot SEP 0 N -
    mover SEP 6 S) is released: one OFF charge into pivot SEP 0 (``sequential``) or into both
    (``sync``), or the charges that flip pivot SEP 0 to S through the levels ``flip`` (``repel``;
    ``sync-repel`` ends the same)."""
    before = {(1, 0): 1.0, (0, 6): -1.0, (1, 1): 1.0, (0, 5): -1.0}
    if variant == "repel":
        return Case("gear (repel, sync-repel)", before, tuple({**before, (1, 0): lv} for lv in flip))
    released = [(1, 0)] if variant == "sequential" else [(1, 0), (0, 6)]
    return Case(f"gear ({variant})", before, ({k: (0.0 if k in released else v) for k, v in before.items()},))


def cases(params: Any) -> tuple[Case, ...]:
    """The last switches the study budgets, with the flip levels of ``params``'s charge response."""
    flip = flip_levels(params)
    return (
        rotation_translation_case(flip),
        gear_case("sequential", flip),
        gear_case("sync", flip),
        gear_case("repel", flip),
    )


Pose = tuple[np.ndarray, float]  # mover centre (m, (2,)) and orientation (rad)


@dataclass(frozen=True)
class MoverPath:
    """A rigid path of the mover: ``pose(s)`` for s in [0, 1], and the contact slip per unit s (m)."""

    name: str
    pose: Callable[[float], Pose]
    slip_m: float  # contact sliding length over the whole path (0 for a roll)


def roll_path(radius_m: float) -> MoverPath:
    """Rolling on the pivot's rim: centre 2R at orbit alpha, orientation 2 alpha, alpha 0..30 deg."""

    def pose(s: float) -> Pose:
        a = s * CONNECTOR_PITCH_RAD
        return np.array([2 * radius_m * math.cos(a), 2 * radius_m * math.sin(a)]), 2 * a

    return MoverPath("roll", pose, 0.0)


def spin_path(radius_m: float) -> MoverPath:
    """Turning in place by one pitch (mover SEP 5 onto pivot SEP 0), sliding R x 30 deg of rim."""

    def pose(s: float) -> Pose:
        return np.array([2 * radius_m, 0.0]), s * CONNECTOR_PITCH_RAD

    return MoverPath("spin", pose, radius_m * CONNECTOR_PITCH_RAD)


def ring_seps(centre: np.ndarray, theta: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Face centres (12, 2) m and outward normals (12, 2) of an undeformed ring; SEP k at theta + k
    pitch (``donuts_mj.model.readback.undeformed_faces_m`` for one module)."""
    from donuts_mj.model.readback import undeformed_faces_m

    faces, normal = undeformed_faces_m(np.asarray(centre)[None, :], np.array([theta]), radius_m)
    return faces[0], normal[0]


def next_pair() -> tuple[int, int]:
    """(mover SEP, pivot SEP) that the roll bonds: the rotation-translation's expected contact,
    roll reading (``donuts_mj.primitives.schedules``; mover SEP 5 on pivot SEP 1)."""
    from donuts_mj.primitives.schedules import build

    pivot_sep, mover_sep = build("rotation-translation", "roll").expected_contact
    return int(mover_sep), int(pivot_sep)


def rigid_gap_m(path: MoverPath, s: float, radius_m: float) -> float:
    """Distance between the faces of the :func:`next_pair` at ``path.pose(s)``, undeformed rings."""
    km, kp = next_pair()
    centre, theta = path.pose(s)
    pm, _ = ring_seps(centre, theta, radius_m)
    pp, _ = ring_seps(np.zeros(2), 0.0, radius_m)
    return float(np.linalg.norm(pm[km] - pp[kp]))


def level_vector(levels: dict[tuple[int, int], float]) -> np.ndarray:
    out = np.zeros(2 * N_CONNECTORS)
    for (module, sep), value in levels.items():
        out[module * N_CONNECTORS + sep] = value
    return out


def mover_wrench(
    pose: Pose, levels: np.ndarray, params: Any, radius_m: float, gap_m: float | None = None
) -> tuple[np.ndarray, float]:
    """Net magnet force (N, (2,)) on the mover and torque (N m) about its centre, pivot at the origin.

    ``gap_m``: the next pair's faces held that far apart by a deformed band (None: undeformed
    rings). The mover's face of the :func:`next_pair` moves from its place on the undeformed ring
    towards the pivot's face along the line between them, to ``gap_m`` from it, and turns from its
    undeformed direction towards facing the pivot's face in proportion to the gap closed (at
    contact: facing it; at the undeformed gap: undeformed). Its force reaches the mover's body at
    that point (a band that transmits the whole pull: the most a band can pass on); the other SEPs
    stay on the undeformed ring."""
    from donuts_mj.magnets.law import sep_forces

    centre, theta = pose
    pm, nm = ring_seps(centre, theta, radius_m)
    pp, npv = ring_seps(np.zeros(2), 0.0, radius_m)
    if gap_m is not None:
        km, kp = next_pair()
        line = pm[km] - pp[kp]
        g_rigid = float(np.linalg.norm(line))
        kept = min(1.0, gap_m / g_rigid) if g_rigid > 1e-12 else 0.0  # fraction of the gap left
        a0 = math.atan2(nm[km, 1], nm[km, 0])
        a1 = math.atan2(-npv[kp, 1], -npv[kp, 0])
        a = a0 + (1.0 - kept) * ((a1 - a0 + math.pi) % (2 * math.pi) - math.pi)
        pm[km], nm[km] = pp[kp] + kept * line, np.array([math.cos(a), math.sin(a)])
    pos, normal = np.vstack([pm, pp]), np.vstack([nm, npv])
    owner = np.repeat([0, 1], N_CONNECTORS)
    force, torque = sep_forces(pos, normal, levels, owner, params)
    f = force[:N_CONNECTORS]
    arm = pm - centre
    tau = float(np.sum(arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0]) + np.sum(torque[:N_CONNECTORS]))
    return f.sum(axis=0), tau


def generalised_forces(
    path: MoverPath,
    level_sets: Sequence[np.ndarray],
    params: Any,
    radius_m: float,
    points: int,
    gap: Callable[[float], float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, Q, press): the magnets' generalised force dW/ds (J) along the path for each level set
    (rows), at the midpoints of ``points - 1`` equal steps, and the pull of the mover onto the
    pivot (N, >= 0) for each level set. ``gap(s)``: the next pair's gap (m) along the path
    (:func:`mover_wrench`); None: undeformed rings."""
    s = np.linspace(0.0, 1.0, points)
    mid = 0.5 * (s[1:] + s[:-1])
    q = np.zeros((len(level_sets), len(mid)))
    press = np.zeros_like(q)
    for k, sk in enumerate(mid):
        c0, t0 = path.pose(float(s[k]))
        c1, t1 = path.pose(float(s[k + 1]))
        cm, tm = path.pose(float(sk))
        ds = float(s[k + 1] - s[k])
        radial = cm / np.linalg.norm(cm)
        g = None if gap is None else gap(float(sk))
        for row, lv in enumerate(level_sets):
            f, tau = mover_wrench((cm, tm), lv, params, radius_m, g)
            q[row, k] = (float(f @ (c1 - c0)) + tau * (t1 - t0)) / ds
            press[row, k] = max(0.0, -float(f @ radial))
    return mid, q, press


def best_ordered_work(q: np.ndarray) -> float:
    """The largest sum over the path's steps of ``q[k(i), i]`` with ``k`` never decreasing along
    the path: the magnets' work (per unit step) for the most favourable timing of a switch whose
    levels (rows of ``q``, in the order the charges reach them) come one after the other."""
    best = q[:, 0].copy()
    for i in range(1, q.shape[1]):
        best = np.maximum.accumulate(best) + q[:, i]
    return float(best.max())


def feet_path_m(path: MoverPath, feet_local: np.ndarray, points: int) -> np.ndarray:
    """Summed path length (m) of the feet (``feet_local``: (n, 2) m in the mover's frame) over each
    of the ``points - 1`` equal steps of the path."""
    steps = []
    prev = None
    for s in np.linspace(0.0, 1.0, points):
        c, th = path.pose(float(s))
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        p = c + feet_local @ rot.T
        if prev is not None:
            steps.append(float(np.sum(np.linalg.norm(p - prev, axis=1))))
        prev = p
    return np.asarray(steps)


def module_feet_and_mass(profile: Any) -> tuple[np.ndarray, float]:
    """The feet (n, 2) m about the centre of a seated module at orientation 0, and its mass (kg),
    from the compiled model (``donuts_mj.model.probes.single_module``)."""
    import mujoco

    from donuts_mj.model.probes import single_module
    from donuts_mj.model.readback import module_centres_m, module_inertia_z

    col, data = single_module(profile)
    mujoco.mj_forward(col.model, data)
    names = [f"m00_foot_{p:02d}" for p in range(N_CONNECTORS)]
    ids = [mujoco.mj_name2id(col.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    ids = [i for i in ids if i >= 0]
    centre = module_centres_m(data, col.handles)[0]
    _, mass = module_inertia_z(col.model, data, col.handles, 0)
    return data.geom_xpos[ids, :2] - centre, mass


def path_budget(
    path: MoverPath,
    sets: Sequence[np.ndarray],
    params: Any,
    radius: float,
    points: int,
    weight: float,
    feet: np.ndarray,
    gap: Callable[[float], float] | None = None,
) -> dict[str, Any]:
    """One path's budget: ``sets`` the level sets (before, then every state of the switch, the
    last: after), the mover of ``weight`` (N) on ``feet``; ``gap``: the next pair's gap along the
    path (None: undeformed rings; :func:`generalised_forces`)."""
    s, q, press = generalised_forces(path, sets, params, radius, points, gap)
    ds = 1.0 / (points - 1)
    w_before, w_after = (float(np.sum(q[i]) * ds) for i in (0, -1))
    w_max = best_ordered_work(q[1:]) * ds
    feet_steps = feet_path_m(path, feet, points)
    table_per_mu = weight / len(feet) * float(feet_steps.sum())  # J per unit mu
    # the table's generalised friction force per unit mu, step by step (J per unit s)
    q_fric = weight / len(feet) * feet_steps / ds
    contact_per_mu = float(np.mean(press[-1])) * path.slip_m  # J per unit module mu (spin only)
    return {
        "W_mag_before_mJ": 1e3 * w_before,
        "W_mag_after_mJ": 1e3 * w_after,
        "W_mag_max_mJ": 1e3 * w_max,
        "feet_path_mm": 1e3 * float(feet_steps.sum()),
        "table_friction_mJ_per_mu": 1e3 * table_per_mu,
        "contact_friction_mJ_per_mu": 1e3 * contact_per_mu,
        "mean_press_N_after": float(np.mean(press[-1])),
        "mu_star_after": max(0.0, w_after) / table_per_mu,
        "mu_star_max": max(0.0, w_max) / table_per_mu,
        "mu_start_after": max(0.0, float(q[-1, 0])) / float(q_fric[0]),
        "mu_pass_after": max(0.0, float(np.min(q[-1] / q_fric))),
        "Q_after_mJ": [round(1e3 * float(x), 5) for x in q[-1]],
        "Q_table_friction_mJ_per_mu": [round(1e3 * float(x), 5) for x in q_fric],
        "s": [round(float(x), 5) for x in s],
    }


def budget(profile: Any, law: str, case: Case, points: int, feet: np.ndarray, mass: float) -> dict[str, Any]:
    """Both paths' energy budget for ``case`` under ``law`` ("table" or "dipole") on ``profile``,
    the mover standing on ``feet`` ((n, 2) m about its centre) with ``mass`` (kg)."""
    params = dataclasses.replace(profile.sep_params(), law=law)
    radius = profile.geometry.radius_m
    weight = mass * GRAVITY_M_PER_S2
    sets = [level_vector(case.before), *(level_vector(p) for p in case.passes)]  # the last: after
    out: dict[str, Any] = {"law": law, "case": case.name, "mass_kg": mass, "paths": {}}
    for path in (roll_path(radius), spin_path(radius)):
        out["paths"][path.name] = path_budget(path, sets, params, radius, points, weight, feet)
    return out


#: The candidate "a contact that follows the pivot" (issue 29 s. 2): how the next pair's gap goes
#: along the roll. ``rigid``: undeformed rings (the budget above); ``measured``: the rigid gap less
#: the closure a deformed ring was measured to add at the same orbit (``experiments.pivot_contact``);
#: ``wrap``: the pair at contact, facing, along the whole roll (the band wrapped round the pivot).
CONTACTS = ("rigid", "measured", "wrap")


@dataclass(frozen=True)
class Closure:
    """A measured closure of the next pair's gap by the rings' deformation, against the orbit:
    ``closure_mm[i]`` at ``orbit_deg[i]`` (increasing); held at its end values outside them."""

    orbit_deg: tuple[float, ...]
    closure_mm: tuple[float, ...]
    source: str = ""


def contact_gap(contact: str, radius_m: float, closure: Closure | None = None) -> Callable[[float], float] | None:
    """The next pair's gap (m) along the roll for a :data:`CONTACTS` entry (None: undeformed rings)."""
    if contact == "rigid":
        return None
    if contact == "wrap":
        return lambda s: 0.0
    if contact != "measured" or closure is None:
        raise ValueError(f"contact {contact!r} needs a measured closure" if contact == "measured" else contact)
    roll = roll_path(radius_m)
    orbit, close = np.asarray(closure.orbit_deg), 1e-3 * np.asarray(closure.closure_mm)

    def gap(s: float) -> float:
        a = math.degrees(s * CONNECTOR_PITCH_RAD)
        return max(0.0, rigid_gap_m(roll, s, radius_m) - float(np.interp(a, orbit, close)))

    return gap


def wrap_band_energy_J(hinge_Nm_per_rad: float) -> float:
    """Least elastic energy (J) of a mover's band wrapped on the pivot's rim at both pairs: the
    flexible zone between the mover's bonded SEP and its next one opened by two pitches (their faces
    then face pivot SEPs 0 and 1, the mirror image of the pivot's rim), and the other eleven zones
    bent inwards by as much between them (the ring's zone bends sum to zero,
    ``donuts_mj.model.module``), evenly: the least energy that allows. A lower bound: the loop's
    closure in position asks more."""
    theta = 2.0 * CONNECTOR_PITCH_RAD
    return 0.5 * hinge_Nm_per_rad * theta**2 * (1.0 + 1.0 / (N_CONNECTORS - 1))


def pair_closing_work_J(levels: np.ndarray, params: Any, radius_m: float, steps: int = 200) -> float:
    """The next pair's own work (J) on the mover's face taken from its place on the undeformed ring
    at the roll's start to contact, facing the pivot's face (position and normal angle varied
    linearly), ``levels`` (24,) of which only the pair's count: the most a band closing that gap
    from rest can store."""
    from donuts_mj.magnets.law import sep_forces

    km, kp = next_pair()
    c0, th0 = roll_path(radius_m).pose(0.0)
    pm, nm = ring_seps(c0, th0, radius_m)
    pp, npv = ring_seps(np.zeros(2), 0.0, radius_m)
    p0, p1 = pm[km], pp[kp]
    a0 = math.atan2(nm[km, 1], nm[km, 0])
    a1 = math.atan2(-npv[kp, 1], -npv[kp, 0])
    a1 = a0 + (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
    lv = np.array([levels[km], levels[N_CONNECTORS + kp]])
    work = 0.0
    for t0, t1 in zip(np.linspace(0, 1, steps)[:-1], np.linspace(0, 1, steps)[1:], strict=True):
        t = 0.5 * (t0 + t1)
        a = a0 + t * (a1 - a0)
        pos = np.array([p0 + t * (p1 - p0), p1])
        normal = np.array([[math.cos(a), math.sin(a)], npv[kp]])
        force, torque = sep_forces(pos, normal, lv, np.array([0, 1]), params)
        work += float(force[0] @ ((t1 - t0) * (p1 - p0))) + float(torque[0]) * (t1 - t0) * (a1 - a0)
    return work


def contact_budget(
    profile: Any,
    law: str,
    case: Case,
    points: int,
    feet: np.ndarray,
    mass: float,
    rigid_roll: dict[str, Any],
    closure: Closure | None = None,
) -> dict[str, Any]:
    """The roll's budget for each contact of :data:`CONTACTS` (``measured`` only with a
    ``closure``), ``rigid_roll`` the undeformed roll's (:func:`budget`).

    A deformed band moves the force of the next pair on the mover earlier along the roll (its
    generalised force, hence mu_start and mu_pass, are those of the pull at the deformed gap), but it
    cannot add to the work: the band starts and ends undeformed, so its elastic energy is zero at
    both ends, and at fixed levels the magnets' work from the undeformed start to the end is the
    potential drop, whatever the ring does between. mu* is therefore the transmitted work capped at
    the undeformed roll's (``W_transmitted_*`` before the cap)."""
    params = dataclasses.replace(profile.sep_params(), law=law)
    radius = profile.geometry.radius_m
    weight = mass * GRAVITY_M_PER_S2
    sets = [level_vector(case.before), *(level_vector(p) for p in case.passes)]
    out: dict[str, Any] = {"law": law, "case": case.name, "contacts": {"rigid": rigid_roll}}
    for contact in CONTACTS[1:]:
        if contact == "measured" and closure is None:
            continue
        gap = contact_gap(contact, radius, closure)
        b = path_budget(roll_path(radius), sets, params, radius, points, weight, feet, gap)
        per_mu = b["table_friction_mJ_per_mu"]
        for which in ("after", "max"):
            b[f"W_transmitted_{which}_mJ"] = b[f"W_mag_{which}_mJ"]
            b[f"W_mag_{which}_mJ"] = min(b[f"W_mag_{which}_mJ"], rigid_roll[f"W_mag_{which}_mJ"])
            b[f"mu_star_{which}"] = max(0.0, b[f"W_mag_{which}_mJ"]) / per_mu
        b["gap_mm_start"] = 1e3 * gap(0.0) if gap else None
        if contact == "wrap":
            b["wrap_band_energy_mJ"] = 1e3 * wrap_band_energy_J(profile.stiffness.hinge_Nm_per_rad)
            b["pair_closing_work_mJ"] = 1e3 * pair_closing_work_J(sets[-1], params, radius)
        out["contacts"][contact] = b
    return out


def report(doc: dict[str, Any]) -> str:
    mu_t, mu_m = doc["mu_table"], doc["mu_module"]
    at = f", point `{doc['point']}`" if doc.get("point") else ""
    lines = [
        f"# Energy budget of the last switch of each primitive (profile `{doc['profile']}`{at})",
        "",
        f"Table friction of the profile mu = {mu_t:g}, module friction {mu_m:g}; "
        "W_mag: the magnets' work along the path (before: the levels before the primitive's last "
        "switch; after: after it; max: its levels in their order, each over the stretch of the path that "
        "gives the most work).",
        "",
        "| case | law | path | W_mag before (mJ) | W_mag after (mJ) | W_mag max (mJ) | table friction per mu (mJ) "
        "| friction at the profile's mu (mJ) | mu* after | mu* max | mu_start after | mu_pass after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in doc["budgets"]:
        for name, p in b["paths"].items():
            fr = mu_t * p["table_friction_mJ_per_mu"] + mu_m * p["contact_friction_mJ_per_mu"]
            lines.append(
                f"| {b['case']} | {b['law']} | {name} | {p['W_mag_before_mJ']:.3f} | {p['W_mag_after_mJ']:.3f} | "
                f"{p['W_mag_max_mJ']:.3f} | {p['table_friction_mJ_per_mu']:.3f} | {fr:.3f} | "
                f"{p['mu_star_after']:.3f} | {p['mu_star_max']:.3f} | {p['mu_start_after']:.3f} | "
                f"{p['mu_pass_after']:.3f} |"
            )
    if doc.get("contacts"):
        lines += [
            "",
            "## A contact that follows the pivot: the roll with the next pair's gap as the band allows",
            "",
            "rigid: undeformed rings (the table above); measured: the rigid gap less the closure "
            f"measured with deformable rings ({doc.get('closure_source') or '-'}); wrap: the next pair "
            "at contact, facing, along the whole roll. The pull at that gap reaches the mover's body "
            "whole (the most a band can pass on); W transmitted: its work along the roll; W after: "
            "capped at the undeformed roll's (the band is undeformed at both ends, so it adds no "
            "energy); mu* from the capped work, mu_start and mu_pass from the generalised force. Band "
            "energy of the wrap: the least elastic energy of the mover's band wrapped on the pivot at "
            "both pairs (the profile's hinge); the pair's closing work: the most its pull stores "
            "closing the gap from the undeformed start to contact.",
            "",
            "| case | law | contact | gap at start (mm) | W transmitted after (mJ) | W after (mJ) | W max (mJ) "
            "| mu* after | mu* max | mu_start after | mu_pass after "
            "| band energy of the wrap / pair's closing work (mJ) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for b in doc["contacts"]:
            for name, p in b["contacts"].items():
                g = p.get("gap_mm_start")
                gap = f"{g:.2f}" if g is not None else f"{doc['rigid_gap_mm_start']:.2f}"
                w_t = p.get("W_transmitted_after_mJ", p["W_mag_after_mJ"])
                wrap = (
                    f"{p['wrap_band_energy_mJ']:.3f} / {p['pair_closing_work_mJ']:.3f}"
                    if "wrap_band_energy_mJ" in p
                    else "-"
                )
                lines.append(
                    f"| {b['case']} | {b['law']} | {name} | {gap} | {w_t:.3f} | {p['W_mag_after_mJ']:.3f} | "
                    f"{p['W_mag_max_mJ']:.3f} | {p['mu_star_after']:.3f} | {p['mu_star_max']:.3f} | "
                    f"{p['mu_start_after']:.3f} | {p['mu_pass_after']:.3f} | {wrap} |"
                )
    return "\n".join(lines) + "\n"


def load_contact(path: Path, point: str | None) -> tuple[dict[str, Any], Closure | None, str]:
    """From ``experiments.pivot_contact``'s JSON: the point's constants (``overrides``,
    ``mass_scale``) and its measured closure; a point the file lacks is one error line."""
    from donuts_core.errors import DonutsError

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DonutsError(f"--contact {path}: cannot read it ({exc})") from None
    points = doc.get("points", {})
    name = point or next(iter(points), None)
    if name not in points or name not in doc.get("closures", {}):
        raise DonutsError(f"--contact {path}: no point {name!r}; it has {', '.join(points) or 'none'}")
    c = doc["closures"][name]
    closure = Closure(tuple(c["orbit_deg"]), tuple(c["closure_mm"]), f"{path.name}, point {name}")
    return points[name], closure, str(name)


def main(argv: list[str] | None = None) -> int:
    parser = base_parser(
        "energy budget of the rotation-translation's roll and of the spin", "roll_energy", runner=False, seed=None
    )
    add_profile_argument(parser)
    parser.set_defaults(profile="bench")
    parser.add_argument(
        "--contact",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="experiments.pivot_contact's results: budget the roll with the gap measured there (default: none, "
        "only the rigid and the wrapped contact)",
    )
    parser.add_argument(
        "--point",
        default=None,
        metavar="NAME",
        help="the --contact file's point (its constants and closure; default: the file's first point)",
    )
    args = parser.parse_args(argv)
    profile = check_profile(args.profile)
    closure: Closure | None = None
    point: str | None = None
    constants: dict[str, Any] = {}
    if args.contact is not None:
        constants, closure, point = load_contact(args.contact, args.point)
        from donuts_mj.primitives.trial import trial_profile

        spec = {"profile": args.profile, "overrides": constants.get("overrides", {})}
        profile, _ = trial_profile(spec | {"mass_scale": constants.get("mass_scale", 1.0)}, None)
    points = 31 if args.quick else 301
    feet, mass = module_feet_and_mass(profile)  # one compiled module serves every budget
    own = profile.sep_params().law
    laws = [own] + [x for x in ("table", "dipole") if x != own]
    budgets = [budget(profile, law, case, points, feet, mass) for case in cases(profile.sep_params()) for law in laws]
    by_case = {(b["case"], b["law"]): b for b in budgets}
    contacts = [
        contact_budget(profile, law, case, points, feet, mass, by_case[(case.name, law)]["paths"]["roll"], closure)
        for case in cases(profile.sep_params())
        for law in laws
    ]
    radius = profile.geometry.radius_m
    doc = {
        "profile": args.profile,
        "point": point,
        "point_constants": constants,
        "points": points,
        "mu_table": profile.friction.table,
        "mu_module": profile.friction.module,
        "rigid_gap_mm_start": 1e3 * rigid_gap_m(roll_path(radius), 0.0, radius),
        "closure_source": closure.source if closure else None,
        "closure": dataclasses.asdict(closure) if closure else None,
        "budgets": budgets,
        "contacts": contacts,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "roll_energy.json", doc)
    text = report(doc)
    (out / "roll_energy.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))

"""The energy budget of the rotation-translation: can the magnets pay for the roll the bench saw?

    python -m experiments.roll_energy [--profile bench] [--out DIR] [--quick]

The mover starts bonded to the pivot (pivot at the origin, orientation 0; mover at 2R on +x,
orientation 0: pivot SEP 0 faces mover SEP 6, docs/primitives.md) with the SEP levels of the
paper's rotation-translation (3.2; places read as ``roll``: mover places 1..4 = SEPs 7, 6, 5, 4,
pivot places 11, 0, 1, 2). Two rigid-body paths, each at fixed SEP levels:

* the **roll** the bench found (48/50): the mover rolls on the pivot's rim, its centre orbiting
  alpha = 0..30 deg at 2R while it turns 2 alpha, so that mover SEP 5 lands on pivot SEP 1;
* the **spin** the model shows instead: the mover turns beta = 0..30 deg in place, so that mover
  SEP 5 lands on pivot SEP 0.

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
in time, they do not add to it). The levels change while the old bond flips; the upper bound
``W_mag_max`` integrates, at every point of the path, the largest generalised force over the levels
the flip passes through (the charge response of docs/sep_model.md 3), whatever their timing.

Three table frictions per path and law (step 3 levels): **mu*** = W_mag / (friction work per unit
mu), the largest at which the magnets could pay for the path at all; **mu_start**, the largest at
which the magnets' generalised force at the start of the path exceeds the table's (below it the
mover can begin the path from rest); **mu_pass**, the largest at which it does so all along the path
(a quasi-static passage).

Writes OUT/roll_energy.json and OUT/roll_energy.md: per law (the profile's and the other one) and
level set, W_mag of the roll and of the spin, the friction work per unit mu, mu*, mu_start and
mu_pass, and the generalised forces along the path. ``--quick``: 31 points per path
instead of 301.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, GRAVITY_M_PER_S2, N_CONNECTORS
from experiments.common import add_profile_argument, base_parser, check_profile, run_main, write_json

#: Mover SEP 6's level after each of the five charges that flip it from N to S (the first-order
#: charge response, gain 0.602 per charge, docs/sep_model.md 3): what the flip passes through.
FLIP_LEVELS = (1.0, -0.204, -0.683, -0.874, -0.950, -0.980)
#: SEP levels of the rotation-translation's states (paper 3.2) in the roll reading, as
#: {(module, SEP): level}; module 0 = mover, 1 = pivot. Unnamed SEPs are off ("X": left alone, off).
LEVELS_STEP2 = {(0, 6): 1.0, (0, 5): 1.0, (1, 0): -1.0, (1, 1): -1.0}  # [X-N-N-X; X-S-S-X]
LEVELS_STEP3 = {**LEVELS_STEP2, (0, 6): FLIP_LEVELS[-1]}  # [X-S-N-X; X-S-S-X], after its 5 charges

Pose = tuple[np.ndarray, float]  # mover centre (m, (2,)) and orientation (rad)


@dataclass(frozen=True)
class Path2D:
    """A rigid path of the mover: ``pose(s)`` for s in [0, 1], and the contact slip per unit s (m)."""

    name: str
    pose: Callable[[float], Pose]
    slip_m: float  # contact sliding length over the whole path (0 for a roll)


def roll_path(radius_m: float) -> Path2D:
    """Rolling on the pivot's rim: centre 2R at orbit alpha, orientation 2 alpha, alpha 0..30 deg."""

    def pose(s: float) -> Pose:
        a = s * CONNECTOR_PITCH_RAD
        return np.array([2 * radius_m * math.cos(a), 2 * radius_m * math.sin(a)]), 2 * a

    return Path2D("roll", pose, 0.0)


def spin_path(radius_m: float) -> Path2D:
    """Turning in place by one pitch (mover SEP 5 onto pivot SEP 0), sliding R x 30 deg of rim."""

    def pose(s: float) -> Pose:
        return np.array([2 * radius_m, 0.0]), s * CONNECTOR_PITCH_RAD

    return Path2D("spin", pose, radius_m * CONNECTOR_PITCH_RAD)


def ring_seps(centre: np.ndarray, theta: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Face centres (12, 2) m and outward normals (12, 2) of an undeformed ring; SEP k at theta + k pitch."""
    ang = theta + CONNECTOR_PITCH_RAD * np.arange(N_CONNECTORS)
    normal = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return centre + radius_m * normal, normal


def level_vector(levels: dict[tuple[int, int], float]) -> np.ndarray:
    out = np.zeros(2 * N_CONNECTORS)
    for (module, sep), value in levels.items():
        out[module * N_CONNECTORS + sep] = value
    return out


def mover_wrench(pose: Pose, levels: np.ndarray, params: Any, radius_m: float) -> tuple[np.ndarray, float]:
    """Net magnet force (N, (2,)) on the mover and torque (N m) about its centre, pivot at the origin."""
    from donuts_mj.magnets.law import sep_forces

    centre, theta = pose
    pm, nm = ring_seps(centre, theta, radius_m)
    pp, npv = ring_seps(np.zeros(2), 0.0, radius_m)
    pos, normal = np.vstack([pm, pp]), np.vstack([nm, npv])
    owner = np.repeat([0, 1], N_CONNECTORS)
    force, torque = sep_forces(pos, normal, levels, owner, params)
    f = force[:N_CONNECTORS]
    arm = pm - centre
    tau = float(np.sum(arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0]) + np.sum(torque[:N_CONNECTORS]))
    return f.sum(axis=0), tau


def generalised_forces(
    path: Path2D, level_sets: Sequence[np.ndarray], params: Any, radius_m: float, points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, Q, press): the magnets' generalised force dW/ds (J) along the path for each level set
    (rows), at the midpoints of ``points - 1`` equal steps, and the pull of the mover onto the
    pivot (N, >= 0) for each level set."""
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
        for row, lv in enumerate(level_sets):
            f, tau = mover_wrench((cm, tm), lv, params, radius_m)
            q[row, k] = (float(f @ (c1 - c0)) + tau * (t1 - t0)) / ds
            press[row, k] = max(0.0, -float(f @ radial))
    return mid, q, press


def feet_path_m(path: Path2D, feet_local: np.ndarray, points: int) -> np.ndarray:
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


def budget(profile: Any, law: str, points: int) -> dict[str, Any]:
    """Both paths' energy budget under ``law`` ("table" or "dipole") on ``profile``'s other values."""
    params = dataclasses.replace(profile.sep_params(), law=law)
    radius = profile.geometry.radius_m
    feet, mass = module_feet_and_mass(profile)
    weight = mass * GRAVITY_M_PER_S2
    flip_sets = [level_vector({**LEVELS_STEP3, (0, 6): lv}) for lv in FLIP_LEVELS]
    sets = [level_vector(LEVELS_STEP2), level_vector(LEVELS_STEP3), *flip_sets]
    out: dict[str, Any] = {"law": law, "mass_kg": mass, "paths": {}}
    for path in (roll_path(radius), spin_path(radius)):
        s, q, press = generalised_forces(path, sets, params, radius, points)
        ds = 1.0 / (points - 1)
        w_step2, w_step3 = (float(np.sum(q[i]) * ds) for i in (0, 1))
        w_max = float(np.sum(q[2:].max(axis=0)) * ds)
        feet_steps = feet_path_m(path, feet, points)
        feet_m = float(feet_steps.sum())
        table_per_mu = weight / len(feet) * feet_m  # J per unit mu
        # the table's generalised friction force per unit mu, step by step (J per unit s)
        q_fric = weight / len(feet) * feet_steps / ds
        contact_per_mu = float(np.mean(press[1])) * path.slip_m  # J per unit module mu (spin only)
        out["paths"][path.name] = {
            "W_mag_step2_mJ": 1e3 * w_step2,
            "W_mag_step3_mJ": 1e3 * w_step3,
            "W_mag_max_mJ": 1e3 * w_max,
            "feet_path_mm": 1e3 * feet_m,
            "table_friction_mJ_per_mu": 1e3 * table_per_mu,
            "contact_friction_mJ_per_mu": 1e3 * contact_per_mu,
            "mean_press_N_step3": float(np.mean(press[1])),
            "mu_star_step3": max(0.0, w_step3) / table_per_mu,
            "mu_star_max": max(0.0, w_max) / table_per_mu,
            "mu_start_step3": max(0.0, float(q[1, 0])) / float(q_fric[0]),
            "mu_pass_step3": max(0.0, float(np.min(q[1] / q_fric))),
            "Q_step3_mJ": [round(1e3 * float(x), 5) for x in q[1]],
            "Q_table_friction_mJ_per_mu": [round(1e3 * float(x), 5) for x in q_fric],
            "s": [round(float(x), 5) for x in s],
        }
    return out


def report(doc: dict[str, Any]) -> str:
    mu_t, mu_m = doc["mu_table"], doc["mu_module"]
    lines = [
        f"# Energy budget of the rotation-translation (profile `{doc['profile']}`)",
        "",
        f"Table friction of the profile mu = {mu_t:g}, module friction {mu_m:g}; "
        "W_mag: the magnets' work along the path (step 2 levels: nothing flipped yet; step 3: the "
        "old bond flipped; max: the most favourable level of the flip at every point).",
        "",
        "| law | path | W_mag step 2 (mJ) | W_mag step 3 (mJ) | W_mag max (mJ) | table friction per mu (mJ) "
        "| friction at the profile's mu (mJ) | mu* step 3 | mu* max | mu_start step 3 | mu_pass step 3 |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in doc["budgets"]:
        for name, p in b["paths"].items():
            fr = mu_t * p["table_friction_mJ_per_mu"] + mu_m * p["contact_friction_mJ_per_mu"]
            lines.append(
                f"| {b['law']} | {name} | {p['W_mag_step2_mJ']:.3f} | {p['W_mag_step3_mJ']:.3f} | "
                f"{p['W_mag_max_mJ']:.3f} | {p['table_friction_mJ_per_mu']:.3f} | {fr:.3f} | "
                f"{p['mu_star_step3']:.3f} | {p['mu_star_max']:.3f} | {p['mu_start_step3']:.3f} | "
                f"{p['mu_pass_step3']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = base_parser(
        "energy budget of the rotation-translation's roll and of the spin", "roll_energy", runner=False, seed=None
    )
    add_profile_argument(parser)
    parser.set_defaults(profile="bench")
    args = parser.parse_args(argv)
    profile = check_profile(args.profile)
    points = 31 if args.quick else 301
    own = profile.sep_params().law
    laws = [own] + [x for x in ("table", "dipole") if x != own]
    doc = {
        "profile": args.profile,
        "points": points,
        "mu_table": profile.friction.table,
        "mu_module": profile.friction.module,
        "budgets": [budget(profile, law, points) for law in laws],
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

"""Small scenes that each measure one physical property of the module model.

The invariant tests (``tests/test_physics_invariants.py``) assert on them; ``experiments.
contact_stiffness --probes`` reports them for several contact time constants. One definition
of each scene serves both:

* :func:`slide`: one module pushed at its centre of mass across the table (Coulomb sliding
  friction, and how far MuJoCo's convex contact lifts the sliding feet);
* :func:`spin_down`: one module spun about its axis, its deceleration against Coulomb's
  mu m g r_foot / I_z;
* :func:`bonded_pair` / :func:`bonded_pair_at_rest`: pivot SEP 0 north against mover SEP 6
  south, the mover slightly off its lattice site: does the pair rest face to face on the table?
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from donuts_core.constants import GRAVITY_M_PER_S2, N_CONNECTORS
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.model.collective import CompiledCollective, Layout, build_collective
from donuts_mj.model.module import table_load
from donuts_mj.model.params import Profile
from donuts_mj.model.readback import (
    ContactProbe,
    TableMeter,
    face_penetration_m,
    foot_geoms,
    foot_lift_m,
    module_inertia_z,
)
from donuts_mj.sim import Simulation

SEAT_STEPS = 50  # steps a single module is left on the table before it is pushed or spun


def joint_dof(model: mujoco.MjModel, name: str) -> int:
    return int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])


def joint_qpos(model: mujoco.MjModel, name: str) -> int:
    return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])


def single_module(profile: Profile, theta_rad: float = 0.0) -> tuple[CompiledCollective, mujoco.MjData]:
    """One module at the origin, orientation ``theta_rad``, on the table."""
    col = build_collective(Layout.of([[0.0, 0.0]], [theta_rad]), profile)
    return col, col.make_data()


@dataclass(frozen=True)
class Slide:
    travel_m: float  # of the centre of mass along the push
    speed_m_per_s: float  # of the root along the push, at the end
    max_rise_m: float  # highest rise of a foot's bottom above where its contact starts (negative: pressed in)
    steps_off: int  # steps in which no foot touched the table (read after every step)
    normal_frac: tuple[float, float]  # lowest and highest table normal force over the weight, per step


def _meter(col: CompiledCollective, profile: Profile) -> TableMeter:
    return TableMeter(col.model, col.handles, table_load(profile).normal_scale)


def _seat(col: CompiledCollective, data: mujoco.MjData) -> np.ndarray:
    """Leave the module on the table for SEAT_STEPS; its bodies."""
    for _ in range(SEAT_STEPS):
        mujoco.mj_step(col.model, data)
    return np.nonzero(col.handles.body_module == 0)[0]


def slide(
    profile: Profile, direction_rad: float, push_N: float, t_s: float = 0.3, speed0_m_per_s: float = 0.0
) -> Slide:
    """A module pushed with ``push_N`` at its centre of mass (no torque) along ``direction_rad``
    for ``t_s`` after it is seated, starting at ``speed0_m_per_s`` along the push (a coast when
    ``push_N`` is 0). Every step is metered."""
    col, data = single_module(profile)
    m = col.model
    bodies = _seat(col, data)
    share = m.body_mass[bodies] / m.body_mass[bodies].sum()
    u = np.array([math.cos(direction_rad), math.sin(direction_rad)])
    vxy = [joint_dof(m, "m00_root_x"), joint_dof(m, "m00_root_y")]
    data.qvel[vxy] += speed0_m_per_s * u
    data.xfrc_applied[bodies, :2] = push_N * share[:, None] * u
    x0 = data.subtree_com[bodies[0], :2].copy()
    meter = _meter(col, profile)
    feet = foot_geoms(m, 0)
    rise, lo, hi = -np.inf, np.inf, -np.inf
    for _ in range(int(round(t_s / m.opt.timestep))):
        mujoco.mj_step(m, data)
        frac = float(meter.accumulate(data)[0] / meter.weight_N[0])
        lo, hi = min(lo, frac), max(hi, frac)
        rise = max(rise, foot_lift_m(m, data, feet))
    travel = float((data.subtree_com[bodies[0], :2] - x0) @ u)
    return Slide(travel, float(data.qvel[vxy] @ u), rise, int(meter.take().steps_off[0]), (lo, hi))


@dataclass(frozen=True)
class Spin:
    measured_rad_per_s2: float  # deceleration, a line fitted over the samples
    predicted_rad_per_s2: float  # Coulomb: mu (m g) r_foot / I_z, every foot sliding tangentially
    final_rad_per_s: float
    feet: int
    steps_off: int = 0  # steps in which no foot touched the table
    turn_rad: float = 0.0  # turned over the samples
    r_foot_m: float = 0.0  # mean distance of the feet from the centre of mass
    inertia_kgm2: float = 0.0  # I_z about the centre of mass


def spin_down(profile: Profile, omega0_rad_per_s: float = 20.0, steps: int = 60) -> Spin:
    """A seated module given ``omega0`` about its axis, its spin sampled over ``steps`` steps
    (20 rad/s and 60 steps: about half of its sliding time at mu 0.3)."""
    col, data = single_module(profile)
    m = col.model
    _seat(col, data)
    dof = joint_dof(m, "m00_root_yaw")
    data.qvel[dof] = omega0_rad_per_s
    inertia, mass = module_inertia_z(m, data, col.handles, 0)
    feet = foot_geoms(m, 0)
    centre = data.subtree_com[1, :2]
    r_foot = float(np.mean(np.linalg.norm(data.geom_xpos[feet, :2] - centre, axis=1)))
    predicted = profile.friction.table * mass * GRAVITY_M_PER_S2 * r_foot / inertia
    meter = _meter(col, profile)
    q0 = float(data.qpos[joint_qpos(m, "m00_root_yaw")])
    t, w = [], []
    for _ in range(steps):
        mujoco.mj_step(m, data)
        meter.accumulate(data)
        t.append(data.time)
        w.append(data.qvel[dof])
    turn = float(data.qpos[joint_qpos(m, "m00_root_yaw")]) - q0
    off = int(meter.take().steps_off[0])
    return Spin(float(-np.polyfit(t, w, 1)[0]), float(predicted), float(w[-1]), len(feet), off, turn, r_foot, inertia)


def ring_limit_wrench(
    feet_xy: np.ndarray, loads_N: np.ndarray, mu: float, twist: tuple[float, float, float]
) -> np.ndarray:
    """The friction wrench (Fx, Fy, Mz about the origin) of point feet at ``feet_xy`` (m) carrying
    ``loads_N`` when the body slips with the planar twist (vx, vy, omega): each foot's Coulomb force
    mu N opposes its own slip velocity (Goyal, Ruina and Papadopoulos 1991, the limit surface of a
    rigid body on point supports). Scaled by s in (0, 1), the wrench lies inside the limit surface."""
    vx, vy, om = twist
    v = np.stack([vx - om * feet_xy[:, 1], vy + om * feet_xy[:, 0]], axis=1)
    u = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-15)
    f = -mu * loads_N[:, None] * u
    torque = np.sum(feet_xy[:, 0] * f[:, 1] - feet_xy[:, 1] * f[:, 0])
    return np.array([f[:, 0].sum(), f[:, 1].sum(), torque])


def rigid_body_forces(mass_kg: np.ndarray, r_m: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Forces (n, 2) on bodies of ``mass_kg`` at ``r_m`` from the centre of mass that add up to
    ``wrench`` (Fx, Fy, Mz) and accelerate a rigid body uniformly: f_i = m_i (a + alpha z x r_i)."""
    a = wrench[:2] / mass_kg.sum()
    alpha = wrench[2] / float(np.sum(mass_kg * np.sum(r_m * r_m, axis=1)))
    perp = np.stack([-r_m[:, 1], r_m[:, 0]], axis=1)
    return mass_kg[:, None] * (a[None, :] + alpha * perp)


@dataclass(frozen=True)
class Hold:
    shift_m: float  # largest slip of a foot over the table
    turn_rad: float  # mean turn of the feet about the start's centre of mass
    wrench: tuple[float, float, float]  # applied (Fx, Fy, Mz about the centre of mass)


def push_and_twist(profile: Profile, twist: tuple[float, float, float], scale: float, t_s: float = 0.3) -> Hold:
    """A seated module loaded with ``scale`` times the limit wrench of ``twist`` (the wrench friction
    opposes that slip with, sign flipped): below 1 a uniformly loaded ring holds still, above it
    slides. The wrench is spread over the bodies as a rigid body's acceleration would need it
    (:func:`rigid_body_forces`), so it loads the table, not the ring's flexible zones."""
    col, data = single_module(profile)
    m = col.model
    bodies = _seat(col, data)
    tl = table_load(profile)
    feet = foot_geoms(m, 0)
    com = data.subtree_com[bodies[0], :2].copy()
    xy = data.geom_xpos[feet, :2] - com
    wrench = -scale * ring_limit_wrench(xy, np.full(len(feet), tl.foot_weight_N), profile.friction.table, twist)
    data.xfrc_applied[bodies, :2] = rigid_body_forces(m.body_mass[bodies], data.xipos[bodies, :2] - com, wrench)
    for _ in range(int(round(t_s / m.opt.timestep))):
        mujoco.mj_step(m, data)
    moved = data.geom_xpos[feet, :2] - com - xy
    # the feet's own slip over the table (the ring between them may bend elastically)
    cross = xy[:, 0] * moved[:, 1] - xy[:, 1] * moved[:, 0]
    turn = float(np.mean(cross / np.sum(xy * xy, axis=1)))
    return Hold(
        float(np.linalg.norm(moved, axis=1).max()), turn, (float(wrench[0]), float(wrench[1]), float(wrench[2]))
    )


def foot_loads(profile: Profile, push_N: float = 0.0, torque_Nm: float = 0.0, steps: int = 100) -> np.ndarray:
    """Each foot's table load (N, the physical load) after ``steps`` steps under a push along x at
    the centre of mass and a torque on the root, averaged over the last half of the steps."""
    col, data = single_module(profile)
    m = col.model
    bodies = _seat(col, data)
    share = m.body_mass[bodies] / m.body_mass[bodies].sum()
    data.xfrc_applied[bodies, 0] = push_N * share
    data.xfrc_applied[bodies[0], 5] = torque_Nm
    meter, feet = _meter(col, profile), foot_geoms(m, 0)
    total = np.zeros(len(feet))
    for k in range(steps):
        mujoco.mj_step(m, data)
        if k >= steps // 2:
            total += meter.geom_normals_N(data)[feet]
    return total / (steps - steps // 2)


def bonded_pair(profile: Profile, polar_deg: float, turn_deg: float) -> tuple[CompiledCollective, Simulation]:
    """Pivot at the origin, mover at 2R (polar angle ``polar_deg``, turned ``turn_deg``): pivot
    SEP 0 north against mover SEP 6 south, the mover slightly off its lattice site (as the
    manufacturing spread places it)."""
    a = math.radians(polar_deg)
    col = build_collective(
        Layout.of([[0.0, 0.0], [2.0 * math.cos(a), 2.0 * math.sin(a)]], [0.0, math.radians(turn_deg)]), profile
    )
    levels = np.zeros((2, N_CONNECTORS))
    levels[0, 0], levels[1, 6] = 1.0, -1.0
    sim = Simulation(col.model, col.make_data(), profile, SEPBank(2, profile.sep_params(), levels), col.handles)
    return col, sim


@dataclass(frozen=True)
class PairRest:
    min_table_frac: float  # lowest table normal force over weight of either module
    max_foot_lift_m: float
    max_face_penetration_m: float  # of the bonded faces into each other (> 0: overlap)
    max_yaw_rad_per_s: float
    final_face_penetration_m: float


def bonded_pair_at_rest(
    profile: Profile,
    polar_deg: float,
    turn_deg: float,
    settle_s: float = 0.2,
    rest_s: float = 2.0,
    sample_steps: int = 10,
) -> PairRest:
    """:func:`bonded_pair` left alone: after ``settle_s``, the worst of every sample over ``rest_s``."""
    col, sim = bonded_pair(profile, polar_deg, turn_deg)
    m, d = col.model, sim.data
    probe = ContactProbe(m, col.handles, normal_scale=table_load(profile).normal_scale)
    yaw = [joint_dof(m, f"m{i:02d}_root_yaw") for i in range(2)]
    faces = ((0, 0), (1, 6))
    sim.run_until(settle_s)
    table, lift, pen, spin = np.inf, -np.inf, -np.inf, 0.0
    for _ in range(int(round(rest_s / (sample_steps * m.opt.timestep)))):
        sim.step(sample_steps)
        r = probe.read(d, pair=(0, 1))
        table = min(table, float(r.table_normal_frac.min()))
        lift = max(lift, float(r.foot_lift_m.max()))
        pen = max(pen, face_penetration_m(d, col.handles, *faces))
        spin = max(spin, float(np.abs(d.qvel[yaw]).max()))
    return PairRest(table, lift, pen, spin, face_penetration_m(d, col.handles, *faces))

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
from donuts_mj.model.params import Profile
from donuts_mj.model.readback import ContactProbe, face_penetration_m, module_inertia_z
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
    max_rise_m: float  # highest rise of the root off its seated height


def slide(profile: Profile, direction_rad: float, push_N: float, t_s: float = 0.3) -> Slide:
    """A module pushed with ``push_N`` at its centre of mass (no torque) along ``direction_rad``
    for ``t_s`` after it is seated."""
    col, data = single_module(profile)
    m = col.model
    bodies = np.nonzero(col.handles.body_module == 0)[0]
    share = m.body_mass[bodies] / m.body_mass[bodies].sum()
    u = np.array([math.cos(direction_rad), math.sin(direction_rad)])
    qz = joint_qpos(m, "m00_root_z")
    vxy = [joint_dof(m, "m00_root_x"), joint_dof(m, "m00_root_y")]
    for _ in range(SEAT_STEPS):
        mujoco.mj_step(m, data)
    data.xfrc_applied[bodies, :2] = push_N * share[:, None] * u
    x0 = data.subtree_com[bodies[0], :2].copy()
    rise = 0.0
    for _ in range(int(round(t_s / m.opt.timestep))):
        mujoco.mj_step(m, data)
        rise = max(rise, float(data.qpos[qz]))
    travel = float((data.subtree_com[bodies[0], :2] - x0) @ u)
    return Slide(travel, float(data.qvel[vxy] @ u), rise)


@dataclass(frozen=True)
class Spin:
    measured_rad_per_s2: float  # deceleration, a line fitted over the samples
    predicted_rad_per_s2: float  # Coulomb: mu (m g) r_foot / I_z, every foot sliding tangentially
    final_rad_per_s: float
    feet: int


def spin_down(profile: Profile, omega0_rad_per_s: float = 20.0, steps: int = 60) -> Spin:
    """A seated module given ``omega0`` about its axis, its spin sampled over ``steps`` steps
    (20 rad/s and 60 steps: about half of its sliding time at mu 0.3)."""
    col, data = single_module(profile)
    m = col.model
    for _ in range(SEAT_STEPS):
        mujoco.mj_step(m, data)
    dof = joint_dof(m, "m00_root_yaw")
    data.qvel[dof] = omega0_rad_per_s
    inertia, mass = module_inertia_z(m, data, col.handles, 0)
    names = (f"m00_foot_{p:02d}" for p in range(N_CONNECTORS))
    feet = [g for g in (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names) if g >= 0]
    centre = data.subtree_com[1, :2]
    r_foot = float(np.mean(np.linalg.norm(data.geom_xpos[feet, :2] - centre, axis=1)))
    predicted = profile.friction.table * mass * GRAVITY_M_PER_S2 * r_foot / inertia
    t, w = [], []
    for _ in range(steps):
        mujoco.mj_step(m, data)
        t.append(data.time)
        w.append(data.qvel[dof])
    return Spin(float(-np.polyfit(t, w, 1)[0]), float(predicted), float(w[-1]), len(feet))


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
    probe = ContactProbe(m, col.handles)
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

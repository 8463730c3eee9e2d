"""The structural candidate "free modules" (issue 29 section 2; docs/bench_inference.md): a module
free to pitch and roll (``numerics.module_dofs = "free"``) on the shared table.

A planar module cannot tip, so each test here fails on it (no pitch or roll joint to read or set),
and each checks what makes the candidate physical: the weight carried by the table, gravity
righting a tilted module through its feet, and a bonded pair standing under its SEP forces.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from donuts_core.constants import GRAVITY_M_PER_S2
from donuts_mj.model import probes
from donuts_mj.model.module import table_load
from donuts_mj.model.params import Profile, ProfileError, load_profile
from donuts_mj.model.readback import TableMeter

NOMINAL = load_profile("nominal")
FREE = NOMINAL.with_overrides({"numerics.table_contact": "shared", "numerics.module_dofs": "free"})


def _tilt_deg(model: mujoco.MjModel, data: mujoco.MjData, module: int = 0) -> float:
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"m{module:02d}_donut")
    return math.degrees(math.acos(min(1.0, float(data.xmat[root, 8]))))


def test_free_modules_need_the_shared_table() -> None:
    with pytest.raises(ProfileError, match="numerics.module_dofs.*shared"):
        NOMINAL.with_overrides({"numerics.module_dofs": "free"})
    with pytest.raises(ProfileError, match="numerics.module_dofs"):
        NOMINAL.with_overrides({"numerics.table_contact": "shared", "numerics.module_dofs": "tilted"})


def test_free_module_has_pitch_and_roll_after_its_yaw() -> None:
    planar = NOMINAL.with_overrides({"numerics.table_contact": "shared"})
    col_p, _ = probes.single_module(planar)
    col_f, _ = probes.single_module(FREE)
    assert col_f.model.nv == col_p.model.nv + 2
    names = [col_f.model.joint(j).name for j in range(3, 6)]
    assert names == ["m00_root_yaw", "m00_root_pitch", "m00_root_roll"]


def _settle(profile: Profile, qpos: dict[str, float], t_s: float) -> tuple[float, float, float]:
    """One module from ``qpos`` (joint name -> value), left alone for ``t_s``: (largest tilt, final
    tilt, the table's mean normal force over the weight), the table read after every step."""
    col, data = probes.single_module(profile)
    m = col.model
    for name, value in qpos.items():
        data.qpos[probes.joint_qpos(m, name)] = value
    mujoco.mj_forward(m, data)
    meter = TableMeter(m, col.handles, normal_scale=table_load(profile).normal_scale)
    weight = profile.mass.total_kg * GRAVITY_M_PER_S2
    worst, normals = 0.0, []
    for _ in range(int(round(t_s / m.opt.timestep))):
        mujoco.mj_step(m, data)
        normals.append(float(meter.accumulate(data)[0]))
        worst = max(worst, _tilt_deg(m, data))
    meter.take()
    return worst, _tilt_deg(m, data), float(np.mean(normals)) / weight


def test_free_module_rests_upright_on_its_weight() -> None:
    worst, final, normal = _settle(FREE, {}, 0.5)
    assert worst < 0.01 and final < 0.01
    assert normal == pytest.approx(1.0, abs=0.02)


def test_tilted_free_module_rights_itself() -> None:
    """Tipped by 3 deg about y and 2 deg about x and let go: gravity rights it through the feet (the
    root joints have no spring), and it stays on the table."""
    worst, final, normal = _settle(FREE, {"m00_root_pitch": math.radians(3.0), "m00_root_roll": math.radians(2.0)}, 1.0)
    assert worst >= 3.0
    assert final < 0.05
    assert normal == pytest.approx(1.0, abs=0.05)


def test_bonded_free_pair_stands_under_its_sep_forces() -> None:
    """Pivot SEP 0 north against mover SEP 6 south, the pair free to tip: the bond's pull and the
    faces' push act in the same plane, so neither module tips (the SEP forces' x/y torques about
    each segment's centre of mass are applied: the simulation is not planar)."""
    col, sim = probes.bonded_pair(FREE, 2.0, 3.0)
    assert not sim._planar
    worst = 0.0
    for _ in range(100):
        sim.step(10)
        worst = max(worst, _tilt_deg(col.model, sim.data, 0), _tilt_deg(col.model, sim.data, 1))
    assert worst < 0.5
    centres = sim.module_state().centres_m
    assert float(np.linalg.norm(centres[1] - centres[0])) == pytest.approx(2.0 * FREE.geometry.radius_m, rel=0.02)

"""The table contact (docs/physics_model.md, "Table contact"): modules that stay on the table, a
load split set by statics, and isotropic Coulomb friction with its torsional part.

Every probe reads the table after every step (``donuts_mj.model.readback.TableMeter``), not
every tenth. The shared-z model these tests replace fails the first group (a module pushed at
1.05 mu m g was off the table in 121 of 300 steps), so each test can fail.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from donuts_core.constants import GRAVITY_M_PER_S2
from donuts_mj.model import probes
from donuts_mj.model.module import table_load
from donuts_mj.model.params import load_profile

NOMINAL = load_profile("nominal")
MU = NOMINAL.friction.table
WEIGHT = NOMINAL.mass.total_kg * GRAVITY_M_PER_S2
T_S = 0.3


def _slide_prediction(k: float, t_s: float = T_S) -> float:
    """Coulomb: a push of k mu m g (k > 1) from rest slides 0.5 (k - 1) mu g t^2."""
    return 0.5 * (k - 1.0) * MU * GRAVITY_M_PER_S2 * t_s * t_s


@pytest.mark.parametrize("k", [1.05, 1.5])
@pytest.mark.parametrize("direction_deg", [0.0, 37.0])
def test_no_step_off_the_table_while_sliding(k: float, direction_deg: float) -> None:
    r = probes.slide(NOMINAL, math.radians(direction_deg), k * MU * WEIGHT)
    assert r.steps_off == 0
    lo, hi = r.normal_frac
    assert 0.99 < lo <= hi < 1.01, r.normal_frac  # steady: every step within 1 % of the weight


def test_no_step_off_the_table_while_spinning() -> None:
    r = probes.spin_down(NOMINAL, 20.0, 200)
    assert r.final_rad_per_s == pytest.approx(0.0, abs=0.05)  # it spun down inside the window
    assert r.steps_off == 0


def test_fast_slide_travels_as_coulomb() -> None:
    r = probes.slide(NOMINAL, 0.3, 1.5 * MU * WEIGHT)
    assert r.travel_m == pytest.approx(_slide_prediction(1.5), rel=0.02)


def test_slow_slide_of_a_uniform_ring_travels_as_coulomb() -> None:
    # Without its battery the module's mass lies along the ring, so the push reaches each foot
    # directly. (With the battery, 18 % of the mass is pushed at the centre and reaches the
    # table through seg_00 and the bending ring: at 1.05 mu m g it slides 15 % further in 0.3 s,
    # a property of the ring, documented in docs/physics_model.md.)
    prof = NOMINAL.with_overrides({"mass.with_battery": False})
    weight = prof.mass.total_kg * GRAVITY_M_PER_S2
    r = probes.slide(prof, 0.0, 1.05 * MU * weight)
    assert r.travel_m == pytest.approx(_slide_prediction(1.05), rel=0.02)


@pytest.mark.parametrize("v0", [0.2, 0.3])
def test_coast_stops_where_coulomb_says(v0: float) -> None:
    r = probes.slide(NOMINAL, 0.0, 0.0, t_s=0.25, speed0_m_per_s=v0)
    assert r.speed_m_per_s == pytest.approx(0.0, abs=1e-3)
    assert r.steps_off == 0
    assert r.travel_m == pytest.approx(v0 * v0 / (2.0 * MU * GRAVITY_M_PER_S2), rel=0.02)


def test_spin_down_turns_as_coulomb() -> None:
    r = probes.spin_down(NOMINAL, 20.0, 200)
    # every foot slides tangentially at r_foot: the table's torque is mu (m g) r_foot
    assert r.turn_rad == pytest.approx(20.0**2 / (2.0 * r.predicted_rad_per_s2), rel=0.02)


@pytest.mark.parametrize("twist", [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 40.0), (0.3, 0.5, -20.0)])
def test_ring_holds_inside_its_limit_surface_and_slides_outside(twist: tuple[float, float, float]) -> None:
    """Push and twist at 0.8 of the limit wrench of a uniformly loaded ring of feet: the feet stay
    put; at 1.05 they slide. (Between 0.9 and 1 the bending ring lets some feet reach their own
    limit first: a partial slip of up to 0.11-0.47 mm in 0.3 s, docs/physics_model.md.)"""
    held = probes.push_and_twist(NOMINAL, twist, 0.8)
    slid = probes.push_and_twist(NOMINAL, twist, 1.05)
    assert held.shift_m < 0.1e-3 and abs(held.turn_rad) < math.radians(0.05), held
    assert slid.shift_m > 1e-3 or abs(slid.turn_rad) > math.radians(5.0), slid


def test_limit_wrench_of_a_ring() -> None:
    """The law the hold test loads against: a pure slide gives mu N, a pure spin mu N r."""
    angles = np.arange(12) * math.pi / 6
    feet = 0.02 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    loads = np.full(12, 0.1)
    np.testing.assert_allclose(
        probes.ring_limit_wrench(feet, loads, 0.3, (1.0, 0.0, 0.0)), [-0.36, 0.0, 0.0], atol=1e-12
    )
    np.testing.assert_allclose(
        probes.ring_limit_wrench(feet, loads, 0.3, (0.0, 0.0, 2.0)), [0, 0, -0.36 * 0.02], atol=1e-12
    )


@pytest.mark.parametrize("push_frac, torque_frac", [(0.0, 0.0), (0.6, 0.0), (0.4, 0.4)])
def test_load_split_is_uniform_along_the_band(push_frac: float, torque_frac: float) -> None:
    """Statics: the centre of mass is at the centre, so every foot carries weight / feet, at rest
    and under a push and twist inside the limit (within 5 %)."""
    r_foot = NOMINAL.geometry.radius_m - NOMINAL.geometry.foot_radius_m
    loads = probes.foot_loads(NOMINAL, push_frac * MU * WEIGHT, torque_frac * MU * WEIGHT * r_foot)
    share = WEIGHT / NOMINAL.geometry.feet
    np.testing.assert_allclose(loads / share, 1.0, atol=0.05)
    assert loads.sum() == pytest.approx(WEIGHT, rel=0.01)


def test_exported_model_is_coulomb_in_plain_mujoco(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`donuts model` writes the loaded feet: pushed with xfrc_applied in plain MuJoCo, a module
    slides as Coulomb says and never leaves the table."""
    import mujoco

    from donuts_mj.model.collective import Layout, build_collective, save_xml

    path = save_xml(build_collective(Layout.of([[0.0, 0.0]]), NOMINAL, sep_backend="python"), tmp_path / "one.xml")
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    for _ in range(probes.SEAT_STEPS):
        mujoco.mj_step(m, d)
    bodies = np.arange(1, m.nbody)
    share = m.body_mass[bodies] / m.body_mass[bodies].sum()
    d.xfrc_applied[bodies, 0] = 1.5 * MU * WEIGHT * share
    x0 = d.subtree_com[1, 0]
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    off = 0
    for _ in range(300):
        mujoco.mj_step(m, d)
        off += not any(floor in (int(c.geom[0]), int(c.geom[1])) for c in d.contact[: d.ncon])
    assert off == 0
    assert d.subtree_com[1, 0] - x0 == pytest.approx(_slide_prediction(1.5), rel=0.02)
    assert table_load(NOMINAL).contact_friction == pytest.approx(MU / NOMINAL.numerics.foot_load_factor)


def test_shared_table_contact_still_hops() -> None:
    """The previous model, kept for comparison (numerics.table_contact = "shared"): the test of
    the first group fails on it."""
    shared = NOMINAL.with_overrides({"numerics.table_contact": "shared", "geometry.feet": 12})
    assert probes.slide(shared, 0.0, 1.05 * MU * WEIGHT).steps_off > 0


def test_table_contact_study_quick(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``python -m experiments.table_contact --quick``: the shared table hops, the loaded feet do not."""
    import json
    import subprocess
    import sys

    out = tmp_path / "tc"
    subprocess.run([sys.executable, "-m", "experiments.table_contact", "--quick", "--out", str(out)], check=True)
    rows = json.loads((out / "table_contact.json").read_text())
    assert rows["shared z (previous)"]["off_1.05"] > 0
    chosen = rows["loaded feet, factor 100, 6 feet (chosen)"]
    assert chosen["off_1.05"] == chosen["off_1.5"] == chosen["off_spin"] == 0
    assert (out / "table_contact.md").is_file()


def test_a_lifted_foot_is_pulled_back_not_thrown() -> None:
    """A foot lifted 0.5 mm (a user's qpos, a snap) is still inside its contact's margin: it is
    pulled back at once, carrying its load again within a few steps, and the module stays put."""
    import mujoco

    col, data = probes.single_module(NOMINAL)
    m = col.model
    for _ in range(probes.SEAT_STEPS):
        mujoco.mj_step(m, data)
    foot = probes.joint_qpos(m, "m00_foot_z_00")
    data.qpos[foot] += 0.5e-3
    x0 = data.subtree_com[1, :2].copy()
    meter = probes.TableMeter(m, col.handles, table_load(NOMINAL).normal_scale)
    for _ in range(20):
        mujoco.mj_step(m, data)
        meter.accumulate(data)
    assert np.all(np.abs(data.qvel) < 1.0)
    assert meter.take().steps_off[0] == 0
    assert meter.normals_N(data)[0] == pytest.approx(WEIGHT, rel=0.01)
    assert np.linalg.norm(data.subtree_com[1, :2] - x0) < 1e-6

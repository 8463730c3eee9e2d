"""The fast magnet path (donuts_mj.magnets.law.SEPForceField, used by Simulation) equals the reference law."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_sep import random_collective

from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.field import SEPForceField
from donuts_mj.magnets.law import SEPParams, sep_forces
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import load_profile
from donuts_mj.sim import Simulation

P = SEPParams()
# Relative agreement with the reference: rounding of a few dozen terms in another order.
REL_TOL = 1e-12


def _close(ref, fast, scale):
    np.testing.assert_allclose(fast[0], ref[0], rtol=0, atol=REL_TOL * scale)
    np.testing.assert_allclose(fast[1], ref[1], rtol=0, atol=REL_TOL * scale * 0.023)


@pytest.mark.parametrize("seed", range(12))
def test_fast_path_equals_reference_on_random_configurations(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    pos, normal, level, owner = random_collective(rng, n, spread=float(rng.choice([0.03, 0.06, 0.1])))
    ref = sep_forces(pos, normal, level, owner, P)
    fast = SEPForceField(owner, P)(pos, normal, level)
    _close(ref, fast, max(1e-9, np.abs(ref[0]).max()))


@pytest.mark.parametrize("cap", [0.3, 1.0])
@pytest.mark.parametrize("seed", range(6))
def test_fast_path_equals_reference_with_soft_caps(seed, cap):
    params = SEPParams(cap_soft_fraction=cap)
    rng = np.random.default_rng(50 + seed)
    pos, normal, level, owner = random_collective(rng, int(rng.integers(2, 8)), spread=float(rng.choice([0.03, 0.06])))
    ref = sep_forces(pos, normal, level, owner, params)
    field = SEPForceField(owner, params)
    field._use_kernels = False  # the numpy fast path (the kernel is compared in test_sep_numba)
    fast = field(pos, normal, level)
    _close(ref, fast, max(1e-9, np.abs(ref[0]).max()))
    assert np.abs(ref[0] - sep_forces(pos, normal, level, owner, P)[0]).max() > 0  # the caps matter here


@pytest.mark.parametrize("seed", range(4))
def test_fast_path_follows_motion_and_level_changes(seed):
    """Along a random motion the neighbour list is rebuilt when needed: still equal every step."""
    rng = np.random.default_rng(100 + seed)
    pos, normal, level, owner = random_collective(rng, 5, spread=0.05)
    field = SEPForceField(owner, P)
    vel = rng.normal(0.0, 4e-4, pos.shape)  # m per step: the list must be rebuilt now and then
    for k in range(150):
        pos = pos + vel
        a = rng.normal(0.0, 0.01, len(pos))
        c, s = np.cos(a), np.sin(a)
        normal = np.stack([c * normal[:, 0] - s * normal[:, 1], s * normal[:, 0] + c * normal[:, 1]], axis=1)
        if k % 40 == 39:
            level = np.where(rng.random(len(level)) < 0.2, rng.choice([-1.0, 0.0, 1.0, 0.5], len(level)), level)
        ref = sep_forces(pos, normal, level, owner, P)
        _close(ref, field(pos, normal, level), max(1e-9, np.abs(ref[0]).max()))
    assert 1 < field.rebuilds < 150


def test_simulation_writes_the_reference_wrench():
    """After mj_step1 the wrench Simulation writes equals the reference law moved to each COM."""
    p = load_profile("nominal")
    col = build_collective(Layout.of([[0, 0], [2.0, 0], [1.0, 1.7320508]], [0.0, 0.3, -0.2]), p, sep_backend="python")
    rng = np.random.default_rng(5)
    levels = rng.choice([-1.0, 0.0, 1.0, 0.4], (3, 12))
    sim = Simulation(col.model, col.make_data(), p, SEPBank(3, p.sep_params(), levels), handles=col.handles)
    sim.step(30)
    d = sim.data
    user = rng.normal(0.0, 1e-3, d.xfrc_applied.shape)
    mujoco.mj_step1(sim.model, d)
    magnets_before = d.xfrc_applied.copy()
    d.xfrc_applied[:] += user  # a user force must survive the magnets' updates
    sim._apply_sep_forces()
    site = sim.handles.sep_site.reshape(-1)
    body = sim.handles.sep_body.reshape(-1)
    pos = d.site_xpos[site][:, :2]
    normal = d.site_xmat[site][:, [0, 3]]
    force, torque = sep_forces(pos, normal, levels.reshape(-1), np.repeat(np.arange(3), 12), sim._sep_params)
    scale = np.abs(force).max()
    assert scale > 0.1 and np.abs(magnets_before).max() > 0.1
    np.testing.assert_allclose(sim.last_sep_force_N, force, rtol=0, atol=REL_TOL * scale)
    arm = d.site_xpos[site] - d.xipos[body]
    expected = np.zeros_like(user)
    expected[body, 0] = force[:, 0]
    expected[body, 1] = force[:, 1]
    expected[body, 5] = arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0] + torque
    np.testing.assert_allclose(d.xfrc_applied - user, expected, rtol=0, atol=REL_TOL * scale)
    # all magnets off (another bank): everything is taken back, the user's force stays
    sim.sep_bank = SEPBank(3, p.sep_params())
    sim._apply_sep_forces()
    np.testing.assert_allclose(d.xfrc_applied, user, rtol=0, atol=REL_TOL * scale)
    assert not sim.last_sep_force_N.any()

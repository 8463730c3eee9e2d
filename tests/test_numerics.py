"""Stepping with magnets, and the instability guard."""

from __future__ import annotations

import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import load_profile
from donuts_mj.model.readback import face_penetration_m
from donuts_mj.sim import PhysicsInstability, Simulation


def _pair(profile, levels=None, gap_R=0.05):
    col = build_collective(Layout.of([[0, 0], [2.0 + gap_R, 0]]), profile)
    bank = SEPBank(2, profile.sep_params(), initial_levels=levels)
    return Simulation(col.model, col.make_data(), profile, bank, handles=col.handles)


@pytest.mark.parametrize("on", [True, False])
def test_facing_magnets_hold_a_pair_against_a_pull(on):
    """A 0.1 N pull on module 1 for 0.3 s separates the pair unless the facing SEPs bond it."""
    p = load_profile("nominal")
    levels = np.zeros((2, 12))
    if on:
        levels[0, 0], levels[1, 6] = 1.0, -1.0  # facing pair, moments parallel: attract
    sim = _pair(p, levels, gap_R=0.0)
    root = sim.handles.root_body[1]
    sim.data.xfrc_applied[root, 0] = 0.1  # N, less than the 1.1 N bond, more than table friction 0.075 N
    sim.step(300)
    # the docking faces' gap (the ring itself stretches ~1.7 mm under the pull on its hub)
    gap_mm = -face_penetration_m(sim.data, sim.handles, (0, 0), (1, 6)) * 1e3
    if on:
        assert gap_mm < 0.1
        assert sim.last_sep_force_N[0, 0] > 0.5 and sim.last_sep_force_N[18, 0] < -0.5  # ~1 N, attracting
    else:
        assert gap_mm > 3.0


def test_instability_raises_with_time_and_module():
    p = load_profile("nominal")
    sim = _pair(p)
    sim.step(5)
    body = sim.handles.sep_body[1, 3]
    sim.data.xfrc_applied[body, 0] = 1e9  # an absurd kick on module 1
    with pytest.raises(PhysicsInstability) as info:
        sim.step(5)
    assert info.value.module == 1 and info.value.time_s > 0.0
    assert "module 1" in str(info.value) and isinstance(info.value, DonutsError)
    assert "numerics.timestep_s = 0.0005 (now 0.001 s; --set numerics.timestep_s=0.0005)" in str(info.value)


def test_nan_reset_is_caught():
    p = load_profile("nominal")
    sim = _pair(p)
    sim.step(3)
    sim.data.qvel[20] = np.nan
    with pytest.raises(PhysicsInstability, match="unstable at t = 0.003"):
        sim.step(1)


def test_module_state_accessors():
    sim = _pair(load_profile("nominal"))
    st = sim.module_state()
    assert st.centres_R.shape == (2, 2) and st.sep_positions_m.shape == (2, 12, 2)
    assert np.allclose(st.centres_R[1], [2.05, 0], atol=1e-4)
    assert st.touching == [(0, 0, 1, 6)]  # 1.15 mm apart: within the 0.1 R tolerance

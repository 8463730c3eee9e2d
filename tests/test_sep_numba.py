"""The compiled (numba) magnet kernels equal the numpy path, and the numpy fallback still works.

The kernels compile once per process (or load from numba's cache, see donuts_mj/_kernels.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from test_sep import random_collective

from donuts_mj.magnets import _kernels
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.field import SEPForceField
from donuts_mj.magnets.law import NORTH, OFF, SOUTH, SEPParams, sep_forces
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import load_profile
from donuts_mj.sim import Simulation

P = SEPParams()
# kernel vs numpy: the same formulas in the same order; only rounding of a few terms may differ
REL_TOL = 1e-13

needs_kernels = pytest.mark.skipif(not _kernels.enabled(), reason=f"numba kernels off: {_kernels.why_disabled()}")


def _numpy_field(owner) -> SEPForceField:
    field = SEPForceField(owner, P)
    field._use_kernels = False
    return field


def _assert_same(kern_result, numpy_result):
    rows_k, f_k, t_k, d_k = kern_result
    rows_n, f_n, t_n, d_n = numpy_result
    np.testing.assert_array_equal(rows_k, rows_n)
    np.testing.assert_array_equal(d_k, d_n)  # dipole points: the same two operations
    scale = max(1e-12, np.abs(f_n).max()) if f_n.size else 1.0
    np.testing.assert_allclose(f_k, f_n, rtol=0, atol=REL_TOL * scale)
    np.testing.assert_allclose(t_k, t_n, rtol=0, atol=REL_TOL * scale * 0.023)


@needs_kernels
@pytest.mark.parametrize("seed", range(16))
def test_kernel_equals_numpy_on_random_configurations_and_motions(seed):
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(2, 9))
    # spread 0.03 overlaps rings (clamped pairs), 0.1 puts many listed pairs beyond the cutoff
    pos, normal, level, owner = random_collective(rng, n, spread=float(rng.choice([0.03, 0.06, 0.1])))
    kern, ref = SEPForceField(owner, P), _numpy_field(owner)
    assert kern._use_kernels
    vel = rng.normal(0.0, 6e-4, pos.shape)
    for k in range(40):
        pos = np.ascontiguousarray(pos + vel)
        if k % 15 == 14:
            new = rng.choice([-1.0, 0.0, 1.0, 0.4], len(level))
            level = np.where(rng.random(len(level)) < 0.3, new, level)
        _assert_same(kern.evaluate(pos, normal, level), ref.evaluate(pos, normal, level))
        assert (kern.rebuilds, kern.version) == (ref.rebuilds, ref.version)
    # and both equal the reference law
    full = sep_forces(pos, normal, level, owner, P)
    scale = max(1e-9, np.abs(full[0]).max())
    np.testing.assert_allclose(kern(pos, normal, level)[0], full[0], rtol=0, atol=1e-12 * scale)


@needs_kernels
@pytest.mark.parametrize("seed", range(6))
def test_kernel_equals_numpy_and_reference_with_soft_caps(seed):
    params = SEPParams(cap_soft_fraction=0.5)
    rng = np.random.default_rng(2000 + seed)
    pos, normal, level, owner = random_collective(rng, int(rng.integers(2, 8)), spread=float(rng.choice([0.03, 0.06])))
    kern, ref = SEPForceField(owner, params), SEPForceField(owner, params)
    ref._use_kernels = False
    assert kern._use_kernels
    vel = rng.normal(0.0, 6e-4, pos.shape)
    for k in range(20):
        pos = np.ascontiguousarray(pos + vel)
        if k == 10:
            level = np.where(rng.random(len(level)) < 0.3, rng.choice([-1.0, 0.0, 1.0, 0.4], len(level)), level)
        _assert_same(kern.evaluate(pos, normal, level), ref.evaluate(pos, normal, level))
    full = sep_forces(pos, normal, level, owner, params)
    scale = max(1e-9, np.abs(full[0]).max())
    np.testing.assert_allclose(kern(pos, normal, level)[0], full[0], rtol=0, atol=1e-12 * scale)


def _sim(profile, seed):
    col = build_collective(
        Layout.of([[0, 0], [2.0, 0], [1.0, 1.7320508], [3.0, 1.7320508]], [0.0, 0.3, -0.2, 0.1]),
        profile,
        sep_backend="python",
    )
    levels = np.random.default_rng(seed).choice([-1.0, 0.0, 1.0, 0.4], (4, 12))
    return Simulation(
        col.model, col.make_data(), profile, SEPBank(4, profile.sep_params(), levels), handles=col.handles
    )


@needs_kernels
@pytest.mark.parametrize("planar", [True, False])
def test_simulation_kernels_write_the_numpy_wrench(planar):
    """Stepped side by side from one state, the compiled and the numpy paths write the same wrench."""
    p = load_profile("nominal")
    sim_k, sim_n = _sim(p, 3), _sim(p, 3)
    sim_n._kern = None
    sim_n._field._use_kernels = False
    assert sim_k._kern is not None and sim_k._field._use_kernels
    user = np.random.default_rng(7).normal(0.0, 1e-3, sim_k.data.xfrc_applied.shape)
    for sim in (sim_k, sim_n):
        sim._planar = planar  # False: also the x/y torques about a COM off the SEP plane
        sim.data.xfrc_applied[:] = user  # a user force must survive the magnets' updates
    for k in range(30):
        for sim in (sim_k, sim_n):
            sim.step(1)
        scale = np.abs(sim_n.last_sep_force_N).max()
        assert scale > 0.01
        tol = (REL_TOL if k == 0 else 1e-9) * scale  # later steps: rounding carried by the dynamics
        np.testing.assert_allclose(sim_k.last_sep_force_N, sim_n.last_sep_force_N, rtol=0, atol=tol)
        np.testing.assert_allclose(sim_k.data.xfrc_applied, sim_n.data.xfrc_applied, rtol=0, atol=tol)
        np.testing.assert_allclose(sim_k._applied, sim_n._applied, rtol=0, atol=tol)
        np.testing.assert_allclose(sim_k.data.qpos, sim_n.data.qpos, rtol=0, atol=1e-10)
    for sim in (sim_k, sim_n):  # taking the magnets' wrench back leaves the user's force
        sim._clear_sep_forces()
        np.testing.assert_allclose(sim.data.xfrc_applied, user, rtol=0, atol=1e-12)


@pytest.mark.parametrize("kernels", [True, False])
def test_switching_the_same_seps_off_and_on_again(kernels):
    """All magnets off, then the same ones on again (the field's list is kept): forces come back."""
    if kernels and not _kernels.enabled():
        pytest.skip(f"numba kernels off: {_kernels.why_disabled()}")
    p = load_profile("nominal")
    col = build_collective(Layout.of([[0, 0], [2.0, 0]]), p, sep_backend="python")
    levels = np.zeros((2, 12))
    levels[0, 0], levels[1, 6] = 1.0, -1.0
    bank = SEPBank(2, p.sep_params(), levels)
    sim = Simulation(col.model, col.make_data(), p, bank, handles=col.handles)
    if not kernels:
        sim._kern = None
        sim._field._use_kernels = False
    sim.step(10)
    on_force = sim.last_sep_force_N[0, 0]
    assert on_force > 0.5
    bank.schedule(sim.time, 0, 0, OFF)
    bank.schedule(sim.time, 1, 6, OFF)
    sim.step(100)
    # the wrench is updated as a difference to the last one written (a user's force survives), so
    # taking it back leaves rounding (1e-20 N was seen), not exact zeros
    assert not sim.last_sep_force_N.any() and np.abs(sim.data.xfrc_applied).max() < 1e-12 * on_force
    bank.schedule(sim.time, 0, 0, NORTH, count=5)
    bank.schedule(sim.time, 1, 6, SOUTH, count=5)
    sim.step(400)
    assert sim.last_sep_force_N[0, 0] > 0.5 and sim.last_sep_force_N[18, 0] < -0.5
    body = sim.handles.sep_body.reshape(-1)
    np.testing.assert_allclose(sim.data.xfrc_applied[body[0], :2], sim.last_sep_force_N[0], rtol=0, atol=1e-12)


@needs_kernels
def test_kernel_guard_decides_like_the_numpy_guard():
    k = _kernels.kernels()
    limit = np.array([2.0, 2.0, 200.0])
    fatal = np.array([1, 3], dtype=np.int64)
    warn = np.zeros(5, dtype=np.int32)
    seen = np.zeros(2, dtype=np.int32)
    qpos = np.zeros(4)
    assert k.state_ok(np.array([1.9, -2.0, 199.0]), limit, qpos, warn, fatal, seen)
    assert not k.state_ok(np.array([0.0, -2.1, 0.0]), limit, qpos, warn, fatal, seen)
    assert not k.state_ok(np.array([0.0, np.nan, 0.0]), limit, qpos, warn, fatal, seen)
    assert not k.state_ok(np.zeros(3), limit, np.array([0, 0, np.inf, 0]), warn, fatal, seen)
    warn[2] = 4  # not a fatal warning
    assert k.state_ok(np.zeros(3), limit, qpos, warn, fatal, seen) and not k.warned(warn, fatal, seen)
    warn[3] = 1
    assert not k.state_ok(np.zeros(3), limit, qpos, warn, fatal, seen) and k.warned(warn, fatal, seen)
    seen[1] = 1
    assert k.state_ok(np.zeros(3), limit, qpos, warn, fatal, seen)


_FALLBACK_SCRIPT = textwrap.dedent("""
    import numpy as np
    from donuts_mj.magnets import _kernels
    from donuts_mj.model.collective import Layout, build_collective
    from donuts_mj.model.params import load_profile
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.magnets.field import SEPForceField
    from donuts_mj.magnets.law import SEPParams, sep_forces
    from donuts_mj.sim import PhysicsInstability, Simulation
    assert not _kernels.enabled() and "DONUTS_NO_NUMBA" in _kernels.why_disabled()
    assert _kernels.warm_up() == 0.0
    rng = np.random.default_rng(4)
    pos = rng.uniform(-0.03, 0.03, (36, 2))
    a = rng.uniform(0, 2 * np.pi, 36)
    normal = np.stack([np.cos(a), np.sin(a)], axis=1)
    level = rng.choice([-1.0, 0.0, 1.0, 0.5], 36)
    owner = np.repeat(np.arange(3), 12)
    field = SEPForceField(owner, SEPParams())
    assert not field._use_kernels
    ref = sep_forces(pos, normal, level, owner, SEPParams())
    got = field(pos, normal, level)
    assert np.abs(got[0] - ref[0]).max() <= 1e-12 * np.abs(ref[0]).max()
    p = load_profile("nominal")
    col = build_collective(Layout.of([[0, 0], [2.05, 0]]), p, sep_backend="python")
    levels = np.zeros((2, 12)); levels[0, 0], levels[1, 6] = 1.0, -1.0
    sim = Simulation(col.model, col.make_data(), p, SEPBank(2, p.sep_params(), levels), handles=col.handles)
    assert sim._kern is None
    sim.step(50)
    assert sim.last_sep_force_N[0, 0] > 0.1
    # 1e6 N: the velocity guard catches it after one step, in module 1 (a 1e9 N kick makes MuJoCo
    # reset the whole state inside the coupled constraint solve, which names no module reliably)
    sim.data.xfrc_applied[sim.handles.sep_body[1, 3], 0] = 1e6
    try:
        sim.step(5)
    except PhysicsInstability as exc:
        assert exc.module == 1
    else:
        raise AssertionError("no PhysicsInstability")
    import sys
    assert "numba" not in sys.modules  # the fallback does not even import numba
    print("fallback ok")
""")


def test_numpy_fallback_with_DONUTS_NO_NUMBA():
    env = dict(os.environ, DONUTS_NO_NUMBA="1")
    out = subprocess.run([sys.executable, "-c", _FALLBACK_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "fallback ok" in out.stdout


def test_kernels_are_used_by_default_when_numba_is_installed():
    try:
        import numba  # noqa: F401
    except ImportError:
        pytest.skip("numba is not installed")
    if os.environ.get("DONUTS_NO_NUMBA", "").strip() not in ("", "0"):
        pytest.skip("DONUTS_NO_NUMBA is set in this run")
    assert _kernels.enabled() and _kernels.why_disabled() == ""
    field = SEPForceField(np.repeat(np.arange(2), 12), P)
    assert field._use_kernels

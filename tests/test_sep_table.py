"""The table law (SEPParams.law = "table") in the simulator: the reference sep_forces, the numba
kernel, the numpy fallback and the C plugin law "table" against each other, its strength scaling,
its continuity along paths, and its parameters.

The law itself (the FEM table, magnetics.law.pair_forces) is tested in test_magnetics_law.py; here
it is the reference that every per-step path must reproduce (docs/sep_model.md section 7).
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest
from test_native import (
    CASES,
    TRIANGLE,
    _native_collective,
    _native_qfrc,
    _perturbed,
    _python_qfrc,
)
from test_sep import random_collective, ring

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj import native
from donuts_mj.magnetics import law as table_law
from donuts_mj.magnets import _kernels
from donuts_mj.magnets.field import SEPForceField
from donuts_mj.magnets.law import SEPParams, sep_forces, sep_table
from donuts_mj.model.collective import Layout, collective_spec
from donuts_mj.model.params import load_profile

TABLE = SEPParams(law="table")
REL_TOL = 1e-12
R = 0.023

needs_kernels = pytest.mark.skipif(not _kernels.enabled(), reason=f"numba kernels off: {_kernels.why_disabled()}")


def touching_collective(rng, n_modules):
    """Rings in a chain, each touching the previous one within -0.5..+2 mm (faces pressed through
    to apart), at random orientations: pairs at contact, offset and turned, in the table's region."""
    pos, normal, owner = [], [], []
    centre = np.zeros(2)
    for k in range(n_modules):
        if k:
            a = rng.uniform(0, 2 * np.pi)
            centre = centre + (2 * R + rng.uniform(-0.5e-3, 2e-3)) * np.array([np.cos(a), np.sin(a)])
        p, n = ring(centre, angle0=rng.uniform(0, 2 * np.pi))
        pos.append(p)
        normal.append(n)
        owner.append(np.full(N_CONNECTORS, k))
    level = rng.choice([-1.0, 0.0, 1.0, 0.35, -0.8], N_CONNECTORS * n_modules)
    return np.concatenate(pos), np.concatenate(normal), level, np.concatenate(owner)


def _close(got, ref):
    scale = np.abs(ref[0]).max()
    assert scale > 1e-3  # the magnets act
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=REL_TOL * scale)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=REL_TOL * scale * R)


def _case(seed):
    rng = np.random.default_rng(300 + seed)
    if seed % 3 == 2:  # overlapping rings: faces pressed far through each other
        pos, normal, level, owner = random_collective(rng, int(rng.integers(2, 6)), spread=0.03)
    else:
        pos, normal, level, owner = touching_collective(rng, int(rng.integers(2, 6)))
    if seed % 4 == 1 and owner.max() >= 2:  # interaction groups: modules 0 and 1 in one group
        owner = np.where(owner == 1, 0, owner)
    pull = rng.uniform(0.4, 1.6, len(pos)) if seed % 2 else None
    params = SEPParams(law="table", pull_at_contact_N=float(rng.choice([1.11, 0.8, 1.7])))
    return rng, pos, normal, level, owner, pull, params


# ---------------------------------------------------------------------------------------------
# the reference


def test_reference_obeys_the_third_law_and_skips_off_off_and_groups():
    rng, pos, normal, level, owner, _, params = _case(0)
    force, torque = sep_forces(pos, normal, level, owner, params)
    scale = np.abs(force).max()
    assert scale > 0.1
    assert np.abs(force.sum(axis=0)).max() <= 1e-12 * scale * len(pos)
    pivot = rng.uniform(-0.05, 0.05, 2)
    arm = pos - pivot
    total = torque + arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0]
    assert abs(total.sum()) <= 1e-12 * scale * R * len(pos)
    # all off: nothing; one group: nothing
    assert not sep_forces(pos, normal, np.zeros_like(level), owner, params)[0].any()
    assert not sep_forces(pos, normal, level, np.zeros_like(owner), params)[0].any()
    # the law is the table law: an aligned facing N-S pair at contact pulls as the FEM says
    two = sep_forces([[0, 0], [0.05e-3, 0]], [[1, 0], [-1, 0]], [1.0, -1.0], [0, 1], TABLE)[0]
    assert two[0, 0] == pytest.approx(table_law.aligned_force_N(sep_table(), 0.05)[0], rel=1e-12)
    assert 1.2 < two[0, 0] < 1.4


def test_strength_scales_the_pair_energy_and_pull_factors_scale_the_terms():
    """pull_at_contact_N scales every force by pull / 1.11 N; per-SEP pull factors fa, fb scale a
    pair's cross term by sqrt(fa fb) and its induced terms by fa and fb."""
    pos, normal, level, owner = touching_collective(np.random.default_rng(4), 3)
    base = sep_forces(pos, normal, level, owner, TABLE)
    strong = sep_forces(pos, normal, level, owner, SEPParams(law="table", pull_at_contact_N=2.22))
    np.testing.assert_allclose(strong[0], 2.0 * base[0], rtol=0, atol=1e-12 * np.abs(base[0]).max())
    # one pair, decomposed into its three terms at unit factors
    p = np.array([[0.0, 0.0], [0.3e-3, 0.8e-3]])
    n = np.array([[1.0, 0.0], [-math.cos(0.2), -math.sin(0.2)]])
    la, lb, fa, fb = 0.9, -0.6, 1.4, 0.7

    def f(lv, pull=None):
        return sep_forces(p, n, lv, [0, 1], TABLE, pull_factor=pull)[0][1]

    a_only, b_only = f([la, 0.0]), f([0.0, lb])
    cross = f([la, lb]) - a_only - b_only
    want = math.sqrt(fa * fb) * cross + fa * a_only + fb * b_only
    np.testing.assert_allclose(f([la, lb], [fa, fb]), want, rtol=0, atol=1e-12 * np.abs(want).max())
    assert np.abs(cross).max() > 0.1 and np.abs(a_only).max() > 0.01


def test_the_dipole_law_is_one_parameter_away():
    pos, normal, level, owner = touching_collective(np.random.default_rng(9), 3)
    dipole = sep_forces(pos, normal, level, owner, SEPParams(law="dipole"))
    np.testing.assert_array_equal(dipole[0], sep_forces(pos, normal, level, owner, SEPParams())[0])
    assert np.abs(dipole[0] - sep_forces(pos, normal, level, owner, TABLE)[0]).max() > 0.05
    nominal = load_profile("nominal")
    assert nominal.sep_params().law == "table"  # the computed law is the default (docs/sep_model.md 7)
    assert nominal.with_overrides({"sep.law": "dipole"}).sep_params() == SEPParams(
        **{**dict(nominal.sep), "law": "dipole"}
    )
    for name in ("gear-tuned", "gear-cluster", "soft-caps"):
        assert load_profile(name).sep_params().law == "dipole"


def test_the_table_law_ignores_exactly_the_dipole_only_fields():
    """DIPOLE_LAW_ONLY (what SEPParams.ignored_fields reports for the table law, and what
    experiments.primitive_sensitivity refuses to map there) changes no table-law force, but every
    one of them changes the dipole law's."""
    from donuts_mj.magnets.law import DIPOLE_LAW_ONLY

    pos, normal, level, owner = touching_collective(np.random.default_rng(5), 3)
    other = {"falloff_m": 4.0e-3, "ferrous_fraction": 0.2, "cap_soft_fraction": 0.7}
    assert set(other) == set(DIPOLE_LAW_ONLY) and TABLE.ignored_fields == DIPOLE_LAW_ONLY
    assert SEPParams(law="dipole").ignored_fields == ()
    base = sep_forces(pos, normal, level, owner, TABLE)
    dip = sep_forces(pos, normal, level, owner, SEPParams(law="dipole"))
    for name, value in other.items():
        moved = sep_forces(pos, normal, level, owner, SEPParams(law="table", **{name: value}))
        np.testing.assert_array_equal(moved[0], base[0])
        np.testing.assert_array_equal(moved[1], base[1])
        changed = sep_forces(pos, normal, level, owner, SEPParams(law="dipole", **{name: value}))
        assert np.abs(changed[0] - dip[0]).max() > 1e-6, name


@pytest.mark.parametrize(
    "over, words",
    [
        ({"law": "fem"}, "SEPParams.law must be one of 'table', 'dipole'"),
        ({"law": "table", "mounting": "sideways"}, "SEPParams.mounting must be one of"),
        ({"law": "table", "mounting": "axial"}, "no shipped SEP table for mounting 'axial'"),
        ({"law": "table", "cutoff_m": 0.01}, "SEPParams.cutoff_m must exceed the reach"),
        ({"law": 3}, "SEPParams.law must be one of"),
    ],
)
def test_bad_law_parameters_are_one_line_errors(over, words):
    with pytest.raises(DonutsError, match=words) as err:
        SEPParams(**over)
    assert "\n" not in str(err.value)


def test_a_bad_law_from_the_command_line_names_the_field():
    # named as the user wrote it (a profile field or --set), not as the dataclass field
    with pytest.raises(DonutsError, match="parameter sep.law must be one of 'table', 'dipole', got 'fem'") as err:
        load_profile("nominal").with_overrides({"sep.law": "fem"}).sep_params()
    assert "\n" not in str(err.value)
    with pytest.raises(DonutsError, match="no shipped SEP table for mounting 'axial'"):
        load_profile("nominal").with_overrides({"sep.law": "table", "sep.mounting": "axial"}).sep_params()


# ---------------------------------------------------------------------------------------------
# the per-step paths: numba kernel and numpy fallback


@needs_kernels
@pytest.mark.parametrize("seed", range(8))
def test_numba_and_numpy_equal_the_reference(seed):
    _, pos, normal, level, owner, pull, params = _case(seed)
    ref = sep_forces(pos, normal, level, owner, params, pull_factor=pull)
    kern = SEPForceField(owner, params, pull_factor=pull)
    assert kern._use_kernels
    _close(kern(pos, normal, level), ref)
    fallback = SEPForceField(owner, params, pull_factor=pull)
    fallback._use_kernels = False
    _close(fallback(pos, normal, level), ref)


@needs_kernels
def test_numba_follows_motion_and_level_changes():
    """Along a random motion (the neighbour list rebuilt now and then) every step equals the reference."""
    rng = np.random.default_rng(77)
    pos, normal, level, owner = touching_collective(rng, 4)
    field = SEPForceField(owner, TABLE)
    vel = rng.normal(0.0, 4e-4, pos.shape)
    for k in range(60):
        pos = np.ascontiguousarray(pos + vel)
        if k % 20 == 19:
            level = np.where(rng.random(len(level)) < 0.3, rng.choice([-1.0, 0.0, 1.0, 0.5], len(level)), level)
        _close(field(pos, normal, level), sep_forces(pos, normal, level, owner, TABLE))
    assert 1 < field.rebuilds < 60


# ---------------------------------------------------------------------------------------------
# continuity along paths (the law is C1 by construction; the kernels must keep it)


def _path_forces(fn, n):
    """Force on SEP b along a path through contact, the c = 0 junction, node lines and the blend
    edges: b slides sideways across a's face (h -6.5..6.5 mm) while closing in and turning."""
    t = np.linspace(0.0, 1.0, n)
    out = np.empty((n, 3))
    for k, s in enumerate(t):
        h = (-6.5 + 13.0 * s) * 1e-3
        gap = (9.0 - s * 10.0 / 0.9) * 1e-3 if s < 0.9 else (-1.0 + 10.0 * (s - 0.9)) * 1e-3  # to -1 mm, back
        psi = -1.7 + 3.4 * s
        pos = np.array([[0.0, 0.0], [gap + 0.05e-3, h]])
        normal = np.array([[1.0, 0.0], [-math.cos(psi), -math.sin(psi)]])
        f, tau = fn(pos, normal)
        out[k] = (f[1, 0], f[1, 1], tau[1] / R)
    return out


@needs_kernels
def test_kernels_are_continuous_along_a_path():
    """Continuous: the largest step-to-step change falls in proportion to the step (a jump would stay)."""
    level = np.array([0.8, -0.6])

    field = SEPForceField(np.array([0, 1]), TABLE)

    def kernel(pos, normal):
        return field(pos, normal, level)

    coarse, fine = _path_forces(kernel, 501), _path_forces(kernel, 5001)
    jump_coarse = np.abs(np.diff(coarse, axis=0)).max()
    jump_fine = np.abs(np.diff(fine, axis=0)).max()
    assert jump_fine < 0.2 * jump_coarse
    ref = _path_forces(lambda p, n: sep_forces(p, n, level, [0, 1], TABLE), 101)  # every fifth point
    np.testing.assert_allclose(coarse[::5], ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_plugin_is_continuous_along_a_path():
    """The C law along module 1's rolling path about module 0 (the plugin through mj_forward)."""
    prof = load_profile("nominal")
    col, prof = _native_collective([[0.0, 0.0], [2.0, 0.0]], [0.0, math.pi], prof)
    m = col.model
    ctl = native.SEPControls.of(m)
    d = col.make_data()
    levels = np.zeros((2, 12))
    levels[0, :3], levels[1, 5:8] = 1.0, -0.7
    ctl.set_levels(d, levels)
    jx = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "m01_root_x")]
    jy = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "m01_root_y")]
    jz = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "m01_root_yaw")]
    q0 = d.qpos.copy()

    def sweep(n):
        out = np.empty((n, m.nv))
        for k, s in enumerate(np.linspace(0.0, 1.0, n)):
            d.qpos[:] = q0
            d.qpos[jx] += -0.6e-3 + 2.5e-3 * s  # faces from pressed 0.6 mm through to 1.9 mm apart
            d.qpos[jy] += (-7.0 + 14.0 * s) * 1e-3  # sliding across the faces
            d.qpos[jz] += -0.5 + 1.0 * s
            mujoco.mj_forward(m, d)
            out[k] = d.qfrc_passive
        return out

    coarse, fine = sweep(201), sweep(2001)
    assert np.abs(coarse).max() > 0.1
    assert np.abs(np.diff(fine, axis=0)).max() < 0.2 * np.abs(np.diff(coarse, axis=0)).max()


# ---------------------------------------------------------------------------------------------
# the C plugin law "table"


def _table_profile(**over):
    return load_profile("nominal").with_overrides({"sep.law": "table", **over})


@pytest.mark.parametrize("name", list(CASES))
def test_plugin_equals_python_path(name):
    case = CASES[name]
    prof = _table_profile(**case.get("overrides", {}))
    col, prof = _native_collective(case["centres"], case["thetas"], prof)
    assert native._plugin_config(col.model, 0)["law"] == "table"
    m = col.model
    n = len(case["centres"])
    for seed in range(2):
        levels = np.random.default_rng(seed).choice(case["levels"], (n, 12))
        d = _perturbed(m, col.make_data(), seed)
        q_nat, q_py = _native_qfrc(m, d, levels), _python_qfrc(m, d, lambda _: None, prof, levels)
        assert np.abs(q_py).max() > 1e-3
        assert np.abs(q_nat - q_py).max() <= REL_TOL * np.abs(q_py).max()


def test_plugin_pull_factors_groups_and_jointless_modules_equal_the_reference():
    """Per-SEP pull factors, an interaction group and a module without dofs: the plugin's
    generalized force equals J^T of the reference sep_forces wrench."""
    prof = _table_profile(**{"sep.pull_at_contact_N": 1.3})
    spec = collective_spec(Layout.of(TRIANGLE, [0.0, 0.2, 0.4]), prof, frozen=[2])
    groups = np.repeat([0, 0, 2], 12)
    native.add_sep_plugin(spec, prof.sep_params(), groups=groups)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(8)
    levels = rng.choice([-1.0, 0.0, 1.0, 0.4], (3, 12))
    pull = rng.uniform(0.5, 1.5, (3, 12))
    d = _perturbed(m, d, 8)
    ctl = native.SEPControls.of(m)
    ctl.set_pull_factors(d, pull)
    q_nat = _native_qfrc(m, d, levels)
    # the reference: sep_forces at the sites, each wrench moved to its body's COM, J^T
    h = col_handles(m, prof)
    site, body = h.sep_site.reshape(-1), h.sep_body.reshape(-1)
    pos, normal = d.site_xpos[site][:, :2], d.site_xmat[site][:, [0, 3]]
    force, torque = sep_forces(pos, normal, levels.reshape(-1), groups, prof.sep_params(), pull_factor=pull.reshape(-1))
    q_ref = np.zeros(m.nv)
    for a in range(len(site)):
        if not force[a].any():
            continue
        f3 = np.array([force[a, 0], force[a, 1], 0.0])
        t3 = np.array([0.0, 0.0, torque[a]])
        mujoco.mj_applyFT(m, d, f3, t3, d.site_xpos[site[a]].copy(), body[a], q_ref)
    assert np.abs(q_ref).max() > 1e-3
    assert np.abs(q_nat - q_ref).max() <= REL_TOL * np.abs(q_ref).max()


def col_handles(m, prof):
    from donuts_mj.model.collective import module_handles

    return module_handles(m, prof.geometry.radius_m)


def test_plugin_table_data_errors_are_one_message():
    prof = _table_profile()
    spec = collective_spec(Layout.of(TRIANGLE), prof)
    spec.add_numeric(name=native.TABLE_NUMERIC, data=[0.0])
    with pytest.raises(DonutsError, match="already has a numeric field"):
        native.add_sep_plugin(spec, prof.sep_params())
    spec = collective_spec(Layout.of(TRIANGLE), prof)
    native.add_sep_plugin(spec, prof.sep_params())
    good = list(spec.numeric(native.TABLE_NUMERIC).data)
    tab = sep_table(prof.sep_params().mounting)
    nc, nh, npsi = tab.self_V.shape
    assert len(good) == len(native.TABLE_HEADER) + nc + len(tab.t_h) + len(tab.t_psi) + 4 * nc * nh * npsi
    spec.numeric(native.TABLE_NUMERIC).data = good[:-1]
    with pytest.raises(ValueError, match="inconsistent SEP table"):
        spec.compile()
    spec.numeric(native.TABLE_NUMERIC).data = [2.0] + good[1:]
    with pytest.raises(ValueError, match="not an SEP table of format 1"):
        spec.compile()


def test_copies_keep_the_table():
    prof = _table_profile()
    col, _ = _native_collective(TRIANGLE, None, prof)
    d = _perturbed(col.model, col.make_data(), 1)
    levels = np.random.default_rng(1).choice([-1.0, 1.0], (3, 12))
    q = _native_qfrc(col.model, d, levels)
    assert np.array_equal(q, _native_qfrc(col.model, copy.copy(d), levels))


def test_the_shipped_fem_summary_is_the_documented_one():
    """donuts calibrate magnet plots the FEM points of the shipped copy of the run's summary."""
    from importlib import resources
    from pathlib import Path

    shipped = (resources.files("donuts_mj.magnetics") / "data" / "summary_radial.json").read_bytes()
    docs = Path(__file__).resolve().parents[1] / "docs" / "results" / "magnetics" / "summary_radial.json"
    assert shipped == docs.read_bytes()

"""Tests of the SEP model: parameters, force law, charge response, pulse scheduler, calibrations."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from donuts_core.constants import N_CONNECTORS, PULSE_S
from donuts_core.errors import DonutsError
from donuts_mj.cli.main import main as donuts_main
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import (
    MU0,
    NORTH,
    OFF,
    SOUTH,
    SEPParams,
    _candidate_pairs,
    charge_response,
    sep_forces,
    steel_pull,
)

P = SEPParams()
# Sums of forces are compared with the contact pull (~1 N): rounding of a few dozen terms.
FORCE_SUM_TOL_N = 1e-12
# Finite differences of the pair energy at step 1e-7 m / 1e-6 rad: relative agreement.
FD_REL_TOL = 1e-4


def facing(gap: float, levels, params: SEPParams = P):
    """Two SEPs of different modules facing each other along x with face gap ``gap`` (m)."""
    pos = np.array([[0.0, 0.0], [gap, 0.0]])
    normal = np.array([[1.0, 0.0], [-1.0, 0.0]])
    return sep_forces(pos, normal, np.asarray(levels, float), np.array([0, 1]), params)


def ring(centre, n_modules_offset=0, angle0=0.0, radius=0.023):
    """Face points and outward normals of one module's 12 SEPs."""
    a = angle0 + 2 * np.pi * np.arange(N_CONNECTORS) / N_CONNECTORS
    normal = np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.asarray(centre) + radius * normal, normal


# ---------------------------------------------------------------------------------------------
# parameters


@pytest.mark.parametrize(
    "field, value",
    [
        ("pull_at_contact_N", -1.11),
        ("pull_at_contact_N", 0.0),
        ("falloff_m", -3e-3),
        ("falloff_m", 0.0),
        ("ferrous_fraction", -0.1),
        ("ferrous_fraction", 1.5),
        ("cap_soft_fraction", -0.1),
        ("cap_soft_fraction", 1.01),
        ("cap_soft_fraction", float("inf")),
        ("pulses_to_saturation", 0),
        ("pulses_to_saturation", 2.5),
        ("pulse_s", -0.075),
        ("cutoff_m", 0.005),
        ("falloff_m", float("nan")),
    ],
)
def test_out_of_range_parameter_is_refused_naming_the_field(field, value):
    with pytest.raises(DonutsError, match=field):
        SEPParams(**{field: value})


def test_contact_calibration():
    assert steel_pull(0.0, 1.0, P) == pytest.approx(1.11, rel=1e-12)
    assert steel_pull(0.0, -1.0, P) == pytest.approx(1.11, rel=1e-12)
    assert steel_pull(0.0, 0.0, P) == 0.0
    assert steel_pull(0.0, 0.5, P) == pytest.approx(1.11 / 4)  # pull ~ level^2
    gaps = np.linspace(0, 0.02, 50)
    assert np.all(np.diff(steel_pull(gaps, 1.0, P)) < 0)
    with pytest.raises(DonutsError):
        steel_pull(-1e-3, 1.0, P)


def test_moment_scales_with_falloff_squared():
    a, b = SEPParams(falloff_m=2e-3), SEPParams(falloff_m=4e-3)
    assert b.moment_Am2 / a.moment_Am2 == pytest.approx(4.0)


# ---------------------------------------------------------------------------------------------
# force law: polarity


def test_north_facing_south_attracts_with_contact_pull():
    force, torque = facing(0.0, [NORTH, SOUTH])
    assert force[0, 0] == pytest.approx(1.11)  # SEP 0 pulled towards SEP 1 (+x)
    assert force[1, 0] == pytest.approx(-1.11)
    np.testing.assert_allclose(torque, 0.0, atol=1e-15)


@pytest.mark.parametrize("levels", [(NORTH, NORTH), (SOUTH, SOUTH)])
def test_like_poles_repel(levels):
    force, _ = facing(2e-3, levels)
    assert force[0, 0] < 0 and force[1, 0] > 0


@pytest.mark.parametrize("on", [NORTH, SOUTH])
def test_on_attracts_off_by_ferrous_attraction_only(on):
    force, torque = facing(0.0, [on, OFF])
    assert force[0, 0] == pytest.approx(P.ferrous_fraction * 1.11)
    far, _ = facing(5e-3, [on, OFF])
    near, _ = facing(4e-3, [on, OFF])
    assert 0 < far[0, 0] < near[0, 0]
    # the off SEP's induced moment is aligned with the field: no torque on it about its dipole
    rng = np.random.default_rng(3)
    pos = rng.uniform(-0.01, 0.01, (2, 2))
    ang = rng.uniform(0, 2 * np.pi, 2)
    normal = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    f, t = sep_forces(pos, normal, np.array([on, OFF], float), np.array([0, 1]), P)
    tau_off_about_dipole = t[1] + P.falloff_m * (normal[1, 0] * f[1, 1] - normal[1, 1] * f[1, 0])
    assert abs(tau_off_about_dipole) < 1e-12 * np.abs(t).max()


def test_no_ferrous_fraction_means_on_off_do_not_interact():
    force, torque = facing(0.0, [NORTH, OFF], SEPParams(ferrous_fraction=0.0))
    assert not force.any() and not torque.any()


def test_off_off_and_same_module_do_not_interact():
    force, torque = facing(0.0, [OFF, OFF])
    assert not force.any() and not torque.any()
    pos, normal = ring((0.0, 0.0))
    levels = np.resize([NORTH, SOUTH, NORTH], N_CONNECTORS).astype(float)
    force, torque = sep_forces(pos, normal, levels, np.zeros(N_CONNECTORS, int), P)
    assert not force.any() and not torque.any()


def test_beyond_cutoff_is_dropped():
    near, _ = facing(P.cutoff_m - 2 * P.falloff_m - 1e-4, [NORTH, SOUTH])
    far, _ = facing(P.cutoff_m - 2 * P.falloff_m + 1e-4, [NORTH, SOUTH])
    assert near[0, 0] > 0 and not far.any()


def test_far_field_decays_like_a_dipole():
    law = replace(P, cutoff_m=1.0)
    d = 2 * P.falloff_m
    r = np.array([0.1, 0.2])  # m, dipole distances
    for levels, exponent in (([NORTH, SOUTH], -4.0), ([NORTH, OFF], -7.0)):
        f = np.array([facing(ri - d, levels, law)[0][0, 0] for ri in r])
        assert math.log(f[1] / f[0]) / math.log(r[1] / r[0]) == pytest.approx(exponent, abs=1e-9)


def test_clamp_keeps_overlapping_faces_finite():
    force, torque = facing(-1.5 * P.falloff_m, [NORTH, SOUTH])  # faces pushed through each other
    contact, _ = facing(-P.falloff_m, [NORTH, SOUTH])  # exactly at the clamp distance
    np.testing.assert_allclose(force, contact)
    assert np.all(np.isfinite(force)) and np.all(np.isfinite(torque))


# ---------------------------------------------------------------------------------------------
# force law: conservation and consistency with the energy


def random_collective(rng, n_modules, spread=0.06):
    pos, normal, owner = [], [], []
    for k in range(n_modules):
        p, n = ring(rng.uniform(-spread, spread, 2), angle0=rng.uniform(0, 2 * np.pi))
        pos.append(p)
        normal.append(n)
        owner.append(np.full(N_CONNECTORS, k))
    level = rng.choice([-1.0, 0.0, 1.0, 0.3, -0.7], N_CONNECTORS * n_modules)
    return np.concatenate(pos), np.concatenate(normal), level, np.concatenate(owner)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_modules=st.integers(2, 6))
def test_newtons_third_law(seed, n_modules):
    rng = np.random.default_rng(seed)
    pos, normal, level, owner = random_collective(rng, n_modules, spread=0.03)  # overlaps: clamps too
    force, torque = sep_forces(pos, normal, level, owner, P)
    scale = max(1.0, np.abs(force).max())
    np.testing.assert_allclose(force.sum(axis=0), 0.0, atol=FORCE_SUM_TOL_N * scale * len(pos))
    pivot = rng.uniform(-0.1, 0.1, 2)
    arm = pos - pivot
    total = torque + arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0]
    assert abs(total.sum()) <= FORCE_SUM_TOL_N * scale * 0.1 * len(pos)


def test_kd_tree_and_brute_force_agree():
    rng = np.random.default_rng(7)
    pos, normal, level, owner = random_collective(rng, 10)
    brute = sep_forces(pos, normal, level, owner, P, pair_method="brute")
    tree = sep_forces(pos, normal, level, owner, P, pair_method="tree")
    np.testing.assert_allclose(brute[0], tree[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(brute[1], tree[1], rtol=1e-12, atol=1e-18)
    pairs_b = {tuple(p) for p in _candidate_pairs(pos, 0.03, "brute")}
    pairs_t = {tuple(sorted(p)) for p in _candidate_pairs(pos, 0.03, "tree")}
    assert pairs_b == pairs_t and len(pairs_b) > 0


def pair_energy(pa, na, la, pb, nb, lb, params: SEPParams) -> float:
    """J, interaction energy written independently of sep.py: dipoles plus induced moments."""
    da = np.append(pa - params.falloff_m * na, 0.0)
    db = np.append(pb - params.falloff_m * nb, 0.0)
    ma = np.append(la * params.moment_Am2 * na, 0.0)
    mb = np.append(lb * params.moment_Am2 * nb, 0.0)

    def field(m, r):  # field of dipole m at offset r
        d = np.linalg.norm(r)
        return MU0 / (4 * np.pi) * (3 * r * (m @ r) / d**5 - m / d**3)

    alpha_over_mu0 = params.polarisability_m3 / MU0
    c = params.cap_soft_fraction  # soft response of an on SEP's caps, relative to an off SEP's
    ba, bb = field(ma, db - da), field(mb, da - db)  # field of a at b, of b at a
    u = -mb @ ba
    u -= 0.5 * (1 - abs(lb) + c * abs(lb)) * alpha_over_mu0 * (ba @ ba)
    u -= 0.5 * (1 - abs(la) + c * abs(la)) * alpha_over_mu0 * (bb @ bb)
    return float(u)


@pytest.mark.parametrize("cap", [0.0, 0.6])
@pytest.mark.parametrize("levels", [(1.0, -1.0), (1.0, 1.0), (1.0, 0.0), (-0.4, 0.7), (0.0, -1.0)])
def test_force_and_torque_are_derivatives_of_the_energy(levels, cap):
    params = SEPParams(cap_soft_fraction=cap)
    rng = np.random.default_rng(11)
    for _ in range(5):
        pa, pb = np.zeros(2), rng.uniform(0.008, 0.015) * np.array([1.0, rng.uniform(-0.5, 0.5)])
        ta, tb = rng.uniform(-np.pi, np.pi, 2)
        rot = lambda t: np.array([np.cos(t), np.sin(t)])  # noqa: E731
        la, lb = levels

        def energy(pb_, ta_, tb_, pa=pa, la=la, lb=lb, rot=rot):
            return pair_energy(pa, rot(ta_), la, pb_, rot(tb_), lb, params)

        force, torque = sep_forces(
            np.stack([pa, pb]), np.stack([rot(ta), rot(tb)]), np.array(levels), np.array([0, 1]), params
        )
        h, hr = 1e-7, 1e-6
        grad = np.array([(energy(pb + h * e, ta, tb) - energy(pb - h * e, ta, tb)) / (2 * h) for e in np.eye(2)])
        # turning SEP b rigidly about its face point (its dipole point moves with it)
        du_dtb = (energy(pb, ta, tb + hr) - energy(pb, ta, tb - hr)) / (2 * hr)
        scale_f = np.abs(grad).max()
        np.testing.assert_allclose(force[1], -grad, rtol=0, atol=FD_REL_TOL * scale_f)
        assert torque[1] == pytest.approx(-du_dtb, rel=FD_REL_TOL, abs=FD_REL_TOL * scale_f * 1e-3)


# ---------------------------------------------------------------------------------------------
# soft end caps of on SEPs (cap_soft_fraction)


def test_zero_cap_soft_fraction_is_the_old_law_exactly():
    rng = np.random.default_rng(7)
    pos, normal, level, owner = random_collective(rng, 5, spread=0.03)
    old = sep_forces(pos, normal, level, owner, P)
    new = sep_forces(pos, normal, level, owner, SEPParams(cap_soft_fraction=0.0))
    np.testing.assert_array_equal(old[0], new[0])
    np.testing.assert_array_equal(old[1], new[1])
    np.testing.assert_array_equal(P.soft_weight(level), 1.0 - np.abs(level))


@pytest.mark.parametrize("cap", [0.25, 0.5, 1.0])
def test_soft_caps_weaken_like_pole_repulsion_and_strengthen_attraction_equally(cap):
    params = SEPParams(cap_soft_fraction=cap)
    induced = 2 * cap * params.ferrous_fraction * params.pull_at_contact_N  # both directions at contact
    for gap in (0.0, 1e-3, 4e-3):
        nn0, _ = facing(gap, [NORTH, NORTH])
        ns0, _ = facing(gap, [NORTH, SOUTH])
        nn, _ = facing(gap, [NORTH, NORTH], params)
        ns, _ = facing(gap, [NORTH, SOUTH], params)
        shift = nn[0, 0] - nn0[0, 0]
        assert shift > 0  # towards attraction: less repulsion
        assert ns[0, 0] - ns0[0, 0] == pytest.approx(shift, rel=1e-12)
        if gap == 0.0:
            assert shift == pytest.approx(induced, rel=1e-12)
            assert nn[0, 0] == pytest.approx(-(1 - cap) * 1.11, abs=1e-12)
            assert ns[0, 0] == pytest.approx((1 + cap) * 1.11, rel=1e-12)
        # the on SEP pulls an off SEP as before (the off SEP has no moment to magnetise the caps)
        no, _ = facing(gap, [NORTH, OFF], params)
        no0, _ = facing(gap, [NORTH, OFF])
        assert no[0, 0] == pytest.approx(no0[0, 0], rel=1e-12)
    # the steel-bar calibration is not affected: the bar's image is the whole soft response
    assert steel_pull(0.0, 1.0, params) == pytest.approx(1.11)
    assert steel_pull(0.0, 1.0, params) == steel_pull(0.0, 1.0, P)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_modules=st.integers(2, 6), cap=st.floats(0.0, 1.0))
def test_newtons_third_law_with_soft_caps(seed, n_modules, cap):
    rng = np.random.default_rng(seed)
    pos, normal, level, owner = random_collective(rng, n_modules, spread=0.03)
    force, torque = sep_forces(pos, normal, level, owner, SEPParams(cap_soft_fraction=cap))
    scale = max(1.0, np.abs(force).max())
    np.testing.assert_allclose(force.sum(axis=0), 0.0, atol=FORCE_SUM_TOL_N * scale)
    total_torque = torque.sum() + float(np.sum(pos[:, 0] * force[:, 1] - pos[:, 1] * force[:, 0]))
    assert abs(total_torque) < FORCE_SUM_TOL_N * scale * 0.1


# ---------------------------------------------------------------------------------------------
# charge response


def test_charge_response_is_monotone_and_saturates_near_five_pulses():
    level = np.array(-1.0)
    levels = [float(level)]
    for _ in range(11):
        level = charge_response(level, NORTH, P)
        levels.append(float(level))
    assert np.all(np.diff(levels) > 0)
    pull = steel_pull(0.0, np.array(levels), P)
    saturated = steel_pull(0.0, 1.0, P)
    reached = [n for n in range(12) if levels[n] > 0 and pull[n] >= 0.95 * saturated]
    assert reached[0] == P.pulses_to_saturation == 5
    assert pull[1] < 0.1 * saturated  # near the zero crossing the steel pull dips
    assert levels[-1] <= 1.0


def test_off_pulse_turns_the_magnet_off_in_one_pulse():
    out = charge_response(np.array([-1.0, -0.3, 0.0, 0.6, 1.0]), OFF, P)
    np.testing.assert_array_equal(out, 0.0)


def test_charge_response_is_vectorised_and_checks_input():
    out = charge_response(np.array([-1.0, 1.0, 0.5]), np.array([NORTH, SOUTH, OFF]), P)
    assert out[0] > -1.0 and out[1] < 1.0 and out[2] == 0.0
    with pytest.raises(DonutsError):
        charge_response(1.5, NORTH, P)
    with pytest.raises(DonutsError):
        charge_response(0.0, 2, P)


# ---------------------------------------------------------------------------------------------
# pulse scheduler


def test_bank_applies_pulses_at_their_end_and_serialises_a_module():
    bank = SEPBank(3, P)
    bank.schedule(0.0, 0, 4, NORTH, count=5)
    bank.schedule(0.0, 0, [1, 2], SOUTH)  # same bank: waits for the five north pulses
    bank.schedule(0.0, 1, 0, OFF)  # other module: runs in parallel
    assert bank.busy_until(0) == pytest.approx(6 * PULSE_S)
    bank.advance(2 * PULSE_S - 1e-6)
    assert bank.levels[0, 4] == pytest.approx(float(charge_response(0.0, NORTH, P)))  # one pulse done
    bank.advance(2 * PULSE_S)
    assert bank.levels[0, 4] == pytest.approx(float(charge_response(charge_response(0.0, NORTH, P), NORTH, P)))
    bank.advance(5 * PULSE_S)
    assert bank.levels[0, 1] == 0.0 and bank.pending == 1
    bank.advance(6 * PULSE_S)
    assert bank.levels[0, 1] < 0 and bank.levels[0, 2] < 0 and bank.pending == 0
    np.testing.assert_array_equal(bank.charges_per_module, [6, 1, 0])  # a two-SEP pulse is one charge
    np.testing.assert_allclose(bank.energy_J(), 0.5 * 1e-3 * 26.0**2 * np.array([6, 1, 0]))


def test_bank_ramp_mode_is_continuous():
    bank = SEPBank(1, P, initial_levels=np.full((1, 12), -1.0), ramp=True)
    bank.schedule(0.1, 0, 0, NORTH)
    bank.advance(0.1 + PULSE_S / 2)
    target = float(charge_response(-1.0, NORTH, P))
    assert bank.levels[0, 0] == pytest.approx((-1.0 + target) / 2)
    bank.advance(1.0)
    assert bank.levels[0, 0] == pytest.approx(target)


def test_bank_refuses_bad_requests():
    bank = SEPBank(2, P)
    bank.advance(1.0)
    with pytest.raises(DonutsError):
        bank.schedule(0.5, 0, 0, NORTH)  # in the past
    with pytest.raises(DonutsError):
        bank.schedule(1.0, 2, 0, NORTH)  # no such module
    with pytest.raises(DonutsError):
        bank.schedule(1.0, 0, 12, NORTH)  # no such SEP
    with pytest.raises(DonutsError):
        bank.schedule(1.0, 0, 0, 3)  # no such kind
    with pytest.raises(DonutsError):
        bank.schedule(1.0, 0, 0, NORTH, count=0)
    with pytest.raises(DonutsError):
        bank.advance(0.5)  # time goes back
    with pytest.raises(DonutsError):
        SEPBank(2, P, initial_levels=np.zeros((2, 11)))


# ---------------------------------------------------------------------------------------------
# calibrations through the CLI


def test_calibrate_charges_cli(tmp_path, capsys):
    assert donuts_main(["calibrate", "charges", "--quick", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["charges_to_saturation"] == 5
    assert summary["level_after_one_off_pulse"] == 0.0
    assert (tmp_path / "calibrate_charges.png").stat().st_size > 10_000
    assert "charges_to_saturation = 5" in capsys.readouterr().out


def test_calibrate_magnet_cli_and_falloff_is_the_derived_one(tmp_path):
    assert donuts_main(["calibrate", "magnet", "--quick", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["pull_at_contact_N"] == pytest.approx(1.11)
    assert s["far_field_slope_magpylib"] == pytest.approx(-4.0, abs=0.15)
    # the default falloff lies within the geometric estimates and under the saturation bound
    estimates = [s["falloff_fit_pole_m"], s["falloff_neighbour_pole_m"], s["falloff_from_moment_m"]]
    assert min(estimates) * 0.95 <= P.falloff_m <= max(estimates) * 1.05
    assert P.falloff_m < s["falloff_max_saturated_rod_m"]
    for name in (
        "magnet_force_vs_gap.csv",
        "magnet_falloff_sensitivity.csv",
        "calibrate_magnet.png",
        "magnet_laws_vs_gap.csv",
        "calibrate_magnet_laws.png",
    ):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.glob(".*.tmp"))
    # the two laws beside the FEM: the table law reproduces the FEM at contact and 2 mm, the
    # dipole law repels like poles as hard as unlike ones attract
    laws = s["laws"]
    for state in ("ns", "nn", "noff"):
        for where in ("contact", "2mm"):
            assert laws[f"table_{state}_{where}_N"] == pytest.approx(laws[f"fem_{state}_{where}_N"], rel=0.02)
    assert laws["dipole_like_over_unlike_at_contact"] == pytest.approx(1.0)
    assert 0.15 < laws["table_like_over_unlike_at_contact"] < 0.21


def test_calibrate_refuses_a_file_as_output_folder(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    assert donuts_main(["calibrate", "charges", "--quick", "--out", str(target)]) == 2
    assert "not a folder" in capsys.readouterr().err

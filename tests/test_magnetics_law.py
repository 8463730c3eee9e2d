"""The SEP table law (donuts_mj.magnetics.law): pure numpy, no FEM library needed.

Property tests on the shipped tables (radial default, axial option): Newton's third law, swap
symmetry, forces = -grad U, scalar kernel = vectorised function, continuity in pose and level,
agreement with the raw FEM points shipped with the table, far field = point dipoles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_mj.magnetics import law
from donuts_mj.magnetics.geometry import MOUNTINGS, pair_placement

SHIPPED = [m for m in MOUNTINGS if law.table_path(m).is_file()]


@pytest.fixture(scope="module", params=SHIPPED)
def tab(request):
    return law.load_table(request.param)


def test_default_mounting_table_ships():
    assert "radial" in SHIPPED
    t = law.load_table()
    assert t.mounting == "radial"
    assert 0.5 < t.J_full_T < 1.28  # below Alnico 5's remanence


def test_unknown_mounting_is_one_clear_error():
    with pytest.raises(DonutsError, match="unknown mounting"):
        law.load_table("sideways")


def random_pairs(rng, P, facing=True):
    pa = rng.normal(size=(P, 2)) * 5e-3
    tha = rng.uniform(-np.pi, np.pi, P)
    na = np.c_[np.cos(tha), np.sin(tha)]
    ta = np.c_[-na[:, 1], na[:, 0]]
    dist = rng.uniform(-0.3, 16.0, P) * 1e-3
    off = rng.uniform(-6, 6, P) * 1e-3
    dpsi = rng.uniform(-1.4, 1.4, P) if facing else rng.uniform(-np.pi, np.pi, P)
    pb = pa + na * dist[:, None] + ta * off[:, None]
    thb = tha + np.pi + dpsi
    nb = np.c_[np.cos(thb), np.sin(thb)]
    return pa, na, rng.uniform(-1, 1, P), pb, nb, rng.uniform(-1, 1, P)


def test_newtons_third_law_exact(tab):
    rng = np.random.default_rng(1)
    for facing in (True, False):
        pa, na, la, pb, nb, lb = random_pairs(rng, 300, facing)
        Fa, Fb, ta, tb = law.pair_forces(tab, pa, na, la, pb, nb, lb)
        d = pb - pa
        scale = np.abs(Fb).max()
        assert np.abs(Fa + Fb).max() <= 1e-12 * scale
        tau_scale = max(np.abs(tb).max(), 1e-9)
        assert np.abs(ta + tb + d[:, 0] * Fb[:, 1] - d[:, 1] * Fb[:, 0]).max() <= 1e-9 * tau_scale


def test_swapping_the_pair_gives_the_same_forces(tab):
    rng = np.random.default_rng(2)
    pa, na, la, pb, nb, lb = random_pairs(rng, 300)
    Fa, Fb, ta, tb = law.pair_forces(tab, pa, na, la, pb, nb, lb)
    Fa2, Fb2, ta2, tb2 = law.pair_forces(tab, pb, nb, lb, pa, na, la)
    scale = np.abs(Fb).max()
    np.testing.assert_allclose(Fa2, Fb, atol=1e-10 * scale)
    np.testing.assert_allclose(ta2, tb, atol=1e-10 * max(np.abs(tb).max(), 1e-9))


def test_mirror_symmetry(tab):
    """Reflection y -> -y with all levels negated leaves the energy unchanged (quadratic form)."""
    rng = np.random.default_rng(3)
    pa, na, la, pb, nb, lb = random_pairs(rng, 200)
    flip = np.array([1.0, -1.0])
    U = law.pair_energy(tab, pa, na, la, pb, nb, lb)
    Um = law.pair_energy(tab, pa * flip, na * flip, -la, pb * flip, nb * flip, -lb)
    np.testing.assert_allclose(Um, U, atol=1e-12 * np.abs(U).max())


def test_forces_are_minus_the_energy_gradient(tab):
    rng = np.random.default_rng(4)
    pa, na, la, pb, nb, lb = random_pairs(rng, 200)
    Fa, Fb, ta, tb = law.pair_forces(tab, pa, na, la, pb, nb, lb)
    e = 1e-9
    for k in range(2):
        dp = np.zeros(2)
        dp[k] = e
        dU = law.pair_energy(tab, pa, na, la, pb + dp, nb, lb) - law.pair_energy(tab, pa, na, la, pb - dp, nb, lb)
        np.testing.assert_allclose(-dU / (2 * e), Fb[:, k], atol=1e-6 * np.abs(Fb).max())
    ea = 1e-7
    thb = np.arctan2(nb[:, 1], nb[:, 0])
    rot = lambda th: np.c_[np.cos(th), np.sin(th)]  # noqa: E731
    dU = law.pair_energy(tab, pa, na, la, pb, rot(thb + ea), lb) - law.pair_energy(
        tab, pa, na, la, pb, rot(thb - ea), lb
    )
    np.testing.assert_allclose(-dU / (2 * ea), tb, atol=1e-5 * np.abs(tb).max())


def test_scalar_kernel_equals_vectorised(tab):
    rng = np.random.default_rng(5)
    pa, na, la, pb, nb, lb = random_pairs(rng, 40)
    Fa, Fb, ta, tb, U = law.pair_forces(tab, pa, na, la, pb, nb, lb, with_energy=True)
    arrays = tab.as_arrays()
    arrays.pop("mounting")
    out = np.zeros(6)
    for i in range(len(pa)):
        Ui = law.pair_forces_scalar(
            **arrays,
            pax=pa[i, 0],
            pay=pa[i, 1],
            nax=na[i, 0],
            nay=na[i, 1],
            la=la[i],
            pbx=pb[i, 0],
            pby=pb[i, 1],
            nbx=nb[i, 0],
            nby=nb[i, 1],
            lb=lb[i],
            out=out,
        )
        ref = np.r_[Fa[i], Fb[i], ta[i], tb[i]]
        np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12)
        assert Ui == pytest.approx(U[i], rel=1e-9, abs=1e-15)


def _path_forces(tab, c, h, psi, la=1.0, lb=-1.0):
    P = len(c)
    pa, na, pb, nb = (np.zeros((P, 2)) for _ in range(4))
    for i in range(P):
        a, n1, b, n2 = pair_placement(c[i], h[i], psi[i], tab.mounting)
        pa[i], na[i], pb[i], nb[i] = a * 1e-3, n1, b * 1e-3, n2
    return law.pair_forces(tab, pa, na, np.full(P, la), pb, nb, np.full(P, lb))


@pytest.mark.parametrize("axis", ["c", "h", "psi"])
def test_forces_are_continuous_across_the_table_edges(tab, axis):
    """Along a fine path through the blend zones and the c = 0 junction, no jump in force."""
    n = 1201
    c = np.full(n, 0.3)
    h = np.full(n, 0.5)
    psi = np.full(n, math.radians(10.0))
    if axis == "c":
        c = np.linspace(-0.4, 18.0, n)
    elif axis == "h":
        h = np.linspace(-7.0, 7.0, n)
    else:
        psi = np.radians(np.linspace(-80.0, 80.0, n))
    Fa, Fb, ta, tb = _path_forces(tab, c, h, psi)
    step = np.abs(np.diff(Fb, axis=0)).max()
    # Lipschitz-like bound: a continuous force changes little between neighbouring samples
    assert step < 0.03 * np.abs(Fb).max() + 1e-6
    assert np.isfinite(Fb).all() and np.isfinite(tb).all()


def test_forces_are_continuous_and_quadratic_in_the_levels(tab):
    lev = np.linspace(-1, 1, 41)
    pa, na, pb, nb = (np.tile(v, (len(lev), 1)) for v in ([0, 0], [1, 0], [0.5e-3, 0.2e-3], [-1, 0]))
    _, Fb, _, _ = law.pair_forces(tab, pa, na, np.ones(len(lev)), pb, nb, lev)
    coef = np.polyfit(lev, Fb[:, 0], 2)
    np.testing.assert_allclose(np.polyval(coef, lev), Fb[:, 0], atol=1e-9)


def test_off_off_does_not_interact(tab):
    rng = np.random.default_rng(6)
    pa, na, _, pb, nb, _ = random_pairs(rng, 50)
    Fa, Fb, ta, tb = law.pair_forces(tab, pa, na, np.zeros(50), pb, nb, np.zeros(50))
    assert np.abs(Fb).max() == 0.0 and np.abs(tb).max() == 0.0


def test_on_off_always_attracts_when_aligned(tab):
    gaps = np.geomspace(0.05, 30.0, 60)
    f = law.aligned_force_N(tab, gaps, 1.0, 0.0)
    assert (f > 0).all()


def test_agrees_with_the_raw_fem_points(tab):
    """The law's force along the bisector against the shipped FEM points: within 5 % where the
    table carries the FEM residual (c < c_lo), within 10 % where the pole + induced model alone
    is the law (c >= c_lo; its pole spacing is fitted there)."""
    with np.load(law.table_path(tab.mounting)) as d:
        poses, F_b = d["raw_pose"], d["raw_F_b"]
    c_lo = tab.blend[0]
    J2 = tab.J_full_T**2
    worst = {True: 0.0, False: 0.0}
    n = 0
    for (c, h, psi), F in zip(poses, F_b, strict=True):
        for la, lb in ((1, -1), (1, 1), (1, 0)):
            fem = J2 * (la * la * F[0] + lb * lb * F[1] + la * lb * F[2])
            _, Fb_, _, _ = _path_forces(tab, np.array([c]), np.array([h]), np.array([math.radians(psi)]), la, lb)
            scale = max(abs(fem[0]), 0.02 * J2)
            inside = bool(c < c_lo)
            worst[inside] = max(worst[inside], abs(Fb_[0, 0] - fem[0]) / scale)
            n += 1
    assert n >= 30
    assert worst[True] < 0.05
    assert worst[False] < 0.10


def test_far_field_is_the_point_dipole_law(tab):
    """At 100-300 mm the law equals two point dipoles of the FEM moment at the SEP centres."""
    from donuts_mj.magnets.law import _pair_force

    m = tab.moment_Am2
    for dist_mm in (200.0, 400.0):
        for ang in (0.0, 0.7):
            pa = np.array([[0.0, 0.0]])
            na = np.array([[1.0, 0.0]])
            pb = np.array([[dist_mm * 1e-3 * math.cos(ang), dist_mm * 1e-3 * math.sin(ang)]])
            nb = np.array([[-math.cos(ang + 0.3), -math.sin(ang + 0.3)]])
            _, Fb, _, _ = law.pair_forces(tab, pa, na, np.array([1.0]), pb, nb, np.array([-1.0]))
            ca = pa - tab.centre_depth_mm * 1e-3 * na
            cb = pb - tab.centre_depth_mm * 1e-3 * nb
            r = cb - ca
            dist = np.linalg.norm(r, axis=1)
            if tab.moment_axis == 0:
                ref = _pair_force(r / dist[:, None], dist, m * na, -m * nb)
            else:  # vertical moments (+m, -m) side by side: U = mu0 ma mb / (4 pi r^3)
                ref = -3 * law.MU0 * m * m / (4 * math.pi * dist[:, None] ** 4) * (r / dist[:, None])
            np.testing.assert_allclose(Fb, ref, rtol=0.01, atol=1e-3 * np.abs(ref).max())


def test_torque_is_smooth_across_alignment(tab):
    """Tilting one face of a touching pair about fixed face points: the torque grows from 0 in
    proportion to the tilt and changes sign with it. (With a table coordinate whose reference
    distance had a corner at alignment it jumped to 0.56 mN m within 0.1 deg, and a bonded pair
    rested on one cap edge: docs/sep_model.md 7.1.)"""
    pa, na, pb, nb = pair_placement(0.0, 0.0, 0.0, tab.mounting)
    tilts = np.radians([-1.0, -0.1, 0.1, 1.0])
    cos, sin = np.cos(tilts), np.sin(tilts)
    nbs = np.c_[nb[0] * cos - nb[1] * sin, nb[0] * sin + nb[1] * cos]
    P = len(tilts)
    _, _, _, tb = law.pair_forces(
        tab, np.tile(pa * 1e-3, (P, 1)), np.tile(na, (P, 1)), np.ones(P), np.tile(pb * 1e-3, (P, 1)), nbs, -np.ones(P)
    )
    assert tb[0] == pytest.approx(-tb[3], rel=1e-6) and tb[1] == pytest.approx(-tb[2], rel=1e-6)
    assert abs(tb[2]) < 1e-4  # N m at 0.1 deg
    assert abs(tb[2]) < 0.2 * abs(tb[3])  # about proportional to the tilt

"""The SEP pair law from the FEM tables: forces and z-torques between two SEPs of different modules.

Pure numpy (no NGSolve, no MuJoCo). Derivation and the exact formula: docs/sep_model.md section 6.5.

Energy of a pair (joule) at levels la, lb in [-1, 1], J = J_full (CALIBRATED, per mounting):

    U = J^2 [ la lb (P(pose) + w X(c, h, psi))
            + la^2 (I_ab(pose) + w S(c, h, psi))
            + lb^2 (I_ba(pose) + w S(c, h, -psi)) ]

* P: the pole model, charges +-q at +-l/2 about each SEP centre (q l = the FEM moment at 1 T,
  l fitted to the FEM field; softened by ``soft_mm``): far field = point dipoles.
* I_ab: induced energy of b (polarisability tensor alpha from FEM) in a's pole field,
  -mu0/2 H^T A_b H at b's centre (1/r^6: the OFF SEP's attraction far away).
* X, S: FEM residuals (FEM energy minus P resp. I): cubic Hermite in c (nodal values and the FEM
  force as nodal derivative), tensor B-splines in (h, psi); c = s - s_ref(psi) the clearance
  along the bisector. Below c = 0 (faces pressed through each other) the residual continues
  linearly in c (C1).
* w(c, h, psi) = S5((c_hi - c)/(c_hi - c_lo)) S5((h_hi - |h|)/(h_hi - h_lo)) S5((psi_hi - |psi|)/(psi_hi - psi_lo)),
  S5 the C2 smoothstep. The residual is tabulated with zero nodes padded beyond the FEM grid
  (|h| = 2 h_max, |psi| = 1.5 psi_max: an assumption, the residual decays there), and w falls from
  1 at the last FEM node to 0 at the padded node: pure pole + induced model further out.

Forces are minus the gradient of U, so they come from a potential; the table part is evaluated in
relative coordinates (s, h, psi) and mapped to forces with the exact Jacobian, the model part in
Cartesian form, both pairwise: Newton's third law (forces and torques) holds to rounding.

Two entry points: :func:`pair_forces` (numpy, vectorised over P pairs) and
:func:`pair_forces_scalar` (one pair, plain loops over the table arrays, math only: the reference
for a numba / C port). Both take positions in metres and return N and N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from donuts_mj.magnetics.geometry import DEFAULT_MOUNTING, MOUNTINGS, SREF_A_MM, SREF_B_MM

MU0 = 4e-7 * math.pi
#: N, steel-plate pull of a fully charged SEP at J = J_full: the calibration target of every
#: shipped table (paper 3.1, Fig. 3A: 1.11 N; ``studies.calibrate_J``). The simulator scales a
#: table's pair energy by ``pull_at_contact_N / PLATE_PULL_N`` (``SEPParams.table_strength``).
PLATE_PULL_N = 1.11


@dataclass(frozen=True)
class SEPTable:
    """Arrays of the table law for one mounting (all lengths mm, angles rad, energies J at J = 1 T).

    Attributes:
        mounting: "radial" or "axial".
        J_full_T: T, CALIBRATED rod polarisation of a fully charged SEP (1.11 N plate pull).
        q_Am: A m, pole strength at J = 1 T (q l = moment).
        pole_spacing_mm, centre_depth_mm: pole model geometry (charges at centre +- l/2 along
            the moment; centre at depth d behind the face).
        moment_axis: 0 = along the face normal (radial), 1 = along z (axial).
        alpha_m3: (3,) polarisability of an SEP in its frame (normal, tangent, z), m^3.
        soft_mm: softening length of the pole and induced terms.
        face_width_mm: face width w of s_ref(psi) = sqrt((w sin(psi/2))^2 + a^2) + b (geometry.s_ref_mm).
        c_nodes: (n_c,) clearance nodes; along c the residual is a cubic Hermite interpolant of its
            nodal values V and c-derivatives D (the FEM force itself, J/mm).
        t_h, t_psi, k_h, k_psi: knot vectors and degrees of the B-splines in h and psi.
        self_V, self_D, cross_V, cross_D: (n_c, n_h', n_psi') B-spline coefficients in (h, psi), per
            c node, of the residual values (J) and c-derivatives (J/mm) of S and X.
        blend: (c_lo, c_hi, h_lo, h_hi, psi_lo, psi_hi).
    """

    mounting: str
    J_full_T: float
    q_Am: float
    pole_spacing_mm: float
    centre_depth_mm: float
    moment_axis: int
    alpha_m3: np.ndarray
    soft_mm: float
    face_width_mm: float
    c_nodes: np.ndarray
    t_h: np.ndarray
    t_psi: np.ndarray
    k_h: int
    k_psi: int
    self_V: np.ndarray
    self_D: np.ndarray
    cross_V: np.ndarray
    cross_D: np.ndarray
    blend: np.ndarray

    @property
    def moment_Am2(self) -> float:
        """A m^2, far-field moment of a fully charged SEP (q l J_full)."""
        return self.q_Am * self.pole_spacing_mm * 1e-3 * self.J_full_T

    def as_arrays(self) -> dict:
        """Everything as plain numpy arrays / floats (the argument list of the scalar kernel)."""
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


TABLE_FIELDS = tuple(SEPTable.__dataclass_fields__)


def table_from_npz(data) -> SEPTable:
    kw: dict[str, Any] = {}
    for f in TABLE_FIELDS:
        v = data[f]
        if f == "mounting":
            kw[f] = str(v)
        elif f in ("moment_axis", "k_h", "k_psi"):
            kw[f] = int(v)
        elif np.ndim(v) == 0:
            kw[f] = float(v)
        else:
            kw[f] = np.asarray(v, dtype=float)
    return SEPTable(**kw)


def residual_reach_mm(tab: SEPTable) -> float:
    """mm, largest face-to-face distance at which the FEM residual (the table part) can act.

    The blend weight is 0 beyond c = c_hi, |h| = h_hi or |psi| = psi_hi; s = c + s_ref(psi) <=
    c_hi + s_ref(psi_hi). Beyond this distance the law is the pole + induced model alone.
    """
    c_hi, h_hi, p_hi = tab.blend[1], tab.blend[3], tab.blend[5]
    s_max = c_hi + math.sqrt((tab.face_width_mm * math.sin(p_hi / 2)) ** 2 + SREF_A_MM**2) + SREF_B_MM
    return math.hypot(s_max, h_hi)


def table_path(mounting: str = DEFAULT_MOUNTING):
    return resources.files("donuts_mj.magnetics") / "data" / f"sep_table_{mounting}.npz"


def load_table(mounting: str = DEFAULT_MOUNTING, path=None) -> SEPTable:
    """The shipped table of ``mounting`` (package data) or the npz at ``path``."""
    from donuts_core.errors import DonutsError

    if path is None:
        if mounting not in MOUNTINGS:
            raise DonutsError(f"unknown mounting {mounting!r}; choose one of {', '.join(MOUNTINGS)}")
        path = table_path(mounting)
        if not path.is_file():
            raise DonutsError(f"no shipped SEP table for mounting {mounting!r} ({path.name})")
    with np.load(path, allow_pickle=False) as data:
        return table_from_npz(data)


# ---------------------------------------------------------------------------------------------
# Smoothstep and B-spline basis (vectorised)


def _smooth5(x):
    """C2 smoothstep: 0 below 0, 1 above 1, 6x^5 - 15x^4 + 10x^3 between; and its derivative."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10), 30 * x * x * (x - 1) ** 2


def _basis(t: np.ndarray, k: int, x: np.ndarray):
    """B-spline basis of degree k at x (P,): span index (P,), values N (P, k+1), derivatives dN."""
    n = len(t) - k - 1
    outside = (x < t[k]) | (x > t[n])  # beyond the outer nodes: constant continuation
    x = np.clip(x, t[k], t[n])
    span = np.clip(np.searchsorted(t, x, side="right") - 1, k, n - 1)
    P = len(x)
    # Cox-de Boor triangle; N[:, j] = N_{span-k+j}; keep degree k-1 values for the derivative
    N = np.zeros((P, k + 1))
    N[:, 0] = 1.0
    left = np.zeros((P, k + 1))
    right = np.zeros((P, k + 1))
    Nkm1 = N.copy()
    for j in range(1, k + 1):
        left[:, j] = x - t[span + 1 - j]
        right[:, j] = t[span + j] - x
        saved = np.zeros(P)
        if j == k:
            Nkm1 = N.copy()
        for r in range(j):
            den = right[:, r + 1] + left[:, j - r]
            temp = np.where(den > 0, N[:, r] / np.where(den > 0, den, 1.0), 0.0)
            N[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        N[:, j] = saved
    dN = np.zeros((P, k + 1))
    if k >= 1:
        # N'_{i,k} = k [N_{i,k-1}/(t_{i+k}-t_i) - N_{i+1,k-1}/(t_{i+k+1}-t_{i+1})], i = span-k+j
        for j in range(k + 1):
            i = span - k + j
            a = np.zeros(P)
            if j >= 1:  # N_{i,k-1} is Nkm1[:, j-1]
                d = t[i + k] - t[i]
                a += np.where(d > 0, Nkm1[:, j - 1] / np.where(d > 0, d, 1.0), 0.0)
            if j <= k - 1:  # N_{i+1,k-1} is Nkm1[:, j]
                d = t[i + k + 1] - t[i + 1]
                a -= np.where(d > 0, Nkm1[:, j] / np.where(d > 0, d, 1.0), 0.0)
            dN[:, j] = k * a
    dN[outside] = 0.0
    return span, N, dN


def _hermite(c_nodes, c):
    """Interval index i (P,), width (P,), Hermite basis h00, h10, h01, h11 and their d/dt at c."""
    n = len(c_nodes)
    c = np.clip(c, c_nodes[0], c_nodes[-1])
    i = np.clip(np.searchsorted(c_nodes, c, side="right") - 1, 0, n - 2)
    dc = c_nodes[i + 1] - c_nodes[i]
    t = (c - c_nodes[i]) / dc
    t2, t3 = t * t, t * t * t
    H = np.stack([2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2], axis=1)
    dH = np.stack([6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t], axis=1)
    return i, dc, H, dH


def _tensor_eval(tab: SEPTable, coef_V: np.ndarray, coef_D: np.ndarray, c, h, psi):
    """Value and derivatives (d/dc, d/dh, d/dpsi, d2/dc dh, d2/dc dpsi) of a residual term.

    Along c: cubic Hermite between the two bracketing nodes from the nodal values V and
    c-derivatives D; each nodal V, D is a 2D tensor B-spline in (h, psi).
    """
    i, dc, H, dH = _hermite(tab.c_nodes, c)
    sh, Nh, dNh = _basis(tab.t_h, tab.k_h, h)
    sp, Np, dNp = _basis(tab.t_psi, tab.k_psi, psi)
    ih = sh[:, None] - tab.k_h + np.arange(tab.k_h + 1)[None, :]
    ip = sp[:, None] - tab.k_psi + np.arange(tab.k_psi + 1)[None, :]
    nodal = []  # for node i and i+1: V, V_h, V_psi, D, D_h, D_psi
    for node in (i, i + 1):
        row = []
        for coef in (coef_V, coef_D):
            block = coef[node[:, None, None], ih[:, :, None], ip[:, None, :]]
            row.append(
                (
                    np.einsum("pbg,pb,pg->p", block, Nh, Np),
                    np.einsum("pbg,pb,pg->p", block, dNh, Np),
                    np.einsum("pbg,pb,pg->p", block, Nh, dNp),
                )
            )
        nodal.append(row)
    (V0, D0), (V1, D1) = nodal

    def comb(Hb, m):
        return Hb[:, 0] * V0[m] + Hb[:, 1] * dc * D0[m] + Hb[:, 2] * V1[m] + Hb[:, 3] * dc * D1[m]

    v, vh, vp = comb(H, 0), comb(H, 1), comb(H, 2)
    vc, vch, vcp = comb(dH, 0) / dc, comb(dH, 1) / dc, comb(dH, 2) / dc
    return v, vc, vh, vp, vch, vcp


# ---------------------------------------------------------------------------------------------
# Model part (pole charges + induced dipole), Cartesian, vectorised


def _frames(n):
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    return t


def _charges(tab: SEPTable, p_mm, n):
    """Charge positions (P, 2, 3) mm (north first) and the SEP centres (P, 3) mm."""
    P = len(p_mm)
    centre = np.zeros((P, 3))
    centre[:, :2] = p_mm - tab.centre_depth_mm * n
    d = np.zeros((P, 3))
    if tab.moment_axis == 0:
        d[:, :2] = n
    else:
        d[:, 2] = 1.0
    half = 0.5 * tab.pole_spacing_mm
    pos = np.stack([centre + half * d, centre - half * d], axis=1)
    return pos, centre


def _model(tab: SEPTable, pa, na, la, pb, nb, lb):
    """Energy (J) and forces/torques (N, N m about the face points) of the pole + induced model."""
    P = len(pa)
    sign = np.array([1.0, -1.0])
    ra, Ca = _charges(tab, pa, na)
    rb, Cb = _charges(tab, pb, nb)
    a2 = tab.soft_mm**2
    J2 = tab.J_full_T**2
    k = MU0 / (4 * math.pi)
    q = tab.q_Am
    U = np.zeros(P)
    Fb = np.zeros((P, 3))
    tb = np.zeros(P)
    ta = np.zeros(P)
    # pole-pole, la lb term
    for i in range(2):
        for j in range(2):
            d = (rb[:, j] - ra[:, i]) * 1e-3  # m
            D2 = np.sum(d * d, axis=1) + a2 * 1e-6
            D = np.sqrt(D2)
            qq = sign[i] * sign[j] * q * q * la * lb * J2
            U += k * qq / D
            f = (k * qq / (D2 * D))[:, None] * d  # on b's charge j
            Fb += f
            tb += _cross2(rb[:, j, :2] - pb, f[:, :2]) * 1e-3
            ta -= _cross2(ra[:, i, :2] - pa, f[:, :2]) * 1e-3
    # induced: a magnetises b (la^2), b magnetises a (lb^2)
    passes = ((ra, la, Cb, nb, pb, pa, True), (rb, lb, Ca, na, pa, pb, False))
    for src_r, src_l, dst_C, dst_n, dst_p, src_p, to_b in passes:
        H = np.zeros((P, 3))
        G = np.zeros((P, 3, 3))
        Gi = []
        for i in range(2):
            d = (dst_C - src_r[:, i]) * 1e-3
            D2 = np.sum(d * d, axis=1) + a2 * 1e-6
            D = np.sqrt(D2)
            qi = sign[i] * q * src_l * tab.J_full_T / (4 * math.pi)
            H += (qi / (D2 * D))[:, None] * d
            outer = d[:, :, None] * d[:, None, :] / D2[:, None, None]
            gi = (qi / (D2 * D))[:, None, None] * (np.eye(3)[None] - 3 * outer)
            G += gi
            Gi.append(gi)
        A = _alpha_world(tab, dst_n)
        AH = np.einsum("pkl,pl->pk", A, H)
        U += -0.5 * MU0 * np.sum(H * AH, axis=1)
        F_dst = MU0 * np.einsum("pkl,pk->pl", G, AH)  # force on the polarised SEP
        tau_dst = MU0 * (AH[:, 0] * H[:, 1] - AH[:, 1] * H[:, 0]) + _cross2(dst_C[:, :2] - dst_p, F_dst[:, :2]) * 1e-3
        tau_src = np.zeros(P)
        for i in range(2):
            Fi = -MU0 * np.einsum("pkl,pk->pl", Gi[i], AH)
            tau_src += _cross2(src_r[:, i, :2] - src_p, Fi[:, :2]) * 1e-3
        if to_b:
            Fb += F_dst
            tb += tau_dst
            ta += tau_src
        else:
            Fb -= F_dst
            ta += tau_dst
            tb += tau_src
    return U, Fb[:, :2].copy(), ta, tb


def _cross2(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _alpha_world(tab: SEPTable, n):
    """(P, 3, 3) polarisability tensors in the world frame: R diag(alpha) R^T, R = [n, t, z]."""
    P = len(n)
    R = np.zeros((P, 3, 3))
    R[:, :2, 0] = n
    R[:, :2, 1] = _frames(n)
    R[:, 2, 2] = 1.0
    return np.einsum("pik,k,pjk->pij", R, tab.alpha_m3, R)


# ---------------------------------------------------------------------------------------------
# Relative coordinates and the table part


def relative_coords(pa_mm, na, pb_mm, nb, width_mm: float):
    """Bisector-frame coordinates: s, h (mm), psi (rad), c = s - s_ref(psi), n_m, t_m, ds_ref/dpsi."""
    nm = na - nb
    norm = np.sqrt(np.sum(nm * nm, axis=1))
    ok = norm > 1e-9
    nm = nm / np.where(ok, norm, 1.0)[:, None]
    tm = _frames(nm)
    d = pb_mm - pa_mm
    s = np.sum(d * nm, axis=1)
    h = np.sum(d * tm, axis=1)
    mb = -nb
    psi = np.arctan2(na[:, 0] * mb[:, 1] - na[:, 1] * mb[:, 0], np.sum(na * mb, axis=1))
    ws = width_mm * np.sin(psi / 2)
    root = np.sqrt(ws * ws + SREF_A_MM**2)
    s_ref = root + SREF_B_MM
    ds_ref = ws * width_mm * np.cos(psi / 2) / (2 * root)
    return s, h, psi, s - s_ref, nm, tm, ds_ref, ok


def _table_part(tab: SEPTable, pa_mm, na, la, pb_mm, nb, lb):
    P = len(pa_mm)
    s, h, psi, c, nm, tm, ds_ref, ok = relative_coords(pa_mm, na, pb_mm, nb, tab.face_width_mm)
    c_lo, c_hi, h_lo, h_hi, p_lo, p_hi = tab.blend
    wc, dwc = _smooth5((c_hi - c) / (c_hi - c_lo))
    wh, dwh = _smooth5((h_hi - np.abs(h)) / (h_hi - h_lo))
    wp, dwp = _smooth5((p_hi - np.abs(psi)) / (p_hi - p_lo))
    w = wc * wh * wp
    active = ok & (w > 0)
    U = np.zeros(P)
    Fb = np.zeros((P, 2))
    tb = np.zeros(P)
    if not np.any(active):
        return U, -Fb, np.zeros(P), Fb, tb
    idx = np.nonzero(active)[0]
    cc, hh, pp = c[idx], h[idx], psi[idx]
    cq = np.maximum(cc, 0.0)
    ext = cc - cq  # <= 0 beyond contact: linear continuation in c
    J2 = tab.J_full_T**2
    G = np.zeros((len(idx), 4))  # value, d/dc, d/dh, d/dpsi of the level-weighted residual
    for cV, cD, sgn, weight in (
        (tab.cross_V, tab.cross_D, 1.0, la[idx] * lb[idx]),
        (tab.self_V, tab.self_D, 1.0, la[idx] ** 2),
        (tab.self_V, tab.self_D, -1.0, lb[idx] ** 2),
    ):
        v, vc, vh, vp, vch, vcp = _tensor_eval(tab, cV, cD, cq, hh, sgn * pp)
        G[:, 0] += weight * (v + ext * vc)
        G[:, 1] += weight * vc
        G[:, 2] += weight * (vh + ext * vch)
        G[:, 3] += weight * sgn * (vp + ext * vcp)
    wi = w[idx]
    dw_dc = -dwc[idx] / (c_hi - c_lo) * wh[idx] * wp[idx]
    dw_dh = -dwh[idx] / (h_hi - h_lo) * np.sign(hh) * wc[idx] * wp[idx]
    dw_dp = -dwp[idx] / (p_hi - p_lo) * np.sign(pp) * wc[idx] * wh[idx]
    Uc = J2 * (dw_dc * G[:, 0] + wi * G[:, 1])  # J / mm
    Uh = J2 * (dw_dh * G[:, 0] + wi * G[:, 2])  # J / mm
    Up_c = J2 * (dw_dp * G[:, 0] + wi * G[:, 3])  # J / rad at fixed c
    Us = Uc
    Up = Up_c - Uc * ds_ref[idx]  # at fixed s
    U[idx] = J2 * wi * G[:, 0]
    Fb[idx] = -1e3 * (Us[:, None] * nm[idx] + Uh[:, None] * tm[idx])
    tb[idx] = -(Us * hh / 2 - Uh * s[idx] / 2 + Up)
    d = (pb_mm - pa_mm) * 1e-3
    ta = -tb - _cross2(d, Fb)
    return U, -Fb, ta, Fb, tb


def pair_forces(tab: SEPTable, pos_a_m, n_a, level_a, pos_b_m, n_b, level_b, *, with_energy: bool = False):
    """Forces (N) and z-torques (N m, about each SEP's own face point) for P pairs; vectorised.

    Args:
        tab: the table law (:func:`load_table`).
        pos_a_m, pos_b_m: (P, 2) face-centre positions in metres (planar).
        n_a, n_b: (P, 2) outward unit normals of the faces.
        level_a, level_b: (P,) levels in [-1, 1] (+1 north out for radial, north up for axial).
        with_energy: also return U (P,) in J.
    Returns:
        F_a, F_b (P, 2), tau_a, tau_b (P,) [, U (P,)]. F_a = -F_b and
        tau_a + tau_b + (p_b - p_a) x F_b = 0 to rounding.
    """
    pa = np.asarray(pos_a_m, dtype=float).reshape(-1, 2) * 1e3
    pb = np.asarray(pos_b_m, dtype=float).reshape(-1, 2) * 1e3
    na = np.asarray(n_a, dtype=float).reshape(-1, 2)
    nb = np.asarray(n_b, dtype=float).reshape(-1, 2)
    la = np.broadcast_to(np.asarray(level_a, dtype=float), (len(pa),))
    lb = np.broadcast_to(np.asarray(level_b, dtype=float), (len(pa),))
    U1, Fb1, ta1, tb1 = _model_forces(tab, pa, na, la, pb, nb, lb)
    U2, Fa2, ta2, Fb2, tb2 = _table_part(tab, pa, na, la, pb, nb, lb)
    Fb = Fb1 + Fb2
    out = (-Fb, Fb, ta1 + ta2, tb1 + tb2)
    return out + (U1 + U2,) if with_energy else out


def _model_forces(tab, pa, na, la, pb, nb, lb):
    U, Fb, ta, tb = _model(tab, pa, na, la, pb, nb, lb)
    return U, Fb, ta, tb


def pair_energy(tab: SEPTable, pos_a_m, n_a, level_a, pos_b_m, n_b, level_b):
    """J, pair energy U (P,) of :func:`pair_forces` (forces are its negative gradient)."""
    return pair_forces(tab, pos_a_m, n_a, level_a, pos_b_m, n_b, level_b, with_energy=True)[4]


def aligned_force_N(tab: SEPTable, gap_mm, level_a=1.0, level_b=-1.0):
    """N, force along the line of two aligned facing SEPs at face gap(s), attraction positive."""
    gap = np.atleast_1d(np.asarray(gap_mm, dtype=float))
    P = len(gap)
    pa = np.zeros((P, 2))
    pb = np.stack([gap * 1e-3, np.zeros(P)], axis=1)
    na = np.tile([1.0, 0.0], (P, 1))
    nb = np.tile([-1.0, 0.0], (P, 1))
    _, Fb, _, _ = pair_forces(tab, pa, na, np.full(P, level_a), pb, nb, np.full(P, level_b))
    return -Fb[:, 0]


# ---------------------------------------------------------------------------------------------
# Scalar reference kernel (plain loops, math only): the port target


def _basis_scalar(t, k, x, N, dN, left, right, Nkm1):
    n = t.shape[0] - k - 1
    outside = x < t[k] or x > t[n]  # beyond the outer nodes: constant continuation
    if x < t[k]:
        x = t[k]
    if x > t[n]:
        x = t[n]
    span = k
    while span < n - 1 and t[span + 1] <= x:
        span += 1
    for j in range(k + 1):
        N[j] = 0.0
        Nkm1[j] = 0.0
    N[0] = 1.0
    if k == 0:
        Nkm1[0] = 1.0
    for j in range(1, k + 1):
        left[j] = x - t[span + 1 - j]
        right[j] = t[span + j] - x
        if j == k:
            for r in range(k + 1):
                Nkm1[r] = N[r]
        saved = 0.0
        for r in range(j):
            den = right[r + 1] + left[j - r]
            temp = N[r] / den if den > 0.0 else 0.0
            N[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        N[j] = saved
    for j in range(k + 1):
        i = span - k + j
        a = 0.0
        if k >= 1:
            if j >= 1:
                d = t[i + k] - t[i]
                if d > 0.0:
                    a += Nkm1[j - 1] / d
            if j <= k - 1:
                d = t[i + k + 1] - t[i + 1]
                if d > 0.0:
                    a -= Nkm1[j] / d
        dN[j] = 0.0 if outside else k * a
    return span


def _tensor_scalar(cV, cD, c_nodes, t_h, k_h, t_p, k_p, c, h, p, out):
    """out[0:6] = value, d/dc, d/dh, d/dpsi, d2/dcdh, d2/dcdpsi (Hermite in c, B-splines in h, psi)."""
    n = c_nodes.shape[0]
    if c < c_nodes[0]:
        c = c_nodes[0]
    if c > c_nodes[n - 1]:
        c = c_nodes[n - 1]
    i = 0
    while i < n - 2 and c_nodes[i + 1] <= c:
        i += 1
    dc = c_nodes[i + 1] - c_nodes[i]
    t = (c - c_nodes[i]) / dc
    t2 = t * t
    t3 = t2 * t
    H = (2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2)
    dH = (6 * t2 - 6 * t, 3 * t2 - 4 * t + 1, -6 * t2 + 6 * t, 3 * t2 - 2 * t)
    Nh = np.zeros(4)
    dNh = np.zeros(4)
    Np_ = np.zeros(4)
    dNp = np.zeros(4)
    left = np.zeros(4)
    right = np.zeros(4)
    tmp = np.zeros(4)
    sh = _basis_scalar(t_h, k_h, h, Nh, dNh, left, right, tmp)
    sp = _basis_scalar(t_p, k_p, p, Np_, dNp, left, right, tmp)
    nod = np.zeros((2, 2, 3))  # node (i, i+1), (V, D), (value, d/dh, d/dpsi)
    for a in range(2):
        for q in range(2):
            coef = cV if q == 0 else cD
            for b in range(k_h + 1):
                for g in range(k_p + 1):
                    C = coef[i + a, sh - k_h + b, sp - k_p + g]
                    nod[a, q, 0] += C * Nh[b] * Np_[g]
                    nod[a, q, 1] += C * dNh[b] * Np_[g]
                    nod[a, q, 2] += C * Nh[b] * dNp[g]
    for m in range(3):
        v = H[0] * nod[0, 0, m] + H[1] * dc * nod[0, 1, m] + H[2] * nod[1, 0, m] + H[3] * dc * nod[1, 1, m]
        vc = (dH[0] * nod[0, 0, m] + dH[1] * dc * nod[0, 1, m] + dH[2] * nod[1, 0, m] + dH[3] * dc * nod[1, 1, m]) / dc
        if m == 0:
            out[0] = v
            out[1] = vc
        elif m == 1:
            out[2] = v
            out[4] = vc
        else:
            out[3] = v
            out[5] = vc


def _smooth5_scalar(x):
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0), 30.0 * x * x * (x - 1.0) * (x - 1.0)


def pair_forces_scalar(
    J_full_T,
    q_Am,
    pole_spacing_mm,
    centre_depth_mm,
    moment_axis,
    alpha_m3,
    soft_mm,
    face_width_mm,
    c_nodes,
    t_h,
    t_psi,
    k_h,
    k_psi,
    self_V,
    self_D,
    cross_V,
    cross_D,
    blend,
    pax,
    pay,
    nax,
    nay,
    la,
    pbx,
    pby,
    nbx,
    nby,
    lb,
    out,
):
    """One pair, the same law as :func:`pair_forces`, in plain loops (the numba / C port target).

    Positions in metres, normals unit, levels in [-1, 1]. Writes
    out[0:6] = F_a (x, y) N, F_b (x, y) N, tau_a, tau_b (N m about the face points); returns U (J).
    """
    k = MU0 / (4.0 * math.pi)
    J2 = J_full_T * J_full_T
    a2 = soft_mm * soft_mm * 1e-6
    # SEP centres and charges (m)
    ca = (pax - centre_depth_mm * 1e-3 * nax, pay - centre_depth_mm * 1e-3 * nay, 0.0)
    cb = (pbx - centre_depth_mm * 1e-3 * nbx, pby - centre_depth_mm * 1e-3 * nby, 0.0)
    half = 0.5 * pole_spacing_mm * 1e-3
    if moment_axis == 0:
        da = (nax, nay, 0.0)
        db = (nbx, nby, 0.0)
    else:
        da = (0.0, 0.0, 1.0)
        db = (0.0, 0.0, 1.0)
    ra = np.zeros((2, 3))
    rb = np.zeros((2, 3))
    for m in range(3):
        ra[0, m] = ca[m] + half * da[m]
        ra[1, m] = ca[m] - half * da[m]
        rb[0, m] = cb[m] + half * db[m]
        rb[1, m] = cb[m] - half * db[m]
    sgn = (1.0, -1.0)
    U = 0.0
    fbx = 0.0
    fby = 0.0
    tau_a = 0.0
    tau_b = 0.0
    for i in range(2):
        for j in range(2):
            dx = rb[j, 0] - ra[i, 0]
            dy = rb[j, 1] - ra[i, 1]
            dz = rb[j, 2] - ra[i, 2]
            D2 = dx * dx + dy * dy + dz * dz + a2
            D = math.sqrt(D2)
            qq = sgn[i] * sgn[j] * q_Am * q_Am * la * lb * J2
            U += k * qq / D
            f = k * qq / (D2 * D)
            fx, fy = f * dx, f * dy
            fbx += fx
            fby += fy
            tau_b += (rb[j, 0] - pbx) * fy - (rb[j, 1] - pby) * fx
            tau_a -= (ra[i, 0] - pax) * fy - (ra[i, 1] - pay) * fx
    # induced terms
    for pass_ in range(2):
        if pass_ == 0:
            src, lsrc, C, nx, ny, px, py, spx, spy = ra, la, cb, nbx, nby, pbx, pby, pax, pay
        else:
            src, lsrc, C, nx, ny, px, py, spx, spy = rb, lb, ca, nax, nay, pax, pay, pbx, pby
        H = [0.0, 0.0, 0.0]
        G = np.zeros((2, 3, 3))
        for i in range(2):
            d = (C[0] - src[i, 0], C[1] - src[i, 1], C[2] - src[i, 2])
            D2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + a2
            D = math.sqrt(D2)
            qi = sgn[i] * q_Am * lsrc * J_full_T / (4.0 * math.pi)
            for r in range(3):
                H[r] += qi / (D2 * D) * d[r]
                for s_ in range(3):
                    G[i, r, s_] = qi / (D2 * D) * ((1.0 if r == s_ else 0.0) - 3.0 * d[r] * d[s_] / D2)
        # A = R diag(alpha) R^T, R = [n, t, z]
        Rm = ((nx, -ny, 0.0), (ny, nx, 0.0), (0.0, 0.0, 1.0))
        AH = [0.0, 0.0, 0.0]
        for r in range(3):
            for s_ in range(3):
                Ars = 0.0
                for m in range(3):
                    Ars += Rm[r][m] * alpha_m3[m] * Rm[s_][m]
                AH[r] += Ars * H[s_]
        U += -0.5 * MU0 * (H[0] * AH[0] + H[1] * AH[1] + H[2] * AH[2])
        Fd = [0.0, 0.0]
        tau_src = 0.0
        for i in range(2):
            Fi = [0.0, 0.0]
            for ll in range(2):
                acc = 0.0
                for r in range(3):
                    acc += G[i, r, ll] * AH[r]
                Fd[ll] += MU0 * acc
                Fi[ll] = -MU0 * acc
            tau_src += (src[i, 0] - spx) * Fi[1] - (src[i, 1] - spy) * Fi[0]
        tau_d = MU0 * (AH[0] * H[1] - AH[1] * H[0]) + (C[0] - px) * Fd[1] - (C[1] - py) * Fd[0]
        if pass_ == 0:
            fbx += Fd[0]
            fby += Fd[1]
            tau_b += tau_d
            tau_a += tau_src
        else:
            fbx -= Fd[0]
            fby -= Fd[1]
            tau_a += tau_d
            tau_b += tau_src
    # table part in relative coordinates (mm)
    pa0, pa1, pb0, pb1 = pax * 1e3, pay * 1e3, pbx * 1e3, pby * 1e3
    mx, my = nax - nbx, nay - nby
    norm = math.sqrt(mx * mx + my * my)
    if norm > 1e-9:
        mx /= norm
        my /= norm
        tx, ty = -my, mx
        dx, dy = pb0 - pa0, pb1 - pa1
        s = dx * mx + dy * my
        h = dx * tx + dy * ty
        psi = math.atan2(nax * (-nby) - nay * (-nbx), nax * (-nbx) + nay * (-nby))
        ws = face_width_mm * math.sin(psi / 2)
        root = math.sqrt(ws * ws + SREF_A_MM * SREF_A_MM)
        c = s - root - SREF_B_MM
        ds_ref = ws * face_width_mm * math.cos(psi / 2) / (2.0 * root)
        c_lo, c_hi, h_lo, h_hi, p_lo, p_hi = blend[0], blend[1], blend[2], blend[3], blend[4], blend[5]
        wc, dwc = _smooth5_scalar((c_hi - c) / (c_hi - c_lo))
        wh, dwh = _smooth5_scalar((h_hi - abs(h)) / (h_hi - h_lo))
        wp, dwp = _smooth5_scalar((p_hi - abs(psi)) / (p_hi - p_lo))
        w = wc * wh * wp
        if w > 0.0:
            cq = c if c > 0.0 else 0.0
            ext = c - cq
            Gv = [0.0, 0.0, 0.0, 0.0]
            ev = np.zeros(6)
            for term in range(3):
                if term == 0:
                    cV, cD, sg, weight = cross_V, cross_D, 1.0, la * lb
                elif term == 1:
                    cV, cD, sg, weight = self_V, self_D, 1.0, la * la
                else:
                    cV, cD, sg, weight = self_V, self_D, -1.0, lb * lb
                _tensor_scalar(cV, cD, c_nodes, t_h, k_h, t_psi, k_psi, cq, h, sg * psi, ev)
                Gv[0] += weight * (ev[0] + ext * ev[1])
                Gv[1] += weight * ev[1]
                Gv[2] += weight * (ev[2] + ext * ev[4])
                Gv[3] += weight * sg * (ev[3] + ext * ev[5])
            sh_ = 1.0 if h > 0 else (-1.0 if h < 0 else 0.0)
            sp_ = 1.0 if psi > 0 else (-1.0 if psi < 0 else 0.0)
            dw_dc = -dwc / (c_hi - c_lo) * wh * wp
            dw_dh = -dwh / (h_hi - h_lo) * sh_ * wc * wp
            dw_dp = -dwp / (p_hi - p_lo) * sp_ * wc * wh
            Uc = J2 * (dw_dc * Gv[0] + w * Gv[1])
            Uh = J2 * (dw_dh * Gv[0] + w * Gv[2])
            Up = J2 * (dw_dp * Gv[0] + w * Gv[3]) - Uc * ds_ref
            U += J2 * w * Gv[0]
            gx = -1e3 * (Uc * mx + Uh * tx)
            gy = -1e3 * (Uc * my + Uh * ty)
            tb_ = -(Uc * h / 2 - Uh * s / 2 + Up)
            fbx += gx
            fby += gy
            tau_b += tb_
            tau_a += -tb_ - ((dx * 1e-3) * gy - (dy * 1e-3) * gx)
    out[0] = -fbx
    out[1] = -fby
    out[2] = fbx
    out[3] = fby
    out[4] = tau_a
    out[5] = tau_b
    return U

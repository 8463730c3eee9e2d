"""The numba kernels of the magnet path (imported only through ``donuts_mj.magnets._kernels``).

Each repeats, one pair or one row at a time, the numpy code it replaces; see ``_kernels``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def dip_and_moved2(pos, normal, d0, dip0, dip):
    """dip = pos - d0 * normal (written into ``dip``); returns the largest squared distance
    of a dipole point from ``dip0`` (``dip0`` of length 0: returns inf)."""
    m = pos.shape[0]
    worst = 0.0
    for a in range(m):
        x = pos[a, 0] - d0 * normal[a, 0]
        y = pos[a, 1] - d0 * normal[a, 1]
        dip[a, 0] = x
        dip[a, 1] = y
        if dip0.shape[0] == m:
            dx = x - dip0[a, 0]
            dy = y - dip0[a, 1]
            dx *= dx
            dy *= dy
            s = dx + dy
            if s > worst:
                worst = s
    if dip0.shape[0] != m:
        return math.inf
    return worst


@_jit
def pair_sums(dip, normal, pidx2, local, lm, soft, k1, k3, cutoff, rmin, fu, tau, out, rows, dip_rows):
    """Every listed pair's force and torques, summed per taking-part SEP into ``out``.

    Args:
        dip, normal: (M, 2) dipole points (m) and unit normals.
        pidx2: (2P,) global SEP index of pair member i, then of member j.
        local: (2P,) row in ``out`` of the same SEPs.
        lm, soft: (2, P) permanent moment magnitude (A m^2) and soft response (A m^2 / T)
            of member i (row 0) and j (row 1).
        k1, k3: mu0 / 4 pi and 3 mu0 / 4 pi; cutoff, rmin: m.
        fu: (P, 2) scratch, the world force on member j; tau: (2, P) scratch, the torques.
        out: (R, 3) result, x, y force (N) and z torque about the dipole point (N m).
        rows: (R,) global index of the result rows; dip_rows: (R, 2) result, dip[rows].
    """
    p = lm.shape[1]
    # a pair surely beyond the cutoff (by more than rounding) adds only zeros: skip its arithmetic
    far2 = cutoff * cutoff * (1.0 + 1e-9)
    for k in range(p):
        a = pidx2[k]
        b = pidx2[p + k]
        rx = dip[b, 0] - dip[a, 0]
        ry = dip[b, 1] - dip[a, 1]
        if rx * rx + ry * ry > far2:
            fu[k, 0] = 0.0
            fu[k, 1] = 0.0
            tau[0, k] = 0.0
            tau[1, k] = 0.0
            continue
        dist = math.hypot(rx, ry)
        # numpy divides the complex r by a real as r * (1 / d) (Smith's rule with a zero
        # imaginary part): the same rounding here
        s = 1.0 / max(dist, 1e-300)
        ux = rx * s
        uy = ry * s
        # moments in the pair frame (u, v = z x u): n * conj(u) scaled by the level moment
        nax = normal[a, 0]
        nay = normal[a, 1]
        nbx = normal[b, 0]
        nby = normal[b, 1]
        z0r = (nax * ux + nay * uy) * lm[0, k]
        z0i = (nay * ux - nax * uy) * lm[0, k]
        z1r = (nbx * ux + nby * uy) * lm[1, k]
        z1i = (nby * ux - nbx * uy) * lm[1, k]
        inv_d = (1.0 if dist < cutoff else 0.0) / max(dist, rmin)
        inv_d3 = inv_d * inv_d * inv_d
        c3 = k1 * inv_d3
        c4 = k3 * (inv_d3 * inv_d)
        # induced moments: soft * c3 * (2 m_u, -m_v) of the other member's permanent moment
        s0 = soft[0, k] * c3
        s1 = soft[1, k] * c3
        i0r = (z1r + z1r) * s0
        i0i = (-z1i) * s0
        i1r = (z0r + z0r) * s1
        i1i = (-z0i) * s1
        t0r = z0r + i0r
        t0i = z0i + i0i
        t1r = z1r + i1r
        t1i = z1i + i1i
        # f = c4 * (conj(i0 i1 - t0 t1) + (Re i0 Re i1 - Re t0 Re t1))
        pr = (i0r * i1r - i0i * i1i) - (t0r * t1r - t0i * t1i)
        pi = (i0r * i1i + i0i * i1r) - (t0r * t1i + t0i * t1r)
        fr = c4 * (pr + (i0r * i1r - t0r * t1r))
        fi = c4 * (-pi)
        # torques on the permanent moments: -c3 (Im(z T) + Im z Re T), T the other's total
        ta = -(((z0r * t1i + z0i * t1r) + z0i * t1r) * c3)
        tb = -(((z1r * t0i + z1i * t0r) + z1i * t0r) * c3)
        if dist < rmin:  # clamped pair: balance the torques against the true lever arm
            resid = (ta + tb + dist * fi) * 0.5
            ta -= resid
            tb -= resid
        fu[k, 0] = fr * ux - fi * uy
        fu[k, 1] = fr * uy + fi * ux
        tau[0, k] = ta
        tau[1, k] = tb
    out[:, :] = 0.0
    # sums in bincount's order: every member i (force -f), then every member j (+f)
    for k in range(p):
        r = local[k]
        out[r, 0] += -fu[k, 0]
        out[r, 1] += -fu[k, 1]
        out[r, 2] += tau[0, k]
    for k in range(p):
        r = local[p + k]
        out[r, 0] += fu[k, 0]
        out[r, 1] += fu[k, 1]
        out[r, 2] += tau[1, k]
    for q in range(rows.shape[0]):
        dip_rows[q, 0] = dip[rows[q], 0]
        dip_rows[q, 1] = dip[rows[q], 1]


@_jit
def gather_sites(site_xpos, site_xmat, site, pos, normal):
    """pos = site_xpos[site, :2]; normal = site_xmat[site, [0, 3]] (the site x axis)."""
    for a in range(site.shape[0]):
        s = site[a]
        pos[a, 0] = site_xpos[s, 0]
        pos[a, 1] = site_xpos[s, 1]
        normal[a, 0] = site_xmat[s, 0]
        normal[a, 1] = site_xmat[s, 3]


@_jit
def write_wrench(xfrc, body, rows, dip, xipos, force, torque, site, site_xpos, planar, wrench, applied, last_force):
    """Move each force from its dipole point to its body's COM and update ``xfrc`` by the
    difference to the wrench written last time (``wrench``, updated in place)."""
    for q in range(rows.shape[0]):
        bd = body[q]
        fx = force[q, 0]
        fy = force[q, 1]
        ax = dip[q, 0] - xipos[bd, 0]
        ay = dip[q, 1] - xipos[bd, 1]
        w5 = ax * fy - ay * fx + torque[q]
        w3 = 0.0
        w4 = 0.0
        if not planar:
            az = site_xpos[site[rows[q]], 2] - xipos[bd, 2]
            w3 = -az * fy
            w4 = az * fx
        xfrc[bd, 0] += fx - wrench[q, 0]
        xfrc[bd, 1] += fy - wrench[q, 1]
        xfrc[bd, 2] += 0.0 - wrench[q, 2]
        xfrc[bd, 3] += w3 - wrench[q, 3]
        xfrc[bd, 4] += w4 - wrench[q, 4]
        xfrc[bd, 5] += w5 - wrench[q, 5]
        r = rows[q]
        wrench[q, 0] = fx
        wrench[q, 1] = fy
        wrench[q, 2] = 0.0
        wrench[q, 3] = w3
        wrench[q, 4] = w4
        wrench[q, 5] = w5
        for c in range(6):
            applied[r, c] = wrench[q, c]
        last_force[r, 0] = fx
        last_force[r, 1] = fy


@_jit
def state_ok(qvel, limit, qpos, warn_number, fatal, seen):
    """True when every |qvel| <= limit (NaN fails), qpos is finite and no fatal warning
    counter rose above ``seen``."""
    for a in range(qvel.shape[0]):
        if not (abs(qvel[a]) <= limit[a]):
            return False
    for a in range(qpos.shape[0]):
        if not math.isfinite(qpos[a]):
            return False
    for a in range(fatal.shape[0]):
        if warn_number[fatal[a]] > seen[a]:
            return False
    return True


@_jit
def warned(warn_number, fatal, seen):
    """True when a fatal warning counter rose above ``seen``."""
    for a in range(fatal.shape[0]):
        if warn_number[fatal[a]] > seen[a]:
            return True
    return False


def warm_up() -> float:
    """Compile (or load from the cache) every kernel for the argument types the callers pass;
    returns the seconds it took."""
    import time

    t0 = time.perf_counter()
    f2 = np.zeros((2, 2))
    idx = np.array([0, 1], dtype=np.intp)
    dip_and_moved2(f2, f2, 1.0, f2, np.zeros((2, 2)))
    out = np.zeros((2, 3))
    pair_sums(
        f2,
        f2,
        idx,
        idx,
        np.ones((2, 1)),
        np.ones((2, 1)),
        1.0,
        1.0,
        1.0,
        1.0,
        np.zeros((1, 2)),
        np.zeros((2, 1)),
        out,
        idx,
        np.zeros((2, 2)),
    )
    gather_sites(np.zeros((2, 3)), np.zeros((2, 9)), idx, np.zeros((2, 2)), np.zeros((2, 2)))
    write_wrench(
        np.zeros((2, 6)),
        idx,
        idx,
        f2,
        np.zeros((2, 3)),
        out[:, :2],
        out[:, 2],
        idx,
        np.zeros((2, 3)),
        True,
        np.zeros((2, 6)),
        np.zeros((2, 6)),
        np.zeros((2, 2)),
    )
    from donuts_mj.magnets.field import SEPForceField
    from donuts_mj.magnets.law import SEPParams

    table = SEPForceField(np.array([0, 1]), SEPParams(law="table"))  # compiles table_pair_sums
    table(np.array([[0.0, 0.0], [1e-3, 0.0]]), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.0, -1.0]))
    ints = np.zeros(3, dtype=np.int32)
    state_ok(np.zeros(2), np.ones(2), np.zeros(2), ints, idx, ints[:2].copy())
    warned(ints, idx, ints[:2].copy())
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------
# The table law (donuts_mj.magnetics.law.pair_forces_scalar, ported; the C plugin's law_table
# repeats this arithmetic). Scratch array ``scr`` (at least TABLE_SCRATCH doubles) replaces the
# scalar reference's small temporaries, so a pair allocates nothing.

TABLE_SCRATCH = 100  # doubles; out6 of table_pair_sums in the last 6


@_jit
def _bspline_basis(t, k, x, N, dN, left, right, Nkm1):
    """B-spline basis of degree k at x: values N[0:k+1], derivatives dN; returns the span
    (donuts_mj.magnetics.law._basis_scalar, operation by operation)."""
    n = t.shape[0] - k - 1
    outside = x < t[k] or x > t[n]
    x = min(max(x, t[k]), t[n])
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


@_jit
def _smooth5(x):
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0), 30.0 * x * x * (x - 1.0) * (x - 1.0)


@_jit
def _residual(cV, cD, i, dc, H, dH, sh, Nh, dNh, k_h, sp, Np, dNp, k_p, nod, ev):
    """ev[0:6] = value, d/dc, d/dh, d/dpsi, d2/dcdh, d2/dcdpsi of one residual term
    (donuts_mj.magnetics.law._tensor_scalar with the bases computed by the caller)."""
    for z in range(12):
        nod[z] = 0.0
    for a in range(2):
        for q in range(2):
            base = 6 * a + 3 * q
            for b in range(k_h + 1):
                for g in range(k_p + 1):
                    if q == 0:
                        C = cV[i + a, sh - k_h + b, sp - k_p + g]
                    else:
                        C = cD[i + a, sh - k_h + b, sp - k_p + g]
                    nod[base] += C * Nh[b] * Np[g]
                    nod[base + 1] += C * dNh[b] * Np[g]
                    nod[base + 2] += C * Nh[b] * dNp[g]
    for m in range(3):
        v = H[0] * nod[m] + H[1] * dc * nod[3 + m] + H[2] * nod[6 + m] + H[3] * dc * nod[9 + m]
        vc = (dH[0] * nod[m] + dH[1] * dc * nod[3 + m] + dH[2] * nod[6 + m] + dH[3] * dc * nod[9 + m]) / dc
        if m == 0:
            ev[0] = v
            ev[1] = vc
        elif m == 1:
            ev[2] = v
            ev[4] = vc
        else:
            ev[3] = v
            ev[5] = vc


@_jit
def table_pair(
    J_full_T,
    q_Am,
    pole_spacing_mm,
    centre_depth_mm,
    moment_axis,
    alpha_m3,
    soft_mm,
    face_width_mm,
    sref_a_mm,
    sref_b_mm,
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
    scr,
    out,
):
    """One pair of the table law (donuts_mj.magnetics.law.pair_forces_scalar, the same arithmetic).

    Positions m, unit normals, levels (already scaled by the SEP strength). Writes out[0:6] =
    F_a (x, y) N, F_b (x, y) N, tau_a, tau_b (N m about the face points); returns U (J).
    """
    mu0 = 4e-7 * math.pi
    k = mu0 / (4.0 * math.pi)
    J2 = J_full_T * J_full_T
    a2 = soft_mm * soft_mm * 1e-6
    cax = pax - centre_depth_mm * 1e-3 * nax
    cay = pay - centre_depth_mm * 1e-3 * nay
    cbx = pbx - centre_depth_mm * 1e-3 * nbx
    cby = pby - centre_depth_mm * 1e-3 * nby
    half = 0.5 * pole_spacing_mm * 1e-3
    if moment_axis == 0:
        dax, day, daz = nax, nay, 0.0
        dbx, dby, dbz = nbx, nby, 0.0
    else:
        dax, day, daz = 0.0, 0.0, 1.0
        dbx, dby, dbz = 0.0, 0.0, 1.0
    # charges: ra[i] = scr[3 i : 3 i + 3], rb[j] = scr[6 + 3 j : ...] (north first)
    scr[0] = cax + half * dax
    scr[1] = cay + half * day
    scr[2] = 0.0 + half * daz
    scr[3] = cax - half * dax
    scr[4] = cay - half * day
    scr[5] = 0.0 - half * daz
    scr[6] = cbx + half * dbx
    scr[7] = cby + half * dby
    scr[8] = 0.0 + half * dbz
    scr[9] = cbx - half * dbx
    scr[10] = cby - half * dby
    scr[11] = 0.0 - half * dbz
    U = 0.0
    fbx = 0.0
    fby = 0.0
    tau_a = 0.0
    tau_b = 0.0
    for i in range(2):
        si = 1.0 if i == 0 else -1.0
        for j in range(2):
            sj = 1.0 if j == 0 else -1.0
            dx = scr[6 + 3 * j] - scr[3 * i]
            dy = scr[7 + 3 * j] - scr[3 * i + 1]
            dz = scr[8 + 3 * j] - scr[3 * i + 2]
            D2 = dx * dx + dy * dy + dz * dz + a2
            D = math.sqrt(D2)
            qq = si * sj * q_Am * q_Am * la * lb * J2
            U += k * qq / D
            f = k * qq / (D2 * D)
            fx = f * dx
            fy = f * dy
            fbx += fx
            fby += fy
            tau_b += (scr[6 + 3 * j] - pbx) * fy - (scr[7 + 3 * j] - pby) * fx
            tau_a -= (scr[3 * i] - pax) * fy - (scr[3 * i + 1] - pay) * fx
    # induced terms; G (2, 3, 3) in scr[12:30], H in scr[30:33], AH in scr[33:36]
    for pass_ in range(2):
        if pass_ == 0:
            src, lsrc, Cx, Cy, nx, ny, px, py, spx, spy = 0, la, cbx, cby, nbx, nby, pbx, pby, pax, pay
        else:
            src, lsrc, Cx, Cy, nx, ny, px, py, spx, spy = 6, lb, cax, cay, nax, nay, pax, pay, pbx, pby
        scr[30] = 0.0
        scr[31] = 0.0
        scr[32] = 0.0
        for i in range(2):
            si = 1.0 if i == 0 else -1.0
            d0 = Cx - scr[src + 3 * i]
            d1 = Cy - scr[src + 3 * i + 1]
            d2 = 0.0 - scr[src + 3 * i + 2]
            D2 = d0 * d0 + d1 * d1 + d2 * d2 + a2
            D = math.sqrt(D2)
            qi = si * q_Am * lsrc * J_full_T / (4.0 * math.pi)
            scr[36] = d0
            scr[37] = d1
            scr[38] = d2
            for r in range(3):
                scr[30 + r] += qi / (D2 * D) * scr[36 + r]
                for s_ in range(3):
                    scr[12 + 9 * i + 3 * r + s_] = (
                        qi / (D2 * D) * ((1.0 if r == s_ else 0.0) - 3.0 * scr[36 + r] * scr[36 + s_] / D2)
                    )
        # A = R diag(alpha) R^T, R = [n, t, z]
        scr[39] = nx
        scr[40] = -ny
        scr[41] = 0.0
        scr[42] = ny
        scr[43] = nx
        scr[44] = 0.0
        scr[45] = 0.0
        scr[46] = 0.0
        scr[47] = 1.0
        for r in range(3):
            scr[33 + r] = 0.0
        for r in range(3):
            for s_ in range(3):
                Ars = 0.0
                for m in range(3):
                    Ars += scr[39 + 3 * r + m] * alpha_m3[m] * scr[39 + 3 * s_ + m]
                scr[33 + r] += Ars * scr[30 + s_]
        H0, H1, H2 = scr[30], scr[31], scr[32]
        AH0, AH1, AH2 = scr[33], scr[34], scr[35]
        U += -0.5 * mu0 * (H0 * AH0 + H1 * AH1 + H2 * AH2)
        Fd0 = 0.0
        Fd1 = 0.0
        tau_src = 0.0
        for i in range(2):
            Fi0 = 0.0
            Fi1 = 0.0
            for ll in range(2):
                acc = 0.0
                for r in range(3):
                    acc += scr[12 + 9 * i + 3 * r + ll] * scr[33 + r]
                if ll == 0:
                    Fd0 += mu0 * acc
                    Fi0 = -mu0 * acc
                else:
                    Fd1 += mu0 * acc
                    Fi1 = -mu0 * acc
            tau_src += (scr[src + 3 * i] - spx) * Fi1 - (scr[src + 3 * i + 1] - spy) * Fi0
        tau_d = mu0 * (AH0 * H1 - AH1 * H0) + (Cx - px) * Fd1 - (Cy - py) * Fd0
        if pass_ == 0:
            fbx += Fd0
            fby += Fd1
            tau_b += tau_d
            tau_a += tau_src
        else:
            fbx -= Fd0
            fby -= Fd1
            tau_a += tau_d
            tau_b += tau_src
    # table part in relative coordinates (mm)
    pa0 = pax * 1e3
    pa1 = pay * 1e3
    pb0 = pbx * 1e3
    pb1 = pby * 1e3
    mx = nax - nbx
    my = nay - nby
    norm = math.sqrt(mx * mx + my * my)
    if norm > 1e-9:
        mx /= norm
        my /= norm
        tx = -my
        ty = mx
        dx = pb0 - pa0
        dy = pb1 - pa1
        s = dx * mx + dy * my
        h = dx * tx + dy * ty
        psi = math.atan2(nax * (-nby) - nay * (-nbx), nax * (-nbx) + nay * (-nby))
        ws = face_width_mm * math.sin(psi / 2)
        root = math.sqrt(ws * ws + sref_a_mm * sref_a_mm)
        c = s - root - sref_b_mm
        ds_ref = ws * face_width_mm * math.cos(psi / 2) / (2.0 * root)
        c_lo = blend[0]
        c_hi = blend[1]
        h_lo = blend[2]
        h_hi = blend[3]
        p_lo = blend[4]
        p_hi = blend[5]
        wc, dwc = _smooth5((c_hi - c) / (c_hi - c_lo))
        wh, dwh = _smooth5((h_hi - abs(h)) / (h_hi - h_lo))
        wp, dwp = _smooth5((p_hi - abs(psi)) / (p_hi - p_lo))
        w = wc * wh * wp
        if w > 0.0:
            cq = max(c, 0.0)
            ext = c - cq
            # Hermite interval in c (the residual's c nodes)
            n = c_nodes.shape[0]
            cc = min(max(cq, c_nodes[0]), c_nodes[n - 1])
            ic = 0
            while ic < n - 2 and c_nodes[ic + 1] <= cc:
                ic += 1
            dc = c_nodes[ic + 1] - c_nodes[ic]
            t = (cc - c_nodes[ic]) / dc
            t2 = t * t
            t3 = t2 * t
            Hh = scr[48:52]
            dHh = scr[52:56]
            Hh[0] = 2 * t3 - 3 * t2 + 1
            Hh[1] = t3 - 2 * t2 + t
            Hh[2] = -2 * t3 + 3 * t2
            Hh[3] = t3 - t2
            dHh[0] = 6 * t2 - 6 * t
            dHh[1] = 3 * t2 - 4 * t + 1
            dHh[2] = -6 * t2 + 6 * t
            dHh[3] = 3 * t2 - 2 * t
            # bases: h; psi; -psi; temporaries (scr[56:92])
            Nh = scr[56:60]
            dNh = scr[60:64]
            Np = scr[64:68]
            dNp = scr[68:72]
            Nm = scr[72:76]
            dNm = scr[76:80]
            left = scr[80:84]
            right = scr[84:88]
            tmp = scr[88:92]
            sh = _bspline_basis(t_h, k_h, h, Nh, dNh, left, right, tmp)
            sp = _bspline_basis(t_psi, k_psi, psi, Np, dNp, left, right, tmp)
            sm = _bspline_basis(t_psi, k_psi, -psi, Nm, dNm, left, right, tmp)
            nod = scr[0:12]  # (the charges are no longer needed)
            ev = scr[12:18]
            G0 = 0.0
            G1 = 0.0
            G2 = 0.0
            G3 = 0.0
            for term in range(3):
                if term == 0:
                    _residual(cross_V, cross_D, ic, dc, Hh, dHh, sh, Nh, dNh, k_h, sp, Np, dNp, k_psi, nod, ev)
                    sg = 1.0
                    weight = la * lb
                elif term == 1:
                    _residual(self_V, self_D, ic, dc, Hh, dHh, sh, Nh, dNh, k_h, sp, Np, dNp, k_psi, nod, ev)
                    sg = 1.0
                    weight = la * la
                else:
                    _residual(self_V, self_D, ic, dc, Hh, dHh, sh, Nh, dNh, k_h, sm, Nm, dNm, k_psi, nod, ev)
                    sg = -1.0
                    weight = lb * lb
                G0 += weight * (ev[0] + ext * ev[1])
                G1 += weight * ev[1]
                G2 += weight * (ev[2] + ext * ev[4])
                G3 += weight * sg * (ev[3] + ext * ev[5])
            sh_ = 1.0 if h > 0 else (-1.0 if h < 0 else 0.0)
            sp_ = 1.0 if psi > 0 else (-1.0 if psi < 0 else 0.0)
            dw_dc = -dwc / (c_hi - c_lo) * wh * wp
            dw_dh = -dwh / (h_hi - h_lo) * sh_ * wc * wp
            dw_dp = -dwp / (p_hi - p_lo) * sp_ * wc * wh
            Uc = J2 * (dw_dc * G0 + w * G1)
            Uh = J2 * (dw_dh * G0 + w * G2)
            Up = J2 * (dw_dp * G0 + w * G3) - Uc * ds_ref
            U += J2 * w * G0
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


@_jit
def table_pair_sums(
    pos,
    normal,
    pidx2,
    local,
    lev,
    cutoff,
    J_full_T,
    q_Am,
    pole_spacing_mm,
    centre_depth_mm,
    moment_axis,
    alpha_m3,
    soft_mm,
    face_width_mm,
    sref_a_mm,
    sref_b_mm,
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
    fu,
    tau,
    out,
    rows,
    dip_rows,
    scr,
):
    """Every listed pair of the table law within the cutoff, summed per taking-part SEP into ``out``.

    As :func:`pair_sums` (same sums in bincount's order), with ``pos`` the face points (the table
    law's force points), ``lev`` (2, P) the strength-scaled levels of members i and j, and ``fu``
    (P, 2) the world force on member j; ``tau`` (2, P) the torques about the face points.
    """
    p = lev.shape[1]
    far2 = cutoff * cutoff * (1.0 + 1e-9)
    o6 = scr[TABLE_SCRATCH - 6 : TABLE_SCRATCH]
    for kk in range(p):
        a = pidx2[kk]
        b = pidx2[p + kk]
        rx = pos[b, 0] - pos[a, 0]
        ry = pos[b, 1] - pos[a, 1]
        r2 = rx * rx + ry * ry
        if r2 > far2 or not (math.sqrt(r2) < cutoff):
            fu[kk, 0] = 0.0
            fu[kk, 1] = 0.0
            tau[0, kk] = 0.0
            tau[1, kk] = 0.0
            continue
        table_pair(
            J_full_T,
            q_Am,
            pole_spacing_mm,
            centre_depth_mm,
            moment_axis,
            alpha_m3,
            soft_mm,
            face_width_mm,
            sref_a_mm,
            sref_b_mm,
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
            pos[a, 0],
            pos[a, 1],
            normal[a, 0],
            normal[a, 1],
            lev[0, kk],
            pos[b, 0],
            pos[b, 1],
            normal[b, 0],
            normal[b, 1],
            lev[1, kk],
            scr,
            o6,
        )
        fu[kk, 0] = o6[2]
        fu[kk, 1] = o6[3]
        tau[0, kk] = o6[4]
        tau[1, kk] = o6[5]
    out[:, :] = 0.0
    for kk in range(p):
        r = local[kk]
        out[r, 0] += -fu[kk, 0]
        out[r, 1] += -fu[kk, 1]
        out[r, 2] += tau[0, kk]
    for kk in range(p):
        r = local[p + kk]
        out[r, 0] += fu[kk, 0]
        out[r, 1] += fu[kk, 1]
        out[r, 2] += tau[1, kk]
    for q in range(rows.shape[0]):
        dip_rows[q, 0] = pos[rows[q], 0]
        dip_rows[q, 1] = pos[rows[q], 1]

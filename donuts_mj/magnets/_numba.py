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
def write_wrench(xfrc, body, rows, dip, xipos, force, torque, site, site_xpos, planar, wrench,
                 applied, last_force):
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
    pair_sums(f2, f2, idx, idx, np.ones((2, 1)), np.ones((2, 1)), 1.0, 1.0, 1.0, 1.0,
              np.zeros((1, 2)), np.zeros((2, 1)), out, idx, np.zeros((2, 2)))
    gather_sites(np.zeros((2, 3)), np.zeros((2, 9)), idx, np.zeros((2, 2)), np.zeros((2, 2)))
    write_wrench(np.zeros((2, 6)), idx, idx, f2, np.zeros((2, 3)), out[:, :2], out[:, 2], idx,
                 np.zeros((2, 3)), True, np.zeros((2, 6)), np.zeros((2, 6)), np.zeros((2, 2)))
    ints = np.zeros(3, dtype=np.int32)
    state_ok(np.zeros(2), np.ones(2), np.zeros(2), ints, idx, ints[:2].copy())
    warned(ints, idx, ints[:2].copy())
    return time.perf_counter() - t0

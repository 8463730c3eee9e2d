"""The SEP force law as stepping evaluates it: a neighbour list (rebuilt when SEPs move more than a
skin) and one fused pass over the listed pairs, the same law as :func:`donuts_mj.magnets.law.sep_forces`
(which stays the reference), compiled by numba when available."""

from __future__ import annotations

import math

import numpy as np

from donuts_core.errors import DonutsError
from donuts_mj.magnetics import law as table_law
from donuts_mj.magnetics.geometry import SREF_A_MM, SREF_B_MM
from donuts_mj.magnets import _kernels
from donuts_mj.magnets.law import (
    CLAMP_FRACTION,
    MU0,
    SEPParams,
    _cross,
    _pull_factor,
    sep_table,
    table_levels,
)

DEFAULT_SKIN_M = 0.005
# Above this many (on SEP, SEP) candidate tests a rebuild is done in chunks of rows (memory bound).
_BUILD_CHUNK = 1 << 18


class SEPForceField:
    """:func:`sep_forces` for one collective stepped over time, fast (same law, same results).

    What makes it fast, with the force law unchanged:

    * a Verlet neighbour list: the pairs (an on SEP, an SEP of another module) whose dipole points
      lie within ``cutoff_m + skin_m``, rebuilt only when the on/off pattern changes or a dipole
      point has moved more than ``skin_m / 2`` since the last build; between rebuilds every listed
      pair is evaluated and the pairs beyond the cutoff are masked to exactly zero;
    * the per-pair level terms are recomputed only when a level changes;
    * one fused evaluation in each pair's own frame (u along the pair, v = z x u), where the
      dipole field is ``k (2 m_u, -m_v) / r^3`` and the pair force
      ``3k / r^4 (A_v B_v - 2 A_u B_u, A_u B_v + A_v B_u)``: about 60 small numpy calls in all
      instead of several hundred, and one ``bincount`` for the sums.

    Results equal :func:`sep_forces` to rounding (``tests/test_sep.py`` checks this on random
    configurations and along random motions).

    The table law (``params.law == "table"``) uses the same neighbour list with the face points in
    place of the dipole points (its forces act there; ``evaluate``'s "dipole points" are then the
    face points) and evaluates each listed pair within the cutoff with
    ``donuts_mj.magnetics.law``'s law: the numba kernel ``_numba.table_pair_sums`` (a port of
    ``pair_forces_scalar``) or, without numba, ``pair_forces`` itself on the listed pairs.

    Args:
        owner: (M,) module id of every SEP (SEPs of one module do not interact).
        params: SEP parameters.
        skin_m: m, neighbour-list margin (only speed depends on it).
        pull_factor: optional (M,) per-SEP strength as in :func:`sep_forces` (default 1).
    """

    def __init__(self, owner, params: SEPParams, skin_m: float = DEFAULT_SKIN_M, pull_factor=None) -> None:
        self.owner = np.asarray(owner).reshape(-1)
        self.params = params
        if not (skin_m > 0 and math.isfinite(skin_m)):
            raise DonutsError(f"SEPForceField: skin_m must be a finite number > 0 m, got {skin_m!r}")
        self.skin_m = float(skin_m)
        m = len(self.owner)
        self._m = m
        self._pull = None if pull_factor is None else np.ascontiguousarray(_pull_factor(pull_factor, m))
        self._table = params.law == "table"
        self._d0 = 0.0 if self._table else params.falloff_m  # the point where a pair's forces act
        self._cutoff = params.cutoff_m
        self._reach2 = (params.cutoff_m + self.skin_m) ** 2
        self._half_skin2 = (0.5 * self.skin_m) ** 2
        self._rmin = 0.0 if self._table else CLAMP_FRACTION * 2.0 * params.falloff_m
        if self._table:
            tab = sep_table(params.mounting)
            self._tab = tab
            self._tab_args = (
                float(tab.J_full_T),
                float(tab.q_Am),
                float(tab.pole_spacing_mm),
                float(tab.centre_depth_mm),
                int(tab.moment_axis),
                tab.alpha_m3,
                float(tab.soft_mm),
                float(tab.face_width_mm),
                SREF_A_MM,
                SREF_B_MM,
                tab.c_nodes,
                tab.t_h,
                tab.t_psi,
                int(tab.k_h),
                int(tab.k_psi),
                tab.self_V,
                tab.self_D,
                tab.cross_V,
                tab.cross_D,
                tab.blend,
            )
        self._k1 = MU0 / (4.0 * math.pi)
        self._k3 = 3.0 * MU0 / (4.0 * math.pi)
        self._m0 = params.moment_Am2
        self._k_soft = params.polarisability_m3 / MU0
        self._sign = np.array([[-1.0], [1.0]])  # row 0: pair member i (gets -f), row 1: j (gets +f)
        self._level = np.full(m, np.nan)  # levels the per-pair terms were made for
        self._on = np.zeros(m, dtype=bool)
        self._dip0: np.ndarray | None = None  # dipole points at the last build
        #: incremented at every rebuild (the rows of the result change only then)
        self.version = 0
        self.rebuilds = 0
        # compiled per-step kernel (False: the numpy code; tests flip it to compare the two)
        self._kern = _kernels.kernels()
        self._use_kernels = self._kern is not None
        self._dip_buf = np.empty((m, 2))  # dipole points of the current call (kernel path)
        self._no_dip0 = np.empty((0, 2))
        self._scr = np.zeros(100)  # table-law kernel scratch (_numba.TABLE_SCRATCH)
        self._set_pairs(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))

    # -- list ----------------------------------------------------------------------------------
    def _set_pairs(self, i: np.ndarray, j: np.ndarray) -> None:
        p = len(i)
        self._p = p
        pidx2 = np.concatenate([i, j]).astype(np.intp)
        rows, local = np.unique(pidx2, return_inverse=True)
        self.rows = rows  # (R,) SEPs that take part, sorted
        self._pidx2 = pidx2  # (2P,) global SEP index of pair member i, then j
        local = local.reshape(-1).astype(np.intp)
        self._local2 = local  # (2P,) row in the result of pair member i, then j
        self._idx3 = (3 * local.reshape(-1, 1) + np.arange(3).reshape(1, 3)).reshape(-1)
        self._nout = 3 * len(rows)
        self._buf = np.empty((2, p, 3))
        self._fu = np.empty((p, 2))  # kernel scratch: world force on member j
        self._tau = np.empty((2, p))  # kernel scratch: torques of members i and j
        self._level_stale = True  # the per-pair level terms must be remade
        self.version += 1

    def _build(self, dip: np.ndarray) -> None:
        self.rebuilds += 1
        on_idx = np.nonzero(self._on)[0]
        owner = self.owner
        ii, jj = [], []
        if len(on_idx) and self._m > 1:
            every = np.arange(self._m)
            step = max(1, _BUILD_CHUNK // self._m)
            for s in range(0, len(on_idx), step):
                a = on_idx[s : s + step]
                d = dip[None, :, :] - dip[a, None, :]
                close = np.einsum("kmc,kmc->km", d, d) < self._reach2
                close &= owner[None, :] != owner[a, None]
                # a pair of two on SEPs is listed once, from its lower index
                close &= ~(self._on[None, :] & (every[None, :] <= a[:, None]))
                ka, kb = np.nonzero(close)
                ii.append(a[ka])
                jj.append(kb)
        if ii:
            self._set_pairs(np.concatenate(ii), np.concatenate(jj))
        else:
            self._set_pairs(np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))
        self._dip0 = dip.copy()

    def _set_levels(self, level: np.ndarray) -> None:
        lv = level[self._pidx2].reshape(2, self._p)
        pf = None if self._pull is None else self._pull[self._pidx2].reshape(2, self._p)
        if self._table:  # the levels scaled by the SEP strengths (law.table_levels)
            self._lev = np.ascontiguousarray(table_levels(lv, self.params, pf))
            self._level = level.copy()
            self._level_stale = False
            return
        if pf is not None:
            lv = lv * np.sqrt(pf)  # the moment scales with sqrt(pull); the soft response below does not
            level_soft = level[self._pidx2].reshape(2, self._p)
        else:
            level_soft = lv
        # complex with zero imaginary part: multiplies the complex pair terms without a cast
        self._lm = (lv * self._m0).astype(np.complex128)  # A m^2, permanent moment magnitudes
        self._soft = (self.params.soft_weight(level_soft) * self._k_soft).astype(np.complex128)  # A m^2/T, induced
        self._lm_re = np.ascontiguousarray(self._lm.real)  # the same, real, for the kernel
        self._soft_re = np.ascontiguousarray(self._soft.real)
        self._level = level.copy()
        self._level_stale = False

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self, pos: np.ndarray, normal: np.ndarray, level: np.ndarray, *, level_changed: bool | None = None):
        """Forces on the SEPs that take part; pos, normal (M, 2), level (M,) as in sep_forces.

        pos and normal must be C-contiguous float arrays (the hot loop passes them so; the
        checked entry point is ``__call__``).

        ``level_changed=False`` promises that ``level`` equals the previous call's (the caller
        knows, e.g. from ``SEPBank.version``); None compares.

        Returns:
            (rows, force, torque_dip, dip): ``rows`` (R,) indices of the SEPs that take part (all
            others feel nothing), force N (R, 2), torque N m (R,) about each SEP's *dipole point*
            and the dipole points m (R, 2). Rows change only when ``version`` changes.
        """
        kern = self._kern if self._use_kernels else None
        if kern is not None:  # dip and the largest squared move since the last build in one pass
            if len(pos) != self._m or len(normal) != self._m:  # (the kernel does not check bounds)
                raise DonutsError(f"SEPForceField: expected {self._m} SEPs")
            dip = self._dip_buf
            dip0 = self._no_dip0 if self._dip0 is None else self._dip0
            moved2 = kern.dip_and_moved2(pos, normal, self._d0, dip0, dip)
        else:
            dip = pos - self._d0 * normal  # (M, 2), C-contiguous
        built = False
        if level_changed is None:
            level_changed = not (level == self._level).all()
        if level_changed:
            on = level != 0.0
            if self._dip0 is None or not (on == self._on).all():
                self._on = on
                self._build(dip)
                built = True
        if self._dip0 is None:
            self._build(dip)
        elif not built:  # (just after a build no point has moved)
            if kern is None:
                moved = dip - self._dip0
                moved *= moved
                moved2 = (moved[:, 0] + moved[:, 1]).max()
            if moved2 > self._half_skin2:
                self._build(dip)
        if level_changed or self._level_stale:
            self._set_levels(level)
        p = self._p
        if p == 0:
            return self.rows, np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2))
        if self._table:
            if kern is not None:
                rows = self.rows
                out = np.empty((len(rows), 3))
                dip_rows = np.empty((len(rows), 2))
                kern.table_pair_sums(
                    dip,
                    normal,
                    self._pidx2,
                    self._local2,
                    self._lev,
                    self._cutoff,
                    *self._tab_args,
                    self._fu,
                    self._tau,
                    out,
                    rows,
                    dip_rows,
                    self._scr,
                )
                return rows, out[:, :2], out[:, 2], dip_rows
            return self._pairs_table_numpy(dip, normal)
        if kern is not None:
            rows = self.rows
            out = np.empty((len(rows), 3))
            dip_rows = np.empty((len(rows), 2))
            kern.pair_sums(
                dip,
                normal,
                self._pidx2,
                self._local2,
                self._lm_re,
                self._soft_re,
                self._k1,
                self._k3,
                self._cutoff,
                self._rmin,
                self._fu,
                self._tau,
                out,
                rows,
                dip_rows,
            )
            return rows, out[:, :2], out[:, 2], dip_rows
        return self._pairs_numpy(dip, normal)

    def _pairs_numpy(self, dip: np.ndarray, normal: np.ndarray):
        """The per-step pair evaluation of :meth:`evaluate` in numpy (the kernel's reference)."""
        p = self._p
        # In-plane vectors as complex numbers x + iy: the projection of a vector n on the pair
        # frame (u, v = z x u) is n * conj(u), and a frame vector (f_u, f_v) is f * u in the world.
        dc = dip.view(np.complex128).reshape(-1)
        g = dc[self._pidx2]
        nn = normal.view(np.complex128).reshape(-1)[self._pidx2]
        r = g[p:] - g[:p]  # (P,) from i to j
        dist_true = np.abs(r)
        u = r / np.maximum(dist_true, 1e-300)
        z = nn.reshape(2, p) * u.conj()
        z *= self._lm  # permanent moments in the pair frame (row 0: i, row 1: j)
        inv_d = (dist_true < self._cutoff) / np.maximum(dist_true, self._rmin)  # 0 beyond the cutoff
        inv_d3 = inv_d * inv_d * inv_d
        c3 = self._k1 * inv_d3
        c4 = self._k3 * (inv_d3 * inv_d)
        zs = z[::-1]
        ind = zs.conj()
        ind += zs.real
        ind *= self._soft * c3  # induced: soft * B = soft c3 (2 m_u, -m_v)
        tot = z + ind
        t0, t1, i0, i1 = tot[0], tot[1], ind[0], ind[1]
        # pair force on j in the frame: G(A, B) = (A_v B_v - 2 A_u B_u, A_u B_v + A_v B_u)
        # = -conj(A B) - Re A Re B, for the total moments minus the induced-induced term
        f = c4 * ((i0 * i1 - t0 * t1).conj() + (i0.real * i1.real - t0.real * t1.real))
        # torque on each permanent moment from the other's total moment: m x B(T) = -c3 (...)
        ts = tot[::-1]
        tau = (z * ts).imag
        tau += z.imag * ts.real
        tau *= c3
        tau = -tau
        # clamped pairs: balance the torques against the true lever arm, split equally
        resid = (tau[0] + tau[1] + dist_true * f.imag) * (0.5 * (dist_true < self._rmin))
        tau -= resid
        buf = self._buf  # (2, P, 3): x, y, torque for pair member i (row 0) and j (row 1)
        buf[:, :, :2] = (self._sign * (f * u)).view(float).reshape(2, p, 2)
        buf[:, :, 2] = tau
        out = np.bincount(self._idx3, buf.reshape(-1), self._nout).reshape(-1, 3)
        return self.rows, out[:, :2], out[:, 2], dip[self.rows]

    def _pairs_table_numpy(self, dip: np.ndarray, normal: np.ndarray):
        """The table law's per-step evaluation without numba: the reference pair law on the listed
        pairs, those at or beyond the cutoff set to zero, summed as :meth:`_pairs_numpy` sums."""
        p = self._p
        a, b = self._pidx2[:p], self._pidx2[p:]
        d = dip[b] - dip[a]
        inside = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) < self._cutoff
        F_a, F_b, tau_a, tau_b = table_law.pair_forces(
            self._tab, dip[a], normal[a], self._lev[0], dip[b], normal[b], self._lev[1]
        )
        buf = self._buf
        buf[0, :, :2] = F_a
        buf[0, :, 2] = tau_a
        buf[1, :, :2] = F_b
        buf[1, :, 2] = tau_b
        buf[:, ~inside, :] = 0.0
        out = np.bincount(self._idx3, buf.reshape(-1), self._nout).reshape(-1, 3)
        return self.rows, out[:, :2], out[:, 2], dip[self.rows]

    def __call__(self, pos, normal, level):
        """Same arguments (less owner) and results as :func:`sep_forces`: (force (M, 2), torque (M,))."""
        pos = np.ascontiguousarray(pos, dtype=float).reshape(-1, 2)
        normal = np.ascontiguousarray(normal, dtype=float).reshape(-1, 2)
        level = np.asarray(level, dtype=float).reshape(-1)
        if not (len(pos) == len(normal) == len(level) == self._m):
            raise DonutsError(f"SEPForceField: expected {self._m} SEPs")
        force = np.zeros((self._m, 2))
        torque = np.zeros(self._m)
        rows, f, tau_dip, _ = self.evaluate(pos, normal, level)
        force[rows] = f
        torque[rows] = tau_dip + _cross(-self._d0 * normal[rows], f)
        return force, torque

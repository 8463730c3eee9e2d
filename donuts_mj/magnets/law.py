"""Switchable electro-permanent magnets (SEPs): charge response, force law and pulse scheduler.

Paper section 3.1: each DONUT carries 12 SEPs on its perimeter, an Alnico 5 rod (3/8 in long,
1/8 in diameter) wound with a coil and capped with steel end caps (4 x 4 x 1.5 mm). A capacitor
bank (1 mF, 26 V) is charged over 75 ms and discharged into one or several coils; about five
such pulses flip the polarity, one pulse of lower current turns the SEP off. An SEP pulls a steel
bar at contact with 1.11 N.

Model (derivation and the choice of every number: ``docs/sep_model.md``):

* Magnetisation level ``level`` in [-1, 1] per SEP (+1 north out, -1 south out, 0 off).
* Each SEP is a point dipole at depth ``falloff_m`` behind its face, along ``-normal``, with
  moment ``level * m0 * normal`` (m0 in A m^2, calibrated so that :func:`steel_pull` at contact
  is ``pull_at_contact_N``; the steel bar is an ideal soft-iron half-space, i.e. an image dipole
  at distance ``2 * (falloff_m + gap)``).
* Between SEPs of different modules: the full dipole-dipole force and torque (in the plane,
  z-torque), plus the induced ("ferrous") attraction of each SEP's soft part, weighted by
  ``1 - |level|``: an off SEP is a piece of soft steel that an on SEP attracts (always
  attractive, ~ 1/r^7), an on SEP has no extra soft response unless ``cap_soft_fraction`` > 0
  (weight ``(1 - |level|) + cap_soft_fraction * |level|``: the steel end caps of an on SEP,
  magnetised by the partner). Off-off pairs do not interact.

Everything here is numpy/scipy: no MuJoCo, no global state, no printing. The per-step pair loop of
:class:`SEPForceField` runs as a compiled numba kernel (``donuts_mj.magnets._kernels``) when numba is
installed and ``DONUTS_NO_NUMBA`` is not set, else as numpy code; both give the same results.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

from donuts_mj.magnets import _kernels
from donuts_core.errors import DonutsError

N_SEPS_PER_MODULE = 12
PULSE_S = 0.075  # s, one capacitor-bank charge + discharge (paper 3.1)
NORTH, SOUTH, OFF = +1, -1, 0  # pulse kinds; NORTH drives the level towards +1
PULSE_KINDS = (NORTH, SOUTH, OFF)

MU0 = 4e-7 * math.pi  # T m / A, vacuum permeability
# After ``pulses_to_saturation`` identical pulses starting from full opposite polarisation the
# remaining gap to the target is 2 * SATURATION_RESIDUAL: level 0.98, steel pull 96 % of the
# saturated pull, while one pulse fewer leaves level 0.95 (pull 90 %). See charge_response.
SATURATION_RESIDUAL = 0.01
# Pair distances below CLAMP_FRACTION * (contact distance 2 * falloff_m) are evaluated at that
# distance. Dipoles of two modules cannot physically come closer than at face-to-face contact, so
# any smaller distance is soft-contact penetration; letting the pull grow there (as a clamp at
# half the contact distance did) fed back into more penetration until a bonded pair blew up.
CLAMP_FRACTION = 1.0
# Below this many SEPs all pairs are tested directly; above, a KD-tree finds the pairs in range.
BRUTE_FORCE_MAX_SEPS = 64
_TIME_EPS_S = 1e-9  # s, tolerance when comparing pulse end times with the current time


@dataclass(frozen=True)
class SEPParams:
    """Physical parameters of one SEP; every SEP of a collective shares them.

    Attributes:
        pull_at_contact_N: N, pull of a fully polarised SEP on a flat steel bar at contact
            (paper 3.1: 1.11 +- 0.15 N, 100 turns of 40 AWG).
        falloff_m: m, depth of the equivalent point dipole behind the SEP face. Sets how fast
            the force falls off with distance. 3.0 mm: fit of the point-dipole law to
            magpylib's force between two SEPs whose steel caps act as pole pieces, confirmed by
            the moment a rod magnetised to 0.87 T has (docs/sep_model.md, ``donuts calibrate
            magnet``). Values above 3.7 mm need a moment larger than a fully saturated
            Alnico 5 rod can carry.
        ferrous_fraction: 1, pull of a fully on SEP on an off SEP's end caps at contact, as a
            fraction of ``pull_at_contact_N``. ASSUMED 0.5 (not measured in the paper): the off
            SEP's steel (two 4 x 4 x 1.5 mm caps and a demagnetised Alnico core of low
            reversible permeability) is a small, partly saturable target, unlike the bar.
        cap_soft_fraction: 1, soft (induced) response of an *on* SEP's steel end caps relative
            to an off SEP's: the weight of the induced term is
            ``(1 - |level|) + cap_soft_fraction * |level|``. 0.0 (default) = the point-dipole law
            with no soft response of an on SEP (like poles repel at contact exactly as hard as
            unlike poles attract). With c > 0 two fully on SEPs at contact each magnetise the
            other's caps: N-N repulsion falls and N-S attraction rises by the same induced amount,
            c * ferrous_fraction * pull_at_contact_N per direction (2 c f F in all). The steel-bar
            pull (:func:`steel_pull`) is not affected. Estimate and its uncertainty:
            docs/primitives.md section 10 (profile ``soft-caps``).
        pulses_to_saturation: 1, identical pulses that take a fully opposite SEP to >= 95 % of
            its saturated steel pull (paper Fig. 3B: about five).
        pulse_s: s, duration of one pulse (bank charge over 75 ms, then discharge).
        cutoff_m: m, pair distance (between dipole points) beyond which forces are dropped.
            40 mm: a pair at the cutoff pulls with (2 falloff_m / cutoff_m)^4 = 5e-4 of the
            contact pull (0.6 mN), well below table friction of a 25 g module (~70 mN).
    """

    pull_at_contact_N: float = 1.11
    falloff_m: float = 3.0e-3
    ferrous_fraction: float = 0.5
    cap_soft_fraction: float = 0.0
    pulses_to_saturation: int = 5
    pulse_s: float = PULSE_S
    cutoff_m: float = 0.040

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse a parameter out of physical range with a :class:`DonutsError` naming it."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise DonutsError(f"SEPParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise DonutsError(f"SEPParams.{f.name} must be finite, got {value!r}")
        if self.pull_at_contact_N <= 0:
            raise DonutsError(f"SEPParams.pull_at_contact_N must be > 0 N, got {self.pull_at_contact_N}")
        if self.falloff_m <= 0:
            raise DonutsError(f"SEPParams.falloff_m must be > 0 m, got {self.falloff_m}")
        if not 0.0 <= self.ferrous_fraction <= 1.0:
            raise DonutsError(f"SEPParams.ferrous_fraction must be in [0, 1], got {self.ferrous_fraction}")
        if not 0.0 <= self.cap_soft_fraction <= 1.0:
            raise DonutsError(f"SEPParams.cap_soft_fraction must be in [0, 1], got {self.cap_soft_fraction}")
        if int(self.pulses_to_saturation) != self.pulses_to_saturation or self.pulses_to_saturation < 1:
            raise DonutsError(
                f"SEPParams.pulses_to_saturation must be an integer >= 1, got {self.pulses_to_saturation}"
            )
        if self.pulse_s <= 0:
            raise DonutsError(f"SEPParams.pulse_s must be > 0 s, got {self.pulse_s}")
        if self.cutoff_m <= 2 * self.falloff_m:
            raise DonutsError(
                f"SEPParams.cutoff_m must exceed the contact distance 2*falloff_m = {2 * self.falloff_m} m,"
                f" got {self.cutoff_m}"
            )

    @property
    def moment_Am2(self) -> float:
        """A m^2, dipole moment m0 of a fully polarised SEP.

        Image model: the steel bar at gap g mirrors the dipole at distance r = 2 (falloff + g);
        two coaxial parallel dipoles attract with 3 mu0 m^2 / (2 pi r^4). Solved for m at g = 0.
        """
        r = 2.0 * self.falloff_m
        return math.sqrt(self.pull_at_contact_N * 2.0 * math.pi * r**4 / (3.0 * MU0))

    @property
    def polarisability_m3(self) -> float:
        """m^3, alpha of an off SEP: induced moment = alpha * B / mu0 (A m^2, B in T).

        Chosen so that a fully on SEP pulls a coaxial off SEP at contact (dipole distance
        r = 2 falloff) with ferrous_fraction * pull_at_contact_N: the on-axis induced pull is
        3 alpha mu0 m0^2 / (4 pi^2 r^7), the steel pull 3 mu0 m0^2 / (2 pi r^4), so
        alpha = ferrous_fraction * 2 pi r^3.
        """
        return self.ferrous_fraction * 2.0 * math.pi * (2.0 * self.falloff_m) ** 3

    def soft_weight(self, level):
        """1, weight of an SEP's soft (induced) response at ``level``: (1 - |l|) + c |l|.

        c = ``cap_soft_fraction``; 1 for an off SEP, c for a fully polarised one. Vectorised.
        """
        a = np.abs(level)
        return (1.0 - a) + self.cap_soft_fraction * a

    @property
    def pulse_gain(self) -> float:
        """1, fraction of the remaining gap to the target level that one N/S pulse closes."""
        return 1.0 - SATURATION_RESIDUAL ** (1.0 / self.pulses_to_saturation)


# ---------------------------------------------------------------------------------------------
# Charge response


def charge_response(level, kind, params: SEPParams) -> np.ndarray:
    """Magnetisation level after one pulse; pure and vectorised (broadcasts ``level``, ``kind``).

    NORTH/SOUTH: first-order saturating approach to +1/-1,
    ``level + (target - level) * params.pulse_gain``: each identical capacitor discharge
    reverses a fixed fraction of the domains not yet aligned (a phenomenological fit to
    Fig. 3B, not a hysteresis model). OFF: 0 in one pulse (paper 3.1).

    Args:
        level: 1, current level(s) in [-1, 1].
        kind: NORTH (+1), SOUTH (-1) or OFF (0), scalar or array.
        params: SEP parameters (``pulses_to_saturation`` sets the gain).
    Returns:
        float array, the new level(s) in [-1, 1].
    """
    level = np.asarray(level, dtype=float)
    kind_arr = np.asarray(kind)
    if np.any(np.abs(level) > 1.0 + 1e-12) or not np.all(np.isfinite(level)):
        raise DonutsError("SEP level must be a finite number in [-1, 1]")
    if not np.all(np.isin(kind_arr, PULSE_KINDS)):
        raise DonutsError(f"pulse kind must be NORTH (+1), SOUTH (-1) or OFF (0), got {kind!r}")
    return _response(level, kind_arr, params.pulse_gain)


def _response(level: np.ndarray, kind, gain: float) -> np.ndarray:
    """charge_response without the input checks (inputs already validated)."""
    if np.ndim(kind) == 0:
        if kind == OFF:
            return np.zeros_like(level)
        return np.clip(level + (float(kind) - level) * gain, -1.0, 1.0)
    kind = np.asarray(kind)
    driven = level + (kind.astype(float) - level) * gain
    return np.clip(np.where(kind == OFF, 0.0, driven), -1.0, 1.0)


# ---------------------------------------------------------------------------------------------
# Force law


def steel_pull(gap_m, level, params: SEPParams) -> np.ndarray:
    """N, pull of one SEP on a flat steel bar (ideal soft-iron half-space) at face gap ``gap_m``.

    Image dipole of the same moment at distance 2 (falloff + gap): F = 3 mu0 (level m0)^2 /
    (2 pi (2 (falloff + gap))^4). The pull goes as level^2 (the bar is magnetised by the SEP's
    own field) and equals ``params.pull_at_contact_N`` at gap 0 for |level| = 1. Vectorised.
    """
    gap = np.asarray(gap_m, dtype=float)
    level = np.asarray(level, dtype=float)
    if np.any(gap < 0) or not np.all(np.isfinite(gap)):
        raise DonutsError("steel_pull: the gap must be finite and >= 0 m")
    r = 2.0 * (params.falloff_m + gap)
    m = level * params.moment_Am2
    return 3.0 * MU0 * m**2 / (2.0 * math.pi * r**4)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the cross product of in-plane vectors (..., 2)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _dipole_field(u: np.ndarray, dist: np.ndarray, m: np.ndarray) -> np.ndarray:
    """T, field of dipoles m (A m^2, (P, 2)) at unit offsets u (P, 2) and distances dist (P,) m.

    Even in u: the same for the field of a at b and of b at a (with the moments swapped).
    """
    mu = _dot(m, u)[:, None]
    return (MU0 / (4.0 * math.pi)) * (3.0 * mu * u - m) / dist[:, None] ** 3


def _pair_force(u: np.ndarray, dist: np.ndarray, ma: np.ndarray, mb: np.ndarray) -> np.ndarray:
    """N, (P, 2) force on dipole b from dipole a; u: unit vectors a -> b, dist: m, m: A m^2.

    Symmetric in (ma, mb) and odd in u; the force on a is its negative. The torques
    tau_a = ma x B_b(a), tau_b = mb x B_a(b) satisfy tau_a + tau_b + r x F_b = 0 exactly.
    """
    mau = _dot(ma, u)[:, None]
    mbu = _dot(mb, u)[:, None]
    mab = _dot(ma, mb)[:, None]
    scale = (3.0 * MU0 / (4.0 * math.pi)) / dist[:, None] ** 4
    return scale * (mau * mb + mbu * ma + mab * u - 5.0 * mau * mbu * u)


@lru_cache(maxsize=8)
def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays i < j of every pair of n points (cached, read-only)."""
    i, j = np.triu_indices(n, k=1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _candidate_pairs(points: np.ndarray, cutoff_m: float, method: str = "auto") -> np.ndarray:
    """Index pairs (P, 2), i < j, of points closer than ``cutoff_m`` (brute force or KD-tree)."""
    n = len(points)
    if method == "auto":
        method = "brute" if n <= BRUTE_FORCE_MAX_SEPS else "tree"
    if method == "brute":
        i, j = _all_pairs(n)
        d = points[j] - points[i]
        keep = _dot(d, d) < cutoff_m**2
        return np.stack([i[keep], j[keep]], axis=1)
    if method == "tree":
        pairs = cKDTree(points).query_pairs(cutoff_m, output_type="ndarray")
        return pairs.reshape(-1, 2).astype(np.intp)
    raise ValueError(f"unknown pair search method {method!r}")


def sep_forces(pos, normal, level, owner, params: SEPParams, *, pair_method: str = "auto"):
    """Forces and torques between the SEPs of a collective; pure and vectorised.

    Args:
        pos: m, (M, 2) SEP face centres in the plane.
        normal: 1, (M, 2) unit outward normals of the faces.
        level: 1, (M,) magnetisation levels in [-1, 1].
        owner: (M,) integer module id; SEPs of the same module do not interact.
        params: SEP parameters.
        pair_method: "auto", "brute" or "tree" (same result; for tests and benchmarks).
    Returns:
        (force, torque): force N (M, 2) on each SEP, torque N m (M,) about the z-axis through the
        SEP's own face point ``pos`` (not its dipole point). Newton's third law holds exactly:
        forces sum to zero and so do torques about any common point.
    """
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    normal = np.asarray(normal, dtype=float).reshape(-1, 2)
    level = np.asarray(level, dtype=float).reshape(-1)
    owner = np.asarray(owner).reshape(-1)
    m_count = len(pos)
    if not (len(normal) == len(level) == len(owner) == m_count):
        raise DonutsError("sep_forces: pos, normal, level and owner must describe the same SEPs")
    force = np.zeros((m_count, 2))
    torque = np.zeros(m_count)
    if m_count < 2 or not np.any(level):
        return force, torque

    d0 = params.falloff_m
    dip = pos - d0 * normal  # m, dipole points
    pairs = _candidate_pairs(dip, params.cutoff_m, pair_method)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = (owner[i] != owner[j]) & ((level[i] != 0.0) | (level[j] != 0.0))
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return force, torque

    r_vec = dip[j] - dip[i]  # m, from i to j
    dist_true = np.sqrt(_dot(r_vec, r_vec))
    u = r_vec / np.maximum(dist_true, 1e-300)[:, None]
    r_min = CLAMP_FRACTION * 2.0 * d0
    clamped = dist_true < r_min
    dist = np.maximum(dist_true, r_min)

    m0 = params.moment_Am2
    mi = (level[i] * m0)[:, None] * normal[i]  # A m^2, permanent moments
    mj = (level[j] * m0)[:, None] * normal[j]
    # soft (induced) response: moment = soft * B, A m^2 per T; weight (1 - |l|) + c |l|
    # (c = cap_soft_fraction: an on SEP's end caps; 0 = no soft response of a fully on SEP)
    k_soft = params.polarisability_m3 / MU0
    soft_i = params.soft_weight(level[i]) * k_soft
    soft_j = params.soft_weight(level[j]) * k_soft

    # The dipole field is even in u, so one formula gives i's field at j and j's field at i.
    ind_j = soft_j[:, None] * _dipole_field(u, dist, mi)  # moment i induces in j
    ind_i = soft_i[:, None] * _dipole_field(u, dist, mj)  # moment j induces in i
    # Energy U = -mi.Bj - (alpha/2mu0)(|Bi at j|^2 (1-|lj|) + |Bj at i|^2 (1-|li|)); the force
    # is bilinear and symmetric in the two moments, hence with total moments M = m + ind:
    f_j = _pair_force(u, dist, mi + ind_i, mj + ind_j)
    both_soft = (soft_i > 0) & (soft_j > 0) & (level[i] != 0) & (level[j] != 0)
    if np.any(both_soft):  # drop the induced-induced term (second order, not in U)
        f_j = f_j - _pair_force(u, dist, ind_i, ind_j)
    # torque on a permanent moment from the other SEP's total moment; induced moments are
    # parallel to the field that induces them and feel none
    tau_i = _cross(mi, _dipole_field(u, dist, mj + ind_j))
    tau_j = _cross(mj, _dipole_field(u, dist, mi + ind_i))

    if np.any(clamped):
        # The clamped pair acts as if it were r_min apart along its true direction; its torques
        # are then balanced against the true lever arm, split equally between the two SEPs.
        resid = tau_i + tau_j + _cross(r_vec, f_j)
        tau_i = np.where(clamped, tau_i - 0.5 * resid, tau_i)
        tau_j = np.where(clamped, tau_j - 0.5 * resid, tau_j)

    for k in range(2):
        force[:, k] = np.bincount(j, f_j[:, k], m_count) - np.bincount(i, f_j[:, k], m_count)
    torque = np.bincount(i, tau_i, m_count) + np.bincount(j, tau_j, m_count)
    # move each torque from the dipole point (pos - d0 n) to the face point pos
    torque += _cross(-d0 * normal, force)
    return force, torque


# ---------------------------------------------------------------------------------------------
# Fast path for stepping: a neighbour list and one fused evaluation of every pair

#: m, extra reach of the neighbour list beyond the cutoff; the list is rebuilt when a dipole point
#: has moved more than half of it since the last build (so no pair can enter the cutoff unseen).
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

    Args:
        owner: (M,) module id of every SEP (SEPs of one module do not interact).
        params: SEP parameters.
        skin_m: m, neighbour-list margin (only speed depends on it).
    """

    def __init__(self, owner, params: SEPParams, skin_m: float = DEFAULT_SKIN_M) -> None:
        self.owner = np.asarray(owner).reshape(-1)
        self.params = params
        if not (skin_m > 0 and math.isfinite(skin_m)):
            raise DonutsError(f"SEPForceField: skin_m must be a finite number > 0 m, got {skin_m!r}")
        self.skin_m = float(skin_m)
        m = len(self.owner)
        self._m = m
        self._d0 = params.falloff_m
        self._cutoff = params.cutoff_m
        self._reach2 = (params.cutoff_m + self.skin_m) ** 2
        self._half_skin2 = (0.5 * self.skin_m) ** 2
        self._rmin = CLAMP_FRACTION * 2.0 * params.falloff_m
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
                a = on_idx[s:s + step]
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
        # complex with zero imaginary part: multiplies the complex pair terms without a cast
        self._lm = (lv * self._m0).astype(np.complex128)  # A m^2, permanent moment magnitudes
        self._soft = (self.params.soft_weight(lv) * self._k_soft).astype(np.complex128)  # A m^2/T, induced
        self._lm_re = np.ascontiguousarray(self._lm.real)  # the same, real, for the kernel
        self._soft_re = np.ascontiguousarray(self._soft.real)
        self._level = level.copy()
        self._level_stale = False

    # -- evaluation ----------------------------------------------------------------------------
    def evaluate(self, pos: np.ndarray, normal: np.ndarray, level: np.ndarray, *,
                 level_changed: bool | None = None):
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
        if kern is not None:
            rows = self.rows
            out = np.empty((len(rows), 3))
            dip_rows = np.empty((len(rows), 2))
            kern.pair_sums(dip, normal, self._pidx2, self._local2, self._lm_re, self._soft_re, self._k1,
                           self._k3, self._cutoff, self._rmin, self._fu, self._tau, out, rows, dip_rows)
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


# ---------------------------------------------------------------------------------------------
# Pulse scheduler


@dataclass(frozen=True)
class Pulse:
    """One capacitor-bank discharge of one module into one or several of its SEPs."""

    start_s: float  # s
    end_s: float  # s, when the level change has happened
    module: int
    seps: tuple[int, ...]
    kind: int  # NORTH, SOUTH or OFF


class SEPBank:
    """Magnetisation levels of a whole collective and the pulses that change them (no MuJoCo).

    Each module has one capacitor bank, so its pulses run one after another (a pulse asked for
    while the bank is busy starts when it frees up); one pulse may discharge into several SEPs of
    the module at once (paper 3.1, Fig. 2B) and costs one bank charge.

    Timing: the bank charges for ``pulse_s`` and then discharges in a few ms (RC ~ 1 mF x a few
    ohm), so by default (``ramp=False``) a pulse changes the level as a step at its end. With
    ``ramp=True`` the level moves linearly from its old to its new value over the pulse instead
    (continuous in time; gentler on the dynamics).
    """

    def __init__(
        self,
        n_modules: int,
        params: SEPParams,
        initial_levels: np.ndarray | None = None,
        *,
        ramp: bool = False,
    ) -> None:
        if int(n_modules) != n_modules or n_modules < 1:
            raise DonutsError(f"SEPBank: n_modules must be an integer >= 1, got {n_modules!r}")
        self.n_modules = int(n_modules)
        self.params = params
        self.ramp = bool(ramp)
        shape = (self.n_modules, N_SEPS_PER_MODULE)
        if initial_levels is None:
            base = np.zeros(shape)
        else:
            base = np.array(initial_levels, dtype=float)
            if base.shape != shape:
                raise DonutsError(f"SEPBank: initial_levels must have shape {shape}, got {base.shape}")
            if not np.all(np.isfinite(base)) or np.any(np.abs(base) > 1.0):
                raise DonutsError("SEPBank: initial levels must be finite numbers in [-1, 1]")
        self._base = base  # levels after every completed pulse
        self._levels = base.copy()  # levels at the current time (ramps included)
        self._t = 0.0  # s, time of the last advance
        self._busy_until = np.zeros(self.n_modules)  # s
        self._queues: dict[int, deque[Pulse]] = {}
        self._charges = np.zeros(self.n_modules, dtype=np.int64)
        self._next_end = math.inf  # s, earliest end of a pending pulse
        self._ramp_cache: dict[int, tuple[Pulse, np.ndarray, np.ndarray]] = {}  # per module
        self._version = 0  # incremented whenever a level changes

    @property
    def version(self) -> int:
        """A counter that changes whenever any level changes (lets a stepper skip re-reading)."""
        return self._version

    # -- state ---------------------------------------------------------------------------------
    @property
    def levels(self) -> np.ndarray:
        """1, (n_modules, 12) magnetisation levels at the current time (a copy)."""
        return self._levels.copy()

    @property
    def time_s(self) -> float:
        """s, the time the bank was last advanced to."""
        return self._t

    @property
    def charges_per_module(self) -> np.ndarray:
        """(n_modules,) int, capacitor-bank charges spent so far (completed pulses)."""
        return self._charges.copy()

    def energy_J(self, C: float = 1e-3, V: float = 26.0) -> np.ndarray:
        """J, (n_modules,) energy drawn so far: 0.5 C V^2 per bank charge (paper 3.7).

        C in F, V in V (defaults: the paper's 1 mF bank at 26 V, 0.338 J per charge).
        """
        if not (C > 0 and V > 0):
            raise DonutsError("energy_J: C and V must be > 0")
        return 0.5 * C * V**2 * self._charges.astype(float)

    def busy_until(self, module: int) -> float:
        """s, when the module's capacitor bank has finished every pulse scheduled so far."""
        self._check_module(module)
        return max(float(self._busy_until[module]), self._t)

    @property
    def pending(self) -> int:
        """Number of scheduled pulses that have not completed yet."""
        return sum(len(q) for q in self._queues.values())

    # -- commands ------------------------------------------------------------------------------
    def schedule(
        self, t_start: float, module: int, sep: int | Sequence[int], kind: int, count: int = 1
    ) -> None:
        """Queue ``count`` pulses of ``kind`` into ``sep`` (one index or several) of ``module``.

        The pulses run back to back, ``pulse_s`` each, starting at ``t_start`` (s) or when the
        module's bank frees up, whichever is later.
        """
        self._check_module(module)
        seps = (sep,) if np.isscalar(sep) else tuple(sep)
        if not seps or len(set(seps)) != len(seps):
            raise DonutsError(f"schedule: give one or more distinct SEP indices, got {sep!r}")
        for s in seps:
            if isinstance(s, bool) or int(s) != s or not 0 <= s < N_SEPS_PER_MODULE:
                raise DonutsError(f"schedule: SEP index must be an integer in 0..{N_SEPS_PER_MODULE - 1}, got {s!r}")
        if kind not in PULSE_KINDS:
            raise DonutsError(f"schedule: pulse kind must be NORTH (+1), SOUTH (-1) or OFF (0), got {kind!r}")
        if isinstance(count, bool) or int(count) != count or count < 1:
            raise DonutsError(f"schedule: count must be an integer >= 1, got {count!r}")
        if not math.isfinite(t_start) or t_start < self._t - _TIME_EPS_S:
            raise DonutsError(f"schedule: a pulse cannot start at {t_start} s, before the bank's time {self._t} s")
        start = max(float(t_start), float(self._busy_until[module]))
        queue = self._queues.setdefault(int(module), deque())
        seps_int = tuple(int(s) for s in seps)
        for _ in range(int(count)):
            end = start + self.params.pulse_s
            queue.append(Pulse(start, end, int(module), seps_int, int(kind)))
            start = end
        self._busy_until[module] = start
        self._next_end = min(self._next_end, queue[0].end_s)

    def advance(self, t: float) -> None:
        """Apply every pulse that has completed by time ``t`` (s); ``t`` never goes back."""
        if not math.isfinite(t) or t < self._t - _TIME_EPS_S:
            raise DonutsError(f"advance: time must not go back (at {self._t} s, asked {t} s)")
        self._t = max(self._t, float(t))
        if not self.ramp and self._t + _TIME_EPS_S < self._next_end:
            return  # nothing completes before the earliest pulse end
        done = []
        next_end = math.inf
        for module, queue in self._queues.items():
            while queue and queue[0].end_s <= self._t + _TIME_EPS_S:
                self._apply(queue.popleft())
            if not queue:
                done.append(module)
                continue
            next_end = min(next_end, queue[0].end_s)
            p = queue[0]
            if self.ramp and p.start_s < self._t:
                idx = list(p.seps)
                old, new = self._ramp_ends(p)
                frac = (self._t - p.start_s) / (p.end_s - p.start_s)
                self._levels[module, idx] = old + frac * (new - old)
                self._version += 1
        for module in done:
            del self._queues[module]
        self._next_end = next_end

    # -- internals -----------------------------------------------------------------------------
    def _ramp_ends(self, pulse: Pulse) -> tuple[np.ndarray, np.ndarray]:
        """Levels of the pulse's SEPs before and after it (computed once per pulse)."""
        cached = self._ramp_cache.get(pulse.module)
        if cached is None or cached[0] is not pulse:
            old = self._base[pulse.module, list(pulse.seps)]
            cached = (pulse, old, _response(old, pulse.kind, self.params.pulse_gain))
            self._ramp_cache[pulse.module] = cached
        return cached[1], cached[2]

    def _apply(self, pulse: Pulse) -> None:
        idx = list(pulse.seps)
        new = _response(self._base[pulse.module, idx], pulse.kind, self.params.pulse_gain)
        self._base[pulse.module, idx] = new
        self._levels[pulse.module, idx] = new
        self._charges[pulse.module] += 1
        self._version += 1

    def _check_module(self, module: int) -> None:
        if isinstance(module, bool) or int(module) != module or not 0 <= module < self.n_modules:
            raise DonutsError(f"module index must be an integer in 0..{self.n_modules - 1}, got {module!r}")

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

Two laws, chosen by ``SEPParams.law`` (docs/sep_model.md section 7):

* ``"dipole"``: the point-dipole law above (``falloff_m``, ``ferrous_fraction``,
  ``cap_soft_fraction`` are its constants);
* ``"table"``: the magnetostatic law computed by finite elements
  (:mod:`donuts_mj.magnetics.law`, the shipped table of ``SEPParams.mounting``), its pair energy
  scaled by ``pull_at_contact_N / PLATE_PULL_N``.

Everything here is numpy/scipy: no MuJoCo, no global state, no printing. The per-step pair loop of
:class:`SEPForceField` runs as a compiled numba kernel (``donuts_mj.magnets._kernels``) when numba is
installed and ``DONUTS_NO_NUMBA`` is not set, else as numpy code; both give the same results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from donuts_core.constants import PULSE_S
from donuts_core.errors import DonutsError
from donuts_mj.magnetics import law as table_law
from donuts_mj.magnetics.geometry import DEFAULT_MOUNTING, MOUNTINGS
from donuts_mj.magnetics.law import PLATE_PULL_N

#: SEPParams fields that only the point-dipole law reads: the table law's FEM forces come from the
#: geometry and materials alone (docs/sep_model.md section 7), scaled by ``pull_at_contact_N``.
DIPOLE_LAW_ONLY = ("falloff_m", "ferrous_fraction", "cap_soft_fraction")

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
# The largest steel pull an SEP of this size can have (N): Maxwell's pull B^2 A / (2 mu0) of one
# 4 x 4 mm end cap at the saturation of steel (2 T) is 25 N, 23 x the paper's measured 1.11 N.
# A larger value is a typo (or 1e308), not a magnet: refused by SEPParams.validate.
MAX_PULL_AT_CONTACT_N = 25.0
#: m, the deepest point dipole behind an SEP face: the module's radius (SEPParams.validate).
MAX_FALLOFF_M = 0.023
#: m, the largest pair cutoff: 25 x the 40 mm default (the neighbour lists grow as its square).
MAX_CUTOFF_M = 1.0
#: s, the longest pulse: the 75 ms bank pulse stretched 100 x (``--time-scale`` allows at most 100).
MAX_PULSE_S = 7.5
# Below this many SEPs all pairs are tested directly; above, a KD-tree finds the pairs in range.
BRUTE_FORCE_MAX_SEPS = 64
#: The force laws (``SEPParams.law``): the point-dipole law of this module, the FEM table law.
LAWS = ("table", "dipole")
_TEXT_FIELDS = ("law", "mounting")


@lru_cache(maxsize=4)
def sep_table(mounting: str = DEFAULT_MOUNTING) -> table_law.SEPTable:
    """The shipped table of ``mounting`` (``donuts_mj.magnetics.law.load_table``), read once per
    process; its arrays are read-only. A missing table is a :class:`DonutsError`."""
    tab = table_law.load_table(mounting)
    for value in tab.as_arrays().values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return tab


def table_reach_m(tab: table_law.SEPTable) -> float:
    """m, distance between face points beyond which the table law is its pole + induced model alone."""
    return table_law.residual_reach_mm(tab) * 1e-3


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
        cutoff_m: m, pair distance (dipole law: between dipole points; table law: between face
            points) beyond which forces are dropped. 40 mm: a pair at the cutoff pulls with
            (2 falloff_m / cutoff_m)^4 = 5e-4 of the contact pull (0.6 mN; table law: 0.5 mN),
            well below table friction of a 25 g module (~70 mN).
        law: "table" (the FEM law, ``donuts_mj.magnetics.law``; docs/sep_model.md section 7) or
            "dipole" (the point-dipole law of this module). ``falloff_m``, ``ferrous_fraction``
            and ``cap_soft_fraction`` belong to the dipole law; the table law ignores them
            (:data:`DIPOLE_LAW_ONLY`, :attr:`ignored_fields`).
            The class default is "dipole"; the nominal profile selects "table".
        mounting: table law: which shipped table ("radial"; ``donuts_mj.magnetics.geometry``).
            For the table law ``pull_at_contact_N`` scales the pair energy by
            ``pull_at_contact_N / PLATE_PULL_N`` (:attr:`table_strength`).
    """

    pull_at_contact_N: float = 1.11
    falloff_m: float = 3.0e-3
    ferrous_fraction: float = 0.5
    cap_soft_fraction: float = 0.0
    pulses_to_saturation: int = 5
    pulse_s: float = PULSE_S
    cutoff_m: float = 0.040
    law: str = "dipole"
    mounting: str = DEFAULT_MOUNTING

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse a parameter out of physical range with a :class:`DonutsError` naming it."""
        for name in _TEXT_FIELDS:
            value = getattr(self, name)
            choices = LAWS if name == "law" else MOUNTINGS
            if value not in choices:
                raise DonutsError(f"SEPParams.{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _TEXT_FIELDS:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise DonutsError(f"SEPParams.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise DonutsError(f"SEPParams.{f.name} must be finite, got {value!r}")
        if not 0 < self.pull_at_contact_N <= MAX_PULL_AT_CONTACT_N:
            raise DonutsError(
                f"SEPParams.pull_at_contact_N must be in (0, {MAX_PULL_AT_CONTACT_N:g}] N, got {self.pull_at_contact_N}"
            )
        # Upper bounds far beyond any SEP, so that only a typo meets them (each says why): a
        # dipole deeper behind the face than the module's 23 mm radius lies outside the module;
        # the cutoff sets the neighbour lists (their size grows as its square), 25 x the 40 mm
        # default; a pulse of the 75 ms bank stretched at most 100 x is 7.5 s.
        if not 0 < self.falloff_m <= MAX_FALLOFF_M:
            raise DonutsError(
                f"SEPParams.falloff_m must be in (0, {MAX_FALLOFF_M:g}] m (the module radius), got {self.falloff_m}"
            )
        if self.cutoff_m > MAX_CUTOFF_M:
            raise DonutsError(
                f"SEPParams.cutoff_m must be <= {MAX_CUTOFF_M:g} m (25 x the 40 mm default), got {self.cutoff_m}"
            )
        if self.pulse_s > MAX_PULSE_S:
            raise DonutsError(
                f"SEPParams.pulse_s must be <= {MAX_PULSE_S:g} s (the 75 ms pulse stretched 100 x), got {self.pulse_s}"
            )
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
        if self.law == "table":
            reach = table_reach_m(sep_table(self.mounting))  # (a missing table: one DonutsError line)
            if self.cutoff_m <= reach:
                raise DonutsError(
                    f"SEPParams.cutoff_m must exceed the reach of the table law's FEM part,"
                    f" {reach:.4g} m, got {self.cutoff_m}"
                )
        elif self.cutoff_m <= 2 * self.falloff_m:
            raise DonutsError(
                f"SEPParams.cutoff_m must exceed the contact distance 2*falloff_m = {2 * self.falloff_m} m,"
                f" got {self.cutoff_m}"
            )

    @property
    def ignored_fields(self) -> tuple[str, ...]:
        """The fields this law does not read (table law: :data:`DIPOLE_LAW_ONLY`; dipole law: none)."""
        return DIPOLE_LAW_ONLY if self.law == "table" else ()

    @property
    def table_strength(self) -> float:
        """1, table law: factor on the pair energy, ``pull_at_contact_N / PLATE_PULL_N``.

        The tables are computed with linear steel, so every force is a quadratic form in the two
        polarisations and the steel-plate pull goes as J^2: a pull F means J = J_full sqrt(F /
        1.11 N), i.e. every SEP's level is multiplied by sqrt(table_strength) (docs/sep_model.md 7.2).
        """
        return self.pull_at_contact_N / PLATE_PULL_N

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


def sep_forces(pos, normal, level, owner, params: SEPParams, *, pair_method: str = "auto", pull_factor=None):
    """Forces and torques between the SEPs of a collective; pure and vectorised.

    The law is ``params.law``: "dipole" (the point dipoles of this module) or "table" (the FEM law,
    :func:`donuts_mj.magnetics.law.pair_forces` for every pair of SEPs of different groups whose
    face points lie within ``cutoff_m``, OFF-OFF pairs skipped).

    Args:
        pos: m, (M, 2) SEP face centres in the plane.
        normal: 1, (M, 2) unit outward normals of the faces.
        level: 1, (M,) magnetisation levels in [-1, 1].
        owner: (M,) integer module id; SEPs of the same module do not interact.
        params: SEP parameters.
        pair_method: "auto", "brute" or "tree" (same result; for tests and benchmarks).
        pull_factor: 1, optional (M,) per-SEP strength, the SEP's pull on steel as a factor of
            ``pull_at_contact_N`` (the native plugin's pull factors). Dipole law: the SEP's moment
            scales with sqrt(factor), its soft response not. Table law: its level is multiplied by
            sqrt(factor), so a pair's cross term scales with sqrt(fa fb) and the induced terms with
            fa and fb (docs/sep_model.md 7.2).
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
    torque: np.ndarray = np.zeros(m_count)
    f = None if pull_factor is None else _pull_factor(pull_factor, m_count)
    if m_count < 2 or not np.any(level):
        return force, torque
    if params.law == "table":
        return _table_forces(pos, normal, level, owner, params, pair_method, f, force, torque)
    sqrt_f = np.ones(m_count) if f is None else np.sqrt(f)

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
    mi = (level[i] * m0 * sqrt_f[i])[:, None] * normal[i]  # A m^2, permanent moments
    mj = (level[j] * m0 * sqrt_f[j])[:, None] * normal[j]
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


def _pull_factor(pull_factor, m_count: int) -> np.ndarray:
    f = np.broadcast_to(np.asarray(pull_factor, dtype=float), (m_count,))
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise DonutsError("sep_forces: pull factors must be finite numbers >= 0")
    return f


def table_levels(level, params: SEPParams, pull_factor=None) -> np.ndarray:
    """1, the levels the table law is evaluated at: level * sqrt(table_strength * pull factor).

    The table's energy is a quadratic form in the two polarisations l J_full (linear steel), so a
    stronger SEP is one at a higher level: this carries ``pull_at_contact_N`` and the pull factors.
    """
    level = np.asarray(level, dtype=float)
    f = 1.0 if pull_factor is None else np.asarray(pull_factor, dtype=float)
    return level * np.sqrt(params.table_strength * f)


def _table_forces(pos, normal, level, owner, params: SEPParams, pair_method: str, pull_factor, force, torque):
    """sep_forces for the table law (every pair of different groups within the cutoff)."""
    m_count = len(pos)
    pairs = _candidate_pairs(pos, params.cutoff_m, pair_method)  # between face points
    i, j = pairs[:, 0], pairs[:, 1]
    keep = (owner[i] != owner[j]) & ((level[i] != 0.0) | (level[j] != 0.0))
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return force, torque
    lev = table_levels(level, params, pull_factor)
    F_a, F_b, tau_a, tau_b = table_law.pair_forces(
        sep_table(params.mounting), pos[i], normal[i], lev[i], pos[j], normal[j], lev[j]
    )
    for k in range(2):
        force[:, k] = np.bincount(i, F_a[:, k], m_count) + np.bincount(j, F_b[:, k], m_count)
    torque[:] = np.bincount(i, tau_a, m_count) + np.bincount(j, tau_b, m_count)
    return force, torque

"""Materials of the SEP (paper 3.1): Alnico 5 core and low-carbon steel end caps; pure numpy.

Sources (numbers copied here, cited in docs/sep_model.md section 6):

* **Alnico 5, cast, anisotropic** (paper 3.1: "Alnico grade 5", Magnet Kingdom rod).
  MMPA / Arnold Magnetic Technologies "Cast Alnico permanent magnets" catalogue (2003, rev. C):
  Br = 12 800 G = 1.28 T, HcB = 640 Oe = 50.9 kA/m, (BH)max = 5.5 MGOe = 43.8 kJ/m^3.
  TMC Magnetics cast Alnico table: Br 1.25-1.30 T, bHc 47.7-52.5 kA/m, (BH)max 38.2-43.8 kJ/m^3,
  recoil relative permeability 3.6, magnetising field 240 kA/m.
* **Low-carbon steel (AISI 1010)**: the "1010 Steel" B-H curve of the FEMM 4.2 material library
  (D. Meeker), 22 points from 0 to 318 kA/m (2.4 T) plus FEMM's linear (mu0) continuation.

The Alnico major demagnetisation curve (second quadrant) is not tabulated in those sources; it is
represented by the hyperbolic form B(H) = Br (1 - h) / (1 - a h), h = -H / HcB in [0, 1], with
the squareness a fitted so that max(-B H) = (BH)max (:func:`alnico_major_curve`). The FEM model
itself runs each rod on a *recoil line* B = mu0 mu_rec H + J (linear, reversible); the curve is
used to check whether any point of a rod leaves its recoil line through the knee (irreversible
loss), see :func:`recoil_origin_H`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

MU0 = 4e-7 * math.pi  # T m / A


@dataclass(frozen=True)
class Alnico5:
    """Cast Alnico 5 (MMPA grade 5/Arnold catalogue; recoil permeability from TMC Magnetics).

    Attributes:
        Br_T: T, remanence of the major loop (1.28 T, 12.8 kG).
        HcB_A_per_m: A/m, normal coercivity (50.9 kA/m, 640 Oe).
        BHmax_J_per_m3: J/m^3, maximum energy product (43.8 kJ/m^3, 5.5 MGOe).
        mu_rec: 1, relative recoil permeability (3.6). Also used for a demagnetised (OFF) core:
            an assumption, the initial permeability of AC-demagnetised Alnico 5 is of the same
            order (a few) but not given by the sources.
    """

    Br_T: float = 1.28
    HcB_A_per_m: float = 50.9e3
    BHmax_J_per_m3: float = 43.8e3
    mu_rec: float = 3.6

    @property
    def squareness(self) -> float:
        """1, a of the hyperbolic demagnetisation curve fitted to (BH)max (see module doc)."""
        target = self.BHmax_J_per_m3 / (self.Br_T * self.HcB_A_per_m)

        def peak(a: float) -> float:
            # max over h of h (1 - h) / (1 - a h): at h* = (1 - sqrt(1 - a)) / a
            h = (1.0 - math.sqrt(1.0 - a)) / a
            return h * (1.0 - h) / (1.0 - a * h) - target

        return brentq(peak, 1e-6, 1.0 - 1e-12)


def alnico_major_curve(H_A_per_m, mat: Alnico5 = Alnico5()) -> np.ndarray:
    """T, B on the major demagnetisation curve at field H <= 0 (second quadrant), vectorised.

    B = Br (1 - h) / (1 - a h), h = -H / HcB clipped to [0, 1]; below -HcB the value is 0 (the
    third quadrant is not needed here).
    """
    h = np.clip(-np.asarray(H_A_per_m, dtype=float) / mat.HcB_A_per_m, 0.0, 1.0)
    a = mat.squareness
    return mat.Br_T * (1.0 - h) / (1.0 - a * h)


def recoil_origin_H(J_T: float, mat: Alnico5 = Alnico5()) -> float:
    """A/m, field at which the recoil line B = mu0 mu_rec H + J meets the major curve (H < 0).

    A rod magnetised by a pulse and then left to itself sits on the major curve at this point and
    recoils reversibly along the line for any H above it. Any part of the rod driven to a field
    below this value leaves the line through the knee: an irreversible partial demagnetisation.
    Requires 0 < J <= Br.
    """
    if not 0.0 < J_T <= mat.Br_T:
        raise ValueError(f"recoil intercept J must be in (0, Br], got {J_T}")

    def diff(H: float) -> float:
        return MU0 * mat.mu_rec * H + J_T - float(alnico_major_curve(H, mat))

    if J_T >= mat.Br_T:
        return 0.0
    return brentq(diff, -mat.HcB_A_per_m, 0.0)


@dataclass(frozen=True)
class Steel1010:
    """AISI 1010 low-carbon steel, FEMM 4.2 library B-H curve (monotone; B in T, H in A/m).

    Attributes:
        mu_r_linear: 1, relative permeability used by the linear (superposition) tables. 1000:
            the secant permeability of this curve between 0.5 and 1.0 T (920-1170), where the
            caps of an SEP in free space and near contact mostly operate (checked against the
            nonlinear solve in ``donuts magnetics``, summary key ``nonlinear_vs_linear``).
    """

    mu_r_linear: float = 1000.0

    H_A_per_m: tuple = (
        0.0,
        238.7,
        318.3,
        358.1,
        437.7,
        477.5,
        636.6,
        795.8,
        1114.1,
        1273.2,
        1591.5,
        2228.2,
        3183.1,
        4774.6,
        6366.2,
        7957.7,
        15915.5,
        47746.5,
        63662.0,
        79577.5,
        159155.0,
        318310.0,
        1909860.0,
    )
    B_T: tuple = (
        0.0,
        0.2003,
        0.3204,
        0.40045,
        0.50055,
        0.5606,
        0.7908,
        0.9310,
        1.1014,
        1.2016,
        1.302,
        1.4028,
        1.524,
        1.626,
        1.698,
        1.73,
        1.87,
        2.04,
        2.07,
        2.095,
        2.2,
        2.4,
        4.4,
    )

    def B_of_H(self, H_A_per_m) -> np.ndarray:
        """T, |B| at |H| by linear interpolation of the table (for plots and checks)."""
        return np.interp(np.abs(np.asarray(H_A_per_m, dtype=float)), self.H_A_per_m, self.B_T)

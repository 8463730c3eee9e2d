"""SEP geometry (paper 3.1) and its mountings in the ring; pure numpy, no FEM library.

Every SEP is described in its own frame: origin at the centre of its working face (the site on
the ring that faces a neighbour), +x = outward normal of the face, +z = the module axis (up),
+y = z x x (tangent to the ring). All lengths in this module are in **mm** (the FEM model's unit).

Mountings (reading of the paper, docs/sep_model.md section 6.2):

* ``radial`` (default): rod along the module radius, the outer end cap's 4 x 4 mm face at the
  ring (R = 23 mm), the inner cap 12.5 mm further in. Two facing SEPs are coaxial, cap face to
  cap face. Level +1 = moment along +x (north out).
* ``axial``: rod parallel to the module axis, both caps at the rim one above the other; the
  working face is the two caps' outer 4 x 1.5 mm sides (caps 4 mm deep radially, rod centred in
  them 2 mm behind the face). Level +1 = moment along +z (north up). Needs a board at least
  12.5 mm tall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MOUNTINGS = ("radial", "axial")
DEFAULT_MOUNTING = "radial"


@dataclass(frozen=True)
class SEPGeometry:
    """Dimensions of one SEP in mm (paper 3.1).

    Attributes:
        rod_length_mm: 3/8 in Alnico 5 rod, 9.525 mm.
        rod_diameter_mm: 1/8 in, 3.175 mm.
        cap_width_mm: steel end cap 4 x 4 mm ...
        cap_thickness_mm: ... x 1.5 mm (along the rod axis).
    """

    rod_length_mm: float = 9.525
    rod_diameter_mm: float = 3.175
    cap_width_mm: float = 4.0
    cap_thickness_mm: float = 1.5

    @property
    def length_mm(self) -> float:
        """mm, rod plus both caps (12.525 mm)."""
        return self.rod_length_mm + 2.0 * self.cap_thickness_mm


@dataclass(frozen=True)
class Part:
    """One solid of an SEP in the SEP's own frame (mm).

    kind "box": lo/hi corners. kind "cyl": base point ``lo``, axis unit vector ``axis``, radius,
    height. ``role`` is "cap" or "rod".
    """

    kind: str
    role: str
    lo: tuple
    hi: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (1.0, 0.0, 0.0)
    radius: float = 0.0
    height: float = 0.0


def sep_parts(mounting: str, geom: SEPGeometry = SEPGeometry()) -> tuple[list[Part], np.ndarray]:
    """The solids of one SEP and the unit direction of its moment at level +1 (SEP frame)."""
    t, w, L, r = geom.cap_thickness_mm, geom.cap_width_mm, geom.rod_length_mm, geom.rod_diameter_mm / 2
    if mounting == "radial":
        parts = [
            Part("box", "cap", (-t, -w / 2, -w / 2), (0.0, w / 2, w / 2)),
            Part("cyl", "rod", (-t - L, 0.0, 0.0), axis=(1.0, 0.0, 0.0), radius=r, height=L),
            Part("box", "cap", (-2 * t - L, -w / 2, -w / 2), (-t - L, w / 2, w / 2)),
        ]
        return parts, np.array([1.0, 0.0, 0.0])
    if mounting == "axial":
        parts = [
            Part("box", "cap", (-w, -w / 2, L / 2), (0.0, w / 2, L / 2 + t)),
            Part("cyl", "rod", (-w / 2, 0.0, -L / 2), axis=(0.0, 0.0, 1.0), radius=r, height=L),
            Part("box", "cap", (-w, -w / 2, -L / 2 - t), (0.0, w / 2, -L / 2)),
        ]
        return parts, np.array([0.0, 0.0, 1.0])
    raise ValueError(f"unknown mounting {mounting!r}; choose one of {', '.join(MOUNTINGS)}")


def sep_centre_depth_mm(mounting: str, geom: SEPGeometry = SEPGeometry()) -> float:
    """mm, depth of the SEP's centre (its far-field dipole point) behind the working face."""
    if mounting == "radial":
        return geom.length_mm / 2
    if mounting == "axial":
        return geom.cap_width_mm / 2
    raise ValueError(f"unknown mounting {mounting!r}")


def sep_outline_mm(mounting: str, geom: SEPGeometry = SEPGeometry()) -> np.ndarray:
    """mm, (4, 2) corners of the SEP's footprint in the plane (x behind the face, y along it)."""
    w = geom.cap_width_mm
    depth = geom.length_mm if mounting == "radial" else w
    return np.array([[0.0, -w / 2], [0.0, w / 2], [-depth, w / 2], [-depth, -w / 2]])


# ---------------------------------------------------------------------------------------------
# Relative pose of two SEPs (planar), the table coordinates


#: mm, the face gap at "contact" (issue 13: 0.05 mm)
CONTACT_GAP_MM = 0.05
#: mm, smoothing and offset of the reference gap s_ref (a + b = CONTACT_GAP_MM)
SREF_A_MM = 0.01
SREF_B_MM = 0.04


def pair_placement(
    c_mm: float, h_mm: float, psi_rad: float, mounting: str, geom: SEPGeometry | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Face centres and normals (planar, mm) of SEPs a and b at table coordinates (c, h, psi).

    Bisector frame: n_m = (n_a - n_b)/|n_a - n_b| = +x, t_m = +y. n_a = rot(-psi/2) x,
    -n_b = rot(+psi/2) x, p_a = -(s, h)/2, p_b = +(s, h)/2 with s = c + s_ref(psi)
    (:func:`s_ref_mm`). Returns (p_a, n_a, p_b, n_b).
    """
    s = c_mm + s_ref_mm(psi_rad, geom)
    half = psi_rad / 2
    n_a = np.array([math.cos(-half), math.sin(-half)])
    n_b = -np.array([math.cos(half), math.sin(half)])
    p_b = np.array([s / 2, h_mm / 2])
    return -p_b, n_a, p_b, n_b


def s_ref_mm(psi_rad, geom: SEPGeometry | None = None, width_mm: float | None = None):
    """mm, smooth reference gap along the bisector: sqrt((w sin(psi/2))^2 + a^2) + b.

    a = 0.01 mm, b = 0.04 mm (a + b = the 0.05 mm contact gap at psi = 0). For two faces of width
    w turned by +-psi/2 and centred on each other (h = 0) the corners touch at s = w |sin(psi/2)|;
    s_ref lies at least b = 0.04 mm above that, so c = s - s_ref >= 0 keeps the faces apart for
    |h| <= w, and c = 0 is the 0.05 mm contact gap of aligned faces. This is where the FEM poses
    are placed; the law's own table coordinate uses ``width_mm`` = 0 (``tables.TABLE_SREF_WIDTH_MM``).
    """
    w = (geom or SEPGeometry()).cap_width_mm if width_mm is None else width_mm
    return np.sqrt((w * np.sin(np.asarray(psi_rad) / 2)) ** 2 + SREF_A_MM**2) + SREF_B_MM


def s_ref_derivative(psi_rad, geom: SEPGeometry | None = None, width_mm: float | None = None):
    """1/rad x mm, d s_ref / d psi."""
    w = (geom or SEPGeometry()).cap_width_mm if width_mm is None else width_mm
    ws = w * np.sin(np.asarray(psi_rad) / 2)
    return ws * w * np.cos(np.asarray(psi_rad) / 2) / (2 * np.sqrt(ws**2 + SREF_A_MM**2))

"""FEM studies of one mounting: calibration, single-SEP far field, faces-aligned sweeps, like poles.

Everything here needs the ``magnetics`` extra (NGSolve). Forces follow issue 13's convention in
the summaries: force along the line between the faces, attraction positive.

* :func:`calibrate_J` -- CALIBRATED constant: the rod polarisation J_full (T) at which one fully
  charged SEP pulls a large steel plate (50 x 50 x 10 mm, nonlinear 1010 steel) with 1.11 N at
  0.05 mm (paper 3.1, Fig. 3A). Command: ``donuts magnetics --mounting NAME --out DIR``.
* :func:`single_sep` -- moment, on-axis field (pole-model fit) and polarisability tensor of an SEP.
* :func:`aligned_sweep` -- faces aligned (h = 0, psi = 0), quarter model, linear superposition:
  the three level components of the force against the face gap.
* :func:`contact_states` -- nonlinear solves at given gaps for N-S, N-N, N-OFF and the plate.
* :func:`like_pole_check` -- field along the rods at N-N contact against the Alnico knee.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from donuts_mj.magnetics import fem
from donuts_mj.magnetics.geometry import sep_centre_depth_mm
from donuts_mj.magnetics.law import PLATE_PULL_N
from donuts_mj.magnetics.materials import MU0, Alnico5, alnico_major_curve, recoil_origin_H

PULL_AT_CONTACT_N = PLATE_PULL_N  # paper 3.1, Fig. 3A: 100 turns, 40 AWG, against a steel bar
CONTACT_GAP_MM = 0.05


def _aligned_scene(mounting: str, gap_mm: float, n_seps: int = 2, plate: bool = False) -> fem.Scene:
    seps = [fem.PlacedSEP(-gap_mm / 2, 0.0, 0.0)]
    if n_seps == 2:
        seps.append(fem.PlacedSEP(gap_mm / 2, 0.0, math.pi))
    if plate:
        return fem.Scene(mounting, (fem.PlacedSEP(0.0, 0.0, 0.0),), plate_gap_mm=gap_mm, quarter=True)
    return fem.Scene(mounting, tuple(seps), quarter=True)


def plate_pull(
    mounting: str,
    J_T: float,
    gap_mm: float = CONTACT_GAP_MM,
    nonlinear: bool = True,
    ms: fem.MeshSettings | None = None,
) -> float:
    """N, pull of one SEP (rod at J) on the steel plate at face gap ``gap_mm`` (attraction > 0)."""
    ms = ms or fem.MeshSettings()
    model = fem.Model(_aligned_scene(mounting, gap_mm, plate=True), ms)
    gf = model.solve_linear([[J_T]])[0]
    if nonlinear:
        gf = model.solve_nonlinear([J_T], gf0=gf)
        B = model.B_nonlinear(gf, [J_T])
    else:
        B = model.B_linear(gf, [J_T])
    F, _ = model.force_torque(B, B, "plate")
    return float(-F[0])


def calibrate_J(
    mounting: str, target_N: float = PULL_AT_CONTACT_N, ms: fem.MeshSettings | None = None, nonlinear: bool = True
) -> dict:
    """CALIBRATED: J_full (T) with plate_pull(J_full) = target (secant on sqrt(F), 2-3 solves)."""
    ms = ms or fem.MeshSettings()
    J = 1.0
    F = plate_pull(mounting, J, nonlinear=nonlinear, ms=ms)
    history = [(J, F)]
    for _ in range(3):
        J_new = J * math.sqrt(target_N / F)
        if abs(J_new - J) < 1e-4 * J:
            break
        J = J_new
        F = plate_pull(mounting, J, nonlinear=nonlinear, ms=ms)
        history.append((J, F))
    return {"J_full_T": J, "plate_pull_N": F, "history": history}


def single_sep(mounting: str, ms: fem.MeshSettings | None = None) -> dict:
    """Far-field data of one SEP at J = 1 T: moment, on-axis field, fitted pole model, polarisability.

    Pole model: charges +-q at +-l/2 from the SEP centre along the moment, q l = m. l is fitted to
    the FEM field on the face's axis (radial: along the rod; axial: in front of the face, B_z) at
    distances 2-20 mm from the face.
    """
    ms = ms or fem.MeshSettings()
    scene = fem.Scene(mounting, (fem.PlacedSEP(0.0, 0.0, 0.0),), quarter=True)
    model = fem.Model(scene, ms)
    gf = model.solve_linear([[1.0]])[0]
    m = model.moment_Am2(gf, [1.0])
    m_rod = model.moment_Am2(gf, [1.0], k=None)
    B = model.B_linear(gf, [1.0])
    xs = np.linspace(2.0, 20.0, 19)
    comp = 0 if mounting == "radial" else 2
    Bx = np.array([B(model.mesh(float(x), 0.0, 0.0))[comp] for x in xs])
    d_c = sep_centre_depth_mm(mounting)
    m_axis = float(m[comp])

    def pole_field(l_mm):
        q = m_axis / (l_mm * 1e-3)  # A m
        if mounting == "radial":
            r1 = (xs + d_c - l_mm / 2) * 1e-3
            r2 = (xs + d_c + l_mm / 2) * 1e-3
            return MU0 * q / (4 * math.pi) * (1 / r1**2 - 1 / r2**2)
        # axial: charges at (-d_c, 0, +-l/2); B_z on the x axis (z = 0)
        rho = (xs + d_c) * 1e-3
        zz = l_mm / 2 * 1e-3
        return -2 * MU0 * q / (4 * math.pi) * zz / (rho**2 + zz**2) ** 1.5

    fit = least_squares(lambda p: (pole_field(p[0]) - Bx) / np.abs(Bx), [8.0], bounds=([0.5], [2 * d_c + 12.0]))
    l_fit = float(fit.x[0])
    rel = pole_field(l_fit) / Bx - 1
    # polarisability of an OFF SEP (J = 0): uniform applied field H0 along n, t, z
    alpha = []
    for axis in range(3):
        alpha.append(_polarisability(mounting, axis, ms))
    return {
        "moment_Am2_at_1T": m_axis,
        "pole_spacing_mm": l_fit,
        "pole_fit_max_rel_err": float(np.max(np.abs(rel))),
        "axis_x_mm": xs,
        "axis_B_T": Bx,
        "alpha_m3": np.array(alpha),
        "moment_vec": m,
        "moment_all": m_rod,
    }


def _polarisability(mounting: str, axis: int, ms: fem.MeshSettings) -> float:
    """m^3, induced moment / applied H of an OFF SEP along SEP axis 0 (n), 1 (t) or 2 (z)."""
    import ngsolve as ngs

    # a field along z is odd in z: Dirichlet on the mid-plane (as for the axial mounting's moments)
    bc_mount = "axial" if axis == 2 else "radial"
    scene = fem.Scene(mounting, (fem.PlacedSEP(0.0, 0.0, 0.0),), quarter=False)
    mesh = fem.build_mesh(scene, ms)
    H0 = 1000.0  # A/m
    coord = (ngs.x, ngs.y, ngs.z)[axis] * 1e-3  # m
    dirichlet = "outer|sym_z" if bc_mount == "axial" else "outer"
    fes = ngs.H1(mesh, order=ms.order, dirichlet=dirichlet)
    model = fem.Model(scene, ms, mesh=mesh)
    u, v = fes.TnT()
    mur = model.mu_r_cf()
    a = ngs.BilinearForm(MU0 * mur * ngs.grad(u) * ngs.grad(v) * ngs.dx, symmetric=True).Assemble()
    gf = ngs.GridFunction(fes)
    gf.Set(-H0 * coord * 1e3, ngs.BND)  # phi = -H0 x (x in mm -> phi in A/m * mm units of the mesh)
    f = ngs.LinearForm(fes).Assemble()
    r = f.vec.CreateVector()
    r.data = f.vec - a.mat * gf.vec
    gf.vec.data += a.mat.Inverse(fes.FreeDofs(), inverse="sparsecholesky") * r
    H = -ngs.grad(gf)
    M = (mur - 1.0) * H
    reg = mesh.Materials("cap.*|rod.*")
    m = ngs.Integrate(M[axis] * ngs.dx(definedon=reg), mesh) * 1e-9 * 2.0
    return float(m / H0)


def aligned_sweep(mounting: str, gaps_mm, ms: fem.MeshSettings | None = None, log=print) -> dict:
    """Faces aligned: force along the line of faces on b for the components (aa, bb, ab), J = 1 T.

    Returns arrays gap_mm (G,), F (G, 3): force on b along +x (away from a) -- i.e. repulsion
    positive -- for la^2, lb^2 and la lb; the force on a for the third-law check; plate pull (G,).
    """
    ms = ms or fem.MeshSettings()
    out_F, out_Fa, out_plate = [], [], []
    for g in gaps_mm:
        model = fem.Model(_aligned_scene(mounting, g), ms)
        gfa, gfb = model.solve_linear([[1.0, 0.0], [0.0, 1.0]])
        Ba, Bb = model.B_linear(gfa, [1.0, 0.0]), model.B_linear(gfb, [0.0, 1.0])
        row, row_a = [], []
        for B1, B2, w in ((Ba, Ba, 1.0), (Bb, Bb, 1.0), (Ba, Bb, 2.0)):
            row.append(w * model.force_torque(B1, B2, 1)[0][0])
            row_a.append(w * model.force_torque(B1, B2, 0)[0][0])
        out_F.append(row)
        out_Fa.append(row_a)
        out_plate.append(plate_pull(mounting, 1.0, gap_mm=g, nonlinear=False, ms=ms))
        log(
            f"[{mounting}] aligned gap {g} mm: F_b(aa, bb, ab) = {np.round(row, 4).tolist()} N, "
            f"plate {out_plate[-1]:.4f} N (J = 1 T)"
        )
    return {
        "gap_mm": np.asarray(gaps_mm, dtype=float),
        "F_b": np.array(out_F),
        "F_a": np.array(out_Fa),
        "plate_N_at_1T": np.array(out_plate),
    }


def contact_states(
    mounting: str, J_T: float, gap_mm: float, ms: fem.MeshSettings | None = None, plate_N: float | None = None
) -> dict:
    """N, nonlinear-steel forces at one aligned gap (attraction positive): N-S, N-N, N-OFF, plate.

    Level convention: +1 north out (radial) / north up (axial); N-S = levels (+1, -1), N-N =
    (+1, +1), N-OFF = (+1, 0). Also returns the rods' on-axis field for N-N (like-pole check).
    """
    ms = ms or fem.MeshSettings()
    model = fem.Model(_aligned_scene(mounting, gap_mm), ms)
    out: dict[str, Any] = {}
    for name, levels in (("ns", (1.0, -1.0)), ("nn", (1.0, 1.0)), ("noff", (1.0, 0.0))):
        J = [J_T * levels[0], J_T * levels[1]]
        gf = model.solve_nonlinear(J)
        B = model.B_nonlinear(gf, J)
        Fb, _ = model.force_torque(B, B, 1)
        Fa, _ = model.force_torque(B, B, 0)
        out[f"{name}_N"] = float(-Fb[0])
        out[f"{name}_third_law_residual_N"] = float(Fa[0] + Fb[0])
        if name == "nn":
            s, H = model.H_along_rod(gf, 0)
            out["nn_rod_axis_mm"], out["nn_rod_H_A_per_m"] = s, H * 1.0
            # the field component along the rod's own moment direction; J > 0 along it
    out["plate_N"] = plate_N if plate_N is not None else plate_pull(mounting, J_T, gap_mm=gap_mm, nonlinear=True, ms=ms)
    out["steel"] = "nonlinear"
    return out


def free_rod_field(mounting: str, J_T: float, ms: fem.MeshSettings | None = None) -> dict:
    """A/m, field along the rod axis of an isolated SEP at J (linear: scales with J)."""
    ms = ms or fem.MeshSettings()
    scene = fem.Scene(mounting, (fem.PlacedSEP(0.0, 0.0, 0.0),), quarter=True)
    model = fem.Model(scene, ms)
    gf = model.solve_linear([[J_T]])[0]
    s, H = model.H_along_rod(gf, 0)
    return {"axis_mm": s, "H_A_per_m": H}


def like_pole_check(J_T: float, H_free, H_nn, alnico: Alnico5 | None = None) -> dict:
    """Knee check and the first-order irreversible loss of a like-pole contact.

    Two charging histories bound the state (docs/sep_model.md 6.6): (i) the pulse sets J_T and
    the rod's recoil line starts where it meets the major curve (``recoil_origin_H``); (ii) the
    SEP was charged in free space, so its recoil line starts at the *free* operating point (the
    most negative field on its axis when free). Points of the rod driven below the origin leave
    the line through the knee; their new intercept is J' = B_major(H) - mu0 mu_rec H. Returns the
    volume-average (along the axis) fractional loss of J for both readings.
    """
    alnico = alnico or Alnico5()
    H_free = np.asarray(H_free, dtype=float)
    H_nn = np.asarray(H_nn, dtype=float)
    H_origin_curve = recoil_origin_H(J_T, alnico)
    out = {
        "H_origin_curve_A_per_m": H_origin_curve,
        "H_free_min_A_per_m": float(H_free.min()),
        "H_nn_min_A_per_m": float(H_nn.min()),
        "H_free_mean_A_per_m": float(H_free.mean()),
        "H_nn_mean_A_per_m": float(H_nn.mean()),
    }
    for name, H0 in (("curve", H_origin_curve), ("free", float(H_free.min()))):
        below = H_nn < H0
        J_new = np.where(below, alnico_major_curve(H_nn, alnico) - MU0 * alnico.mu_rec * H_nn, J_T)
        J_new = np.minimum(J_new, J_T)
        out[f"loss_fraction_{name}"] = float(1.0 - J_new.mean() / J_T)
        out[f"points_below_{name}"] = int(below.sum())
    return out

"""Verification of the FEM model (issue 13 part 1); needs the ``magnetics`` extra.

``python -m experiments.magnetics_verify --out DIR [--quick] [--table-run RUN]`` runs every check
(:func:`checks`) and writes DIR/verify.json; the full run's output is committed
(docs/results/magnetics/verify.json). Every check meshes with the rule the tables use
(``fem.MeshSettings()``, docs/sep_model.md 6.3).

1. Mesh refinement: aligned contact forces (N-S, N-N, N-OFF, plate; 0.05 mm) with the default mesh
   and with every size halved, and the turned corner contact (c = 0, psi = 60 deg); target < 3 %.
2. A uniformly magnetised bare cylinder (no steel, mu_rec = 1) against magpylib: the force between
   two coaxial rods (``magpylib.getFT``) within 2 % at 1 and 5 mm (8 and 15 mm and the plain mesh
   without near-air zones reported); B at points in the air reported (there the coarse far mesh,
   not the force, limits it).
3. Maxwell stress (egg-shell) against virtual work (central difference of Pi_min under a mesh
   deformation), linear and nonlinear steel: target within 5 %.
4. Newton's third law: over every pose of a table run (``RUN/poses``; with a check that each pose
   was solved on the current rule's mesh), or at three poses solved here.
5. Air box: 60 mm against 100 mm half-width.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from donuts_mj.magnetics import fem, studies
from donuts_mj.magnetics.geometry import pair_placement
from donuts_mj.magnetics.materials import Alnico5


def _aligned_components(mounting, gap, ms, caps=True, alnico=None):
    scene = fem.Scene(
        mounting, (fem.PlacedSEP(-gap / 2, 0, 0), fem.PlacedSEP(gap / 2, 0, math.pi)), quarter=True, caps=caps
    )
    model = fem.Model(scene, ms, alnico=alnico)
    gfa, gfb = model.solve_linear([[1.0, 0.0], [0.0, 1.0]])
    Ba, Bb = model.B_linear(gfa, [1.0, 0.0]), model.B_linear(gfb, [0.0, 1.0])
    Faa = model.force_torque(Ba, Ba, 1)[0][0]
    Fbb = model.force_torque(Bb, Bb, 1)[0][0]
    Fab = 2 * model.force_torque(Ba, Bb, 1)[0][0]
    # attraction positive; self_b: b's own field on b (with no soft partner: 0 exactly)
    return {"ns": -(Faa + Fbb - Fab), "nn": -(Faa + Fbb + Fab), "noff": -Faa, "self_b": Fbb}, model


def mesh_refinement(mounting="radial", ms=None, gap=0.05) -> dict:
    ms = ms or fem.MeshSettings()
    out = {}
    for name, settings in (("default", ms), ("refined", ms.refined(0.5))):
        t0 = time.time()
        comps, model = _aligned_components(mounting, gap, settings)
        comps["plate"] = studies.plate_pull(mounting, 1.0, gap, nonlinear=False, ms=settings)
        comps["ndof"] = model.fes.ndof
        comps["seconds"] = time.time() - t0
        out[name] = comps
    out["rel_change"] = {k: abs(out["refined"][k] / out["default"][k] - 1) for k in ("ns", "nn", "noff", "plate")}
    out["passed"] = bool(max(out["rel_change"].values()) < 0.03)
    return out


#: mm, face gaps of the magpylib force check (pass/fail) and the ones only reported
MAGPYLIB_GAPS_MM = (1.0, 5.0)
MAGPYLIB_REPORTED_GAPS_MM = (8.0, 15.0)


def corner_refinement(mounting="radial", ms=None, pose=(0.0, 0.0, 60.0)) -> dict:
    """Mesh refinement at turned contact (corners 0.04 mm apart): the table's mesh rule against
    every size halved (the corner lines' fraction too); target < 3 % on the force along the
    bisector of each level component and of N-S, N-N, N-OFF."""
    from donuts_mj.magnetics.tables import solve_pose

    ms = ms or fem.MeshSettings()
    c, h, psi = pose
    out: dict[str, Any] = {"pose": list(pose)}
    for name, settings in (("default", ms), ("refined", ms.refined(0.5))):
        t0 = time.time()
        r = solve_pose(mounting, c, h, psi, settings)
        Fx = r["F_b"][:, 0]
        out[name] = {
            "F_b_x_aa_bb_ab_N": Fx.tolist(),
            "ns": float(Fx[0] + Fx[1] - Fx[2]),
            "nn": float(Fx[0] + Fx[1] + Fx[2]),
            "noff": float(Fx[0]),
            "ndof": int(r["ndof"]),
            "seconds": time.time() - t0,
        }
    d, f = out["default"], out["refined"]
    rel = {k: abs(f[k] / d[k] - 1) for k in ("ns", "nn", "noff")}
    rel |= {
        c: abs(b / a - 1)
        for c, a, b in zip(("aa", "bb", "ab"), d["F_b_x_aa_bb_ab_N"], f["F_b_x_aa_bb_ab_N"], strict=True)
    }
    out["rel_change"] = rel
    out["passed"] = bool(max(rel.values()) < 0.03)
    return out


def magpylib_cylinder(ms=None, gaps=MAGPYLIB_GAPS_MM, reported_gaps=()) -> dict:
    """Bare rods (radial geometry without caps, mu = 1): field on the axis and pair force.

    The pair is meshed by the same rule as every table pose (:func:`fem.build_mesh`: near-air
    zones and their egg-shells wherever the bodies are apart); pass/fail on ``gaps``, the forces
    at ``reported_gaps`` are reported only, and so is the same force without the near-air zones
    (``no_zones_*``) and the magnetised rod's own stress integral (``self_N``, 0 exactly here:
    the FEM's noise).
    """
    ms = ms or fem.MeshSettings()
    import magpylib as magpy

    from donuts_mj.magnetics.geometry import SEPGeometry

    g = SEPGeometry()
    L, D, t = g.rod_length_mm * 1e-3, g.rod_diameter_mm * 1e-3, g.cap_thickness_mm * 1e-3
    rigid = Alnico5(mu_rec=1.0)
    out: dict[str, Any] = {"field": [], "force": []}
    # field of one rod
    scene = fem.Scene("radial", (fem.PlacedSEP(0, 0, 0),), quarter=True, caps=False)
    model = fem.Model(scene, ms, alnico=rigid)
    gf = model.solve_linear([[1.0]])[0]
    B = model.B_linear(gf, [1.0])
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_rotvec([0.0, math.pi / 2, 0.0])  # magpylib cylinder axis z -> x

    def rod(x_centre_m, sign):
        c = magpy.magnet.Cylinder(dimension=(D, L), polarization=(0, 0, sign * 1.0))
        c.orientation = rot
        c.position = (x_centre_m, 0, 0)
        return c

    centre = -(t + L / 2)
    src = rod(centre, 1.0)
    for x_mm in (0.5, 2.0, 5.0, 10.0):
        for y_mm in (0.0, 2.0):
            b_fem = np.array(B(model.mesh(x_mm, y_mm, 0.0)))
            b_ref = src.getB((x_mm * 1e-3, y_mm * 1e-3, 0.0))
            out["field"].append(
                {
                    "x_mm": x_mm,
                    "y_mm": y_mm,
                    "fem_T": b_fem.tolist(),
                    "magpylib_T": list(b_ref),
                    "rel_err": float(np.linalg.norm(b_fem - b_ref) / np.linalg.norm(b_ref)),
                }
            )
    for gap in tuple(gaps) + tuple(reported_gaps):
        comps, pair = _aligned_components("radial", gap, ms, caps=False, alnico=rigid)
        a = rod(-gap / 2 * 1e-3 - t - L / 2, 1.0)
        b = rod(gap / 2 * 1e-3 + t + L / 2, 1.0)  # N-S: moments parallel (+x), attract
        F, _ = magpy.getFT(a, b, meshing=4000)
        ref = -float(np.asarray(F)[0])
        row = {
            "gap_mm": gap,
            "fem_ns_N": comps["ns"],
            "magpylib_N": ref,
            "rel_err": abs(comps["ns"] / ref - 1),
            "self_N": comps["self_b"],
            "checked": gap in gaps,
            "near_margin_mm": fem.near_margin_mm(pair.scene, ms),
            "ndof": pair.fes.ndof,
        }
        if row["near_margin_mm"] is not None:
            bare, bare_pair = _aligned_components("radial", gap, replace(ms, h_near_mm=None), caps=False, alnico=rigid)
            row |= {
                "no_zones_fem_ns_N": bare["ns"],
                "no_zones_rel_err": abs(bare["ns"] / ref - 1),
                "no_zones_self_N": bare["self_b"],
                "no_zones_ndof": bare_pair.fes.ndof,
            }
        out["force"].append(row)
    # pass/fail on the forces (Maxwell stress, what the tables use); point values of B in the
    # coarse far air are reported only (piecewise-linear B there)
    worst = max([f["rel_err"] for f in out["force"] if f["checked"]], default=0.0)
    out["max_force_rel_err"] = worst
    out["max_field_point_rel_err"] = max(f["rel_err"] for f in out["field"])
    out["passed"] = bool(worst < 0.02)
    return out


def maxwell_vs_virtual_work(mounting="radial", ms=None, gaps=(0.05, 0.5, 2.0), nonlinear_gap=0.05):
    ms = ms or fem.MeshSettings()
    rows = []
    for gap, nonlinear in [(g, False) for g in gaps] + [(nonlinear_gap, True)]:
        scene = fem.Scene(mounting, (fem.PlacedSEP(0, 0, 0),), plate_gap_mm=gap, quarter=True)
        model = fem.Model(scene, ms)
        J = [1.0]
        gf = model.solve_linear([J])[0]
        if nonlinear:
            gf = model.solve_nonlinear(J, gf0=gf)
            B = model.B_nonlinear(gf, J)
        else:
            B = model.B_linear(gf, J)
        f_mst = float(model.force_torque(B, B, "plate")[0][0])
        delta = min(0.005, gap / 10)
        f_vw = model.virtual_work_force_x(J, "plate", delta, nonlinear)
        rows.append(
            {
                "case": "plate",
                "gap_mm": gap,
                "nonlinear": nonlinear,
                "maxwell_N": f_mst,
                "virtual_work_N": f_vw,
                "rel_diff": abs(f_vw / f_mst - 1),
            }
        )
    worst = max(r["rel_diff"] for r in rows)
    return {"rows": rows, "max_rel_diff": worst, "passed": bool(worst < 0.05)}


def third_law(mounting="radial", ms=None, poses=((0.0, 0.0, 30.0), (0.5, 3.0, 30.0), (2.0, -3.0, 60.0))):
    ms = ms or fem.MeshSettings()
    from donuts_mj.magnetics.tables import solve_pose

    rows = []
    for c, h, psi in poses:
        r = solve_pose(mounting, c, h, psi, ms)
        d = (r["p_b"] - r["p_a"]) * 1e-3
        for i, name in enumerate(("aa", "bb", "ab")):
            Fb, Fa = r["F_b"][i], r["F_a"][i]
            tb, ta = r["tau_b"][i], r["tau_a"][i]
            resid_t = ta + tb + d[0] * Fb[1] - d[1] * Fb[0]
            rows.append(
                {
                    "pose": [c, h, psi],
                    "component": name,
                    "F_b_N": Fb.tolist(),
                    "F_a_N": Fa.tolist(),
                    "force_rel": float(np.linalg.norm(Fa + Fb) / np.linalg.norm(Fb)),
                    "torque_resid_Nm": float(resid_t),
                    "torque_scale_Nm": float(max(abs(tb), abs(ta), 1e-12)),
                }
            )
    worst = max(r["force_rel"] for r in rows)
    return {"rows": rows, "max_force_rel": worst, "passed": bool(worst < 0.03)}


def air_box(mounting="radial", ms=None, gap=0.05):
    ms = ms or fem.MeshSettings()
    out = {}
    for A in (ms.air_half_mm, 100.0):
        s = replace(ms, air_half_mm=A)
        comps, _ = _aligned_components(mounting, gap, s)
        out[f"A{A:g}"] = comps
    a, b = out[f"A{ms.air_half_mm:g}"], out["A100"]
    out["rel_change"] = {k: abs(b[k] / a[k] - 1) for k in ("ns", "nn", "noff")}
    out["passed"] = bool(max(out["rel_change"].values()) < 0.01)
    return out


def checks(quick: bool, ms, poses_dir=None) -> list:
    """(name, thunk) of every check, in the order run (the ones the mesh rules touch first)."""
    out = [
        (
            "magpylib_cylinder",
            lambda: magpylib_cylinder(
                ms, gaps=(1.0,) if quick else MAGPYLIB_GAPS_MM, reported_gaps=() if quick else MAGPYLIB_REPORTED_GAPS_MM
            ),
        ),
    ]
    if poses_dir is None:
        out.append(
            (
                "third_law",
                lambda: third_law(
                    "radial",
                    ms,
                    poses=((0.5, 3.0, 30.0),) if quick else ((0.0, 0.0, 30.0), (0.5, 3.0, 30.0), (2.0, -3.0, 60.0)),
                ),
            )
        )
    else:
        out += [
            ("third_law", lambda: third_law_from_poses(poses_dir)),
            ("table_mesh", lambda: table_mesh_check(poses_dir, "radial", ms)),
        ]
    if not quick:
        out.append(("corner_refinement", lambda: corner_refinement("radial", ms)))
    out.append(
        (
            "maxwell_vs_virtual_work",
            lambda: maxwell_vs_virtual_work(
                "radial", ms, gaps=(0.5,) if quick else (0.05, 0.5, 2.0), nonlinear_gap=0.05
            ),
        )
    )
    if not quick:
        out += [
            ("mesh_refinement", lambda: mesh_refinement("radial", ms)),
            ("mesh_refinement_axial", lambda: mesh_refinement("axial", ms)),
            ("air_box", lambda: air_box("radial", ms)),
        ]
    return out


def run_all(quick: bool = False, log=print, poses_dir=None, on_result=None) -> dict:
    """Every check (:func:`checks`); with ``poses_dir`` (a ``donuts magnetics`` run's ``poses/``)
    Newton's third law is checked over that table's poses, and each pose's mesh against the one
    the current mesh rule builds (:func:`table_mesh_check`), instead of solving three poses here.
    ``on_result(res)`` is called after each check (so that an interrupted run keeps what it
    finished)."""
    from donuts_mj.magnetics.pipeline import quick_mesh

    ms = quick_mesh() if quick else fem.MeshSettings()
    res: dict[str, Any] = {"quick": quick, "mesh_settings": asdict(ms)}
    for name, fn in checks(quick, ms, poses_dir):
        t0 = time.time()
        res[name] = fn()
        res[name]["seconds"] = round(time.time() - t0, 1)
        log(f"{name}: passed={res[name]['passed']} ({res[name]['seconds']} s)")
        if on_result is not None:
            on_result(res)
    return res


def table_mesh_check(poses_dir, mounting="radial", ms=None) -> dict:
    """Were the table's poses solved on the mesh the current rule builds? Re-meshes each pose's
    scene with ``ms`` (no solve) and compares the element count with the one the pose file holds
    (netgen meshes a given geometry deterministically)."""
    from pathlib import Path

    from donuts_mj.magnetics.tables import pose_scene

    ms = ms or fem.MeshSettings()
    rows = []
    for path in sorted(Path(poses_dir).glob("*.npz")):
        with np.load(path) as r:
            c, h, psi, ne = float(r["c"]), float(r["h"]), float(r["psi_deg"]), int(r["n_elements"])
        scene = pose_scene(mounting, c, h, psi)
        mesh = fem.build_mesh(scene, ms)
        rows.append(
            {
                "pose": [c, h, psi],
                "stored_elements": ne,
                "rule_elements": int(mesh.ne),
                "near_margin_mm": fem.near_margin_mm(scene, ms),
            }
        )
    mismatched = [r["pose"] for r in rows if r["stored_elements"] != r["rule_elements"]]
    return {
        "n_poses": len(rows),
        "n_with_near_zones": sum(r["near_margin_mm"] is not None for r in rows),
        "mismatched": mismatched,
        "rows": rows,
        "passed": bool(rows) and not mismatched,
    }


def third_law_from_poses(poses_dir) -> dict:
    """Newton's third law over every solved table pose (forces and torques of both bodies, J = 1 T).

    Criterion: |F_a + F_b| <= 3 % of |F_b| + 1 mN (the FEM's noise floor for small forces, about
    0.3-0.6 mN at J = 1 T); the relative residual above 10 mN and the absolute one are reported.
    """
    from pathlib import Path

    rows: list[dict[str, Any]] = []
    for path in sorted(Path(poses_dir).glob("*.npz")):
        with np.load(path) as r:
            d = (r["p_b"] - r["p_a"]) * 1e-3
            for i, name in enumerate(("aa", "bb", "ab")):
                Fb, Fa, tb, ta = r["F_b"][i], r["F_a"][i], float(r["tau_b"][i]), float(r["tau_a"][i])
                rows.append(
                    {
                        "pose": [float(r["c"]), float(r["h"]), float(r["psi_deg"])],
                        "component": name,
                        "F_b_N": float(np.linalg.norm(Fb)),
                        "residual_N": float(np.linalg.norm(Fa + Fb)),
                        "torque_resid_Nm": float(ta + tb + d[0] * Fb[1] - d[1] * Fb[0]),
                        "torque_scale_Nm": float(max(abs(tb), abs(ta))),
                    }
                )
    strong = [r for r in rows if r["F_b_N"] >= 0.01]
    worst_rel = max((r["residual_N"] / r["F_b_N"] for r in strong), default=0.0)
    return {
        "n_points": len(rows),
        "n_strong": len(strong),
        "max_force_rel_above_10mN": worst_rel,
        "max_residual_N": max((r["residual_N"] for r in rows), default=0.0),
        "max_torque_resid_Nm": max((abs(r["torque_resid_Nm"]) for r in rows), default=0.0),
        "max_torque_scale_Nm": max((r["torque_scale_Nm"] for r in rows), default=0.0),
        "rows": rows,
        "passed": bool(all(r["residual_N"] <= 0.03 * r["F_b_N"] + 1e-3 for r in rows)),
    }


def offset_contact_nonlinear(J_T: float, h_mm: float = 3.0, ms=None) -> dict:
    """N-S at offset contact (c = 0, h, psi = 0): linear against nonlinear steel (saturation check)."""
    ms = ms or fem.MeshSettings()
    p_a, n_a, p_b, n_b = pair_placement(0.0, h_mm, 0.0, "radial")
    scene = fem.Scene(
        "radial",
        (
            fem.PlacedSEP(p_a[0], p_a[1], math.atan2(n_a[1], n_a[0])),
            fem.PlacedSEP(p_b[0], p_b[1], math.atan2(n_b[1], n_b[0])),
        ),
    )
    model = fem.Model(scene, ms)
    J = [J_T, -J_T]
    gl = model.solve_linear([J])[0]
    Fl, _ = model.force_torque(model.B_linear(gl, J), model.B_linear(gl, J), 1, tuple(p_b))
    gn = model.solve_nonlinear(J, gf0=gl)
    Fn, _ = model.force_torque(model.B_nonlinear(gn, J), model.B_nonlinear(gn, J), 1, tuple(p_b))
    return {"h_mm": h_mm, "linear_F_b_N": Fl.tolist(), "nonlinear_F_b_N": Fn.tolist(), "ratio_x": float(Fn[0] / Fl[0])}

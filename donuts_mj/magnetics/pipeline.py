"""``donuts magnetics``: the FEM study of one mounting, resumable step by step.

Steps (each cached under ``DIR/steps`` or ``DIR/poses`` as soon as it is done, so an interrupted
run keeps what it finished and ``--resume`` goes on from there):

1. ``calibration.json``: CALIBRATED J_full, the rod polarisation at which one SEP pulls the
   steel plate with 1.11 N at 0.05 mm (nonlinear 1010 steel; linear in ``--quick``).
2. ``single.npz``: one SEP alone: moment, pole-model fit, polarisability tensor.
3. ``sweep.npz``: faces aligned, face gap 0.05-15 mm, three level components (linear steel).
4. ``contact.json``: N-S, N-N, N-OFF and the plate at 0.05 mm and 2 mm (nonlinear steel), the
   rods' field at N-N contact against the Alnico knee.
5. ``poses/``: the pose table (clearance, lateral offset, relative angle).
6. ``sep_table_<mounting>.npz`` (the table law, loadable by :func:`donuts_mj.magnetics.law.load_table`,
   plus the raw FEM points), ``force_vs_gap.png``, ``summary.json``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json
from donuts_mj.magnetics import tables
from donuts_mj.magnetics.geometry import MOUNTINGS

CONTACT_MM = 0.05
AT_2MM = 2.0


def quick_mesh():
    from donuts_mj.magnetics.fem import MeshSettings

    return MeshSettings(h_cap_mm=0.8, h_rod_mm=1.6, h_plate_mm=3.0, h_air_mm=15.0, air_half_mm=40.0, h_near_mm=1.6)


QUICK_POSE_GRID = tables.Grid(c_mm=(0.0, 2.0, 15.0), h_mm=(-3.0, 0.0, 3.0), psi_deg=(-30.0, 0.0, 30.0))


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


def _cached_json(path: Path, compute, log):
    if path.exists():
        return json.loads(path.read_text())
    t0 = time.time()
    value = _jsonable(compute())
    atomic_write_json(path, value)
    log(f"  wrote {path.name} ({time.time() - t0:.0f} s)")
    return value


def _cached_npz(path: Path, compute, log):
    if path.exists():
        with np.load(path) as d:
            return {k: d[k] for k in d.files}
    t0 = time.time()
    value = compute()
    tables.atomic_savez(path, **value)
    log(f"  wrote {path.name} ({time.time() - t0:.0f} s)")
    return value


def check_out_dir(out_dir: Path, resume: bool) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise DonutsError(f"output path {str(out_dir)!r} exists and is not a folder")
    if out_dir.exists() and any(out_dir.iterdir()) and not resume:
        raise DonutsError(
            f"output folder {str(out_dir)!r} is not empty; use --resume to continue it or choose another folder"
        )


def run(mounting: str, out_dir: Path, quick: bool = False, resume: bool = False, table: bool = True, log=print) -> dict:
    """The whole study of one mounting; returns the summary (also written to DIR/summary.json)."""
    from donuts_mj.magnetics import fem, studies

    if mounting not in MOUNTINGS:
        raise DonutsError(f"unknown mounting {mounting!r}; choose one of {', '.join(MOUNTINGS)}")
    fem.require_ngsolve()
    out_dir = Path(out_dir)
    check_out_dir(out_dir, resume)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta_path = out_dir / "steps" / "run.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("mounting") != mounting or meta.get("quick") != quick:
            raise DonutsError(
                f"{out_dir} holds a run with mounting={meta.get('mounting')} quick={meta.get('quick')};"
                " resume it with the same options or choose another folder"
            )
    else:
        atomic_write_json(meta_path, {"mounting": mounting, "quick": quick})
    ms = quick_mesh() if quick else fem.MeshSettings()
    nonlinear = not quick
    steps = out_dir / "steps"
    t_start = time.time()
    load = os.getloadavg()[0]

    log(f"[{mounting}] 1/6 calibration (steel plate, {'nonlinear' if nonlinear else 'linear'} steel)")
    cal = _cached_json(
        steps / "calibration.json", lambda: studies.calibrate_J(mounting, ms=ms, nonlinear=nonlinear), log
    )
    J = float(cal["J_full_T"])
    log(f"[{mounting}]   J_full = {J:.4f} T (plate pull {cal['plate_pull_N']:.4f} N)")

    log(f"[{mounting}] 2/6 single SEP (moment, pole fit, polarisability)")
    single = _cached_npz(steps / "single.npz", lambda: studies.single_sep(mounting, ms), log)

    log(f"[{mounting}] 3/6 faces-aligned sweep")
    gaps = tables.QUICK_SWEEP_GAPS_MM if quick else tables.SWEEP_GAPS_MM
    sweep = _cached_npz(steps / "sweep.npz", lambda: studies.aligned_sweep(mounting, gaps, ms, log=log), log)

    log(f"[{mounting}] 4/6 contact states and like-pole check")

    def contact():
        free = studies.free_rod_field(mounting, J, ms)
        out = {"free_rod_axis_mm": free["axis_mm"], "free_rod_H_A_per_m": free["H_A_per_m"]}
        # nonlinear steel at contact (where saturation could matter); at 2 mm the linear sweep
        # (the nonlinear plate pull differs from the linear one by 0.2 % already at contact)
        if nonlinear:
            out[f"gap_{CONTACT_MM}"] = studies.contact_states(mounting, J, CONTACT_MM, ms, plate_N=cal["plate_pull_N"])
        else:
            out[f"gap_{CONTACT_MM}"] = _linear_contact(sweep, single, J, CONTACT_MM, mounting, ms)
        out[f"gap_{AT_2MM}"] = _linear_contact(sweep, single, J, AT_2MM, mounting, ms)
        lin0 = _linear_contact(sweep, single, J, CONTACT_MM, mounting, ms, with_field=False)
        out["linear_at_contact"] = lin0
        out["like_pole"] = studies.like_pole_check(J, free["H_A_per_m"], out[f"gap_{CONTACT_MM}"]["nn_rod_H_A_per_m"])
        return out

    cont = _cached_json(steps / "contact.json", contact, log)

    table_path = None
    if table:
        grid = QUICK_POSE_GRID if quick else tables.FULL_GRID
        log(f"[{mounting}] 5/6 pose table: {len(grid.solved_poses())} poses")
        tables.run_pose_table(mounting, out_dir, grid, ms, resume=True, log=log)
        log(f"[{mounting}] 6/6 table law, figures, summary")
        poses = tables.load_poses(out_dir / "poses", grid)
        tab, diag = tables.assemble_table(mounting, poses, grid, single, J)
        table_path = out_dir / f"sep_table_{mounting}.npz"
        sweep_scaled = {f"sweep_{k}": np.asarray(v) for k, v in sweep.items()}
        tables.atomic_savez(
            table_path,
            **tab,
            **tables.raw_points(poses),
            **sweep_scaled,
            **{f"diag_{k}": v for k, v in diag.items()},
            quick=np.array(quick),
        )
        from donuts_mj.magnetics import law

        cmp = tables.compare_with_fem(law.load_table(path=table_path), poses)
        atomic_write_json(out_dir / "law_vs_fem.json", _jsonable(cmp))
    else:
        log(f"[{mounting}] 5/6 pose table skipped (--no-table); 6/6 figures, summary")
    summary = make_summary(mounting, table_path, cal, cont, sweep, single, quick)
    if table:
        summary["law_vs_fem"] = {k: v for k, v in cmp.items() if k != "rows"}
    summary["wall_s"] = round(time.time() - t_start, 1)
    summary["load_at_start"] = round(load, 2)
    make_figure(table_path, sweep, J, out_dir / "force_vs_gap.png", mounting)
    atomic_write_json(out_dir / "summary.json", _jsonable(summary))
    return summary


def _linear_contact(sweep, single, J, gap, mounting, ms, with_field=True):
    """Aligned forces from the linear sweep at the sweep gap nearest ``gap`` (superposition)."""
    from donuts_mj.magnetics import studies

    g = np.asarray(sweep["gap_mm"])
    i = int(np.argmin(np.abs(g - gap)))
    Faa, Fbb, Fab = np.asarray(sweep["F_b"])[i]
    J2 = J * J
    out = {
        "ns_N": -J2 * (Faa + Fbb - Fab),
        "nn_N": -J2 * (Faa + Fbb + Fab),
        "noff_N": -J2 * Faa,
        "plate_N": J2 * float(np.asarray(sweep["plate_N_at_1T"])[i]),
        "gap_used_mm": float(g[i]),
        "steel": "linear",
    }
    if with_field and abs(gap - CONTACT_MM) < 1e-9:
        from donuts_mj.magnetics import fem

        model = fem.Model(studies._aligned_scene(mounting, gap), ms)
        gf = model.solve_linear([[J, J]])[0]
        s, H = model.H_along_rod(gf, 0)
        out["nn_rod_axis_mm"], out["nn_rod_H_A_per_m"] = s, H
    return out


def dipole_law_values(gaps_mm, levels):
    """N, today's point-dipole law (donuts_mj.magnets.law, default SEPParams) for aligned faces, attraction > 0."""
    from donuts_mj.magnets.law import SEPParams, sep_forces

    params = SEPParams()
    out = []
    for g in np.atleast_1d(gaps_mm):
        pos = np.array([[0.0, 0.0], [g * 1e-3, 0.0]])
        normal = np.array([[1.0, 0.0], [-1.0, 0.0]])
        F, _ = sep_forces(pos, normal, np.array(levels, dtype=float), np.array([0, 1]), params)
        out.append(-F[1, 0])
    return np.array(out)


def _flip_row(sweep, J, gap):
    """N, force on an SEP at +1 from a partner passing through the levels of a flip (-1 ... +1)."""
    g = np.asarray(sweep["gap_mm"])
    i = int(np.argmin(np.abs(g - gap)))
    Faa, Fbb, Fab = np.asarray(sweep["F_b"])[i]
    levels = (-1.0, -0.6, -0.2, 0.0, 0.2, 0.6, 1.0)
    return {
        "partner_level": list(levels),
        "linear_steel": True,
        "force_N": [float(-J * J * (Faa + lb * lb * Fbb + lb * Fab)) for lb in levels],
    }


def make_summary(mounting, table_path, cal, cont, sweep, single, quick) -> dict:
    from donuts_mj.magnetics import law
    from donuts_mj.magnets.law import SEPParams, steel_pull

    tab = law.load_table(path=table_path) if table_path is not None else None
    c0, c2 = cont[f"gap_{CONTACT_MM}"], cont[f"gap_{AT_2MM}"]
    lp = cont["like_pole"]
    s = {
        "mounting": mounting,
        "quick": quick,
        "steel_model": "linear (mu_r 1000)" if quick else "nonlinear FEMM 1010 curve",
        "J_full_T": cal["J_full_T"],
        "J_full_CALIBRATED_by": f"donuts magnetics --mounting {mounting} --out DIR (plate pull 1.11 N at 0.05 mm)",
        "steel_plate_contact_N": c0["plate_N"],
        "ns_contact_N": c0["ns_N"],
        "nn_contact_N": c0["nn_N"],
        "noff_contact_N": c0["noff_N"],
        "ns_at_2mm_N": c2["ns_N"],
        "nn_at_2mm_N": c2["nn_N"],
        "noff_at_2mm_N": c2["noff_N"],
        "steel_plate_at_2mm_N": c2["plate_N"],
        "table_law": None
        if tab is None
        else {
            "ns_contact_N": float(law.aligned_force_N(tab, CONTACT_MM, 1, -1)[0]),
            "nn_contact_N": float(law.aligned_force_N(tab, CONTACT_MM, 1, 1)[0]),
            "noff_contact_N": float(law.aligned_force_N(tab, CONTACT_MM, 1, 0)[0]),
            "ns_at_2mm_N": float(law.aligned_force_N(tab, AT_2MM, 1, -1)[0]),
            "nn_at_2mm_N": float(law.aligned_force_N(tab, AT_2MM, 1, 1)[0]),
        },
        "linear_steel_at_contact": cont.get("linear_at_contact"),
        "dipole_law": {
            "steel_plate_contact_N": float(steel_pull(CONTACT_MM * 1e-3, 1.0, SEPParams())),
            "ns_contact_N": float(dipole_law_values(CONTACT_MM, (1, -1))[0]),
            "nn_contact_N": float(dipole_law_values(CONTACT_MM, (1, 1))[0]),
            "noff_contact_N": float(dipole_law_values(CONTACT_MM, (1, 0))[0]),
            "ns_at_2mm_N": float(dipole_law_values(AT_2MM, (1, -1))[0]),
            "nn_at_2mm_N": float(dipole_law_values(AT_2MM, (1, 1))[0]),
        },
        "flip_at_contact_N": _flip_row(sweep, cal["J_full_T"], CONTACT_MM),
        "flip_at_2mm_N": _flip_row(sweep, cal["J_full_T"], AT_2MM),
        "third_law_residual_contact_N": {k: c0.get(f"{k}_third_law_residual_N") for k in ("ns", "nn", "noff")},
        "moment_full_Am2": float(single["moment_Am2_at_1T"]) * cal["J_full_T"],
        "pole_spacing_mm": float(tab.pole_spacing_mm) if tab is not None else float(single["pole_spacing_mm"]),
        "pole_spacing_from": "fit to the FEM cross force at c = 8, 15 mm"
        if tab is not None
        else "fit to the FEM on-axis field (single SEP)",
        "polarisability_m3": np.asarray(single["alpha_m3"]).tolist(),
        "like_pole": lp,
        "calibration_history": cal["history"],
    }
    return s


def make_figure(table_path, sweep, J, path, mounting):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from donuts_mj.calibrate import save_figure
    from donuts_mj.magnetics import law
    from donuts_mj.magnets.law import SEPParams, steel_pull

    tab = law.load_table(path=table_path) if table_path is not None else None
    g = np.asarray(sweep["gap_mm"])
    Faa, Fbb, Fab = (np.asarray(sweep["F_b"])[:, i] for i in range(3))
    gg = np.geomspace(CONTACT_MM, 15.0, 120)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    ax = axes[0]
    pairs = [
        ((1, -1), "N-S"),
        ((1, 1), "N-N"),
        ((1, 0), "N-OFF"),
        ((1, -0.5), "N + partial (-0.5)"),
        ((1, 0.5), "N + partial (+0.5)"),
    ]
    for (la, lb), name in pairs:
        fem_F = -J * J * (la * la * Faa + lb * lb * Fbb + la * lb * Fab)
        if tab is not None:
            line = ax.plot(gg, law.aligned_force_N(tab, gg, la, lb), label=f"{name}: table law")[0]
            ax.plot(g, fem_F, "o", color=line.get_color(), ms=4)
        else:
            line = ax.plot(g, fem_F, "o-", ms=4, label=f"{name}: FEM")[0]
        ax.plot(gg, dipole_law_values(gg, (la, lb)), "--", color=line.get_color(), lw=1)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xscale("log")
    ax.set_xlabel("face gap [mm]")
    ax.set_ylabel("force along the faces' line [N], attraction > 0")
    ax.set_title(f"two SEPs, faces aligned ({mounting}); dots FEM, dashed dipole law")
    ax.legend(fontsize=7)
    ax = axes[1]
    plate = np.asarray(sweep["plate_N_at_1T"]) * J * J
    ax.plot(g, plate, "o-", label="FEM (linear steel), steel plate")
    ax.plot(gg, steel_pull(gg * 1e-3, 1.0, SEPParams()), "--", label="dipole law steel_pull")
    ax.axhline(1.11, color="grey", lw=0.5, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("face gap [mm]")
    ax.set_ylabel("pull on a steel plate [N]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)

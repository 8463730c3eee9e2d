"""Calibrate the SEP force law against the SEP geometry, with magpylib as the external reference.

What it does (``donuts calibrate magnet --out DIR [--quick]``; docs/sep_model.md explains it):

1. magpylib force between two facing SEPs against the face gap, for two bracketing idealisations
   of the steel end caps (magpylib has no soft-iron material):
   * ``pole``: the caps are ideal pole pieces: each SEP is a 4 x 4 mm cuboid as long as rod plus
     caps (12.5 mm), uniformly polarised so that it carries the rod's flux;
   * ``spacer``: the caps are non-magnetic: the bare Alnico rod sits 1.5 mm behind the face.
   By the image method, the pull of an SEP on a steel bar at gap g equals the pull between two
   facing SEPs at face gap 2 g (ideal soft-iron half-space), so one curve serves both.
2. Fits the falloff length (depth of the point dipole) to the shape of each curve between contact
   and the distance to the next SEP of a touching module, and finds the falloff at which the
   point-dipole law reproduces magpylib's force on that next SEP (ring geometry, 30 deg apart).
3. Moment consistency: the polarisation the rod needs for 1.11 N at contact (pole model) gives its
   true dipole moment; the contact-calibrated point dipole has m0 ~ falloff^2, so that moment
   fixes a falloff too, and Alnico 5's remanence bounds it from above.
4. Writes magnet_force_vs_gap.csv, magnet_falloff_sensitivity.csv, calibrate_magnet.png and
   summary.json (key ``pull_at_contact_N``: the model's steel pull at contact).
5. The two force laws of the simulator side by side (``SEPParams.law``, docs/sep_model.md section
   7): the FEM table law, the point-dipole law and magpylib (both idealisations, scaled to 1.11 N
   at contact; magpylib has no soft iron, so no N-OFF curve and N-N = -N-S) for faces aligned,
   N-S, N-N and N-OFF, beside the FEM points the table was built from (the shipped table's
   faces-aligned sweep, linear steel, and the run's nonlinear contact and 2 mm forces,
   ``donuts_mj/magnetics/data/summary_radial.json``): magnet_laws_vs_gap.csv,
   calibrate_magnet_laws.png, summary key ``laws``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import brentq, least_squares

from donuts_mj.calibrate import prepare_out_dir, save_figure, write_csv, write_summary
from donuts_mj.magnets.law import MU0, SEPParams, sep_forces, steel_pull

INCH_M = 0.0254
ROD_LENGTH_M = 0.375 * INCH_M  # m, Alnico 5 rod, 3/8 in (paper 3.1)
ROD_DIAMETER_M = 0.125 * INCH_M  # m, 1/8 in
CAP_SIDE_M = 4.0e-3  # m, steel end cap 4 x 4 x 1.5 mm
CAP_THICKNESS_M = 1.5e-3  # m
ALNICO5_BR_T = 1.25  # T, remanence of Alnico 5 (datasheet value, 1.24-1.28 T)
RING_RADIUS_M = 0.023  # m, SEP faces on a 46 mm diameter circle (paper 3.1)
NEIGHBOUR_ANGLE_RAD = 2.0 * math.pi / 12  # rad, the next SEP on the ring
# face gap range of the shape fit: contact up to the face distance from a touching module's SEP
# to the next SEP on this ring, 2 R sin(15 deg) = 11.9 mm
FIT_MAX_GAP_M = 0.012
FAR_GAPS_M = (0.05, 0.10)  # m, face gaps between which the far-field log-log slope is measured
SENSITIVITY_FALLOFFS_M = (2e-3, 2.5e-3, 3e-3, 3.5e-3, 4e-3, 5e-3, 6e-3, 7e-3, 8e-3)
GAP_10MM_M = 0.010  # m, face gap of the "neighbour-magnet pull ~10 mm away" figure of merit

ROD_VOLUME_M3 = math.pi / 4 * ROD_DIAMETER_M**2 * ROD_LENGTH_M
SEP_LENGTH_M = ROD_LENGTH_M + 2 * CAP_THICKNESS_M  # m, cap face to cap face
SEP_CENTRE_DEPTH_M = SEP_LENGTH_M / 2  # m, rod centre behind the face: far-field dipole position
REFERENCE_MODELS = ("pole", "spacer")


# ---------------------------------------------------------------------------------------------
# magpylib references (all at rod polarisation 1 T; forces scale with J^2)


def _sep_magnet(model: str, face_xy, normal_xy, j_rod_T: float):
    """magpylib magnet for one SEP with its face centre at face_xy (m) and outward normal."""
    import magpylib as magpy
    from scipy.spatial.transform import Rotation

    normal = np.array([normal_xy[0], normal_xy[1], 0.0])
    angle = math.atan2(normal[1], normal[0])
    orientation = Rotation.from_rotvec([0.0, 0.0, angle]) * Rotation.from_rotvec([0.0, math.pi / 2, 0.0])
    magnet: magpy.magnet.Cuboid | magpy.magnet.Cylinder
    if model == "pole":
        flux_scale = (math.pi / 4 * ROD_DIAMETER_M**2) / CAP_SIDE_M**2  # same flux as the rod
        magnet = magpy.magnet.Cuboid(
            dimension=(CAP_SIDE_M, CAP_SIDE_M, SEP_LENGTH_M), polarization=(0.0, 0.0, j_rod_T * flux_scale)
        )
    elif model == "spacer":
        magnet = magpy.magnet.Cylinder(dimension=(ROD_DIAMETER_M, ROD_LENGTH_M), polarization=(0.0, 0.0, j_rod_T))
    else:
        raise ValueError(model)
    magnet.orientation = orientation
    magnet.position = np.array([face_xy[0], face_xy[1], 0.0]) - SEP_CENTRE_DEPTH_M * normal
    return magnet


def reference_pair_force(model: str, gaps_m: np.ndarray, meshing: int) -> np.ndarray:
    """N, magpylib attraction between two facing, aligned SEPs (rod at 1 T) at face gaps gaps_m."""
    import magpylib as magpy

    source = _sep_magnet(model, (0.0, 0.0), (1.0, 0.0), 1.0)
    target = _sep_magnet(model, (0.0, 0.0), (-1.0, 0.0), -1.0)  # faces -x, moment +x
    target.position = np.array([[g + SEP_CENTRE_DEPTH_M, 0.0, 0.0] for g in gaps_m])
    force, _ = magpy.getFT(source, target, meshing=meshing, squeeze=False)
    return -np.asarray(force).reshape(len(gaps_m), 3)[:, 0]


def _ring_neighbour_layout():
    """Face points, normals and levels: [j's contact SEP, i's next SEP]; modules touching."""
    a = NEIGHBOUR_ANGLE_RAD
    pos = np.array([[RING_RADIUS_M, 0.0], [RING_RADIUS_M * math.cos(a), RING_RADIUS_M * math.sin(a)]])
    normal = np.array([[-1.0, 0.0], [math.cos(a), math.sin(a)]])
    level = np.array([-1.0, 1.0])  # j's contact SEP attracts i's north contact SEP
    return pos, normal, level


def reference_neighbour_force(model: str, meshing: int) -> float:
    """N, |force| of a touching module's contact SEP on the next SEP of this ring (rod at 1 T)."""
    import magpylib as magpy

    pos, normal, level = _ring_neighbour_layout()
    source = _sep_magnet(model, pos[0], normal[0], level[0])
    target = _sep_magnet(model, pos[1], normal[1], level[1])
    force, _ = magpy.getFT(source, target, meshing=meshing)
    return float(np.linalg.norm(np.asarray(force)[:2]))


# ---------------------------------------------------------------------------------------------
# point-dipole model figures of merit


def model_pair_force(params: SEPParams, gaps_m, level_a: float = 1.0, level_b: float = -1.0) -> np.ndarray:
    """N, attraction (positive) between two facing SEPs at face gaps gaps_m (default N facing S)."""
    gaps = np.atleast_1d(np.asarray(gaps_m, dtype=float))
    out = np.empty(len(gaps))
    normal = np.array([[1.0, 0.0], [-1.0, 0.0]])
    for k, g in enumerate(gaps):
        pos = np.array([[0.0, 0.0], [g, 0.0]])
        force, _ = sep_forces(pos, normal, np.array([level_a, level_b]), np.array([0, 1]), params)
        out[k] = force[0, 0]
    return out


def model_neighbour_force(params: SEPParams) -> float:
    """N, |force| of a touching module's contact SEP on the next SEP of this ring (model)."""
    pos, normal, level = _ring_neighbour_layout()
    force, _ = sep_forces(pos, normal, level, np.array([0, 1]), params)
    return float(np.linalg.norm(force[1]))


def fit_falloff(gaps_m: np.ndarray, force_N: np.ndarray) -> float:
    """m, falloff d that best fits F ~ K / (2 d + gap)^4 to force_N (least squares on log F)."""

    def residual(p):
        log_k, d = p
        return np.log(force_N) - (log_k - 4.0 * np.log(2.0 * d + gaps_m))

    guess = [math.log(force_N[0]) + 4 * math.log(8e-3), 4e-3]
    return float(least_squares(residual, guess, bounds=([-np.inf, 1e-5], [np.inf, 0.05])).x[1])


def falloff_for_moment(moment_Am2: float, params: SEPParams) -> float:
    """m, falloff at which the contact-calibrated point dipole has this moment (m0 ~ d^2)."""
    return params.falloff_m * math.sqrt(moment_Am2 / params.moment_Am2)


def log_slope(x: np.ndarray, y: np.ndarray) -> float:
    """d log y / d log x between the first and last sample."""
    return float(math.log(y[-1] / y[0]) / math.log(x[-1] / x[0]))


# ---------------------------------------------------------------------------------------------


def run(out_dir: Path, quick: bool) -> dict:
    """Run the magnet calibration; write CSVs, calibrate_magnet.png and summary.json into out_dir."""
    import magpylib as magpy

    out_dir = prepare_out_dir(out_dir)
    params = SEPParams()
    meshing = 1000 if quick else 8000
    gaps = np.concatenate([[0.0], np.geomspace(2e-4, 0.1, 30 if quick else 120)])
    f0 = params.pull_at_contact_N

    ref = {m: reference_pair_force(m, gaps, meshing) for m in REFERENCE_MODELS}
    ref_nb = {m: reference_neighbour_force(m, meshing) for m in REFERENCE_MODELS}
    # rod polarisation that gives the measured contact pull (pull on steel at contact = pair
    # force at face gap 0 by the image method), and the moment it implies
    j_rod = {m: math.sqrt(f0 / ref[m][0]) for m in REFERENCE_MODELS}
    scaled = {m: ref[m] * f0 / ref[m][0] for m in REFERENCE_MODELS}  # N, scaled to 1.11 N at contact
    nb_scaled = {m: ref_nb[m] * f0 / ref[m][0] for m in REFERENCE_MODELS}  # N
    fit_mask = gaps <= FIT_MAX_GAP_M + 1e-12
    d_fit = {m: fit_falloff(gaps[fit_mask], ref[m][fit_mask]) for m in REFERENCE_MODELS}

    def neighbour_match(m: str) -> float:
        return float(brentq(lambda d: model_neighbour_force(replace(params, falloff_m=d)) - nb_scaled[m], 1e-3, 1e-2))

    d_nb = {m: neighbour_match(m) for m in REFERENCE_MODELS}
    moment_pole = j_rod["pole"] * ROD_VOLUME_M3 / MU0  # A m^2
    moment_max = ALNICO5_BR_T * ROD_VOLUME_M3 / MU0  # A m^2, rod fully saturated
    d_moment = falloff_for_moment(moment_pole, params)
    d_max = falloff_for_moment(moment_max, params)

    # model curves with the chosen parameters; the law is drawn without its cutoff (a marked line)
    law = replace(params, cutoff_m=1.0)
    model_pair = model_pair_force(law, gaps)
    model_steel = steel_pull(gaps, 1.0, params)
    model_ferrous = model_pair_force(law, gaps, 1.0, 0.0)
    ref_steel = {m: np.interp(2 * gaps, gaps, scaled[m], right=np.nan) for m in REFERENCE_MODELS}

    far = (gaps >= FAR_GAPS_M[0] - 1e-12) & (gaps <= FAR_GAPS_M[1] + 1e-12)
    far_idx = np.flatnonzero(far)[[0, -1]]
    slope_ref = log_slope(gaps[far_idx] + SEP_LENGTH_M, ref["pole"][far_idx])
    slope_model = log_slope(gaps[far_idx] + 2 * params.falloff_m, model_pair[far_idx])
    slope_ferrous = log_slope(gaps[far_idx] + 2 * params.falloff_m, model_ferrous[far_idx])

    write_csv(
        out_dir / "magnet_force_vs_gap.csv",
        zip(
            gaps,
            scaled["pole"],
            scaled["spacer"],
            model_pair,
            model_ferrous,
            model_steel,
            ref_steel["pole"],
            strict=True,
        ),
        [
            "face_gap_m",
            "magpylib_pole_pair_N",
            "magpylib_spacer_pair_N",
            "model_pair_N",
            "model_ferrous_pair_N",
            "model_steel_N",
            "magpylib_pole_steel_N",
        ],
    )

    sens_rows = []
    for d in SENSITIVITY_FALLOFFS_M:
        p = replace(params, falloff_m=d)
        sens_rows.append(
            (
                d,
                p.moment_Am2,
                p.moment_Am2 / moment_max,
                float(steel_pull(0.0, 1.0, p)),
                float(model_pair_force(p, [GAP_10MM_M])[0]),
                model_neighbour_force(p),
                float(model_pair_force(p, [GAP_10MM_M], 1.0, 0.0)[0]),
            )
        )
    write_csv(
        out_dir / "magnet_falloff_sensitivity.csv",
        sens_rows,
        [
            "falloff_m",
            "moment_Am2",
            "moment_over_saturated_rod",
            "steel_pull_contact_N",
            "pair_pull_10mm_N",
            "ring_neighbour_force_N",
            "ferrous_pull_10mm_N",
        ],
    )

    summary = {
        "pull_at_contact_N": float(steel_pull(0.0, 1.0, params)),
        "falloff_m": params.falloff_m,
        "ferrous_fraction": params.ferrous_fraction,
        "cutoff_m": params.cutoff_m,
        "moment_Am2": params.moment_Am2,
        "falloff_fit_pole_m": d_fit["pole"],
        "falloff_fit_spacer_m": d_fit["spacer"],
        "falloff_neighbour_pole_m": d_nb["pole"],
        "falloff_neighbour_spacer_m": d_nb["spacer"],
        "falloff_from_moment_m": d_moment,
        "falloff_max_saturated_rod_m": d_max,
        "falloff_far_field_centre_m": SEP_CENTRE_DEPTH_M,
        "rod_polarisation_for_contact_pull_pole_T": j_rod["pole"],
        "rod_polarisation_for_contact_pull_spacer_T": j_rod["spacer"],
        "alnico5_remanence_T": ALNICO5_BR_T,
        "rod_moment_pole_Am2": moment_pole,
        "rod_moment_saturated_Am2": moment_max,
        "pair_pull_10mm_N": float(model_pair_force(params, [GAP_10MM_M])[0]),
        "pair_pull_10mm_magpylib_pole_N": float(np.interp(GAP_10MM_M, gaps, scaled["pole"])),
        "pair_pull_10mm_magpylib_spacer_N": float(np.interp(GAP_10MM_M, gaps, scaled["spacer"])),
        "ring_neighbour_force_N": model_neighbour_force(params),
        "ring_neighbour_force_magpylib_pole_N": nb_scaled["pole"],
        "ring_neighbour_force_magpylib_spacer_N": nb_scaled["spacer"],
        "ferrous_pull_at_contact_N": float(model_ferrous[0]),
        "far_field_slope_magpylib": slope_ref,
        "far_field_slope_model": slope_model,
        "far_field_slope_model_ferrous": slope_ferrous,
        "far_field_gaps_m": list(FAR_GAPS_M),
        "magpylib_version": magpy.__version__,
        "magpylib_meshing": meshing,
        "force_method": "magpylib.getFT (target meshed into cells, B-gradient by finite differences)",
        "quick": bool(quick),
    }

    fig = _figure(gaps, scaled, model_pair, model_ferrous, model_steel, ref_steel, sens_rows, summary, params)
    save_figure(fig, out_dir / "calibrate_magnet.png")
    summary["laws"] = law_comparison(out_dir, gaps, scaled)
    write_summary(out_dir, summary)
    return summary


# ---------------------------------------------------------------------------------------------
# the table law against the dipole law and magpylib (docs/sep_model.md section 7)

#: faces aligned, levels (a, b): +1 north out, 0 off
STATE_PAIRS = {"N-S": (1.0, -1.0), "N-N": (1.0, 1.0), "N-OFF": (1.0, 0.0)}
CONTACT_GAP_M = 0.05e-3  # m, "contact" of the FEM tables (faces 0.05 mm apart)
GAP_2MM_M = 2.0e-3


def fem_points(mounting: str = "radial") -> dict:
    """The FEM forces the table was built from, faces aligned, attraction > 0 (N, at J_full):
    the table's linear-steel sweep (``sweep_gap_mm`` and per state pair) and the run's
    nonlinear-steel forces at contact and 2 mm (the shipped ``summary_<mounting>.json``)."""
    import json
    from importlib import resources

    from donuts_mj.magnetics.law import table_path

    with np.load(table_path(mounting), allow_pickle=False) as data:
        gap_mm = np.asarray(data["sweep_gap_mm"], dtype=float)
        F_b = np.asarray(data["sweep_F_b"], dtype=float)  # components la^2, lb^2, la lb at 1 T
        J2 = float(data["J_full_T"]) ** 2
    sweep = {
        state: -J2 * (la * la * F_b[:, 0] + lb * lb * F_b[:, 1] + la * lb * F_b[:, 2])
        for state, (la, lb) in STATE_PAIRS.items()
    }
    summ = json.loads((resources.files("donuts_mj.magnetics") / "data" / f"summary_{mounting}.json").read_text())
    nonlinear = {
        "N-S": (summ["ns_contact_N"], summ["ns_at_2mm_N"]),
        "N-N": (summ["nn_contact_N"], summ["nn_at_2mm_N"]),
        "N-OFF": (summ["noff_contact_N"], summ["noff_at_2mm_N"]),
    }
    return {
        "sweep_gap_m": gap_mm * 1e-3,
        "sweep_N": sweep,
        "nonlinear_gap_m": np.array([CONTACT_GAP_M, GAP_2MM_M]),
        "nonlinear_N": {k: np.array(v) for k, v in nonlinear.items()},
    }


def law_comparison(out_dir: Path, gaps_m: np.ndarray, magpylib_scaled: dict) -> dict:
    """Force against face gap, faces aligned, for both laws of the simulator, magpylib and the FEM;
    writes magnet_laws_vs_gap.csv and calibrate_magnet_laws.png, returns the summary entry."""
    table = SEPParams(law="table", cutoff_m=1.0)  # drawn without the cutoff, as the dipole law above
    dipole = SEPParams(cutoff_m=1.0)
    g = np.unique(np.concatenate([gaps_m, [CONTACT_GAP_M, GAP_2MM_M]]))
    curves = {
        (law, state): model_pair_force(p, g, la, lb)
        for law, p in (("table", table), ("dipole", dipole))
        for state, (la, lb) in STATE_PAIRS.items()
    }
    mag = {m: np.interp(g, gaps_m, magpylib_scaled[m]) for m in REFERENCE_MODELS}
    fem = fem_points(table.mounting)
    cols = (
        ["face_gap_m"]
        + [f"{law}_{state.replace('-', '')}_N" for (law, state) in curves]
        + [f"magpylib_{m}_NS_N" for m in REFERENCE_MODELS]
    )
    write_csv(out_dir / "magnet_laws_vs_gap.csv", zip(g, *curves.values(), *mag.values(), strict=True), cols)
    at = {name: int(np.argmin(np.abs(g - x))) for name, x in (("contact", CONTACT_GAP_M), ("2mm", GAP_2MM_M))}
    out: dict = {"contact_gap_m": CONTACT_GAP_M, "table_mounting": table.mounting}
    for law in ("table", "dipole"):
        for state in STATE_PAIRS:
            for where, k in at.items():
                out[f"{law}_{state.replace('-', '').lower()}_{where}_N"] = float(curves[(law, state)][k])
        out[f"{law}_like_over_unlike_at_contact"] = float(
            -curves[(law, "N-N")][at["contact"]] / curves[(law, "N-S")][at["contact"]]
        )
    for state in STATE_PAIRS:
        key = state.replace("-", "").lower()
        out[f"fem_{key}_contact_N"], out[f"fem_{key}_2mm_N"] = (float(x) for x in fem["nonlinear_N"][state])
    for m in REFERENCE_MODELS:
        out[f"magpylib_{m}_ns_2mm_N"] = float(mag[m][at["2mm"]])
    save_figure(_laws_figure(g, curves, mag, fem), out_dir / "calibrate_magnet_laws.png")
    return out


def _laws_figure(g, curves, mag, fem):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5), layout="constrained")
    axes = fig.subplots(1, 2)
    colours = {"N-S": "C0", "N-N": "C3", "N-OFF": "C2"}
    for ax, log in zip(axes, (False, True), strict=True):
        x = g * 1e3 + (0.05 if log else 0.0)
        for state, c in colours.items():
            for law, style in (("table", "-"), ("dipole", "--")):
                y = curves[(law, state)]
                ax.plot(
                    x,
                    np.abs(y) if log else y,
                    style,
                    color=c,
                    lw=2 if law == "table" else 1.2,
                    label=f"{state}: {law} law",
                )
            fx = fem["sweep_gap_m"] * 1e3 + (0.05 if log else 0.0)
            fy = fem["sweep_N"][state]
            ax.plot(
                fx, np.abs(fy) if log else fy, "o", color=c, mfc="none", label=f"{state}: FEM (table's sweep, linear)"
            )
            nx = fem["nonlinear_gap_m"] * 1e3 + (0.05 if log else 0.0)
            ny = fem["nonlinear_N"][state]
            ax.plot(nx, np.abs(ny) if log else ny, "x", color=c, ms=8, label=f"{state}: FEM nonlinear steel")
        for m, style in zip(REFERENCE_MODELS, (":", "-."), strict=True):
            for sign, _state in ((1.0, "N-S"), (-1.0, "N-N")):
                y = sign * mag[m]
                ax.plot(
                    x,
                    np.abs(y) if log else y,
                    style,
                    color="k",
                    lw=0.9,
                    label=f"magpylib ({m}), +-N-S" if sign > 0 else None,
                )
    ax = axes[0]
    ax.set_xlim(0, 6)
    ax.set_ylim(-1.3, 1.5)
    ax.axhline(0, color="0.5", lw=0.6)
    ax.set_xlabel("face gap [mm]")
    ax.set_ylabel("force along the line, attraction > 0 [N]")
    ax.set_title("Faces aligned: table law vs dipole law vs magpylib (1.11 N plate pull)")
    ax.legend(fontsize=6, ncol=2)
    ax = axes[1]
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(0.05, 60)
    ax.set_ylim(1e-5, 3)
    ax.set_xlabel("face gap + 0.05 [mm]")
    ax.set_ylabel("|force| [N]")
    ax.set_title("The same, log-log (N-N repels: |F|)")
    return fig


def _figure(gaps, scaled, model_pair, model_ferrous, model_steel, ref_steel, sens_rows, summary, params):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 9), layout="constrained")
    axes = fig.subplots(2, 2)
    g_mm = gaps * 1e3

    ax = axes[0, 0]
    x = g_mm + 0.05  # offset so that contact shows on the log axis
    ax.loglog(x, scaled["pole"], "k-", label="magpylib, caps as pole pieces")
    ax.loglog(x, scaled["spacer"], "k--", label="magpylib, caps as spacers")
    ax.loglog(x, model_pair, "C0-", lw=2, label=f"model N-S pair (falloff {params.falloff_m * 1e3:.1f} mm)")
    ax.loglog(x, model_ferrous, "C1-", label="model on vs off SEP (ferrous)")
    ax.axvline(FIT_MAX_GAP_M * 1e3, color="0.6", lw=0.8)
    ax.axvline((params.cutoff_m - 2 * params.falloff_m) * 1e3, color="C0", lw=0.8, ls=":", label="model cutoff")
    ax.set_xlabel("face gap between two facing SEPs + 0.05 [mm]")
    ax.set_ylabel("pull [N]  (magpylib scaled to 1.11 N at contact)")
    ax.set_title("Facing SEPs: force against gap")
    ax.set_ylim(1e-6, 3)
    ax.legend(fontsize=8)

    ax = axes[0, 1]
    # local slope against the rod-centre distance s = face gap + 12.5 mm, the same for every curve
    centre = gaps + SEP_LENGTH_M
    curves = (
        (scaled["pole"], "k-", "magpylib, caps as pole pieces"),
        (scaled["spacer"], "k--", "magpylib, caps as spacers"),
        (model_pair, "C0-", "model dipole-dipole"),
        (model_ferrous, "C1-", "model ferrous (induced)"),
    )
    for force, style, label in curves:
        slope = np.gradient(np.log(force), np.log(centre))
        ax.semilogx(x, slope, style, lw=2 if label.startswith("model d") else 1.2, label=label)
    ax.axhline(-4, color="0.5", lw=0.8)
    ax.axhline(-7, color="0.5", lw=0.8)
    ax.set_ylim(-16, 0)
    ax.set_xlabel("face gap + 0.05 [mm]")
    ax.set_ylabel("local slope d ln F / d ln s,  s = gap + 12.5 mm")
    ax.set_title(
        f"Decay exponent; gaps {FAR_GAPS_M[0] * 1e3:.0f}-{FAR_GAPS_M[1] * 1e3:.0f} mm: "
        f"magpylib {summary['far_field_slope_magpylib']:.2f}, model {summary['far_field_slope_model']:.2f}"
    )
    ax.legend(fontsize=8)

    ax = axes[1, 0]
    d_mm = np.array([r[0] for r in sens_rows]) * 1e3
    ax.semilogy(d_mm, [r[4] for r in sens_rows], "C0o-", label="model: pull at 10 mm face gap")
    ax.semilogy(d_mm, [r[5] for r in sens_rows], "C2s-", label="model: force on the next SEP of a touching ring")
    ax.semilogy(d_mm, [r[3] for r in sens_rows], "C3^-", label="model: steel pull at contact (calibrated)")
    for key, style, text in (("pole", "-", "pole pieces"), ("spacer", "--", "spacers")):
        ax.axhline(summary[f"pair_pull_10mm_magpylib_{key}_N"], color="C0", ls=style, lw=0.8)
        ax.axhline(
            summary[f"ring_neighbour_force_magpylib_{key}_N"],
            color="C2",
            ls=style,
            lw=0.8,
            label=f"magpylib, {text} (same colours)",
        )
    ax.axvline(
        summary["falloff_max_saturated_rod_m"] * 1e3,
        color="k",
        lw=1,
        ls=":",
        label="moment of a saturated rod (upper bound)",
    )
    ax.axvline(params.falloff_m * 1e3, color="C0", lw=1)
    ax.set_xlabel("falloff_m [mm]")
    ax.set_ylabel("force [N]")
    ax.set_title("Sensitivity to the falloff length")
    ax.legend(fontsize=7)

    ax = axes[1, 1]
    ax.semilogy(g_mm, model_steel, "C0-", lw=2, label="model: SEP on steel bar (image dipole)")
    ax.semilogy(g_mm, ref_steel["pole"], "k-", label="magpylib image method, pole pieces")
    ax.semilogy(g_mm, ref_steel["spacer"], "k--", label="magpylib image method, spacers")
    ax.semilogy(g_mm, model_ferrous, "C1-", label="model: on SEP on an off SEP")
    ax.set_xlim(0, 15)
    ax.set_ylim(1e-4, 3)
    ax.set_xlabel("gap [mm]")
    ax.set_ylabel("pull [N]")
    ax.set_title(f"Steel and ferrous pull (contact {summary['pull_at_contact_N']:.2f} N)")
    ax.legend(fontsize=8)
    return fig

"""Virtual compression test of one DONUT, done as in the paper (section 3.3).

A module lies "sideways" between the table and a flat plate; weights are added to the plate in
increments and the plate's travel is read after each increment settles. k_s is the least-squares
slope of load against deflection through the origin (Hooke's law, F = k_s dx), the paper's fit.

Setup: gravity off (the paper's test loads the plate, not the module); the plate is a 1 g body
on a vertical slide with heavy damping so each increment settles quasi-statically; plate and table
have the obstacle friction; the module starts with a rigid zone (SEP 3 on top, SEP 9 below)
against each. A 0.5 g preload seats the module before the zero reading.

``calibrate_hinge`` is the procedure that set ``stiffness.hinge_Nm_per_rad`` in the nominal
profile: rescale the hinge stiffness by target / measured until k_s is within 0.5 % of 28.01 N/m.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from donuts_mj.model.module import render_module_xml
from donuts_mj.model.params import Profile, load_profile

PAPER_K_S_N_PER_M = 28.01  # paper 3.3, +- 2.85 N/m
PAPER_K_S_SD_N_PER_M = 2.85
PRELOAD_N = 0.005  # 0.5 g seats the module between plate and table
PLATE_KG = 0.001
PLATE_DAMPING_NS_PER_M = 2.0  # plate time constant c / k_s = 70 ms: quasi-static increments
FULL_LOADS_N = tuple(np.round(np.arange(0.02, 0.2401, 0.02), 3))  # 2 g ... 24 g weights
QUICK_LOADS_N = (0.04, 0.08, 0.12, 0.16, 0.20)
RAMP_S, SETTLE_S, AVERAGE_S = 0.1, 0.5, 0.1


@dataclass(frozen=True)
class CompressionCurve:
    loads_N: np.ndarray  # plate load above the preload
    deflection_m: np.ndarray  # plate travel from the preloaded reading
    k_s_N_per_m: float  # least-squares slope through the origin
    incremental_N_per_m: np.ndarray  # dF / d(dx) between consecutive increments
    stops_engaged: np.ndarray  # number of flexible zones at their end-cap stop, per increment


def _test_model(profile: Profile) -> tuple[mujoco.MjModel, int, int]:
    R = profile.geometry.radius_m
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    n = profile.numerics
    spec.option.timestep = n.timestep_s
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{n.integrator.upper()}")
    spec.option.cone = getattr(mujoco.mjtCone, f"mjCONE_{n.cone.upper()}")
    spec.option.iterations = n.iterations
    spec.option.ls_iterations = n.ls_iterations
    spec.option.tolerance = n.tolerance
    spec.option.impratio = n.impratio
    spec.option.gravity = [0.0, 0.0, 0.0]
    mu = profile.friction.obstacle
    contact = dict(
        contype=0,
        conaffinity=1,
        condim=3,
        priority=1,
        friction=[mu, 0.005, 0.0001],
        solref=[n.contact_timeconst_s, n.contact_dampratio],
        solimp=[*n.contact_solimp, 0.5, 2.0],
    )
    half = 0.005
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, half, 0.02], pos=[0.0, -R - half, 0.0], **contact
    )
    plate = spec.worldbody.add_body(name="plate", pos=[0.0, R + half, 0.0])
    plate.add_joint(
        name="plate_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], damping=[PLATE_DAMPING_NS_PER_M, 0, 0]
    )
    plate.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, half, 0.02], mass=PLATE_KG, **contact)
    child = mujoco.MjSpec.from_string(render_module_xml(profile))
    frame = spec.worldbody.add_frame(pos=[0.0, 0.0, -profile.geometry.board_height_m / 2])
    spec.attach(child, prefix="m00_", frame=frame)
    model = spec.compile()
    plate_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate")
    qadr = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "plate_y")]
    return model, plate_id, int(qadr)


def _stops_engaged(model: mujoco.MjModel, data: mujoco.MjData) -> int:
    """Flexible zones whose end-cap limit constraint is active (joint or closing tendon)."""
    types, ids = data.efc_type[: data.nefc], data.efc_id[: data.nefc]
    hinge = np.array(["hinge_" in model.joint(j).name for j in range(model.njnt)], dtype=bool)  # not the feet
    joint_stop = (types == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT) & hinge[
        np.where(types == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT, ids, 0)
    ]
    return int(np.sum(joint_stop | (types == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)))


def compression_curve(profile: Profile, loads_N: tuple[float, ...] = FULL_LOADS_N) -> CompressionCurve:
    """Run the incremental-load test and fit k_s (N/m)."""
    model, plate_id, qadr = _test_model(profile)
    data = mujoco.MjData(model)
    dt = model.opt.timestep

    def hold(f_from: float, f_to: float) -> float:
        """Ramp the plate load, settle, and return the mean plate height over the last AVERAGE_S."""
        n_ramp, n_settle, n_avg = (int(round(x / dt)) for x in (RAMP_S, SETTLE_S, AVERAGE_S))
        ys = []
        for k in range(n_ramp + n_settle):
            f = f_from + (f_to - f_from) * min(1.0, (k + 1) / n_ramp)
            data.xfrc_applied[plate_id, 1] = -f
            mujoco.mj_step(model, data)
            if k >= n_ramp + n_settle - n_avg:
                ys.append(data.qpos[qadr])
        return float(np.mean(ys))

    y0 = hold(0.0, PRELOAD_N)
    defl, stops = [], []
    last = PRELOAD_N
    for load in loads_N:
        y = hold(last, PRELOAD_N + load)
        last = PRELOAD_N + load
        defl.append(y0 - y)
        stops.append(_stops_engaged(model, data))
    if any(w.number for w in data.warning):
        raise RuntimeError("compression test raised MuJoCo warnings; the result is not trustworthy")
    F = np.asarray(loads_N, dtype=float)
    x = np.asarray(defl)
    k_s = float(np.dot(F, x) / np.dot(x, x))
    inc = np.diff(np.concatenate([[0.0], F])) / np.diff(np.concatenate([[0.0], x]))
    return CompressionCurve(F, x, k_s, inc, np.asarray(stops))


def calibrate_hinge(
    profile: Profile,
    target_N_per_m: float = PAPER_K_S_N_PER_M,
    loads_N: tuple[float, ...] = FULL_LOADS_N,
    rel_tol: float = 0.005,
    max_iter: int = 6,
) -> tuple[float, CompressionCurve]:
    """Hinge stiffness (N m/rad) that makes the fitted k_s hit the target; fixed-point on k_h."""
    k_h = profile.stiffness.hinge_Nm_per_rad
    for _ in range(max_iter):
        p = profile.with_overrides({"stiffness.hinge_Nm_per_rad": k_h})
        curve = compression_curve(p, loads_N)
        if abs(curve.k_s_N_per_m / target_N_per_m - 1.0) < rel_tol:
            return k_h, curve
        k_h *= target_N_per_m / curve.k_s_N_per_m
    return k_h, compression_curve(profile.with_overrides({"stiffness.hinge_Nm_per_rad": k_h}), loads_N)


def _plot(curve: CompressionCurve, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    x_mm = np.concatenate([[0.0], curve.deflection_m * 1e3])
    F = np.concatenate([[0.0], curve.loads_N])
    a.plot(x_mm, F, "o-", label="simulated")
    xs = np.linspace(0, x_mm.max(), 10)
    a.plot(xs, curve.k_s_N_per_m * xs * 1e-3, "--", label=f"fit k_s = {curve.k_s_N_per_m:.2f} N/m")
    a.fill_between(
        xs,
        (PAPER_K_S_N_PER_M - PAPER_K_S_SD_N_PER_M) * xs * 1e-3,
        (PAPER_K_S_N_PER_M + PAPER_K_S_SD_N_PER_M) * xs * 1e-3,
        alpha=0.2,
        color="gray",
        label="paper 28.01 +- 2.85 N/m",
    )
    a.set_xlabel("plate travel (mm)")
    a.set_ylabel("load (N)")
    a.legend(fontsize=8)
    a.set_title(title, fontsize=9)
    mid = 0.5 * (x_mm[1:] + x_mm[:-1])
    b.plot(mid, curve.incremental_N_per_m, "s-")
    b.set_xlabel("plate travel (mm)")
    b.set_ylabel("incremental stiffness dF/dx (N/m)")
    b.set_title("stiffening: end caps meet at the sides", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(out_dir: Path, quick: bool, profile: Profile | None = None) -> dict:
    """Measure the compression curve (and, unless quick, re-derive the hinge stiffness).

    Writes ``compression.csv``, ``compression.png`` and ``summary.json`` into ``out_dir``;
    returns the summary (key ``k_s_N_per_m``).
    """
    from donuts_core.fileio import atomic_write_json, atomic_write_text

    profile = profile or load_profile("nominal")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    loads = QUICK_LOADS_N if quick else FULL_LOADS_N
    curve = compression_curve(profile, loads)
    summary: dict = {
        "k_s_N_per_m": curve.k_s_N_per_m,
        "paper_k_s_N_per_m": PAPER_K_S_N_PER_M,
        "paper_k_s_sd_N_per_m": PAPER_K_S_SD_N_PER_M,
        "within_paper_sd": abs(curve.k_s_N_per_m - PAPER_K_S_N_PER_M) <= PAPER_K_S_SD_N_PER_M,
        "hinge_Nm_per_rad": profile.stiffness.hinge_Nm_per_rad,
        "loads_N": curve.loads_N.tolist(),
        "deflection_mm": (curve.deflection_m * 1e3).tolist(),
        "incremental_N_per_m": curve.incremental_N_per_m.tolist(),
        "stops_engaged": curve.stops_engaged.tolist(),
        "stiffening_ratio": float(curve.incremental_N_per_m[-1] / curve.incremental_N_per_m[0]),
        "quick": quick,
        "profile": profile.name,
    }
    if not quick:
        k_h, cal = calibrate_hinge(profile, loads_N=loads)
        summary["calibrated_hinge_Nm_per_rad"] = k_h
        summary["calibrated_k_s_N_per_m"] = cal.k_s_N_per_m
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["load_N", "deflection_mm", "incremental_N_per_m", "stops_engaged"])
    for row in zip(
        curve.loads_N, curve.deflection_m * 1e3, curve.incremental_N_per_m, curve.stops_engaged, strict=True
    ):
        w.writerow([f"{row[0]:.4f}", f"{row[1]:.4f}", f"{row[2]:.3f}", int(row[3])])
    atomic_write_text(out_dir / "compression.csv", buf.getvalue())
    _plot(
        curve,
        out_dir / "compression.png",
        f"compression test, profile {profile.name}, k_h = {profile.stiffness.hinge_Nm_per_rad:.3g} N m/rad",
    )
    atomic_write_json(out_dir / "summary.json", summary)
    return summary

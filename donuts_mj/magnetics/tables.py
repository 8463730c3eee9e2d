"""FEM force tables of two SEPs over the poses of ring-on-ring contact; resumable computation.

Table coordinates (docs/sep_model.md section 6.4): bisector frame of the pair, c = s - s_ref(psi)
(clearance along the bisector, mm), h (lateral offset, mm), psi (relative angle, rad), see
:func:`donuts_mj.magnetics.geometry.pair_placement`. At each pose two linear solves (rod a at
J = 1 T alone, rod b alone; steel linear, mu_r = Steel1010.mu_r_linear) give by superposition the
three level components of the force and torque on b (and on a, for Newton's third law):

    F(la, lb) = la^2 F_aa + lb^2 F_bb + la lb F_ab     (J = 1 T; scale by J_full^2)

Symmetries used to halve the work (exact for the geometry): the mirror y -> -y maps
(c, h, psi) -> (c, -h, -psi) with all levels negated (the quadratic form is even); swapping a and
b maps (c, h, psi) -> (c, h, -psi) with la <-> lb. Only psi >= 0 is solved (h >= 0 at psi = 0).

Each pose is written to ``DIR/poses/<key>.npz`` as soon as it is solved (atomic), so a run that
is interrupted keeps what it finished and ``resume`` skips it.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from donuts_mj.magnetics.geometry import SEPGeometry, pair_placement


@dataclass(frozen=True)
class Grid:
    """Table grid: clearance c (mm), lateral offset h (mm, symmetric), angle psi (deg, symmetric)."""

    c_mm: tuple
    h_mm: tuple
    psi_deg: tuple

    def solved_poses(self) -> list[tuple[float, float, float]]:
        """(c, h, psi_deg) actually solved: psi >= 0, and h >= 0 where psi = 0.

        The two largest clearances (c >= c_lo, where the law is the pole + induced model and the
        residual is 0 by construction) are solved only for aligned faces (h = psi = 0): they fix
        the model's pole spacing.
        """
        c_lo = self.c_mm[-2]
        out = []
        for psi in self.psi_deg:
            if psi < 0:
                continue
            for h in self.h_mm:
                if psi == 0 and h < 0:
                    continue
                for c in self.c_mm:
                    if c >= c_lo and (h != 0 or psi != 0):
                        continue
                    out.append((c, h, psi))
        return out


FULL_GRID = Grid(
    c_mm=(0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0),
    h_mm=(-3.0, 0.0, 3.0),
    psi_deg=(-60.0, -30.0, 0.0, 30.0, 60.0),
)
QUICK_GRID = Grid(c_mm=(0.0, 1.0, 3.0, 15.0), h_mm=(-3.0, 0.0, 3.0), psi_deg=(-30.0, 0.0, 30.0))

#: mm, face gaps of the faces-aligned sweep (quarter model; contact = 0.05 mm)
SWEEP_GAPS_MM = (0.05, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0)
QUICK_SWEEP_GAPS_MM = (0.05, 0.5, 2.0, 6.0, 15.0)


def pose_key(c: float, h: float, psi_deg: float) -> str:
    return f"c{c:+08.3f}_h{h:+07.3f}_p{psi_deg:+07.2f}"


def atomic_savez(path: Path, **arrays) -> None:
    """np.savez through a temporary file in the same folder and a rename (never half-written)."""
    from donuts_core.fileio import atomic_write_with

    def write(tmp: str) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    atomic_write_with(path, write, suffix=".npz")


def pose_scene(mounting: str, c: float, h: float, psi_deg: float, geom: SEPGeometry | None = None):
    """The FEM scene (full model, two SEPs) of one table pose."""
    from donuts_mj.magnetics import fem

    geom = geom or SEPGeometry()
    p_a, n_a, p_b, n_b = pair_placement(c, h, math.radians(psi_deg), mounting, geom)
    th_a, th_b = math.atan2(n_a[1], n_a[0]), math.atan2(n_b[1], n_b[0])
    return fem.Scene(
        mounting, (fem.PlacedSEP(p_a[0], p_a[1], th_a), fem.PlacedSEP(p_b[0], p_b[1], th_b)), quarter=False, geom=geom
    )


def solve_pose(
    mounting: str, c: float, h: float, psi_deg: float, mesh_settings=None, geom: SEPGeometry | None = None
) -> dict:
    """Forces (N) and torques (N m) of the three level components at one pose (J = 1 T).

    Returns arrays: F_b (3, 2) force on b for components (aa, bb, ab), tau_b (3,) about p_b,
    F_a (3, 2), tau_a (3,) about p_a; plus p_a, p_b, n_a, n_b (mm), the mesh size and the margin
    of the near-air zones (mm, NaN where the pose has none; :func:`fem.near_margin_mm`).
    """
    from donuts_mj.magnetics import fem

    ms = mesh_settings or fem.MeshSettings()
    geom = geom or SEPGeometry()
    p_a, n_a, p_b, n_b = pair_placement(c, h, math.radians(psi_deg), mounting, geom)
    scene = pose_scene(mounting, c, h, psi_deg, geom)
    model = fem.Model(scene, ms)
    Ja, Jb = [1.0, 0.0], [0.0, 1.0]
    gfa, gfb = model.solve_linear([Ja, Jb])
    Ba, Bb = model.B_linear(gfa, Ja), model.B_linear(gfb, Jb)
    F_b, t_b, F_a, t_a = np.zeros((3, 2)), np.zeros(3), np.zeros((3, 2)), np.zeros(3)
    for i, (B1, B2, w) in enumerate(((Ba, Ba, 1.0), (Bb, Bb, 1.0), (Ba, Bb, 2.0))):
        f, t = model.force_torque(B1, B2, 1, origin_mm=tuple(p_b))
        F_b[i], t_b[i] = w * f, w * t
        f, t = model.force_torque(B1, B2, 0, origin_mm=tuple(p_a))
        F_a[i], t_a[i] = w * f, w * t
    margin = fem.near_margin_mm(scene, ms)
    return dict(
        F_b=F_b,
        tau_b=t_b,
        F_a=F_a,
        tau_a=t_a,
        p_a=p_a,
        p_b=p_b,
        n_a=n_a,
        n_b=n_b,
        n_elements=np.array(model.mesh.ne),
        ndof=np.array(model.fes.ndof),
        near_margin_mm=np.array(np.nan if margin is None else margin),
    )


def _claim(lock: Path) -> bool:
    """Create ``lock`` exclusively (holding this process id); take over a lock of a dead process."""
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            pid = int(lock.read_text().strip() or 0)
            os.kill(pid, 0)
            return False  # held by a live worker
        except (ValueError, ProcessLookupError, FileNotFoundError):
            lock.unlink(missing_ok=True)
            return _claim(lock)
        except PermissionError:
            return False
    with os.fdopen(fd, "w") as fh:
        fh.write(str(os.getpid()))
    return True


def run_pose_table(
    mounting: str,
    out_dir: Path,
    grid: Grid = FULL_GRID,
    mesh_settings=None,
    resume: bool = True,
    log: Callable[[str], None] = print,
) -> Path:
    """Solve every pose of ``grid`` not yet in ``out_dir/poses`` (resumable); returns the folder.

    Several processes may share one folder: each pose is claimed with a lock file first.
    """
    from donuts_mj.magnetics import fem

    ms = mesh_settings or fem.MeshSettings()
    poses_dir = Path(out_dir) / "poses"
    poses_dir.mkdir(parents=True, exist_ok=True)
    todo = grid.solved_poses()
    t0 = time.time()
    for n, (c, h, psi) in enumerate(todo):
        path = poses_dir / f"{pose_key(c, h, psi)}.npz"
        if resume and path.exists():
            continue
        lock = path.with_suffix(".lock")
        if not _claim(lock):
            continue
        try:
            t1 = time.time()
            res = solve_pose(mounting, c, h, psi, ms)
            atomic_savez(path, c=c, h=h, psi_deg=psi, **res)
        finally:
            lock.unlink(missing_ok=True)
        log(
            f"[{mounting}] pose {n + 1}/{len(todo)} c={c} h={h} psi={psi}: "
            f"F_b(ab)={res['F_b'][2].round(4).tolist()} N, {time.time() - t1:.0f} s"
            f" (elapsed {time.time() - t0:.0f} s)"
        )
    return poses_dir


# ---------------------------------------------------------------------------------------------
# Assembly: FEM poses -> residual energies -> B-spline table (pure numpy/scipy)


def load_poses(poses_dir: Path, grid: Grid) -> dict:
    """Stack the solved poses: keys (c, h, psi_deg) -> dict of arrays; raises if one is missing."""
    out = {}
    missing = []
    for c, h, psi in grid.solved_poses():
        path = Path(poses_dir) / f"{pose_key(c, h, psi)}.npz"
        if not path.exists():
            missing.append(path.name)
            continue
        with np.load(path) as d:
            out[(c, h, psi)] = {k: d[k] for k in ("F_b", "tau_b", "F_a", "tau_a", "p_a", "p_b")}
    if missing:
        from donuts_core.errors import DonutsError

        raise DonutsError(f"{len(missing)} table poses not solved yet (first: {missing[0]}); run with --resume")
    return out


def _model_components(base, c, h, psi_deg):
    """Pole + induced model at J = 1 T for one pose: (cross, self_a) energy and F_b.n_m (N)."""
    from donuts_mj.magnetics import law

    p_a, n_a, p_b, n_b = pair_placement(c, h, math.radians(psi_deg), base.mounting)
    args = [p_a[None] * 1e-3, n_a[None], None, p_b[None] * 1e-3, n_b[None], None]
    res = {}
    for name, la, lb in (("11", 1.0, 1.0), ("10", 1.0, 0.0), ("01", 0.0, 1.0)):
        args[2], args[5] = np.array([la]), np.array([lb])
        U, Fb, ta, tb = law._model(base, args[0][:] * 1e3, args[1], args[2], args[3] * 1e3, args[4], args[5])
        res[name] = (U[0], Fb[0], tb[0])
    cross = tuple(np.asarray(res["11"][i]) - res["10"][i] - res["01"][i] for i in range(3))
    return {"cross": cross, "self_a": res["10"], "self_b": res["01"]}


def _base_table(mounting, m1, l_mm, alpha, soft_mm, geom):
    from donuts_mj.magnetics import law
    from donuts_mj.magnetics.geometry import sep_centre_depth_mm

    return law.SEPTable(
        mounting=mounting,
        J_full_T=1.0,
        q_Am=m1 / (l_mm * 1e-3),
        pole_spacing_mm=l_mm,
        centre_depth_mm=sep_centre_depth_mm(mounting, geom),
        moment_axis=0 if mounting == "radial" else 1,
        alpha_m3=alpha,
        soft_mm=soft_mm,
        face_width_mm=geom.cap_width_mm,
        c_nodes=np.array([0.0, 1.0]),
        t_h=np.zeros(8),
        t_psi=np.zeros(8),
        k_h=3,
        k_psi=3,
        self_V=np.zeros((2, 4, 4)),
        self_D=np.zeros((2, 4, 4)),
        cross_V=np.zeros((2, 4, 4)),
        cross_D=np.zeros((2, 4, 4)),
        blend=np.array([1, 2, 1, 2, 1, 2.0]),
    )


def fit_pole_spacing(mounting, poses, grid, m1, alpha, soft_mm, geom, l_start_mm) -> float:
    """mm, pole spacing l of the far-field model fitted to the FEM cross force of the aligned pair
    at the two largest clearances of the grid (where the table hands over to the model).

    The moment is the FEM's (volume integral of M); only l is fitted, so the model's far field is
    the FEM dipole and its reach at the blend zone is the FEM's.
    """
    from scipy.optimize import minimize_scalar

    cs = [c for c in grid.c_mm[-2:]]
    fem_vals = [-0.5 * (poses[(c, 0.0, 0.0)]["F_b"][2][0] - poses[(c, 0.0, 0.0)]["F_a"][2][0]) for c in cs]

    def cost(l_mm):
        base = _base_table(mounting, m1, l_mm, alpha, soft_mm, geom)
        err = 0.0
        for c, f in zip(cs, fem_vals, strict=True):
            model = _model_components(base, c, 0.0, 0.0)
            err += (-model["cross"][1][0] / f - 1.0) ** 2
        return err

    res = minimize_scalar(cost, bounds=(2.0, 2.0 * l_start_mm + 10.0), method="bounded", options={"xatol": 1e-3})
    return float(res.x)


def _pose_gradient(F_b, tau_b, c, h, psi_deg, geom):
    """(U_c, U_h, U_psi at fixed c) in J/mm, J/mm, J/rad from the force and torque on b (N, N m).

    Bisector frame (n_m = x, t_m = y): U_s = -F_b . n_m, U_h = -F_b . t_m,
    U_psi|_s = -tau_b - U_s h/2 + U_h s/2 (docs/sep_model.md 6.7), U_psi|_c = U_psi|_s + U_s ds_ref/dpsi.
    """
    from donuts_mj.magnetics.geometry import s_ref_derivative, s_ref_mm

    psi = math.radians(psi_deg)
    s = c + float(s_ref_mm(psi, geom))
    Us = -F_b[0] * 1e-3
    Uh = -F_b[1] * 1e-3
    Ups = -tau_b - Us * h / 2 + Uh * s / 2
    return np.array([Us, Uh, Ups + Us * float(s_ref_derivative(psi, geom))])


def _b_side(d, i, use):
    """Force (N) and torque (N m, about p_b) on b of component i, from b's side or from a's.

    The well-conditioned side is the *soft* body's: for aa (a magnetised) the force on b, for bb
    the force on a (F_b = -F_a, tau_b = -tau_a + (p_b - p_a) x F_a). The magnetised body's own
    stress integral is a small difference of large self-stresses (the FEM noise of 6.8).
    """
    if use == "b":
        return np.asarray(d["F_b"][i]), float(d["tau_b"][i])
    Fa = np.asarray(d["F_a"][i])
    dd = (np.asarray(d["p_b"]) - np.asarray(d["p_a"])) * 1e-3
    return -Fa, float(-d["tau_a"][i] + dd[0] * Fa[1] - dd[1] * Fa[0])


_TRANSFORMS = (
    # (component map, h sign, psi sign, gradient sign (c, h, psi)) so that
    # E_target(c, h, psi) = E_source(c, h * hs, psi * ps)
    ("identity", {"aa": "aa", "ab": "ab"}, 1, 1, (1, 1, 1)),
    ("mirror", {"aa": "aa", "ab": "ab"}, -1, -1, (1, -1, -1)),
    ("swap", {"aa": "bb", "ab": "ab"}, 1, -1, (1, 1, -1)),
    ("swap+mirror", {"aa": "bb", "ab": "ab"}, -1, 1, (1, -1, 1)),
)


def _fem_gradient(poses, comp, c, h, psi_deg, geom):
    """Mean FEM (U_c, U_h, U_psi) of component comp ('aa' = S, 'ab' = X) at any grid point, from
    every solved pose that the mirror and swap symmetries map onto it (soft-body side for the
    induced terms, both sides averaged for the cross term)."""
    idx = {"aa": 0, "bb": 1, "ab": 2}
    sides = {"aa": ("b",), "bb": ("a",), "ab": ("a", "b")}
    est = []
    for _, cmap, hs_, ps_, gs in _TRANSFORMS:
        key = (c, h * hs_ if h != 0 else 0.0, psi_deg * ps_ if psi_deg != 0 else 0.0)
        d = poses.get(key)
        if d is None:
            continue
        src = cmap[comp]
        for use in sides[src]:
            F, t = _b_side(d, idx[src], use)
            est.append(_pose_gradient(F, t, key[0], key[1], key[2], geom) * np.array(gs))
    if not est:
        raise KeyError((comp, c, h, psi_deg))
    return np.mean(est, axis=0)


def _model_gradient(base, comp, c, h, psi_deg, geom):
    m = _model_components(base, c, h, psi_deg)
    U, Fb, tb = m["cross"] if comp == "ab" else m["self_a"]
    return _pose_gradient(np.asarray(Fb, dtype=float), float(tb), c, h, psi_deg, geom)


#: weight of the value rows against the derivative rows in :func:`_fit_hpsi`: the values must stay
#: interpolated to rounding (the Hermite in c pairs them with the nodal forces D, and turns a value
#: error into a force error divided by the node interval, down to 0.01 mm); the lateral-force and
#: torque rows then only steer the spline between the FEM nodes
VALUE_WEIGHT = 1000.0


def _fit_hpsi(values, grads_h, grads_p, hs, ps_rad, data_h, data_p, knots, kh, kp, valid=None):
    """B-spline coefficients in (h, psi) per c node: least squares on the residual values (all
    nodes, zero at the padded ones) and on its h and psi derivatives (FEM nodes), the derivative
    rows scaled by the node spacing."""
    from donuts_mj.magnetics import law

    th, tp = knots
    nbh, nbp = len(th) - kh - 1, len(tp) - kp - 1
    HH, PP = np.meshgrid(hs, ps_rad, indexing="ij")
    pts_h, pts_p = HH.ravel(), PP.ravel()

    def rows(xh, xp, dh, dp):
        sh, Nh, dNh = law._basis(th, kh, xh)
        sp, Np, dNp = law._basis(tp, kp, xp)
        A = np.zeros((len(xh), nbh * nbp))
        Bh = Nh if dh == 0 else dNh
        Bp = Np if dp == 0 else dNp
        for b in range(kh + 1):
            for g in range(kp + 1):
                col = (sh - kh + b) * nbp + (sp - kp + g)
                np.add.at(A, (np.arange(len(xh)), col), Bh[:, b] * Bp[:, g])
        return A

    A_v = rows(pts_h, pts_p, 0, 0)
    A_h = rows(pts_h, pts_p, 1, 0)
    A_p = rows(pts_h, pts_p, 0, 1)
    data = np.isin(pts_h, data_h) & np.isin(np.round(pts_p, 9), np.round(data_p, 9))
    sh_scale = float(np.min(np.diff(data_h))) if len(data_h) > 1 else 1.0
    sp_scale = float(np.min(np.diff(data_p))) if len(data_p) > 1 else 1.0
    wv = VALUE_WEIGHT
    out = np.zeros((values.shape[0], nbh, nbp))
    for i in range(values.shape[0]):
        # derivative rows only where the node carries FEM data (not the continuation below a
        # turned pair's first pose)
        m = data if valid is None else data & valid[i].ravel()
        A = np.vstack([wv * A_v, sh_scale * A_h[m], sp_scale * A_p[m]])
        b = np.r_[wv * values[i].ravel(), sh_scale * grads_h[i].ravel()[m], sp_scale * grads_p[i].ravel()[m]]
        coef, *_ = np.linalg.lstsq(A, b, rcond=None)
        out[i] = coef.reshape(nbh, nbp)
    return out


#: mm, width of the corner term of the law's table coordinate c' = s - s_ref(psi) (stored in the
#: table as ``face_width_mm``). 0: c' is the clearance of the face centres, smooth in psi. With the
#: cap width (4 mm, the FEM placement's) and its a = 0.01 mm, s_ref has a corner at psi = 0: at
#: fixed face points the torque jumped by 0.56 mN m within 0.1 deg of alignment and flipped sign
#: with the tilt, and a bonded pair rested on one cap edge (docs/sep_model.md 7.1).
TABLE_SREF_WIDTH_MM = 0.0


def _table_shift_mm(psi_deg: float, geom: SEPGeometry, width_mm: float) -> float:
    """c' - c of a pose placed at clearance c (corner-keeping s_ref) in the table coordinate."""
    from donuts_mj.magnetics.geometry import s_ref_mm

    psi = math.radians(psi_deg)
    return float(s_ref_mm(psi, geom)) - float(s_ref_mm(psi, geom, width_mm))


def _table_dpsi_mm(psi_deg: float, geom: SEPGeometry, width_mm: float) -> float:
    """d(s_ref_table - s_ref_placement)/dpsi: U_psi|c' = U_psi|c + U_s times this."""
    from donuts_mj.magnetics.geometry import s_ref_derivative

    psi = math.radians(psi_deg)
    return float(s_ref_derivative(psi, geom, width_mm)) - float(s_ref_derivative(psi, geom))


def table_c_nodes(grid: Grid, geom: SEPGeometry, width_mm: float) -> np.ndarray:
    """mm, the table's clearance nodes: every solved pose's clearance in the table coordinate
    (the aligned poses' c, and c + shift(psi) for the turned ones), so that the Hermite in c
    reproduces the FEM force at every pose. Nodes of different angles can lie 0.01 mm apart
    (2.0 at 0 deg, 1.99 at 60 deg): that is harmless only because the values are fitted nearly
    exactly (VALUE_WEIGHT), since the Hermite's force amplifies a value error by 1 / interval."""
    cs = np.array(grid.c_mm, dtype=float)
    near = cs[cs < cs[-2]]
    turned = [near + _table_shift_mm(p, geom, width_mm) for p in grid.psi_deg if p > 0]
    return np.unique(np.round(np.concatenate([cs, *turned]), 6))


def _resample_line(c_pts, grads, c_nodes, c_lo):
    """One (h, psi) line of residual gradients (U_c, U_h, U_psi in J/mm, J/mm, J/rad) at the
    clearances ``c_pts`` -> (force N, U_h, U_psi, energy J) at ``c_nodes``.

    Beyond c_lo the law is the pole + induced model alone: the residual is 0 there (the FEM's
    small far values only fix the pole spacing). Between, PCHIP through the points and a zero at
    c_lo (no overshoot); below the first point, the values are continued as constants, so the
    energy (the integral of the force from c_lo) continues linearly.
    """
    from scipy.interpolate import PchipInterpolator

    x = np.r_[c_pts, c_lo]
    out = []
    for col in range(3):
        f = PchipInterpolator(x, np.r_[grads[:, col], 0.0])
        xc = np.clip(c_nodes, x[0], c_lo)
        out.append(np.where(c_nodes >= c_lo, 0.0, f(xc)))
        if col == 0:
            A = f.antiderivative()
            energy = A(xc) - A(c_lo) + (c_nodes - xc) * f(x[0]) * (c_nodes < x[0])
            energy = np.where(c_nodes >= c_lo, 0.0, energy)
    return out[0] * 1e3, out[1], out[2], energy


def assemble_table(
    mounting: str,
    poses: dict,
    grid: Grid,
    single: dict,
    J_full_T: float,
    soft_mm: float = 1.0,
    sref_width_mm: float = TABLE_SREF_WIDTH_MM,
) -> tuple[dict, dict]:
    """Residual energies on the full grid and the B-spline coefficients; returns (table, diagnostics).

    Table coordinate: c' = s - s_ref(psi) with s_ref of width ``sref_width_mm``
    (:data:`TABLE_SREF_WIDTH_MM`, 0: the clearance of the face centres, smooth across alignment).
    The FEM poses were placed with the corner-keeping s_ref of the cap width, so the poses of a
    turned pair lie at c' = c + s_ref_cap(psi) - s_ref(psi); each (h, psi) line is resampled onto
    :func:`table_c_nodes` (PCHIP; below the line's first pose, where the corners would overlap,
    the residual force is continued as a constant, and its h and psi derivatives are not fitted).

    Energies come from integrating the FEM force along the bisector (c) from c_lo (the
    second-largest clearance), beyond which the residual to the pole + induced model is 0. The
    lateral force and the torque of the law then follow from the h and psi derivatives of that
    one energy; :func:`compare_with_fem` measures how well they match the FEM's own (a check
    that the FEM forces derive from one potential, and of the interpolation).
    """
    from scipy.interpolate import make_interp_spline

    geom = SEPGeometry()
    alpha = np.asarray(single["alpha_m3"], dtype=float)
    m1 = float(single["moment_Am2_at_1T"])
    l_mm = fit_pole_spacing(mounting, poses, grid, m1, alpha, soft_mm, geom, float(single["pole_spacing_mm"]))
    base = _base_table(mounting, m1, l_mm, alpha, soft_mm, geom)
    cs, hs, ps = np.array(grid.c_mm), np.array(grid.h_mm), np.array(grid.psi_deg)
    nodes = table_c_nodes(grid, geom, sref_width_mm)
    nc, nh, npsi = len(nodes), len(hs), len(ps)
    dS = np.zeros((nc, nh, npsi))
    dX = np.zeros((nc, nh, npsi))
    gS = np.zeros((2, nc, nh, npsi))  # residual h and psi derivatives of S and X
    gX = np.zeros((2, nc, nh, npsi))
    c_lo = cs[-2]
    near = cs < c_lo  # beyond c_lo the residual is 0
    valid = np.ones((nc, nh, npsi), dtype=bool)  # node at or above its line's first FEM pose
    RS = np.zeros_like(dS)
    RX = np.zeros_like(dX)
    for k, psi in enumerate(ps):
        # the solved poses of this psi lie at c' = c + shift in the table coordinate
        shift = _table_shift_mm(psi, geom, sref_width_mm)
        dpsi = _table_dpsi_mm(psi, geom, sref_width_mm)
        valid[:, :, k] = (nodes >= shift - 1e-9)[:, None]
        for j, h in enumerate(hs):
            for comp, d_arr, g_arr, r_arr in (("aa", dS, gS, RS), ("ab", dX, gX, RX)):
                pts = np.array(
                    [
                        (_fem_gradient(poses, comp, c, h, psi, geom) - _model_gradient(base, comp, c, h, psi, geom))
                        for c in cs[near]
                    ]
                )
                pts[:, 2] += pts[:, 0] * dpsi  # U_psi at fixed c' from U_psi at fixed c
                d_arr[:, j, k], g_arr[0, :, j, k], g_arr[1, :, j, k], r_arr[:, j, k] = _resample_line(
                    cs[near] + shift, pts, nodes, c_lo
                )
    # zero-residual nodes beyond the FEM grid in h and psi (the residual is assumed to decay there;
    # docs/sep_model.md 6.7): the law then joins the model smoothly inside the spline
    h_pad = 2.0 * hs.max()
    p_pad = 1.5 * ps.max()
    hs = np.r_[-h_pad, hs, h_pad]
    ps = np.r_[-p_pad, ps, p_pad]
    RS = np.pad(RS, ((0, 0), (1, 1), (1, 1)))
    RX = np.pad(RX, ((0, 0), (1, 1), (1, 1)))
    dS = np.pad(dS, ((0, 0), (1, 1), (1, 1)))
    dX = np.pad(dX, ((0, 0), (1, 1), (1, 1)))
    gS = np.pad(gS, ((0, 0), (0, 0), (1, 1), (1, 1)))
    gX = np.pad(gX, ((0, 0), (0, 0), (1, 1), (1, 1)))
    data_h, data_p = np.array(grid.h_mm), np.radians(grid.psi_deg)
    nh, npsi = len(hs), len(ps)
    psi_rad = np.radians(ps)
    kh, kp = min(3, nh - 1), min(3, npsi - 1)

    def hpsi_coef(values):
        coef = values.copy()
        knots = []
        for axis, (x, kk) in ((1, (hs, kh)), (2, (psi_rad, kp))):
            spl = make_interp_spline(x, coef, k=kk, axis=axis)
            coef = np.moveaxis(np.asarray(spl.c), 0, axis)
            knots.append(np.asarray(spl.t))
        return coef, knots

    _, knots = hpsi_coef(RS)
    sD, _ = hpsi_coef(dS * 1e-3)
    xD, _ = hpsi_coef(dX * 1e-3)
    # values: least squares on values and the FEM's lateral-force and torque derivatives, so that
    # the law's lateral force and torque follow the FEM's, not only its force along the bisector
    valid = np.pad(valid, ((0, 0), (1, 1), (1, 1)))
    sV = _fit_hpsi(RS, gS[0], gS[1], hs, psi_rad, data_h, data_p, knots, kh, kp, valid)
    xV = _fit_hpsi(RX, gX[0], gX[1], hs, psi_rad, data_h, data_p, knots, kh, kp, valid)
    # w falls from 1 at the last FEM node to 0 at the padded zero node (C2 in value and slope there)
    blend = np.array([cs[-2], cs[-1], float(data_h.max()), h_pad, float(data_p.max()), math.radians(p_pad)])
    table = dict(
        mounting=mounting,
        J_full_T=J_full_T,
        q_Am=base.q_Am,
        pole_spacing_mm=l_mm,
        centre_depth_mm=base.centre_depth_mm,
        moment_axis=base.moment_axis,
        alpha_m3=alpha,
        soft_mm=soft_mm,
        face_width_mm=sref_width_mm,
        c_nodes=nodes,
        t_h=knots[0],
        t_psi=knots[1],
        k_h=kh,
        k_psi=kp,
        self_V=sV,
        self_D=sD,
        cross_V=xV,
        cross_D=xD,
        blend=blend,
    )
    diag = {"grid_c_mm": nodes, "grid_h_mm": hs, "grid_psi_deg": ps, "residual_self_J": RS, "residual_cross_J": RX}
    return table, diag


def raw_points(poses: dict) -> dict:
    """The solved FEM poses as flat arrays (for the shipped npz and the tests)."""
    keys = sorted(poses)
    return {
        "raw_pose": np.array(keys, dtype=float),  # (N, 3): c mm, h mm, psi deg
        "raw_F_b": np.array([poses[k]["F_b"] for k in keys]),  # (N, 3, 2) components aa, bb, ab, J = 1 T
        "raw_tau_b": np.array([poses[k]["tau_b"] for k in keys]),
        "raw_F_a": np.array([poses[k]["F_a"] for k in keys]),
        "raw_tau_a": np.array([poses[k]["tau_a"] for k in keys]),
    }


def compare_with_fem(tab, poses: dict) -> dict:
    """Law against the raw FEM points for N-S, N-N and N-OFF at every solved pose.

    Returns per-point rows and, over the points inside the table (blend weight 1), the largest
    deviation of the force along the bisector, the lateral force and the torque, each relative to
    max(|FEM value|, 2 % of the contact N-S force) so that tiny far values do not dominate.
    """
    from donuts_mj.magnetics import law

    J2 = tab.J_full_T**2
    c_lo, _, h_lo, _, p_lo, _ = tab.blend
    rows = []
    for (c, h, psi), d in sorted(poses.items()):
        p_a, n_a, p_b, n_b = pair_placement(c, h, math.radians(psi), tab.mounting)
        for name, (la, lb) in (("ns", (1, -1)), ("nn", (1, 1)), ("noff", (1, 0))):
            w = np.array([la * la, lb * lb, la * lb], dtype=float)
            F_fem = J2 * (w @ d["F_b"])
            t_fem = J2 * float(w @ d["tau_b"])
            _, Fb, _, tb = law.pair_forces(
                tab, p_a[None] * 1e-3, n_a[None], np.array([la]), p_b[None] * 1e-3, n_b[None], np.array([lb])
            )
            inside = bool(c <= c_lo and abs(h) <= h_lo and math.radians(psi) <= p_lo)
            rows.append(
                {
                    "c": c,
                    "h": h,
                    "psi": psi,
                    "state": name,
                    "inside": inside,
                    "fem_F": F_fem.tolist(),
                    "law_F": Fb[0].tolist(),
                    "fem_tau": t_fem,
                    "law_tau": float(tb[0]),
                }
            )
    ref_F = max(abs(r["fem_F"][0]) for r in rows if r["state"] == "ns")
    ref_t = max(abs(r["fem_tau"]) for r in rows)
    out: dict[str, Any] = {"rows": rows}
    for key, fn, ref in (
        ("bisector", lambda r: (r["fem_F"][0], r["law_F"][0]), ref_F),
        ("lateral", lambda r: (r["fem_F"][1], r["law_F"][1]), ref_F),
        ("torque", lambda r: (r["fem_tau"], r["law_tau"]), ref_t),
    ):
        errs = []
        for r in rows:
            if not r["inside"]:
                continue
            f, g = fn(r)
            errs.append(abs(g - f) / max(abs(f), 0.02 * ref))
        out[f"max_rel_err_{key}"] = float(max(errs)) if errs else float("nan")
        out[f"median_rel_err_{key}"] = float(np.median(errs)) if errs else float("nan")
    return out

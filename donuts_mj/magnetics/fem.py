"""Finite-element magnetostatics of SEPs with NGSolve/netgen (optional extra ``magnetics``).

Formulation (docs/sep_model.md section 6.3): no free currents between pulses (the coil carries
none), so H = -grad(phi) with the total scalar potential phi, and div B = 0 with

* air (and the copper coil): B = mu0 H;
* Alnico 5 rod on its recoil line: B = mu0 mu_rec H + J e_rod (J: the rod's polarisation
  intercept, level * J_full);
* steel caps (and a steel plate): B = mu(|H|) H, either linear (mu_r = Steel1010.mu_r_linear) or
  the nonlinear FEMM 1010 curve (convex co-energy w'(H) = integral of B dH, Newton).

phi minimises Pi(phi) = integral[w'(|grad phi|) - J . grad phi]; for fixed J the force on a body
is +dPi_min/dx (Pi_min = -U, U the field energy). Forces and torques are computed from the Maxwell
stress tensor T = (B B - |B|^2 I / 2) / mu0 in the air, weighted with the order-1 "egg-shell"
function g (1 on the body's vertices, 0 elsewhere): F = -integral T grad g dV,
tau = -integral (r - o) x (T grad g) dV; and, as an independent check, by virtual work:
the finite difference of Pi_min when the body and its egg-shell are moved by +-delta on the same
mesh topology (mesh deformation).

Geometry unit: mm (H and B are scale invariant; F in N = 1e-6 x Pa mm^2, torque in N m =
1e-9 x Pa mm^3). Mirror symmetry about the board's mid-plane z = 0 is always used (half model;
Neumann dphi/dz = 0 for the radial mounting, whose moments lie in the plane, Dirichlet phi = 0 for
the axial one, whose moments are normal to it); ``quarter=True`` also uses y = 0 (faces aligned,
h = psi = 0 only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from donuts_mj.magnetics.geometry import SEPGeometry, sep_parts
from donuts_mj.magnetics.materials import MU0, Alnico5, Steel1010

try:  # optional extra
    import ngsolve as ngs
    from netgen import occ
except ImportError:  # pragma: no cover - exercised only without the extra
    ngs = None
    occ = None


def require_ngsolve() -> None:
    """Raise a DonutsError naming the extra when NGSolve is not installed."""
    if ngs is None:
        from donuts_core.errors import DonutsError

        raise DonutsError("the FEM model needs NGSolve: pip install -e '.[magnetics]'")


@dataclass(frozen=True)
class MeshSettings:
    """Mesh controls (mm). Defaults give < 3 % change of contact forces on refinement (tests)."""

    h_cap_mm: float = 0.4
    h_rod_mm: float = 0.8
    h_plate_mm: float = 1.5
    h_air_mm: float = 8.0
    air_half_mm: float = 60.0
    grading: float = 0.3
    order: int = 2
    #: near-air zones of separated SEPs (docs/sep_model.md 6.3): in a scene of two or more SEPs
    #: (no plate) whose bodies are ``gap`` apart, each SEP gets a box of air around it, its parts'
    #: box grown by ``min(near_margin_mm, near_gap_fraction * gap)``, meshed at ``h_near_mm``, and
    #: its egg-shell (the force integral's layer) moves to that box's surface, away from the
    #: body's edges; no zones where that margin is below ``near_min_margin_mm`` (near contact) or
    #: where ``h_near_mm`` is None
    h_near_mm: float | None = 0.8
    near_margin_mm: float = 2.0
    near_gap_fraction: float = 0.25
    near_min_margin_mm: float = 0.25
    #: turned corners near contact (docs/sep_model.md 6.3): where two SEPs whose faces are not
    #: parallel are closer than the near-zone threshold, the mesh size along the vertical line
    #: through each one's point of closest approach is ``corner_gap_fraction * gap`` (where that
    #: is below the cap size); None: off
    corner_gap_fraction: float | None = 0.3

    def refined(self, factor: float = 0.5) -> MeshSettings:
        return replace(
            self,
            h_cap_mm=self.h_cap_mm * factor,
            h_rod_mm=self.h_rod_mm * factor,
            h_plate_mm=self.h_plate_mm * factor,
            h_air_mm=self.h_air_mm * factor,
            h_near_mm=None if self.h_near_mm is None else self.h_near_mm * factor,
            corner_gap_fraction=None if self.corner_gap_fraction is None else self.corner_gap_fraction * factor,
        )


@dataclass(frozen=True)
class PlacedSEP:
    """One SEP placed in the scene: face centre (x, y) mm in the plane, normal angle theta (rad)."""

    x_mm: float
    y_mm: float
    theta_rad: float


@dataclass(frozen=True)
class Scene:
    """SEPs of one mounting, optionally a steel plate facing SEP 0 (normal +x) at ``plate_gap_mm``."""

    mounting: str
    seps: tuple
    plate_gap_mm: float | None = None
    plate_size_mm: tuple = (10.0, 50.0, 50.0)  # thickness (x), width (y), height (z)
    quarter: bool = False
    geom: SEPGeometry = field(default_factory=SEPGeometry)
    caps: bool = True  # False: bare rods (verification against magpylib)


def _occ_part(part, sep: PlacedSEP):
    if part.kind == "box":
        shape = occ.Box(occ.Pnt(*part.lo), occ.Pnt(*part.hi))
    else:
        shape = occ.Cylinder(occ.Pnt(*part.lo), occ.Dir(*part.axis), r=part.radius, h=part.height)
    shape = shape.Rotate(occ.Axis(occ.Pnt(0, 0, 0), occ.Z), math.degrees(sep.theta_rad))
    return shape.Move((sep.x_mm, sep.y_mm, 0.0))


def _footprint(scene: Scene, sep: PlacedSEP):
    """shapely polygon: the SEP's meshed parts projected on the plane, placed like the SEP (mm)."""
    from shapely import affinity, geometry, ops

    parts, _ = sep_parts(scene.mounting, scene.geom)
    polys = []
    for part in parts:
        if part.role == "cap" and not scene.caps:
            continue
        if part.kind == "box":
            polys.append(geometry.box(part.lo[0], part.lo[1], part.hi[0], part.hi[1]))
        elif abs(part.axis[2]) > 0.5:  # cylinder along z: a disc in the plane
            polys.append(geometry.Point(part.lo[0], part.lo[1]).buffer(part.radius, 64))
        else:  # cylinder in the plane (along x in the SEP frame)
            x0, x1 = part.lo[0], part.lo[0] + part.height * part.axis[0]
            polys.append(geometry.box(min(x0, x1), part.lo[1] - part.radius, max(x0, x1), part.lo[1] + part.radius))
    shape = affinity.rotate(ops.unary_union(polys), sep.theta_rad, origin=(0, 0), use_radians=True)
    return affinity.translate(shape, sep.x_mm, sep.y_mm)


def body_gap_mm(scene: Scene) -> float:
    """mm, the smallest distance between the convex hulls of two SEPs of the scene (inf with fewer).

    The SEPs of a scene share their extent along z, so this is the distance of their footprints.
    """
    feet = [_footprint(scene, sep).convex_hull for sep in scene.seps]
    return min((a.distance(b) for i, a in enumerate(feet) for b in feet[i + 1 :]), default=math.inf)


def near_margin_mm(scene: Scene, mesh_settings: MeshSettings) -> float | None:
    """mm, the margin of the near-air zones of this scene, or None where it gets none (MeshSettings)."""
    if mesh_settings.h_near_mm is None or len(scene.seps) < 2 or scene.plate_gap_mm is not None:
        return None
    margin = min(mesh_settings.near_margin_mm, mesh_settings.near_gap_fraction * body_gap_mm(scene))
    return margin if margin >= mesh_settings.near_min_margin_mm else None


def corner_lines(scene: Scene, mesh_settings: MeshSettings) -> list:
    """Local mesh sizes ((x, y, z0), (x, y, z1), h) mm along the closest corners of turned SEPs.

    For each pair of SEPs whose faces are not parallel (their points of closest approach are
    unique: a corner against a corner or a face) and that get no near-air zones, the vertical line
    through each of the two points, over the SEPs' z extent, is meshed at
    ``corner_gap_fraction * gap`` where that is below ``h_cap_mm``.
    """
    from shapely import ops

    frac = mesh_settings.corner_gap_fraction
    if frac is None or len(scene.seps) < 2 or scene.plate_gap_mm is not None:
        return []
    if near_margin_mm(scene, mesh_settings) is not None:
        return []
    parts, _ = sep_parts(scene.mounting, scene.geom)
    z0 = max(0.0, min(min(p.lo[2], p.hi[2]) if p.kind == "box" else p.lo[2] - p.radius for p in parts))
    z1 = max(max(p.lo[2], p.hi[2]) if p.kind == "box" else p.lo[2] + p.radius for p in parts)
    lines = []
    feet = [_footprint(scene, sep).convex_hull for sep in scene.seps]
    for i in range(len(scene.seps)):
        for j in range(i + 1, len(scene.seps)):
            if abs(math.sin(scene.seps[i].theta_rad - scene.seps[j].theta_rad)) < 1e-9:
                continue  # parallel faces: the closest approach is a face, not a corner
            gap = feet[i].distance(feet[j])
            h = frac * gap
            if h >= mesh_settings.h_cap_mm:
                continue
            for p in ops.nearest_points(feet[i], feet[j]):
                lines.append(((p.x, p.y, z0), (p.x, p.y, z1), h))
    return lines


def _near_box(scene: Scene, sep: PlacedSEP, margin_mm: float):
    """The bounding box of one SEP's meshed parts grown by ``margin_mm``, placed like the SEP."""
    parts, _ = sep_parts(scene.mounting, scene.geom)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for part in parts:
        if part.role == "cap" and not scene.caps:
            continue
        if part.kind == "box":
            plo, phi = np.array(part.lo), np.array(part.hi)
        else:
            a = np.array(part.axis)
            ends = np.array([part.lo, np.array(part.lo) + part.height * a])
            pad = part.radius * np.sqrt(np.clip(1.0 - a * a, 0.0, 1.0))
            plo, phi = ends.min(axis=0) - pad, ends.max(axis=0) + pad
        lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
    box = occ.Box(occ.Pnt(*(lo - margin_mm)), occ.Pnt(*(hi + margin_mm)))
    box = box.Rotate(occ.Axis(occ.Pnt(0, 0, 0), occ.Z), math.degrees(sep.theta_rad))
    return box.Move((sep.x_mm, sep.y_mm, 0.0))


def build_mesh(scene: Scene, mesh_settings: MeshSettings | None = None):
    """Mesh the scene (half or quarter model); materials ``cap<k>_<i>``, ``rod<k>``, ``plate``, ``air``."""
    mesh_settings = mesh_settings or MeshSettings()
    require_ngsolve()
    A = mesh_settings.air_half_mm
    ylo = 0.0 if scene.quarter else -A
    window = occ.Box(occ.Pnt(-A, ylo, 0.0), occ.Pnt(A, A, A))
    solids = []
    for k, sep in enumerate(scene.seps):
        parts, _ = sep_parts(scene.mounting, scene.geom)
        n_cap = 0
        for part in parts:
            if part.role == "cap" and not scene.caps:
                continue
            shape = _occ_part(part, sep) * window
            if part.role == "cap":
                shape.mat(f"cap{k}_{n_cap}")
                shape.maxh = mesh_settings.h_cap_mm
                n_cap += 1
            else:
                shape.mat(f"rod{k}")
                shape.maxh = mesh_settings.h_rod_mm
            solids.append(shape)
    if scene.plate_gap_mm is not None:
        tx, wy, hz = scene.plate_size_mm
        sep0 = scene.seps[0]
        plate = occ.Box(occ.Pnt(scene.plate_gap_mm, -wy / 2, -hz / 2), occ.Pnt(scene.plate_gap_mm + tx, wy / 2, hz / 2))
        plate = plate.Rotate(occ.Axis(occ.Pnt(0, 0, 0), occ.Z), math.degrees(sep0.theta_rad))
        plate = plate.Move((sep0.x_mm, sep0.y_mm, 0.0)) * window
        plate.mat("plate")
        plate.maxh = mesh_settings.h_plate_mm
        solids.append(plate)
    bodies = occ.Glue(solids)
    air_parts = []
    margin = near_margin_mm(scene, mesh_settings)
    if margin is not None:
        # air near each SEP at its own size; it also carries that SEP's egg-shell (docs/sep_model.md 6.3)
        zones = [_near_box(scene, sep, margin) * window for sep in scene.seps]
        for k, zone in enumerate(zones[1:], start=1):
            if any((zone * z).mass > 0 for z in zones[:k]):
                raise ValueError(f"near-air zones overlap at margin {margin} mm")
        for k, zone in enumerate(zones):
            near = zone - bodies
            near.mat(f"near{k}")
            near.maxh = mesh_settings.h_near_mm
            air_parts.append(near)
        far = window - occ.Glue(zones) - bodies
    else:
        far = window - bodies
    far.mat("air")
    shape = occ.Glue([far] + air_parts + solids)
    for face in shape.faces:
        c = face.center
        if abs(c.z) < 1e-9:
            face.name = "sym_z"
        elif scene.quarter and abs(c.y) < 1e-9:
            face.name = "sym_y"
        elif abs(abs(c.x) - A) < 1e-9 or abs(c.y - A) < 1e-9 or abs(c.y + A) < 1e-9 or abs(c.z - A) < 1e-9:
            face.name = "outer"
    geo = occ.OCCGeometry(shape)
    from netgen.meshing import MeshingParameters, Pnt

    mp = MeshingParameters(maxh=mesh_settings.h_air_mm, grading=mesh_settings.grading)
    for p1, p2, h in corner_lines(scene, mesh_settings):
        mp.RestrictHLine(Pnt(*p1), Pnt(*p2), h)
    mesh = ngs.Mesh(geo.GenerateMesh(mp=mp))
    mesh.Curve(mesh_settings.order)
    return mesh


def _dirichlet(scene: Scene) -> str:
    # moments in the plane (radial): B tangential on z = 0, natural; normal to it (axial): phi = 0
    return "outer|sym_z" if scene.mounting == "axial" else "outer"


def symmetry_factor(scene: Scene) -> float:
    return 4.0 if scene.quarter else 2.0


class Model:
    """A meshed scene with its FE space; solves for given rod polarisations (T, per SEP)."""

    def __init__(
        self,
        scene: Scene,
        mesh_settings: MeshSettings | None = None,
        alnico: Alnico5 | None = None,
        steel: Steel1010 | None = None,
        mesh=None,
    ) -> None:
        mesh_settings = mesh_settings or MeshSettings()
        alnico = alnico or Alnico5()
        steel = steel or Steel1010()
        require_ngsolve()
        self.scene, self.ms, self.alnico, self.steel = scene, mesh_settings, alnico, steel
        self.mesh = mesh if mesh is not None else build_mesh(scene, mesh_settings)
        self.fes = ngs.H1(self.mesh, order=mesh_settings.order, dirichlet=_dirichlet(scene))
        self.mats = self.mesh.GetMaterials()
        _, self.e_rod = sep_parts(scene.mounting, scene.geom)
        self._inv = None

    # -- coefficient functions -------------------------------------------------------------
    def _rod_dir(self, k: int) -> tuple:
        th = self.scene.seps[k].theta_rad
        e = self.e_rod
        return (e[0] * math.cos(th) - e[1] * math.sin(th), e[0] * math.sin(th) + e[1] * math.cos(th), e[2])

    def J_cf(self, J_T):
        vals = []
        for m in self.mats:
            if m.startswith("rod"):
                k = int(m[3:])
                d = self._rod_dir(k)
                vals.append(tuple(J_T[k] * di for di in d))
            else:
                vals.append((0.0, 0.0, 0.0))
        return ngs.CoefficientFunction([ngs.CoefficientFunction(v) for v in vals])

    def mu_r_cf(self, steel_mu_r: float | None = None):
        mu_s = self.steel.mu_r_linear if steel_mu_r is None else steel_mu_r
        vals = [
            self.alnico.mu_rec if m.startswith("rod") else (mu_s if (m.startswith("cap") or m == "plate") else 1.0)
            for m in self.mats
        ]
        return ngs.CoefficientFunction(vals)

    def region(self, pattern: str):
        return self.mesh.Materials(pattern)

    # -- linear solves (superposition) -------------------------------------------------------
    def solve_linear(self, J_list, tol: float = 1e-11):
        """Potentials for each polarisation vector in ``J_list`` (CG, Jacobi preconditioner)."""
        u, v = self.fes.TnT()
        mur = self.mu_r_cf()
        if self._inv is None:
            a = ngs.BilinearForm(MU0 * mur * ngs.grad(u) * ngs.grad(v) * ngs.dx, symmetric=True)
            pre = ngs.Preconditioner(a, "local")
            a.Assemble()
            from ngsolve.krylovspace import CGSolver

            self._inv = CGSolver(a.mat, pre.mat, tol=tol, maxiter=20000)
        out = []
        for J in J_list:
            f = ngs.LinearForm(self.J_cf(J) * ngs.grad(v) * ngs.dx).Assemble()
            gf = ngs.GridFunction(self.fes)
            gf.vec.data = self._inv * f.vec
            out.append(gf)
        return out

    def B_linear(self, gf, J):
        return -MU0 * self.mu_r_cf() * ngs.grad(gf) + self.J_cf(J)

    # -- nonlinear steel --------------------------------------------------------------------
    def _steel_coenergy(self, u):
        curve = ngs.BSpline(2, [0.0] + list(self.steel.H_A_per_m), list(self.steel.B_T))
        wco = curve.Integrate()
        return wco(ngs.sqrt(1e-12 + ngs.grad(u) * ngs.grad(u)))

    def energy_density(self, u, J, nonlinear: bool):
        mats = self.mats
        rod_mu = self.alnico.mu_rec
        quad = 0.5 * MU0 * ngs.grad(u) * ngs.grad(u)
        Jcf = self.J_cf(J)
        if nonlinear:
            steel_w = self._steel_coenergy(u)
        else:
            steel_w = self.steel.mu_r_linear * quad
        parts = []
        for m in mats:
            if m.startswith("rod"):
                parts.append(rod_mu * quad - Jcf * ngs.grad(u))
            elif m.startswith("cap") or m == "plate":
                parts.append(steel_w)
            else:
                parts.append(quad)
        return ngs.CoefficientFunction(parts)

    def solve_nonlinear(self, J, gf0=None, tol: float = 1e-10, maxit: int = 40):
        """Potential with the nonlinear steel curve (Newton, started from the linear solution)."""
        u = self.fes.TrialFunction()
        a = ngs.BilinearForm(self.fes, symmetric=True)
        a += ngs.Variation(self.energy_density(u, J, True) * ngs.dx)
        gf = ngs.GridFunction(self.fes)
        if gf0 is None:
            gf0 = self.solve_linear([J])[0]
        gf.vec.data = gf0.vec
        from ngsolve.solvers import Newton

        Newton(a, gf, freedofs=self.fes.FreeDofs(), maxit=maxit, maxerr=tol, inverse="sparsecholesky", printing=False)
        return gf

    def B_nonlinear(self, gf, J):
        """B for a nonlinear solution: B = dw'/dH in steel, linear elsewhere."""
        H = -ngs.grad(gf)
        Hn = ngs.sqrt(1e-12 + H * H)
        curve = ngs.BSpline(2, [0.0] + list(self.steel.H_A_per_m), list(self.steel.B_T))
        mats = self.mats
        vals = []
        Jcf = self.J_cf(J)
        for m in mats:
            if m.startswith("rod"):
                vals.append(MU0 * self.alnico.mu_rec * H + Jcf)
            elif m.startswith("cap") or m == "plate":
                vals.append(curve(Hn) / Hn * H)
            else:
                vals.append(MU0 * H)
        return ngs.CoefficientFunction(vals)

    def Pi(self, gf, J, nonlinear: bool) -> float:
        """J (joule, full model), Pi at the potential ``gf``: integral[w'(|H|) - J . grad phi]."""
        e = ngs.Integrate(self.energy_density(gf, J, nonlinear) * ngs.dx, self.mesh)
        return float(e) * 1e-9 * symmetry_factor(self.scene)

    # -- forces -----------------------------------------------------------------------------
    def body_pattern(self, k) -> str:
        return "plate" if k == "plate" else f"cap{k}_.*|rod{k}"

    def eggshell_pattern(self, k) -> str:
        """The regions where body k's egg-shell function is 1: the body and its near-air zone."""
        if k != "plate" and f"near{k}" in self.mats:
            return f"{self.body_pattern(k)}|near{k}"
        return self.body_pattern(k)

    def eggshell(self, k):
        g = ngs.GridFunction(ngs.H1(self.mesh, order=1))
        g.Set(1.0, definedon=self.region(self.eggshell_pattern(k)))
        return g

    def force_torque(self, B1, B2, k, origin_mm=(0.0, 0.0)):
        """N, N m: planar force (Fx, Fy) and z-torque about ``origin_mm`` on body k, bilinear in B.

        T(B1, B2) = (B1 B2^T + B2 B1^T)/(2 mu0) - (B1 . B2) I/(2 mu0); F(B, B) is the force of the
        field B. Full model (the symmetry factor is applied).
        """
        g = self.eggshell(k)
        I3 = ngs.Id(3)
        T = (ngs.OuterProduct(B1, B2) + ngs.OuterProduct(B2, B1)) / (2 * MU0) - (B1 * B2) / (2 * MU0) * I3
        Tg = T * ngs.grad(g)
        x, y = ngs.x - origin_mm[0], ngs.y - origin_mm[1]
        air = self.region("air|near.*")
        vec = ngs.CoefficientFunction((Tg[0], Tg[1], x * Tg[1] - y * Tg[0]))
        fx, fy, tz = ngs.Integrate(vec, self.mesh, definedon=air)
        sf = symmetry_factor(self.scene)
        fy_out = 0.0 if self.scene.quarter else -fy * 1e-6 * sf
        tz_out = 0.0 if self.scene.quarter else -tz * 1e-9 * sf
        return np.array([-fx * 1e-6 * sf, fy_out]), tz_out

    def virtual_work_force_x(self, J, k, delta_mm: float, nonlinear: bool) -> float:
        """N, x-force on body k by central differences of Pi_min under a mesh deformation.

        Body k and its egg-shell layer are moved by +-delta along x (the order-1 hat function of
        its vertices), the potential re-solved, F = (Pi(+d) - Pi(-d)) / (2 d).
        """
        g = self.eggshell(k)
        vfes = ngs.VectorH1(self.mesh, order=1)
        deform = ngs.GridFunction(vfes)
        values = []
        for sign in (+1.0, -1.0):
            deform.Set(ngs.CoefficientFunction((sign * delta_mm * g, 0.0, 0.0)))
            self.mesh.SetDeformation(deform)
            self._inv = None
            if nonlinear:
                gf = self.solve_nonlinear(J)
            else:
                gf = self.solve_linear([J])[0]
            values.append(self.Pi(gf, J, nonlinear))
            self.mesh.UnsetDeformation()
        self._inv = None
        return (values[0] - values[1]) / (2 * delta_mm * 1e-3)

    def moment_Am2(self, gf, J, k=None, nonlinear: bool = False) -> np.ndarray:
        """A m^2, total moment integral (B/mu0 - H) dV over body k (or all magnetic bodies)."""
        B = self.B_nonlinear(gf, J) if nonlinear else self.B_linear(gf, J)
        M = B / MU0 + ngs.grad(gf)
        pattern = self.body_pattern(k) if k is not None else "cap.*|rod.*|plate"
        reg = self.region(pattern)
        m = [ngs.Integrate(M[i] * ngs.dx(definedon=reg), self.mesh) * 1e-9 for i in range(3)]
        sf = symmetry_factor(self.scene)
        # mirror images: in-plane components add up over the halves, the normal one (axial) too
        return np.array(m) * sf

    def H_along_rod(self, gf, k, n_points: int = 41) -> tuple[np.ndarray, np.ndarray]:
        """A/m: field component along the rod's moment direction at points on its axis (and s in mm)."""
        sep = self.scene.seps[k]
        parts, e = sep_parts(self.scene.mounting, self.scene.geom)
        rod = [p for p in parts if p.role == "rod"][0]
        d = np.array(self._rod_dir(k))
        base = np.array(rod.lo)
        th = sep.theta_rad
        rot = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
        p0 = rot @ base + np.array([sep.x_mm, sep.y_mm, 0.0])
        s = np.linspace(0.02, 0.98, n_points) * rod.height
        H = -ngs.grad(gf)
        out = []
        for si in s:
            p = p0 + si * d
            # half model: the axial rod's lower half is the mirror image (H_z even in z)
            p = np.array([p[0], p[1], abs(p[2])])
            hv = np.array(H(self.mesh(*p)))
            out.append(float(hv @ d))
        return s, np.array(out)

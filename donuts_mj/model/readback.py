"""Reading the physical state of a stepped collective back in the planners' terms: SEP face
positions, module centres and orientations, touching connectors; and the contact forces (the table
under each module, the module-module contacts) in the terms a user studying a move needs.

MuJoCo's contact ``frame`` has the normal (row 0) pointing from ``geom1`` to ``geom2``;
``mujoco.mj_contactForce`` returns the force that ``geom1`` exerts on ``geom2`` in that frame (a
positive normal component pushes them apart). Everything here is a pure read of ``data`` after a
step (or ``mj_forward``); nothing is changed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from donuts_core.constants import CONNECTOR_PITCH_RAD, GRAVITY_M_PER_S2, N_CONNECTORS
from donuts_mj.model.collective import Handles

#: Two connectors of different modules "touch" when their SEP faces are closer than this many R.
#: Contacting faces sit within ~0.1 mm; the next connector pair of two touching circles is 0.27 R away.
TOUCH_TOLERANCE_R = 0.1


def sep_positions_m(data: mujoco.MjData, handles: Handles, modules: Sequence[int] | None = None) -> np.ndarray:
    """World xy of every SEP face, (N, 12, 2) in metres, indexed [module, connector].

    ``modules``: only these modules' rows (in that order); each row is the same as in the full
    array, so a per-step reader that needs two modules need not read them all.
    """
    sites = handles.sep_site if modules is None else handles.sep_site[np.asarray(modules, dtype=int)]
    return data.site_xpos[sites][..., :2]


def module_centres_m(data: mujoco.MjData, handles: Handles, modules: Sequence[int] | None = None) -> np.ndarray:
    """Module centres (N, 2) m: the mean of the 12 SEP faces (robust to ring deformation)."""
    return sep_positions_m(data, handles, modules).mean(axis=1)


def module_centres_R(data: mujoco.MjData, handles: Handles) -> np.ndarray:
    return module_centres_m(data, handles) / handles.radius_m


def module_orientations_rad(data: mujoco.MjData, handles: Handles, modules: Sequence[int] | None = None) -> np.ndarray:
    """Orientation theta (N,) in (-pi, pi]: circular mean of (angle of SEP p) - p * 30 deg."""
    return orientations_of(sep_positions_m(data, handles, modules))


def orientations_of(sep: np.ndarray) -> np.ndarray:
    """:func:`module_orientations_rad` of SEP positions already read (``sep``: (N, 12, 2), as
    :func:`sep_positions_m` returns them), so that a reader that also needs the centres
    (``sep.mean(axis=1)``) gathers the sites once."""
    rel = sep - sep.mean(axis=1, keepdims=True)
    ang = np.arctan2(rel[..., 1], rel[..., 0]) - CONNECTOR_PITCH_RAD * np.arange(N_CONNECTORS)
    return np.arctan2(np.sin(ang).mean(axis=1), np.cos(ang).mean(axis=1))


def zone_bends_rad(data: mujoco.MjData, handles: Handles, modules: Sequence[int] | None = None) -> np.ndarray:
    """Bend (N, 12) of every flexible zone beyond its rest shape, rad: zone k lies between the rigid
    zones of SEPs k - 1 and k, and bends by the turn of rigid zone k relative to k - 1 less the
    pitch angle; positive inwards (towards its end-cap stop). Read from the rigid zones'
    orientations, so the same for one hinge per zone and for a zone of several hinges."""
    bodies = handles.sep_body if modules is None else handles.sep_body[list(modules)]
    xmat = data.xmat[bodies]  # (N, 12, 9)
    yaw = np.arctan2(xmat[..., 3], xmat[..., 0])
    turn = yaw - np.roll(yaw, 1, axis=1) - CONNECTOR_PITCH_RAD
    return np.arctan2(np.sin(turn), np.cos(turn))


def touching_connectors(
    data: mujoco.MjData, handles: Handles, tolerance_R: float = TOUCH_TOLERANCE_R
) -> list[tuple[int, int, int, int]]:
    """(i, k, j, l) with i < j for every connector k of module i within tolerance of connector l of j."""
    sep = sep_positions_m(data, handles).reshape(-1, 2)
    owner = np.repeat(np.arange(handles.n_modules), N_CONNECTORS)
    d = np.linalg.norm(sep[:, None, :] - sep[None, :, :], axis=-1)
    close = (d < tolerance_R * handles.radius_m) & (owner[:, None] < owner[None, :])
    a, b = np.nonzero(close)
    return [
        (int(owner[x]), int(x % N_CONNECTORS), int(owner[y]), int(y % N_CONNECTORS)) for x, y in zip(a, b, strict=True)
    ]


@dataclass(frozen=True)
class ContactReadout:
    """Forces of one sample (N) and heights (m), per module or for one module pair."""

    table_normal_N: np.ndarray  # (N,) normal force of the table on each module's feet
    weight_N: np.ndarray  # (N,) each module's weight
    foot_lift_m: np.ndarray  # (N,) highest foot bottom above where its contact starts (the table, plus the
    # loaded feet's margin; negative: pressed in)
    pair_force_N: np.ndarray  # (3,) world force on module b from module a (contacts only)

    @property
    def table_normal_frac(self) -> np.ndarray:
        """Table normal force over weight per module (1 = the table carries it all)."""
        return self.table_normal_N / self.weight_N


def foot_geoms(model: mujoco.MjModel, module: int) -> list[int]:
    """The geom ids of module ``module``'s feet (``m{i:02d}_foot_{p:02d}``, as many as it has)."""
    ids = (
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"m{module:02d}_foot_{p:02d}") for p in range(N_CONNECTORS)
    )
    return [g for g in ids if g >= 0]


def foot_lift_m(model: mujoco.MjModel, data: mujoco.MjData, feet: Sequence[int]) -> float:
    """Highest bottom of the ``feet`` above where their contact starts (the table, plus the loaded
    feet's margin; negative: pressed in)."""
    f = list(feet)
    return float(np.max(data.geom_xpos[f, 2] - model.geom_size[f, 0] - model.geom_margin[f]))


@dataclass(frozen=True)
class TableSample:
    """The table's load on each module over a run of steps (:class:`TableMeter`)."""

    normal_frac: np.ndarray  # (N,) mean table normal force over the steps / weight
    steps_off: np.ndarray  # (N,) steps in which no foot of the module touched the table
    steps: int


class TableMeter:
    """The table's normal force on every module, read after every step and averaged (a reading
    every few steps can miss or catch a single step's hop; docs/physics_model.md, table).

    Call :meth:`accumulate` after each step and :meth:`take` once per sample."""

    def __init__(
        self, model: mujoco.MjModel, handles: Handles, normal_scale: float = 1.0, floor: str = "floor"
    ) -> None:
        self.model = model
        self.floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor)
        self.geom_module = handles.body_module[model.geom_bodyid]
        self.normal_scale = float(normal_scale)
        n = handles.n_modules
        mass = np.array([model.body_mass[handles.body_module == i].sum() for i in range(n)])
        self.weight_N = mass * GRAVITY_M_PER_S2
        self._sum, self._off, self._steps = np.zeros(n), np.zeros(n, dtype=int), 0
        self._f6 = np.zeros(6)

    def geom_normals_N(self, data: mujoco.MjData) -> np.ndarray:
        """The table's normal force (the physical load, N) on every geom now (ngeom,; 0 off the table)."""
        out = np.zeros(self.model.ngeom)
        for c in range(data.ncon):
            g1, g2 = (int(g) for g in data.contact[c].geom)
            if self.floor in (g1, g2):
                mujoco.mj_contactForce(self.model, data, c, self._f6)
                out[g2 if g1 == self.floor else g1] += self._f6[0]
        return out / self.normal_scale

    def normals_N(self, data: mujoco.MjData) -> np.ndarray:
        """The table's normal force (the physical load, N) on each module now."""
        f, mod = self.geom_normals_N(data), self.geom_module
        on = mod >= 0
        return np.bincount(mod[on], weights=f[on], minlength=len(self.weight_N))

    def accumulate(self, data: mujoco.MjData) -> np.ndarray:
        """Add this step to the sample; returns this step's :meth:`normals_N`."""
        f = self.normals_N(data)
        self._sum += f
        self._off += f <= 0.0
        self._steps += 1
        return f

    def take(self) -> TableSample:
        """The sample since the last take (normal_frac NaN if no step was accumulated), and reset."""
        steps = self._steps
        frac = self._sum / (self.weight_N * steps) if steps else np.full(len(self._sum), np.nan)
        sample = TableSample(frac, self._off.copy(), steps)
        self._sum[:], self._off[:], self._steps = 0.0, 0, 0
        return sample


class ContactProbe:
    """Reads table and module-module contact forces of a compiled collective.

    Args:
        model: the compiled collective (``donuts_mj.model.collective``; feet named ``m{i:02d}_foot_{p:02d}``).
        handles: its module handles.
        floor: name of the table geom.
        normal_scale: contact normal force per newton of load (``module.table_load(profile).normal_scale``:
            the loaded feet's contacts carry their load that many times over, at a coefficient as
            many times smaller); the readout is the physical load.
    """

    def __init__(
        self, model: mujoco.MjModel, handles: Handles, floor: str = "floor", normal_scale: float = 1.0
    ) -> None:
        self.model = model
        self.handles = handles
        self.table = TableMeter(model, handles, normal_scale, floor)
        self.geom_module = self.table.geom_module
        self.floor = self.table.floor
        self.feet = [foot_geoms(model, i) for i in range(handles.n_modules)]
        self.weight_N = self.table.weight_N
        self._f6 = np.zeros(6)

    def read(self, data: mujoco.MjData, pair: tuple[int, int] | None = None) -> ContactReadout:
        """Table normal force per module, foot lift per module, and the contact force on ``pair[1]``
        from ``pair[0]`` (world frame; zeros when ``pair`` is None or they do not touch)."""
        pair_force = np.zeros(3)
        f6, gm = self._f6, self.geom_module
        lift = np.array([foot_lift_m(self.model, data, f) if f else np.nan for f in self.feet])
        if pair is None:
            return ContactReadout(self.table.normals_N(data), self.weight_N, lift, pair_force)
        for c in range(data.ncon):
            con = data.contact[c]
            g1, g2 = int(con.geom[0]), int(con.geom[1])
            m1, m2 = gm[g1], gm[g2]
            if self.floor in (g1, g2) or {m1, m2} != set(pair) or m1 == m2:
                continue
            mujoco.mj_contactForce(self.model, data, c, f6)
            on_g2 = con.frame.reshape(3, 3).T @ f6[:3]
            pair_force += on_g2 if m2 == pair[1] else -on_g2
        return ContactReadout(self.table.normals_N(data), self.weight_N, lift, pair_force)


def split_pair_force(
    data: mujoco.MjData, handles: Handles, pivot: int, mover: int, force_on_mover: np.ndarray
) -> tuple[float, float, float]:
    """(normal, tangential, vertical) N of a force on ``mover``: normal along the line from the
    pivot's centre to the mover's (+ pushes the mover away), tangential perpendicular to it in the
    plane (+ counter-clockwise about the pivot), vertical (+ up)."""
    c = module_centres_m(data, handles)
    u = c[mover] - c[pivot]
    u = u / max(float(np.linalg.norm(u)), 1e-12)
    f = np.asarray(force_on_mover, dtype=float)
    return float(f[:2] @ u), float(-u[1] * f[0] + u[0] * f[1]), float(f[2])


def face_penetration_m(data: mujoco.MjData, handles: Handles, a: tuple[int, int], b: tuple[int, int]) -> float:
    """How far SEP face ``b`` = (module, connector) lies behind face ``a`` along a's outward normal
    (m; > 0: the docking faces overlap, 0: they just touch)."""
    site_a = handles.sep_site[a[0], a[1]]
    site_b = handles.sep_site[b[0], b[1]]
    normal = data.site_xmat[site_a].reshape(3, 3)[:2, 0]
    gap = (data.site_xpos[site_b, :2] - data.site_xpos[site_a, :2]) @ normal
    return float(-gap)


def module_inertia_z(model: mujoco.MjModel, data: mujoco.MjData, handles: Handles, module: int) -> tuple[float, float]:
    """(I_o, m): z inertia of a module about its centre (kg m^2) and its mass (kg), from the model
    in its current shape (the paper's I_o of I = I_o + m r^2, section 3.2)."""
    bodies = np.nonzero(handles.body_module == module)[0]
    c = module_centres_m(data, handles)[module]
    inertia = 0.0
    mass = 0.0
    for b in bodies:
        mb = float(model.body_mass[b])
        rot = data.ximat[b].reshape(3, 3)
        inertia += float((rot @ np.diag(model.body_inertia[b]) @ rot.T)[2, 2])
        inertia += mb * float(np.sum((data.xipos[b][:2] - c) ** 2))
        mass += mb
    return inertia, mass


def undeformed_faces_m(centres: np.ndarray, thetas: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Face centres (N, 12, 2) m and outward normals (N, 12, 2) of undeformed rings: SEP k of module
    i at ``centres[i] + R (cos, sin)(thetas[i] + k pitch)`` (the faces on the circle of radius R)."""
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    th = np.asarray(thetas, dtype=float).reshape(-1)
    ang = th[:, None] + CONNECTOR_PITCH_RAD * np.arange(N_CONNECTORS)[None, :]
    normal = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    return c[:, None, :] + radius_m * normal, normal


@dataclass(frozen=True)
class RingShape:
    """Each module's faces against the undeformed ring fitted to them (its centre the mean of the
    faces, its orientation their circular mean, :func:`orientations_of`): how the ring is deformed."""

    faces_m: np.ndarray  # (N, 12, 2) measured face centres
    normals: np.ndarray  # (N, 12, 2) measured outward face normals
    rigid_faces_m: np.ndarray  # (N, 12, 2) the fitted undeformed ring's faces
    radial_m: np.ndarray  # (N, 12) face displacement along the undeformed normal (< 0: pulled in, flattened)
    turn_rad: np.ndarray  # (N, 12) face normal turned from the undeformed one (+ counter-clockwise)


def ring_shape(data: mujoco.MjData, handles: Handles, modules: Sequence[int] | None = None) -> RingShape:
    """The :class:`RingShape` of ``modules`` (default all), from the SEP sites' positions and frames."""
    sites = handles.sep_site if modules is None else handles.sep_site[np.asarray(modules, dtype=int)]
    faces = data.site_xpos[sites][..., :2]
    normals = data.site_xmat[sites][..., [0, 3]]  # the site's x axis: the face's outward normal
    rigid, rigid_n = undeformed_faces_m(faces.mean(axis=1), orientations_of(faces), handles.radius_m)
    radial = np.sum((faces - rigid) * rigid_n, axis=-1)
    cross = rigid_n[..., 0] * normals[..., 1] - rigid_n[..., 1] * normals[..., 0]
    turn = np.arctan2(cross, np.sum(rigid_n * normals, axis=-1))
    return RingShape(faces, normals, rigid, radial, turn)

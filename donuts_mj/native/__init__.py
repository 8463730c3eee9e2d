"""Magnets inside the MuJoCo step: the SEP force law as a MuJoCo engine plugin, and its loader.

The C library ``_sep_plugin`` (source ``sep_plugin.c`` here, built by the package install,
``setup.py``) registers the passive-force plugin ``donuts.sep``. A model that carries an instance
of it computes every SEP force inside ``mj_step`` (in ``mj_passive``, added to ``qfrc_passive``),
so a trial is plain ``mujoco.mj_step`` calls and many trials can run on a thread pool
(:mod:`donuts_mj.native.batch`). The law is ``donuts_mj.magnets.law``'s reference law (point dipoles at
``falloff_m`` behind the faces, full planar dipole-dipole force and torque, the induced "ferrous"
term, the contact clamp, the cutoff) applied as ``donuts_mj.sim.Simulation._apply_sep_forces``
applies it (wrench at each segment's COM, planar shortcut); ``tests/test_native.py`` checks it
against the numpy/numba path to 1e-12.

Model side, written by :func:`add_sep_plugin`:

* SEP k of module i is the site ``m{i:02d}_sep_{k:02d}`` (``donuts_mj.model.collective``'s naming);
* its magnetisation level is the ``ctrl`` of the actuator of the same name, a general actuator
  of zero gain on one of the module's joints (it holds the level and exerts nothing), so a pulse
  schedule is a control sequence (:func:`level_controls`) and ``mujoco.rollout`` or
  ``mujoco.batch`` can drive a whole trial without Python in the loop;
* the plugin instance (``INSTANCE_NAME``) holds the SEP parameters in its config and one plugin
  state entry per SEP, the SEP's pull factor ``F_sep / pull_at_contact_N`` (1 after a reset):
  a per-trial SEP strength without recompiling.

Backend choice (:func:`resolve_backend`): ``"native"``, ``"python"`` (the numba/numpy path of
``donuts_mj.sim``) or ``"auto"`` (native when the library loads, else python with a one-line
notice on stderr); the default comes from the environment variable ``DONUTS_SEP_BACKEND``
(default ``auto``).

Loading: ``donuts_mj._native_loader`` (once per process; ``import mujoco`` runs it too, through
the package's ``mujoco.plugins`` entry point). Adding a second force law (e.g. a law tabulated
from FEM, stored as custom numeric data in the model): see the ``sep_law`` table in
``sep_plugin.c``; the config attribute ``law`` selects it. Details: ``docs/native.md``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj._native_loader import LoadStatus, library_path, load

if TYPE_CHECKING:
    from donuts_mj.magnetics.law import SEPTable
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.magnets.law import SEPParams

PLUGIN_NAME = "donuts.sep"
INSTANCE_NAME = "sep_magnets"
BACKEND_ENV = "DONUTS_SEP_BACKEND"
BACKENDS = ("auto", "native", "python")
LAWS = ("dipole", "table")  # force laws the plugin knows (sep_plugin.c, kLaws)
#: The custom numeric field holding the table law's data (config attribute "table").
TABLE_NUMERIC = "sep_table"
#: Layout of that field: these header numbers, then c_nodes, t_h, t_psi, self_V, self_D, cross_V,
#: cross_D (C order). sep_plugin.c's law_table_setup reads it; format 1.
TABLE_HEADER = (
    "format",
    "plate_pull_N",
    "J_full_T",
    "q_Am",
    "pole_spacing_mm",
    "centre_depth_mm",
    "moment_axis",
    "soft_mm",
    "face_width_mm",
    "alpha_n_m3",
    "alpha_t_m3",
    "alpha_z_m3",
    "sref_a_mm",
    "sref_b_mm",
    "k_h",
    "k_psi",
    "n_c",
    "n_t_h",
    "n_t_psi",
    "c_lo_mm",
    "c_hi_mm",
    "h_lo_mm",
    "h_hi_mm",
    "psi_lo_rad",
    "psi_hi_rad",
)


_notice_given = False  # the fallback notice is printed once per process


_lib: ctypes.CDLL | None = None  # the loaded plugin library, for its exported helpers


def _library() -> ctypes.CDLL:
    global _lib
    status = load()
    if not status.ok:
        raise DonutsError(f"the native SEP plugin is not available: {status.reason}")
    if _lib is None:
        _lib = ctypes.CDLL(status.path)
        fn = _lib.donuts_step_guarded
        fn.restype = ctypes.c_int
        fn.argtypes = [
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_int,
            ctypes.c_void_p,
            ctypes.POINTER(ctypes.c_double),
        ]
    return _lib


class GuardedStepper:
    """``mj_step`` in a C loop with ``Simulation``'s guard after every step (no Python per step).

    The plugin library's ``donuts_step_guarded``: before step k it may write row k of a level
    array into the level actuators' ctrl; after every step it checks |qvel| against
    ``qvel_max``, qpos for finiteness and the fatal warning counters against ``seen``, and stops
    at the first step that fails. The GIL is released while it runs. An ``mju_error`` inside
    MuJoCo (not a warning; e.g. its arena exhausted) ends the process with MuJoCo's message
    instead of raising, as it would in a C program.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        act: np.ndarray,
        qvel_max: np.ndarray,
        fatal: np.ndarray,
        seen: np.ndarray,
    ) -> None:
        self._fn = _library().donuts_step_guarded
        self._model, self._data = model, data  # kept alive while the addresses are used
        self._m, self._d = model._address, data._address
        self.act = np.ascontiguousarray(act, dtype=np.int32).reshape(-1)
        self.qvel_max = np.ascontiguousarray(qvel_max, dtype=np.float64)
        self.fatal = np.ascontiguousarray(fatal, dtype=np.int32)
        self.seen = np.ascontiguousarray(seen, dtype=np.int32)
        self._t0 = ctypes.c_double()
        self._t0_ref = ctypes.byref(self._t0)
        if len(self.qvel_max) != model.nv or len(self.seen) != len(self.fatal):
            raise DonutsError("GuardedStepper: qvel_max needs nv entries and seen one per fatal warning")
        # addresses of the arrays this object owns (stable: they are only written in place);
        # numpy's .ctypes costs microseconds per access, more than a short call's steps
        self._ptr = (self.act.ctypes.data, self.qvel_max.ctypes.data, self.fatal.ctypes.data, self.seen.ctypes.data)

    def step(self, nstep: int, levels: np.ndarray | None = None) -> tuple[int, float]:
        """Take up to ``nstep`` steps; levels (nstep, len(act)) per step or None (ctrl as it is).

        Returns (steps taken, start time of the step that failed the guard or NaN).
        """
        lv = None
        if levels is not None:
            lv = np.ascontiguousarray(levels, dtype=np.float64)
            if lv.shape != (nstep, len(self.act)):
                raise DonutsError(f"GuardedStepper: levels must be ({nstep}, {len(self.act)})")
        act, qvel_max, fatal, seen = self._ptr
        done = self._fn(
            self._m,
            self._d,
            int(nstep),
            act,
            len(self.act),
            None if lv is None else lv.ctypes.data,
            qvel_max,
            fatal,
            len(self.fatal),
            seen,
            self._t0_ref,
        )
        return int(done), float(self._t0.value)


def available() -> bool:
    """True when the plugin is loaded (loading it if need be)."""
    return load().ok


def resolve_backend(requested: str | None = None) -> str:
    """ "native" or "python" for a requested backend ("auto", "native", "python" or None: the env).

    "auto" falls back to python with one notice line on stderr (once per process) when the plugin
    cannot load; an explicit "native" that cannot load raises :class:`DonutsError`.
    """
    global _notice_given
    req = (requested if requested is not None else os.environ.get(BACKEND_ENV, "auto")).strip().lower() or "auto"
    if req not in BACKENDS:
        raise DonutsError(
            f"unknown SEP backend {req!r} (from {BACKEND_ENV} or the caller); choose one of {', '.join(BACKENDS)}"
        )
    if req == "python":
        return "python"
    status = load()
    if status.ok:
        return "native"
    if req == "native":
        raise DonutsError(f"the native SEP plugin is not available: {status.reason}")
    if not _notice_given:
        _notice_given = True
        print(
            f"donuts: native SEP plugin unavailable ({status.reason}); using the numba/numpy magnet path",
            file=sys.stderr,
        )
    return "python"


# -------------------------------------------------------------------------------------------------
# Model side


def _count_modules(spec: mujoco.MjSpec) -> int:
    n = 0
    while spec.body(f"m{n:02d}_donut") is not None:
        n += 1
    return n


def table_numeric(tab: SEPTable) -> np.ndarray:
    """The table law's data as the plugin reads it (``TABLE_HEADER``, then the arrays), float64."""
    from donuts_mj.magnetics.geometry import SREF_A_MM, SREF_B_MM
    from donuts_mj.magnetics.law import PLATE_PULL_N

    header = [
        1.0,
        PLATE_PULL_N,
        tab.J_full_T,
        tab.q_Am,
        tab.pole_spacing_mm,
        tab.centre_depth_mm,
        tab.moment_axis,
        tab.soft_mm,
        tab.face_width_mm,
        *tab.alpha_m3,
        SREF_A_MM,
        SREF_B_MM,
        tab.k_h,
        tab.k_psi,
        len(tab.c_nodes),
        len(tab.t_h),
        len(tab.t_psi),
        *tab.blend,
    ]
    assert len(header) == len(TABLE_HEADER)
    parts = [np.asarray(header, dtype=float)] + [
        np.ascontiguousarray(a, dtype=float).reshape(-1)
        for a in (tab.c_nodes, tab.t_h, tab.t_psi, tab.self_V, tab.self_D, tab.cross_V, tab.cross_D)
    ]
    return np.concatenate(parts)


def add_sep_plugin(
    spec: mujoco.MjSpec,
    params: SEPParams,
    *,
    n_modules: int | None = None,
    groups: Sequence[int] | np.ndarray | None = None,
    law: str | None = None,
) -> None:
    """Add the SEP plugin instance and one level actuator per SEP to ``spec`` (before compiling).

    Args:
        spec: a collective's spec (``donuts_mj.model.collective``): modules ``m00_`` ... with SEP sites
            ``m{i:02d}_sep_{k:02d}``.
        params: ``donuts_mj.sep.SEPParams`` of every SEP.
        n_modules: number of modules (default: every ``m{i:02d}_donut`` body, counted from 0).
        groups: (N * 12,) interaction group of every SEP, module-major (default: its module);
            SEPs of one group do not interact (as ``Simulation``'s ``owner``); all 12 SEPs of a
            module must share a group.
        law: force law by name (``LAWS``); default ``params.law`` ("dipole" if it has none). The
            table law's data (``params.mounting``'s shipped table) goes into the custom numeric
            field ``TABLE_NUMERIC``.
    Raises:
        DonutsError: the plugin cannot load, a site is missing, or an argument is out of range.
    """
    from donuts_mj.magnets.field import DEFAULT_SKIN_M
    from donuts_mj.magnets.law import CLAMP_FRACTION  # lazy: sep imports scipy

    status = load()
    if not status.ok:
        raise DonutsError(f"the native SEP plugin is not available: {status.reason}")
    if law is None:
        law = getattr(params, "law", "dipole")
    if law not in LAWS:
        raise DonutsError(f"unknown SEP force law {law!r}; choose one of {', '.join(LAWS)}")
    table = None
    if law == "table":
        from donuts_mj.magnets.law import sep_table

        if spec.numeric(TABLE_NUMERIC) is not None:
            raise DonutsError(f"add_sep_plugin: the spec already has a numeric field {TABLE_NUMERIC!r}")
        table = table_numeric(sep_table(getattr(params, "mounting", "radial")))
    n = _count_modules(spec) if n_modules is None else int(n_modules)
    if n < 1:
        raise DonutsError("add_sep_plugin: the spec has no DONUT modules (no body m00_donut)")
    config = {
        "modules": str(n),
        "law": law,
        "pull_at_contact_N": repr(float(params.pull_at_contact_N)),
        "falloff_m": repr(float(params.falloff_m)),
        "ferrous_fraction": repr(float(params.ferrous_fraction)),
        "cap_soft_fraction": repr(float(params.cap_soft_fraction)),
        "cutoff_m": repr(float(params.cutoff_m)),
        "clamp_fraction": repr(float(CLAMP_FRACTION)),
        "skin_m": repr(float(DEFAULT_SKIN_M)),
    }
    if table is not None:
        config["table"] = TABLE_NUMERIC
    if groups is not None:
        g = np.asarray(groups).reshape(-1)
        if len(g) != n * N_CONNECTORS or not np.all(g == np.round(g)):
            raise DonutsError(f"add_sep_plugin: groups must give an integer for each of the {n * N_CONNECTORS} SEPs")
        if np.any(g.reshape(n, N_CONNECTORS) != g.reshape(n, N_CONNECTORS)[:, :1]):
            # the SEPs of one module never interact with each other (the pair search runs over
            # pairs of modules); a group is a set of whole modules
            raise DonutsError("add_sep_plugin: groups must give all 12 SEPs of a module the same group")
        config["groups"] = " ".join(str(int(x)) for x in g)
    if any(p.name == INSTANCE_NAME for p in spec.plugins):
        raise DonutsError(f"add_sep_plugin: the spec already has a plugin instance {INSTANCE_NAME!r}")
    first_joint = spec.joints[0].name if len(spec.joints) else None
    targets = []
    for i in range(n):
        target = f"m{i:02d}_root_x" if spec.joint(f"m{i:02d}_root_x") is not None else first_joint
        if target is None:
            raise DonutsError("add_sep_plugin: the spec has no joint to hang the level actuators on")
        for k in range(N_CONNECTORS):
            name = f"m{i:02d}_sep_{k:02d}"
            if spec.site(name) is None:
                raise DonutsError(f"add_sep_plugin: the spec has no SEP site {name!r}")
            if spec.actuator(name) is not None:
                raise DonutsError(f"add_sep_plugin: the spec already has an actuator {name!r}")
        targets.append(target)
    for i, target in enumerate(targets):  # everything checked: now change the spec
        for k in range(N_CONNECTORS):
            # zero gain and bias: the actuator holds the level in ctrl and exerts nothing
            spec.add_actuator(
                name=f"m{i:02d}_sep_{k:02d}",
                target=target,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                gainprm=[0.0] * 10,
                biastype=mujoco.mjtBias.mjBIAS_NONE,
                ctrlrange=[-1.0, 1.0],
                ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                group=5,
            )
    if table is not None:
        spec.add_numeric(name=TABLE_NUMERIC, data=table.tolist())
    spec.activate_plugin(PLUGIN_NAME)  # as <extension><plugin plugin="donuts.sep"/> in MJCF
    plugin = spec.add_plugin(name=INSTANCE_NAME, plugin_name=PLUGIN_NAME, active=True)
    plugin.config = config


def has_sep_plugin(model: mujoco.MjModel) -> bool:
    """True when the compiled model carries the SEP plugin instance."""
    return model.nplugin > 0 and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PLUGIN, INSTANCE_NAME) >= 0


@dataclass(frozen=True)
class SEPControls:
    """Where a compiled model with the SEP plugin keeps the SEP levels and pull factors.

    ``act`` (N, 12): actuator id of every SEP (its ctrl is the level); ``state`` slice: the
    instance's plugin-state entries (one pull factor per SEP, module-major).
    """

    n_modules: int
    act: np.ndarray
    state_start: int
    groups: np.ndarray

    @staticmethod
    def of(model: mujoco.MjModel) -> SEPControls:
        inst = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_PLUGIN, INSTANCE_NAME)
        if inst < 0:
            raise DonutsError(f"the model has no SEP plugin instance {INSTANCE_NAME!r}")
        n = model.plugin_statenum[inst] // N_CONNECTORS
        act = np.array(
            [
                [
                    mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"m{i:02d}_sep_{k:02d}")
                    for k in range(N_CONNECTORS)
                ]
                for i in range(n)
            ],
            dtype=int,
        )
        if (act < 0).any():
            raise DonutsError("the model's SEP plugin lacks level actuators")
        groups = np.repeat(np.arange(n), N_CONNECTORS)
        cfg = _plugin_config(model, inst).get("groups")
        if cfg:
            groups = np.array([int(x) for x in cfg.split()], dtype=int)
        return SEPControls(int(n), act, int(model.plugin_stateadr[inst]), groups)

    @property
    def state(self) -> slice:
        return slice(self.state_start, self.state_start + self.n_modules * N_CONNECTORS)

    def set_levels(self, data: mujoco.MjData, levels: np.ndarray) -> None:
        """Write (N, 12) levels in [-1, 1] into the level actuators' ctrl."""
        data.ctrl[self.act.reshape(-1)] = np.asarray(levels, dtype=float).reshape(-1)

    def levels(self, data: mujoco.MjData) -> np.ndarray:
        """(N, 12) levels the plugin reads (the ctrl, clamped to [-1, 1])."""
        return np.clip(data.ctrl[self.act], -1.0, 1.0)

    def set_pull_factors(self, data: mujoco.MjData, factors: float | np.ndarray) -> None:
        """Set every SEP's pull, as a factor of the configured pull_at_contact_N: scalar or (N, 12).

        The SEP's dipole moment scales with the square root (pull ~ moment^2); its soft (induced)
        response does not change. Part of the plugin state: mj_resetData sets 1 again.
        """
        f = np.broadcast_to(np.asarray(factors, dtype=float), (self.n_modules, N_CONNECTORS))
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            raise DonutsError("SEP pull factors must be finite numbers >= 0")
        data.plugin_state[self.state] = f.reshape(-1)

    def pull_factors(self, data: mujoco.MjData) -> np.ndarray:
        return np.array(data.plugin_state[self.state]).reshape(self.n_modules, N_CONNECTORS)


def _plugin_config(model: mujoco.MjModel, instance: int) -> dict[str, str]:
    """The config attributes of a plugin instance, by name (from mjModel.plugin_attr)."""
    names = (
        "modules",
        "law",
        "pull_at_contact_N",
        "falloff_m",
        "ferrous_fraction",
        "cap_soft_fraction",
        "cutoff_m",
        "clamp_fraction",
        "groups",
        "skin_m",
        "table",
    )
    start = int(model.plugin_attradr[instance])
    raw = bytes(np.asarray(model.plugin_attr, dtype=np.uint8)[start:]).split(b"\0")
    return {k: raw[i].decode() for i, k in enumerate(names) if i < len(raw)}


def level_controls(
    bank: SEPBank, t0_s: float, dt_s: float, nstep: int, act: np.ndarray, ctrl0: np.ndarray
) -> tuple[np.ndarray, float]:
    """The ctrl sequence that drives ``bank``'s levels over ``nstep`` steps from time ``t0_s``.

    Row k is the ctrl before step k, whose start time is t0 + dt + ... + dt (k additions, as
    MuJoCo advances ``data.time``): the bank is advanced to that time, as ``Simulation.step``
    advances it before each step. ``ctrl0`` (nu,) holds the other actuators' controls. The bank
    is advanced in place. Returns (controls (nstep, nu), the time after the last step).
    """
    out = np.empty((nstep, len(ctrl0)))
    out[:] = ctrl0
    flat = act.reshape(-1)
    times = np.empty(nstep + 1)  # start time of every step, by MuJoCo's additions
    t = t0_s
    for k in range(nstep):
        times[k] = t
        t = t + dt_s
    times[nstep] = t
    if nstep == 0:
        return out, t
    bank.advance(times[0])
    if bank.pending == 0:  # no pulse left: the levels stay (advancing the clock changes nothing else)
        out[:, flat] = bank.levels.reshape(-1)
        bank.advance(times[nstep - 1])
        return out, t
    rows = np.empty((nstep, len(flat)))
    version = None
    levels = None
    for k in range(nstep):
        if k:
            bank.advance(times[k])
        v = bank.version
        if v != version:
            levels = bank.levels.reshape(-1)
            version = v
        rows[k] = levels
    out[:, flat] = rows
    return out, t


def strength_to_pull_factor(pull_N: float | np.ndarray, params: SEPParams) -> np.ndarray:
    """Pull factor(s) for SEP pulls ``pull_N`` (N) given the model's configured parameters."""
    f = np.asarray(pull_N, dtype=float) / float(params.pull_at_contact_N)
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise DonutsError("SEP pulls must be finite numbers >= 0 N")
    return f


__all__ = [
    "BACKENDS",
    "BACKEND_ENV",
    "INSTANCE_NAME",
    "LAWS",
    "PLUGIN_NAME",
    "TABLE_HEADER",
    "TABLE_NUMERIC",
    "GuardedStepper",
    "LoadStatus",
    "SEPControls",
    "add_sep_plugin",
    "available",
    "has_sep_plugin",
    "level_controls",
    "library_path",
    "load",
    "resolve_backend",
    "strength_to_pull_factor",
    "table_numeric",
]

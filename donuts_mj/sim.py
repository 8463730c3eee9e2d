"""Stepping a DONUT collective: SEP forces each step and a guard against silent blow-ups.

Each step is ``mj_step1`` (positions, velocities, collisions), then the SEP forces for the current
positions written into ``data.xfrc_applied``, then ``mj_step2`` (constraint solve, integration):
the magnets act on the very state they were computed from, with no one-step lag and no global
callback.

MuJoCo meets a NaN or a diverging acceleration by resetting the data and raising a warning
counter; the run would go on from the initial state as if nothing happened. The guard here
raises :class:`PhysicsInstability` instead, naming the simulated time and the module.

The per-step gathers, the wrench update and the guard run as compiled numba kernels
(``donuts_mj.magnets._kernels``) when numba is available and ``DONUTS_NO_NUMBA`` is not set, else as
the numpy code beside them; both give the same results.

Native backend: a model built with the SEP plugin (``donuts_mj.native.add_sep_plugin``, which
``build_collective`` adds by default) computes the same magnet forces inside ``mj_step``; each
step is then the bank's levels written into the level actuators' ctrl (when they change) and
one ``mujoco.mj_step``, with the same guard. ``sep_backend="python"`` keeps the path above on
such a model (its plugin then sees every level at 0 and adds nothing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.magnets import _kernels
from donuts_mj.model.collective import Handles, module_handles
from donuts_mj.model.params import Profile
from donuts_mj.model.readback import module_centres_m, module_orientations_rad, sep_positions_m, touching_connectors

if TYPE_CHECKING:
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.magnets.field import SEPForceField
    from donuts_mj.magnets.law import SEPParams

# MuJoCo warnings that mean the state is garbage (MuJoCo has just reset it).
_FATAL_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)


#: native backend: steps per call of the C loop while pulses are pending (their levels precomputed)
_NATIVE_CHUNK = 64


class PhysicsInstability(DonutsError):
    """The simulation blew up (NaN, MuJoCo reset, or an absurd velocity)."""

    def __init__(self, message: str, time_s: float, module: int | None) -> None:
        super().__init__(message)
        self.time_s = time_s
        self.module = module


@dataclass(frozen=True)
class ModuleState:
    """Physical state of every module in the planners' terms (index = module id)."""

    time_s: float
    centres_m: np.ndarray  # (N, 2)
    centres_R: np.ndarray  # (N, 2)
    thetas_rad: np.ndarray  # (N,)
    sep_positions_m: np.ndarray  # (N, 12, 2)
    touching: list[tuple[int, int, int, int]]  # (i, k, j, l): connector k of i touches l of j


class Simulation:
    """A compiled collective plus its SEP bank, stepped with magnet forces and the guard.

    Args:
        model, data: compiled collective (``donuts_mj.builder.build_collective``).
        profile: the physical profile the model was built from (numerics limits for the guard).
        sep_bank: a ``donuts_mj.sep.SEPBank`` for the modules, or None for no magnets.
        owner: (N * 12,) magnet-interaction group of every SEP (default: its module). SEPs of one
            group do not interact; giving every module held static one shared group skips the
            static-static pairs, which move nothing. With the native backend the groups are the
            plugin's (``add_sep_plugin(groups=...)``) and ``owner`` must equal them.
        sep_backend: "native" (the model's SEP plugin), "python" (this module's numba/numpy path)
            or None: native when the model carries the plugin, else python.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        profile: Profile,
        sep_bank: SEPBank | None = None,
        handles: Handles | None = None,
        owner: np.ndarray | None = None,
        sep_backend: str | None = None,
    ) -> None:
        self.model = model
        self.data = data
        self.profile = profile
        self.sep_bank = sep_bank
        self.handles = handles or module_handles(model, profile.geometry.radius_m)
        h = self.handles
        if sep_bank is not None and getattr(sep_bank, "n_modules", h.n_modules) != h.n_modules:
            raise DonutsError(f"SEP bank has {sep_bank.n_modules} modules, the model {h.n_modules}")
        self._sep_params = profile.sep_params() if sep_bank is not None else None
        # Hot-loop index arrays (flattened module-major: row = module * 12 + connector).
        self._site = h.sep_site.reshape(-1)
        self._body = h.sep_body.reshape(-1)
        self._owner = (
            np.repeat(np.arange(h.n_modules), N_CONNECTORS)
            if owner is None
            else np.asarray(owner, dtype=int).reshape(-1)
        )
        if len(self._owner) != h.n_modules * N_CONNECTORS:
            raise DonutsError(f"owner must give a group for each of the {h.n_modules * N_CONNECTORS} SEPs")
        self._fatal = np.array([int(w) for w in _FATAL_WARNINGS])
        self._warn_seen = np.asarray(data.warning.number)[self._fatal].copy()
        n = profile.numerics
        self._max_speed = n.max_speed_m_per_s
        self._max_spin = n.max_spin_rad_per_s
        # Which dofs are translations (slide) and which rotations, to compare with the right limit.
        slide = model.jnt_type[model.dof_jntid] == mujoco.mjtJoint.mjJNT_SLIDE
        self._vel_limit = np.where(slide, self._max_speed, self._max_spin)
        # Module pairs farther apart than this cannot feel each other's magnets (m).
        cutoff = getattr(self._sep_params, "cutoff_m", 0.04) if self._sep_params else 0.0
        self._reach_m = 2.0 * profile.geometry.radius_m + cutoff
        self._last_force = np.zeros((h.n_modules * N_CONNECTORS, 2))  # python path: last_sep_force_N
        self._stepped = False
        # wrench (force, torque) the magnets last wrote on each SEP's segment body
        self._applied = np.zeros((h.n_modules * N_CONNECTORS, 6))
        # Fast magnet path: neighbour list + fused pair evaluation (donuts_mj.sep.SEPForceField);
        # same force law as donuts_mj.sep.sep_forces, which stays the reference.
        self._field: SEPForceField | None = None
        if sep_bank is not None:
            from donuts_mj.magnets.field import SEPForceField  # lazy: only runs with magnets

            self._field = SEPForceField(self._owner, self.sep_params)
        self._field_version = -1
        self._bank_key: tuple[Any, Any] = (None, None)  # (bank, bank.version) levels were read at
        self._level = np.zeros(h.n_modules * N_CONNECTORS)
        self._any_on = False
        self._xy_idx = (3 * self._site[:, None] + np.arange(2)).reshape(-1, 2)
        self._nrm_idx = (9 * self._site[:, None] + np.array([0, 3])).reshape(-1, 2)
        # Planar model (only slides and z hinges): torques about x and y move no dof, so the
        # magnets' x/y torques (from the SEP plane's height above a COM) are left out exactly.
        jt = model.jnt_type
        hinge = jt == mujoco.mjtJoint.mjJNT_HINGE
        z_axis = np.all(np.abs(model.jnt_axis[:, :2]) < 1e-12, axis=1)
        self._planar = bool(np.all((jt == mujoco.mjtJoint.mjJNT_SLIDE) | (hinge & z_axis)))
        self._rows = np.zeros(0, dtype=int)  # SEP rows the magnets last wrote to
        self._rows_body = np.zeros(0, dtype=int)
        self._wrench = np.zeros((0, 6))  # wrench last written on those rows' bodies
        # compiled per-step kernels, or None for the numpy code (same results)
        self._kern = _kernels.kernels()
        self._pos = np.empty((h.n_modules * N_CONNECTORS, 2))  # kernel path: gathered face points
        self._normal = np.empty((h.n_modules * N_CONNECTORS, 2))  # and normals
        self._native = self._native_controls(sep_backend)

    def _native_controls(self, backend: str | None) -> Any:
        """The model's SEP plugin controls when the native backend runs the magnets, else None."""
        from donuts_mj import native  # lazy: loads the plugin library

        if backend not in (None, "native", "python"):
            raise DonutsError(f"unknown SEP backend {backend!r} for a Simulation; choose native or python")
        if backend == "python" or (backend is None and not native.has_sep_plugin(self.model)):
            return None
        if not native.has_sep_plugin(self.model):
            raise DonutsError(
                "sep_backend='native' needs a model built with the SEP plugin (donuts_mj.native.add_sep_plugin)"
            )
        ctl = native.SEPControls.of(self.model)
        if ctl.n_modules != self.handles.n_modules:
            raise DonutsError(f"the SEP plugin has {ctl.n_modules} modules, the model {self.handles.n_modules}")
        if not np.array_equal(ctl.groups, self._owner):
            raise DonutsError("owner groups differ from the SEP plugin's: pass them to add_sep_plugin(groups=...)")
        self._native_version: Any = None  # bank version whose levels are in ctrl
        self._stepper = native.GuardedStepper(
            self.model, self.data, ctl.act, self._vel_limit, self._fatal, self._warn_seen
        )
        return ctl

    @property
    def backend(self) -> str:
        """ "native" (the model's SEP plugin computes the magnets) or "python"."""
        return "python" if self._native is None else "native"

    @property
    def last_sep_force_N(self) -> np.ndarray:
        """(N * 12, 2) N, the magnet force on every SEP in the last step (zero before the first).

        Native backend: evaluated on demand with ``donuts_mj.magnets.law.sep_forces`` for the levels,
        pull factors and SEP positions the plugin used (those of the state before the last step).
        """
        if self._native is None or self.sep_bank is None or not self._stepped:
            return self._last_force
        from donuts_mj.magnets.law import sep_forces

        ctl, d = self._native, self.data
        f = ctl.pull_factors(d).reshape(-1)
        pos = d.site_xpos[self._site][:, :2]
        normal = d.site_xmat[self._site][:, [0, 3]]
        force, _ = sep_forces(
            pos,
            normal,
            ctl.levels(d).reshape(-1),
            self._owner,
            self.sep_params,
            pull_factor=None if np.all(f == 1.0) else f,
        )
        return force

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    # -- magnets -------------------------------------------------------------------------------
    @property
    def sep_params(self) -> SEPParams:
        """The SEP law the magnets follow (the profile's); only a simulation with a bank has it."""
        if self._sep_params is None:
            raise DonutsError("Simulation: no SEP bank, so no SEP parameters")
        return self._sep_params

    def _clear_sep_forces(self) -> None:
        """Take back every magnet wrench written so far, keeping any force the user applied."""
        if len(self._rows):
            self.data.xfrc_applied[self._rows_body] -= self._wrench
            self._last_force[self._rows] = 0.0
            self._applied[self._rows] = 0.0
        self._rows = np.zeros(0, dtype=int)
        self._rows_body = np.zeros(0, dtype=int)
        self._wrench = np.zeros((0, 6))
        # the next evaluation sets the rows again (else switching the same SEPs back on after all
        # were off found no rows here while the field, not rebuilt, returned its old ones)
        self._field_version = -1

    def _apply_sep_forces(self) -> None:
        bank = self.sep_bank
        if bank is None:
            return
        d = self.data
        bank.advance(d.time)
        version = getattr(bank, "version", None)
        key = self._bank_key
        if version is None or key[0] is not bank or key[1] != version:
            self._level = np.asarray(bank.levels, dtype=float).reshape(-1)
            self._any_on = bool(self._level.any())
            changed = None  # compare: a new bank may have the same levels
            self._bank_key = (bank, version)
        else:
            changed = False
        level = self._level
        if not self._any_on:
            if len(self._rows):
                self._clear_sep_forces()
            return
        kern = self._kern
        if kern is not None:
            pos, normal = self._pos, self._normal
            kern.gather_sites(d.site_xpos, d.site_xmat, self._site, pos, normal)
        else:
            pos = d.site_xpos.reshape(-1)[self._xy_idx]  # (M, 2) SEP face points
            normal = d.site_xmat.reshape(-1)[self._nrm_idx]  # site x axis = outward SEP normal
        field = self._field
        if field is None:
            raise DonutsError("Simulation: give the SEP bank when the simulation is made (sep_bank=), not later")
        rows, force, torque_dip, dip = field.evaluate(pos, normal, level, level_changed=changed)
        # the rows that take part changed (the length test also keeps the kernel's writes in bounds
        # should the field have been replaced by another one)
        if field.version != self._field_version or len(rows) != len(self._rows):
            self._clear_sep_forces()
            self._field_version = field.version
            self._rows = rows
            self._rows_body = self._body[rows]
            self._wrench = np.zeros((len(rows), 6))
        if not len(rows):
            return
        body = self._rows_body
        if kern is not None:  # the code below, one row at a time, updating self._wrench in place
            kern.write_wrench(
                d.xfrc_applied,
                body,
                rows,
                dip,
                d.xipos,
                force,
                torque_dip,
                self._site,
                d.site_xpos,
                self._planar,
                self._wrench,
                self._applied,
                self._last_force,
            )
            return
        # xfrc_applied acts at the body's centre of mass: move each force there from the SEP's
        # dipole point (where torque_dip is taken); z arm from the SEP face (in-plane forces).
        com = d.xipos[body]
        arm = dip - com[:, :2]
        w = np.zeros((len(rows), 6))
        w[:, :2] = force
        w[:, 5] = arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0] + torque_dip
        if not self._planar:  # x/y torques of the in-plane force about a COM off the SEP plane
            arm_z = d.site_xpos[self._site[rows], 2] - com[:, 2]
            w[:, 3] = -arm_z * force[:, 1]
            w[:, 4] = arm_z * force[:, 0]
        d.xfrc_applied[body] += w - self._wrench
        self._wrench = w
        self._applied[rows] = w
        self._last_force[rows] = force

    # -- stepping ------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps; raise :class:`PhysicsInstability` on a blow-up."""
        m, d = self.model, self.data
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        apply = self._apply_sep_forces if self.sep_bank is not None else None
        warning, fatal, limit = d.warning, self._fatal, self._vel_limit
        qvel, qpos = d.qvel, d.qpos
        kern = self._kern
        self._stepped = True
        if self._native is not None:
            self._step_native(n)
            return
        if kern is not None:  # the loop below with the checks compiled (same decisions)
            wnum = warning.number  # a view of MjData's counters
            warned, state_ok = kern.warned, kern.state_ok
            for _ in range(n):
                t0 = d.time
                step1(m, d)
                if warned(wnum, fatal, self._warn_seen):
                    self._check(t0)
                if apply is not None:
                    apply()
                step2(m, d)
                if not state_ok(qvel, limit, qpos, wnum, fatal, self._warn_seen):
                    self._check(t0)
            return
        for _ in range(n):
            t0 = d.time
            step1(m, d)
            if (warning.number[fatal] > self._warn_seen).any():
                self._check(t0)  # MuJoCo has just reset the state: report before the magnets see it
            if apply is not None:
                apply()
            step2(m, d)
            # fast guard: NaN fails "<=", so one comparison catches non-finite and too fast
            if not (
                (np.abs(qvel) <= limit).all()
                and np.isfinite(qpos.sum())
                and not (warning.number[fatal] > self._warn_seen).any()
            ):
                self._check(t0)

    def _step_native(self, n: int) -> None:
        """``step`` with the magnets in the model's SEP plugin: levels into ctrl, mj_step, guard.

        The steps run in the plugin library's C loop (``donuts_mj.native.GuardedStepper``): with
        no pulse pending, all ``n`` at once; else in chunks whose per-step levels the bank gives,
        advanced to each step's start time as ``_apply_sep_forces`` advances it.
        """
        d, bank, st = self.data, self.sep_bank, self._stepper
        dt = self.model.opt.timestep
        st.seen[:] = self._warn_seen
        done = 0
        while done < n:
            if bank is None or bank.pending == 0:  # the levels stay as they are from here on
                t = d.time
                if bank is not None:
                    bank.advance(t)
                    if bank.version != self._native_version:
                        d.ctrl[st.act] = bank.levels.reshape(-1)
                        self._native_version = bank.version
                k, t_fail = st.step(n - done)
                if bank is not None and k > 1:  # the bank's clock at the last step's start, as per step
                    for _ in range(k - 1):
                        t = t + dt
                    bank.advance(t)
            else:
                k = min(n - done, _NATIVE_CHUNK)
                rows = np.empty((k, len(st.act)))
                t = d.time
                version, lv = None, None
                for j in range(k):
                    bank.advance(t)
                    if bank.version != version:
                        version, lv = bank.version, bank.levels.reshape(-1)
                    rows[j] = lv
                    t = t + dt  # as MuJoCo advances data.time
                k, t_fail = st.step(k, rows)
                self._native_version = None  # ctrl holds the chunk's last row: rewrite next time
            done += k
            if t_fail == t_fail:  # not NaN: the last step failed the guard
                self._check(t_fail)

    def run_until(self, t_end_s: float) -> None:
        steps = int(round((t_end_s - self.time) / self.model.opt.timestep))
        if steps > 0:
            self.step(steps)

    def _check(self, t0: float) -> None:
        d = self.data
        counts = np.asarray(d.warning.number)[self._fatal]
        if np.any(counts > self._warn_seen):
            k = int(np.argmax(counts > self._warn_seen))
            dof = int(d.warning[_FATAL_WARNINGS[k]].lastinfo)
            module = self._module_of_dof(dof)
            self._warn_seen = counts.copy()
            raise PhysicsInstability(
                f"simulation unstable at t = {t0:.4f} s: MuJoCo {_FATAL_WARNINGS[k].name} "
                f"(dof {dof}, module {module}); MuJoCo reset the state{self._timestep_hint()}",
                t0,
                module,
            )
        qvel = d.qvel
        bad = ~np.isfinite(qvel) | (np.abs(qvel) > self._vel_limit)
        if bad.any() or not np.all(np.isfinite(d.qpos)):
            dof = int(np.argmax(bad)) if bad.any() else int(np.argmax(~np.isfinite(d.qpos[: self.model.nv])))
            module = self._module_of_dof(dof)
            raise PhysicsInstability(
                f"simulation unstable at t = {d.time:.4f} s: module {module} dof {dof} velocity "
                f"{qvel[dof]:.3g} beyond {self._vel_limit[dof]:g} (m/s or rad/s) or not finite"
                f"{self._timestep_hint()}",
                float(d.time),
                module,
            )

    def _timestep_hint(self) -> str:
        """What to try: the SEP pull near contact is applied once per step, so strong pulls, light
        modules and soft rings need a finer step (measured: docs/calibration.md 3.2, the wide box)."""
        dt = float(self.model.opt.timestep)
        half = f"{dt / 2:g}"
        return (
            f"; a finer timestep may help: numerics.timestep_s = {half} "
            f"(now {dt:g} s; --set numerics.timestep_s={half})"
        )

    def _module_of_dof(self, dof: int) -> int | None:
        if 0 <= dof < len(self.handles.dof_module):
            mod = int(self.handles.dof_module[dof])
            return mod if mod >= 0 else None
        return None

    # -- state ---------------------------------------------------------------------------------
    def module_state(self) -> ModuleState:
        d, h = self.data, self.handles
        c = module_centres_m(d, h)
        return ModuleState(
            time_s=self.time,
            centres_m=c,
            centres_R=c / h.radius_m,
            thetas_rad=module_orientations_rad(d, h),
            sep_positions_m=sep_positions_m(d, h).copy(),
            touching=touching_connectors(d, h),
        )

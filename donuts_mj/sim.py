"""Stepping a DONUT collective: SEP forces each step and a guard against silent blow-ups.

Each step is ``mj_step1`` (positions, velocities, collisions), then the SEP forces for the current
positions written into ``data.xfrc_applied``, then ``mj_step2`` (constraint solve, integration):
the magnets act on the very state they were computed from, with no one-step lag and no global
callback.

MuJoCo meets a NaN or a diverging acceleration by resetting the data and raising a warning
counter; the run would go on from the initial state as if nothing happened. The guard here
raises :class:`PhysicsInstability` instead, naming the simulated time and the module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from donuts_mj.builder import (
    Handles,
    module_centres_m,
    module_handles,
    module_orientations_rad,
    sep_positions_m,
    touching_connectors,
)
from donuts_mj.params import N_SEGMENTS, Profile
from planners.errors import DonutsError

# MuJoCo warnings that mean the state is garbage (MuJoCo has just reset it).
_FATAL_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)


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
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, profile: Profile,
                 sep_bank: Any = None, handles: Handles | None = None) -> None:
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
        self._owner = np.repeat(np.arange(h.n_modules), N_SEGMENTS)
        self._warn_seen = np.array([data.warning[w].number for w in _FATAL_WARNINGS])
        n = profile.numerics
        self._max_speed = n.max_speed_m_per_s
        self._max_spin = n.max_spin_rad_per_s
        # Which dofs are translations (slide) and which rotations, to compare with the right limit.
        slide = model.jnt_type[model.dof_jntid] == mujoco.mjtJoint.mjJNT_SLIDE
        self._vel_limit = np.where(slide, self._max_speed, self._max_spin)
        # Module pairs farther apart than this cannot feel each other's magnets (m).
        cutoff = getattr(self._sep_params, "cutoff_m", 0.04) if self._sep_params else 0.0
        self._reach_m = 2.0 * profile.geometry.radius_m + cutoff
        self.last_sep_force_N = np.zeros((h.n_modules * N_SEGMENTS, 2))
        # wrench (force, torque) the magnets last wrote on each SEP's segment body
        self._applied = np.zeros((h.n_modules * N_SEGMENTS, 6))

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    # -- magnets -------------------------------------------------------------------------------
    def _apply_sep_forces(self) -> None:
        bank = self.sep_bank
        if bank is None:
            return
        from donuts_mj.sep import sep_forces  # lazy: only runs with magnets

        d = self.data
        bank.advance(d.time)
        level = np.asarray(bank.levels, dtype=float).reshape(-1)
        xfrc = d.xfrc_applied
        # Take back what the magnets wrote last step, keeping any force the user applied.
        xfrc[self._body] -= self._applied
        self._applied[:] = 0.0
        self.last_sep_force_N[:] = 0.0
        if not np.any(level):
            return
        pos3 = d.site_xpos[self._site]
        pos = pos3[:, :2]
        # Only modules with a neighbour in reach take part (cheap module-level prefilter).
        n_mod = self.handles.n_modules
        centres = pos.reshape(n_mod, N_SEGMENTS, 2).mean(axis=1)
        if n_mod > 1:
            dist = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)
            np.fill_diagonal(dist, np.inf)
            active = level.reshape(n_mod, N_SEGMENTS).any(axis=1)
            near = dist < self._reach_m
            # a module takes part if it is near a module where either of the two has an on SEP
            part = (near & (active[:, None] | active[None, :])).any(axis=1)
        else:
            part = np.zeros(1, dtype=bool)
        if not part.any():
            return
        rows = np.nonzero(np.repeat(part, N_SEGMENTS))[0]
        xmat = d.site_xmat[self._site[rows]]
        normal = xmat[:, [0, 3]]  # site x axis = outward SEP normal, in the plane
        force, torque = sep_forces(pos[rows], normal, level[rows], self._owner[rows], self._sep_params)
        self.last_sep_force_N[rows] = force
        body = self._body[rows]
        # xfrc_applied acts at the body's centre of mass: move the force from the SEP face there.
        arm = pos3[rows] - d.xipos[body]
        fx, fy = force[:, 0], force[:, 1]
        # torque of the in-plane force about the COM (arm x F), plus the SEP's own z torque
        w = self._applied[rows]
        w[:, 0] = fx
        w[:, 1] = fy
        w[:, 3] = -arm[:, 2] * fy
        w[:, 4] = arm[:, 2] * fx
        w[:, 5] = arm[:, 0] * fy - arm[:, 1] * fx + torque
        self._applied[rows] = w
        xfrc[body] += w

    # -- stepping ------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps; raise :class:`PhysicsInstability` on a blow-up."""
        m, d = self.model, self.data
        for _ in range(n):
            t0 = d.time
            mujoco.mj_step1(m, d)
            if d.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number or d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number:
                self._check(t0)  # MuJoCo has just reset the state: report before the magnets see it
            self._apply_sep_forces()
            mujoco.mj_step2(m, d)
            self._check(t0)

    def run_until(self, t_end_s: float) -> None:
        steps = int(round((t_end_s - self.time) / self.model.opt.timestep))
        if steps > 0:
            self.step(steps)

    def _check(self, t0: float) -> None:
        d = self.data
        counts = np.array([d.warning[w].number for w in _FATAL_WARNINGS])
        if np.any(counts > self._warn_seen):
            k = int(np.argmax(counts > self._warn_seen))
            dof = int(d.warning[_FATAL_WARNINGS[k]].lastinfo)
            module = self._module_of_dof(dof)
            self._warn_seen = counts
            raise PhysicsInstability(
                f"simulation unstable at t = {t0:.4f} s: MuJoCo {_FATAL_WARNINGS[k].name} "
                f"(dof {dof}, module {module}); MuJoCo reset the state", t0, module)
        qvel = d.qvel
        bad = ~np.isfinite(qvel) | (np.abs(qvel) > self._vel_limit)
        if bad.any() or not np.all(np.isfinite(d.qpos)):
            dof = int(np.argmax(bad)) if bad.any() else int(np.argmax(~np.isfinite(d.qpos[: self.model.nv])))
            module = self._module_of_dof(dof)
            raise PhysicsInstability(
                f"simulation unstable at t = {d.time:.4f} s: module {module} dof {dof} velocity "
                f"{qvel[dof]:.3g} beyond {self._vel_limit[dof]:g} (m/s or rad/s) or not finite",
                float(d.time), module)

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

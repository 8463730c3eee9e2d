"""Batched Monte Carlo: K trials of one compiled model stepped on a thread pool (``mujoco.batch``).

With the SEP plugin in the model (``donuts_mj.native``) a trial needs Python only to turn its
pulse schedule into the level actuators' controls and to look at it now and then; the stepping
runs in MuJoCo's threads with the GIL released. :func:`run_trials` runs K trials that share one
compiled model and differ in their start (qpos, qvel, or a whole integration state), their SEP
levels and pulse schedule (one ``donuts_mj.sep.SEPBank`` each), their SEP strengths (pull
factors, plugin state) and their external loads (``xfrc_applied``, set per sample by a
controller that sees the trial's state: the compressive load of ``donuts_mj.primitives.trial`` follows the
mover). It returns each trial's samples (time, qpos, qvel and any recorded ``MjData`` fields,
every ``sample_steps`` steps) and how it ended.

How a trial is stepped, the same in both modes of :func:`run_trials`:

* start: the trial's state is set on a reset ``MjData`` and ``mj_forward`` run (sample 0: the
  derived fields of the start, as ``Collective.make_data`` gives them);
* before each chunk of ``sample_steps`` steps the controller (if any) sees the last sample and
  may set the trial's ``xfrc_applied`` for the chunk or stop the trial;
* step k of the chunk: the bank advanced to the step's start time and its levels written into the
  level actuators' ctrl (``donuts_mj.native.level_controls``), then one ``mj_step`` -- what
  ``Simulation.step`` does with the native backend, so a batched trial equals the unbatched one;
* after each step the guard of ``donuts_mj.sim.Simulation`` (every |qvel| within the profile's
  limits, qpos finite, no MuJoCo warning): a trial that fails it stops with ``error`` set and
  keeps the samples before the failure. A trial that raises any MuJoCo warning stops (as in
  ``mujoco.rollout``); Simulation goes on after a non-fatal warning, so there the two differ.

``mode="batch"`` runs on ``mujoco.batch.Batch`` (nthread threads); ``mode="loop"`` steps each
trial on its own ``MjData`` in a Python loop, the reference: both give bit-identical results
(``tests/test_native.py``).

Example (the trials of a primitive that differ only in seeds, SEP strengths and loads)::

    col = build_collective(layout, profile)               # native backend: the SEP plugin
    trials = [BatchTrial(bank=make_bank(seed), pull_factor=f) for seed, f in ...]
    # or, trials sharing one schedule: BatchTrial(levels=schedule_levels(bank, nstep, dt), ...)
    res = run_trials(col.model, trials, nstep=2000, sample_steps=10, record=("site_xpos",),
                     limits=VelocityLimits.of(col.model, profile), nthread=2)
    res.fields["site_xpos"][k, -1]                        # trial k's SEP sites at its last sample
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from donuts_core.errors import DonutsError
from donuts_mj.native import SEPControls, level_controls

if TYPE_CHECKING:
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.model.params import Profile

_FATAL = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS)
_SPEC = mujoco.mjtState
_CONTROL_SPEC = _SPEC.mjSTATE_CTRL.value | _SPEC.mjSTATE_XFRC_APPLIED.value
_INTEGRATION = _SPEC.mjSTATE_INTEGRATION.value


@dataclass
class BatchTrial:
    """One trial of a batch.

    Attributes:
        bank: its SEP levels and pulse schedule (``donuts_mj.sep.SEPBank``; advanced in place).
        levels: instead of a bank, the levels of every step, (nstep, N * 12) or (nstep, N, 12)
            (:func:`schedule_levels` of a bank): trials that share a schedule share one array,
            and no Python runs per step for them.
        qpos, qvel: start (nq,), (nv,); default the model's qpos0 and rest.
        state: a whole ``mjSTATE_INTEGRATION`` vector instead (e.g. :func:`integration_state` of
            an ``MjData``); qpos/qvel/pull_factor/xfrc_applied, if given, are written over it.
        pull_factor: SEP pull / the configured pull_at_contact_N, scalar or (N, 12).
        xfrc_applied: (nbody, 6) external wrench at the start, N and N m (the controller may
            change it before every chunk).
        nstep: steps of this trial (default: the ``nstep`` of :func:`run_trials`).
    """

    bank: SEPBank | None = None
    levels: np.ndarray | None = None
    qpos: np.ndarray | None = None
    qvel: np.ndarray | None = None
    state: np.ndarray | None = None
    pull_factor: float | np.ndarray | None = None
    xfrc_applied: np.ndarray | None = None
    nstep: int | None = None


@dataclass(frozen=True)
class VelocityLimits:
    """The guard's limits: (nv,) |qvel| bound per dof (m/s for slides, rad/s otherwise)."""

    qvel_max: np.ndarray

    @staticmethod
    def of(model: mujoco.MjModel, profile: Profile) -> VelocityLimits:
        """The limits ``Simulation`` uses for ``profile`` (numerics.max_speed/max_spin)."""
        n = profile.numerics
        slide = model.jnt_type[model.dof_jntid] == mujoco.mjtJoint.mjJNT_SLIDE
        return VelocityLimits(np.where(slide, n.max_speed_m_per_s, n.max_spin_rad_per_s).astype(float))


@dataclass(frozen=True)
class Sample:
    """What a controller sees of one trial: its latest sample (read-only views)."""

    trial: int
    index: int  # sample number (0: the start)
    time_s: float
    qpos: np.ndarray
    qvel: np.ndarray
    fields: dict[str, np.ndarray]


#: controller(sample) -> (xfrc_applied (nbody, 6) for the next chunk or None to keep it, stop?)
Controller = Callable[[Sample], "tuple[np.ndarray | None, bool]"]


@dataclass
class BatchResult:
    """Samples of K trials (S = the most samples of any trial; a shorter trial's rows after its
    last sample are NaN).

    Attributes:
        time_s: (K, S) s; qpos (K, S, nq); qvel (K, S, nv); fields: name -> (K, S, ...).
        nsample: (K,) samples each trial has (its first ``nsample[k]`` rows).
        steps: (K,) steps each trial took.
        error: K strings, "" for a trial that ended normally (nstep reached or stopped by its
            controller), else why the guard stopped it; error_time_s (K,) the start of the failing
            step (NaN if none).
        stopped: (K,) True where the controller stopped the trial.
        warning: (K, mjNWARNING) MuJoCo warning counters at the end.
    """

    time_s: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    fields: dict[str, np.ndarray]
    nsample: np.ndarray
    steps: np.ndarray
    error: list[str]
    error_time_s: np.ndarray
    stopped: np.ndarray
    warning: np.ndarray = field(repr=False)

    def last(self, name: str) -> np.ndarray:
        """(K, ...) each trial's last sample of qpos, qvel, time_s or a recorded field."""
        arr = getattr(self, name) if name in ("time_s", "qpos", "qvel") else self.fields[name]
        idx = np.maximum(self.nsample - 1, 0)
        return arr[np.arange(len(idx)), idx]


def integration_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The ``mjSTATE_INTEGRATION`` vector of ``data`` (time, qpos, qvel, act, warmstart, ctrl,
    applied forces, plugin state, ...): a :attr:`BatchTrial.state`."""
    out = np.empty(mujoco.mj_stateSize(model, _INTEGRATION))
    mujoco.mj_getState(model, data, out, _INTEGRATION)
    return out


def _start_data(model: mujoco.MjModel, ctl: SEPControls, trial: BatchTrial) -> mujoco.MjData:
    """A fresh MjData holding the trial's start state, forward-computed (sample 0)."""
    d = mujoco.MjData(model)
    if trial.state is not None:
        st = np.asarray(trial.state, dtype=float).reshape(-1)
        if len(st) != mujoco.mj_stateSize(model, _INTEGRATION):
            raise DonutsError("BatchTrial.state must be an mjSTATE_INTEGRATION vector of the model")
        mujoco.mj_setState(model, d, st, _INTEGRATION)
    if trial.qpos is not None:
        d.qpos[:] = np.asarray(trial.qpos, dtype=float).reshape(model.nq)
    if trial.qvel is not None:
        d.qvel[:] = np.asarray(trial.qvel, dtype=float).reshape(model.nv)
    if trial.pull_factor is not None:
        ctl.set_pull_factors(d, trial.pull_factor)
    if trial.xfrc_applied is not None:
        d.xfrc_applied[:] = np.asarray(trial.xfrc_applied, dtype=float).reshape(model.nbody, 6)
    bank = trial.bank
    if (bank is None) == (trial.levels is None):
        raise DonutsError("a BatchTrial needs a bank or per-step levels, not both")
    if bank is not None:
        if bank.n_modules != ctl.n_modules:
            raise DonutsError(f"a trial's SEP bank has {bank.n_modules} modules, the model {ctl.n_modules}")
        bank.advance(d.time)
        ctl.set_levels(d, bank.levels)
    else:
        lv = trial.levels
        assert lv is not None  # checked above: a bank or levels, one of them
        if lv.ndim not in (2, 3) or lv.reshape(len(lv), -1).shape[1] != ctl.act.size or not len(lv):
            raise DonutsError(f"BatchTrial.levels must be (nstep, {ctl.act.size}) or (nstep, {ctl.n_modules}, 12)")
        ctl.set_levels(d, lv[0])
    mujoco.mj_forward(model, d)
    return d


def schedule_levels(bank: SEPBank, nstep: int, dt_s: float, t0_s: float = 0.0) -> np.ndarray:
    """(nstep, N * 12) levels of every step of ``bank``'s schedule from time ``t0_s`` (a copy of
    the bank is advanced; ``bank`` is left as it is): what a bank-driven trial's controls are."""
    import copy

    n = bank.n_modules * 12
    act = np.arange(n)
    rows, _ = level_controls(copy.deepcopy(bank), t0_s, dt_s, int(nstep), act, np.zeros(n))
    return rows


class _Recorder:
    """Per-trial sample storage (lists, stacked at the end)."""

    def __init__(self, k: int, record: Sequence[str]) -> None:
        self.time: list[list[float]] = [[] for _ in range(k)]
        self.qpos: list[list[np.ndarray]] = [[] for _ in range(k)]
        self.qvel: list[list[np.ndarray]] = [[] for _ in range(k)]
        self.fields: dict[str, list[list[np.ndarray]]] = {name: [[] for _ in range(k)] for name in record}

    def add(self, i: int, t: float, qpos: np.ndarray, qvel: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        self.time[i].append(float(t))
        self.qpos[i].append(np.array(qpos))
        self.qvel[i].append(np.array(qvel))
        for name, v in fields.items():
            self.fields[name][i].append(np.array(v))

    def sample(self, i: int) -> Sample:
        return Sample(
            i,
            len(self.time[i]) - 1,
            self.time[i][-1],
            self.qpos[i][-1],
            self.qvel[i][-1],
            {n: v[i][-1] for n, v in self.fields.items()},
        )

    def result(self, steps, error, error_t, stopped, warning) -> BatchResult:
        k = len(self.time)
        ns = np.array([len(t) for t in self.time], dtype=int)
        s = int(ns.max()) if k else 0

        def stack(rows: list[list[np.ndarray]], template: np.ndarray) -> np.ndarray:
            out = np.full((k, s, *template.shape), np.nan)
            for i, r in enumerate(rows):
                if r:
                    out[i, : len(r)] = np.stack(r)
            return out

        time_s = np.full((k, s), np.nan)
        for i, t in enumerate(self.time):
            time_s[i, : len(t)] = t
        return BatchResult(
            time_s,
            stack(self.qpos, self.qpos[0][0]),
            stack(self.qvel, self.qvel[0][0]),
            {n: stack(v, v[0][0]) for n, v in self.fields.items()},
            ns,
            np.asarray(steps, dtype=int),
            list(error),
            np.asarray(error_t, dtype=float),
            np.asarray(stopped, dtype=bool),
            np.asarray(warning),
        )


def _bad_steps(qvel: np.ndarray, qpos: np.ndarray, limits: VelocityLimits | None) -> np.ndarray:
    """(..., steps) True where a step's state fails the guard; qvel (..., steps, nv), qpos (..., nq)."""
    bad = ~np.isfinite(qpos).all(axis=-1)
    if limits is not None:
        bad |= ~(np.abs(qvel) <= limits.qvel_max).all(axis=-1)  # NaN fails <=
    else:
        bad |= ~np.isfinite(qvel).all(axis=-1)
    return bad


def _guard(qvel: np.ndarray, qpos: np.ndarray, limits: VelocityLimits | None) -> int:
    """Index of the first substep (rows of qvel, qpos) that fails the guard, or -1."""
    hit = np.flatnonzero(_bad_steps(qvel, qpos, limits))
    return int(hit[0]) if len(hit) else -1


def _warning_text(before: np.ndarray, after: np.ndarray) -> str:
    rose = np.flatnonzero(after > before)
    names = [mujoco.mjtWarning(int(w)).name for w in rose]
    fatal = any(int(w) in {int(f) for f in _FATAL} for w in rose)
    kind = "unstable: MuJoCo reset the state" if fatal else "stopped"
    return f"MuJoCo warning {', '.join(names)} ({kind})"


def run_trials(
    model: mujoco.MjModel | Sequence[mujoco.MjModel],
    trials: Sequence[BatchTrial],
    nstep: int,
    *,
    sample_steps: int = 10,
    record: Sequence[str] = (),
    controller: Controller | None = None,
    limits: VelocityLimits | None = None,
    nthread: int | None = None,
    mode: str = "batch",
) -> BatchResult:
    """Run K trials of one compiled model with the SEP plugin; see the module docstring.

    Args:
        model: compiled model carrying the SEP plugin (``build_collective`` with the native
            backend, or ``donuts_mj.native.add_sep_plugin``), or one such model per trial, all of
            the same sizes (compiled from one spec with other parameters: friction, stiffness,
            masses; ``mujoco.batch.Batch.set_models``).
        trials: the K trials.
        nstep: steps per trial (a trial's own ``nstep`` overrides it).
        sample_steps: steps per chunk; a sample is taken at the start and after every chunk.
        record: ``MjData`` fields sampled with qpos and qvel (e.g. "site_xpos"); like
            ``Simulation.data`` after ``step``, derived fields describe the state before the
            chunk's last step.
        controller: called with each active trial's latest sample before every chunk.
        limits: the guard's velocity limits (None: only finiteness and MuJoCo's warnings).
        nthread: threads for mode "batch" (default: min(K, CPU count)).
        mode: "batch" (``mujoco.batch``) or "loop" (one ``MjData`` per trial; the reference).
    Returns:
        :class:`BatchResult`.
    """
    if mode not in ("batch", "loop"):
        raise DonutsError(f"run_trials: mode must be 'batch' or 'loop', got {mode!r}")
    if int(sample_steps) != sample_steps or sample_steps < 1:
        raise DonutsError(f"run_trials: sample_steps must be an integer >= 1, got {sample_steps!r}")
    k = len(trials)
    if k == 0:
        raise DonutsError("run_trials: no trials")
    models = [model] * k if isinstance(model, mujoco.MjModel) else list(model)
    if len(models) != k:
        raise DonutsError(f"run_trials: {len(models)} models for {k} trials")
    ctl = SEPControls.of(models[0])
    size = _sizes(models[0])
    if any(_sizes(m) != size for m in models[1:]):
        raise DonutsError("run_trials: the trials' models must have the same sizes (one spec, other parameters)")
    probe = mujoco.MjData(models[0])
    for name in record:
        if not isinstance(getattr(probe, name, None), np.ndarray):
            raise DonutsError(f"run_trials: {name!r} is not an MjData array field")
    budget = np.array([int(nstep if t.nstep is None else t.nstep) for t in trials], dtype=int)
    if np.any(budget < 0):
        raise DonutsError("run_trials: nstep must be >= 0")
    starts = [_start_data(m, ctl, t) for m, t in zip(models, trials, strict=True)]
    if mode == "loop":
        return _run_loop(models, ctl, trials, starts, budget, int(sample_steps), tuple(record), controller, limits)
    return _run_batch(
        models,
        ctl,
        trials,
        starts,
        budget,
        int(sample_steps),
        tuple(record),
        controller,
        limits,
        nthread,
        shared=isinstance(model, mujoco.MjModel),
    )


def _sizes(m: mujoco.MjModel) -> tuple[int, ...]:
    return (m.nq, m.nv, m.nu, m.na, m.nbody, m.nsite, m.njnt, m.ngeom, m.nplugin, mujoco.mj_stateSize(m, _INTEGRATION))


def _control_rows(
    model: mujoco.MjModel,
    ctl: SEPControls,
    trial: BatchTrial,
    done: int,
    t0: float,
    n: int,
    ctrl0: np.ndarray,
    xfrc: np.ndarray,
) -> np.ndarray:
    """(n, nu + 6 nbody) controls of one chunk (steps done .. done + n of the trial): the level
    ctrl of every step, then xfrc_applied."""
    if trial.bank is not None:
        ctrl, _ = level_controls(trial.bank, t0, model.opt.timestep, n, ctl.act, ctrl0)
    else:
        assert trial.levels is not None  # a trial without a bank has levels (_start_data)
        lv = trial.levels.reshape(len(trial.levels), -1)
        if done + n > len(lv):
            raise DonutsError(f"BatchTrial.levels has {len(lv)} steps, the trial runs {done + n}")
        ctrl = np.empty((n, len(ctrl0)))
        ctrl[:] = ctrl0
        ctrl[:, ctl.act.reshape(-1)] = lv[done : done + n]
    return np.concatenate([ctrl, np.broadcast_to(xfrc.reshape(1, -1), (n, xfrc.size))], axis=1)


def _run_loop(models, ctl, trials, starts, budget, chunk, record, controller, limits) -> BatchResult:
    k = len(trials)
    rec = _Recorder(k, record)
    steps = np.zeros(k, dtype=int)
    error, error_t = [""] * k, np.full(k, np.nan)
    stopped = np.zeros(k, dtype=bool)
    warning = np.zeros((k, len(starts[0].warning)), dtype=int)
    for i, (trial, d) in enumerate(zip(trials, starts, strict=True)):
        model = models[i]
        rec.add(i, d.time, d.qpos, d.qvel, {n: getattr(d, n) for n in record})
        seen = np.array([w.number for w in d.warning])
        while steps[i] < budget[i]:
            if controller is not None:
                xf, stop = controller(rec.sample(i))
                if xf is not None:
                    d.xfrc_applied[:] = np.asarray(xf, dtype=float).reshape(model.nbody, 6)
                if stop:
                    stopped[i] = True
                    break
            n = int(min(chunk, budget[i] - steps[i]))
            controls = _control_rows(model, ctl, trial, int(steps[i]), d.time, n, d.ctrl.copy(), d.xfrc_applied)
            qv, qp = np.empty((n, model.nv)), np.empty((n, model.nq))
            failed = -1
            for j in range(n):
                t0 = d.time
                d.ctrl[:] = controls[j, : model.nu]
                d.xfrc_applied[:] = controls[j, model.nu :].reshape(model.nbody, 6)
                mujoco.mj_step(model, d)
                qv[j], qp[j] = d.qvel, d.qpos
                now = np.array([w.number for w in d.warning])
                if (now > seen).any():
                    error[i] = _warning_text(seen, now)
                    error_t[i] = t0
                    failed = j
                    break
                if _guard(qv[j : j + 1], qp[j : j + 1], limits) == 0:
                    error[i] = _guard_text(qv[j], limits, t0)
                    error_t[i] = t0
                    failed = j
                    break
            steps[i] += n if failed < 0 else failed + 1
            if failed >= 0:
                break
            rec.add(i, d.time, d.qpos, d.qvel, {nm: getattr(d, nm) for nm in record})
        warning[i] = [w.number for w in d.warning]
    return rec.result(steps, error, error_t, stopped, warning)


def _guard_text(qvel: np.ndarray, limits: VelocityLimits | None, t0: float) -> str:
    lim = limits.qvel_max if limits is not None else np.full(len(qvel), np.inf)
    bad = ~(np.abs(qvel) <= lim)
    dof = int(np.argmax(bad)) if bad.any() else 0
    return (
        f"unstable at t = {t0:.4f} s: dof {dof} velocity {qvel[dof]:.3g} beyond {lim[dof]:g} "
        "(m/s or rad/s) or not finite"
    )


def _run_batch(
    models, ctl, trials, starts, budget, chunk, record, controller, limits, nthread, shared: bool
) -> BatchResult:
    from mujoco import batch as mjbatch

    k = len(trials)
    model = models[0]
    nthread = min(k, os.cpu_count() or 1) if nthread is None else int(nthread)
    b = mjbatch.Batch(model, nsim=k, nthread=max(1, nthread))
    if not shared:
        b.set_models(models)  # simulation i runs on models[i]
    rows = b.state
    for i, d in enumerate(starts):
        mujoco.mj_getState(model, d, rows[i], _INTEGRATION)
        b.warning[i] = [(w.lastinfo, w.number) for w in d.warning]
    ctrl_rows, xfrc_rows, time_rows = b.bind("ctrl"), b.bind("xfrc_applied"), b.bind("time")
    rec = _Recorder(k, record)
    for i, d in enumerate(starts):  # sample 0: the forward-computed start
        rec.add(i, d.time, d.qpos, d.qvel, {n: getattr(d, n) for n in record})
    steps = np.zeros(k, dtype=int)
    error, error_t = [""] * k, np.full(k, np.nan)
    stopped = np.zeros(k, dtype=bool)
    active = budget > 0
    record_items = ("qpos", "qvel", _SPEC.mjSTATE_TIME.value, *record)
    ncontrol = mujoco.mj_stateSize(model, _CONTROL_SPEC)
    while active.any():
        if controller is not None:
            for i in map(int, np.flatnonzero(active)):
                xf, stop = controller(rec.sample(i))
                if xf is not None:
                    xfrc_rows[i] = np.asarray(xf, dtype=float).reshape(model.nbody, 6)
                if stop:
                    stopped[i] = True
                    active[i] = False
            if not active.any():
                break
        act_ids = np.flatnonzero(active)
        lengths = np.minimum(chunk, budget[act_ids] - steps[act_ids])
        for n in np.unique(lengths):  # one call per chunk length (a trial near its end runs less)
            n = int(n)
            ids = act_ids[lengths == n].astype(np.int32)
            control = np.empty((len(ids), n, ncontrol))
            for r, i in enumerate(ids):
                control[r] = _control_rows(
                    models[i],
                    ctl,
                    trials[i],
                    int(steps[i]),
                    float(time_rows[i]),
                    n,
                    np.array(ctrl_rows[i]),
                    np.array(xfrc_rows[i]),
                )
            t_start = np.array(time_rows[ids])
            before = b.warning[ids, :, 1].copy()
            out = b.rollout(n, control=control, control_spec=_CONTROL_SPEC, record=record_items, ids=ids)
            after = b.warning[ids, :, 1]
            times = out[_SPEC.mjSTATE_TIME.value][:, :, 0]
            bad = _bad_steps(out["qvel"], out["qpos"], limits)  # (n trials, n steps) fails the guard
            for r, i in enumerate(ids):
                i = int(i)
                # start time of every step of the chunk
                t0s = np.concatenate([[t_start[r]], times[r, :-1]])
                failed = -1
                if (after[r] > before[r]).any():
                    # the rollout stops a trial after the step that raised a warning; the records
                    # after it repeat its state (time stands still)
                    still = np.flatnonzero(times[r, 1:] == times[r, :-1])
                    failed = int(still[0]) if len(still) else n - 1
                    error[i] = _warning_text(before[r], after[r])
                g = int(np.argmax(bad[r])) if bad[r].any() else -1
                if g >= 0 and (failed < 0 or g < failed):
                    failed = g
                    error[i] = _guard_text(out["qvel"][r, g], limits, t0s[g])
                if failed >= 0:
                    error_t[i] = t0s[failed]
                    steps[i] += failed + 1
                    active[i] = False
                    continue
                steps[i] += n
                rec.add(
                    i,
                    times[r, n - 1],
                    out["qpos"][r, n - 1],
                    out["qvel"][r, n - 1],
                    {nm: out[nm][r, n - 1] for nm in record},
                )
                if steps[i] >= budget[i]:
                    active[i] = False
    warning = np.array(b.warning[:, :, 1], dtype=int)
    return rec.result(steps, error, error_t, stopped, warning)

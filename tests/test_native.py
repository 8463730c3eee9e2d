"""The native SEP plugin (donuts_mj.native) against the numba/numpy path, and batched trials.

The plugin repeats donuts_mj.magnets.law's reference law inside mj_step; here it is compared with the
Python path of donuts_mj.sim.Simulation on the same compiled model (the plugin sees every level
at 0 on the python backend and adds nothing) on the generalized force, and on short trajectories.
Batched trials (donuts_mj.native.batch) must equal the same trials stepped one by one, bit for bit.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_mj import native
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import NORTH, OFF, SOUTH
from donuts_mj.model.collective import Layout, build_collective, collective_spec, module_handles
from donuts_mj.model.params import load_profile
from donuts_mj.native.batch import BatchTrial, VelocityLimits, integration_state, run_trials, schedule_levels
from donuts_mj.sim import Simulation

TRIANGLE = [[0.0, 0.0], [2.0, 0.0], [1.0, 1.7320508]]
REL_TOL = 1e-12


def test_plugin_is_built_and_loads():
    """The package install builds the plugin library and it registers with MuJoCo."""
    status = native.load()
    assert status.ok, status.reason
    assert native.resolve_backend("auto") == "native"
    assert native.library_path() is not None and str(native.library_path()) == status.path


def _native_collective(centres, thetas=None, profile=None, **kw):
    prof = profile or load_profile("nominal")
    col = build_collective(Layout.of(centres, thetas), prof, sep_backend="native", **kw)
    return col, prof


def _python_qfrc(model, data, sim_data_prep, profile, levels, owner=None):
    """Generalized force of the Python path's wrench at the state in ``data`` (copied)."""
    d = copy.copy(data)
    sim_data_prep(d)
    sim = Simulation(
        model, d, profile, SEPBank(len(levels), profile.sep_params(), levels), owner=owner, sep_backend="python"
    )
    sim.step(1)  # mj_step1 at the start state, the wrench into xfrc_applied, mj_step2
    q = np.zeros(model.nv)
    for b in range(model.nbody):  # J^T xfrc at the start state's kinematics (step2 keeps them)
        if d.xfrc_applied[b].any():
            mujoco.mj_applyFT(
                model, d, d.xfrc_applied[b, :3].copy(), d.xfrc_applied[b, 3:].copy(), d.xipos[b].copy(), b, q
            )
    return q


def _native_qfrc(model, data, levels):
    """The plugin's share of qfrc_passive at the state in ``data`` (levels on minus all off)."""
    ctl = native.SEPControls.of(model)
    d = copy.copy(data)
    ctl.set_levels(d, levels)
    mujoco.mj_forward(model, d)
    on = d.qfrc_passive.copy()
    ctl.set_levels(d, np.zeros_like(levels))
    mujoco.mj_forward(model, d)
    return on - d.qfrc_passive


def _perturbed(model, data, seed, scale=2e-4):
    """A general configuration: every in-plane coordinate moved a little from the built one (the
    loaded feet's vertical slides stay seated: a foot lifted off the table has nothing under it)."""
    rng = np.random.default_rng(seed)
    d = copy.copy(data)
    feet = [model.jnt_qposadr[j] for j in range(model.njnt) if "foot_z_" in model.joint(j).name]
    step = rng.normal(0.0, scale, model.nq)
    step[feet] = 0.0
    d.qpos[:] = d.qpos + step
    mujoco.mj_forward(model, d)
    return d


CASES = {
    "triangle": {"centres": TRIANGLE, "thetas": [0.0, 0.3, -0.2], "levels": [-1.0, 0.0, 1.0, 0.4]},
    "pressed pair (clamp)": {
        "centres": [[0.0, 0.0], [1.995, 0.02]],
        "thetas": [0.0, math.pi],
        "levels": [-1.0, 1.0, 0.7],
    },
    "soft caps": {
        "centres": TRIANGLE,
        "thetas": [0.1, 0.0, 0.5],
        "levels": [-1.0, 0.0, 1.0, -0.3],
        "overrides": {"sep.cap_soft_fraction": 0.3, "sep.ferrous_fraction": 0.8},
    },
    "five apart": {
        "centres": [[0, 0], [2.1, 0], [1.0, 1.8], [-1.1, 1.9], [3.3, 1.7]],
        "thetas": [0, 1, 2, 3, 4],
        "levels": [-1.0, 0.0, 0.0, 1.0, 0.25],
    },
}


@pytest.mark.parametrize("name", list(CASES))
def test_generalized_force_equals_python_path(name):
    case = CASES[name]
    prof = load_profile("nominal").with_overrides(case.get("overrides", {}))
    col, prof = _native_collective(case["centres"], case["thetas"], prof)
    m = col.model
    n = len(case["centres"])
    for seed in range(3):
        levels = np.random.default_rng(seed).choice(case["levels"], (n, 12))
        d = _perturbed(m, col.make_data(), seed)
        q_nat = _native_qfrc(m, d, levels)
        q_py = _python_qfrc(m, d, lambda _: None, prof, levels)
        scale = np.abs(q_py).max()
        assert scale > 1e-3  # the magnets act
        assert np.abs(q_nat - q_py).max() <= REL_TOL * scale


def test_non_planar_model_gets_the_x_y_torques():
    """A tilted yaw axis makes the model non-planar: both paths add the x/y torques of the forces."""
    prof = load_profile("nominal")
    spec = collective_spec(Layout.of(TRIANGLE), prof)
    native.add_sep_plugin(spec, prof.sep_params())
    spec.joint("m01_root_yaw").axis = [0.0, 0.2, 1.0]
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    levels = np.random.default_rng(3).choice([-1.0, 0.0, 1.0], (3, 12))
    d = _perturbed(m, d, 3)
    q_nat, q_py = _native_qfrc(m, d, levels), _python_qfrc(m, d, lambda _: None, prof, levels)
    assert np.abs(q_nat - q_py).max() <= REL_TOL * np.abs(q_py).max()
    # the tilted module's x/y torques reach its yaw dof: dropping them would change it
    yaw = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "m01_root_yaw")]
    assert abs(q_py[yaw]) > 1e-6


def test_pull_factor_scales_like_a_stronger_profile():
    col, prof = _native_collective(TRIANGLE, [0.0, 0.3, -0.2])
    m = col.model
    ctl = native.SEPControls.of(m)
    levels = np.random.default_rng(1).choice([-1.0, 0.0, 1.0, 0.5], (3, 12))
    d = _perturbed(m, col.make_data(), 1)
    ctl.set_pull_factors(d, 1.3)
    strong = prof.with_overrides({"sep.pull_at_contact_N": 1.3 * prof.sep_params().pull_at_contact_N})
    q_py = _python_qfrc(m, d, lambda _: None, strong, levels)
    assert np.abs(_native_qfrc(m, d, levels) - q_py).max() <= REL_TOL * np.abs(q_py).max()
    # plugin state: a reset gives every SEP its configured pull again
    assert np.all(ctl.pull_factors(d) == 1.3)
    mujoco.mj_resetData(m, d)
    assert np.all(ctl.pull_factors(d) == 1.0)
    with pytest.raises(DonutsError):
        ctl.set_pull_factors(d, -1.0)


def test_groups_and_jointless_modules():
    """Interaction groups (Simulation's owner) and a module fixed to the world (no dofs)."""
    prof = load_profile("nominal")
    spec = collective_spec(Layout.of(TRIANGLE, [0.0, 0.0, 0.4]), prof, frozen=[2])  # module 2 jointless
    groups = np.repeat([0, 0, 2], 12)  # modules 0 and 1 in one group: they do not interact
    native.add_sep_plugin(spec, prof.sep_params(), groups=groups)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    levels = np.random.default_rng(2).choice([-1.0, 0.0, 1.0], (3, 12))
    d = _perturbed(m, d, 2)
    q_nat = _native_qfrc(m, d, levels)
    q_py = _python_qfrc(m, d, lambda _: None, prof, levels, owner=groups)
    assert np.abs(q_nat - q_py).max() <= REL_TOL * np.abs(q_py).max()
    assert np.abs(q_py).max() > 1e-3  # module 2 (fixed, no dofs) still pulls the others
    with pytest.raises(DonutsError, match="owner groups"):  # native backend: owner must match the plugin
        Simulation(m, d, prof, SEPBank(3, prof.sep_params(), levels), module_handles(m, prof.geometry.radius_m))
    with pytest.raises(DonutsError, match="same group"):
        native.add_sep_plugin(collective_spec(Layout.of(TRIANGLE), prof), prof.sep_params(), groups=np.arange(36))


def _trajectories(col, prof, backend, steps, chunk, levels, constraints=True):
    m = col.model
    if not constraints:
        m = copy.copy(m)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    bank = SEPBank(len(levels), prof.sep_params(), levels, ramp=True)
    bank.schedule(0.002, 1, [5, 6], NORTH, count=2)
    sim = Simulation(m, d, prof, bank, col.handles, sep_backend=backend)
    out = []
    for _ in range(steps // chunk):
        sim.step(chunk)
        out.append(np.concatenate([d.qpos - m.qpos0, d.qvel]))
    return np.array(out)


@pytest.mark.parametrize("law", ["dipole", "table"])
def test_short_trajectories_equal_python_path(law):
    """Stepped from one state with a ramped pulse, for both SEP force laws: the two paths agree to 1e-12.

    Without constraints (modules 7 mm apart, contacts, ring closure and stops off: the magnets,
    springs and integrator alone), 40 steps; with the bonded cluster's contacts, 2 steps: MuJoCo's Newton
    solver turns last-bit force differences (1e-17 relative) into ~2e-14 per step, and into a few
    1e-12 at the third step (where its iterations differ), bounded after that (checked at 1e-9
    over 200 steps).
    """
    prof = load_profile("nominal").with_overrides({"sep.law": law})
    levels = np.random.default_rng(5).choice([-1.0, 0.0, 1.0, 0.4], (3, 12))
    # without constraints nothing holds up a loaded foot (its preload would throw it down at
    # 1e5 m/s^2): the shared table, whose module just falls at g, keeps the check to the magnets
    free = prof.with_overrides({"numerics.table_contact": "shared"})
    apart, _ = _native_collective([[0.0, 0.0], [2.3, 0.0], [1.1, 2.0]], [0.0, 0.3, -0.2], free)
    a = _trajectories(apart, free, "native", 40, 1, levels, constraints=False)
    b = _trajectories(apart, free, "python", 40, 1, levels, constraints=False)
    assert np.abs(b).max() > 1e-6
    assert np.abs(a - b).max() <= REL_TOL * np.abs(b).max()
    bonded, _ = _native_collective(TRIANGLE, [0.0, 0.3, -0.2], prof)
    a = _trajectories(bonded, prof, "native", 2, 1, levels)
    b = _trajectories(bonded, prof, "python", 2, 1, levels)
    assert np.abs(a - b).max() <= REL_TOL * np.abs(b).max()
    a = _trajectories(bonded, prof, "native", 200, 20, levels)
    b = _trajectories(bonded, prof, "python", 200, 20, levels)
    assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max()


def test_native_simulation_steps_like_the_python_one():
    """Same public behaviour: backend name, last_sep_force_N, levels in ctrl, pulses on time."""
    col, prof = _native_collective([[0, 0], [2.0, 0]])
    levels = np.zeros((2, 12))
    levels[0, 0], levels[1, 6] = 1.0, -1.0
    bank = SEPBank(2, prof.sep_params(), levels)
    sim = Simulation(col.model, col.make_data(), prof, bank, col.handles)
    assert sim.backend == "native"
    assert not sim.last_sep_force_N.any()
    sim.step(20)
    f = sim.last_sep_force_N
    assert f[0, 0] > 0.5 and f[18, 0] < -0.5  # the facing N/S pair attracts
    bank.schedule(sim.time, 0, 0, OFF)
    bank.schedule(sim.time, 1, 6, OFF)
    sim.step(100)
    ctl = native.SEPControls.of(col.model)
    assert ctl.levels(sim.data)[0, 0] == 0.0 and not sim.last_sep_force_N.any()
    # the bank sees the same clock on both backends (advanced to every step's start)
    banks = [SEPBank(2, prof.sep_params(), levels, ramp=True) for _ in range(2)]
    for b, backend in zip(banks, ("native", "python"), strict=False):
        b.schedule(0.01, 1, 6, NORTH, count=1)
        Simulation(col.model, col.make_data(), prof, b, col.handles, sep_backend=backend).step(157)
    assert banks[0].time_s == banks[1].time_s and np.array_equal(banks[0].levels, banks[1].levels)
    py = Simulation(col.model, col.make_data(), prof, None, col.handles, sep_backend="python")
    assert py.backend == "python"
    with pytest.raises(DonutsError):
        Simulation(
            build_collective(Layout.of([[0, 0]]), prof, sep_backend="python").model,
            mujoco.MjData(col.model),
            prof,
            None,
            sep_backend="native",
        )


def test_backend_choice_and_fallback(monkeypatch, capsys):
    prof = load_profile("nominal")
    monkeypatch.setenv(native.BACKEND_ENV, "python")
    assert build_collective(Layout.of([[0, 0]]), prof).model.nplugin == 0
    monkeypatch.setenv(native.BACKEND_ENV, "native")
    assert build_collective(Layout.of([[0, 0]]), prof).model.nplugin == 1
    monkeypatch.setenv(native.BACKEND_ENV, "fast")
    with pytest.raises(DonutsError, match="unknown SEP backend"):
        native.resolve_backend()
    monkeypatch.delenv(native.BACKEND_ENV)
    # a library that cannot load: auto falls back with one notice line, native refuses
    from donuts_mj import _native_loader

    monkeypatch.setattr(_native_loader, "_status", native.LoadStatus(False, None, "test: no library"))
    monkeypatch.setattr(native, "_notice_given", False)
    assert native.resolve_backend("auto") == "python"
    assert native.resolve_backend(None) == "python"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "test: no library" in err
    with pytest.raises(DonutsError, match="not available"):
        native.resolve_backend("native")


def test_bad_plugin_models_fail_with_one_message():
    prof = load_profile("nominal")
    col = SimpleNamespace(spec=collective_spec(Layout.of([[0, 0], [2.0, 0]]), prof))
    with pytest.raises(DonutsError, match="unknown SEP force law"):
        native.add_sep_plugin(col.spec, prof.sep_params(), law="fem")
    with pytest.raises(DonutsError, match="groups"):
        native.add_sep_plugin(col.spec, prof.sep_params(), groups=[0, 1])
    native.add_sep_plugin(col.spec, prof.sep_params(), n_modules=2)
    col.spec.plugins[0].config = {**col.spec.plugins[0].config, "modules": "3"}
    with pytest.raises(ValueError, match="no site named 'm02_sep_00'"):
        col.spec.compile()


def test_copies_and_mujoco_rollout_with_the_plugin():
    """mj_copyData gives the copy its own plugin data; mujoco.rollout on two threads equals a loop."""
    from mujoco import rollout

    col, _prof = _native_collective(TRIANGLE, [0.0, 0.3, -0.2])
    m = col.model
    ctl = native.SEPControls.of(m)
    d = col.make_data()
    ctl.set_levels(d, np.random.default_rng(0).choice([-1.0, 0.0, 1.0], (3, 12)))
    e = copy.copy(d)
    mujoco.mj_step(m, d, 5)
    mujoco.mj_step(m, e, 5)
    assert np.array_equal(d.qpos, e.qpos)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    x0 = np.empty(mujoco.mj_stateSize(m, full))
    mujoco.mj_getState(m, col.make_data(), x0, full)
    ctrl = np.zeros((4, 30, m.nu))
    for k in range(4):
        ctl_levels = np.random.default_rng(10 + k).choice([-1.0, 0.0, 1.0], (3, 12)).reshape(-1)
        ctrl[k, :, ctl.act.reshape(-1)] = ctl_levels[:, None]
    states, _ = rollout.rollout(m, [mujoco.MjData(m), mujoco.MjData(m)], np.tile(x0, (4, 1)), ctrl)
    for k in range(4):
        ref = mujoco.MjData(m)
        mujoco.mj_setState(m, ref, x0, full)
        for t in range(30):
            ref.ctrl[:] = ctrl[k, t]
            mujoco.mj_step(m, ref)
        got = mujoco.MjData(m)
        mujoco.mj_setState(m, got, states[k, -1], full)
        assert np.array_equal(got.qpos, ref.qpos)


# -------------------------------------------------------------------------------------------------
# Batched trials


def _bank(prof, seed):
    rng = np.random.default_rng(seed)
    lv = np.zeros((2, 12))
    lv[0, 0], lv[1, 6] = 1.0, -1.0
    bank = SEPBank(2, prof.sep_params(), lv, ramp=bool(seed % 2))
    bank.schedule(0.02 + 0.01 * rng.random(), 1, [6, 5], NORTH, count=3)
    bank.schedule(0.03, 0, 0, SOUTH, count=2)
    return bank


def _trials(col, prof, kick=None):
    m = col.model
    out = []
    for s in range(4):
        q = m.qpos0.copy()
        q[:2] += np.random.default_rng(s).normal(0.0, 1e-4, 2)
        out.append(BatchTrial(bank=_bank(prof, s), qpos=q, pull_factor=1.0 + 0.1 * s, nstep=150 + 7 * s))
    if kick is not None:
        xf = np.zeros((m.nbody, 6))
        xf[col.handles.root_body[1], 0] = 1e9  # an absurd push: the guard must stop this trial
        out[kick] = dataclasses.replace(out[kick], xfrc_applied=xf)
    return out


def _controller(col):
    body = col.handles.root_body[1]

    def control(sample):
        xf = np.zeros((col.model.nbody, 6))
        xf[body, 0] = -0.05 * math.sin(50.0 * sample.time_s)  # a load that follows the state's time
        if sample.trial == 2:
            return None, False  # keeps its start wrench (the kick)
        return xf, sample.trial == 3 and sample.time_s > 0.1

    return control


def test_batched_trials_equal_the_loop_bit_for_bit():
    col, prof = _native_collective([[0, 0], [2.0, 0]])
    kw = {
        "sample_steps": 10,
        "record": ("site_xpos",),
        "controller": _controller(col),
        "limits": VelocityLimits.of(col.model, prof),
    }
    a = run_trials(col.model, _trials(col, prof, kick=2), 150, mode="loop", **kw)
    b = run_trials(col.model, _trials(col, prof, kick=2), 150, mode="batch", nthread=2, **kw)
    assert list(a.steps[:3]) == [150, 157, 1] and 100 <= a.steps[3] <= 110 and list(a.steps) == list(b.steps)
    assert list(a.stopped) == [False, False, False, True] == list(b.stopped)
    assert a.error[2] and a.error == b.error and np.array_equal(a.error_time_s, b.error_time_s, equal_nan=True)
    assert list(a.nsample[:3]) == [16, 17, 1]  # 157 steps: 15 chunks and one of 7; the kicked: its start
    assert list(a.nsample) == list(b.nsample)
    for name in ("time_s", "qpos", "qvel"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert np.array_equal(a.fields["site_xpos"], b.fields["site_xpos"], equal_nan=True)
    assert np.array_equal(a.warning, b.warning)


def test_a_batched_trial_equals_the_unbatched_simulation():
    """run_trials steps a trial exactly as Simulation.step does with the native backend."""
    col, prof = _native_collective([[0, 0], [2.0, 0]])
    m = col.model
    trial = dataclasses.replace(_trials(col, prof)[1], nstep=None)  # ramped pulses, pull factor 1.1
    res = run_trials(m, [trial], 200, sample_steps=10, record=("site_xpos",))
    trial = _trials(col, prof)[1]
    d = mujoco.MjData(m)
    d.qpos[:] = trial.qpos
    native.SEPControls.of(m).set_pull_factors(d, trial.pull_factor)
    mujoco.mj_forward(m, d)
    sim = Simulation(m, d, prof, trial.bank, col.handles)
    qpos, sites = [d.qpos.copy()], [d.site_xpos.copy()]
    for _ in range(20):
        sim.step(10)
        qpos.append(d.qpos.copy())
        sites.append(d.site_xpos.copy())
    assert np.array_equal(np.array(qpos), res.qpos[0])
    assert np.array_equal(np.array(sites), res.fields["site_xpos"][0])
    # an integration state taken from an MjData starts the same trial
    start = integration_state(m, col.make_data())
    again = run_trials(
        m,
        [BatchTrial(bank=_trials(col, prof)[1].bank, state=start, qpos=trial.qpos, pull_factor=trial.pull_factor)],
        200,
        sample_steps=10,
    )
    assert np.array_equal(again.qpos[0], res.qpos[0])


def test_a_shared_schedule_equals_the_banks():
    """Per-step levels precomputed from a bank (schedule_levels) drive a trial exactly as the bank."""
    col, prof = _native_collective([[0, 0], [2.0, 0]])
    m = col.model
    banked = [dataclasses.replace(t, nstep=None) for t in _trials(col, prof)[:2]]
    a = run_trials(m, banked, 150, sample_steps=10)
    shared = [
        dataclasses.replace(t, bank=None, levels=schedule_levels(t.bank, 150, m.opt.timestep))
        for t in [dataclasses.replace(t, nstep=None) for t in _trials(col, prof)[:2]]
    ]
    b = run_trials(m, shared, 150, sample_steps=10)
    assert np.array_equal(a.qpos, b.qpos)
    with pytest.raises(DonutsError, match="steps"):
        run_trials(m, shared[:1], 160, sample_steps=10)
    with pytest.raises(DonutsError, match="not both"):
        run_trials(m, [dataclasses.replace(shared[0], bank=_bank(prof, 0))], 10)


def test_run_trials_refuses_bad_input():
    col, prof = _native_collective([[0, 0], [2.0, 0]])
    trial = _trials(col, prof)[0]
    with pytest.raises(DonutsError, match="mode"):
        run_trials(col.model, [trial], 10, mode="gpu")
    with pytest.raises(DonutsError, match="MjData array field"):
        run_trials(col.model, [trial], 10, record=("nonsense",))
    with pytest.raises(DonutsError, match="modules"):
        run_trials(col.model, [BatchTrial(bank=SEPBank(3, prof.sep_params()))], 10)
    with pytest.raises(DonutsError, match="no SEP plugin"):
        run_trials(build_collective(Layout.of([[0, 0]]), prof, sep_backend="python").model, [trial], 10)


def test_plugin_build_needs_no_extra_step():
    """A fresh interpreter finds, loads and uses the plugin through the package alone."""
    code = textwrap.dedent("""
        import numpy as np
        from donuts_mj.model.collective import Layout, build_collective
        from donuts_mj.model.params import load_profile
        col = build_collective(Layout.of([[0, 0], [2.0, 0]]), load_profile("nominal"))
        assert col.model.nplugin == 1
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok" and not out.stderr.strip(), out.stderr


def test_batched_trials_on_models_of_their_own():
    """A spread that changes the model (here table friction and hinge stiffness): one compiled model
    per trial, all of the same sizes, batched (mujoco.batch set_models) as the loop steps them."""
    prof = load_profile("nominal")
    models = []
    for k in range(3):
        p = prof.with_overrides(
            {
                "friction.table": 0.2 + 0.1 * k,
                "stiffness.hinge_Nm_per_rad": prof.stiffness.hinge_Nm_per_rad * (0.9 + 0.1 * k),
            }
        )
        models.append(build_collective(Layout.of([[0, 0], [2.0, 0]]), p, sep_backend="native").model)
    col, _ = _native_collective([[0, 0], [2.0, 0]])

    def trials():
        return [dataclasses.replace(t, nstep=None) for t in _trials(col, prof)[:3]]

    kw = {"sample_steps": 10, "record": ("site_xpos",), "limits": VelocityLimits.of(models[0], prof)}
    a = run_trials(models, trials(), 120, mode="loop", **kw)
    b = run_trials(models, trials(), 120, mode="batch", nthread=2, **kw)
    assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.fields["site_xpos"], b.fields["site_xpos"])
    one = run_trials(models[2], trials()[2:], 120, **kw)
    assert np.array_equal(one.qpos[0], b.qpos[2])  # trial 2 ran on models[2] ...
    assert not np.array_equal(run_trials(models[0], trials()[2:], 120, **kw).qpos[0], one.qpos[0])  # not [0]
    with pytest.raises(DonutsError, match="same sizes"):
        run_trials(
            [models[0], build_collective(Layout.of(TRIANGLE), prof, sep_backend="native").model], trials()[:2], 10
        )

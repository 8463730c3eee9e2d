"""Physical invariants of the module model (issue 10): each guards a defect the model once had.

* root joints carry no spring: a module keeps any orientation it is given;
* a bonded pair rests on the table: the table carries each module's weight, no foot rises, the
  flat docking faces do not sink into each other and nothing chatters;
* table friction is isotropic Coulomb friction: the same push slides a module at the same rate in
  every direction, and a spinning module stops as Coulomb's law predicts;
* a trial is deterministic: the same seed gives the same trial, bit for bit.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from donuts_core.constants import GRAVITY_M_PER_S2, N_CONNECTORS
from donuts_mj.model.collective import Layout, build_collective
from donuts_mj.model.params import load_profile
from donuts_mj.model.probes import bonded_pair_at_rest, joint_qpos, single_module, slide, spin_down
from donuts_mj.model.readback import module_orientations_rad
from donuts_mj.primitives.trial import run_trial, trial_params

SAMPLE_STEPS = 10  # 10 ms between samples at dt = 1 ms
#: Bounds of the issue: table >= 95 % of the weight, feet within 10 um, faces within 0.1 mm,
#: bonded yaw rate below 0.01 rad/s once settled.
MIN_TABLE_FRAC, MAX_LIFT_M, MAX_PENETRATION_M, MAX_YAW_RATE = 0.95, 10e-6, 1e-4, 0.01
SETTLE_S, REST_S = 0.2, 2.0


@pytest.fixture(scope="module")
def nominal():
    return load_profile("nominal")


# -------------------------------------------------------------------------------- root joints


def test_root_joints_have_no_spring_and_no_damping(nominal):
    # with the manufacturing spread (which scales the hinge spring with k_s) as well
    from donuts_mj.primitives.trial import trial_profile

    spread, _ = trial_profile(trial_params("gear"), np.random.default_rng(7))
    for profile in (nominal, spread):
        col = build_collective(Layout.of([[0.0, 0.0], [2.0, 0.0]]), profile)
        m = col.model
        roots = [j for j in range(m.njnt) if "root_" in m.joint(j).name]
        assert len(roots) == 6  # x, y, yaw per module: no vertical joint (the loaded feet carry the weight)
        for j in roots:
            assert m.jnt_stiffness[j] == 0.0, m.joint(j).name
            assert m.dof_damping[m.jnt_dofadr[j]] == 0.0, m.joint(j).name
            assert m.dof_frictionloss[m.jnt_dofadr[j]] == 0.0, m.joint(j).name
        hinges = [j for j in range(m.njnt) if "hinge_" in m.joint(j).name]
        assert len(hinges) == 2 * (N_CONNECTORS - 1)
        assert all(m.jnt_stiffness[j] > 0.0 for j in hinges)  # the flexible zones keep their spring


def test_a_free_module_keeps_the_orientation_it_is_given(nominal):
    col, data = single_module(nominal)
    m = col.model
    data.qpos[joint_qpos(m, "m00_root_yaw")] = math.radians(60.0)
    mujoco.mj_forward(m, data)
    before = float(module_orientations_rad(data, col.handles)[0])
    for _ in range(1000):
        mujoco.mj_step(m, data)
    after = float(module_orientations_rad(data, col.handles)[0])
    assert before == pytest.approx(math.radians(60.0), abs=1e-5)
    assert abs(after - before) < 1e-4  # a spring to the build orientation would turn it back


# -------------------------------------------------------------------------------- bonded pair


@pytest.mark.parametrize("law", ["table", "dipole"])
@pytest.mark.parametrize("polar_deg, turn_deg", [(0.5, 0.5), (1.0, -3.0)])
def test_a_bonded_pair_rests_on_the_table_face_to_face(nominal, polar_deg, turn_deg, law):
    profile = nominal.with_overrides({"sep.law": law})
    worst = bonded_pair_at_rest(profile, polar_deg, turn_deg, SETTLE_S, REST_S, SAMPLE_STEPS)
    assert worst.min_table_frac >= MIN_TABLE_FRAC, worst
    assert worst.max_foot_lift_m <= MAX_LIFT_M, worst
    assert worst.max_face_penetration_m <= MAX_PENETRATION_M, worst
    assert worst.max_yaw_rad_per_s < MAX_YAW_RATE, worst
    # and the bond is real: the faces touch (within a tenth of a millimetre of each other)
    assert worst.final_face_penetration_m > -1e-4


# -------------------------------------------------------------------------------- table friction


def test_sliding_friction_is_the_same_in_every_direction(nominal):
    mass = build_collective(Layout.of([[0.0, 0.0]]), nominal).model.body_mass[1:].sum()
    push = 2.0 * nominal.friction.table * mass * GRAVITY_M_PER_S2  # twice the friction limit
    travel = np.array([slide(nominal, k * math.pi / 4, push).travel_m for k in range(8)])
    assert travel.min() > 0.0
    assert travel.max() / travel.min() - 1.0 < 0.05, travel
    # and the friction limit itself is mu m g: the push minus Coulomb friction accelerates the mass
    expected = 0.5 * (push / mass - nominal.friction.table * GRAVITY_M_PER_S2) * 0.3**2
    assert travel.mean() == pytest.approx(expected, rel=0.05)


def test_a_spinning_module_stops_as_coulomb_friction_predicts(nominal):
    # every foot slides tangentially, so the table's torque is mu (m g) r_foot
    r = spin_down(nominal, 20.0, 60)  # rad/s: about 0.1 s of sliding at mu 0.3
    assert r.feet == nominal.geometry.feet
    assert r.final_rad_per_s > 2.0, r  # still spinning: the fit saw sliding friction only
    assert r.measured_rad_per_s2 == pytest.approx(r.predicted_rad_per_s2, rel=0.10)


# -------------------------------------------------------------------------------- determinism


def test_the_same_seed_gives_the_same_trial_bit_for_bit():
    params = trial_params("rotation-translation", spread=True, t_end_s=0.4, trace=True)
    a, b = run_trial(params, 11), run_trial(params, 11)
    for r in (a, b):
        r.pop("sim_wall_s")
    assert a == b
    c = run_trial(params, 12)
    c.pop("sim_wall_s")
    assert c != a  # the seed does change the trial


# -------------------------------------------------------------------------------- export and trace


def test_donuts_model_exports_a_collective_that_mujoco_loads(tmp_path, capsys):
    from donuts_mj.cli.main import main

    out = tmp_path / "ts1.xml"
    assert main(["model", "--scenario", "ts1", "--modules", "4", "--set", "friction.table=0.2", "--out", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "m03_donut") > 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "m04_donut") < 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal") >= 0
    assert m.geom_friction[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "m00_foot_00"), 0] == pytest.approx(0.2 / 100)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d, 100)
    assert not d.warning.number.any()
    # an existing file is kept unless --force
    before = out.read_text()
    assert main(["model", "--modules", "2", "--out", str(out)]) == 2
    assert out.read_text() == before
    assert "--force" in capsys.readouterr().err
    assert main(["model", "--modules", "2", "--out", str(out), "--force"]) == 0
    assert mujoco.MjModel.from_xml_path(str(out)).nbody < m.nbody


def test_primitive_trace_csv_has_the_columns_a_user_needs(tmp_path):
    import csv

    from donuts_mj.cli.main import main
    from donuts_mj.primitives.trial import TRACE_COLUMNS

    out = tmp_path / "trace.csv"
    assert main(["primitive", "rotation-translation", "--trials", "1", "--workers", "0", "--trace", str(out)]) == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    cols = list(rows[0])
    assert cols[: len(TRACE_COLUMNS)] == list(TRACE_COLUMNS)
    # the roll switches mover places 2 and 3 = SEPs 6 and 5 (paper 3.2: [X-N-S-X] -> [X-S-N-X])
    assert cols[len(TRACE_COLUMNS) :] == ["mover_sep05_level", "mover_sep06_level"]
    t = np.array([float(r["t_s"]) for r in rows])
    assert np.allclose(np.diff(t), 0.01)
    assert t[-1] > 1.0
    last = rows[-1]
    assert float(last["mover_table_normal_frac"]) == pytest.approx(1.0, abs=0.05)
    assert float(last["mover_sep05_level"]) > 0.9 and float(last["mover_sep06_level"]) < -0.9
    assert max(float(r["max_foot_lift_m"]) for r in rows) < 1e-3
    # the table is read after every step: no foot of either module ever left it
    assert all(float(r[f"{role}_steps_off_table"]) == 0 for r in rows for role in ("mover", "pivot"))


# -------------------------------------------------------------------------------- a whole collective


class _RootHeights:
    """A RunRecorder that keeps the highest rise of every dynamic module's root over a run."""

    def __init__(self) -> None:
        self.max_rise_m = 0.0

    def log_scene(self, scenario, planned_centers=None) -> None:
        pass

    def log_event(self, text: str, level: str = "INFO") -> None:
        pass

    def log_frame(self, sim) -> None:
        pass

    def log_sim(self, sim, move_index=None, goal_R=None, module_ids=None) -> None:
        m = sim.model
        qz = [m.jnt_qposadr[j] for j in range(m.njnt) if m.joint(j).name.endswith("root_z")]
        # no root_z with the loaded feet (numerics.table_contact): no module can rise at all
        self.max_rise_m = max(self.max_rise_m, float(np.max(sim.data.qpos[qz], initial=0.0)))


def test_no_module_of_a_dynamic_collective_climbs_onto_another():
    """TS1, 6 modules, the faf1 plan's move 5 in full dynamics (every module free, gear-tuned
    profile): with soft (5 ms) contacts the docking faces sank 2-3 mm into each other when they
    re-closed, two rim capsules crossed axes, their contact normal turned vertical and the mover
    climbed 8.5 mm onto its neighbours' caps. Every module must stay on the table."""
    from donuts_mj.execution.executor import Executor, ExecutorSettings
    from donuts_mj.primitives.trial import primitive_of
    from planners.registry import get_planner
    from planners.scenarios import Scenario, make_scenario

    sc = make_scenario("ts1", 6, 0)
    plan = get_planner("faf1")(sc, seed=0)
    col = sc.collective()
    for mv in plan.moves[:5]:
        col.apply(mv)
    heights = _RootHeights()
    ex = Executor(
        Scenario(col.centers.copy(), sc.goal, sc.obstacles, "ts1-6-m5"),
        [plan.moves[5]],
        {"planner": "faf1", "params": {}},
        load_profile("gear-tuned"),
        primitive_of({"profile": "gear-tuned"}),
        ExecutorSettings(hops=None, max_retries=0, max_replans=0),
        recording=heights,
    )
    ex.run()
    attempt = ex.records[0]["attempts"][0]
    assert attempt["max_lift_mm"] < 0.5, attempt  # the mover, sampled every 10 ms
    assert heights.max_rise_m < 0.5e-3, heights.max_rise_m  # every module, every 50 ms

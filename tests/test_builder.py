"""The collective builder: layout -> MuJoCo, connector numbering, read-back, refusals."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_mj.model.collective import BuildError, Layout, build_collective, layout_from_state, save_xml
from donuts_mj.model.params import load_profile
from donuts_mj.model.readback import module_centres_R, module_orientations_rad, sep_positions_m, touching_connectors

R = 0.023


@pytest.fixture(scope="module")
def trio():
    # module 1 to the right of 0, module 2 above-right (60 deg), orientations arbitrary multiples of 30 deg
    layout = Layout.of(
        [[0, 0], [2, 0], [1, math.sqrt(3)]],
        [0.0, math.radians(30), math.radians(-60)],
        obstacles_R=[[[4, -1], [6, -1], [6, 1], [4, 1]]],
        goal_R=[8, 0],
    )
    col = build_collective(layout, load_profile("nominal"))
    return col, col.make_data()


def test_readback_matches_layout(trio):
    col, data = trio
    c = module_centres_R(data, col.handles)
    assert np.allclose(c, col.layout.centres_R, atol=1e-4)
    th = module_orientations_rad(data, col.handles)
    assert np.allclose(np.angle(np.exp(1j * (th - col.layout.thetas_rad))), 0.0, atol=1e-4)


def test_connector_k_sits_at_theta_plus_k_30deg(trio):
    col, data = trio
    sep = sep_positions_m(data, col.handles)
    for i, ((cx, cy), th) in enumerate(zip(col.layout.centres_R, col.layout.thetas_rad, strict=False)):
        for k in range(12):
            a = th + k * math.pi / 6
            assert np.allclose(sep[i, k], [R * (cx + math.cos(a)), R * (cy + math.sin(a))], atol=1e-6)


def test_touching_connectors_planner_numbering(trio):
    col, data = trio
    got = set(touching_connectors(data, col.handles))
    # 0 touches 1 at 0's connector 0 (0 deg) and 1's connector 5 (180 - 30 = 150 deg + 30 = 180)
    # 0 touches 2 at 60 deg: 0's k = 2; 2's theta -60 -> inertial 240 deg = -60 + k*30 -> k = 10
    # 1 touches 2 at 120 deg from 1: 1's k = (120-30)/30 = 3; 2 at 300 deg: (300+60)/30 = 12 -> 0
    assert got == {(0, 0, 1, 5), (0, 2, 2, 10), (1, 3, 2, 0)}


def test_model_steps_cleanly(trio):
    col, _ = trio
    data = col.make_data()
    mujoco.mj_step(col.model, data, 200)
    assert all(w.number == 0 for w in data.warning)
    assert np.allclose(module_centres_R(data, col.handles), col.layout.centres_R, atol=0.01)


def test_obstacle_and_goal_present(trio):
    col, _ = trio
    m = col.model
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal") >= 0
    edges = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_00_edge_{e:02d}") for e in range(4)]
    assert min(edges) >= 0


def test_overlap_refused():
    with pytest.raises(DonutsError, match="modules 0 and 1 overlap"):
        build_collective(Layout.of([[0, 0], [1.5, 0]]))


def test_module_in_obstacle_refused():
    with pytest.raises(BuildError, match="module 0 overlaps obstacle 0"):
        build_collective(Layout.of([[0, 0]], obstacles_R=[[[0.5, -1], [3, -1], [3, 1], [0.5, 1]]]))


def test_bad_layout_refused():
    with pytest.raises(DonutsError):
        Layout.of([[0, 0], [3, 0]], [0.0])
    with pytest.raises(DonutsError):
        Layout.of([[0, float("nan")]])


def test_layout_from_state_duck_typing():
    lay = layout_from_state({"positions": [[0, 0], [2, 0]], "orientations": [0, 1], "goal": [5, 5]})
    assert lay.centres_R.shape == (2, 2) and lay.goal_R is not None


def test_save_xml_reloads(trio, tmp_path):
    col, _ = trio
    path = save_xml(col, tmp_path / "c.xml")
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nbody == col.model.nbody and m.nq == col.model.nq

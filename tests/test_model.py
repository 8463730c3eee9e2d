"""The module model: files in models/, mass and inertia budget, stiffness, profiles."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.calibrate import stiffness
from donuts_mj.model.module import render_module_xml, stop_angle_rad, template_path
from donuts_mj.model.params import load_profile

MODELS = Path(__file__).resolve().parents[1] / "models"
# Paper 3.1 gives masses to 0.1 g; the MJCF writes numbers with 6 significant digits.
MASS_TOL_KG = 1e-6
# k_s tolerance of the issue (28 +- 3 N/m) for the quick compression test.
K_S_TARGET, K_S_TOL = 28.0, 3.0


@pytest.fixture(scope="module")
def nominal():
    return load_profile("nominal")


def test_models_folder_has_menagerie_files():
    for name in ("donut.xml", "scene.xml", "README.md", "CHANGELOG.md", "donut.png", "profiles/nominal.toml"):
        assert (MODELS / name).is_file(), name
    assert template_path("donut.xml").is_file()


def test_template_is_the_nominal_rendering(nominal):
    """models/donut.xml must be regenerated whenever the nominal profile or the builder changes."""
    assert (MODELS / "donut.xml").read_text() == render_module_xml(nominal)


def test_scene_compiles_and_steps_without_warnings():
    model = mujoco.MjModel.from_xml_path(str(MODELS / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_step(model, data, 500)
    assert all(w.number == 0 for w in data.warning)
    assert abs(data.qpos[2]) < 1e-4  # resting on the table, not sinking or flying


def test_every_profile_constant_has_a_source(nominal):
    import tomllib

    raw = tomllib.loads((MODELS / "profiles" / "nominal.toml").read_text())
    for section, table in raw.items():
        for key, entry in table.items():
            assert isinstance(entry, dict) and entry.get("source", "").strip(), f"{section}.{key}"
    assert "CALIBRATED" in nominal.sources["stiffness.hinge_Nm_per_rad"]


@pytest.mark.parametrize("with_battery, total_g", [(True, 25.4), (False, 20.9)])
def test_mass_budget_matches_paper(nominal, with_battery, total_g):
    p = nominal.with_overrides({"mass.with_battery": with_battery})
    model = mujoco.MjModel.from_xml_string(render_module_xml(p))
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "donut")
    assert model.body_subtreemass[root] == pytest.approx(total_g * 1e-3, abs=MASS_TOL_KG + 1e-7)
    # 12 SEPs of 0.95 g: rod + two caps per segment
    # 12 segments carry board share + one SEP each
    segs = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"seg_{k:02d}") for k in range(N_CONNECTORS)]
    # each segment's foot (a small body of its own, the loaded feet) belongs to the rigid zone
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"foot_body_{k:02d}") for k in range(N_CONNECTORS)]
    seg_mass = model.body_mass[segs] + np.array([model.body_mass[f] if f >= 0 else 0.0 for f in feet])
    assert np.allclose(seg_mass, 0.95e-3 + p.mass.board_kg / N_CONNECTORS, atol=MASS_TOL_KG)
    assert model.body_mass[root] == pytest.approx(4.5e-3 if with_battery else 1e-7, abs=MASS_TOL_KG)


def test_inertia_about_axis_matches_hand_computation(nominal):
    """I_z about the centre from the assumed layout: board at R, SEP parts at their radii."""
    g, m = nominal.geometry, nominal.mass
    model = mujoco.MjModel.from_xml_string(render_module_xml(nominal))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    I_z = 0.0
    for b in range(1, model.nbody):
        r = data.xipos[b, :2]
        Rb = data.ximat[b].reshape(3, 3)
        Iw = Rb @ np.diag(model.body_inertia[b]) @ Rb.T  # principal inertia rotated to world
        I_z += Iw[2, 2] + model.body_mass[b] * float(r @ r)
    # Hand budget (point masses; the small extents add < 10 %):
    cap = 0.30 / 0.95 * m.sep_kg / 2
    rod = m.sep_kg - 2 * cap
    r_out, r_in, r_rod = (
        g.radius_m - 0.5 * g.end_cap_thickness_m,
        g.radius_m - g.sep_length_m + 0.5 * g.end_cap_thickness_m,
        g.radius_m - 0.5 * g.sep_length_m,
    )
    I_hand = N_CONNECTORS * (cap * r_out**2 + cap * r_in**2 + rod * r_rod**2) + m.board_kg * g.radius_m**2
    assert I_z == pytest.approx(I_hand, rel=0.10)
    # and far below a thin hoop of the full mass (the SEPs reach in to 10.5 mm)
    assert I_z < m.total_kg * g.radius_m**2


def test_end_cap_stop_angle_from_geometry(nominal):
    # inner caps 1.6 mm apart at rest, 12-13 mm from the flexible zone: about 7 deg of bending
    assert math.degrees(stop_angle_rad(nominal)) == pytest.approx(6.8, abs=0.2)


def test_quick_compression_k_s_within_tolerance(nominal, tmp_path):
    summary = stiffness.run(tmp_path, quick=True, profile=nominal)
    assert abs(summary["k_s_N_per_m"] - K_S_TARGET) < K_S_TOL
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "compression.png").is_file()
    assert (tmp_path / "compression.csv").read_text().count("\n") == len(stiffness.QUICK_LOADS_N) + 1


def test_compression_can_fail_for_a_wrong_hinge(nominal):
    soft = nominal.with_overrides({"stiffness.hinge_Nm_per_rad": nominal.stiffness.hinge_Nm_per_rad / 2})
    curve = stiffness.compression_curve(soft, stiffness.QUICK_LOADS_N)
    assert abs(curve.k_s_N_per_m - K_S_TARGET) > K_S_TOL


def test_end_caps_stiffen_the_curve(nominal):
    loads = (0.04, 0.12, 0.20, 0.24)
    with_stop = stiffness.compression_curve(nominal, loads)
    without = stiffness.compression_curve(nominal.with_overrides({"stiffness.stop_enabled": False}), loads)
    assert with_stop.stops_engaged[-1] > 0 and without.stops_engaged[-1] == 0
    assert with_stop.incremental_N_per_m[-1] > with_stop.incremental_N_per_m[1]  # stiffens
    assert without.incremental_N_per_m[-1] < without.incremental_N_per_m[1]  # a bare ring softens


@pytest.mark.parametrize(
    "key, value",
    [
        ("mass.sep_kg", -0.001),
        ("friction.table", -0.1),
        ("stiffness.hinge_Nm_per_rad", 0.0),
        ("geometry.radius_m", -1.0),
        ("numerics.timestep_s", 0.01),
        ("friction.module", 5.0),
        ("mass.module_without_battery_kg", 0.01),
    ],
)
def test_out_of_range_parameter_is_refused(nominal, key, value):
    with pytest.raises(DonutsError, match=key.replace(".", r"\.")):
        nominal.with_overrides({key: value})


def test_unknown_parameter_and_profile_refused(nominal):
    with pytest.raises(DonutsError, match="friction.tabel"):
        nominal.with_overrides({"friction.tabel": 0.2})
    with pytest.raises(DonutsError, match="unknown profile"):
        load_profile("no_such_profile")


def test_override_from_string_and_profile_file(nominal, tmp_path):
    p = nominal.with_overrides({"friction.table": "0.2", "mass.with_battery": "false"})
    assert p.friction.table == 0.2 and p.mass.with_battery is False
    bad = tmp_path / "bad.toml"
    bad.write_text('[mass]\nsep_kg = { value = -1.0, source = "test" }\n')
    with pytest.raises(DonutsError, match="mass.sep_kg"):
        load_profile(str(bad))
    nosrc = tmp_path / "nosrc.toml"
    nosrc.write_text("[mass]\nsep_kg = 0.001\n")
    with pytest.raises(DonutsError, match="source"):
        load_profile(str(nosrc))


def test_sep_table_maps_onto_sep_params(nominal):
    params = nominal.sep_params()
    assert params.pull_at_contact_N == pytest.approx(1.11)

"""The structural candidate "a ring of rigid and flexible zones" (issue 29 section 2;
docs/bench_inference.md 2.3): ``geometry.flex_zone_length_m`` > 0 splits every flexible zone into
``geometry.flex_zone_hinges`` hinges joined by links of board.

Each test checks one physical fact of the zoned ring against the uniform ring or the paper, and
fails on a ring built wrongly: SEP faces off the circle, a module that moves at rest, mass lost or
gained, a zone softer or stiffer than the profile's, a zone folding past its end caps, or the
default model changed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from donuts_core.constants import N_CONNECTORS
from donuts_mj.calibrate import stiffness
from donuts_mj.model import probes
from donuts_mj.model.module import (
    hinge_names,
    render_module_xml,
    stop_angle_rad,
    zone_pose,
    zone_stop_angle_rad,
)
from donuts_mj.model.params import Profile, ProfileError, load_profile
from donuts_mj.model.readback import zone_bends_rad

MODELS = Path(__file__).resolve().parents[1] / "models"
NOMINAL = load_profile("nominal")


def zoned(length_m: float = 0.006, hinges: int = 2, profile: Profile = NOMINAL, **more: object) -> Profile:
    return profile.with_overrides(
        {"geometry.flex_zone_length_m": length_m, "geometry.flex_zone_hinges": hinges, **more}
    )


def _module(profile: Profile) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(render_module_xml(profile))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_default_model_unchanged() -> None:
    g = NOMINAL.geometry
    assert (g.flex_zone_length_m, g.flex_zone_hinges) == (0.0, 1)
    assert (MODELS / "donut.xml").read_text() == render_module_xml(NOMINAL)
    xml = render_module_xml(zoned())
    assert "flex_01_0" in xml and "flex_01_0" not in render_module_xml(NOMINAL)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"geometry.flex_zone_hinges": 2}, r"geometry.flex_zone_hinges = 2 must be 1 when .*length_m = 0"),
        ({"geometry.flex_zone_length_m": 0.006}, r"geometry.flex_zone_hinges = 1 must be >= 2 when"),
        ({"geometry.flex_zone_length_m": -0.001, "geometry.flex_zone_hinges": 2}, r"length_m = -0.001 must be >= 0"),
        ({"geometry.flex_zone_length_m": 0.0083, "geometry.flex_zone_hinges": 2}, r"must be <= 0.008\d* m .*end cap"),
        ({"geometry.flex_zone_length_m": 0.006, "geometry.flex_zone_hinges": 9}, r"must be in \[1, 8\]"),
    ],
)
def test_inconsistent_zone_geometry_is_refused_in_one_line(overrides: dict, match: str) -> None:
    with pytest.raises(ProfileError, match=match) as err:
        NOMINAL.with_overrides(overrides)
    assert "\n" not in str(err.value)


def test_longest_zone_leaves_the_end_cap_its_rigid_zone() -> None:
    # the bound the error names is the length at which the rigid zone is exactly one end cap wide
    with pytest.raises(ProfileError, match=r"must be <= ([\d.e-]+) m") as err:
        zoned(0.0099, 3)
    longest = float(str(err.value).split("must be <= ")[1].split(" m")[0])
    g = zoned(longest * (1 - 1e-6), 3).geometry
    assert g.rigid_zone_m == pytest.approx(g.end_cap_width_m, rel=1e-5)


@pytest.mark.parametrize("hinges", [2, 3])
def test_rest_shape_sep_faces_on_the_circle_and_loop_closed(hinges: int) -> None:
    profile = zoned(0.006, hinges)
    model, data = _module(profile)
    centre = data.xpos[model.body("donut").id][:2]
    r = [np.linalg.norm(data.site_xpos[model.site(f"sep_{k:02d}").id][:2] - centre) for k in range(N_CONNECTORS)]
    assert np.allclose(r, profile.geometry.radius_m, atol=2e-7)  # the MJCF's 6 significant digits
    closure = data.efc_pos[: data.nefc][data.efc_type[: data.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
    assert closure.size and np.abs(closure).max() < 1e-6
    assert data.ncon == 0  # no body of the ring touches another at rest
    # the zone's rest shape: every hinge turns 30 / n deg, the zone reaches past L/2 along the chord
    assert len(zone_pose(profile).hinges) == hinges
    assert profile.geometry.flex_zone_reach_m > 0.003


@pytest.mark.parametrize("hinges", [2, 3])
def test_module_at_rest_on_the_table_stays_still(hinges: int) -> None:
    profile = zoned(0.006, hinges)
    col, data = probes.single_module(profile)
    m = col.model
    sites = col.handles.sep_site[0]
    before = data.site_xpos[sites].copy()
    for _ in range(int(round(0.5 / m.opt.timestep))):
        mujoco.mj_step(m, data)
    assert not any(w.number for w in data.warning)
    assert np.abs(data.site_xpos[sites] - before).max() < 2e-6  # m
    assert np.abs(zone_bends_rad(data, col.handles)).max() < 1e-3  # rad


def test_mass_conserved_and_links_carry_the_board_along_their_length() -> None:
    ref, _ = _module(NOMINAL)
    for hinges in (2, 3):
        profile = zoned(0.006, hinges)
        model, _ = _module(profile)
        total = model.body_subtreemass[model.body("donut").id]
        assert total == pytest.approx(ref.body_subtreemass[ref.body("donut").id], abs=1e-7)  # 0.1 mg of 25.4 g
        g = profile.geometry
        link = model.body_mass[model.body("flex_03_0").id]
        board_per_pitch = profile.mass.board_kg / N_CONNECTORS
        share = (g.flex_zone_length_m / hinges) / (g.rigid_zone_m + g.flex_zone_length_m)
        assert link == pytest.approx(board_per_pitch * share, rel=1e-4)


def test_hinges_of_a_zone_in_series_keep_its_stiffness() -> None:
    # n hinges of n x k in series: the zone (the sum of its hinges) is as stiff as the profile's k
    profile = zoned(0.006, 3)
    model, _ = _module(profile)
    for name in hinge_names(profile)[4]:
        assert model.jnt_stiffness[model.joint(name).id] == pytest.approx(3 * profile.stiffness.hinge_Nm_per_rad)
    tendon = model.tendon("closing_hinge").id
    assert model.tendon_stiffness[tendon] == pytest.approx(3 * profile.stiffness.hinge_Nm_per_rad)


def test_compression_k_s_within_the_paper_at_the_profile_zone_stiffness() -> None:
    # the zone's small-bend stiffness is the profile's: k_s stays in the paper's band without a refit
    paper, sd = stiffness.PAPER_K_S_N_PER_M, stiffness.PAPER_K_S_SD_N_PER_M
    lo, hi = paper - sd, paper + sd
    ks = [stiffness.compression_curve(zoned(0.006, n), stiffness.QUICK_LOADS_N).k_s_N_per_m for n in (2, 3)]
    assert all(lo <= k <= hi for k in ks)
    assert ks[0] == pytest.approx(ks[1], rel=0.03)  # more hinges per zone, the same zone
    # and the fit (experiments.zoned_ring) lands on the paper's k_s
    k_h, curve = stiffness.calibrate_hinge(zoned(0.006, 2), loads_N=stiffness.QUICK_LOADS_N)
    assert abs(curve.k_s_N_per_m - stiffness.PAPER_K_S_N_PER_M) < 0.01 * stiffness.PAPER_K_S_N_PER_M
    assert k_h == pytest.approx(NOMINAL.stiffness.hinge_Nm_per_rad, rel=0.15)


def test_zone_stop_from_the_inner_caps() -> None:
    # the evenly bent zone's stop tends to the hinge-at-the-vertex stop as the zone shrinks
    assert zone_stop_angle_rad(zoned(1e-6, 2)) == pytest.approx(stop_angle_rad(NOMINAL), rel=1e-4)
    assert math.degrees(zone_stop_angle_rad(zoned(0.006, 2))) == pytest.approx(7.1, abs=0.3)


def _bend_under_moment(profile: Profile, torque_Nm: float) -> float:
    """Bend (rad) of zone 4 under a moment pair on the rigid zones either side of it (gravity off)."""
    model, data = _module(profile)
    model.opt.gravity[:] = 0.0
    a, b = (model.body(f"seg_{k:02d}").id for k in (3, 4))
    for k in range(1500):
        ramp = min(1.0, (k + 1) / 500)
        data.xfrc_applied[a, 5], data.xfrc_applied[b, 5] = -torque_Nm * ramp, torque_Nm * ramp
        mujoco.mj_step(model, data)
    assert not any(w.number for w in data.warning)
    yaw = [math.atan2(data.xmat[i][3], data.xmat[i][0]) for i in (a, b)]
    return (yaw[1] - yaw[0] - 2 * math.pi / N_CONNECTORS + math.pi) % (2 * math.pi) - math.pi


def test_a_zone_is_held_at_its_end_caps_as_a_uniform_zone_is() -> None:
    """A moment pair 4 x what the zone's spring holds at its stop: without the stops the zone folds
    on (the rest of the closed ring takes a share), with them it is held about 0.08 rad past its
    stop, as the uniform ring's zone is (both stops are soft: 10 ms, impedance 0.5-0.95 over 0.05
    rad)."""
    profile = zoned(0.006, 2)
    limit = zone_stop_angle_rad(profile)
    torque = 4 * profile.stiffness.hinge_Nm_per_rad * limit
    held = _bend_under_moment(profile, torque)
    free = _bend_under_moment(zoned(0.006, 2, **{"stiffness.stop_enabled": False}), torque)
    uniform = _bend_under_moment(NOMINAL, 4 * NOMINAL.stiffness.hinge_Nm_per_rad * stop_angle_rad(NOMINAL))
    assert free > 1.5 * held
    assert limit < held < limit + 2 * profile.stiffness.stop_width_rad
    assert held / limit == pytest.approx(uniform / stop_angle_rad(NOMINAL), rel=0.05)


def test_zone_bends_read_the_hinges_of_the_uniform_ring() -> None:
    col, data = probes.single_module(NOMINAL)
    data.qpos[probes.joint_qpos(col.model, "m00_hinge_05")] = 0.04
    mujoco.mj_forward(col.model, data)
    bends = zone_bends_rad(data, col.handles)[0]
    assert bends[5] == pytest.approx(0.04, abs=1e-6)  # the MJCF quats have 6 digits
    assert bends[0] == pytest.approx(-0.04, abs=1e-5)  # 11 rounded quats  # the closing zone (loop not yet re-closed)


def test_quick_experiment(tmp_path: Path) -> None:
    from experiments import zoned_ring

    assert zoned_ring.main(["--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    result = json.loads((tmp_path / "zoned_ring.json").read_text())
    assert set(result["fits"]) == {"uniform", "L6n2"}
    assert all(abs(f["k_s_N_per_m"] - stiffness.PAPER_K_S_N_PER_M) < 0.2 for f in result["fits"].values())
    assert {c["ring"] for c in result["cells"]} == {"uniform", "L6n2"}
    assert "mover zone 5-6" in (tmp_path / "zoned_ring.md").read_text()


def test_bench_joint_zoned_candidate_reaches_every_trial() -> None:
    from experiments.bench_joint import CANDIDATES, trial_list

    plist = trial_list("bench", [("p", {"mu_table": 0.1, "mass_scale": 0.8})], 1, 7, candidate="zoned")
    assert plist and all(float(t["set.geometry.flex_zone_length_m"]) > 0 for t in plist)
    assert all(int(t["set.geometry.flex_zone_hinges"]) >= 2 for t in plist)
    zoned_bench = load_profile("bench").with_overrides(CANDIDATES["zoned"])  # a valid zone geometry
    assert zoned_bench.geometry.rigid_zone_m > zoned_bench.geometry.end_cap_width_m


def test_a_held_pivot_holds_its_links_with_its_rigid_zones() -> None:
    """A fixed pivot is rigid: its links are welded with its rigid zones (three hinges and two
    links between two welded rigid zones would be a free four-bar linkage); a pivot held at its
    back holds the links between two held rigid zones only."""
    from donuts_mj.primitives.schedules import build
    from donuts_mj.primitives.trial import build_scene

    profile = zoned(0.006, 3)
    prim = build("rotation-translation", None, None)
    for hold, zones in (("fixed", set(range(N_CONNECTORS))), ("back", set(range(4, 10)))):
        model = build_scene(hold, profile, prim).sim.model
        welded = {
            model.body(model.eq_obj1id[i]).name for i in range(model.neq) if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD
        }
        links = {f"m00_flex_{k:02d}_{j}" for k in zones for j in range(2)}
        assert {w for w in welded if "_flex_" in w} == links

"""The FEM model (donuts_mj.magnetics.fem) on coarse meshes: runs where the extra is installed.

The full verification (mesh refinement < 3 %, magpylib within 2 %, Maxwell stress vs virtual work
within 5 %, third law) is ``python -m experiments.magnetics_verify`` with its committed output
docs/results/magnetics/verify.json; these tests repeat the cheapest of those checks.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from donuts_mj.cli.main import main


def test_cli_refuses_a_non_empty_out_dir_without_resume(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("user data")
    pytest.importorskip("ngsolve")
    assert main(["magnetics", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "Traceback" not in err
    assert (tmp_path / "mine.txt").read_text() == "user data"


def test_cli_rejects_an_unknown_mounting():
    r = subprocess.run(
        [sys.executable, "-m", "donuts_mj.cli.main", "magnetics", "--mounting", "sideways", "--out", "x"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "invalid choice" in r.stderr


@pytest.fixture(scope="module")
def coarse():
    ngs = pytest.importorskip("ngsolve")
    ngs.SetNumThreads(1)
    from donuts_mj.magnetics.pipeline import quick_mesh

    return quick_mesh()


def test_bare_rods_force_agrees_with_magpylib(coarse):
    from donuts_mj.magnetics import verify

    res = verify.magpylib_cylinder(coarse, gaps=(1.0,))
    assert res["force"][0]["rel_err"] < 0.03  # coarse mesh; the committed full check is < 2 %


def test_pair_obeys_newtons_third_law_and_attracts(coarse):
    from donuts_mj.magnetics.tables import solve_pose

    r = solve_pose("radial", 0.5, 1.0, 20.0, coarse)
    Fb, Fa = r["F_b"], r["F_a"]
    for i in range(3):
        assert np.linalg.norm(Fa[i] + Fb[i]) < 0.05 * np.linalg.norm(Fb[i])
    # N-S (la lb = -1) attracts: force on b points back towards a along the bisector (-x)
    ns = Fb[0] + Fb[1] - Fb[2]
    nn = Fb[0] + Fb[1] + Fb[2]
    assert ns[0] < 0 and nn[0] > ns[0]
    # the soft response makes like poles repel less than unlike poles attract
    assert abs(nn[0]) < abs(ns[0])
    assert math.isfinite(r["tau_b"].sum())


def test_near_air_zones_only_where_the_bodies_are_apart():
    """The mesh rule of docs/sep_model.md 6.3 (pure geometry: no NGSolve needed)."""
    from donuts_mj.magnetics import fem, tables

    ms = fem.MeshSettings()
    # faces aligned at contact and at 0.55 mm: no zones (the near-contact mesh is unchanged)
    for c in (0.0, 0.5):
        assert fem.near_margin_mm(tables.pose_scene("radial", c, 0.0, 0.0), ms) is None
    # turned corners 0.04 mm apart: no zone either
    assert fem.near_margin_mm(tables.pose_scene("radial", 0.0, 0.0, 60.0), ms) is None
    # 1.05 mm apart: a quarter of the gap; far apart: the cap of 2 mm
    scene = tables.pose_scene("radial", 1.0, 0.0, 0.0)
    assert fem.body_gap_mm(scene) == pytest.approx(1.05)
    assert fem.near_margin_mm(scene, ms) == pytest.approx(0.2625)
    assert fem.near_margin_mm(tables.pose_scene("radial", 15.0, 0.0, 0.0), ms) == pytest.approx(2.0)
    # offset and turned faces: the distance of the footprints, not the clearance c
    assert fem.body_gap_mm(tables.pose_scene("radial", 0.0, 3.0, 60.0)) > 1.0
    # a single SEP, a plate scene, or the rule switched off: none
    one = fem.Scene("radial", (fem.PlacedSEP(0.0, 0.0, 0.0),))
    plate = fem.Scene("radial", (fem.PlacedSEP(0.0, 0.0, 0.0),), plate_gap_mm=5.0)
    assert fem.near_margin_mm(one, ms) is None and fem.near_margin_mm(plate, ms) is None
    assert fem.near_margin_mm(scene, fem.MeshSettings(h_near_mm=None)) is None


def test_corner_lines_only_for_turned_pairs_near_contact():
    """Turned faces closer than 1 mm get a fine line through their closest corners; faces
    parallel (aligned or offset) and separated pairs do not (pure geometry)."""
    from donuts_mj.magnetics import fem, tables

    ms = fem.MeshSettings()
    lines = fem.corner_lines(tables.pose_scene("radial", 0.0, 0.0, 60.0), ms)
    assert len(lines) == 2
    for (x0, y0, z0), (x1, y1, z1), h in lines:
        assert (x0, y0) == (x1, y1) and z0 == 0.0 and z1 == pytest.approx(2.0)
        assert h == pytest.approx(0.3 * 0.04, rel=1e-3)  # the corners are 0.04 mm apart
    assert abs(lines[0][0][0] - lines[1][0][0]) == pytest.approx(0.04, rel=1e-3)
    for pose in ((0.0, 0.0, 0.0), (0.0, 3.0, 0.0), (1.0, 0.0, 60.0), (4.0, 3.0, 30.0)):
        assert fem.corner_lines(tables.pose_scene("radial", *pose), ms) == []
    assert (
        fem.corner_lines(tables.pose_scene("radial", 0.0, 0.0, 60.0), fem.MeshSettings(corner_gap_fraction=None)) == []
    )


def test_near_air_zone_removes_the_self_force_noise_of_a_separated_rod(coarse):
    """Bare rods (mu = 1) 5 mm apart on the coarse mesh: without the zones the magnetised rod's
    own egg-shell integral (true value 0) is mN-sized noise; with them the pair force matches
    magpylib."""
    from donuts_mj.magnetics import verify

    row = verify.magpylib_cylinder(coarse, gaps=(5.0,))["force"][0]
    assert row["near_margin_mm"] == pytest.approx(2.0)  # the rods are 8 mm apart (caps' room)
    assert row["rel_err"] < 0.02
    assert abs(row["self_N"]) < 0.5 * abs(row["no_zones_self_N"])  # the self-force noise
    assert row["no_zones_rel_err"] > 2 * row["rel_err"]


def test_the_full_verification_runs_every_check_of_the_issue():
    """The list of checks (none run here): the issue's four kinds, with the table's own poses."""
    from donuts_mj.magnetics import fem, verify

    names = [n for n, _ in verify.checks(False, fem.MeshSettings(), poses_dir="poses")]
    assert names == [
        "magpylib_cylinder",
        "third_law",
        "table_mesh",
        "corner_refinement",
        "maxwell_vs_virtual_work",
        "mesh_refinement",
        "mesh_refinement_axial",
        "air_box",
    ]
    assert [n for n, _ in verify.checks(True, fem.MeshSettings())] == [
        "magpylib_cylinder",
        "third_law",
        "maxwell_vs_virtual_work",
    ]

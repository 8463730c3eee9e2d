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

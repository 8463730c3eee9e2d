"""Light intensity and the IR cones rebuilt from the measured table (SPEC 7.2)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from shapely.geometry import Polygon

from planners.obstacles import ObstacleField
from planners.sensing import LightModel, brightest, ir_cone_local, ir_cone_local_mm, ir_cones, sense
from planners.world import Collective
from tests.conftest import DATA


def test_ir_cone_matches_reference_polygon():
    poly = ir_cone_local_mm()
    assert len(poly.exterior.coords) - 1 == 43  # SPEC 8.3
    assert poly.area == pytest.approx(6203, abs=1)
    rows = list(csv.reader((DATA / "ir_fov_polygon_local.csv").read_text().splitlines()))[1:]
    ref = Polygon([(float(r[0]), float(r[1])) for r in rows])
    assert poly.symmetric_difference(ref).area < 0.1  # mm^2
    # radial extent 1.3055 .. 4.3598 R
    pts = np.asarray(ir_cone_local().exterior.coords)
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert r.min() == pytest.approx(1.3055, abs=1e-3) and r.max() == pytest.approx(4.3598, abs=1e-3)


def test_cones_rotate_with_orientation():
    a = ir_cones(np.zeros(2), 0.0)
    b = ir_cones(np.zeros(2), np.pi / 2)
    assert a[1].symmetric_difference(b[0]).area < 1e-6  # rotating by 90 degrees maps sensor 0 onto 1


def test_sense_sees_obstacle_in_cone_only():
    col = Collective(
        np.array([[0.0, 0.0], [2.0, 0.0]]),
        ObstacleField([np.array([[-2.5, 1.5], [-1.5, 1.5], [-1.5, 2.5], [-2.5, 2.5]])]),
    )
    assert sense(col, 0)["obstacles"] == [0]  # up-left of module 0, on sensor axis 135 degrees
    far = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]), ObstacleField([np.array([[20, 20], [21, 20], [21, 21]])]))
    assert sense(far, 0)["obstacles"] == []


def test_light_monotone_and_noise_seeded():
    light = LightModel()
    d = np.linspace(0, 50, 100)
    assert np.all(np.diff(light.intensity(d)) < 0)
    noisy = LightModel(noise_std=0.05)
    a = noisy.intensity(d, np.random.default_rng(1))
    b = noisy.intensity(d, np.random.default_rng(1))
    assert np.array_equal(a, b) and not np.allclose(a, light.intensity(d))
    with pytest.raises(ValueError):
        noisy.intensity(d)


def test_brightest_is_closest_without_noise():
    centers = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    assert brightest(centers, np.array([10.0, 0.0])) == 2
    assert brightest(centers, np.array([10.0, 0.0]), exclude={2}) == 1

"""Metrics on hand-made cases."""

import numpy as np
import pytest

from kinehull.geometry import rigid
from kinehull_plugins.evaluation import chamfer, motion_errors, occupancy_from_inside, point_errors, volume_iou
from kinehull_plugins.evaluation.metrics import surface_points
from kinehull_plugins.hull.carving import Grid


def test_motion_errors_known_offsets():
    M_true = np.stack([np.eye(4), rigid.from_params(np.array([0, 0, 0.3, 0.1, 0, 0]))])
    M_est = M_true.copy()
    M_est[1] = rigid.from_params(np.array([0, 0, 0.3 + np.radians(2), 0.1, 0.004, 0.003]))
    rot, mm = motion_errors(M_est, M_true)
    np.testing.assert_allclose(rot, [0, 2], atol=1e-6)
    np.testing.assert_allclose(mm, [0, 5], atol=1e-6)
    np.testing.assert_allclose(point_errors(M_est[:1], M_true[:1], np.ones((4, 3))), [0], atol=1e-9)
    with pytest.raises(ValueError):
        motion_errors(M_est[:1], M_true)


def test_volume_iou():
    a = np.zeros((4, 4, 4), bool)
    a[:2] = True
    b = np.zeros_like(a)
    b[1:3] = True
    assert volume_iou(a, a) == 1.0
    assert volume_iou(a, b) == pytest.approx(1 / 3)
    assert volume_iou(a, ~a) == 0.0
    assert volume_iou(np.zeros_like(a), np.zeros_like(a)) == 1.0
    with pytest.raises(ValueError):
        volume_iou(a, a[:2])


def test_occupancy_of_sphere_matches_volume():
    grid = Grid.from_bounds(np.array([[-1, -1, -1], [1, 1, 1.0]]), 40)

    def sphere(p):
        return (p**2).sum(1) <= 0.8**2

    occ = occupancy_from_inside(grid, sphere)
    frac = occupancy_from_inside(grid, sphere, supersample=3)
    true = 4 / 3 * np.pi * 0.8**3
    assert occ.dtype == bool and frac.dtype == np.float64
    assert occ.sum() * grid.voxel_size**3 == pytest.approx(true, rel=0.02)
    assert frac.sum() * grid.voxel_size**3 == pytest.approx(true, rel=0.005)
    np.testing.assert_array_equal(occ, sphere(grid.centres()).reshape(grid.shape))


def test_chamfer_of_shifted_sets_is_the_shift():
    pts = np.random.default_rng(0).uniform(0, 10, (500, 3))  # sparse: nearest neighbour is the shifted twin
    assert chamfer(pts, pts + [0.003, 0, 0]) == pytest.approx(3.0, abs=1e-6)
    assert chamfer(pts, pts + [0, 0.004, 0], reduce="max") == pytest.approx(4.0, abs=1e-6)
    assert chamfer(pts, pts) == 0.0
    with pytest.raises(ValueError):
        chamfer(pts, np.zeros((0, 3)))


def test_surface_points_of_a_cube_shell():
    grid = Grid(np.zeros(3), 1.0, (5, 5, 5))
    occ = np.zeros((5, 5, 5), bool)
    occ[1:4, 1:4, 1:4] = True
    s = surface_points(occ, grid)
    assert len(s) == 26  # 3x3x3 cube minus its centre

"""Refined visual hull: all frames' silhouettes carved in the reference pose beat any single frame."""

import numpy as np
from aligner_fixtures import SCENE, turntable_run

from kinehull_plugins.evaluation import occupancy_from_inside, volume_iou
from kinehull_plugins.hull.carving import Grid, carve
from kinehull_plugins.hull.refined import refined_hull, virtual_cameras

GRID = Grid.from_bounds(np.array([[-0.45, -0.3, 0.1], [0.5, 0.3, 1.7]]), 72)


def test_virtual_camera_projects_reference_point_like_moved_point():
    frames, _, true, _, _, _ = turntable_run(6)
    X = np.random.default_rng(0).normal([0, 0, 1], 0.2, (20, 3))
    cam = frames[3].cameras[2]
    vc = virtual_cameras([cam], true[3])[0]
    np.testing.assert_allclose(vc.project(X), cam.project(X @ true[3][:3, :3].T + true[3][:3, 3]), atol=1e-9)


def test_refined_hull_beats_every_single_frame():
    frames, _, true, poses, _, _ = turntable_run(6)
    truth = occupancy_from_inside(GRID, SCENE.inside)
    cams = [f.cameras for f in frames]
    masks = [list(f.masks) for f in frames]
    single = [volume_iou(carve(virtual_cameras(c, M), m, GRID), truth) for c, m, M in zip(cams, masks, true)]
    refined, grid = refined_hull(cams, masks, poses, grid=GRID)
    exact, _ = refined_hull(cams, masks, true, grid=GRID)
    iou, iou_exact = volume_iou(refined, truth), volume_iou(exact, truth)
    assert grid is GRID
    assert iou > max(single) + 0.01, (iou, single)
    assert iou > iou_exact - 0.02, (iou, iou_exact)  # estimated motions are nearly as good as true ones


def test_refined_hull_auto_grid():
    frames, _, _, poses, _, _ = turntable_run(6)
    occ, grid = refined_hull([f.cameras for f in frames], [list(f.masks) for f in frames], poses, resolution=40)
    assert occ.shape == grid.shape and occ.any()
    assert np.all(grid.bounds[0] < [-0.2, -0.1, 0.3]) and np.all(grid.bounds[1] > [0.3, 0.1, 1.5])

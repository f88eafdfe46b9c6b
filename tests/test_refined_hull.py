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


def test_allowed_misses_keep_the_shape_under_noisy_silhouettes():
    """With +-1 px jitter in every view, strict carving over many views erodes the shape; letting a
    voxel fall outside a few silhouettes keeps it, and then beats the best single frame again."""
    from aligner_fixtures import frame, key

    _, _, true, _, _, _ = turntable_run(6)
    noisy = [frame(key(M), f"j{k}", jitter=True, seed=50 + k)[0] for k, M in enumerate(true)]
    truth = occupancy_from_inside(GRID, SCENE.inside)
    cams, masks = [f.cameras for f in noisy], [list(f.masks) for f in noisy]
    single = max(volume_iou(carve(virtual_cameras(c, M), m, GRID), truth) for c, m, M in zip(cams, masks, true))
    strict, _ = refined_hull(cams, masks, true, grid=GRID)
    robust, _ = refined_hull(cams, masks, true, grid=GRID, max_misses=3)  # 3 of 48 views
    tolerant, _ = refined_hull(cams, masks, true, grid=GRID, tolerance_px=1.0)
    assert volume_iou(robust, truth) > volume_iou(strict, truth) + 0.05  # measured 0.822 vs 0.725
    assert volume_iou(robust, truth) > single + 0.01  # measured 0.822 vs 0.796
    assert strict.sum() <= robust.sum() and strict.sum() <= tolerant.sum()
    assert np.all(robust >= strict) and np.all(tolerant >= strict)


def test_refined_hull_equals_the_per_voxel_carve():
    """The refined hull carves coarse to fine; with noisy silhouettes, tolerance and allowed misses
    (counts that octree cells carry from parent to child) it still equals testing every voxel."""
    from aligner_fixtures import frame, key

    from kinehull_plugins.hull.carving import carve_reference

    _, _, true, _, _, _ = turntable_run(6)
    noisy = [frame(key(M), f"j{k}", jitter=True, seed=50 + k)[0] for k, M in enumerate(true)]
    cams, masks = [f.cameras for f in noisy], [list(f.masks) for f in noisy]
    virtual = [c for cs, M in zip(cams, true) for c in virtual_cameras(cs, M)]
    flat = [m for ms in masks for m in ms]
    for kw in ({}, {"max_misses": 3}, {"max_misses": 2, "tolerance_px": 1.0}):
        occ, _ = refined_hull(cams, masks, true, grid=GRID, **kw)
        assert np.array_equal(occ, carve_reference(virtual, flat, GRID, **kw)), kw

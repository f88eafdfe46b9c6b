"""The hull stage carves coarse to fine by default, with its parameters unchanged."""

import numpy as np
import pytest

from kinehull.artifacts import CameraRig, FrameViews, InMemoryFrames, MultiViewSequence
from kinehull_plugins.hull.carving import Grid, auto_bounds, carve_reference
from kinehull_plugins.hull.plugin import VoxelCarving, VoxelCarvingParams
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec


@pytest.fixture(scope="module")
def sequence():
    cap = StudioCapture(StudioSpec(width=160, height=120, n_cameras=6, frames=2))
    fr = cap.render_clean(0)
    rig = CameraRig(tuple(cap.true_cameras))
    return MultiViewSequence(rig, ["000000"], InMemoryFrames((FrameViews(tuple(fr.images), tuple(fr.masks)),)))


@pytest.mark.parametrize("bounds", [None, ((-0.5, -0.4, 0.0), (0.5, 0.4, 1.9))])
def test_voxel_carving_stage_equals_the_per_voxel_carve(sequence, bounds):
    hull = VoxelCarving(VoxelCarvingParams(resolution=50, bounds=bounds)).run(None, sequence)["hull"]  # type: ignore[arg-type]
    cams, masks = sequence.rig.cameras, sequence.frame(0).masks
    box = auto_bounds(cams, masks) if bounds is None else np.array(bounds)
    grid = Grid.from_bounds(box, 50)
    assert hull.occupancy.any()
    np.testing.assert_array_equal(hull.origin, grid.origin)
    assert np.array_equal(hull.occupancy, carve_reference(cams, masks, grid))

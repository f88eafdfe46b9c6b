"""Coarse-to-fine carving equals the per-voxel carve exactly, in every carving mode."""

from pathlib import Path

import numpy as np
import pytest

from kinehull.geometry.camera import Camera, look_at
from kinehull_plugins.hull.carving import Grid, auto_bounds, carve, carve_reference
from kinehull_plugins.hull.footprint import PassTable, box_pixels
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec

DINO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "multiview" / "middlebury_dinoSparseRing"
# A box that is neither a cube nor a power of two voxels a side, around the studio subject.
BOX = np.array([[-0.55, -0.4, -0.05], [0.6, 0.45, 2.0]])


def studio(distortion: float | None = None):
    cap = StudioCapture(StudioSpec(width=160, height=120, n_cameras=8, frames=2, rig={"distortion": distortion}))
    return cap.true_cameras, cap.render_clean(0).masks


@pytest.fixture(scope="module")
def pinhole():
    return studio()


@pytest.fixture(scope="module")
def distorted():
    return studio(-0.25)


def assert_same(cams, masks, grid, **kw):
    fast, ref = carve(cams, masks, grid, **kw), carve_reference(cams, masks, grid, **kw)
    assert fast.shape == ref.shape == grid.shape and fast.dtype == bool
    assert ref.any() and not ref.all(), kw  # the case carves something and keeps something
    assert np.array_equal(fast, ref), (kw, int((fast != ref).sum()))


@pytest.mark.parametrize("resolution", [37, 64])
@pytest.mark.parametrize("rig", ["pinhole", "distorted"])
def test_equals_dense_carve(rig, resolution, request):
    cams, masks = request.getfixturevalue(rig)
    assert_same(cams, masks, Grid.from_bounds(BOX, resolution))


@pytest.mark.parametrize(
    "kw",
    [
        {"outside_keeps": True},
        {"conservative": True},
        {"tolerance_px": 1.5},
        {"max_misses": 2},
        {"max_misses": 1, "tolerance_px": 0.7, "conservative": True, "outside_keeps": True},
    ],
)
def test_equals_dense_carve_in_every_mode(distorted, kw):
    cams, masks = distorted
    assert_same(cams, masks, Grid.from_bounds(BOX, 48), **kw)


def test_voxels_leaving_the_images_and_behind_the_cameras(pinhole):
    """A box holding the whole rig (as auto_bounds starts with): cells straddle camera planes and
    reach far outside the images."""
    cams, masks = pinhole
    centres = np.stack([c.center for c in cams])
    box = np.stack([centres.min(0) - 0.5, centres.max(0) + 0.5])
    for kw in ({}, {"outside_keeps": True}, {"conservative": True}, {"outside_keeps": True, "max_misses": 3}):
        assert_same(cams, masks, Grid.from_bounds(box, 45), **kw)


@pytest.mark.parametrize(
    "box, resolution, kw",
    [
        ([[-0.5, -0.4, 0.9], [0.5, 0.4, 0.92]], 64, {}),  # two voxels thick
        ([[-0.01, -0.01, 0.9], [0.01, 0.01, 0.92]], 1, {}),  # one voxel
        (BOX, 30, {"max_misses": 7}),  # one camera short of keeping every voxel
    ],
)
def test_degenerate_grids(pinhole, box, resolution, kw):
    cams, masks = pinhole
    grid = Grid.from_bounds(np.array(box), resolution)
    assert np.array_equal(carve(cams, masks, grid, **kw), carve_reference(cams, masks, grid, **kw))


def test_auto_bounds_unchanged(pinhole, monkeypatch):
    cams, masks = pinhole
    fast = auto_bounds(cams, masks)
    monkeypatch.setattr("kinehull_plugins.hull.carving.carve", carve_reference)
    np.testing.assert_array_equal(fast, auto_bounds(cams, masks))


def test_thin_structure_survives(pinhole):
    """Silhouettes that are just the pixels of one line of voxel centres: the coarse cells around
    that line must not be decided empty."""
    cams, _ = pinhole
    grid = Grid.from_bounds(np.array([[-0.5, -0.5, 0.5], [0.5, 0.5, 1.5]]), 100)
    line = grid.origin + np.stack([np.full(60, 37), np.full(60, 52), np.arange(20, 80)], axis=1) * grid.voxel_size
    masks = []
    for c in cams:
        m = np.zeros((c.height, c.width), bool)
        uv = np.rint(c.project(line)).astype(int)
        m[uv[:, 1], uv[:, 0]] = True
        masks.append(m)
    assert_same(cams, masks, grid)
    assert carve(cams, masks, grid)[37, 52, 20:80].all()


def test_box_pixels_hold_every_projection():
    rng = np.random.default_rng(3)
    K = np.array([[300.0, 2.0, 160], [0, 310, 120], [0, 0, 1]])
    R, T = look_at(np.array([2.5, -1.0, 1.2]), np.array([0.0, 0.0, 1.0]))
    cam = Camera("c", 320, 240, K, R, T, np.array([-0.3, 0.08, 0.002, -0.003, 0.01]))
    lo = rng.uniform(-1, 1, (300, 3)) + [0, 0, 1]
    extent = 0.2
    px = box_pixels(cam, lo, extent)
    pts = lo[:, None] + rng.uniform(0, 1, (300, 50, 3)) * extent
    pts[:, :8] = lo[:, None] + np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)]) * extent
    uv = np.rint(cam.project(pts.reshape(-1, 3))).reshape(300, 50, 2)
    assert px.front.all()
    u = np.clip(uv[..., 0], -1, cam.width)
    v = np.clip(uv[..., 1], -1, cam.height)
    assert np.all((u >= px.u0[:, None]) & (u <= px.u1[:, None]) & (v >= px.v0[:, None]) & (v <= px.v1[:, None]))


def test_pass_table_counts():
    rng = np.random.default_rng(4)
    img = rng.random((30, 40)) < 0.3
    for outside in (False, True):
        table = PassTable(img, outside)
        padded = np.pad(img, 1, constant_values=outside)
        u0, v0 = rng.integers(-1, 41, 200), rng.integers(-1, 31, 200)
        u1, v1 = np.minimum(u0 + rng.integers(0, 12, 200), 40), np.minimum(v0 + rng.integers(0, 12, 200), 30)
        n, area = table.count(u0, u1, v0, v1)
        want = [padded[b + 1 : d + 2, a + 1 : c + 2].sum() for a, c, b, d in zip(u0, u1, v0, v1)]
        np.testing.assert_array_equal(n, want)
        np.testing.assert_array_equal(area, (u1 - u0 + 1) * (v1 - v0 + 1))


@pytest.mark.skipif(not DINO.is_dir(), reason=f"{DINO} is absent")
def test_equals_dense_carve_on_the_dino():
    from kinehull_plugins.sources.middlebury import read_middlebury

    cams, _, masks, usable = read_middlebury(DINO)
    cams = [c for c, k in zip(cams, usable) if k]
    masks = masks[np.array(usable)]
    box = np.array([[-0.082, -0.039, -0.078], [0.031, 0.088, 0.035]])
    assert_same(cams, masks, Grid.from_bounds(box, 96))
    assert_same(cams, masks, Grid.from_bounds(box, 40), max_misses=1, tolerance_px=1.0)

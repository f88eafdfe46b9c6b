"""CSPs on analytic scenes: on the surface, with the texture's colour; visibility; variants; bad input."""

import numpy as np
import pytest

from kinehull_plugins.csp import CSPArrays, contour_neighbours, extract_csps, extract_voxel_surface_points, visibility
from kinehull_plugins.studio import analytic as A


@pytest.fixture(scope="module", params=["sphere_scene", "ellipsoid_scene"])
def frame(request):
    sc = getattr(A, request.param)()
    cams = A.ring_cameras(8)
    imgs, masks = sc.views(cams)
    return sc, cams, imgs, masks, extract_csps(cams, imgs, masks, step=2)


def test_csps_lie_on_the_surface(frame):
    sc, cams, imgs, masks, c = frame
    assert len(c) > 800
    d = sc.distance(c.positions) * 1000  # mm; a pixel is ~5.7 mm at the object
    assert np.median(d) < 0.3 and np.percentile(d, 90) < 2.0 and np.percentile(d, 99) < 5.0


def test_csp_colours_match_the_texture(frame):
    sc, cams, imgs, masks, c = frame
    err = np.abs(c.colors - sc.color(c.positions)).max(axis=1)
    assert c.colors.dtype == np.float32 and c.colors.min() >= 0 and c.colors.max() <= 255
    assert np.median(err) < 3.0 and np.percentile(err, 80) < 12.0


def test_csp_fields_and_neighbours(frame):
    sc, cams, imgs, masks, c = frame
    n = len(c)
    assert c.positions.shape == (n, 3) and c.positions.dtype == np.float64
    assert c.camera.dtype == np.int16 and c.contour.dtype == np.int32 and c.contour_index.dtype == np.int32
    assert c.visible.shape == (n, 8) and c.visible[np.arange(n), c.camera].all()  # source always sees it
    assert c.segments.shape[1:] == (2, 3) and c.segment_ray.max() == n - 1
    # Each CSP lies on its own edge's segments.
    d = c.positions[c.segment_ray] - c.segments[:, 0]
    seg = c.segments[:, 1] - c.segments[:, 0]
    t = (d * seg).sum(1) / (seg * seg).sum(1)
    on = np.zeros(n, bool)
    np.logical_or.at(on, c.segment_ray, (t > -1e-6) & (t < 1 + 1e-6))
    assert on.all()
    nb = contour_neighbours(c.camera, c.contour, c.contour_index)
    assert (nb >= 0).all() and np.all(c.camera[nb[:, 0]] == c.camera)


def test_visibility_matches_the_analytic_normal():
    sc = A.sphere_scene()
    cams = A.ring_cameras(8)
    imgs, masks = sc.views(cams)
    rng = np.random.default_rng(3)
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = n[np.abs(n[:, 2]) < 0.6]  # the ring sees the equator band well
    pts = 0.3 * n
    vis = visibility(cams, masks, pts, np.array([[-0.4] * 3, [0.4] * 3]))
    cos = np.stack([((c.center - pts) * n).sum(1) / np.linalg.norm(c.center - pts, axis=1) for c in cams], 1)
    assert not vis[cos < -0.2].any()  # clearly back-facing: never seen
    assert vis[cos > 0.5].mean() > 0.97  # clearly front-facing: seen
    # Occlusion by another object: the far sphere of two, seen through the near one.
    sc2 = A.two_spheres_scene()
    imgs2, masks2 = sc2.views(cams)
    far = np.array([[0.3 - 0.22, -0.1, 0.05]])  # left pole of the right sphere, facing the left sphere
    v2 = visibility(cams, masks2, far, np.array([[-0.6, -0.4, -0.3], [0.6, 0.4, 0.4]]))
    left = sc2.primitives[0]
    for k, cam in enumerate(cams):
        d = cam.center - far[0]
        hit = left.intersect(far[0], (d / np.linalg.norm(d))[None])[0] < np.linalg.norm(d)
        if hit:  # the left sphere is in the way: must be occluded
            assert not v2[0, k], k
    assert not v2[0, 4]  # camera 4 (-x) looks straight through the left sphere


def test_midpoint_and_voxel_variants(frame):
    sc, cams, imgs, masks, c = frame
    mid = extract_csps(cams, imgs, masks, step=4, select="midpoint")
    dv = sc.distance(mid.positions)
    assert np.median(dv) > np.median(sc.distance(c.positions))  # colour matching beats the midpoint
    vox = extract_voxel_surface_points(cams, imgs, masks, resolution=64)
    assert len(vox) > 500 and (vox.camera == -1).all() and vox.segments.shape == (0, 2, 3)
    dvox = sc.distance(vox.positions)
    assert np.median(dvox) < 0.02  # within a voxel or so (voxels ~1.3 cm here)
    err = np.abs(vox.colors - sc.color(vox.positions)).max(axis=1)
    assert np.median(err) < 40


def test_bad_input():
    sc = A.sphere_scene()
    cams = A.ring_cameras(4, width=80, height=60)
    imgs, masks = sc.views(cams)
    empty = masks.copy()
    empty[2] = False
    with pytest.raises(ValueError, match="camera '02'.*empty"):
        extract_csps(cams, imgs, empty)
    with pytest.raises(ValueError, match="camera '01'.*silhouette has shape"):
        extract_csps(cams, imgs, [masks[0], masks[1][:, :-1], masks[2], masks[3]])
    with pytest.raises(ValueError, match="camera '03'.*image has shape"):
        extract_csps(cams, [imgs[0], imgs[1], imgs[2], imgs[3][..., :2]], masks)
    with pytest.raises(ValueError, match="4 cameras but 3 silhouettes"):
        extract_csps(cams, imgs, masks[:3])
    with pytest.raises(ValueError, match="camera '00'.*empty"):
        extract_voxel_surface_points(cams, imgs, np.zeros_like(masks))
    # Silhouettes that share no volume: every edge is empty, the result is empty (not a crash).
    apart = np.zeros_like(masks)
    apart[0, :, :5] = True
    apart[1, :, -5:] = True
    apart[2, :5, :] = True
    apart[3, -5:, :] = True
    out = extract_csps(cams, imgs, apart)
    assert isinstance(out, CSPArrays) and len(out) == 0 and out.visible.shape == (0, 4)

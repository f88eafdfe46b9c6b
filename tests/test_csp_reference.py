"""The compiled extractor against the numpy one it replaced (``csp.pairwise_reference``): same bounding
edges, same CSPs, same visibility and colours, and unchanged accuracy against a studio render's depths."""

import pickle

import numpy as np
import pytest

from kinehull.artifacts.sequence import FrameViews
from kinehull_plugins.csp import bounding_edges, csps_from_edges, extract_csps, visibility
from kinehull_plugins.csp import pairwise_reference as ref
from kinehull_plugins.csp.plugin import FrameExtractor
from kinehull_plugins.csp.surface_points import colour_stats
from kinehull_plugins.studio import analytic as A
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec


def _studio(width, height):
    cap = StudioCapture(StudioSpec(width=width, height=height, n_cameras=8, frames=1))
    fr = cap.render_clean(0)
    return cap.true_cameras, fr.images, fr.masks, fr.depths


def _analytic(name):
    sc = getattr(A, name)()
    cams = A.ring_cameras(8, width=200, height=150)
    imgs, masks = sc.views(cams)
    return cams, imgs, masks, None


@pytest.fixture(scope="module", params=["sphere_scene", "two_spheres_scene", "studio"])
def frame(request):
    return _studio(200, 150) if request.param == "studio" else _analytic(request.param)


@pytest.mark.parametrize("outside_keeps", [False, True])
def test_edges_match_the_pairwise_reference(frame, outside_keeps):
    cams, imgs, masks, _ = frame
    new = bounding_edges(cams, masks, outside_keeps=outside_keeps)
    old = ref.bounding_edges_pairwise_reference(cams, masks, outside_keeps=outside_keeps)
    assert len(new.seg_ray) > 300
    np.testing.assert_array_equal(new.seg_ray, old.seg_ray)
    np.testing.assert_allclose(new.seg_start, old.seg_start, rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.seg_end, old.seg_end, rtol=0, atol=1e-9)


def test_csps_match_the_pairwise_reference(frame):
    cams, imgs, masks, _ = frame
    edges = bounding_edges(cams, masks)
    new = csps_from_edges(cams, imgs, masks, edges)
    old = ref.csps_from_edges_reference(cams, imgs, masks, edges)
    assert len(new) == len(old) > 300
    assert np.abs(new.positions - old.positions).max() < 1e-4  # 0.1 mm (in practice identical)
    np.testing.assert_array_equal(new.visible, old.visible)
    np.testing.assert_allclose(new.colors, old.colors, atol=1e-3)
    np.testing.assert_allclose(new.variance, old.variance, rtol=1e-5, atol=1e-3)


def test_studio_accuracy_against_rendered_depth_is_unchanged():
    cams, imgs, masks, depths = _studio(320, 240)
    edges = bounding_edges(cams, masks)
    centres = np.stack([c.center for c in cams])
    px = edges.samples.inner[edges.nonempty_rays()]

    def along_ray_error(csp):
        # A CSP lies on its source pixel's ray; the render's depth there is the truth (mm).
        lam = np.linalg.norm(csp.positions - centres[csp.camera], axis=1)
        true = depths[csp.camera, px[:, 1], px[:, 0]]
        return np.abs(lam - true)[np.isfinite(true)] * 1000

    new = along_ray_error(csps_from_edges(cams, imgs, masks, edges))
    old = along_ray_error(ref.csps_from_edges_reference(cams, imgs, masks, edges))
    assert np.median(new) <= np.median(old) + 1e-6 and np.percentile(new, 90) <= np.percentile(old, 90) + 1e-6
    assert np.median(new) < 8.0  # sub-pixel: a pixel is ~6 mm here


def test_visibility_and_colours_match_numpy_with_distortion():
    # The compiled projection applies the lens model; check it where Camera.project does.
    sc = A.sphere_scene()
    cams = A.ring_cameras(6, width=160, height=120, distortion=[-0.2, 0.05, 0.001, -0.001, 0.0])
    imgs, masks = sc.views(cams)
    rng = np.random.default_rng(5)
    n = rng.normal(size=(300, 3))
    pts = 0.3 * n / np.linalg.norm(n, axis=1, keepdims=True)
    box = np.array([[-0.4] * 3, [0.4] * 3])
    src = rng.integers(-1, 6, len(pts))
    vis = visibility(cams, masks, pts, box, src)
    np.testing.assert_array_equal(vis, ref._visibility(cams, masks, pts, box, src))
    assert 0.2 < vis.mean() < 0.8
    px = np.stack([rng.integers(0, 160, len(pts)), rng.integers(0, 120, len(pts))], 1)
    col, var = colour_stats(cams, imgs, pts, vis, src, px)
    col_ref, var_ref = ref._colour_stats(cams, imgs, pts, vis, src, px)
    np.testing.assert_array_equal(col, col_ref)
    np.testing.assert_array_equal(var, var_ref)


def test_frame_extractor_sends_little():
    cams, imgs, masks, _ = _analytic("sphere_scene")
    extractor = FrameExtractor(extract_csps, tuple(cams), (("step", 4),))
    assert len(pickle.dumps(extractor)) < 20_000  # what a worker gets per frame besides the frame
    out = extractor(("0000", FrameViews(tuple(imgs), tuple(masks))))
    np.testing.assert_array_equal(out.positions, extract_csps(cams, imgs, masks, step=4).positions)

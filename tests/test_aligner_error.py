"""Residual of Eq. 1-4: shapes, finiteness off-image, Jacobian against finite differences."""

import numpy as np
import pytest
from aligner_fixtures import CAMERAS, SMALL_MOTION, frame, key

from kinehull.geometry.camera import Camera
from kinehull_plugins.aligner import CSPSet, ErrorOptions, FrameImages, align_pair, two_way_error
from kinehull_plugins.aligner.error import projection_jacobian, residuals, sample_table
from kinehull_plugins.aligner.lm import _Problem, robustify


def test_distance_transform_zero_inside_and_grows_outside():
    mask = np.zeros((1, 20, 30), bool)
    mask[0, 5:15, 10:20] = True
    cam = Camera("a", 30, 20, np.eye(3), np.eye(3), np.zeros(3))
    f = FrameImages((cam,), np.zeros((1, 20, 30, 3), np.float32), mask)
    D = f.distance[0]
    assert np.all(D[mask[0]] == 0)
    assert D[10, 22] == pytest.approx(2.5)  # 3 px right of the last inside column, less half a pixel
    assert np.all(D[~mask[0]] >= 0.5)


def test_bilinear_sampling_exact_on_linear_image():
    table = np.zeros((2, 10, 12, 5), np.float32)
    yy, xx = np.mgrid[0:10, 0:12]
    table[1, ..., 0] = 2 * xx + 3 * yy
    uv = np.array([[3.25, 4.5], [0.0, 0.0], [11.0, 9.0], [-5.0, 20.0]])
    val, grad = sample_table(table, np.array([1, 1, 1, 1]), uv)
    np.testing.assert_allclose(val[:3, 0], [2 * 3.25 + 3 * 4.5, 0, 22 + 27], rtol=1e-6)
    np.testing.assert_allclose(grad[0, 0], [2, 3], rtol=1e-6)
    np.testing.assert_allclose(grad[3, 0], [0, 0])  # clamped on both axes: no derivative


def test_projection_jacobian_matches_finite_differences_with_distortion():
    c = CAMERAS[2]
    cam = Camera("d", c.width, c.height, c.K, c.R, c.T, np.array([-0.2, 0.05, 0.001, -0.002, 0.01]))
    X = np.random.default_rng(0).normal([0, 0, 1], 0.3, size=(50, 3))
    uv, J, front = projection_jacobian(cam, X)
    np.testing.assert_allclose(uv, cam.project(X), atol=1e-9)
    eps = 1e-6
    Jn = np.stack([(cam.project(X + e) - cam.project(X - e)) / (2 * eps) for e in np.eye(3) * eps], axis=-1)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-4)
    assert front.all()


def test_analytic_jacobian_matches_numeric():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    prob = _Problem(c1, f1, c2, f2, np.eye(4), ErrorOptions(), "transfer")
    p = np.array([0.01, 0.02, -0.01, 0.01, 0.0, 0.02])
    r, J = robustify(*prob.raw(p, True), "cauchy", 5.0)
    h = 1e-5
    Jn = np.stack([robustify(prob.raw(p + e, False)[0], None, "cauchy", 5.0)[0] for e in np.eye(6) * h], 1)
    Jn = (Jn - np.stack([robustify(prob.raw(p - e, False)[0], None, "cauchy", 5.0)[0] for e in np.eye(6) * h], 1)) / (
        2 * h
    )
    # Bilinear interpolation has kinks at pixel boundaries: agreement is close, not exact.
    assert np.linalg.norm(J - Jn) / np.linalg.norm(Jn) < 0.02


def test_residual_finite_for_points_off_image_and_behind_cameras():
    f1, c1 = frame(key(np.eye(4)), "0")
    pts = np.array([[0, 0, 1.0], [50.0, 0, 1], [0, 0, 500.0], [3.0 * np.cos(0.1), 3.0 * np.sin(0.1), 1.7]])
    pts = np.concatenate([pts, CAMERAS[0].center[None] - 0.5 * (np.array([0, 0, 0.95]) - CAMERAS[0].center)])
    vis = np.ones((len(pts), len(CAMERAS)), bool)
    r, J = residuals(pts, np.full((len(pts), 3), 100.0), vis, f1, ErrorOptions(), np.ones((len(pts), 3, 6)))
    assert np.isfinite(r).all() and np.isfinite(J).all()
    D = r[: len(pts) * 8].reshape(len(pts), 8) / 10.0
    assert D[0].max() < 1.0  # the object's centre is inside every silhouette
    assert D[1].min() > 20  # a point 50 m away is far outside every view (or behind it)
    # Moving a far point further away increases its error: the extension keeps a useful gradient.
    r2, _ = residuals(pts + [[0, 0, 0], [1.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], c1.colors[:5], vis, f1)
    assert r2[8:16].sum() > r[8:16].sum()


def test_two_way_error_minimal_near_truth():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    e_true = two_way_error(SMALL_MOTION, c1, f1, c2, f2)
    assert e_true < two_way_error(np.eye(4), c1, f1, c2, f2) / 10


@pytest.mark.parametrize("n", [0, 5])
def test_too_few_csps_raise_naming_the_frame(n):
    f1, c1 = frame(key(np.eye(4)), "frame-7")
    f2, c2 = frame(key(SMALL_MOTION), "frame-8")
    few = c2.subset(np.arange(n))
    with pytest.raises(ValueError, match=f"frame-8.*only {n} usable"):
        align_pair(c1, f1, few, f2)


def test_all_invisible_csps_raise():
    f1, c1 = frame(key(np.eye(4)), "frame-7")
    f2, c2 = frame(key(SMALL_MOTION), "frame-8")
    blind = CSPSet(c1.positions, c1.colors, np.zeros_like(c1.visible))
    with pytest.raises(ValueError, match="frame-7.*only 0 usable"):
        align_pair(blind, f1, c2, f2)


def test_nan_csps_are_dropped_not_propagated():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    pos = c1.positions.copy()
    pos[::10] = np.nan
    M, info = align_pair(CSPSet(pos, c1.colors, c1.visible), f1, c2, f2)
    assert np.isfinite(M).all() and info.n_csps[0] == np.isfinite(pos).all(1).sum()

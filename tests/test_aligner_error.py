"""Residual of Eq. 1-4: shapes, finiteness off-image, Jacobians against finite differences."""

import numpy as np
import pytest
from aligner_fixtures import CAMERAS, SMALL_MOTION, frame, key

from kinehull.geometry.camera import Camera
from kinehull_plugins.aligner import (
    CSPSet,
    ErrorOptions,
    FrameError,
    FrameImages,
    TwoWayProblem,
    align_pair,
    point_costs,
    two_way_error,
)
from kinehull_plugins.aligner.lm import robustify
from kinehull_plugins.aligner.projection import CameraArrays
from kinehull_plugins.aligner.sampling import bilinear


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
    for tab in (table, table[..., 0]):  # K channels and the one-channel fast path agree
        s = bilinear(tab, np.array([1, 1, 1, 1]), uv)
        np.testing.assert_allclose(s.values[:3, 0], [2 * 3.25 + 3 * 4.5, 0, 22 + 27], rtol=1e-6)
        np.testing.assert_allclose(s.grad[0, 0], [2, 3], rtol=1e-6)
        np.testing.assert_allclose(s.grad[3, 0], [0, 0])  # clamped on both axes: no derivative


def test_projection_jacobian_matches_finite_differences_with_distortion():
    c = CAMERAS[2]
    cam = Camera("d", c.width, c.height, c.K, c.R, c.T, np.array([-0.2, 0.05, 0.001, -0.002, 0.01]))
    rig = CameraArrays.of([cam, c])  # one distorted camera and one pinhole: both Jacobian paths
    X = np.random.default_rng(0).normal([0, 0, 1], 0.3, size=(50, 3))
    proj = rig.project(X)
    eps = 1e-6
    for j, camera in enumerate((cam, c)):
        pairs = np.arange(len(X)) * 2 + j
        np.testing.assert_allclose(proj.uv[pairs], camera.project(X), atol=1e-9)
        du, dv = proj.derivative(pairs)
        Jn = np.stack([(camera.project(X + e) - camera.project(X - e)) / (2 * eps) for e in np.eye(3) * eps], axis=-1)
        np.testing.assert_allclose(np.stack([du, dv], axis=1), Jn, rtol=1e-5, atol=1e-4)
    assert proj.front.all()


def test_analytic_jacobian_matches_numeric():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    prob = TwoWayProblem(c1, f1, c2, f2, np.eye(4), ErrorOptions(), "transfer", compact=False)
    p = np.array([0.01, 0.02, -0.01, 0.01, 0.0, 0.02])
    lin = prob.evaluate(p)
    r, J = robustify(lin.r, lin.J, "cauchy", 5.0)
    h = 1e-5

    def robust(q):
        return robustify(prob.evaluate(q, False).r, None, "cauchy", 5.0)[0]

    Jn = np.stack([(robust(p + e) - robust(p - e)) / (2 * h) for e in np.eye(6) * h], 1)
    # Bilinear interpolation has kinks at pixel boundaries: agreement is close, not exact.
    assert np.linalg.norm(J - Jn) / np.linalg.norm(Jn) < 0.02
    # The compact layout (rows inside the silhouette left out) gives the same normal equations.
    lin_c = TwoWayProblem(c1, f1, c2, f2, np.eye(4), ErrorOptions(), "transfer").evaluate(p)
    assert len(lin_c.r) < len(lin.r)
    np.testing.assert_allclose(lin_c.r @ lin_c.r, lin.r @ lin.r, rtol=1e-12)
    np.testing.assert_allclose(lin_c.J.T @ lin_c.J, lin.J.T @ lin.J, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(lin_c.J.T @ lin_c.r, lin.J.T @ lin.r, rtol=1e-9, atol=1e-6)


def test_rows_left_out_are_exactly_zero():
    """The error model drops (point, camera) pairs inside the silhouette: their residual is 0."""
    f1, c1 = frame(key(np.eye(4)), "0")
    err = FrameError(f1, c1.colors, c1.visible, ErrorOptions(use_color=False))
    moved = c1.positions + [0.01, 0, 0]
    res = err.residuals(moved)
    D = np.stack(
        [f1.distance[j][tuple(np.rint(cam.project(moved)[:, ::-1]).astype(int).T)] for j, cam in enumerate(CAMERAS)], 1
    )
    kept = np.zeros_like(D, bool)
    kept[res.point, res.camera] = True
    assert np.all(D[~kept] == 0) and res.n_silhouette == len(res.r)
    costs = point_costs(res, len(c1))
    assert costs.shape == (len(c1),) and np.isclose(costs.sum(), res.r @ res.r)


def test_residual_finite_for_points_off_image_and_behind_cameras():
    f1, c1 = frame(key(np.eye(4)), "0")
    pts = np.array([[0, 0, 1.0], [50.0, 0, 1], [0, 0, 500.0], [3.0 * np.cos(0.1), 3.0 * np.sin(0.1), 1.7]])
    pts = np.concatenate([pts, CAMERAS[0].center[None] - 0.5 * (np.array([0, 0, 0.95]) - CAMERAS[0].center)])
    vis = np.ones((len(pts), len(CAMERAS)), bool)
    err = FrameError(f1, np.full((len(pts), 3), 100.0), vis)
    res = err.residuals(pts)
    assert np.isfinite(res.r).all() and np.isfinite(res.grad).all()
    D = np.zeros((len(pts), 8))
    sil = slice(0, res.n_silhouette)
    D[res.point[sil], res.camera[sil]] = res.r[sil] / 10.0
    assert D[0].max() < 1.0  # the object's centre is inside every silhouette
    assert D[1].min() > 20  # a point 50 m away is far outside every view (or behind it)
    # Moving a far point further away increases its error: the extension keeps a useful gradient.
    res2 = err.residuals(pts + [[0, 0, 0], [1.0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], False)
    assert point_costs(res2, len(pts))[1] > point_costs(res, len(pts))[1]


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


def test_spread_subset_takes_every_part_of_the_set():
    f1, c1 = frame(key(np.eye(4)), "0")
    sub = c1.spread_subset(100)
    assert len(sub) == 100 and c1.spread_subset(10**6) is c1
    np.testing.assert_array_equal(sub.positions[[0, -1]], c1.positions[[0, -1]])  # first and last kept

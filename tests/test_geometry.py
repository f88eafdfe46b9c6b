import cv2
import numpy as np
import pytest

from kinehull.geometry import rigid
from kinehull.geometry.camera import Camera, look_at


@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.3, 0.05, 0.001, -0.002, 0.0]), np.array([0.2, 0, 0, 0, 0])])
def test_projection_matches_opencv_and_rays_invert_it(dist):
    R, T = look_at([3.0, 0.5, 1.2], [0, 0, 1.0])
    cam = Camera("a", 640, 480, np.array([[500.0, 0, 320], [0, 510, 240], [0, 0, 1]]), R, T, dist)
    X = np.random.default_rng(0).normal([0, 0, 1], 0.25, (200, 3))
    ref = cv2.projectPoints(X, cv2.Rodrigues(R)[0], T, cam.K, cam.dist)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-9)
    v, u = np.mgrid[0:480:16, 0:640:16]
    pixels = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    back = cam.project(cam.center + cam.pixel_rays(pixels) * 3.0)
    np.testing.assert_allclose(back, pixels, atol=1e-6)


def test_camera_validates_and_normalises():
    R, T = look_at([0, -3.0, 1.0], [0, 0, 1.0])
    cam = Camera("c", 32, 24, np.eye(3), -0.0 * R + R, T)
    assert not np.signbit(cam.R[cam.R == 0]).any()  # -0.0 becomes 0.0: text formats drop the sign
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cam.center, [0, -3, 1], atol=1e-12)
    with pytest.raises(ValueError, match="camera 'bad': K has shape"):
        Camera("bad", 32, 24, np.eye(2), R, T)
    behind = cam.project(np.array([[0, -5.0, 1.0]]))
    assert np.isnan(behind).all()


def test_rigid_helpers_round_trip():
    p = np.array([0.3, -0.2, 0.1, 0.5, -0.4, 0.2])
    M = rigid.from_params(p)
    np.testing.assert_allclose(rigid.to_params(M), p, atol=1e-12)
    np.testing.assert_allclose(rigid.invert(M) @ M, np.eye(4), atol=1e-12)
    rot, trans = rigid.motion_error(M, M)
    assert rot == pytest.approx(0, abs=1e-6) and trans == pytest.approx(0)
    rot, _ = rigid.motion_error(rigid.from_params(np.array([0, 0, np.radians(10), 0, 0, 0])), np.eye(4))
    assert rot == pytest.approx(10)

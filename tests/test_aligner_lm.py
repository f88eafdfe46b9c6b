"""align_pair accuracy on the analytic scene: noise-free, noisy, variants."""

import numpy as np
import pytest
from aligner_fixtures import SMALL_MOTION, frame, key

from kinehull.geometry import rigid
from kinehull_plugins.aligner import AlignOptions, align_pair
from kinehull_plugins.aligner.lm import LMSettings, levenberg_marquardt


def _err(M, M_true):
    rot, trans = rigid.motion_error(M, M_true)
    return float(rot), float(trans) * 1000


def test_small_motion_recovered_noise_free():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    M, info = align_pair(c1, f1, c2, f2)
    rot, mm = _err(M, SMALL_MOTION)
    # 4523a9a (scipy MINPACK, all rows, no CSP subsets) gave 0.031 deg, 0.084 mm here.
    assert rot < 0.06 and mm < 0.3, (rot, mm, info)
    assert info.success and info.cost < info.initial_cost
    # The coarse level's CSP subset only speeds things up: all CSPs at every level agree.
    M_all, _ = align_pair(c1, f1, c2, f2, options=AlignOptions(coarse_points=0))
    assert max(_err(M, M_all)) < 0.05


def test_small_motion_recovered_with_jitter_and_noise():
    f1, c1 = frame(key(np.eye(4)), "0", noise=5.0, jitter=True, seed=3)
    f2, c2 = frame(key(SMALL_MOTION), "1", noise=5.0, jitter=True, seed=4)
    M, info = align_pair(c1, f1, c2, f2)
    rot, mm = _err(M, SMALL_MOTION)
    assert rot < 0.2 and mm < 2.5, (rot, mm, info)  # 4523a9a: 0.095 deg, 1.2 mm


def test_inverse_direction_gives_inverse_motion():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    M12, _ = align_pair(c1, f1, c2, f2)
    M21, _ = align_pair(c2, f2, c1, f1)
    rot, mm = _err(M12 @ M21, np.eye(4))
    assert rot < 0.1 and mm < 1.0


@pytest.mark.parametrize(
    "variant", [{"error": "silhouette"}, {"jacobian": "numeric", "levels": 1}, {"coarse_points": 0, "loss": "huber"}]
)
def test_variants_converge(variant):
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    init = rigid.from_params(rigid.to_params(SMALL_MOTION) * 0.7)
    M, _ = align_pair(c1, f1, c2, f2, init=init, options=AlignOptions(**variant))
    rot, mm = _err(M, SMALL_MOTION)
    assert rot < 0.5 and mm < 5.0, (variant, rot, mm)


def test_identity_when_frames_equal():
    f1, c1 = frame(key(np.eye(4)), "0")
    M, _ = align_pair(c1, f1, c1, f1, options=AlignOptions(levels=1))
    rot, mm = _err(M, np.eye(4))
    assert rot < 0.05 and mm < 0.5


def test_levenberg_marquardt_fits_a_known_curve():
    """The hand LM on normal equations finds the exact parameters of y = a exp(b t) + c."""
    t = np.linspace(0, 2, 40)
    truth = np.array([2.0, -1.3, 0.5])

    def fun(x):
        e = np.exp(x[1] * t)
        r = x[0] * e + x[2] - (truth[0] * np.exp(truth[1] * t) + truth[2])
        return r, np.stack([e, x[0] * t * e, np.ones_like(t)], axis=1)

    res = levenberg_marquardt(fun, np.array([1.0, 0.0, 0.0]), LMSettings(max_iters=100, f_tol=1e-12, x_tol=1e-12))
    np.testing.assert_allclose(res.x, truth, atol=1e-6)
    assert res.converged and res.cost < 1e-12 < res.initial_cost

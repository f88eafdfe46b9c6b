"""Eq. 5-6 on the analytic scene: a CSP's error under the true motion is small, under a wrong one
large, and Eq. 7 between the two sends (nearly) every CSP to the true one."""

from __future__ import annotations

import numpy as np
from aligner_fixtures import SMALL_MOTION, frame, key

from kinehull.geometry.rigid import apply
from kinehull_plugins.aligner import FrameError
from kinehull_plugins.aligner.visibility import pair_weights
from kinehull_plugins.segmentation import classify, motion_point_errors, part_point_errors, sequence_point_errors


def test_errors_under_the_true_and_a_wrong_motion():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, _ = frame(key(SMALL_MOTION), "1")
    true = motion_point_errors(c1, f1, f2, SMALL_MOTION)
    wrong = motion_point_errors(c1, f1, f2, np.eye(4))  # the scene moved ~4 deg, ~4 cm
    # measured: median 15 against 4000, 90th percentile 47 against 12000
    assert np.median(true) < 50 and np.median(wrong) > 1000
    both = part_point_errors(c1, f1, f2, np.stack([SMALL_MOTION, np.eye(4)]))
    np.testing.assert_array_equal(both, np.stack([true, wrong]))
    lab = classify(both, tau=10.0)
    # measured: 98.2% to the true motion, 1.8% to the wrong one (points that hardly move)
    assert (lab == 0).mean() > 0.97 and (lab == 1).mean() < 0.03
    # the per-point errors are the aligner's error model, split by point
    w = pair_weights(c1, f1, f2, SMALL_MOTION, 1.5, "transfer")
    r = FrameError(f2, c1.colors, w).residuals(apply(SMALL_MOTION, c1.positions), gradient=False).r
    np.testing.assert_allclose(true.sum(), np.sum(r**2), rtol=1e-12)


def test_unusable_csps_get_nan_and_sequences_take_the_median_over_frames():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    bad = c1.subset(np.arange(20))
    bad.positions[3] = np.nan
    e = motion_point_errors(bad, f1, f2, SMALL_MOTION)
    assert np.isnan(e[3]) and np.isfinite(np.delete(e, 3)).all()
    poses = np.stack([np.eye(4), SMALL_MOTION])
    per_frame = sequence_point_errors([c1, c2], [f1, f2], poses)
    np.testing.assert_array_equal(per_frame[0], motion_point_errors(c1, f1, f2, SMALL_MOTION))
    assert len(per_frame[1]) == len(c2) and np.median(per_frame[1]) < 50

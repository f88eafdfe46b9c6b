"""align_sequence on a turntable-like motion of the analytic scene."""

import numpy as np
import pytest
from aligner_fixtures import SMALL_MOTION, frame, key, turntable_run

from kinehull_plugins.aligner import align_sequence
from kinehull_plugins.evaluation import motion_errors


def test_turntable_sequence_chain_refine_within_target():
    frames, csps, true, poses, infos, calls = turntable_run(6)
    np.testing.assert_allclose(poses[0], np.eye(4))
    rot, mm = motion_errors(poses, true)
    assert rot.max() < 0.2 and mm.max() < 0.8, (rot, mm)  # 4523a9a: 0.146 deg, 0.38 mm
    assert len(infos) == 10
    assert [c[:2] for c in calls] == [(k, 10) for k in range(1, 11)]  # progress once per alignment


def test_reference_in_the_middle_walks_both_ways():
    true = [np.linalg.inv(SMALL_MOTION), np.eye(4), SMALL_MOTION]
    data = [frame(key(M), f"m{k}", seed=30 + k) for k, M in enumerate(true)]
    poses, _ = align_sequence([d[1] for d in data], [d[0] for d in data], reference=1, strategy="chain")
    rot, mm = motion_errors(poses, np.stack(true))
    assert rot.max() < 0.3 and mm.max() < 3.0, (rot, mm)


def test_bad_frame_named_in_error():
    data = [frame(key(np.eye(4)), "a"), frame(key(SMALL_MOTION), "b")]
    empty = data[1][1].subset(np.arange(3))
    with pytest.raises(ValueError, match="frame b"):
        align_sequence([data[0][1], empty], [data[0][0], data[1][0]])
    with pytest.raises(ValueError, match="strategy"):
        align_sequence([data[0][1]], [data[0][0]], strategy="nope")

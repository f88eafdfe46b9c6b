"""The EM's repair step: a frame's pose as its neighbours predict it (segmentation/neighbour_poses.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import to_matrix
from kinehull_plugins.segmentation.neighbour_poses import neighbour_poses, pose_gaps


def turning(F: int, deg_per_frame: float, pivot: np.ndarray) -> np.ndarray:
    """(F, 4, 4) a part turning steadily about an axis through ``pivot`` (3,), a metre from the origin."""
    R = Rotation.from_rotvec(np.outer(np.radians(deg_per_frame) * np.arange(F), [0.3, 0.4, 0.866])).as_matrix()
    return np.stack([to_matrix(r, pivot - r @ pivot) for r in R])


def test_a_steady_turn_is_predicted_and_a_wrong_frame_stands_out():
    pivot, centre = np.array([1.0, 0.5, 1.2]), np.array([1.1, 0.5, 1.1])  # the part 14 cm from its pivot
    poses = turning(8, 30.0, pivot)
    guess = neighbour_poses(poses, centre)
    deg, metres = pose_gaps(poses, guess, centre)
    # Slerp halves the rotation exactly; the centroid's chord misses its arc by r (1 - cos 30) = 1.9 cm.
    assert deg.max() < 1e-9 and metres[1:-1].max() < 0.02 and metres[[0, -1]].max() < 1e-9
    # About the world origin the same turn would be predicted 7.6 cm off: the reason for the centre.
    assert pose_gaps(poses, neighbour_poses(poses, np.zeros(3)), centre)[1][1:-1].max() > 0.07
    bad = poses.copy()
    bad[4] = turning(5, 50.0, pivot)[4]  # one frame into a wrong basin
    deg, _ = pose_gaps(bad, neighbour_poses(bad, centre), centre)
    assert np.argmax(deg) == 4 and deg[4] > 60 and np.sort(deg)[-4] < 1e-9  # it and its two neighbours

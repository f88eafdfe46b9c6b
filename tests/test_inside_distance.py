"""``hull.silhouette.inside_distance``: the distance to the background on the silhouette's box only."""

import numpy as np

from kinehull_plugins.hull.silhouette import inside_distance, silhouette_distance


def test_inside_distance_equals_the_whole_image_transform():
    """Equal to the full transform of the complement, bit for bit: blobs anywhere (touching the
    image's borders too), speckle, an empty and a full mask."""
    rng = np.random.default_rng(0)
    masks = [np.zeros((20, 30), bool), np.ones((20, 30), bool)]
    for _ in range(60):
        H, W = rng.integers(5, 60, 2)
        m = np.zeros((H, W), bool)
        for _ in range(rng.integers(1, 4)):
            y, x = rng.integers(0, H), rng.integers(0, W)
            h, w = rng.integers(1, 30, 2)
            m[y : y + h, x : x + w] = True
        masks.append(m ^ (rng.random((H, W)) < 0.05))
    for m in masks:
        np.testing.assert_array_equal(inside_distance(m), silhouette_distance(~m))
    assert sum(m[:, 0].any() or m[0].any() for m in masks) > 10  # some touch a border

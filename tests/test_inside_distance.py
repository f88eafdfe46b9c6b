"""The frame's distance tables: ``hull.silhouette.silhouette_distance`` (the compiled exact
transform, ``hull.edt``) and ``inside_distance`` (the distance to the background on the
silhouette's box only)."""

import cv2
import numpy as np
import pytest

from kinehull_plugins.hull.silhouette import inside_distance, silhouette_distance


def silhouette_distance_reference(mask: np.ndarray) -> np.ndarray:
    """``silhouette_distance`` by OpenCV's exact transform (its reference).

    OpenCV's exact transform is not bit-reproducible: the same mask gives two results, call after
    call, a few 1e-6 px apart (opencv-python 5.1), which is enough to move an LM run. The exact
    distance is the root of an integer (dx² + dy²), so squaring and rounding recovers it (the
    error would have to reach 0.25 / d px): the same table every call."""
    d = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    np.multiply(d, d, out=d)
    np.rint(d, out=d)
    return np.sqrt(d, out=d)


def random_masks(seed: int = 0) -> list[np.ndarray]:
    """Blobs anywhere (touching the image's borders too) with speckle, an empty and a full mask."""
    rng = np.random.default_rng(seed)
    masks = [np.zeros((20, 30), bool), np.ones((20, 30), bool)]
    for _ in range(60):
        H, W = rng.integers(5, 60, 2)
        m = np.zeros((H, W), bool)
        for _ in range(rng.integers(1, 4)):
            y, x = rng.integers(0, H), rng.integers(0, W)
            h, w = rng.integers(1, 30, 2)
            m[y : y + h, x : x + w] = True
        masks.append(m ^ (rng.random((H, W)) < 0.05))
    return masks


def test_inside_distance_equals_the_whole_image_transform():
    """Equal to the full transform of the complement, bit for bit."""
    masks = random_masks()
    for m in masks:
        np.testing.assert_array_equal(inside_distance(m), silhouette_distance(~m))
    assert sum(m[:, 0].any() or m[0].any() for m in masks) > 10  # some touch a border


@pytest.mark.filterwarnings("ignore:overflow")  # the reference squares OpenCV's inf for the empty mask
def test_silhouette_distance_equals_opencvs_exact_transform():
    """The compiled transform equals OpenCV's exact one (rounded as the reference does), bit for
    bit, on the random masks, a thin diagonal line and a single pixel in a 320x240 image."""
    masks = random_masks(1)
    line = np.zeros((240, 320), bool)
    line[np.arange(200), np.arange(200) + 50] = True
    dot = np.zeros((240, 320), bool)
    dot[7, 300] = True
    for m in [*masks, line, dot]:
        np.testing.assert_array_equal(silhouette_distance(m), silhouette_distance_reference(m))
    assert np.isinf(silhouette_distance(masks[0])).all() and not silhouette_distance(masks[1]).any()

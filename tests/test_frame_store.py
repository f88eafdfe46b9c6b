"""Frame images: uint8 colours give the same alignment as float32, frames are freed without the
cyclic GC, relabelling shares the tables, and ``shared_frames`` builds each frame once."""

from __future__ import annotations

import gc
import weakref

import numpy as np
from aligner_fixtures import CAMERAS, SMALL_MOTION, frame, key

from kinehull.artifacts import CameraRig, InMemoryFrames, MultiViewSequence
from kinehull.artifacts.sequence import FrameViews
from kinehull_plugins.aligner import FrameImages, align_pair, align_sequence
from kinehull_plugins.aligner.frame_store import frame_images, shared_frames


def as_uint8(f: FrameImages) -> FrameImages:
    """``f`` with its (integer-valued) colours stored as uint8."""
    return FrameImages(f.cameras, f.images.astype(np.uint8), f.masks, f.label, keep_uint8=True)


def test_uint8_colours_align_exactly_as_float32():
    (f1, c1), (f2, c2) = frame(key(np.eye(4)), "a"), frame(key(SMALL_MOTION), "b")
    assert f1.images.dtype == np.float32 and np.array_equal(f1.images, np.round(f1.images))
    u1, u2 = as_uint8(f1), as_uint8(f2)
    assert u1.images.dtype == np.uint8 and u1.images.nbytes * 4 == f1.images.nbytes
    for a, b in zip(f1.pyramid(3), u1.pyramid(3)):
        assert np.array_equal(a.images, b.images) and np.array_equal(a.distance, b.distance)
    M_float, info_float = align_pair(c1, f1, c2, f2)
    M_uint8, info_uint8 = align_pair(c1, u1, c2, u2)
    assert np.array_equal(M_float, M_uint8)
    assert info_float.cost == info_uint8.cost and info_float.nfev == info_uint8.nfev
    poses_float, _ = align_sequence([c1, c2, c1], [f1, f2, f1], strategy="to-reference")
    poses_uint8, _ = align_sequence([c1, c2, c1], [u1, u2, u1], strategy="to-reference")
    np.testing.assert_allclose(poses_uint8, poses_float, rtol=0, atol=1e-12)


def test_a_frame_and_its_pyramid_are_freed_without_the_cyclic_gc():
    f = as_uint8(frame(key(np.eye(4)), "a")[0])
    f.pyramid(2)
    alive = weakref.ref(f)
    gc.disable()
    try:
        del f
        assert alive() is None  # a frame holding itself lived until the next full collection
    finally:
        gc.enable()


def test_relabelling_shares_the_tables_and_the_pyramid():
    f = frame(key(np.eye(4)), "a")[0]
    coarse = f.pyramid(2)[1]
    g = f.with_label("renamed")
    assert g.label == "renamed" and f.label == "a"
    assert g.distance is f.distance and g.inside_distance is f.inside_distance and g.images is f.images
    g_coarse = g.pyramid(2)[1]
    assert g_coarse.label == "renamed" and g_coarse.distance is coarse.distance


RIG = CameraRig(CAMERAS)


def sequence(images: np.ndarray, masks: np.ndarray) -> MultiViewSequence:
    """A sequence of F frames of (F, C, H, W, 3) uint8 images and (F, C, H, W) masks, in memory, on RIG."""
    views = tuple(FrameViews(tuple(i), tuple(m)) for i, m in zip(images, masks))
    return MultiViewSequence(RIG, [f"{k:06d}" for k in range(len(views))], InMemoryFrames(views))


def test_shared_frames_builds_each_frame_once_within_the_scope():
    frames = [frame(key(M), str(k))[0] for k, M in enumerate([np.eye(4), SMALL_MOTION])]
    images = np.stack([f.images.astype(np.uint8) for f in frames])
    masks = np.stack([f.masks for f in frames])
    seq = sequence(images, masks)
    assert frame_images(seq, 1) is not frame_images(seq, 1)  # no scope: built per call
    with shared_frames():
        first = frame_images(seq, 1)
        assert first.images.dtype == np.uint8 and first.label == "000001"
        assert frame_images(seq, 1) is first
        with shared_frames():  # nested: the same frames
            assert frame_images(seq, 1) is first
        # The EM's repair aligns sub-sequences of the same frames (``frames_subset``'s kind).
        sub = MultiViewSequence(seq.rig, ["000001", "000000"], InMemoryFrames((seq.frame(1), seq.frame(0))))
        assert frame_images(sub, 0) is first
        # The same pixels reloaded (other FrameViews objects, as after a sequence's cache evicted
        # them): still the same frame.
        reloaded = sequence(images.copy(), masks.copy())
        assert frame_images(reloaded, 1) is first
        # A sequence of the same rig and names with other pixels gets its own.
        changed = sequence(255 - images, masks)
        assert frame_images(changed, 1) is not first
        assert np.array_equal(frame_images(changed, 1).images, 255 - images[1])
    assert frame_images(seq, 1) is not first


def test_the_distance_tables_are_the_same_every_call():
    """OpenCV's exact transform alternates between two results a few 1e-6 px apart; the tables
    are exact (the root of dx² + dy²) and equal call after call."""
    from scipy import ndimage

    from kinehull_plugins.hull.silhouette import silhouette_distance

    yy, xx = np.mgrid[:60, :80]
    mask = (xx - 40.3) ** 2 + (yy - 29.6) ** 2 < 15.2**2
    tables = [silhouette_distance(mask) for _ in range(6)]
    assert all(np.array_equal(t, tables[0]) for t in tables)
    np.testing.assert_array_equal(tables[0], ndimage.distance_transform_edt(~mask).astype(np.float32))

"""Segmentation artifact, Eq. 7 classification and the dominant-motion thresholds (fast, analytic)."""

from __future__ import annotations

import numpy as np
import pytest

from kinehull.artifacts import ARTIFACT_TYPES, Segmentation, SurfacePoints
from kinehull.artifacts import segmentation as seg_module
from kinehull.artifacts.codec import decode, encode
from kinehull_plugins.segmentation import (
    DOMINANT,
    NEITHER,
    OTHER,
    Thresholds,
    UnimodalError,
    classify,
    csp_true_labels,
    dominant_split,
    error_thresholds,
    split_by_error,
    typical_outside_px,
)


def points(counts: list[int], seed: int = 0) -> SurfacePoints:
    rng = np.random.default_rng(seed)
    frames = []
    for n in counts:
        frames.append(
            {
                "positions": rng.normal(size=(n, 3)),
                "colors": rng.uniform(0, 255, (n, 3)).astype(np.float32),
                "camera": np.zeros(n, np.int16),
                "contour": np.zeros(n, np.int32),
                "contour_index": np.arange(n, dtype=np.int32),
                "visible": np.ones((n, 2), bool),
                "variance": np.zeros(n, np.float32),
                "segments": np.zeros((0, 2, 3)),
                "segment_ray": np.zeros(0, np.int32),
            }
        )
    return SurfacePoints(tuple(frames), tuple(f"f{k}" for k in range(len(counts))), ("a", "b"))


def test_neither_is_one_value_in_artifact_and_math():
    assert seg_module.NEITHER == NEITHER == -1


def test_round_trip_is_exact_and_registered():
    pts = points([5, 3, 0])
    labels = [np.array([0, 1, -1, 1, 0]), np.array([1, 1, 1], np.int8), np.zeros(0, np.int64)]
    seg = Segmentation.for_points(pts, labels, ("body", "arm"))
    assert ARTIFACT_TYPES["Segmentation"] is Segmentation
    records = [decode(encode(m, a)) for m, a in seg.to_records()]
    back = Segmentation.from_records(records)
    assert back.same_as(seg)
    assert all(lab.dtype == np.int16 for lab in back.labels)
    np.testing.assert_array_equal(back.labels[0], labels[0])
    np.testing.assert_array_equal(back.positions[1], pts.frames[1]["positions"])
    assert back.part_names == ("body", "arm") and back.frame_names == ("f0", "f1", "f2")
    np.testing.assert_array_equal(seg.counts(), [[2, 2, 1], [0, 3, 0], [0, 0, 0]])
    assert "2 part(s) over 3 frames, 8 points" in seg.summary() and "neither 12%" in seg.summary()
    back.check_points(pts)


def test_validation_against_the_points():
    pts = points([4, 2])
    with pytest.raises(ValueError, match="frame 'f1': 3 labels for 2 surface points"):
        Segmentation.for_points(pts, [np.zeros(4, int), np.zeros(3, int)], ("a", "b"))
    with pytest.raises(ValueError, match="1 frames of labels for surface points of 2 frames"):
        Segmentation.for_points(pts, [np.zeros(4, int)], ("a", "b"))
    with pytest.raises(ValueError, match=r"labels outside -1\.\.1"):
        Segmentation.for_points(pts, [np.array([0, 1, 2, 0]), np.zeros(2, int)], ("a", "b"))
    with pytest.raises(ValueError, match="expected \\(N,\\) integers"):
        Segmentation.for_points(pts, [np.zeros(4), np.zeros(2)], ("a", "b"))
    with pytest.raises(ValueError, match="distinct part names"):
        Segmentation.for_points(pts, [np.zeros(4, int), np.zeros(2, int)], ("a", "a"))
    seg = Segmentation.for_points(pts, [np.zeros(4, int), np.zeros(2, int)], ("a", "b"))
    with pytest.raises(ValueError, match="frame 'f0': 4 labels for 5 surface points"):
        seg.check_points(points([5, 2]))
    with pytest.raises(ValueError, match="positions differ"):
        seg.check_points(points([4, 2], seed=1))
    with pytest.raises(ValueError, match="positions are \\(3, 3\\) for 4 labels"):
        Segmentation((np.zeros(4, int),), (np.zeros((3, 3)),), ("a",), ("f0",))


def test_check_warns_of_an_empty_part_and_a_large_neither_share():
    pts = points([4, 4])
    seg = Segmentation.for_points(pts, [np.array([0, 0, 0, -1]), np.array([0, -1, -1, -1])], ("a", "b"))
    warnings = seg.check()
    assert warnings == [
        "part 'b' has no points in any frame",
        "more than 50% of the points are in no part in frame(s) f1 (75%)",
    ]
    assert Segmentation.for_points(pts, [np.array([0, 1, 0, 1])] * 2, ("a", "b")).check() == []


def test_colors_grey_for_neither():
    seg = Segmentation.for_points(points([3]), [np.array([0, 1, -1])], ("a", "b"))
    c = seg.colors(0)
    assert c.dtype == np.uint8 and len({tuple(x) for x in c}) == 3 and tuple(c[2]) == (150, 150, 150)


def test_eq7_margin_and_ratio_on_an_analytic_case():
    # Three parts, five points: a clear win, a win by less than the margin, a tie, a win of part 2,
    # and a point with a NaN error.
    E = np.array(
        [
            [1.0, 10.0, 5.0, 30.0, 1.0],
            [9.0, 10.5, 5.0, 30.0, np.nan],
            [8.0, 20.0, 7.0, 2.0, 3.0],
        ]
    )
    np.testing.assert_array_equal(classify(E, tau=1.0), [0, NEITHER, NEITHER, 2, NEITHER])
    np.testing.assert_array_equal(classify(E, tau=0.4), [0, 0, NEITHER, 2, NEITHER])  # 10 < 10.5 - 0.4
    np.testing.assert_array_equal(classify(E, tau=0.5, rule="ratio"), [0, NEITHER, NEITHER, 2, NEITHER])
    np.testing.assert_array_equal(classify(E[:1], tau=1.0), [0, 0, 0, 0, 0])
    assert classify(E, 1.0).dtype == np.int16
    with pytest.raises(ValueError, match="0 < tau < 1"):
        classify(E, tau=2.0, rule="ratio")
    with pytest.raises(ValueError, match="rule must be one of"):
        classify(E, tau=1.0, rule="vote")


def test_mad_thresholds_split_a_bimodal_sample_and_refuse_a_unimodal_one():
    rng = np.random.default_rng(3)
    small = 10 ** rng.normal(1.0, 0.3, 900) - 1  # the dominant part: log-normal errors around 10
    large = 10 ** rng.normal(4.0, 0.3, 100) - 1  # the other part: around 10^4
    th = error_thresholds(np.concatenate([small, large]))
    assert 10 < th.dominant < th.other < 1000
    labels, th2 = dominant_split([small[:500], np.concatenate([small[500:], large])])
    assert th2 == th
    both = np.concatenate(labels)
    assert (both[:900] == OTHER).sum() == 0 and (both[900:] == OTHER).mean() == 1.0
    assert (both[:900] == DOMINANT).mean() > 0.95
    with pytest.raises(UnimodalError, match="nothing seems to move differently"):
        dominant_split([small])
    with pytest.raises(UnimodalError, match="no spread"):
        error_thresholds(np.ones(10))


def test_the_typical_silhouette_error_in_pixels():
    # alpha 100, 4 cameras: an error of 100 * 4 * 3^2 is 3 px outside each silhouette
    errors = [np.array([0.0, 3600.0, 3600.0]), np.array([3600.0, np.nan])]
    assert typical_outside_px(errors, 100.0, 4) == pytest.approx(3.0)
    assert typical_outside_px([np.zeros(5)], 100.0, 4) == 0.0
    assert np.isnan(typical_outside_px([np.array([np.nan])], 100.0, 4))


def test_quantile_thresholds_and_the_band_between():
    e = np.arange(101.0)
    th = error_thresholds(e, "quantile", 0.5, 0.8)
    assert th == Thresholds(50.0, 80.0)
    lab = split_by_error(np.array([0.0, 50.0, 60.0, 80.0, np.nan]), th)
    np.testing.assert_array_equal(lab, [DOMINANT, DOMINANT, NEITHER, OTHER, NEITHER])
    with pytest.raises(ValueError, match="quantiles must lie in"):
        error_thresholds(e, "quantile", 0.5, 2.0)


def test_true_labels_from_the_label_image():
    from kinehull_plugins.studio.analytic import person_cameras

    cam = person_cameras()[0]
    labels = np.full((1, cam.height, cam.width), 255, np.uint8)
    labels[0, 50:60, 40:50] = 3
    X = cam.center + cam.pixel_rays(np.array([[45.0, 55.0], [50.0, 55.0], [10.0, 10.0]])) * 2.0
    np.testing.assert_array_equal(csp_true_labels(X, np.array([0, 0, 0]), [cam], labels, 255), [3, 3, -1])


def test_draws_the_points_coloured_by_part(tmp_path):
    import rerun as rr

    seg = Segmentation.for_points(points([3, 2]), [np.array([0, 1, -1]), np.array([1, 1])], ("a", "b"))
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "s.rrd"))
    seg.log_rerun(rec, "seg")
    rec.flush()
    rec.disconnect()
    summary = rr.chunk.RrdReader(str(tmp_path / "s.rrd")).stream().collect().summary()
    assert "Points3D:colors" in summary and "Points3D:positions" in summary

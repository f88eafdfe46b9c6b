"""Colour-consistent CSPs (``bounding-edge``'s ``max_colour_rms``): under silhouette noise the CSPs
whose cameras disagree on their colour are the ones off the surface."""

from __future__ import annotations

import numpy as np
from studio_csps import studio_csps

from kinehull.artifacts import SurfacePoints
from kinehull_plugins.csp import CSPArrays
from kinehull_plugins.csp.plugin import consistent_colours
from kinehull_plugins.evaluation.articulated_plugin import true_csp_parts


def test_the_filter_keeps_the_colours_two_cameras_confirm():
    n = 4
    variance = np.array([4.0, 100.0, 100.5, np.inf], np.float32)  # the last seen by one camera
    frame = CSPArrays(
        positions=np.arange(3 * n, dtype=float).reshape(n, 3),
        colors=np.zeros((n, 3), np.float32),
        camera=np.zeros(n, np.int16),
        contour=np.zeros(n, np.int32),
        contour_index=np.arange(n, dtype=np.int32),
        visible=np.ones((n, 2), bool),
        variance=variance,
        segments=np.arange(n * 6, dtype=float).reshape(n, 2, 3),
        segment_ray=np.arange(n, dtype=np.int32),
    )
    points = SurfacePoints.from_objects([frame], ["000000"], ["a", "b"])
    kept, dropped = consistent_colours(points, 10.0)  # variance 100 allowed, 100.5 not
    f = kept.frames[0]
    assert f["variance"].tolist() == [4.0, 100.0] and dropped == 0.5
    assert f["segment_ray"].tolist() == [0, 1]  # a dropped CSP's bounding edge goes with it
    np.testing.assert_array_equal(f["segments"], frame.segments[:2])


def test_under_boundary_jitter_the_dropped_csps_are_mostly_off_the_body(registry, tmp_path):
    """320x240, one frame of the right-shoulder exercise, 1 px boundary jitter: 16 % of the CSPs lie
    off every part (their boundary pixel is outside the true silhouette). At the pipelines' 60 grey
    levels the filter drops 16 % of all, 38 % of them off the body against 11 % of those it keeps
    (measured)."""
    source = dict(motion="exercise:right_shoulder", frames=1, light="none", seed=3, noise={"boundary_jitter_px": 1.0})
    points, _, gt = studio_csps(registry, tmp_path / "all", source)
    kept, _, _ = studio_csps(registry, tmp_path / "kept", source, {"max_colour_rms": 60.0})
    off = true_csp_parts(gt, points)[0] < 0
    keep = ~(points.frames[0]["variance"] > 60.0**2)
    assert off.mean() > 0.1 and off[~keep].mean() > 3 * off[keep].mean(), (off.mean(), off[~keep].mean())
    assert 0.1 < 1 - keep.mean() < 0.3
    assert kept.counts() == consistent_colours(points, 60.0)[0].counts() == [int(keep.sum())]


def test_a_threshold_that_would_drop_most_csps_keeps_them_all_and_says_so(registry, tmp_path):
    from kinehull.pipeline import build_pipeline
    from kinehull.runner import run_pipeline

    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": {"frames": 1, "width": 96, "height": 72}},
            "csp": {
                "kind": "csp",
                "plugin": "bounding-edge",
                "inputs": {"sequence": "source.sequence"},
                "params": {"max_colour_rms": 0.5},
            },
        }
    }
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    assert any("max_colour_rms = 0.5 would drop" in w and "all are kept" in w for w in r.nodes["csp"].warnings)
    raw["nodes"]["csp"]["params"] = {}
    unfiltered = run_pipeline(build_pipeline(raw, registry), tmp_path / "all", registry, log=lambda s: None)
    assert r.output("csp", "points").counts() == unfiltered.output("csp", "points").counts()

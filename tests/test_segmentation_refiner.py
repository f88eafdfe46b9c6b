"""The SCR / TCR rules on small arrays, and the ``refiner/scr-tcr`` stage on a studio exercise with
the true part motions, scored against the studio's part labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from studio_csps import studio_csps
from test_segmentation_studio import SOURCE, pipeline, scores

from kinehull.artifacts import GroundTruth, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.pipeline import build_pipeline
from kinehull.registry import Registry
from kinehull.runner import run_pipeline
from kinehull.stage import Context
from kinehull_plugins.csp.contours import contour_neighbours
from kinehull_plugins.evaluation.articulated import part_map, segmentation_scores
from kinehull_plugins.evaluation.articulated_plugin import true_csp_parts
from kinehull_plugins.segmentation import NEITHER
from kinehull_plugins.segmentation.refiner import (
    ScrTcr,
    ScrTcrParams,
    direction_labels,
    frame_inputs,
    partner_frames,
)
from kinehull_plugins.segmentation.rules import apply_rules, contour_window, spatial_coherency, temporal_consistency
from kinehull_plugins.studio.truth import StudioTruth

N = NEITHER


def ring(n: int) -> np.ndarray:
    """(n, 2) neighbours of n points in order on one closed contour."""
    return contour_neighbours(np.zeros(n, int), np.zeros(n, int), np.arange(n))


def test_an_isolated_label_on_a_contour_becomes_neither():
    lab = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 0])
    # the lone 1 at 3 and its neighbours 2 and 4, and the run ends 5..9 (cyclic: 9 sits beside 0)
    want = np.array([0, 0, N, N, N, N, N, 1, N, N])
    np.testing.assert_array_equal(spatial_coherency(lab, ring(10)), want)
    assert spatial_coherency(lab, ring(10)).dtype == np.int16


def test_scr_with_one_agreeing_neighbour_keeps_run_ends_but_not_lone_labels():
    lab = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 0])
    # the lone 1 at 3 still goes; the ends of runs (2, 4, 5, 6, 8, 9) keep theirs
    want = np.array([0, 0, 0, N, 0, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(spatial_coherency(lab, ring(10), agree=1), want)
    lone = contour_neighbours(np.array([0, 1]), np.zeros(2, int), np.zeros(2, int))
    np.testing.assert_array_equal(spatial_coherency(np.array([0, 1]), lone, agree=1), [N, N])
    with pytest.raises(ValueError, match="agree"):
        spatial_coherency(lab, ring(10), agree=3)


def test_contour_window_walks_both_ways_and_never_lists_a_point_twice():
    np.testing.assert_array_equal(contour_window(ring(10), 2)[0], [9, 8, 1, 2])
    np.testing.assert_array_equal(contour_window(ring(10), 1), ring(10))
    # a contour of 4 points and a window of 3: the walk wraps round, each other point listed once
    w = contour_window(ring(4), 3)
    np.testing.assert_array_equal(w[0], [3, 2, 1, -1, -1, -1])
    assert all(set(r[r >= 0]) == set(range(4)) - {i} for i, r in enumerate(w))
    lone = contour_neighbours(np.array([0, 1]), np.zeros(2, int), np.zeros(2, int))
    np.testing.assert_array_equal(contour_window(lone, 2), np.full((2, 4), -1))


def test_a_wider_scr_window_tolerates_scattered_neither_but_not_lone_labels():
    # Eq. 7 under silhouette noise: scattered N in a run of 0s, a run of 1s, and a lone 1
    lab = np.array([0, 0, N, 0, 0, 0, N, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 1, 0, 0])
    paper = spatial_coherency(lab, ring(20))
    np.testing.assert_array_equal(paper, [0, N, N, N, 0, N, N, N, N, N, 1, 1, 1, N, N, 0, N, N, N, 0])
    # 3 of the 4 nearest: the 0s beside one scattered N stay (1, 3, 5); the lone 1 (17) still goes
    wide = spatial_coherency(lab, ring(20), agree=3, window=2)
    np.testing.assert_array_equal(wide, [0, 0, N, 0, N, 0, N, N, N, N, 1, 1, 1, N, N, N, 0, N, 0, 0])
    np.testing.assert_array_equal(spatial_coherency(lab, ring(20), agree=2, window=1), paper)
    with pytest.raises(ValueError, match="agree"):
        spatial_coherency(lab, ring(20), agree=5, window=2)


def test_scr_keeps_uniform_contours_and_drops_points_without_neighbours():
    np.testing.assert_array_equal(spatial_coherency(np.ones(5, int), ring(5)), np.ones(5))
    # two cameras' contours interleaved in row order: neighbours come from the keys, not the rows
    cam = np.array([0, 1, 0, 1, 0, 1])
    nb = contour_neighbours(cam, np.zeros(6, int), np.arange(6))
    np.testing.assert_array_equal(spatial_coherency(np.array([0, 1, 0, 1, 0, 1]), nb), [0, 1, 0, 1, 0, 1])
    lone = contour_neighbours(np.array([0, 1]), np.zeros(2, int), np.zeros(2, int))
    np.testing.assert_array_equal(spatial_coherency(np.array([0, 1]), lone), [N, N])
    with pytest.raises(ValueError, match="neighbours"):
        spatial_coherency(np.zeros(3, int), ring(4))


def test_tcr_keeps_agreeing_labels_only():
    fwd = np.array([0, 1, N, 0, 1])
    bwd = np.array([0, 0, 1, N, 1])
    np.testing.assert_array_equal(temporal_consistency([fwd, bwd]), [0, N, N, N, 1])
    np.testing.assert_array_equal(temporal_consistency([fwd]), fwd)  # an end frame: one direction
    with pytest.raises(ValueError):
        temporal_consistency([])


def test_apply_rules_switches_each_rule():
    fwd = np.array([0, 0, 1, 0, 0, 0])
    bwd = np.array([0, 0, 0, 0, 0, 1])
    nb = ring(6)
    np.testing.assert_array_equal(apply_rules([fwd, bwd], nb, False, False), fwd)
    np.testing.assert_array_equal(apply_rules([fwd, bwd], nb, False, True), [0, 0, N, 0, 0, N])
    np.testing.assert_array_equal(apply_rules([fwd, bwd], nb, True, False), [0, N, N, N, 0, 0])
    np.testing.assert_array_equal(apply_rules([fwd, bwd], nb, True, True), [N, N, N, N, N, N])


# --- the studio shoulder exercise with the true motions ------------------------------------------

MOTION = "exercise:left_shoulder"
#: the dominant part (the rest of the body moves with the torso) and the moving limb
TRUE_PARTS = ("torso", "left_upper_arm")
COMBOS = {"none": (False, False), "SCR": (True, False), "TCR": (False, True), "both": (True, True)}


def capture(registry: Registry, tmp_path: Path) -> tuple[SurfacePoints, MultiViewSequence, RigidMotions]:
    raw = pipeline(MOTION)
    del raw["nodes"]["init"]
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    points, sequence, gt = r.output("csp", "points"), r.output("source", "sequence"), r.output("source", "ground_truth")
    assert isinstance(points, SurfacePoints) and isinstance(sequence, MultiViewSequence)
    assert isinstance(gt, GroundTruth)
    truth = StudioTruth.from_artifact(gt)
    poses = np.stack([truth.relative_motions(p, 0) for p in TRUE_PARTS])
    motions = RigidMotions(
        poses, ("dominant", "other"), tuple(sequence.frame_names), 0, np.full(poses.shape[:2], np.nan)
    )
    return points, sequence, motions


def combo_scores(
    points: SurfacePoints, sequence: MultiViewSequence, motions: RigidMotions, tau: float, rule: str
) -> dict[str, dict[str, float]]:
    csps, frames = frame_inputs(points, sequence)
    directions = direction_labels(csps, frames, motions.poses, tau, rule)
    nbs = [contour_neighbours(f["camera"], f["contour"], f["contour_index"]) for f in points.frames]
    out = {}
    for name, (spatial, temporal) in COMBOS.items():
        labels = [apply_rules(d, nb, spatial, temporal) for d, nb in zip(directions, nbs)]
        out[name] = scores(MOTION, points, Segmentation.for_points(points, labels, motions.part_names))
    return out


def context(tmp_path: Path) -> Context:
    def unused(*args: object) -> None:
        raise AssertionError("not used")

    return Context("refine", tmp_path, unused, lambda *a: None, unused, unused)


def test_the_rules_raise_accuracy_on_the_shoulder_exercise(registry, tmp_path):
    points, sequence, motions = capture(registry, tmp_path)
    s = combo_scores(points, sequence, motions, 10.0, "margin")
    # measured (docs/segmentation.md): right none 0.970, SCR 0.992, TCR 0.986, both 0.996; neither
    # with both rules 0.117
    assert s["both"]["right"] >= max(s["SCR"]["right"], s["TCR"]["right"]) >= s["none"]["right"], s
    assert s["both"]["right"] >= 0.99 and s["none"]["right"] >= 0.95, s
    assert s["both"]["neither"] <= 0.15 and s["both"]["recall"] >= 0.55, s
    assert registry.get("refiner", "scr-tcr") is ScrTcr
    stage = ScrTcr(ScrTcrParams())
    first = stage.run(context(tmp_path), points=points, sequence=sequence, motions=motions)
    seg = first["segmentation"]
    assert isinstance(seg, Segmentation) and first["changes"] is None
    seg.check_points(points)
    assert scores(MOTION, points, seg) == s["both"]
    again = stage.run(context(tmp_path), points=points, sequence=sequence, motions=motions, segmentation=seg)
    ScrTcr.check_outputs(again)
    assert again["segmentation"].same_as(seg) and again["changes"].scalars["labels_changed"] == 0
    flipped = Segmentation.for_points(points, [np.zeros_like(a) for a in seg.labels], seg.part_names)
    ch = stage.run(context(tmp_path), points=points, sequence=sequence, motions=motions, segmentation=flipped)
    assert ch["changes"].scalars["labels_changed"] == sum(int((a != 0).sum()) for a in seg.labels)
    # SCR over a window (joint.toml's 3 a side, 4 of 6): fewer N, accuracy held
    wide = ScrTcr(ScrTcrParams(spatial_window=3, spatial_agree=4)).run(
        context(tmp_path), points=points, sequence=sequence, motions=motions
    )["segmentation"]
    w = scores(MOTION, points, wide)
    assert w["right"] >= 0.99 and w["neither"] < s["both"]["neither"] - 0.02 and w["recall"] > s["both"]["recall"], w


def test_partner_frames_leave_out_a_side_where_the_parts_never_turn_apart():
    angles = np.radians([0, 10, 25, 35, 35, 35])  # the limb turns, then pauses
    poses = np.tile(np.eye(4), (2, len(angles), 1, 1))
    poses[1, :, 0, 0] = poses[1, :, 1, 1] = np.cos(angles)
    poses[1, :, 0, 1], poses[1, :, 1, 0] = -np.sin(angles), np.sin(angles)
    both = partner_frames(poses, 20)
    assert both == [[2], [3, 0], [3, 0], [4, 1], [5, 1], [1]]  # a side short of 20 deg: its frame of most
    assert partner_frames(poses, 20, drop_still_sides=True) == [[2], [3], [0], [1], [1], [1]]
    # a frame where neither side moves enough keeps both (nothing better to go on)
    assert partner_frames(poses, 100, drop_still_sides=True) == partner_frames(poses, 100)
    assert partner_frames(poses, 0, drop_still_sides=True) == [[1], [2, 0], [3, 1], [4, 2], [5, 3], [4]]


def test_dropping_still_sides_halves_neither_on_a_knee_that_pauses(registry, tmp_path):
    # The knee's swing turns near the capture's end: frames 12, 13 and 15-18 have no later frame 20
    # degrees apart (frames 1-3 no earlier one), and with both sides TCR makes many of their CSPs N.
    # Measured (true motions, 160x120): N 22.3 -> 11.4 %, right 99.84 -> 99.50 %, the shank's
    # recall 58 -> 71 %.
    source = {"motion": "exercise:left_knee", "frames": 20, "width": 160, "height": 120, "seed": 1}
    points, sequence, gt = studio_csps(registry, tmp_path / "run", source)
    truth = StudioTruth.from_artifact(gt)
    poses = np.stack([truth.relative_motions(p, 0) for p in ("torso", "left_lower_leg")])
    motions = RigidMotions(poses, ("rest", "shank"), tuple(sequence.frame_names), 0, np.full(poses.shape[:2], np.nan))
    assert partner_frames(poses, 20) != partner_frames(poses, 20, drop_still_sides=True)
    true = true_csp_parts(gt, points)
    parts = part_map(motions.part_names, [("left_knee", 0, 1)])
    out = {}
    for drop in (False, True):
        params = ScrTcrParams(min_relative_deg=20, spatial_window=3, spatial_agree=4, drop_still_sides=drop)
        seg = ScrTcr(params).run(context(tmp_path), points=points, sequence=sequence, motions=motions)["segmentation"]
        out[drop] = segmentation_scores(seg.labels, true, parts, 2)
    assert out[True].neither < out[False].neither - 0.05, out
    assert out[True].right >= 0.99 and out[True].recall[1] > out[False].recall[1] + 0.05, out


def measure() -> None:
    """Print the table of docs/segmentation.md: ``.venv/bin/python tests/test_segmentation_refiner.py``."""
    import tempfile

    from kinehull.registry import load_registry

    points, sequence, motions = capture(load_registry(), Path(tempfile.mkdtemp()))
    print(f"{MOTION} {SOURCE}")
    for rule, tau in (("margin", 10.0), ("margin", 100.0), ("ratio", 0.5)):
        for name, sc in combo_scores(points, sequence, motions, tau, rule).items():
            print(f"{rule} {tau:g} {name}: " + ", ".join(f"{k} {v:.3f}" for k, v in sc.items()), flush=True)


if __name__ == "__main__":
    measure()

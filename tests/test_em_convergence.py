"""The EM loop's convergence (docs/em_convergence.md): a warm-started frame keeps its pose unless the
fit clearly improves it (``keep_share``), and a part too thin in a frame is aligned without that
frame, its pose there predicted from the nearest frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinehull.artifacts import RigidMotions, Segmentation
from kinehull.geometry.rigid import rotvec_matrix, to_matrix
from kinehull.stage import Context, StageError
from kinehull_plugins.segmentation.classify import NEITHER
from kinehull_plugins.segmentation.em import fill_poses, thin_parts
from kinehull_plugins.segmentation.neighbour_poses import pose_gaps

N = NEITHER


def turned(angles_deg: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(F, 4, 4) rotations by ``angles_deg`` about the line through ``centre`` along ``axis``."""
    out = []
    for a in np.radians(angles_deg):
        R = rotvec_matrix(axis / np.linalg.norm(axis) * a)
        out.append(to_matrix(R, centre - R @ centre))
    return np.stack(out)


def context(tmp_path: Path) -> Context:
    def unused(*args: object) -> None:
        raise AssertionError("not used")

    return Context("em", tmp_path, unused, lambda *a: None, unused, unused)


def test_fill_poses_interpolates_between_and_holds_beyond_the_kept_frames():
    centre, axis = np.array([0.2, 0.0, 1.4]), np.array([0.3, 0.0, 1.0])
    truth = turned(np.arange(7) * 12.0, centre, axis)  # a steady turn about a joint through centre
    kept = np.array([0, 1, 4, 5])
    out = fill_poses(truth[kept], kept, 7, centre + 0.1 * axis)  # a point on the axis
    deg, metres = pose_gaps(out[:6], truth[:6], centre)
    assert deg.max() < 1e-9 and metres.max() < 1e-9  # frames 2 and 3: a third and two thirds of the way
    np.testing.assert_allclose(out[6], truth[5], atol=1e-12)  # after the last kept frame: the last kept pose
    np.testing.assert_array_equal(out[kept], truth[kept])


def segmentation(counts: list[list[int]]) -> Segmentation:
    """One frame per row of ``counts`` (part 0, part 1): that many CSPs of each part, and 3 N."""
    labels = [np.repeat([0, 1, N], [a, b, 3]).astype(np.int16) for a, b in counts]
    positions = [np.zeros((len(lab), 3)) for lab in labels]
    return Segmentation(labels, positions, ("body", "arm"), tuple(f"{k:06d}" for k in range(len(counts))))


def test_a_thin_frame_is_named_and_left_out_but_a_thin_reference_is_an_error(tmp_path):
    seg = segmentation([[50, 20], [50, 20], [50, 6], [50, 20], [50, 20], [50, 20]])
    ctx = context(tmp_path)
    thin = thin_parts(ctx, seg, 10, 0, 0, 5)
    np.testing.assert_array_equal(thin, [[False] * 6, [False, False, True, False, False, False]])
    assert ctx.warnings == [
        "iteration 0: part 'arm' has fewer than 10 CSPs in frame(s) 000002 (6): aligned without them, "
        "its pose there predicted from the nearest frames"
    ]
    with pytest.raises(StageError, match=r"iteration 3: part 'arm' has fewer than 10 CSPs in frame\(s\) 000002 \(6\)"):
        thin_parts(ctx, seg, 10, 2, 3, 5)  # frame 2 is the aligner's reference
    with pytest.raises(StageError, match=r"part 'arm' .* 000000 \(6\), 000002 \(6\): too few to align"):
        thin_parts(ctx, segmentation([[50, 6], [50, 20], [50, 6], [50, 20], [50, 20], [50, 20]]), 10, 1, 0, 5)


def test_keep_share_keeps_a_given_pose_that_the_fit_hardly_improves():
    from aligner_fixtures import SMALL_MOTION, frame, key

    from kinehull_plugins.aligner.align import AlignOptions, align_pair
    from kinehull_plugins.evaluation import motion_errors

    (f1, c1), (f2, c2) = frame(key(np.eye(4)), "a"), frame(key(SMALL_MOTION), "b")
    near = rotvec_matrix(np.radians([0.05, 0, 0])) @ SMALL_MOTION[:3, :3]
    nearly = to_matrix(near, SMALL_MOTION[:3, 3])
    keep = AlignOptions(keep_share=0.2)
    M, info = align_pair(c1, f1, c2, f2, init=nearly, options=keep)
    np.testing.assert_array_equal(M, nearly)  # within 0.05 deg: the fit lowers the cost by far less than 20%
    fitted, _ = align_pair(c1, f1, c2, f2, init=nearly)
    assert not np.array_equal(fitted, nearly) and info.rms > 0
    # from 4 degrees and 4 cm off the fit lowers the cost by far more: it is taken
    far, _ = align_pair(c1, f1, c2, f2, init=np.eye(4), options=keep)
    rot, mm = motion_errors(far[None], SMALL_MOTION[None])
    assert rot.max() < 0.3 and mm.max() < 1.0, (rot, mm)


def test_a_part_too_thin_in_a_frame_is_aligned_without_it_and_its_pose_there_predicted(registry, tmp_path):
    """A rigid turntable (6 frames, 160x120) as one part: with frame 3 left out, its pose is the
    one its neighbours predict, within a degree of the truth; the other frames as aligned."""
    from kinehull.artifacts import GroundTruth, MultiViewSequence, SurfacePoints
    from kinehull.pipeline import build_pipeline
    from kinehull.runner import run_pipeline
    from kinehull.stage import Slot
    from kinehull_plugins.evaluation import motion_errors
    from kinehull_plugins.segmentation.em import align_part
    from kinehull_plugins.studio.truth import StudioTruth

    source = {"motion": "turntable:6", "frames": 6, "width": 160, "height": 120, "light": "none"}
    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": source},
            "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
        }
    }
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    points, sequence, gt = r.output("csp", "points"), r.output("source", "sequence"), r.output("source", "ground_truth")
    assert isinstance(points, SurfacePoints) and isinstance(sequence, MultiViewSequence)
    assert isinstance(gt, GroundTruth)
    true = StudioTruth.from_artifact(gt).relative_motions("torso", 0)

    def make(kind: str, slot: Slot):  # type: ignore[no-untyped-def]
        stage = registry.get(kind, slot.plugin)
        return stage(stage.Params.model_validate(slot.params))

    ctx = Context("em", tmp_path, lambda f, xs: [f(x) for x in xs], lambda *a: None, lambda *a: None, make)
    slot = Slot(plugin="temporal-sfs-lm", max_points=400)
    usable = np.array([True, True, True, False, True, True])
    cold = align_part(ctx, make("aligner", slot), slot, points, sequence, None, usable, 3.0)
    rot, mm = motion_errors(cold.poses[0], true)
    assert rot.max() < 1.0 and mm.max() < 10.0, (rot, mm)
    assert np.isnan(cold.residuals[0, 3]) and np.isfinite(cold.residuals[0, [1, 2, 4, 5]]).all()
    assert cold.frame_names == tuple(sequence.frame_names) and cold.reference_frame == 0
    # warm, from the last motion, the reference not the first frame
    slot2 = Slot(plugin="temporal-sfs-lm", max_points=400, reference=2)
    last = RigidMotions(
        (cold.poses[0] @ np.linalg.inv(cold.poses[0, 2]))[None], cold.part_names, cold.frame_names, 2, cold.residuals
    )
    warm = align_part(ctx, make("aligner", slot2), slot2, points, sequence, last, usable, 3.0)
    assert warm.reference_frame == 2 and np.isnan(warm.residuals[0, 3])
    rot, mm = motion_errors(warm.poses[0], true @ np.linalg.inv(true[2]))
    assert rot.max() < 1.0 and mm.max() < 10.0, (rot, mm)

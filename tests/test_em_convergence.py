"""The EM loop's convergence (docs/em_convergence.md): a warm-started frame keeps its pose unless the
fit clearly improves it (``keep_share``), and a part too thin in a frame is aligned without that
frame, its pose there predicted from the nearest frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinehull.artifacts import Metrics, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.geometry.rigid import rotvec_matrix, to_matrix
from kinehull.stage import Context, Port, Slot, Stage, StageError
from kinehull_plugins.segmentation.classify import NEITHER
from kinehull_plugins.segmentation.em import Em, EmParams, fill_poses, thin_parts
from kinehull_plugins.segmentation.neighbour_poses import pose_gaps
from kinehull_plugins.segmentation.refiner import changes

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
    from studio_csps import studio_csps

    from kinehull.stage import Slot
    from kinehull_plugins.evaluation import motion_errors
    from kinehull_plugins.segmentation.em import align_part
    from kinehull_plugins.studio.truth import StudioTruth

    source = {"motion": "turntable:6", "frames": 6, "width": 160, "height": 120, "light": "none"}
    points, sequence, gt = studio_csps(registry, tmp_path / "run", source)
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


class _StillAligner(Stage):
    """Every frame at the identity: the motions never change, whatever the labels."""

    kind = "aligner"
    name = "test-still"
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(RigidMotions, optional=True),
    }
    outputs = {"motions": Port(RigidMotions)}

    def run(self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, motions=None) -> dict:  # type: ignore[no-untyped-def]
        F = len(sequence)
        return {
            "motions": RigidMotions(
                np.tile(np.eye(4), (1, F, 1, 1)), ("p",), tuple(sequence.frame_names), 0, np.zeros((1, F))
            )
        }


class _WarningAligner(_StillAligner):
    """The still aligner, warning about every alignment it makes."""

    name = "test-warn"

    def run(self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, motions=None) -> dict:  # type: ignore[no-untyped-def]
        for _ in range(2):  # the same twice (the aligner, then the repair step's re-alignment): given once
            ctx.warn(f"alignment probably failed in frame 000001 ({len(points.frames[0]['positions'])} CSPs)")
        return super().run(ctx, points, sequence, motions)


class _SwingingRefiner(Stage):
    """Labels every CSP as the segmentation it is given, but flips CSPs 0-2 of frame 0 between the
    parts every call: a 2-cycle whatever the motions."""

    kind = "refiner"
    name = "test-swing"
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(RigidMotions),
        "segmentation": Port(Segmentation, optional=True),
    }
    outputs = {"segmentation": Port(Segmentation), "changes": Port(Metrics, optional=True)}

    def run(self, ctx, points, sequence, motions, segmentation=None) -> dict:  # type: ignore[no-untyped-def]
        labels = [np.array(lab) for lab in segmentation.labels]
        labels[0][:3] = np.where(labels[0][:3] >= 0, 1 - labels[0][:3], NEITHER)
        new = Segmentation.for_points(points, labels, segmentation.part_names)
        return {"segmentation": new, "changes": changes(segmentation, new, points)}


def test_a_csp_swinging_between_the_parts_ends_neither_and_the_loop_at_a_fixed_point(registry, tmp_path):
    from toy_plugins import ToySource, ToySourceParams

    F, n = 5, 40
    sequence = ToySource(ToySourceParams(frames=F)).run(context(tmp_path))["sequence"]
    frame = {
        "positions": np.random.default_rng(0).normal(size=(n, 3)),
        "colors": np.zeros((n, 3), np.float32),
        "camera": np.zeros(n, np.int16),
        "contour": np.zeros(n, np.int32),
        "contour_index": np.arange(n, dtype=np.int32),
        "visible": np.ones((n, len(sequence.rig)), bool),
        "variance": np.zeros(n, np.float32),
        "segments": np.zeros((n, 2, 3)),
        "segment_ray": np.arange(n, dtype=np.int32),
    }
    points = SurfacePoints(
        tuple(dict(frame) for _ in range(F)), tuple(sequence.frame_names), tuple(c.name for c in sequence.rig.cameras)
    )
    first = Segmentation.for_points(points, [np.repeat([0, 1], n // 2).astype(np.int16)] * F, ("body", "arm"))
    stages = {"test-still": _StillAligner, "test-swing": _SwingingRefiner, "test-warn": _WarningAligner}

    def make(kind: str, slot: Slot) -> Stage:
        return stages[slot.plugin](stages[slot.plugin].Params.model_validate(slot.params))

    def em(**params: object) -> tuple[dict, Context]:
        ctx = Context("em", tmp_path, lambda f, xs: [f(x) for x in xs], lambda *a: None, lambda *a: None, make)
        slots = {"aligner": Slot(plugin="test-still"), "refiner": Slot(plugin="test-swing"), "min_points": 3}
        if "aligner" in params:
            slots["aligner"] = params.pop("aligner")
        stage = Em(EmParams(**slots, repair_deg=0, **params))  # type: ignore[arg-type]
        return stage.run(ctx, points=points, sequence=sequence, segmentation=first), ctx

    out, _ = em(max_part_changes=0, cycle_share=0)  # the swing never settles
    assert out["convergence"].scalars["converged"] == 0 and out["convergence"].arrays["changed"].tolist()[-1] == 3
    out, _ = em(max_part_changes=0, cycle_share=0.1)  # the 2-cycle stop: within tolerance, not a fixed point
    assert out["convergence"].scalars["within_tolerance"] == 1 and out["convergence"].scalars["converged"] == 0
    out, ctx = em()  # the defaults (max_part_changes 2, no 2-cycle stop)
    conv = out["convergence"]
    # 3 change part, then back, turning neither: no part changes, a fixed point
    assert conv.arrays["changed"].tolist() == [3, 0] and conv.scalars["converged"] == 1, conv.arrays
    assert conv.arrays["labels_changed"].tolist() == [3, 3]
    lab = out["segmentation"].labels[0]
    assert (lab[:3] == NEITHER).all() and (lab[3:] == first.labels[0][3:]).all()
    assert all((a == b).all() for a, b in zip(out["segmentation"].labels[1:], first.labels[1:]))
    # The aligner's warnings: only the last iteration's, named by iteration and part, and a count of the others
    out, ctx = em(aligner=Slot(plugin="test-warn"), max_part_changes=0, max_iterations=3)
    aligned = [w for w in ctx.warnings if "alignment" in w]
    assert aligned == [
        "iteration 2: part 'body': alignment probably failed in frame 000001 (20 CSPs)",
        "iteration 2: part 'arm': alignment probably failed in frame 000001 (20 CSPs)",
        "4 alignment warning(s) of earlier iterations not shown: they concern motions a later iteration "
        "replaced (each iteration's motions are in the run's record)",
    ], ctx.warnings

"""The EM's repair step: a frame's pose as its neighbours predict it (segmentation/neighbour_poses.py),
and the re-alignment from it that keeps the better fit (``segmentation.em.repair_part``); and a cold
iteration's fit checked against the last iteration's motions the same way (``em.better_of``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.artifacts import CameraRig, FrameViews, InMemoryFrames, MultiViewSequence, RigidMotions, SurfacePoints
from kinehull.geometry.rigid import rotation_angle_deg, to_matrix
from kinehull.stage import Context, Params, Port, Slot, Stage
from kinehull_plugins.segmentation.em import better_of, repair_part
from kinehull_plugins.segmentation.neighbour_poses import neighbour_poses, pose_gaps
from kinehull_plugins.studio.rig import ring_rig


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


class FakeParams(Params):
    reference: int = 0


class FakeAligner(Stage):
    """'Aligns' a frame to the truth when started within 20 degrees of it, else stays put with a
    high residual: a wrong basin, as the forearm's aligner meets."""

    kind = "aligner"
    name = "fake"
    Params = FakeParams
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "motions": Port(RigidMotions, optional=True),
    }
    outputs = {"motions": Port(RigidMotions)}
    truth: dict[str, np.ndarray] = {}
    calls: list[list[str]] = []

    def run(self, ctx, points, sequence, motions=None):  # type: ignore[no-untyped-def]
        names = list(sequence.frame_names)
        FakeAligner.calls.append(names)
        true = np.stack([self.truth[n] for n in names])
        off = rotation_angle_deg(np.swapaxes(motions.poses[0, :, :3, :3], 1, 2) @ true[:, :3, :3])
        poses = np.where((off < 20)[:, None, None], true, motions.poses[0])
        res = np.where(off < 20, 1.0, 10.0)[None]
        return {"motions": RigidMotions(poses[None], ("part",), tuple(names), 0, res)}


def fake_capture(names: tuple[str, ...]) -> tuple[SurfacePoints, MultiViewSequence, Context]:
    """A one-camera capture of four CSPs for the fake aligner, which reads none of it, and the EM's
    context making fake aligners."""
    frame = {
        "positions": np.tile([1.1, 0.5, 1.1], (4, 1)),
        "colors": np.zeros((4, 3), np.float32),
        "camera": np.zeros(4, np.int16),
        "contour": np.zeros(4, np.int32),
        "contour_index": np.arange(4, dtype=np.int32),
        "visible": np.ones((4, 1), bool),
        "variance": np.zeros(4, np.float32),
        "segments": np.zeros((4, 2, 3)),
        "segment_ray": np.arange(4, dtype=np.int32),
    }
    points = SurfacePoints(tuple(frame for _ in names), names, ("cam",))
    views = FrameViews((np.zeros((4, 4, 3), np.uint8),), (np.zeros((4, 4), bool),))
    rig = CameraRig(tuple(ring_rig(1, 4, 4)))
    sequence = MultiViewSequence(rig, list(names), InMemoryFrames(tuple(views for _ in names)))
    ctx = Context(
        "em", Path("."), None, lambda *a: None, None, lambda kind, slot: FakeAligner(FakeParams(**slot.params))
    )  # type: ignore[arg-type]
    return points, sequence, ctx


def test_repair_realigns_the_frame_its_neighbours_contradict_and_keeps_the_better_fit():
    F, pivot = 7, np.array([1.0, 0.5, 1.2])
    truth = turning(F, 30.0, pivot)
    names = tuple(f"{t:06d}" for t in range(F))
    FakeAligner.truth, FakeAligner.calls = dict(zip(names, truth)), []
    fitted = truth.copy()
    fitted[3] = turning(5, 60.0, pivot)[4]  # 90 degrees off its truth: a wrong basin
    residuals = np.ones((1, F))
    residuals[0, 3] = 10.0
    motions = RigidMotions(fitted[None], ("part",), names, 0, residuals)
    points, sequence, ctx = fake_capture(names)
    aligner = FakeAligner(FakeParams())
    out = repair_part(ctx, aligner, Slot(plugin="fake"), motions, points, sequence, 3.0)
    np.testing.assert_allclose(out.poses[0], truth, atol=1e-12)
    assert out.residuals[0].tolist() == [1.0] * F
    # the wrong frame and its two neighbours (whose predictions it spoiled) were retried, nothing else
    assert FakeAligner.calls[0] == ["000000", "000002", "000003", "000004"]


def test_a_cold_fit_keeps_per_frame_the_better_of_itself_and_the_last_motions():
    """Frames 3-6 of the cold fit flipped into a wrong basin together (the repair step, which looks
    for a frame its neighbours contradict, would not see it); the last iteration's motions were
    10 degrees off there and lead the aligner back. Frame 1's fresh fit is the right one and stays,
    and the frame too thin to align (5) is not re-aligned."""
    F, pivot = 7, np.array([1.0, 0.5, 1.2])
    truth = turning(F, 30.0, pivot)
    names = tuple(f"{t:06d}" for t in range(F))
    FakeAligner.truth, FakeAligner.calls = dict(zip(names, truth)), []
    flipped = truth @ to_matrix(Rotation.from_rotvec([np.pi, 0, 0]).as_matrix(), np.zeros(3))
    fitted, residuals = truth.copy(), np.ones((1, F))
    fitted[3:], residuals[0, 3:] = flipped[3:], 10.0
    last = truth @ to_matrix(Rotation.from_rotvec(np.radians([0, 10, 0])).as_matrix(), np.zeros(3))
    last[1] = flipped[1]  # where the last motion was the wrong one
    points, sequence, ctx = fake_capture(names)
    usable = np.ones(F, bool)
    usable[5] = False
    out = better_of(
        ctx,
        FakeAligner(FakeParams()),
        Slot(plugin="fake"),
        RigidMotions(fitted[None], ("part",), names, 0, residuals),
        RigidMotions(last[None], ("part",), names, 0, np.ones((1, F))),
        points,
        sequence,
        usable,
    )
    right = [0, 1, 2, 3, 4, 6]
    np.testing.assert_allclose(out.poses[0, right], truth[right], atol=1e-12)
    np.testing.assert_allclose(out.poses[0, 5], flipped[5], atol=1e-12)
    assert out.residuals[0].tolist() == [1.0] * 5 + [10.0, 1.0]
    assert FakeAligner.calls == [["000000", "000001", "000002", "000003", "000004", "000006"]]

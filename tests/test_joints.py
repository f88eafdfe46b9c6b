"""Joint solver (paper §3.3): analytic motions, the studio's exact ground truth, noise, corrupted
frames, the Joints artifact and the joints stages' errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import rerun.chunk
from pydantic import Field
from scipy.spatial.transform import Rotation

from kinehull.artifacts import Joint, Joints, RigidMotions, SurfacePoints
from kinehull.artifacts.codec import decode, encode
from kinehull.artifacts.points import CSP_FIELDS, SEGMENT_FIELDS
from kinehull.hookspec import hookimpl
from kinehull.pipeline import PipelineError, build_pipeline
from kinehull.recording.mcap_store import read_run
from kinehull.registry import load_registry
from kinehull.review import review_text
from kinehull.runner import run_pipeline
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.joints.plugin import JointParams, RobustJointParams, RobustSvdJoint, SvdJoint
from kinehull_plugins.joints.solve import JointFit, JointSolveError, joint_fit, robust_joint_fit
from kinehull_plugins.studio.body import HINGE_NAMES, JOINT_CHILD, JOINT_NAMES, JOINT_PARENT, PART_NAMES
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec

FRAMES = 40


def rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R (F, 3, 3), t (F, 3) -> (F, 4, 4)."""
    M = np.zeros((len(R), 4, 4))
    M[:, :3, :3], M[:, :3, 3], M[:, 3, 3] = R, t, 1.0
    return M


def about(centre: np.ndarray, rotvecs: np.ndarray) -> np.ndarray:
    """(F, 4, 4) rotations by ``rotvecs`` (F, 3) about the point ``centre``: X -> R (X - c) + c."""
    R = Rotation.from_rotvec(rotvecs).as_matrix()
    return rigid(R, centre - R @ centre)


def two_parts(centre: np.ndarray, rel_rotvecs: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Part A moves freely (frame 0 identity); B = A after a rotation about ``centre``: jointed there."""
    rng = np.random.default_rng(seed)
    F = len(rel_rotvecs)
    M_A = rigid(Rotation.from_rotvec(rng.normal(size=(F, 3)) * 0.4).as_matrix(), rng.normal(size=(F, 3)) * 0.3)
    M_A[0] = np.eye(4)
    rel_rotvecs = rel_rotvecs.copy()
    rel_rotvecs[0] = 0
    return M_A, M_A @ about(centre, rel_rotvecs)


def perturbed(M: np.ndarray, rng: np.random.Generator, deg: float, mm: float) -> np.ndarray:
    """Each frame but the first turned by ~deg (RMS angle) and shifted by ~mm (RMS length), seeded."""
    R = Rotation.from_rotvec(rng.normal(size=(len(M), 3)) * np.radians(deg) / np.sqrt(3)).as_matrix()
    out = M.copy()
    out[:, :3, :3] = R @ M[:, :3, :3]
    out[:, :3, 3] += rng.normal(size=(len(M), 3)) * mm / 1000 / np.sqrt(3)
    out[0] = np.eye(4)
    return out


def off_line_mm(fit: JointFit, centre: np.ndarray) -> float:
    """Distance (mm) from the true centre to the fitted point (ball) or the fitted axis line (hinge)."""
    d = fit.centre - centre
    if fit.axis is not None:
        d = d - (d @ fit.axis) * fit.axis
    return float(np.linalg.norm(d) * 1000)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(a @ b), 0, 1))))


# --- analytic ---------------------------------------------------------------------------------


def test_ball_joint_is_found_exactly_and_is_rank_3():
    c = np.array([0.3, -0.2, 1.1])
    rng = np.random.default_rng(1)
    fit = joint_fit(*two_parts(c, rng.normal(size=(12, 3)) * 0.5))
    assert fit.rank == 3 and fit.axis is None and fit.anchor == "none"
    assert np.linalg.norm(fit.centre - c) < 1e-9 and fit.residual_mm < 1e-6


def test_hinge_is_rank_2_with_its_axis_and_the_point_nearest_the_anchor():
    c, axis = np.array([0.3, -0.2, 1.1]), np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    M_A, M_B = two_parts(c, np.outer(np.linspace(0, 1.5, 10), axis))
    anchor = c + 0.07 * axis + np.array([0.02, -0.01, 0.0])
    fit = joint_fit(M_A, M_B, anchor=anchor)
    assert fit.rank == 2 and fit.anchor == "anchor"
    assert fit.singular_values[2] < 1e-12 * fit.singular_values[0]
    assert fit.axis is not None and np.allclose(fit.axis, axis, atol=1e-9)  # the sign: B turns positively about it
    on_line = c + ((anchor - c) @ axis) * axis
    assert np.linalg.norm(fit.centre - on_line) < 1e-9
    plain = joint_fit(M_A, M_B)
    assert plain.anchor == "min-norm" and abs(plain.centre @ axis) < 1e-9  # the line's point nearest the origin
    assert off_line_mm(plain, c) < 1e-6


def test_no_relative_motion_too_few_frames_and_bad_shapes_are_errors():
    c = np.zeros(3)
    M_A, M_B = two_parts(c, np.zeros((8, 3)))
    with pytest.raises(JointSolveError, match="rotate at most"):
        joint_fit(M_A, M_B)
    with pytest.raises(JointSolveError, match="rank < 2"):
        joint_fit(M_A, M_B, min_rotation_deg=0)
    M_A, M_B = two_parts(c, np.full((2, 3), 0.3))
    with pytest.raises(JointSolveError, match="2 frame"):
        joint_fit(M_A, M_B)
    with pytest.raises(JointSolveError, match="F, 4, 4"):
        joint_fit(M_A, M_B[:, :3])
    M_B[1, 0, 0] = np.nan
    with pytest.raises(JointSolveError, match="NaN"):
        joint_fit(M_A, M_B)


# --- the studio's exact ground truth ------------------------------------------------------------


def studio_exercise(joint: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """True relative motions of the joint's parent and child over ``exercise:<joint>`` (reference 0),
    the joint's true centre (3,) and its hinge axis (3,) or None, in the reference frame."""
    j = JOINT_NAMES.index(joint)
    truth = StudioCapture(StudioSpec(motion=f"exercise:{joint}", frames=FRAMES)).truth()
    M_A, M_B = (truth.relative_motions(q) for q in (JOINT_PARENT[j], JOINT_CHILD[j]))
    axis = truth.hinge_axes[0, HINGE_NAMES.index(joint)] if joint in HINGE_NAMES else None
    return M_A, M_B, truth.joint_centres[0, j], axis


@pytest.fixture(scope="module")
def exercises() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]]:
    return {name: studio_exercise(name) for name in JOINT_NAMES}


@pytest.mark.parametrize("joint", JOINT_NAMES)
def test_studio_joints_from_exact_motions(exercises, joint):
    M_A, M_B, centre, axis = exercises[joint]
    fit = joint_fit(M_A, M_B, anchor=centre + np.array([0.01, 0.02, -0.01]))
    assert off_line_mm(fit, centre) < 1.0
    if axis is None:
        assert fit.rank == 3
        assert np.linalg.norm(fit.centre - centre) * 1000 < 1.0
    else:
        assert fit.rank == 2 and fit.axis is not None
        assert angle_deg(fit.axis, axis) < 0.5


@pytest.mark.parametrize("joint", JOINT_NAMES)
def test_studio_joints_with_noisy_motions(exercises, joint):
    """0.2 deg and 1 mm RMS per frame on each part's motion (seeded): measured over 20 seeds at most
    2.2 mm off for the balls, 0.17 deg for the hinge axes (docs/joints.md)."""
    M_A, M_B, centre, axis = exercises[joint]
    rng = np.random.default_rng([7, JOINT_NAMES.index(joint)])
    fit = joint_fit(perturbed(M_A, rng, 0.2, 1.0), perturbed(M_B, rng, 0.2, 1.0), anchor=centre)
    assert fit.rank == (3 if axis is None else 2)
    assert off_line_mm(fit, centre) < 4.0
    if axis is not None:
        assert fit.axis is not None and angle_deg(fit.axis, axis) < 0.5


@pytest.mark.parametrize("joint", ["left_shoulder", "left_elbow", "right_knee"])
def test_robust_variant_survives_a_fifth_of_the_frames_corrupted(exercises, joint):
    M_A, M_B, centre, axis = exercises[joint]
    rng = np.random.default_rng(3)
    M_A, M_B = perturbed(M_A, rng, 0.2, 1.0), perturbed(M_B, rng, 0.2, 1.0)
    bad = rng.choice(np.arange(1, FRAMES), FRAMES // 5, replace=False)
    M_B[bad] = (
        rigid(
            Rotation.from_rotvec(rng.normal(size=(len(bad), 3)) * 0.3).as_matrix(),
            rng.normal(size=(len(bad), 3)) * 0.05,
        )
        @ M_B[bad]
    )
    plain = joint_fit(M_A, M_B, anchor=centre)
    robust = robust_joint_fit(M_A, M_B, anchor=centre, seed=0)
    assert off_line_mm(plain, centre) > 20.0
    assert off_line_mm(robust, centre) < 3.0
    assert robust.rank == (3 if axis is None else 2)
    assert sorted(np.flatnonzero(robust.weights <= 0.5)) == sorted(bad)
    assert robust.residual_mm < 10.0 < plain.residual_mm


@pytest.mark.parametrize(("joint", "deg"), [("left_elbow", 15), ("right_knee", 20)])
def test_robust_variant_discounts_frames_swung_off_the_hinge_about_the_joint(exercises, joint, deg):
    """Frames whose child turns far off the hinge *about the joint itself*, among frames with the
    EM's few degrees and centimetres of error, keep their Eq. 8 mismatch within what the position
    weights accept (the noisy elbow at full flexion: 32 degrees off with the elbow 3 cm off); the
    swing weights discount them. Without those the axis tilts (elbow) or the hinge looks a ball (knee)."""
    M_A, M_B, centre, axis = exercises[joint]
    rng = np.random.default_rng(4)
    M_A, M_B = perturbed(M_A, rng, 0.2, 1.0), perturbed(M_B, rng, 2.0, 10.0)
    bad = np.array([9, 10, 11, 12, 13])
    across = np.cross(axis, rng.normal(size=3))
    swing = about(centre, np.tile(across / np.linalg.norm(across) * np.radians(deg), (len(bad), 1)))
    M_B[bad] = M_B[bad] @ swing  # turned about the joint in the reference frame: it still carries it
    before = robust_joint_fit(M_A, M_B, anchor=centre, rank_tol=0.15, swing_scale_deg=0, seed=0)
    after = robust_joint_fit(M_A, M_B, anchor=centre, rank_tol=0.15, seed=0)
    assert before.rank == 3 or angle_deg(before.axis, axis) > 2.0  # type: ignore[arg-type]
    assert after.rank == 2 and after.axis is not None and angle_deg(after.axis, axis) < 1.0
    assert set(bad) <= set(np.flatnonzero(after.weights <= 0.5))


def test_robust_variant_is_deterministic_and_matches_the_plain_one_on_clean_data(exercises):
    M_A, M_B, centre, _ = exercises["left_shoulder"]
    a, b = robust_joint_fit(M_A, M_B, seed=5), robust_joint_fit(M_A, M_B, seed=5)
    assert np.array_equal(a.centre, b.centre)
    assert np.linalg.norm(a.centre - joint_fit(M_A, M_B).centre) < 1e-9


# --- the artifact -------------------------------------------------------------------------------


def sample_joints() -> Joints:
    ball = Joint("left_shoulder", 0, 1, np.array([-0.2, 0.0, 1.4]), None, 0.4, 3, np.array([3.0, 2.0, 1.0]))
    hinge = Joint(
        "left_elbow",
        1,
        2,
        np.array([-0.28, 0.01, 1.1]),
        np.array([0.0, 0.6, 0.8]),
        25.0,
        2,
        np.array([3.0, 2.5, 1e-9]),
        "min-norm",
        "left_upper_arm",
        "left_lower_arm",
    )
    return Joints((ball, hinge))


def test_joints_round_trip_exactly_and_summarise():
    j = sample_joints()
    back = Joints.from_records([decode(encode(*r)) for r in j.to_records()])  # as from run.mcap
    assert back.same_as(j)
    assert back["left_shoulder"].axis is None and back["left_elbow"].child_name == "left_lower_arm"
    assert np.array_equal(back["left_elbow"].axis, j["left_elbow"].axis)
    assert j.summary() == "2 joint(s): left_shoulder (ball, 0.4 mm), left_elbow (hinge, 25 mm)"
    warnings = j.check()
    assert len(warnings) == 2 and "25.0 mm RMS" in warnings[0] and "min-norm" in warnings[1]
    assert Joints(()).summary() == "no joints" and Joints.from_records(list(Joints(()).to_records())).same_as(
        Joints(())
    )


def test_joints_draw_centres_and_hinge_axes(tmp_path: Path):
    rec = rr.RecordingStream("test")
    rec.save(str(tmp_path / "j.rrd"))
    sample_joints().log_rerun(rec, "joints")
    rec.flush()
    rec.disconnect()
    summary = rerun.chunk.RrdReader(str(tmp_path / "j.rrd")).stream().collect().summary()
    assert "Points3D" in summary and "LineStrips3D" in summary


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"centre": np.array([0.0, np.nan, 0.0])}, "centre"),
        ({"centre": np.zeros(2)}, "centre"),
        ({"child": 0}, "distinct"),
        ({"parent": 1.5}, "ints"),
        ({"rank": 1}, "rank"),
        ({"axis": np.array([0.0, 0.0, 2.0]), "rank": 2, "anchor": "anchor"}, "unit"),
        ({"rank": 2, "anchor": "anchor"}, "needs its axis"),
        ({"axis": np.array([0.0, 0.0, 1.0]), "rank": 2}, "how its point"),
        ({"axis": np.array([0.0, 0.0, 1.0])}, "no axis"),
        ({"singular_values": np.array([1.0, 2.0, 0.0])}, "descending"),
        ({"residual_mm": -1.0}, "residual"),
        ({"anchor": "guess"}, "anchor"),
    ],
)
def test_joint_validation(change, message):
    args = dict(
        name="j",
        parent=0,
        child=1,
        centre=np.zeros(3),
        axis=None,
        residual_mm=0.0,
        rank=3,
        singular_values=np.array([2.0, 1.0, 0.5]),
    )
    with pytest.raises(ValueError, match=message):
        Joint(**{**args, **change})  # type: ignore[arg-type]


def test_joint_names_are_unique():
    j = sample_joints().joints[0]
    with pytest.raises(ValueError, match="repeat"):
        Joints((j, j))


# --- the stages ---------------------------------------------------------------------------------


def context(tmp_path: Path) -> Context:
    def unused(*args: object) -> None:
        raise AssertionError("not used")

    return Context("elbow", tmp_path, unused, lambda *a: None, unused, unused)


def motions_of(*parts: np.ndarray) -> RigidMotions:
    P, F = len(parts), len(parts[0])
    names = tuple(f"part{i}" for i in range(P))
    return RigidMotions(np.stack(parts), names, tuple(map(str, range(F))), 0, np.full((P, F), np.nan))


@pytest.mark.parametrize("stage", [SvdJoint, RobustSvdJoint])
def test_stages_find_the_studio_elbow(exercises, tmp_path, stage):
    M_A, M_B, centre, axis = exercises["left_elbow"]
    params = (RobustJointParams if stage is RobustSvdJoint else JointParams)(
        parent=1, child=2, joint="left_elbow", anchor=tuple(centre + 0.01)
    )
    out = stage(params).run(context(tmp_path), motions=motions_of(np.tile(np.eye(4), (FRAMES, 1, 1)), M_A, M_B))
    j = out["joints"]["left_elbow"]
    assert j.rank == 2 and j.anchor == "anchor" and (j.parent_name, j.child_name) == ("part1", "part2")
    on_line = centre + (0.01 * np.ones(3) @ j.axis) * j.axis  # the true line's point nearest the anchor
    assert np.linalg.norm(j.centre - on_line) * 1000 < 1.0 and angle_deg(j.axis, axis) < 0.5
    assert out["joints"].check() == []


def test_robust_stage_names_the_outlier_frames(exercises, tmp_path):
    M_A, M_B, centre, _ = exercises["left_shoulder"]
    M_B = M_B.copy()
    M_B[[5, 9], :3, 3] += 0.1
    ctx = context(tmp_path)
    RobustSvdJoint(RobustJointParams(joint="left_shoulder")).run(ctx, motions=motions_of(M_A, M_B))
    assert ctx.warnings == [
        "joint 'left_shoulder': 2 frame(s) counted at a tenth of the weight or less as outliers "
        "(position, or swing off the hinge): 5, 9"
    ]


def test_stage_errors_name_the_joint_and_parts(exercises, tmp_path):
    M_A, M_B, _, _ = exercises["left_elbow"]
    stage = SvdJoint(JointParams(joint="elbow"))
    with pytest.raises(StageError, match="1 part"):
        stage.run(context(tmp_path), motions=motions_of(M_A))
    with pytest.raises(StageError, match="distinct parts of 0..1"):
        SvdJoint(JointParams(parent=0, child=2)).run(context(tmp_path), motions=motions_of(M_A, M_B))
    with pytest.raises(StageError, match="'part0' and 'part1'.*rotate at most"):
        stage.run(context(tmp_path), motions=motions_of(M_A, M_A))
    with pytest.raises(StageError, match="'part0' and 'part1'.*2 frame"):
        stage.run(context(tmp_path), motions=motions_of(M_A[:2], M_B[:2]))


def studio_points(joint: str, frames: int = 20) -> tuple[RigidMotions, SurfacePoints, np.ndarray]:
    """The exercise's true motions of (parent, child), surface points of the whole body sampled
    afresh in every frame (no point recurs) and the joint's true centre."""
    j = JOINT_NAMES.index(joint)
    capture = StudioCapture(StudioSpec(motion=f"exercise:{joint}", frames=frames))
    truth = capture.truth()
    P = truth.part_poses
    subject = capture.subject
    per_frame = []
    for t in range(frames):
        pts = np.concatenate(
            [subject.sample_surface(q, 400, seed=16 * t + q)[0] @ P[t, q, :3, :3].T + P[t, q, :3, 3] for q in range(9)]
        )
        fields = {
            k: np.zeros((len(pts), *(1 if s == "C" else s for s in shape)), dtype)
            for k, (dtype, shape) in CSP_FIELDS.items()
        }
        fields["positions"] = pts
        fields |= {k: np.zeros((0, *shape), dtype) for k, (dtype, shape) in SEGMENT_FIELDS.items()}
        per_frame.append(fields)
    names = tuple(f"{k:06d}" for k in range(frames))
    points = SurfacePoints(tuple(per_frame), names, ("cam0",))
    M = np.stack([truth.relative_motions(q) for q in (JOINT_PARENT[j], JOINT_CHILD[j])])
    motions = RigidMotions(M, ("parent", "child"), names, 0, np.full((2, frames), np.nan))
    return motions, points, truth.joint_centres[0, j]


def test_the_hinge_point_comes_from_the_moving_parts_surface_points(tmp_path):
    """The child's CSP centroid fixes the knee along its axis (1.5 mm measured); the midpoint with
    the parent's (which moves with the whole body in an exercise) is 51 mm off."""
    motions, points, centre = studio_points("left_knee")
    out = SvdJoint(JointParams(joint="knee")).run(context(tmp_path), motions=motions, points=points)
    knee = out["joints"]["knee"]
    assert knee.anchor == "csp-centroids" and np.linalg.norm(knee.centre - centre) * 1000 < 3.0
    mid = SvdJoint(JointParams(anchor_from="midpoint")).run(context(tmp_path), motions=motions, points=points)
    assert np.linalg.norm(mid["joints"]["joint"].centre - centre) * 1000 > 30.0
    ctx = context(tmp_path)
    lost = SvdJoint(JointParams(anchor_tol_m=1e-9)).run(ctx, motions=motions, points=points)
    assert lost["joints"]["joint"].anchor == "min-norm" and "min-norm" in ctx.warnings[0]
    with pytest.raises(StageError, match="19 frames of points for 20"):
        short = SurfacePoints(points.frames[:19], points.frame_names[:19], points.camera_names)
        SvdJoint(JointParams()).run(context(tmp_path), motions=motions, points=short)


def test_labelled_points_go_back_to_the_reference_frame():
    from kinehull_plugins.joints.anchor import labelled_points

    rng = np.random.default_rng(3)
    X = rng.normal(size=(6, 3))
    M = np.stack(two_parts(np.array([0.1, 0.2, 0.3]), rng.normal(size=(4, 3))))  # (2, 4, 4, 4)
    frames = [X @ M[1, t, :3, :3].T + M[1, t, :3, 3] for t in range(4)]
    labels = [np.array([1, 1, 0, 1, -1, 1])] * 4
    back = labelled_points(frames, labels, M, 1)
    np.testing.assert_allclose(back, np.tile(X[[0, 1, 3, 5]], (4, 1)), atol=1e-12)
    assert labelled_points(frames, labels, M, 0).shape == (4, 3)


def test_a_segmentation_gives_the_hinge_point_from_every_frame(tmp_path):
    """With the parts' labels of every frame's points, the anchor is the child's centroid over all
    frames (in the reference frame), not only over the reference CSPs that part_labels decides."""
    from kinehull.artifacts import Segmentation

    motions, points, centre = studio_points("left_elbow")
    child = PART_NAMES.index("left_lower_arm")
    # studio_points samples up to 400 points of each of the 9 parts in part order
    subject = StudioCapture(StudioSpec(motion="exercise:left_elbow", frames=20)).subject
    labels = [
        np.concatenate(
            [np.full(len(subject.sample_surface(q, 400, seed=16 * t + q)[0]), int(q == child)) for q in range(9)]
        )
        for t in range(len(points))
    ]
    seg = Segmentation.for_points(points, labels, ("parent", "child"))
    out = SvdJoint(JointParams()).run(context(tmp_path), motions=motions, points=points, segmentation=seg)
    elbow = out["joints"]["joint"]
    # 0.03 mm from the true centre; from the reference CSPs alone (part_labels) 8.8 mm
    assert elbow.anchor == "csp-centroids" and np.linalg.norm(elbow.centre - centre) * 1000 < 1.0, elbow.centre
    ctx = context(tmp_path)
    none = Segmentation.for_points(points, [np.zeros_like(a) for a in labels], ("parent", "child"))
    fell_back = SvdJoint(JointParams()).run(ctx, motions=motions, points=points, segmentation=none)
    assert "labels no CSP" in ctx.warnings[0] and fell_back["joints"]["joint"].anchor == "csp-centroids"


def test_a_joints_node_wires_into_a_pipeline(registry):
    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": {"motion": "exercise:left_elbow"}},
            "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
            "align": {
                "kind": "aligner",
                "plugin": "temporal-sfs-lm",
                "inputs": {"points": "csp.points", "sequence": "source.sequence"},
            },
            "elbow": {
                "kind": "joints",
                "plugin": "robust-svd",
                "inputs": {"motions": "align.motions", "points": "csp.points"},
                "params": {"parent": 0, "child": 1, "joint": "left_elbow", "rank_tol": 0.03},
            },
        }
    }
    build_pipeline(raw, registry)
    raw["nodes"]["elbow"]["params"]["rank_tol"] = 2
    with pytest.raises(PipelineError, match="rank_tol"):
        build_pipeline(raw, registry)


class ExerciseParams(Params):
    joint: str = "right_knee"
    frames: int = Field(20, ge=3)


class TrueExerciseMotions(Stage):
    """Test source: the studio exercise's true relative motions of every part (no rendering)."""

    kind = "source"
    name = "test-true-exercise-motions"
    Params = ExerciseParams
    outputs = {"motions": Port(RigidMotions)}

    def run(self, ctx: Context) -> dict:
        p: ExerciseParams = self.params  # type: ignore[assignment]
        truth = StudioCapture(StudioSpec(motion=f"exercise:{p.joint}", frames=p.frames)).truth()
        M = np.stack([truth.relative_motions(q) for q in range(len(truth.part_names))])
        names = tuple(f"{k:06d}" for k in range(p.frames))
        return {"motions": RigidMotions(M, PART_NAMES, names, 0, np.full(M.shape[:2], np.nan))}


class _TestStages:
    @hookimpl
    def kinehull_register_stages(self, register):  # type: ignore[no-untyped-def]
        register(TrueExerciseMotions)


def test_a_run_records_and_draws_the_joints_and_review_shows_them(tmp_path):
    registry = load_registry((_TestStages(),))
    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "test-true-exercise-motions", "params": {"joint": "right_knee"}},
            "knee": {
                "kind": "joints",
                "plugin": "robust-svd",
                "inputs": {"motions": "source.motions"},
                "params": {"parent": 7, "child": 8, "joint": "right_knee"},
            },
        }
    }
    result = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    knee = result.output("knee", "joints")
    assert isinstance(knee, Joints) and knee["right_knee"].is_hinge
    assert knee["right_knee"].child_name == "right_lower_leg"
    back = read_run(tmp_path / "run" / "run.mcap").output("knee", "joints")
    assert back.same_as(knee)
    text = review_text(tmp_path / "run")
    assert "1 joint(s): right_knee (hinge" in text and "min-norm" in text  # no anchor: warned
    summary = rerun.chunk.RrdReader(str(tmp_path / "run" / "run.rrd")).stream().collect().summary()
    assert "/knee/joints/centres" in summary and "/knee/joints/hinge_axes" in summary

"""The ``model/from-exercises`` composite stage: the articulated body model of an acquisition (§3.4).

Per exercise: CSPs -> initial two-part segmentation -> EM -> the joint, in that capture's reference
frame; the exercise's still CSPs aligned rigidly to the reference capture's first frame bring its
joint and its moving CSPs there; the reference CSPs, labelled by the exercises' moving subtrees,
become the model's parts (``assemble``).
"""

from __future__ import annotations

import time

import numpy as np
from pydantic import Field

from kinehull.artifacts import (
    Acquisition,
    BodyModel,
    InMemoryFrames,
    Joint,
    Joints,
    Metrics,
    MultiViewSequence,
    Segmentation,
    SurfacePoints,
)
from kinehull.artifacts.acquisition import Capture
from kinehull.artifacts.body_model import UNKNOWN_LIGHT
from kinehull.geometry.rigid import apply, invert, to_reference
from kinehull.stage import Context, Params, Port, Slot, Stage, StageError
from kinehull_plugins.joints.anchor import centre_on_axis
from kinehull_plugins.model.assemble import (
    ExerciseResult,
    assemble,
    flexion_sign,
    informative_frames,
    pose_subtree,
    subtree_labels,
    transform_exercise,
)
from kinehull_plugins.segmentation.inputs import frames_subset
from kinehull_plugins.studio.acquisition import REFERENCE
from kinehull_plugins.studio.body import BODY_SHAPE, HINGE_NAMES, JOINT_CHILD, JOINT_NAMES, JOINT_PARENT, PART_NAMES
from kinehull_plugins.studio.truth import recorded_light

STILL, MOVING = 0, 1  # the initializer's parts: the dominant (still body) and the other (the limb)


class FromExercisesParams(Params):
    csp: Slot = Field(Slot(plugin="bounding-edge"), description="CSPs of every capture")
    initializer: Slot = Field(Slot(plugin="dominant-motion"), description="two parts per exercise: still, moving")
    # The spatial rule over 3 contour neighbours a side, as joint.toml: on the 20-frame body model
    # the noisy elbow axes 6.6/4.9 -> 3.8/4.4 deg, upper arms -1.2 -> -0.4 cm, clean joints 1.8 -> 1.5 mm
    # (docs/body_model.md).
    segmentation: Slot = Field(
        Slot(
            plugin="em", refiner={"plugin": "scr-tcr", "spatial_window": 3, "spatial_agree": 4, "min_relative_deg": 20}
        ),
        description="EM on each exercise from the initial two parts",
    )
    # EM's motions leave a hinge's s3/s1 above the solver's exact-motion default, and a few frames
    # of them are off: robust, as joint.toml.
    joints: Slot = Field(
        Slot(plugin="robust-svd", rank_tol=0.15), description="the exercise's joint from the two parts' motions"
    )
    # The reference's moving limb lies outside the exercise's silhouettes by design: fewer of its
    # CSPs land inside than in a rigid sequence, so the aligner's agreement warning starts lower.
    aligner: Slot = Field(
        Slot(plugin="temporal-sfs-lm", strategy="to-reference", min_agreement=0.8),
        description="aligns an exercise's still CSPs to the reference capture's first frame",
    )
    near_m: float = Field(
        0.05, gt=0, description="a reference CSP farther than this from an exercise's CSPs is not its"
    )
    reference_frames: int = Field(
        1,
        ge=1,
        description="reference frames whose CSPs make the model, aligned to the first (the subject holds still)",
    )
    keep_share: float = Field(
        0.25,
        ge=0,
        le=1,
        description="an exercise's frames whose initial moving part has fewer CSPs than this share of its "
        "median are left out of EM (the limb at its reference pose: no joint information there)",
    )
    hinge_radius_m: float = Field(
        0.03, ge=0, description="a hinge's centre: middle of the reference CSPs this near its axis (0: the fit's)"
    )
    root_between: tuple[str, str] = Field(
        ("left_hip", "right_hip"), description="the root part's origin: midpoint of these two joints' centres"
    )


class FromExercises(Stage):
    """Articulated body model from a reference capture and one exercise per joint (paper §3.4)."""

    kind = "model"
    name = "from-exercises"
    Params = FromExercisesParams
    slots = {kind: kind for kind in ("csp", "initializer", "segmentation", "joints", "aligner")}
    inputs = {"acquisition": Port(Acquisition, "reference capture and one exercise capture per joint")}
    outputs = {
        "model": Port(BodyModel, "9 parts, 8 joints, in the reference capture's first frame"),
        "joints": Port(Joints, "every joint in the reference capture's first frame"),
        "segmentation": Port(Segmentation, "the reference frame's CSPs labelled by model part"),
        "points": Port(SurfacePoints, "the reference frame's CSPs (the model's points, in the world)"),
    }

    def run(self, ctx: Context, acquisition: Acquisition) -> dict:
        p: FromExercisesParams = self.params  # type: ignore[assignment]
        if REFERENCE not in acquisition.names:
            raise StageError(f"the acquisition has no {REFERENCE!r} capture (captures: {', '.join(acquisition.names)})")
        missing = [j for j in JOINT_NAMES if j not in acquisition.names]
        if missing:
            raise StageError(f"a body model needs every joint's exercise; the acquisition lacks {', '.join(missing)}")
        unknown = [j for j in p.root_between if j not in JOINT_NAMES]
        if unknown:
            raise StageError(f"root_between names unknown joint(s) {', '.join(unknown)}")
        # Each exercise is aligned to the reference by colour too: its captures lit otherwise bias that.
        lit = {c.name: recorded_light(c.ground_truth) for c in acquisition.captures}
        light = lit[REFERENCE]
        other = [f"{name} ({lit[name] or UNKNOWN_LIGHT!r})" for name in lit if lit[name] != light]
        if other:
            ctx.warn(
                f"the reference capture is lit {light or UNKNOWN_LIGHT!r}, but not {', '.join(other)}: their "
                "alignment into the reference compares colours seen under two lights"
            )
        ref_sequence = acquisition[REFERENCE].sequence
        reference = leading_frames(ref_sequence, 1, REFERENCE)
        ref_points = self._reference_points(ctx, leading_frames(ref_sequence, p.reference_frames, REFERENCE))
        exercises, joints = {}, []
        for i, name in enumerate(JOINT_NAMES):
            ctx.progress("exercises", i, len(JOINT_NAMES))
            t0 = time.perf_counter()
            with ctx.scope(f"exercise {name!r}"):  # its sub-stages' warnings name it
                result, joint, convergence = self._exercise(ctx, acquisition[name], reference, ref_points)
            exercises[name] = result
            joints.append(joint)
            # The exercise's EM convergence beside its time: a reviewer sees which exercise did not settle.
            em = convergence.scalars if convergence is not None else {}
            scalars = {"seconds": time.perf_counter() - t0, **{f"em_{k}": v for k, v in em.items()}}
            changed = convergence.arrays.get("changed") if convergence is not None else None
            took = Metrics({"scalars": scalars, "exercise": name}, {} if changed is None else {"em_changed": changed})
            ctx.record_iteration(i, {"joints": Joints((joint,)), "timing": took})
        ctx.progress("exercises", len(JOINT_NAMES), len(JOINT_NAMES))
        positions = ref_points.frames[0]["positions"]
        labels = subtree_labels(positions, BODY_SHAPE, exercises, p.near_m)
        centres = np.array([exercises[j].centre for j in JOINT_NAMES])
        axes = np.array([_axis(exercises[j], j, ctx) for j in JOINT_NAMES])
        root = centres[[JOINT_NAMES.index(j) for j in p.root_between]].mean(axis=0)
        built = assemble(BODY_SHAPE, positions, labels, centres, axes, root)
        colors = ref_points.frames[0]["colors"]
        pose = np.zeros(built.tree.n_dof)
        pose[3:6] = built.part_origins[0]
        model = BodyModel(
            built.tree,
            built.points,
            tuple(colors[r] for r in built.rows),
            pose,
            reference.frame_names[0],
            np.array([exercises[j].residual_mm for j in JOINT_NAMES]),
            len(ref_sequence.rig.cameras),
            light or UNKNOWN_LIGHT,  # the reference capture's colours become the model's
        )
        seg = Segmentation.for_points(ref_points, [labels], PART_NAMES)
        return {"model": model, "joints": Joints(tuple(joints)), "segmentation": seg, "points": ref_points}

    def _reference_points(self, ctx: Context, reference: MultiViewSequence) -> SurfacePoints:
        """The CSPs of the reference frames, all brought into the first by the aligner (one frame)."""
        p: FromExercisesParams = self.params  # type: ignore[assignment]
        points: SurfacePoints = ctx.run_stage(ctx.make_stage("csp", p.csp), sequence=reference)["points"]  # type: ignore[assignment]
        if len(points) == 1:
            return points
        aligner = ctx.make_stage("aligner", p.aligner.with_params(reference=0))
        try:
            motions = ctx.run_stage(aligner, points=points, sequence=reference)["motions"]
        except StageError as exc:
            raise StageError(f"aligning the reference capture's frames: {exc}") from None
        return merged_into_first(points, motions.poses[0])  # type: ignore[union-attr]

    def _exercise(
        self, ctx: Context, capture: Capture, reference: MultiViewSequence, ref_points: SurfacePoints
    ) -> tuple[ExerciseResult, Joint, Metrics | None]:
        """One exercise: its joint and its moving/still CSPs, in the reference capture's frame, and
        the EM's convergence (None from a segmentation stage that gives none)."""
        p: FromExercisesParams = self.params  # type: ignore[assignment]
        name, sequence = capture.name, capture.sequence
        j = JOINT_NAMES.index(name)
        try:
            points: SurfacePoints = ctx.run_stage(ctx.make_stage("csp", p.csp), sequence=sequence)["points"]  # type: ignore[assignment]
            em_stage = ctx.make_stage("segmentation", p.segmentation)
            if "ground_truth" in em_stage.inputs:
                # A segmentation from ground truth (studio-truth, to measure the rest alone) gets the
                # truth and needs no initial segmentation.
                if capture.ground_truth is None:
                    raise StageError(f"segmentation {p.segmentation.plugin!r} needs ground truth; the capture has none")
                em = ctx.run_stage(em_stage, points=points, sequence=sequence, ground_truth=capture.ground_truth)
            else:
                init = ctx.make_stage("initializer", p.initializer)
                first: Segmentation = ctx.run_stage(init, points=points, sequence=sequence)["segmentation"]  # type: ignore[assignment]
                keep = informative_frames(first.counts()[:, MOVING], p.keep_share)
                if not keep.all():
                    gone = [points.frame_names[k] for k in np.flatnonzero(~keep)]
                    ctx.warn(
                        f"{len(gone)} frame(s) left out of EM, the limb back at its reference "
                        f"pose (its part has few CSPs): {', '.join(gone[:8])}"
                    )
                    points, sequence, first = exercise_subset(points, sequence, first, np.flatnonzero(keep))
                em = ctx.run_stage(em_stage, points=points, sequence=sequence, segmentation=first)
            solver = ctx.make_stage("joints", p.joints.with_params(parent=STILL, child=MOVING, joint=name))
            given = {"motions": em["motions"], "points": points}
            if "sequence" in solver.inputs:  # a joint refined against the images: them and EM's labels
                given |= {"segmentation": em["segmentation"], "sequence": sequence}
            solved = ctx.run_stage(solver, **given)
        except StageError as exc:
            raise StageError(f"exercise {name!r}: {exc}") from None
        fit, seg = solved["joints"], em["segmentation"]
        # A solver that re-aligned the moving part about its joint gives its motions: those pose the subtree.
        motions = solved["motions"] if solved.get("motions") is not None else em["motions"]
        k0 = motions.reference_frame  # type: ignore[union-attr]
        labels = seg.labels[k0]  # type: ignore[union-attr]
        frame = points.frames[k0]
        found = fit[name]  # type: ignore[index]
        centre = found.centre
        moving = frame["positions"][labels == MOVING]
        if found.anchor == "min-norm" and found.axis is not None and len(moving):
            # The joint stage found no CSPs of its own to anchor the hinge: EM's moving ones do.
            centre = centre + found.axis * ((moving.mean(axis=0) - centre) @ found.axis)
        local = ExerciseResult(
            centre,
            found.axis,
            found.residual_mm,
            moving,
            frame["positions"][labels == STILL],
        )
        still = SurfacePoints((frame,), (points.frame_names[k0],), points.camera_names).subset([labels == STILL])
        G = self._to_reference(ctx, reference, ref_points, sequence, k0, still, name)
        moved = transform_exercise(local, G)
        poses = motions.poses  # type: ignore[union-attr]
        relative = np.linalg.inv(poses[STILL]) @ poses[MOVING]  # the subtree against the still body, per frame
        candidates = G[None] @ relative @ invert(G)[None]
        target = ref_points.frames[0]["positions"]
        centre, axis = moved.centre, moved.axis
        if axis is not None and p.hinge_radius_m > 0:
            # The reference's CSPs and every exercise frame's: at 160x120 the reference frame alone had
            # 1 to 6 CSPs near each hinge line, under centre_on_axis's 8. Brought back by the still part's
            # motion, the whole capture lies in the exercise's reference frame with the moving part
            # turned about the joint, which for a hinge keeps every point's place along the axis and its
            # distance from it: what centre_on_axis measures.
            around = apply(G, to_reference([f["positions"] for f in points.frames], poses[STILL]))
            centre = centre_on_axis(centre, axis, np.concatenate([target, around]), p.hinge_radius_m)
        posed = pose_subtree(moved.moving, candidates, target, centre, p.near_m)
        if axis is not None:
            axis = axis * flexion_sign(candidates, moved.moving, posed, centre, axis)
        result = ExerciseResult(centre, axis, moved.residual_mm, posed, moved.still)
        joint = Joint(
            name,
            JOINT_PARENT[j],
            JOINT_CHILD[j],
            result.centre,
            result.axis,
            found.residual_mm,
            found.rank,
            found.singular_values,
            found.anchor,
            PART_NAMES[JOINT_PARENT[j]],
            PART_NAMES[JOINT_CHILD[j]],
        )
        convergence = em.get("convergence")
        return result, joint, convergence if isinstance(convergence, Metrics) else None

    def _to_reference(
        self,
        ctx: Context,
        reference: MultiViewSequence,
        ref_points: SurfacePoints,
        sequence: MultiViewSequence,
        k0: int,
        still: SurfacePoints,
        name: str,
    ) -> np.ndarray:
        """(4, 4) rigid map of the exercise's frame ``k0`` into the reference capture's first frame,
        from its still CSPs aligned to that frame (the body stands in nearly the same place)."""
        p: FromExercisesParams = self.params  # type: ignore[assignment]
        names = (f"{REFERENCE}/{reference.frame_names[0]}", f"{name}/{sequence.frame_names[k0]}")
        pair_points = SurfacePoints((ref_points.frames[0], still.frames[0]), names, ref_points.camera_names)
        views = InMemoryFrames((reference.frame(0), sequence.frame(k0)))
        pair = MultiViewSequence(reference.rig, list(names), views)
        aligner = ctx.make_stage("aligner", p.aligner.with_params(reference=0))
        try:
            motions = ctx.run_stage(aligner, points=pair_points, sequence=pair)["motions"]
        except StageError as exc:
            raise StageError(f"exercise {name!r}: aligning it to the reference capture: {exc}") from None
        return invert(motions.poses[0, 1])  # type: ignore[union-attr]


def leading_frames(sequence: MultiViewSequence, n: int, name: str) -> MultiViewSequence:
    """The first ``n`` frames of ``sequence`` (at most all of them), held in memory."""
    if len(sequence) == 0:
        raise StageError(f"capture {name!r} has no frames")
    n = min(n, len(sequence))
    frames = InMemoryFrames(tuple(sequence.frame(k) for k in range(n)))
    return MultiViewSequence(sequence.rig, list(sequence.frame_names[:n]), frames)


def exercise_subset(
    points: SurfacePoints, sequence: MultiViewSequence, seg: Segmentation, keep: np.ndarray
) -> tuple[SurfacePoints, MultiViewSequence, Segmentation]:
    """The frames ``keep`` (K,) of an exercise's CSPs, images (held in memory) and segmentation."""
    pts, seq = frames_subset(points, sequence, keep)
    sub = Segmentation.for_points(pts, [seg.labels[k] for k in keep], seg.part_names)
    return pts, seq, sub


def merged_into_first(points: SurfacePoints, poses: np.ndarray) -> SurfacePoints:
    """One frame (named as the first) of every frame's CSPs moved into the first frame by the rigid
    ``poses`` (F, 4, 4), ``X_t = M_t X_0``; bounding-edge segments move along and stay attached."""
    frames = list(points.frames)
    out = {}
    for key in frames[0]:
        out[key] = np.concatenate([f[key] for f in frames])
    out["positions"] = to_reference([f["positions"] for f in frames], poses)
    out["segments"] = to_reference([f["segments"] for f in frames], poses)  # (N, 2, 3): both ends
    starts = np.cumsum([0] + [len(f["positions"]) for f in frames[:-1]])
    out["segment_ray"] = np.concatenate([f["segment_ray"] + s for f, s in zip(frames, starts)]).astype(np.int32)
    return SurfacePoints((out,), points.frame_names[:1], points.camera_names)


def _axis(result: ExerciseResult, joint: str, ctx: Context) -> np.ndarray:
    """The hinge axis of ``joint`` for the tree: its fitted axis, NaN for a ball joint."""
    hinge = joint in HINGE_NAMES
    if hinge and result.axis is None:
        raise StageError(
            f"joint {joint!r} is a hinge of the body, but its exercise moved it about more than one axis "
            "(the joint fit found a ball joint)"
        )
    if not hinge and result.axis is not None:
        ctx.warn(f"joint {joint!r}: its exercise turned it about one axis only; the model keeps it a ball joint")
    return result.axis / np.linalg.norm(result.axis) if hinge else np.full(3, np.nan)  # type: ignore[operator]

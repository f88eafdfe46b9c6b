"""The ``segmentation/em`` composite stage: the paper's EM loop (§3.1; ALGORITHM.md §4).

Each iteration aligns every part on the CSPs labelled with it (the ``aligner`` slot), then
re-labels every CSP under the new part motions (the ``refiner`` slot), until no label changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from kinehull.artifacts import Metrics, MultiViewSequence, RigidMotions, Segmentation, SurfacePoints
from kinehull.stage import Context, Params, Port, Slot, Stage, StageError
from kinehull_plugins.aligner.frame_store import shared_frames

from .classify import NEITHER
from .inputs import describe_capture, frames_subset
from .neighbour_poses import between, neighbour_poses, pose_gaps
from .refiner import changes

#: A frame is also re-aligned when its neighbours put the part's centroid this far (m) from its pose.
REPAIR_M = 0.02
#: Rounds of re-alignment per part and iteration: a repaired frame makes a better prediction for the next.
REPAIR_ROUNDS = 2


class EmParams(Params):
    aligner: Slot = Field(Slot(plugin="temporal-sfs-lm"), description="aligner run on each part's CSPs")
    refiner: Slot = Field(Slot(plugin="scr-tcr"), description="re-labels the CSPs under the part motions")
    max_iterations: int = Field(10, ge=1, description="stop (with a warning) after this many iterations")
    tol: float = Field(0.0, ge=0, le=1, description="converged when at most this share of the labels changed")
    count_neither: bool = Field(
        False, description="a CSP going to or from neither counts as a change (else only part-to-part changes)"
    )
    # Off by default: max_part_changes resolves a 2-cycle into a fixed point (its flipping CSPs turn
    # neither), where this stop ended the loop within tolerance (docs/em_convergence.md).
    cycle_share: float = Field(
        0.0,
        ge=0,
        le=1,
        description="stop, converged within tolerance, when at most this share of the CSPs changed and most of "
        "them changed back to their labels of two iterations before (a 2-cycle), or when settle_iterations "
        "iterations in a row each changed at most this share (a drift; 0: neither)",
    )
    # Off by default: on the noisy body model's right shoulder (the one exercise it stopped) 3 cut the
    # loop at iteration 4 of 10 and the shoulder's centre went from 15.9 to 21.9 mm (docs/segmentation.md).
    settle_iterations: int = Field(
        0,
        ge=0,
        description="iterations in a row of at most cycle_share changes that stop the loop within tolerance "
        "(labels drifting a few at a time, neither settling nor cycling; 0: off)",
    )
    min_points: int = Field(10, ge=3, description="fewer CSPs of a part in a frame is an error")
    cold_iterations: int = Field(
        2,
        ge=1,
        description="iterations that align each part afresh (from the second on, each frame keeps the better of "
        "that fit and the last motion); later ones start from its last motion",
    )
    min_frames: int = Field(5, ge=2, description="a shorter capture is an error (too few views of the motion)")
    repair_deg: float = Field(
        3.0,
        ge=0,
        description="re-align a part's frames whose pose is this far from their neighbours' prediction, "
        "from that prediction, keeping the better fit (0: off)",
    )
    # On from iteration 4: on the noisy body model's right shoulder the arm's motion otherwise slides
    # between two basins of equal cost and the loop never settles; from iteration 3 it held the
    # arm in the wrong one (30.7 mm). Measured on 16 arm captures and both body models
    # (docs/em_convergence.md).
    keep_share: float = Field(
        0.01,
        ge=0,
        lt=1,
        description="from iteration keep_from on, a frame keeps its last pose unless re-aligning (or repairing) "
        "it lowers the aligner's cost by this share (the aligner's keep_share; 0: off)",
    )
    keep_from: int = Field(4, ge=1, description="the first iteration that keep_share holds poses in")
    max_part_changes: int = Field(
        2,
        ge=0,
        description="a CSP that changed part this many times is labelled neither from then on: its evidence "
        "swings with the motions (0: off)",
    )


def part_masks(seg: Segmentation, part: int) -> list[np.ndarray]:
    """Per frame, (N_t,) bool: the CSPs labelled ``part``."""
    return [lab == part for lab in seg.labels]


def part_changed(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(N,) int 1 where a CSP went from one part to another between labels (N,), else 0."""
    return ((before != after) & (before != NEITHER) & (after != NEITHER)).astype(np.int64)


def thin_frames(seg: Segmentation, min_points: int) -> list[int]:
    """The frames in which some part has fewer than ``min_points`` CSPs."""
    return [int(t) for t in np.flatnonzero((seg.counts()[:, :-1] < min_points).any(axis=1))]


def thin_parts(
    ctx: Context, seg: Segmentation, min_points: int, reference: int, iteration: int, min_frames: int
) -> np.ndarray:
    """(P, F) bool: the frames in which each part has fewer than ``min_points`` CSPs, aligned
    without them (``align_part``), with a warning naming them. StageError naming the part and its
    frames when that leaves it no ``reference`` frame or fewer than ``min_frames`` frames."""
    counts = seg.counts()[:, :-1].T  # (P, F), "neither" left out
    thin = counts < min_points
    for name, few, n in zip(seg.part_names, thin, counts):
        if not few.any():
            continue
        at = np.flatnonzero(few)
        where = ", ".join(f"{seg.frame_names[t]} ({n[t]})" for t in at[:5])
        more = f" and {len(at) - 5} more" if len(at) > 5 else ""
        if few[reference] or len(few) - len(at) < min_frames:
            raise StageError(
                f"iteration {iteration}: part {name!r} has fewer than {min_points} CSPs in frame(s) {where}{more}: "
                "too few to align (a part that vanished, or a wrong initial segmentation)"
            )
        ctx.warn(
            f"iteration {iteration}: part {name!r} has fewer than {min_points} CSPs in frame(s) {where}{more}: "
            "aligned without them, its pose there predicted from the nearest frames"
        )
    return thin


def reference_of(aligner: Stage) -> int:
    """The reference frame ``aligner`` aligns to (0 for an aligner without one)."""
    return int(getattr(aligner.params, "reference", 0))


class Em(Stage):
    """Alternates part alignment and CSP re-labelling until the labels stop changing (paper §3.1)."""

    kind = "segmentation"
    name = "em"
    Params = EmParams
    slots = {"aligner": "aligner", "refiner": "refiner"}
    inputs = {
        "points": Port(SurfacePoints),
        "sequence": Port(MultiViewSequence),
        "segmentation": Port(Segmentation, "the initial labels; its part names are kept"),
    }
    outputs = {
        "segmentation": Port(Segmentation, "the labels at the fixed point (or the last iteration)"),
        "motions": Port(RigidMotions, "one part per segmentation part, X_t = poses[p, t] X_ref"),
        "convergence": Port(Metrics, "iterations, converged, labels changed per iteration"),
    }

    def run(self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, segmentation: Segmentation) -> dict:
        # Every part's alignment, repair and re-labelling reads the same frames: built once, not per sub-stage run.
        with shared_frames():
            return self._iterate(ctx, points, sequence, segmentation)

    def _iterate(
        self, ctx: Context, points: SurfacePoints, sequence: MultiViewSequence, segmentation: Segmentation
    ) -> dict:
        p: EmParams = self.params  # type: ignore[assignment]
        if len(points) != len(sequence):
            raise StageError(f"{len(points)} frames of points for a sequence of {len(sequence)} frames")
        if len(sequence) < p.min_frames:
            raise StageError(
                f"{describe_capture(sequence)} is too short: the EM needs at least min_frames={p.min_frames} frames "
                "for the parts' motions to tell them apart"
            )
        try:
            segmentation.check_points(points)
        except ValueError as exc:
            raise StageError(f"the initial segmentation: {exc}") from None
        aligners = PartAligners.make(ctx, p)
        refiner = ctx.make_stage("refiner", p.refiner)
        seg = segmentation
        stopping = Stopping(p, max(sum(points.counts()), 1), segmentation)
        swings = [np.zeros(len(lab), np.int64) for lab in seg.labels]  # part changes per CSP
        motions: RigidMotions | None = None
        aligned_warnings: list[str] = []  # the last iteration's alignment warnings
        superseded = 0  # the earlier iterations' ones
        try:
            for k in range(p.max_iterations):
                ctx.progress("EM iterations", k, p.max_iterations)
                thin = thin_parts(ctx, seg, p.min_points, reference_of(aligners.plain), k, p.min_frames)
                # The aligner's warnings concern this iteration's motions, which the next one replaces:
                # only the last iteration's are given (with a count of the others), not one set per iteration.
                with ctx.held_warnings() as held:
                    motions = self._align_parts(ctx, aligners, k, points, sequence, seg, motions, thin)
                superseded += len(aligned_warnings)
                # The aligner and the repair step's re-alignments often say the same of a part: once is enough.
                aligned_warnings = [f"iteration {k}: {w}" for w in dict.fromkeys(held)]
                out = ctx.run_stage(refiner, points=points, sequence=sequence, motions=motions, segmentation=seg)
                relabelled, change = out["segmentation"], out["changes"]
                if not isinstance(relabelled, Segmentation) or not isinstance(change, Metrics):
                    raise StageError(f"refiner {p.refiner.plugin!r} returned no segmentation or no changes")
                new, swings = self._settled(ctx, k, seg, relabelled, swings, points)
                if new is not relabelled:  # the refiner counted its own labels' changes
                    change = changes(seg, new, points)
                ctx.record_iteration(k, {"segmentation": new, "motions": motions, "changes": change})
                seg = new
                if stopping.stops(ctx, k, seg, change, points):
                    break
        finally:  # on an error too: the last alignments' warnings may explain it
            for w in aligned_warnings:
                ctx.warn(w)
            if superseded:
                ctx.warn(
                    f"{superseded} alignment warning(s) of earlier iterations not shown: they concern motions a "
                    "later iteration replaced (each iteration's motions are in the run's record)"
                )
        ctx.progress("EM iterations", len(stopping.changed), p.max_iterations)
        assert motions is not None
        return {"segmentation": seg, "motions": motions, "convergence": stopping.convergence(ctx)}

    def _settled(
        self,
        ctx: Context,
        k: int,
        seg: Segmentation,
        new: Segmentation,
        swings: list[np.ndarray],
        points: SurfacePoints,
    ) -> tuple[Segmentation, list[np.ndarray]]:
        """Iteration ``k``'s labels ``new`` (the refiner's, from ``seg``) after the EM's own two rules,
        and the part changes per CSP so far (``swings``, per frame (N_t,)): a CSP that has changed
        part ``max_part_changes`` times is neither, and a frame the new labels leave with a part
        thinner than ``min_points`` keeps its last labels. ``new`` itself when neither rule acts."""
        p: EmParams = self.params  # type: ignore[assignment]
        labels = list(new.labels)
        if p.max_part_changes > 0:
            swings = [n + part_changed(a, b) for n, a, b in zip(swings, seg.labels, labels)]
            undecided = [n >= p.max_part_changes for n in swings]
            if any(u.any() for u in undecided):
                labels = [np.where(u, NEITHER, lab) for u, lab in zip(undecided, labels)]
                new = Segmentation.for_points(points, labels, new.part_names)
        kept = thin_frames(new, p.min_points)
        if len(kept):
            # A frame the new labels leave without a part would end the loop: the part's motion
            # there was wrong (a failed alignment), so that frame's last labels stay for the next.
            labels = [seg.labels[t] if t in kept else lab for t, lab in enumerate(labels)]
            new = Segmentation.for_points(points, labels, new.part_names)
            frames = ", ".join(seg.frame_names[t] for t in kept[:8])
            ctx.warn(
                f"iteration {k}: frame(s) {frames} keep their last labels: the new ones leave a part with "
                f"fewer than {p.min_points} CSPs"
            )
        return new, swings

    def _align_parts(
        self,
        ctx: Context,
        aligners: PartAligners,
        k: int,
        points: SurfacePoints,
        sequence: MultiViewSequence,
        seg: Segmentation,
        motions: RigidMotions | None,
        thin: np.ndarray,
    ) -> RigidMotions:
        """Iteration ``k``'s motions: every part aligned on its CSPs (``align_part``), from its last
        motion after the cold iterations (a cold one after the first checked against it,
        ``better_of``), the pose-keeping aligner from ``keep_from``."""
        p: EmParams = self.params  # type: ignore[assignment]
        P = len(seg.part_names)
        fitted = []
        for q in range(P):
            ctx.progress(f"iteration {k}: aligning part {seg.part_names[q]!r}", q, P)
            previous = None if motions is None or "motions" not in aligners.plain.inputs else part_motion(motions, q)
            last = previous if k >= p.cold_iterations else None
            stage, slot = aligners.pick(keeping=last is not None and k >= p.keep_from)
            part_points = points.subset(part_masks(seg, q))
            with ctx.scope(f"part {seg.part_names[q]!r}"):
                fit = align_part(ctx, stage, slot, part_points, sequence, last, ~thin[q], p.repair_deg)
                if previous is not None and last is None:  # a cold iteration after the first
                    fit = better_of(ctx, stage, slot, fit, previous, part_points, sequence, ~thin[q])
            fitted.append(fit)
        return stack_motions(fitted, seg.part_names)


@dataclass(frozen=True)
class PartAligners:
    """The EM's aligner, and the same with the EM's ``keep_share`` (used from ``keep_from``), each
    with the slot it was made from (``align_part`` re-makes it for a sub-sequence)."""

    plain: Stage
    plain_slot: Slot
    keeping: Stage
    keeping_slot: Slot

    @classmethod
    def make(cls, ctx: Context, p: EmParams) -> PartAligners:
        plain = ctx.make_stage("aligner", p.aligner)
        slot = p.aligner
        if p.keep_share > 0 and "keep_share" in plain.Params.model_fields:
            slot = p.aligner.with_params(keep_share=p.keep_share)
        return cls(plain, p.aligner, ctx.make_stage("aligner", slot), slot)

    def pick(self, keeping: bool) -> tuple[Stage, Slot]:
        """The pose-keeping aligner and its slot, or the plain one."""
        return (self.keeping, self.keeping_slot) if keeping else (self.plain, self.plain_slot)


class Stopping:
    """The loop's stopping test, iteration by iteration: converged when at most ``tol`` of the
    ``total`` CSPs changed (parts, or any label with ``count_neither``), within tolerance on a
    2-cycle or drift (``tolerance_stop``); the counts for the ``convergence`` output."""

    def __init__(self, p: EmParams, total: int, initial: Segmentation) -> None:
        self.p, self.total = p, total
        self.changed: list[int] = []  # what the stopping test counts, per iteration
        self.relabelled: list[int] = []  # every label change, neither included
        self.history = [initial]  # the last three labellings, for the 2-cycle test
        self.converged = self.cycled = False

    def stops(self, ctx: Context, k: int, seg: Segmentation, change: Metrics, points: SurfacePoints) -> bool:
        """Whether the loop ends after iteration ``k``, whose labels are ``seg`` (``change``: its
        changes from the last); warns when it stops within tolerance."""
        p = self.p
        self.history = [*self.history[-2:], seg]
        key = "labels_changed" if p.count_neither else "parts_changed"
        self.changed.append(int(change.scalars[key]))
        self.relabelled.append(int(change.scalars["labels_changed"]))
        if self.changed[-1] <= p.tol * self.total:
            self.converged = True
            return True
        back = int(changes(self.history[0], seg, points).scalars[key]) if len(self.history) == 3 else None
        stop = tolerance_stop(self.changed, back, self.total, p.cycle_share, p.settle_iterations)
        if stop is None:
            return False
        self.cycled = True
        if stop == "2-cycle":
            why = f"only {back} differ from two iterations before (a 2-cycle"
        else:
            last = ", ".join(map(str, self.changed[-p.settle_iterations :]))
            why = f"the last {p.settle_iterations} iterations changed {last} (a drift"
        ctx.warn(
            f"EM converged within tolerance, not to a fixed point: {self.changed[-1]} labels changed in "
            f"iteration {k}, and {why}; cycle_share={p.cycle_share})"
        )
        return True

    def convergence(self, ctx: Context) -> Metrics:
        """The ``convergence`` output; warns when the loop ran out of iterations."""
        changed = self.changed
        if not (self.converged or self.cycled):
            ctx.warn(
                f"EM did not converge in {self.p.max_iterations} iterations ({changed[-1]} labels changed in the "
                "last): the segmentation and motions of the last iteration are returned"
            )
        scalars = {
            "iterations": len(changed),
            "converged": float(self.converged),
            "within_tolerance": float(self.cycled or (self.converged and changed[-1] > 0)),
            "changed_last": changed[-1],
        }
        arrays = {
            "changed": np.array(changed, dtype=np.int64),
            "labels_changed": np.array(self.relabelled, dtype=np.int64),
        }
        return Metrics({"scalars": scalars}, arrays)


def tolerance_stop(changed: list[int], back: int | None, total: int, share: float, settle: int) -> str | None:
    """Why the loop may stop with labels still changing, or None: ``"2-cycle"`` when at most
    ``share`` of the ``total`` CSPs changed in the last iteration (``changed[-1]``, one count per
    iteration) and at most half as many (``back``, None before the third iteration) differ from the
    labels of two iterations before, so most of the last changes undid the ones before them (CSPs
    whose Eq. 7 margin sits at ``tau``, tipped back and forth by the small changes of the motions);
    ``"drift"`` when each of the last ``settle`` iterations (0: never) changed at most that share
    (a few labels moving on each time: noisy body model, right shoulder, 16 still changing at the
    10th iteration). Neither is a fixed point, and the loop reports them as within tolerance."""
    small = [0 < c <= share * total for c in changed]
    if not small[-1]:
        return None
    if back is not None and 2 * back <= changed[-1]:
        return "2-cycle"
    if settle > 0 and len(small) >= settle and all(small[-settle:]):
        return "drift"
    return None


def align_part(
    ctx: Context,
    aligner: Stage,
    slot: Slot,
    points: SurfacePoints,
    sequence: MultiViewSequence,
    last: RigidMotions | None,
    usable: np.ndarray,
    repair_deg: float,
) -> RigidMotions:
    """One part's motion over all frames from its CSPs ``points``: aligned (from ``last`` when
    given) and repaired (``repair_part``) on the ``usable`` (F,) frames; the others get the pose
    their nearest usable frames predict (``fill_poses``), residual NaN."""
    F, names = len(sequence), tuple(sequence.frame_names)
    kept = np.flatnonzero(usable)
    ref = reference_of(aligner)
    if len(kept) < F:
        if "reference" not in aligner.Params.model_fields:
            raise StageError(f"aligner {slot.plugin!r} has no reference frame to align a part without some frames")
        sub = int(np.searchsorted(kept, ref))
        points, sequence = frames_subset(points, sequence, kept.tolist())
        if last is not None:
            last = RigidMotions(last.poses[:, kept], last.part_names, points.frame_names, sub, last.residuals[:, kept])
        slot = slot.with_params(reference=sub)
        aligner = ctx.make_stage("aligner", slot)
    given = {} if last is None else {"motions": last}
    fitted: RigidMotions = ctx.run_stage(aligner, points=points, sequence=sequence, **given)["motions"]  # type: ignore[assignment]
    if repair_deg > 0 and "motions" in aligner.inputs and len(sequence) >= 3:
        fitted = repair_part(ctx, aligner, slot, fitted, points, sequence, repair_deg)
    if len(kept) == F:
        return fitted
    centre = points.frames[fitted.reference_frame]["positions"].mean(axis=0)
    residuals = np.full((1, F), np.nan)
    residuals[0, kept] = fitted.residuals[0]
    return RigidMotions(fill_poses(fitted.poses[0], kept, F, centre)[None], fitted.part_names, names, ref, residuals)


def fill_poses(poses: np.ndarray, kept: np.ndarray, frames: int, centre: np.ndarray) -> np.ndarray:
    """(F, 4, 4) poses of ``frames`` frames from those of the ``kept`` (K,) ones (K, 4, 4), sorted:
    a frame between two kept ones gets the pose interpolated between them (the rotation along the
    geodesic, ``centre`` (3,) carried along the chord), one beyond the last or first the nearest's."""
    out = np.empty((frames, 4, 4))
    out[kept] = poses
    gaps = np.setdiff1d(np.arange(frames), kept)
    j = np.searchsorted(kept, gaps)
    lo, hi = np.maximum(j - 1, 0), np.minimum(j, len(kept) - 1)
    w = np.where(hi > lo, (gaps - kept[lo]) / np.maximum(kept[hi] - kept[lo], 1), 0.0)
    out[gaps] = between(poses[lo], poses[hi], w, centre)
    return out


def stack_motions(parts: list[RigidMotions], names: tuple[str, ...]) -> RigidMotions:
    """One P-part RigidMotions from P one-part ones (the first part of each), named ``names``."""
    ref = {m.reference_frame for m in parts}
    if len(ref) != 1:
        raise StageError(f"the parts' motions have different reference frames {sorted(ref)}")
    poses = np.stack([m.poses[0] for m in parts])
    residuals = np.stack([m.residuals[0] for m in parts])
    return RigidMotions(poses, names, parts[0].frame_names, ref.pop(), residuals)


def part_motion(motions: RigidMotions, part: int) -> RigidMotions:
    """Part ``part`` of ``motions`` alone, as a one-part RigidMotions."""
    return RigidMotions(
        motions.poses[part : part + 1],
        motions.part_names[part : part + 1],
        motions.frame_names,
        motions.reference_frame,
        motions.residuals[part : part + 1],
    )


def realigner(ctx: Context, aligner: Stage, slot: Slot, reference: int) -> Stage | None:
    """The aligner (made from ``slot``) set to align to frame 0 of a sub-sequence whose frame 0 is
    ``reference``; None when it has no reference frame to move and ``reference`` is not 0."""
    if "reference" in aligner.Params.model_fields:
        return ctx.make_stage("aligner", slot.with_params(reference=0))
    return aligner if reference == 0 else None


def realign_from(
    ctx: Context,
    aligner: Stage,
    motions: RigidMotions,
    guess: np.ndarray,
    frames: np.ndarray,
    points: SurfacePoints,
    sequence: MultiViewSequence,
) -> tuple[RigidMotions, int]:
    """``motions`` (one part) with ``frames`` (K,) aligned again from ``guess`` (F, 4, 4), each kept
    where the aligner's residual is lower than before; and how many were kept. ``aligner`` aligns to
    frame 0 (``realigner``). No ground truth involved: the aligner's own cost decides."""
    ref = motions.reference_frame
    poses, residuals = motions.poses[0].copy(), motions.residuals[0].copy()
    keep = [ref, *frames.tolist()]  # the reference first: the sub-sequence's frame 0
    sub_points, sub_sequence = frames_subset(points, sequence, keep)
    init = guess[keep]
    init[0] = np.eye(4)
    start = RigidMotions(init[None], motions.part_names, sub_points.frame_names, 0, np.full((1, len(keep)), np.nan))
    ctx.progress(f"re-aligning {len(frames)} frame(s) of part {motions.part_names[0]!r}", 0, 1)
    try:
        again: RigidMotions = ctx.run_stage(aligner, points=sub_points, sequence=sub_sequence, motions=start)["motions"]  # type: ignore[assignment]
    except StageError:
        return motions, 0  # a frame too thin to align: keep what the first alignment found
    # RMS residuals: a cost lower by the aligner's keep_share is an RMS lower by its square root.
    margin = np.sqrt(1 - float(getattr(aligner.params, "keep_share", 0.0)))
    better = again.residuals[0, 1:] < margin * np.nan_to_num(residuals[frames], nan=np.inf)
    poses[frames[better]] = again.poses[0, 1:][better]
    residuals[frames[better]] = again.residuals[0, 1:][better]
    out = RigidMotions(poses[None], motions.part_names, motions.frame_names, ref, residuals[None])
    return out, int(better.sum())


def better_of(
    ctx: Context,
    aligner: Stage,
    slot: Slot,
    fitted: RigidMotions,
    last: RigidMotions,
    points: SurfacePoints,
    sequence: MultiViewSequence,
    usable: np.ndarray,
) -> RigidMotions:
    """A cold iteration's fit of one part (``fitted``, from ``aligner`` made from ``slot``), with
    each of its ``usable`` (F,) frames aligned again from the last iteration's motion ``last`` and
    the fit of lower residual kept (``realign_from``).

    Why: a cold iteration aligns afresh so that the motions can leave the basins the initial labels
    put them in, but afresh a thin limb can be led into a worse one. On the noise-free left elbow
    with its CSPs filtered at 30 grey levels (docs/em_convergence.md), iteration 0 had the forearm
    within 17 degrees of the truth in every frame and iteration 1's fresh fit flipped it 130-180
    degrees about its length from frame 3 on; aligned again from iteration 0's motion, frames 3-5,
    10, 11 and 17 came back at a lower cost. The cost decides, frame by frame, so a fresh fit that
    is better stays.
    """
    again = realigner(ctx, aligner, slot, fitted.reference_frame)
    frames = np.flatnonzero(usable)
    frames = frames[frames != fitted.reference_frame]
    if again is None or not len(frames):
        return fitted
    return realign_from(ctx, again, fitted, last.poses[0], frames, points, sequence)[0]


def repair_part(
    ctx: Context,
    aligner: Stage,
    slot: Slot,
    motions: RigidMotions,
    points: SurfacePoints,
    sequence: MultiViewSequence,
    min_deg: float,
) -> RigidMotions:
    """``motions`` (one part, from ``aligner`` made from ``slot``) with the frames that the aligner
    fitted into a wrong basin re-aligned.

    A limb turning 30 degrees a frame is now and then aligned into a wrong local minimum in a frame
    while its neighbours are right (20-frame elbow, albedo only: one frame 19 degrees off between
    two within 4). Every frame whose pose is more than ``min_deg`` (or ``REPAIR_M``) from what its
    neighbours predict (``neighbour_poses``) is aligned again, to the reference, from that
    prediction; the fit of lower residual is kept. Frames near the prediction are not re-aligned, so
    a part that moves smoothly costs one comparison.
    """
    ref = motions.reference_frame
    again = realigner(ctx, aligner, slot, ref)
    if again is None:
        return motions  # an aligner without a reference frame to move: nothing to repair with
    centre = points.frames[ref]["positions"].mean(axis=0)
    for _ in range(REPAIR_ROUNDS):
        guess = neighbour_poses(motions.poses[0], centre)
        deg, metres = pose_gaps(motions.poses[0], guess, centre)
        retry = (deg > min_deg) | (metres > REPAIR_M)
        retry[ref] = False
        if not retry.any():
            break
        motions, kept = realign_from(ctx, again, motions, guess, np.flatnonzero(retry), points, sequence)
        if not kept:
            break
    return motions

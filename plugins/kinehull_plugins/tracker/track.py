"""Tracking a sequence: prediction, the per-frame fit, per-limb errors; and the automatic start."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from kinehull_plugins.aligner.frames import FrameImages

from .groups import Group, limbs, whole
from .inputs import MIN_VIEWS, views_of_subject
from .model import TrackModel
from .prediction import predict
from .recovery import (
    DEFAULT_RECOVERY,
    Bare,
    Candidates,
    LimbFix,
    LimbReach,
    LimbScorer,
    RecoveryOptions,
    bare_silhouette,
    recover_limb,
    suspicion,
)
from .solve import DEFAULT_SOLVE, SolveOptions, fit_frame, group_checks, group_errors

METHODS = ("hierarchical", "all-at-once")
#: hinge angles (degrees from the reference) each limb of the automatic start is fitted from
HINGE_HYPOTHESES_DEG = (0.0, 60.0, 120.0)


@dataclass(frozen=True)
class TrackOptions:
    """method: ``hierarchical`` (torso, then each limb: the paper's) or ``all-at-once`` (one fit of
    every DOF). prediction_gain: constant-velocity gain of the initial guess (``prediction.predict``).
    solve: per-frame fit settings. recovery: lost-limb detection and re-acquisition."""

    method: str = "hierarchical"
    prediction_gain: float = 1.0
    solve: SolveOptions = field(default_factory=SolveOptions)
    recovery: RecoveryOptions = field(default_factory=RecoveryOptions)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {self.method!r}")


@dataclass
class TrackResult:
    """poses (F, n_dof); limb_names (L,); limb_error (F, L) RMS error (colour units) of each limb's
    points at the fitted pose; seconds (F,) wall time of each frame's fit; n_evals (F,);
    recoveries: (frame index, limb name) of each limb re-acquired; messages: one line per
    recovery, naming the frame and the limb; attempts: (frame index, limb name) of every suspect
    limb a recovery was tried for (re-acquired or not); unseen (F,) bool: frames fewer than ``MIN_VIEWS``
    cameras see the subject in (no pose: NaN rows); cut (F, C) bool: the subject's silhouette
    touches that camera's image border (it is partly outside the view)."""

    poses: np.ndarray
    limb_names: tuple[str, ...]
    limb_error: np.ndarray
    seconds: np.ndarray
    n_evals: np.ndarray
    unseen: np.ndarray
    cut: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    recoveries: list[tuple[int, str]] = field(default_factory=list)
    attempts: list[tuple[int, str]] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


def track(
    model: TrackModel,
    frames: Sequence[FrameImages],
    initial_pose: np.ndarray,
    options: TrackOptions = TrackOptions(),
    progress: Callable[[int, int], None] | None = None,
    times: np.ndarray | None = None,
) -> TrackResult:
    """Fit the model to every frame; the first frame with the subject in view starts from
    ``initial_pose`` (n_dof,), each later one from the prediction of the last two poses, its
    velocity scaled to the time since (``times`` (F,), e.g. frame numbers: a gap of missing frames
    is a longer step; None: equal steps). A limb whose error jumps against its recent history
    (``recovery.suspicion``) is re-acquired (``recovery.recover_limb``) before the next frame is
    predicted from it. Frames fewer than ``MIN_VIEWS`` cameras see the subject in get no pose."""
    limb_groups = limbs(model.tree)
    groups = limb_groups if options.method == "hierarchical" else [whole(model.tree)]
    F, n = len(frames), model.tree.n_dof
    poses = np.empty((F, n))
    errors = np.empty((F, len(limb_groups)))
    seconds, evals = np.zeros(F), np.zeros(F, dtype=np.intp)
    t = np.arange(F, dtype=np.float64) if times is None else np.asarray(times, dtype=np.float64)
    history = LimbHistory([[] for _ in limb_groups], [[] for _ in limb_groups])
    result = TrackResult(poses, tuple(g.name for g in limb_groups), errors, seconds, evals, np.zeros(F, bool))
    cuts = []
    fitted: list[int] = []
    reach = LimbReach.of(model, limb_groups)
    # One BLAS thread, as in the aligner: the products are small and a threaded BLAS spins between them.
    with threadpool_limits(limits=1, user_api="blas"):
        for k, frame in enumerate(frames):
            t0 = time.perf_counter()
            seen, cut = views_of_subject(frame.masks)
            cuts.append(cut)
            if seen.sum() < MIN_VIEWS:
                poses[k], errors[k], result.unseen[k] = np.nan, np.nan, True
                if progress is not None:
                    progress(k + 1, F)
                continue
            guess = _guess(poses, fitted, t[k], t, initial_pose, options.prediction_gain)
            for name in {limb for frame_k, limb in result.recoveries if fitted and frame_k == fitted[-1]}:
                # a limb re-acquired in the last frame has no velocity to trust: it jumped there
                dofs = limb_groups[result.limb_names.index(name)].dofs
                guess[dofs] = poses[fitted[-1], dofs]
            fit = fit_frame(model, frame, guess, groups, options.solve)
            poses[k] = fit.pose
            checks = group_checks(model, frame, fit.pose, limb_groups, options.solve.fit, options.recovery.outside_px)
            errors[k] = checks.error
            if options.recovery.enabled:
                previous = fitted[-1] if fitted else None
                _recover(model, frame, k, result, limb_groups, history, options, previous, checks.outside, reach)
            fitted.append(k)
            seconds[k], evals[k] = time.perf_counter() - t0, fit.n_evals
            if progress is not None:
                progress(k + 1, F)
    if cuts:
        result.cut = np.stack(cuts)
    return result


def _guess(
    poses: np.ndarray, fitted: list[int], now: float, t: np.ndarray, initial: np.ndarray, gain: float
) -> np.ndarray:
    """The initial pose of the frame at time ``now``: ``initial`` before any fit, else the constant-
    velocity prediction from the last two fitted frames, the velocity scaled to the step from the
    last one (a longer step after missing frames)."""
    if not fitted:
        return np.asarray(initial, dtype=np.float64).copy()
    last = fitted[-2:]
    scale = 1.0 if len(last) < 2 else (now - t[last[1]]) / max(t[last[1]] - t[last[0]], 1e-12)
    return predict(poses[last], gain * scale)


def _recover(
    model: TrackModel,
    frame: FrameImages,
    k: int,
    result: TrackResult,
    limb_groups: list[Group],
    history: LimbHistory,
    options: TrackOptions,
    previous: int | None,
    outside: np.ndarray,
    reach: LimbReach,
) -> None:
    """Check frame k's limbs (not the root: its group is the whole body's anchor) and re-acquire
    the suspect ones in place, the most suspect first: a lost limb raises its neighbours' errors
    too (it hides their points), and they are judged again once it is back (``suspicions``).
    Every error and outside share kept enters its limb's history."""
    rec = options.recovery
    recent, usual_outside = history.recent(rec.history)
    tried: set[int] = set()
    torso_jump = suspicion(float(result.limb_error[k, 0]), recent[0])
    if outside[0] - usual_outside[0] > rec.outside_share or torso_jump > rec.torso_jump:
        # the torso lost: every limb hangs from it, so the whole body is searched again
        result.attempts.append((k, limb_groups[0].name))
        before = None if previous is None else result.poses[previous]
        fix = recover_torso(model, frame, result.poses[k], before, options.solve, rec)
        what = f"re-acquired from the {fix.source} (error {fix.error:.1f})" if fix.recovered else "not re-acquired"
        result.messages.append(
            f"frame {frame.label or k}: the torso looks lost (fit error {result.limb_error[k, 0]:.1f}, recent median "
            f"{np.median(recent[0]) if recent[0] else np.nan:.1f}, {100 * outside[0]:.0f}% of its points outside the "
            f"silhouettes); {what}"
        )
        if fix.recovered:
            result.recoveries.append((k, limb_groups[0].name))
            history.error[0].clear()  # its error at the new pose is the new normal (a turned body is seen anew)
            history.outside[0].clear()
            result.poses[k] = fix.pose
            checks = group_checks(model, frame, fix.pose, limb_groups, options.solve.fit, rec.outside_px)
            result.limb_error[k], outside = checks.error, checks.outside
    bare = bare_silhouette(model, frame, result.poses[k], reach, rec.bare_width)
    while True:
        ratio, order = suspicions(result.limb_error[k], recent, outside - usual_outside, bare, rec)
        suspect = np.flatnonzero(ratio > 1.0)
        suspect = suspect[~np.isin(suspect, list(tried))]
        if not len(suspect):
            break
        g = int(suspect[np.argmax(order[suspect])])
        tried.add(g)
        group, err, share = limb_groups[g], float(result.limb_error[k, g]), float(outside[g])
        result.attempts.append((k, group.name))
        before = None if previous is None else result.poses[previous]
        usual = rec.error_jump * float(np.median(recent[g])) if recent[g] else -np.inf
        fix = recover_limb(model, frame, result.poses[k], before, group, options.solve, rec, usual)
        if fix.recovered:
            result.recoveries.append((k, group.name))
            result.messages.append(
                f"frame {frame.label or k}: limb {group.name!r} lost (fit error {err:.1f}, recent median "
                f"{np.median(recent[g]) if recent[g] else np.nan:.1f}, {100 * share:.0f}% of its points outside the "
                f"silhouettes, {bare.reach[g]} px of bare silhouette in its reach); re-acquired from the "
                f"{fix.source} hypothesis (error {fix.error:.1f})"
            )
            result.poses[k] = fix.pose
            checks = group_checks(model, frame, fix.pose, limb_groups, options.solve.fit, rec.outside_px)
            result.limb_error[k], outside = checks.error, checks.outside
            bare = bare_silhouette(model, frame, fix.pose, reach, rec.bare_width)
    history.add(result.limb_error[k], outside)


@dataclass
class LimbHistory:
    """Per limb (L lists) its fit error and its share of points outside the silhouettes in each
    frame tracked so far."""

    error: list[list[float]]
    outside: list[list[float]]

    def recent(self, n: int) -> tuple[list[list[float]], np.ndarray]:
        """Each limb's last n errors, and (L,) the median of its last n outside shares (0 without
        any): a model whose limb is thicker than the subject's has some points outside in every
        frame (the EM-built model's right arm 5-6% on the noisy kick), which is not a loss."""
        usual = np.array([float(np.median(h[-n:])) if h else 0.0 for h in self.outside])
        return [h[-n:] for h in self.error], usual

    def add(self, error: np.ndarray, outside: np.ndarray) -> None:
        """Append one frame's (L,) errors and (L,) outside shares."""
        for g in range(len(self.error)):
            self.error[g].append(float(error[g]))
            self.outside[g].append(float(outside[g]))


def suspicions(
    error: np.ndarray, recent: list[list[float]], outside: np.ndarray, bare: Bare, rec: RecoveryOptions
) -> tuple[np.ndarray, np.ndarray]:
    """(L,) how suspect each limb is, as a multiple of its nearest threshold (over 1: suspect; the
    root's group, 0, never), and (L,) the order to try the suspects in (the largest first).

    Suspect: the largest of its error over its recent median (``suspicion``) against
    ``error_jump``; its share of points outside the silhouettes above its usual share
    (``outside`` (L,), ``LimbHistory.recent``) against ``outside_share``; and the bare silhouette
    in its reach (``bare``) as a share of its footprint against ``bare_share``. The bare
    silhouette sees a limb lost onto the body with no jump (lost in the first frames, or for
    good: its history is the bad one). An error jump counts only with some evidence in the
    silhouettes (``confirm_share`` of bare silhouette or of points outside): without, on calm
    clips, all of them were false alarms (CMU 131_01: 4 with the true surface, 16 with an
    EM-built model, none recovering anything).

    The order: first the limbs with evidence of their own (a confirmed jump, points outside), the
    largest first; then those suspect by the bare silhouette alone, by the bare pixels nearest to
    them: several limbs reach a lost one's place (the T-pose clip's hanging arm is within the leg's
    reach, and nearer to it than to the folded arm), so the bare pixels tell which limb is lost
    less well than a limb's own evidence."""
    footprint = np.maximum(bare.footprint, 1)
    jump = np.array([suspicion(float(e), h) for e, h in zip(error, recent)]) / rec.error_jump
    seen = (bare.reach > rec.confirm_share * footprint) | (outside > rec.confirm_share)
    direct = np.maximum(np.where(seen, jump, 0.0), outside / rec.outside_share)
    ratio = np.maximum(direct, bare.reach / footprint / rec.bare_share)
    nearest = bare.nearest / footprint
    order = np.where(direct > 1.0, direct, nearest / (1.0 + nearest))  # the second kind below 1
    ratio[0] = order[0] = 0.0
    return ratio, order


def silhouette_centre(frame: FrameImages) -> np.ndarray:
    """(3,) the point nearest (least squares) to every camera's ray through its silhouette's centroid."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam, mask in zip(frame.cameras, frame.masks):
        ys, xs = np.nonzero(mask)
        if len(xs) == 0:
            continue
        d = cam.R.T @ np.linalg.solve(cam.K, [xs.mean(), ys.mean(), 1.0])
        d /= np.linalg.norm(d)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.center
    if np.linalg.matrix_rank(A) < 3:
        raise ValueError(f"frame {frame.label!r}: the subject is seen by fewer than two cameras")
    return np.linalg.solve(A, b)


def auto_start(
    model: TrackModel,
    frame: FrameImages,
    headings: int = 12,
    options: SolveOptions = DEFAULT_SOLVE,
    hinge_deg: tuple[float, ...] = HINGE_HYPOTHESES_DEG,
    recovery: RecoveryOptions = DEFAULT_RECOVERY,
) -> np.ndarray:
    """The first frame's pose when the subject stands roughly in the model's reference pose,
    anywhere, facing any direction.

    The model's centroid is put on ``silhouette_centre``, turned about world z to each of
    ``headings`` directions; the torso of each is fitted (6 DOF) and the heading with the least
    error wins. Then each limb is fitted from its reference rotation with its hinges set to each of
    ``hinge_deg`` in turn: a bent elbow or knee is a local minimum away from a straight start.
    The fit kept is the one that best explains the silhouettes, the least fit error among those
    that explain them equally well (``recovery.LimbScorer``, candidate 0 the straight start): by
    colour alone a knee folded back onto the thigh can beat the straight leg, whose lower half
    only the silhouettes see. Returns (n_dof,)."""
    ref = model.reference_pose
    groups = limbs(model.tree)
    hinge_dofs = {s.start for name, s in model.tree.dof_slices().items() if name in model.tree.hinge_names}
    with threadpool_limits(limits=1, user_api="blas"):
        best = best_heading(model, frame, ref, headings, options)
        for group in groups[1:]:
            hinges = [k for k in group.dofs if k in hinge_dofs]
            tries = []
            for deg in hinge_deg if hinges else (0.0,):
                start = best.copy()
                start[hinges] = ref[hinges] + np.radians(deg)
                tries.append(fit_frame(model, frame, start, [group], options).pose)
            best = tries[LimbScorer(model, frame, best, group, recovery).best(np.stack(tries), options.fit)]
    return best


def best_heading(
    model: TrackModel, frame: FrameImages, pose: np.ndarray, headings: int, options: SolveOptions
) -> np.ndarray:
    """``pose`` (n_dof,) with its model's centroid put on ``silhouette_centre``, turned about world
    z to each of ``headings`` directions (the first its own), the torso of each fitted (6 DOF, the
    joints as in ``pose``): the one with the least torso error (n_dof,)."""
    torso = limbs(model.tree)[0]
    centroid = model.world(pose).mean(axis=0)
    target = silhouette_centre(frame)
    best, best_cost = pose, np.inf
    for h in range(headings):
        turn = Rotation.from_rotvec([0.0, 0.0, 2 * np.pi * h / headings])
        start = pose.copy()
        start[:3] = (turn * Rotation.from_rotvec(pose[:3])).as_rotvec()
        start[3:6] = target + turn.apply(pose[3:6] - centroid)
        start = fit_frame(model, frame, start, [torso], options).pose
        cost = group_errors(model, frame, start, [torso], options.fit)[0]
        if cost < best_cost:
            best, best_cost = start, cost
    return best


def recover_torso(
    model: TrackModel,
    frame: FrameImages,
    tracked: np.ndarray,
    previous: np.ndarray | None,
    solve: SolveOptions,
    options: RecoveryOptions,
    headings: int = 12,
) -> LimbFix:
    """Re-acquire the whole body in ``frame`` when its torso (the root every limb hangs from) is
    lost: the tracked pose (n_dof,) against the body refitted (torso, then each limb) from the
    previous frame's pose and from the first frame's heading search (``best_heading``) with the
    tracked joints, kept by ``recovery.choose`` over the whole body (silhouette coverage, then the
    fit error over all points)."""
    groups = limbs(model.tree)
    starts = [("previous", previous)] if previous is not None else []
    starts.append(("heading search", best_heading(model, frame, tracked, headings, solve)))
    pool = Candidates(LimbScorer(model, frame, tracked, whole(model.tree), options), solve.fit, tracked)
    pool.add([(s, fit_frame(model, frame, p, groups, solve).pose) for s, p in starts])
    i = pool.pick()
    return pool.fix(i, bool(i > 0 and pool.moved[i] > options.min_move))

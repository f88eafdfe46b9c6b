"""Lost-limb recovery (issue 10, item 5): a kick the constant-velocity prediction cannot follow; the
automatic start choosing hinge hypotheses by silhouette coverage."""

import dataclasses

import numpy as np
import pytest

from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec
from kinehull_plugins.studio.render import render_frame
from kinehull_plugins.tracker.accuracy import limb_offsets_m, pose_accuracy
from kinehull_plugins.tracker.groups import limbs
from kinehull_plugins.tracker.model import TrackModel, studio_model
from kinehull_plugins.tracker.problem import FitOptions, PoseProblem
from kinehull_plugins.tracker.recovery import (
    Bare,
    LimbReach,
    RecoveryOptions,
    bare_silhouette,
    binned_masks,
    choose,
    fibonacci_sphere,
    limb_landmarks,
    pointing,
    recover_limb,
    suspicion,
    turn_deg,
    twisted,
)
from kinehull_plugins.tracker.solve import SolveOptions, fit_frame, group_checks, part_points
from kinehull_plugins.tracker.track import TrackOptions, auto_start, suspicions, track


def standing(n: int) -> tuple[StudioCapture, TrackModel, np.ndarray]:
    """The studio subject at 160x120 (its true surface as the model, 200 points a part) and n poses
    of it standing at rest, drifting 1 cm a frame along x."""
    cap = StudioCapture(StudioSpec(motion="turntable:0", frames=1, width=160, height=120))
    poses = np.repeat(cap.subject.rest_pose()[None], n, axis=0)
    poses[:, 3] += 0.01 * np.arange(n)
    return cap, studio_model(cap.subject, 200, light=cap.spec.light), poses


def rendered(cap: StudioCapture, poses: np.ndarray) -> list[FrameImages]:
    """The studio subject of ``cap`` rendered at each of poses (F, n_dof) by its cameras."""
    out = []
    for k, pose in enumerate(poses):
        fr = render_frame(cap.subject, pose, cap.true_cameras, light=cap.spec.light)
        out.append(FrameImages(tuple(cap.cameras), np.stack(fr.images), np.stack(fr.masks), f"{k:06d}"))
    return out


@pytest.fixture(scope="module")
def kick():
    """Five frames at 160x120: the subject stands (drifting 1 cm a frame), then at frame 3 its right
    leg has kicked forward 70 degrees with the knee bent 50 (the foot moved about 60 cm in a frame)."""
    cap, model, poses = standing(5)
    slices = model.tree.dof_slices()
    poses[3:, slices["right_hip"]] = [np.radians(-70.0), 0.0, 0.0]  # about x: the thigh swings forward
    poses[3:, slices["right_knee"]] = np.radians(50.0)
    frames = rendered(cap, poses)
    return model, frames, poses


def test_a_lost_leg_is_re_acquired_in_the_frame_it_is_lost(kick):
    model, frames, truth = kick
    without = track(
        model, frames, truth[0], TrackOptions(recovery=dataclasses.replace(TrackOptions().recovery, enabled=False))
    )
    names, off_without = limb_offsets_m(model.tree, without.poses, model.tree, truth, model.tips())
    leg = names.index("right_hip")
    assert (off_without[3:, leg] > 0.10).all(), off_without[:, leg].round(3)  # lost for good without recovery

    res = track(model, frames, truth[0], TrackOptions())
    _, off = limb_offsets_m(model.tree, res.poses, model.tree, truth, model.tips())
    assert off.max() < 0.03, off.round(3)  # every limb within 3 cm in every frame
    assert res.recoveries == [(3, "right_hip")]
    (msg,) = res.messages
    assert "000003" in msg and "right_hip" in msg


def test_search_grid_and_choice():
    axis = np.array([0.0, 0.0, -1.0])
    dirs = fibonacci_sphere(20)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1) and abs(dirs.mean(axis=0)).max() < 0.05
    from scipy.spatial.transform import Rotation

    rv = pointing(axis, np.vstack([dirs, -axis[None], axis[None]]), np.array([0.0, 1.0]))
    turned = Rotation.from_rotvec(rv).apply(axis)
    np.testing.assert_allclose(turned, np.repeat(np.vstack([dirs, -axis[None], axis[None]]), 2, axis=0), atol=1e-9)
    # silhouettes first (within tol), then the fit error
    pick = dict(tol=10, slack=0.25, margin=0.1)
    assert choose(np.array([100, 104, 300]), np.array([9.0, 5.0, 1.0]), **pick) == 1
    assert choose(np.array([100, 140, 300]), np.array([9.0, 5.0, 1.0]), **pick) == 0
    assert choose(np.array([300, 100, 140]), np.array([5.0, 9.0, 6.0]), **pick) == 2  # not 1: its colours
    assert choose(np.array([100, 100]), np.array([9.0, 8.5]), **pick) == 0  # not better by the margin
    assert (
        suspicion(50.0, []) == 0 and suspicion(50.0, [10.0, 10.0]) == 5 and suspicion(15.0, [10.0, 10.0, 11.0]) == 1.5
    )


def test_auto_start_keeps_the_knees_straight_where_the_silhouettes_say_so():
    """Silhouette term only (no colours): a limb folded back onto itself has a lower error than the
    straight one (its points all fall inside), so the least error alone folds every elbow and knee
    of a subject standing straight; coverage of the silhouettes keeps them straight."""
    cap = StudioCapture(StudioSpec(motion="exercise:left_shoulder", frames=1, width=160, height=120))
    frame = FrameImages(tuple(cap.cameras), *cap.render_frame(0)[:2], "000000")
    model = studio_model(cap.subject, 200, light=cap.spec.light)
    found = auto_start(model, frame, headings=4, options=SolveOptions(fit=FitOptions(use_color=False)))
    acc = pose_accuracy(model.tree, found, cap.subject.tree, cap.poses[:1])
    assert acc.angle_deg[0, acc.is_hinge].max() < 10, dict(zip(acc.joint_names, acc.angle_deg[0].round(1)))
    _, off = limb_offsets_m(model.tree, found, cap.subject.tree, cap.poses[:1], model.tips())
    assert off.max() < 0.05, off.round(3)


def test_a_leg_lost_in_the_first_frame_is_re_acquired_there(kick):
    """No error history yet: the leg started sideways, its points outside the silhouettes, is
    suspect in frame 0 and re-acquired there; without recovery it stays out."""
    model, frames, truth = kick
    start = truth[0].copy()
    start[model.tree.dof_slices()["right_hip"]] = [0.0, np.radians(90.0), 0.0]
    off_opts = TrackOptions(recovery=dataclasses.replace(TrackOptions().recovery, enabled=False))
    _, lost = limb_offsets_m(
        model.tree, track(model, frames[:2], start, off_opts).poses, model.tree, truth[:2], model.tips()
    )
    assert (lost.max(axis=1) > 0.5).all(), lost.round(3)
    res = track(model, frames[:2], start, TrackOptions())
    assert res.attempts[0] == (0, "right_hip") and (0, "right_hip") in res.recoveries
    _, off = limb_offsets_m(model.tree, res.poses, model.tree, truth[:2], model.tips())
    assert off.max() < 0.03, off.round(3)


@pytest.fixture(scope="module")
def bent_arm():
    """One frame at 160x120: the left elbow bent 70 degrees, the upper arm raised 60 degrees forward."""
    cap = StudioCapture(StudioSpec(motion="turntable:0", frames=1, width=160, height=120))
    subject = cap.subject
    model = studio_model(subject, 200, light=cap.spec.light)
    slices = subject.tree.dof_slices()
    pose = subject.rest_pose()
    pose[slices["left_shoulder"]] = [np.radians(-60.0), 0.0, 0.0]
    pose[slices["left_elbow"]] = np.radians(70.0)
    fr = render_frame(subject, pose, cap.true_cameras, light=cap.spec.light)
    return model, FrameImages(tuple(cap.cameras), np.stack(fr.images), np.stack(fr.masks), "000000"), pose


def test_twisted_and_mirrored_hypotheses(bent_arm):
    model, _, pose = bent_arm
    group = limbs(model.tree)[1]
    assert group.name == "left_shoulder"
    turned = twisted(model, group, pose, (90.0, 180.0, 270.0))
    assert len(turned) == 6
    elbow = model.tree.joint_names.index("left_elbow")
    centres = model.tree.joint_centres(np.vstack([pose[None], turned]))
    np.testing.assert_allclose(centres[1:, elbow], np.repeat(centres[:1, elbow], 6, axis=0), atol=1e-9)  # on the axis
    tip = limb_landmarks(model, group, np.vstack([pose[None], turned]))[:, -1]
    hand = np.linalg.norm(tip[1:] - tip[0], axis=1)
    assert hand[:3].min() > 0.1 and hand[[3, 5]].min() > 0.1  # a twist moves the bent arm's hand ...
    assert hand[4] < 0.05  # ... but the mirror (half a turn, elbow negated) keeps it: the same silhouette
    assert turn_deg(model, group, pose, turned[4]) == pytest.approx(180.0, abs=1e-6)  # yet the arm turned
    assert twisted(model, limbs(model.tree)[0], pose, (180.0,)).shape == (0, len(pose))  # the root: none


def test_a_mirrored_arm_is_turned_back(bent_arm):
    """The upper arm turned half a turn with the elbow bent the other way: the silhouettes barely
    tell it from the truth, the colours do; recovery takes the mirror back."""
    model, frame, pose = bent_arm
    group = limbs(model.tree)[1]
    mirror = twisted(model, group, pose, (180.0,))[1]
    tracked = fit_frame(model, frame, mirror, [group], SolveOptions()).pose
    fix = recover_limb(model, frame, tracked, None, group, SolveOptions())
    assert fix.recovered and fix.source in ("twist", "mirror"), fix.source
    acc = pose_accuracy(model.tree, fix.pose, model.tree, pose)
    assert acc.angle_deg[0, :2].max() < 5, acc.angle_deg[0, :2]  # shoulder and elbow


def test_group_checks_match_each_limbs_own_problem_and_see_a_limb_outside(bent_arm):
    model, frame, pose = bent_arm
    groups = limbs(model.tree)
    fit = SolveOptions().fit

    def own(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # the reference: one problem per limb
        error, outside = [], []
        for group in groups:
            prob = PoseProblem(model, frame, p, group.dofs, part_points(model, group.parts), fit)
            r, _ = prob.evaluate(prob.x0, False)
            error.append(np.sqrt(r @ r / max(1, prob.n_rows + len(prob.lim_col))))
            n_sil = len(r) - 3 * len(prob.sel_weight) - len(prob.lim_col)  # the silhouette rows first
            outside.append((r[:n_sil] > 2.0 * np.sqrt(fit.alpha)).sum() / len(prob.sel_index))
        return np.array(error), np.array(outside)

    checks = group_checks(model, frame, pose, groups, fit, 2.0)
    error, outside = own(pose)
    np.testing.assert_allclose(checks.error, error, rtol=1e-12)
    np.testing.assert_allclose(checks.outside, outside, atol=1e-12)
    assert checks.outside.max() < 0.02
    off = pose.copy()
    off[model.tree.dof_slices()["right_hip"]] = [np.radians(-70.0), 0.0, 0.0]
    moved = group_checks(model, frame, off, groups, fit, 2.0).outside
    np.testing.assert_allclose(moved, own(off)[1], atol=1e-12)
    assert moved[[g.name for g in groups].index("right_hip")] > 0.2 and moved[1] < 0.02


@pytest.fixture(scope="module")
def reaching_arm():
    """Three frames at 160x120: the right arm held forward (shoulder 80 degrees, elbow 10), and a
    start with its elbow folded 160 degrees: the forearm lies along the upper arm, inside the
    silhouettes (no point outside, no error history), the forearm's silhouette unexplained."""
    cap, model, poses = standing(3)
    slices = model.tree.dof_slices()
    poses[:, slices["right_shoulder"]] = [np.radians(-80.0), 0.0, 0.0]
    poses[:, slices["right_elbow"]] = np.radians(10.0)
    frames = rendered(cap, poses)
    start = poses[0].copy()
    start[slices["right_elbow"]] = np.radians(160.0)
    return model, frames, poses, start


def test_an_arm_folded_onto_itself_is_seen_by_the_bare_silhouette(reaching_arm):
    """Neither the error jump nor the points outside see it (the T-pose clip's right arm, lost
    for 15 frames before the bare-silhouette trigger); the bare silhouette does, nearest the arm,
    and the arm is re-acquired in the first frame; with that trigger off it stays lost."""
    model, frames, truth, start = reaching_arm
    groups = limbs(model.tree)
    arm = [g.name for g in groups].index("right_shoulder")
    checks = group_checks(model, frames[0], start, groups, SolveOptions().fit, 2.0)
    assert checks.outside.max() < 0.02, checks.outside
    reach = LimbReach.of(model, groups)
    bare = bare_silhouette(model, frames[0], start, reach, 160)
    assert int(np.argmax(bare.nearest)) == arm and bare.reach[arm] > 0.1 * bare.footprint[arm], bare
    assert bare_silhouette(model, frames[0], truth[0], reach, 160).reach.max() == 0  # the truth: none

    def offsets(recovery: RecoveryOptions) -> tuple[np.ndarray, list]:
        res = track(model, frames, start, TrackOptions(recovery=recovery))
        return limb_offsets_m(model.tree, res.poses, model.tree, truth, model.tips())[1], res.recoveries

    rec = TrackOptions().recovery
    for quiet in (dataclasses.replace(rec, enabled=False), dataclasses.replace(rec, bare_share=np.inf)):
        off, _ = offsets(quiet)
        assert (off[:, arm - 1] > 0.3).all(), off.round(3)  # the offsets' columns: the limbs, no torso
    off, recoveries = offsets(rec)
    assert off.max() < 0.03 and recoveries == [(0, "right_shoulder")], (off.round(3), recoveries)


def test_an_error_jump_alone_is_not_a_suspect():
    """A limb's error jumping with nothing bare in its reach and no point outside is a false alarm
    (every one of CMU 131_01's were): only with some evidence in the silhouettes is it a suspect."""
    rec = RecoveryOptions()
    error, recent = np.array([5.0, 20.0, 10.0]), [[5.0], [10.0], [10.0]]
    nothing = Bare(np.zeros(3, int), np.zeros(3, int), np.ones(3, int))
    ratio, _ = suspicions(error, recent, np.zeros(3), nothing, rec)
    assert ratio.max() <= 1.0
    seen = Bare(np.array([0, 25, 0]), np.array([0, 25, 0]), np.full(3, 1000))  # 2.5% of its footprint bare
    ratio, _ = suspicions(error, recent, np.zeros(3), seen, rec)
    assert ratio[1] == pytest.approx(2.0 / 1.25) and ratio[2] < 1.0
    ratio, _ = suspicions(error, recent, np.array([0.0, 0.025, 0.0]), nothing, rec)  # or 2.5% of its points outside
    assert ratio[1] == pytest.approx(2.0 / 1.25)


def test_suspects_order():
    """Several limbs can reach a bare region: of those suspect by it alone, the one it lies nearest
    to is tried first; a limb with evidence of its own (here points outside) before them all."""
    bare = Bare(np.array([0, 75, 75, 75, 75]), np.array([0, 4, 3, 0, 68]), np.array([3700, 1285, 1192, 1859, 1789]))
    ratio, order = suspicions(np.full(5, 10.0), [[10.0]] * 5, np.zeros(5), bare, RecoveryOptions())
    assert (ratio[1:] > 1).all() and int(np.argmax(order)) == 4
    ratio, order = suspicions(np.full(5, 10.0), [[10.0]] * 5, np.array([0, 0, 0.06, 0, 0]), bare, RecoveryOptions())
    assert int(np.argmax(order)) == 2


def test_a_lost_torso_is_re_acquired_by_the_heading_search():
    """The subject turns 120 degrees about the vertical between frames 1 and 2 (no prediction
    follows that): the torso's error jumps 4x; the heading search re-acquires it in frame 2 and
    the limbs with it; without recovery the body stays turned the old way."""
    from scipy.spatial.transform import Rotation

    cap, model, poses = standing(3)
    centre, turn = model.world(poses[2]).mean(axis=0), Rotation.from_rotvec([0.0, 0.0, np.radians(120.0)])
    poses[2:, :3] = (turn * Rotation.from_rotvec(poses[2:, :3])).as_rotvec()
    poses[2:, 3:6] = centre + turn.apply(poses[2:, 3:6] - centre)
    frames = rendered(cap, poses)
    off_opts = TrackOptions(recovery=dataclasses.replace(TrackOptions().recovery, enabled=False))
    lost = track(model, frames, poses[0], off_opts)
    _, off = limb_offsets_m(model.tree, lost.poses, model.tree, poses, model.tips())
    assert (off[2:].max(axis=1) > 0.3).all(), off.round(3)
    res = track(model, frames, poses[0], TrackOptions())
    _, off = limb_offsets_m(model.tree, res.poses, model.tree, poses, model.tips())
    assert off.max() < 0.03, off.round(3)
    assert (2, "torso") in res.recoveries
    assert any("000002" in m and "torso" in m for m in res.messages)


def test_binned_masks_are_the_blocks_at_least_half_inside():
    rng = np.random.default_rng(0)
    for factor, shape in ((2, (3, 24, 32)), (4, (2, 27, 41))):
        masks = rng.random(shape) > 0.4
        C, H, W = shape
        h, w = H // factor, W // factor
        blocks = masks[:, : h * factor, : w * factor].reshape(C, h, factor, w, factor)
        np.testing.assert_array_equal(binned_masks(masks, factor), blocks.mean(axis=(2, 4)) >= 0.5)

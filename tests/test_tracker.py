"""The articulated tracker (issue 10): its Jacobian, pose recovery on a tiny studio frame, the start."""

import numpy as np
import pytest

from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.studio.capture import StudioCapture, StudioSpec
from kinehull_plugins.tracker.groups import limbs, whole
from kinehull_plugins.tracker.model import studio_model
from kinehull_plugins.tracker.prediction import predict
from kinehull_plugins.tracker.problem import FitOptions, Limits, PoseProblem
from kinehull_plugins.tracker.solve import SolveOptions, fit_frame, part_points
from kinehull_plugins.tracker.track import TrackOptions, auto_start, track


@pytest.fixture(scope="module")
def scene():
    """The first 5 frames of an elbow exercise (about 15 degrees a frame, the body swaying), 8 cameras
    at 160x120, and the true-surface model."""
    cap = StudioCapture(StudioSpec(motion="exercise:left_elbow", frames=30, width=160, height=120, sway=1.0))
    frames = [FrameImages(tuple(cap.cameras), *cap.render_frame(k)[:2], f"{k:06d}") for k in range(5)]
    model = studio_model(cap.subject, 300, light=cap.spec.light)
    return cap, frames, model


def joint_error_mm(tree, a, b):
    return 1000 * np.linalg.norm(tree.joint_centres(a) - tree.joint_centres(b), axis=-1)


def test_problem_jacobian_matches_finite_differences(scene):
    cap, frames, model = scene
    rng = np.random.default_rng(0)
    pose = cap.poses[2] + rng.normal(0, 0.03, 22)
    dofs = np.arange(22)
    limits = Limits(np.array([9, 13]), np.radians([-5.0, -5.0]), np.radians([5.0, 5.0]))  # active: the elbow bends
    prob = PoseProblem(model, frames[2], pose, dofs, np.arange(len(model)), FitOptions(limits=limits), compact=False)
    x = prob.x0
    r, J = prob.evaluate(x)
    eps = 1e-6
    num = np.stack(
        [(prob.evaluate(x + eps * e, False)[0] - prob.evaluate(x - eps * e, False)[0]) / (2 * eps) for e in np.eye(22)],
        1,
    )
    # Rows whose projection crosses a pixel boundary within +-eps have a kinked bilinear derivative:
    # compare the bulk with a tight tolerance.
    err = np.abs(J - num).max(axis=1)
    scale = np.abs(num).max() + 1e-9
    assert np.median(err) < 1e-6 * scale and np.mean(err < 1e-4 * scale) > 0.98
    np.testing.assert_allclose(J[-2:], num[-2:], atol=1e-6)  # the limit rows


@pytest.mark.parametrize("compact", [True, False])
def test_pose_rows_match_the_error_model(scene, compact):
    """The compiled rows equal ``FrameError`` chained by ``KinematicTree.chain_gradients`` (the
    aligner's numpy path), including points pushed off two images and behind no camera."""
    from kinehull_plugins.aligner.error_model import FrameError

    cap, frames, model = scene
    pose = cap.poses[2] + np.random.default_rng(3).normal(0, 0.05, 22)
    pose[3] += 1.0  # the subject far to one side: some projections leave some images
    dofs = np.array([0, 1, 2, 3, 4, 5, 9, 13])
    prob = PoseProblem(model, frames[2], pose, dofs, np.arange(len(model)), FitOptions(), compact=compact)
    r, J = prob.evaluate(prob.x0)
    tree = model.tree
    T = tree.forward(pose)
    X = prob.place(pose, T)
    w = np.zeros((len(X), 8))
    w.ravel()[prob.sel_index >= 0] = prob.sel_weight
    res = FrameError(frames[2], model.rgb, w, FitOptions().error, compact).residuals(X)
    J_ref = tree.chain_gradients(pose, prob.part[res.point], X[res.point], res.grad, dofs, T)
    off = frames[2].rig.project(X).uv
    assert ((off < 0) | (off > frames[2].uv_max)).any(axis=1).sum() > 20  # pairs off the image: its extension
    assert r.shape == res.r.shape and len(prob.sel_weight) > 300
    np.testing.assert_allclose(r, res.r, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-7 * np.abs(J_ref).max())


@pytest.mark.parametrize("loss", ["cauchy", "linear", "huber", "soft_l1", "arctan"])
def test_normal_equations_match_the_robust_rows(scene, loss):
    """The compiled normal equations (``PoseProblem.normal``: robust loss and ``JᵀJ`` summed per
    point, no J) equal the rows and Jacobian of ``evaluate`` through ``lm.robustify``, soft limits
    included, for every loss; all-at-once and a limb's DOF."""
    from kinehull_plugins.aligner.lm import robustify

    cap, frames, model = scene
    pose = cap.poses[2] + np.random.default_rng(4).normal(0, 0.05, 22)
    pose[3] += 0.3  # some projections leave some images
    limits = Limits(np.array([9, 13]), np.radians([-5.0, -5.0]), np.radians([5.0, 5.0]))
    options = FitOptions(loss=loss, limits=limits)
    for dofs in (np.arange(22), np.arange(6, 10)):
        prob = PoseProblem(model, frames[2], pose, dofs, np.arange(len(model)), options)
        x = prob.x0 + 0.01
        r, J = robustify(*prob.evaluate(x), loss, options.f_scale)
        cost, A, g = prob.normal(x)
        n_lim = len(prob.lim_col)
        assert n_lim and np.abs(r[-n_lim:]).max() > 0  # a limit is active
        np.testing.assert_allclose(cost, r @ r, rtol=1e-10)
        np.testing.assert_allclose(A, J.T @ J, rtol=1e-9, atol=1e-10 * np.abs(A).max())
        np.testing.assert_allclose(g, J.T @ r, rtol=1e-9, atol=1e-10 * np.abs(g).max())


@pytest.mark.parametrize("loss", ["cauchy", "linear", "huber", "soft_l1", "arctan"])
def test_robust_terms_equal_the_rescaled_rows(loss):
    """``kernels.robust_terms`` (what a row adds to the normal equations, without roots) equals
    ``lm.robustify``'s (r'², r' slope, slope²) row by row: at 0, near 0 (its series branch), on
    both sides of huber's bend and far out, both signs. (Below 1e-7 robustify's soft_l1 loses
    r' to cancellation in sqrt(1 + z) - 1, where r ρ' keeps it: hence the absolute tolerance, a
    hundred-millionth of a colour unit.)"""
    from kinehull_plugins.aligner.lm import LOSSES, robustify
    from kinehull_plugins.tracker.kernels import robust_terms

    f = 5.0
    r = np.concatenate([[0.0, 1e-9, -1e-7], np.linspace(-60, 60, 97), [f, -f, 0.999 * f, 1.001 * f, 1e4]])
    rn, slope = robustify(r, np.ones((len(r), 1)), loss, f)
    assert slope is not None
    got = np.array([robust_terms(x, LOSSES.index(loss), f) for x in r])
    np.testing.assert_allclose(got[:, 0], rn**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[:, 1], rn * slope[:, 0], rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(got[:, 2], slope[:, 0] ** 2, rtol=1e-9)


def test_group_errors_equal_each_groups_own_problem(scene):
    """``group_errors`` (one pass over every point) gives each group's RMS as a problem of its own
    points and DOF would (``PoseProblem.rms``), soft limits included."""
    from kinehull_plugins.tracker.solve import group_errors

    cap, frames, model = scene
    pose = cap.poses[2] + np.random.default_rng(5).normal(0, 0.05, 22)
    options = FitOptions(limits=Limits(np.array([9, 13]), np.radians([-5.0, -5.0]), np.radians([5.0, 5.0])))
    groups = limbs(model.tree)
    ref = []
    for g in groups:
        prob = PoseProblem(model, frames[2], pose, g.dofs, part_points(model, g.parts), options)
        ref.append(prob.rms(prob.x0))
    np.testing.assert_allclose(group_errors(model, frames[2], pose, groups, options), ref, rtol=1e-12)
    np.testing.assert_allclose(group_errors(model, frames[2], pose, groups[1:2], options), ref[1:2], rtol=1e-12)


def test_compiled_kinematics_match_the_tree(scene):
    """``kernels.motions_and_screws`` equals ``KinematicTree.forward`` and ``chain_operands``, at
    poses near and far from the reference (a zero rotation: its series), for any DOF subset."""
    from kinehull_plugins.tracker.kernels import motions_and_screws

    cap, _, model = scene
    tree, rng = model.tree, np.random.default_rng(6)
    for pose in (cap.poses[2], cap.poses[2] + rng.normal(0, 0.5, 22), np.zeros(22)):
        for dofs in (np.arange(22), np.arange(6), np.arange(6, 10), np.array([3, 4, 9, 21])):
            T, rot, lin = motions_and_screws(pose, dofs, *model.tree_arrays)
            T_ref = tree.forward(pose)
            rot_ref, lin_ref = tree.chain_operands(pose, dofs, T_ref)
            np.testing.assert_allclose(T, T_ref, atol=1e-14)
            np.testing.assert_allclose(rot, rot_ref, atol=1e-14)
            np.testing.assert_allclose(lin, lin_ref, atol=1e-14)


@pytest.mark.parametrize("occlusion", [True, False])
def test_colour_weights_match_the_numpy_rules(scene, occlusion):
    """The compiled colour weights of a solve equal the facing rule, the capsule test and the
    error model's contour band (``color_weights``) applied one after the other in numpy."""
    from kinehull_plugins.aligner.error_model import color_weights
    from kinehull_plugins.tracker.visibility import facing_cameras, hidden_by_parts_reference

    cap, frames, model = scene
    pose, frame = cap.poses[1], frames[1]
    prob = PoseProblem(model, frame, pose, np.arange(6), np.arange(len(model)), FitOptions(occlusion=occlusion))
    w = np.zeros(len(model) * 8)
    w[prob.sel_index >= 0] = prob.sel_weight
    T = model.tree.forward(pose)
    X, n = model.world(pose), model.world_normals(pose)
    vis = facing_cameras(X, n, frame.centres)
    if occlusion:
        pt, cam = np.nonzero(vis)
        hidden = hidden_by_parts_reference(
            X[pt], model.part[pt], frame.centres[cam], model.world_capsules(T), model.capsules[1]
        )
        assert hidden.mean() > 0.05
        vis[pt[hidden], cam[hidden]] = False
    np.testing.assert_allclose(w, color_weights(X, vis, frame).ravel(), atol=1e-12)


@pytest.mark.parametrize("method", ["hierarchical", "all-at-once"])
def test_fit_recovers_a_perturbed_pose(scene, method):
    cap, frames, model = scene
    true = cap.poses[3]
    rng = np.random.default_rng(1)
    start = true + np.r_[rng.normal(0, 0.04, 3), rng.normal(0, 0.02, 3), rng.normal(0, 0.12, 16)]
    groups = limbs(model.tree) if method == "hierarchical" else [whole(model.tree)]
    fit = fit_frame(model, frames[3], start, groups, SolveOptions())
    before, after = joint_error_mm(model.tree, start, true), joint_error_mm(model.tree, fit.pose, true)
    assert before.mean() > 25 and after.max() < 8, (before.round(1), after.round(1))


def test_coarse_level_skipped_only_when_the_start_fits(scene):
    """skip_coarse_px: from the true pose every group stays at the finest level (fewer evaluations,
    the same answer); from a far start each group goes coarse to fine as before."""
    cap, frames, model = scene
    true, groups = cap.poses[3], limbs(model.tree)
    always, skip = SolveOptions(skip_coarse_px=0.0), SolveOptions(skip_coarse_px=0.2)
    a, b = fit_frame(model, frames[3], true, groups, always), fit_frame(model, frames[3], true, groups, skip)
    assert b.n_evals < 0.7 * a.n_evals and joint_error_mm(model.tree, b.pose, true).max() < 3
    start = true + np.r_[np.zeros(6), np.random.default_rng(1).normal(0, 0.12, 16)]
    c = fit_frame(model, frames[3], start, groups, skip)
    assert c.n_evals > b.n_evals and joint_error_mm(model.tree, c.pose, true).max() < 8


def test_reweighting_stops_once_the_weights_hold(scene):
    """reweight_tol: a level's second solve is skipped when the colour weights barely moved; the
    fit lands where solving again would (within 1 mm at every joint), in fewer evaluations."""
    cap, frames, model = scene
    true, groups = cap.poses[3], limbs(model.tree)
    start = true + np.r_[np.zeros(6), np.random.default_rng(2).normal(0, 0.08, 16)]
    always = fit_frame(model, frames[3], start, groups, SolveOptions(reweight_tol=0.0))
    held = fit_frame(model, frames[3], start, groups, SolveOptions(reweight_tol=0.05))
    assert held.n_evals < always.n_evals
    assert joint_error_mm(model.tree, held.pose, always.pose).max() < 1.0
    assert joint_error_mm(model.tree, held.pose, true).max() < 8


def test_groups_are_the_papers_hierarchy(scene):
    _, _, model = scene
    g = limbs(model.tree)
    assert [x.name for x in g] == ["torso", "left_shoulder", "right_shoulder", "left_hip", "right_hip"]
    assert g[1].dofs.tolist() == [6, 7, 8, 9] and g[1].parts.tolist() == [1, 2]
    assert sum(len(x.dofs) for x in g) == 22 and len(part_points(model, g[0].parts)) == len(model.points[0])


def test_track_follows_the_sequence_with_prediction(scene):
    cap, frames, model = scene
    res = track(model, frames, cap.poses[0], TrackOptions())
    err = joint_error_mm(model.tree, res.poses, cap.poses[: len(frames)])
    assert err.max() < 6, err.max(axis=0).round(1)
    assert res.limb_error.shape == (len(frames), 5) and np.isfinite(res.limb_error).all()


def test_prediction_constant_velocity():
    a = np.zeros(22)
    b = a.copy()
    b[:3] = [0, 0, 0.1]
    b[3:6] = [0.01, 0, 0]
    b[9] = 0.2
    p = predict(np.stack([a, b]))
    np.testing.assert_allclose(p[:3], [0, 0, 0.2], atol=1e-12)
    np.testing.assert_allclose(p[3:6], [0.02, 0, 0], atol=1e-12)
    assert p[9] == pytest.approx(0.4) and np.array_equal(predict(b[None]), b)
    np.testing.assert_allclose(predict(np.stack([a, b]), gain=0.0), b)


def test_auto_start_finds_position_and_heading():
    """A subject in the model's rest pose, 0.4 m away and turned 130 degrees: found from its silhouettes."""
    cap = StudioCapture(StudioSpec(motion="turntable:0", frames=1, width=160, height=120))
    model = studio_model(cap.subject, 300, light=cap.spec.light)
    from scipy.spatial.transform import Rotation

    pose = cap.subject.rest_pose()
    pose[:3] = Rotation.from_euler("z", 130, degrees=True).as_rotvec()
    pose[3:5] = [0.3, -0.25]
    from kinehull_plugins.studio.render import render_frame

    fr = render_frame(cap.subject, pose, cap.true_cameras, light=cap.spec.light)
    frame = FrameImages(tuple(cap.cameras), np.stack(fr.images), np.stack(fr.masks), "start")
    found = auto_start(model, frame)
    assert joint_error_mm(model.tree, found, pose).max() < 15


def test_capsule_occlusion():
    """A capsule of part 1 along x at the origin (radius 0.1) hides a point of part 0 behind it
    from a camera in front, not one beside it, and never a point of its own part."""
    from kinehull_plugins.tracker.visibility import hidden_by_parts, hidden_by_parts_reference, part_capsules

    ends = np.array([[[-1.0, 0, 0], [1.0, 0, 0]], [[-1.0, 0, 0], [1.0, 0, 0]]])
    radii = np.array([0.0, 0.1])
    cam = np.array([[0.0, 0.0, 5.0]] * 3)
    points = np.array([[0.3, 0.0, -1.0], [0.3, 0.5, -1.0], [0.3, 0.0, -1.0]])
    hidden = hidden_by_parts(points, np.array([0, 0, 1]), cam, ends, radii)
    assert hidden.tolist() == [True, False, False]
    # the compiled test against its numpy form on random segments and capsules
    rng = np.random.default_rng(0)
    pts, cams = rng.normal(0, 1, (500, 3)), rng.normal(0, 3, (500, 3))
    caps, rad, part = rng.normal(0, 1, (6, 2, 3)), rng.uniform(0.05, 0.5, 6), rng.integers(0, 6, 500)
    caps[2, 1] = caps[2, 0]  # a sphere (zero-length axis)
    fast = hidden_by_parts(pts, part, cams, caps, rad)
    assert 0.1 < fast.mean() < 0.9 and np.array_equal(fast, hidden_by_parts_reference(pts, part, cams, caps, rad))
    # part_capsules: a cylinder's points give its axis and radius
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    z = np.repeat(np.linspace(0, 1, 20), 40)
    cyl = np.stack([0.1 * np.cos(np.tile(t, 20)), 0.1 * np.sin(np.tile(t, 20)), z], 1)
    e, r = part_capsules([cyl])
    assert r[0] == pytest.approx(0.1, rel=1e-6) and np.allclose(np.sort(e[0, :, 2]), [0.1, 0.9], atol=1e-6)

"""The motion-clustering initializer: its pieces of math on small arrays, then the stage on studio
exercise captures, scored against the studio's part labels like the dominant-motion initializer."""

from __future__ import annotations

import numpy as np
import pytest
from test_segmentation_studio import scores

from kinehull.geometry.rigid import rotvec_matrix
from kinehull.pipeline import build_pipeline
from kinehull.runner import RunError, run_pipeline
from kinehull_plugins.segmentation.clustering import (
    consensus_clusters,
    contour_pieces,
    piece_groups,
    point_moments,
    spread_seeds,
    trajectory_distances,
)


def test_contour_pieces_cut_each_contour_into_runs_of_samples():
    camera = np.array([0, 0, 0, 0, 0, 1, 1, 0])
    contour = np.array([0, 0, 0, 0, 1, 0, 0, 0])
    index = np.array([0, 1, 3, 4, 0, 0, 5, 7])  # sample 2 gave no CSP
    pos = np.arange(24, dtype=float).reshape(8, 3)
    p = contour_pieces(camera, contour, index, pos, 4)
    # camera 0 contour 0: samples 0-3 (rows 0, 1, 2), 4-7 (rows 3, 7); contour 1; camera 1: 0-3, 4-7
    assert len(p) == 5
    same = [[0, 1, 2], [3, 7], [4], [5], [6]]
    for rows in same:
        assert len(set(p.piece[rows])) == 1
    assert len({p.piece[r[0]] for r in same}) == 5
    np.testing.assert_array_equal(p.size[p.piece[[0, 3, 4, 5, 6]]], [3, 2, 1, 1, 1])
    np.testing.assert_allclose(p.centroid[p.piece[3]], pos[[3, 7]].mean(0))
    np.testing.assert_array_equal(p.camera[p.piece[[0, 5]]], [0, 1])
    np.testing.assert_array_equal(p.rows(np.array([p.piece[3]])), [3, 7])
    with pytest.raises(ValueError, match="at least 1"):
        contour_pieces(camera, contour, index, pos, 0)


def test_seeds_spread_and_groups_take_the_nearest_pieces_of_other_cameras():
    rng = np.random.default_rng(0)
    blob = rng.normal(0, 0.01, (50, 3))
    far = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    pts = np.concatenate([blob, far])
    seeds = spread_seeds(pts, 3, np.random.default_rng(1))
    assert {50, 51} <= set(seeds.tolist())  # the far points are picked, not three of the blob
    np.testing.assert_array_equal(seeds, spread_seeds(pts, 3, np.random.default_rng(1)))
    # one piece per row; row 4 is nearest the seed but seen by the seed's own camera
    xyz = np.array([[0, 0, 0], [0.1, 0, 0], [5, 0, 0], [0.3, 0, 0], [0.05, 0, 0]])
    p = contour_pieces(np.array([0, 1, 1, 2, 0]), np.zeros(5, int), np.array([0, 0, 1, 0, 1]), xyz, 1)
    assert len(p) == 5
    (g,) = piece_groups(p, np.array([p.piece[0]]), 3)
    np.testing.assert_array_equal(g, p.piece[[0, 1, 3]])


def test_trajectory_distances_are_the_rms_displacement_difference_over_both_groups_points():
    rng = np.random.default_rng(2)
    pts = [rng.normal([0, 0, 1], 0.05, (7, 3)), rng.normal([0.3, 0.1, 1], 0.05, (4, 3))]
    group = np.repeat([0, 1], [7, 4])
    poses = np.tile(np.eye(4), (2, 3, 1, 1))  # (S=2 groups, F=3 frames)
    for f in range(3):
        poses[1, f, :3, :3] = rotvec_matrix(np.array([0.1 * f, 0.2, 0]))
        poses[1, f, :3, 3] = [0.01 * f, 0, 0.02]
    count, mean, second = point_moments(np.concatenate(pts), group, 2)
    np.testing.assert_array_equal(count, [7, 4])
    D = trajectory_distances(poses, count, mean, second, clip=np.inf)
    both = np.concatenate(pts)
    brute = np.mean(
        [np.sqrt((((both @ poses[1, f, :3, :3].T + poses[1, f, :3, 3]) - both) ** 2).sum(1).mean()) for f in range(3)]
    )
    np.testing.assert_allclose(D[0, 1], brute, rtol=1e-9)
    np.testing.assert_allclose(D, D.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(D), 0, atol=1e-7)
    clipped = trajectory_distances(poses, count, mean, second, clip=0.01)
    assert clipped[0, 1] <= 0.01


def test_consensus_clusters_give_a_small_limb_its_own_cluster():
    rng = np.random.default_rng(3)
    # 30 body tracks spread a little, 3 limb tracks far from them and near each other, 2 outliers
    X = np.concatenate([rng.normal(0, 0.01, (30, 2)), rng.normal([1, 0], 0.01, (3, 2)), [[5.0, 5.0], [-5.0, 3.0]]])
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    medoids, assign = consensus_clusters(D, 2, radius=0.05)
    assert (assign[:30] == 0).all() and (assign[30:33] == 1).all() and (assign[33:] == -1).all()
    assert medoids[0] < 30 and 30 <= medoids[1] < 33
    np.testing.assert_array_equal(consensus_clusters(D, 2, radius=0.05)[1], assign)  # no seed: deterministic
    with pytest.raises(ValueError, match="1 clusters of 2 motions, fewer than 2"):
        consensus_clusters(np.array([[0.0, 0.0], [0.0, 0.0]]), 2, radius=0.05)


# --- the stage on studio exercises ---------------------------------------------------------------

SOURCE = {"frames": 6, "width": 160, "height": 120, "light": "lambert"}


def pipeline(motion: str, source: dict, init: dict | None = None) -> dict:
    nodes = {
        "source": {"kind": "source", "plugin": "studio", "params": {**source, "motion": motion}},
        "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
        "cluster": {
            "kind": "initializer",
            "plugin": "motion-clustering",
            "inputs": {"points": "csp.points", "sequence": "source.sequence"},
            "params": init or {},
        },
    }
    return {"nodes": nodes}


def test_motion_clustering_segments_the_shoulder_exercise(registry, tmp_path, monkeypatch):
    from kinehull.artifacts import RigidMotions, Segmentation, SurfacePoints
    from kinehull.recording.mcap_store import read_run
    from kinehull_plugins.segmentation import clustering_stage

    # The stage must run its two-way rounds (the labels of this short capture come out alike without them).
    calls = []
    two_way = clustering_stage.two_way_parts

    def counted(*args, **kwargs):
        calls.append(1)
        return two_way(*args, **kwargs)

    monkeypatch.setattr(clustering_stage, "two_way_parts", counted)
    motion = "exercise:left_shoulder"
    result = run_pipeline(
        build_pipeline(pipeline(motion, SOURCE, {"samples": 12}), registry),
        tmp_path / "run",
        registry,
        log=lambda s: None,
    )
    points, seg = result.output("csp", "points"), result.output("cluster", "segmentation")
    motions = result.output("cluster", "motions")
    assert isinstance(points, SurfacePoints) and isinstance(seg, Segmentation) and isinstance(motions, RigidMotions)
    seg.check_points(points)
    assert seg.part_names == motions.part_names == ("dominant", "other")
    every = np.concatenate(seg.labels)
    assert (every == 0).sum() > (every == 1).sum() > 0  # part 0 is the largest
    assert motions.poses.shape == (2, 6, 4, 4) and np.allclose(motions.poses[:, 0], np.eye(4))
    s = scores(motion, points, seg)
    # A coarse, fast setting (6 frames, 12 groups); the 20-frame figures are in docs/segmentation.md.
    # measured: right 0.989, neither 0.035, recall 0.80 (22 s on the loaded 2-core machine)
    assert s["right"] >= 0.97 and s["neither"] <= 0.08 and s["recall"] >= 0.6, s
    assert read_run(tmp_path / "run" / "run.mcap").output("cluster", "segmentation").same_as(seg)
    assert len(calls) == clustering_stage.ClusterOptions.two_way


def small_inputs(registry, tmp_path, motion: str, source: dict):
    from kinehull_plugins.segmentation.inputs import frame_inputs

    raw = pipeline(motion, source)
    del raw["nodes"]["cluster"]
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    points, sequence = r.output("csp", "points"), r.output("source", "sequence")
    csps, frames = frame_inputs(points, sequence)  # type: ignore[arg-type]
    pieces = [
        contour_pieces(f["camera"], f["contour"], f["contour_index"], f["positions"], 8)
        for f in points.frames  # type: ignore[union-attr]
    ]
    return csps, [f.with_label(str(k)) for k, f in enumerate(frames)], pieces


def test_batched_group_fits_match_the_aligner_one_group_at_a_time(registry, tmp_path):
    from kinehull_plugins.aligner.align import AlignOptions, align_pair
    from kinehull_plugins.aligner.csp_set import CSPSet
    from kinehull_plugins.aligner.visibility import pair_weights
    from kinehull_plugins.segmentation.group_fit import (
        CSPGroups,
        GroupFit,
        adopt_neighbours,
        fit_best,
        fit_groups,
        group_costs,
        group_weights,
    )

    csps, frames, pieces = small_inputs(
        registry, tmp_path, "exercise:left_elbow", {"frames": 2, "width": 160, "height": 120}
    )
    seeds = spread_seeds(pieces[0].centroid, 8, np.random.default_rng(0))
    rows = [pieces[0].rows(g) for g in piece_groups(pieces[0], seeds, 4)]
    groups = CSPGroups.of(csps[0], rows)
    np.testing.assert_array_equal(groups.sizes(), [len(r) for r in rows])
    options = AlignOptions(min_csps=0, levels=2, max_iters=15, reweights=2)
    init = np.tile(np.eye(4), (8, 1, 1))
    init[1, :3, 3] = [0.01, 0, 0]
    fit = fit_groups(groups, frames[0], frames[1], init, options)
    none = CSPSet(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, len(frames[1].cameras)), bool))
    serial = np.stack(
        [
            align_pair(csps[0].subset(r), frames[0], none, frames[1], init=init[g], options=options)[0]
            for g, r in enumerate(rows)
        ]
    )
    # The same objective and minima: the batched LM pivots its steps about the moving centroid, so on
    # the flat minimum of a small group it may stop elsewhere, but on most groups it agrees.
    shift = np.sqrt(
        np.bincount(groups.group, ((groups.moved(fit.motions) - groups.moved(serial)) ** 2).sum(1)) / groups.sizes()
    )
    assert (shift < 0.002).sum() >= 6, shift
    costs = [group_costs(groups, frames[0], frames[1], M, options) for M in (fit.motions, serial)]
    assert np.median(costs[0] / costs[1]) < 1.02, costs
    for g, r in enumerate(rows):
        w = group_weights(groups, frames[0], frames[1], fit.motions, 1.5, "transfer")[groups.group == g]
        np.testing.assert_allclose(
            w, pair_weights(csps[0].subset(r), frames[0], frames[1], fit.motions[g], 1.5, "transfer")
        )
    # Several starts: each group keeps the fit of least cost, never worse than the single start's.
    best = fit_best(groups, frames[0], frames[1], np.stack([init, np.tile(np.eye(4), (8, 1, 1))]), options)
    assert (best.cost <= fit.cost * (1 + 1e-9)).all()
    # A group whose fit is 8 cm off takes its neighbour's motion (and refits from it).
    lost = best.motions.copy()
    lost[3, :3, 3] += [0.08, 0, 0]
    cost = group_costs(groups, frames[0], frames[1], lost, options)
    others = [g for g in range(8) if g != 3]
    moved = [shift_of(groups, best.motions, g, 3) for g in others]
    assert min(moved) < 0.03, moved  # some group moves group 3's CSPs nearly as group 3's own fit does
    neighbours = np.arange(8)[:, None]  # the others' only neighbour is themselves: nothing to adopt
    neighbours[3] = others[int(np.argmin(moved))]
    adopted = adopt_neighbours(groups, frames[0], frames[1], GroupFit(lost, cost, 0), neighbours, options)
    assert groups.shift(adopted, best.motions)[3] < 0.02
    assert group_costs(groups, frames[0], frames[1], adopted, options)[3] < cost[3]
    np.testing.assert_array_equal(np.delete(adopted, 3, 0), np.delete(lost, 3, 0))  # the good fits stay


def shift_of(groups, motions: np.ndarray, a: int, b: int) -> float:
    """How far group b's members move under group a's motion against under its own (metres RMS)."""
    return float(groups.shift(motions[[a] * groups.n], motions)[b])


def test_the_continuity_score_counts_a_fit_far_from_the_prediction_more():
    from kinehull_plugins.aligner.csp_set import CSPSet
    from kinehull_plugins.segmentation.group_fit import CSPGroups, continuity_score

    pts = np.random.default_rng(4).normal(0, 0.05, (10, 3))
    groups = CSPGroups.of(CSPSet(pts, np.zeros((10, 3)), np.ones((10, 2), bool)), [np.arange(5), np.arange(5, 10)])
    near = np.tile(np.eye(4), (2, 1, 1))
    motions = near.copy()
    motions[1, :3, 3] = [0.0, 0.3, 0.0]  # 30 cm from the prediction
    cost = np.array([2.0, 1.0])
    np.testing.assert_allclose(continuity_score(groups, cost, motions, near, 0.3), [2.0, 2.0])
    np.testing.assert_array_equal(continuity_score(groups, cost, motions, None, 0.3), cost)
    np.testing.assert_array_equal(continuity_score(groups, cost, motions, near, np.inf), cost)


def test_the_same_seed_gives_the_same_parts(registry, tmp_path):
    from kinehull_plugins.segmentation.clustering_stage import ClusterOptions, motion_clustering

    csps, frames, pieces = small_inputs(
        registry, tmp_path, "exercise:left_shoulder", {"frames": 3, "width": 96, "height": 72}
    )
    options = ClusterOptions(samples=6, pieces_per_group=3, min_group_csps=12, outlier_distance=0.01)
    runs = [motion_clustering(csps, frames, pieces[0], options, np.random.default_rng(7)) for _ in range(2)]
    for a, b in zip(runs[0].labels, runs[1].labels):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(runs[0].poses, runs[1].poses)
    np.testing.assert_array_equal(runs[0].tracks, runs[1].tracks)
    assert runs[0].poses.shape == (2, 3, 4, 4)
    np.testing.assert_array_equal(runs[0].poses[:, 0], np.tile(np.eye(4), (2, 1, 1)))
    assert runs[0].tracks.shape[1:] == (3, 4, 4) and len(runs[0].assign) == len(runs[0].tracks)


def test_nothing_moving_is_refused_after_every_draw(registry, tmp_path, capsys):
    """A sampling whose clusters do not move apart is drawn again (``draws``, seeded afresh) before
    the refusal: on a turntable every draw fails, and each failed draw but the last is reported."""
    raw = pipeline(
        "turntable:5",
        {"frames": 3, "width": 96, "height": 72},
        {"samples": 6, "pieces_per_group": 3, "min_group_csps": 12, "draws": 2},
    )
    with pytest.raises(RunError, match=r"in 2 sampling\(s\) the 2 motion clusters .*nothing seems to move differently"):
        run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    err = capsys.readouterr().err
    assert "sampling 1 of 2" in err and "sampling 2 of 2" not in err


def test_too_few_contour_pieces_is_refused(registry, tmp_path):
    raw = pipeline("exercise:left_shoulder", {"frames": 2, "width": 96, "height": 72}, {"min_group_csps": 5000})
    with pytest.raises(RunError, match="frame 0: 0 groups of 5000\\+ CSPs .* fewer than the 2 parts"):
        run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)


def test_two_way_fits_hold_the_arm_where_the_one_way_fit_loses_it(registry, tmp_path):
    """The right shoulder exercise (20 frames, 160x120): from frame 9 on, frame 0's arm CSPs fitted
    one-way into frame t have a minimum far from the truth even from the true motion (the silhouettes
    there do not hold them); the two-way fit, with frame t's arm CSPs carried back to frame 0, holds
    the arm from its own predictions, also where the labels lost it. Measured: one-way 23 and 48 cm
    off in frames 9 and 13; two-way 0-4 cm in frames 0-13."""
    from kinehull_plugins.evaluation.articulated import moved_parts
    from kinehull_plugins.evaluation.articulated_plugin import true_csp_parts
    from kinehull_plugins.segmentation.clustering_stage import ClusterOptions, two_way_parts
    from kinehull_plugins.segmentation.group_fit import CSPGroups, fit_groups
    from kinehull_plugins.segmentation.inputs import frame_inputs
    from kinehull_plugins.studio.truth import StudioTruth

    raw = pipeline("exercise:right_shoulder", {"frames": 20, "width": 160, "height": 120})
    del raw["nodes"]["cluster"]
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    points, gt = r.output("csp", "points"), r.output("source", "ground_truth")
    csps, frames = frame_inputs(points, r.output("source", "sequence"))  # type: ignore[arg-type]
    labels = [np.where(t >= 0, np.isin(t, moved_parts("right_shoulder")), -1) for t in true_csp_parts(gt, points)]
    truth = StudioTruth.from_artifact(gt)  # type: ignore[arg-type]
    true = np.stack([truth.relative_motions(0), truth.relative_motions(truth.tree.subtree("right_shoulder")[0])])
    arm = csps[0].subset(np.flatnonzero(labels[0] == 1))
    centre = arm.positions.mean(0)

    def off(M: np.ndarray, t: int) -> float:  # metres the arm's centroid is from its true place
        return float(np.linalg.norm(M[:3, :3] @ centre + M[:3, 3] - true[1, t, :3, :3] @ centre - true[1, t, :3, 3]))

    options = ClusterOptions()
    one = CSPGroups.of(arm, [np.arange(len(arm))])
    lost = [off(fit_groups(one, frames[0], frames[t], true[1, t][None], options.align).motions[0], t) for t in (9, 13)]
    assert min(lost) > 0.15, lost
    F = 14  # the frames up to the worst one-way fit
    poses = true[:, :F].copy()
    poses[:, 9:] = np.eye(4)  # the track lost from frame 9 on: the fits start from their own predictions
    # ... and lost in the labels too (none of the arm's CSPs won there): those frames are thin, so the
    # arm's CSPs there are chosen afresh from its prediction, and one round carries the track through.
    # Measured: 0-4 cm; with the labels as they are (thin_share 0) 20-56 cm off in frames 9-13.
    thinned = [np.where(lab == 1, -1, lab) if t >= 9 else lab for t, lab in enumerate(labels[:F])]
    fit = two_way_parts(csps[:F], frames[:F], poses, thinned, options)
    held = [off(fit[1, t], t) for t in range(F)]
    assert max(held) < 0.08 and np.median(held[9:]) < 0.05, held

"""The chain body model (EM) -> tracker -> evaluation: the conventions the two ends must share, which
the tracker's own tests (the true surface as the model) cannot see."""

from __future__ import annotations

import dataclasses

import numpy as np

from kinehull.cli import DEMO_BODY_MODEL, DEMO_BODY_MODEL_SETTINGS, DEMO_MOCAP, DEMO_MOCAP_SETTINGS, PIPELINES
from kinehull.pipeline import load_pipeline
from kinehull.registry import Registry
from kinehull_plugins.studio.body import BODY_SHAPE, ArticulatedHuman
from kinehull_plugins.tracker.accuracy import hinge_signs, pose_accuracy


def test_a_reversed_hinge_axis_is_the_same_bend_not_twice_the_error() -> None:
    """A built model's hinge axis may point against the body's (the demo's four did): the same pose
    then has the opposite hinge angles. Compared as they were, a 50 deg bend counted 100 deg."""
    truth = ArticulatedHuman().tree
    flipped = dataclasses.replace(truth, hinge_axes=-truth.hinge_axes)
    signs = hinge_signs(flipped, truth)
    hinge_dofs = [sl.start for j, sl in enumerate(list(truth.dof_slices().values())[2:]) if truth.is_hinge[j]]
    assert sorted(np.flatnonzero(signs < 0).tolist()) == hinge_dofs
    assert (hinge_signs(truth, truth) == 1).all()
    true = np.zeros((2, truth.n_dof))
    true[:, 5] = 0.9
    true[:, hinge_dofs] = np.radians([[10.0, 20, 30, 40], [50, 60, 70, 80]])
    est = true * signs  # the same physical pose in the flipped model's angles
    np.testing.assert_allclose(flipped.joint_centres(est), truth.joint_centres(true), atol=1e-12)
    acc = pose_accuracy(flipped, est, truth, true)
    np.testing.assert_allclose(acc.angle_deg, 0.0, atol=1e-9)
    np.testing.assert_allclose(acc.position_mm, 0.0, atol=1e-9)


def test_the_clip_is_lit_as_the_model_was_built(registry: Registry) -> None:
    """The model's colours are what the acquisition's light made. The demo tracked a Lambert-lit clip
    with an albedo model: the legs' twist came out 8-15 deg off from frame 0 (hips 8.6 and 8.9 deg
    RMSE) and the torso 10 mm aside; lit alike, 0.8 and 1.4 deg (docs/tracking.md)."""
    model, _ = load_pipeline(PIPELINES / DEMO_BODY_MODEL, registry, DEMO_BODY_MODEL_SETTINGS)
    clip, _ = load_pipeline(PIPELINES / DEMO_MOCAP, registry, DEMO_MOCAP_SETTINGS)
    assert clip.nodes["source"].params.light == model.nodes["source"].params.light  # type: ignore[attr-defined]


def test_body_shape_and_studio_subject_share_hinges() -> None:
    """hinge_signs compares axes joint by joint: the builder's tree shape and the studio's agree."""
    assert BODY_SHAPE.joint_names == ArticulatedHuman().tree.joint_names
    assert BODY_SHAPE.hinge_names == ArticulatedHuman().tree.hinge_names

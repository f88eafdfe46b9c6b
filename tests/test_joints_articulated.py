"""``joints/articulated-lm``: the joint refined against the images with the child aligned about it.

Its derivatives against finite differences, then a small studio elbow (160x120) whose child motions
come from a hinge tilted and shifted off the true one: the free Eq. 9 solve finds the wrong hinge,
the constrained fit against the images the true one; a ball joint stays a ball; bad inputs name
the joint."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from aligner_fixtures import SMALL_MOTION, frame, key
from scipy.spatial.transform import Rotation

from kinehull.artifacts import Joint, RigidMotions, Segmentation
from kinehull.pipeline import build_pipeline
from kinehull.runner import run_pipeline
from kinehull.stage import Context, StageError
from kinehull_plugins.aligner.error_model import ErrorOptions
from kinehull_plugins.evaluation.articulated import joint_error
from kinehull_plugins.evaluation.plugin import studio_truth
from kinehull_plugins.joints.articulated import Articulation, FrameTerm, _twists_at, twist_angles
from kinehull_plugins.joints.articulated_stage import ArticulatedLmJoint, ArticulatedParams
from kinehull_plugins.segmentation.inputs import frames_subset
from kinehull_plugins.studio.body import HINGE_NAMES, JOINT_NAMES

# --- derivatives ----------------------------------------------------------------------------------


def _twist(K1: np.ndarray, K0: np.ndarray) -> np.ndarray:
    """(T, 6) (ω, v) of ``K1 K0⁻¹`` (small): ``X -> X + ω × X + v``."""
    D = K1 @ np.linalg.inv(K0)
    w = Rotation.from_matrix(D[:, :3, :3]).as_rotvec()
    return np.concatenate([w, D[:, :3, 3]], axis=1)


@pytest.mark.parametrize("hinge", [True, False])
def test_twist_jacobians_match_finite_differences(hinge):
    rng = np.random.default_rng(3)
    c = np.array([0.1, -0.2, 1.1])
    if hinge:
        base = Articulation.hinge(c, np.array([0.3, 0.8, -0.5]), rng.uniform(-1.5, 1.5, 5))
    else:
        base = Articulation(c, rng.normal(size=(5, 3)) * 0.8)
    x = rng.normal(size=base.n_params) * 0.05  # away from base's zero: the chained Jacobian of _twists_at
    moved = base.at(x)
    D = _twists_at(base, moved, x)
    h = 1e-6
    for k in range(base.n_params):
        e = np.zeros(base.n_params)
        e[k] = h
        numeric = (
            _twist(base.at(x + e).relative(), moved.relative()) - _twist(base.at(x - e).relative(), moved.relative())
        ) / (2 * h)
        np.testing.assert_allclose(D[:, :, k], numeric, atol=1e-6)


def test_twist_angles_of_a_hinge_are_its_angles():
    a = np.array([0.0, 0.6, 0.8])
    th = np.array([-2.0, -0.3, 0.0, 0.4, 2.5])
    R = Rotation.from_rotvec(np.outer(th, a)).as_matrix()
    np.testing.assert_allclose(twist_angles(R, a), th, atol=1e-12)


def test_frame_gradient_matches_finite_differences():
    f1, c1 = frame(key(np.eye(4)), "0")
    f2, c2 = frame(key(SMALL_MOTION), "1")
    P = np.eye(4)
    P[:3, 3] = [0.01, -0.02, 0.0]
    K = np.linalg.inv(P) @ SMALL_MOTION  # the child's motion into frame 2 is then SMALL_MOTION
    K0 = Articulation(np.array([0.0, 0.0, 1.0]), np.array([[0.02, -0.03, 0.05]])).relative()[0] @ K
    term = FrameTerm(c1, f1, c2, f2, P, K0, ErrorOptions(), "cauchy", 5.0)
    n = term.normal(K0)
    h = 1e-6
    numeric = []
    for e in np.eye(6) * h:
        plus, minus = (Articulation(np.zeros(3), s * e[None, :3]).relative()[0] for s in (1, -1))
        plus[:3, 3] += e[3:]
        minus[:3, 3] -= e[3:]
        numeric.append((term.cost(plus @ K0) - term.cost(minus @ K0)) / (2 * h))
    # Bilinear interpolation has kinks at pixel boundaries: close, not exact (as test_aligner_error).
    assert np.linalg.norm(2 * n.g - numeric) / np.linalg.norm(numeric) < 0.02
    assert np.isclose(n.cost, term.cost(K0))


# --- a small studio elbow -------------------------------------------------------------------------

SOURCE = {"frames": 10, "width": 160, "height": 120}


@lru_cache(maxsize=2)
def studio_case(motion: str) -> dict:
    """The exercise's CSPs, images, true segmentation and true motions (studio-truth), 160x120."""
    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": {**SOURCE, "motion": motion}},
            "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
            "truth": {
                "kind": "segmentation",
                "plugin": "studio-truth",
                "inputs": {
                    "points": "csp.points",
                    "sequence": "source.sequence",
                    "ground_truth": "source.ground_truth",
                },
            },
        }
    }
    import tempfile

    from kinehull.registry import load_registry

    registry = load_registry()
    out = Path(tempfile.mkdtemp()) / "run"
    res = run_pipeline(build_pipeline(raw, registry), out, registry, log=lambda s: None)
    truth = studio_truth(res.output("source", "ground_truth"))
    name = truth.exercise_joint
    k = JOINT_NAMES.index(name)
    axis = truth.hinge_axes[0, HINGE_NAMES.index(name)] if name in HINGE_NAMES else None
    return {
        "points": res.output("csp", "points"),
        "sequence": res.output("source", "sequence"),
        "segmentation": res.output("truth", "segmentation"),
        "motions": res.output("truth", "motions"),
        "centre": truth.joint_centres[0, k],
        "axis": axis,
    }


def context(tmp_path: Path) -> Context:
    from kinehull.registry import load_registry

    registry = load_registry()

    def make(kind: str, slot):  # type: ignore[no-untyped-def]
        stage = registry.get(kind, slot.plugin)
        return stage(stage.Params.model_validate(slot.params))

    def unused(*args: object) -> None:
        raise AssertionError("not used")

    return Context("joint", tmp_path, unused, lambda *a: None, unused, make)


def hinged_about(motions: RigidMotions, centre: np.ndarray, axis: np.ndarray) -> RigidMotions:
    """The motions with the child's replaced by the parent's turned about (centre, axis) by the child's
    true hinge angles: every frame consistent with that (wrong) hinge, so Eq. 9 finds it exactly."""
    P, C = motions.poses
    rel = np.swapaxes(P[:, :3, :3], 1, 2) @ C[:, :3, :3]
    K = Articulation.hinge(centre, axis, twist_angles(rel, axis)).relative()
    poses = np.stack([P, P @ K])
    return RigidMotions(poses, motions.part_names, motions.frame_names, 0, motions.residuals)


def tilted(axis: np.ndarray, deg: float) -> np.ndarray:
    ortho = np.cross(axis, [0.0, 0.0, 1.0])
    return Rotation.from_rotvec(np.radians(deg) * ortho / np.linalg.norm(ortho)).apply(axis)


def errors(j: Joint, case: dict) -> tuple[float, float]:
    e = joint_error(j.centre, j.axis, case["centre"], case["axis"])
    return e.line_mm, e.axis_deg


def test_the_images_correct_a_hinge_the_free_motions_tilt(tmp_path):
    case = studio_case("exercise:left_elbow")
    wrong_axis = tilted(case["axis"], 8.0)
    off = np.cross(case["axis"], wrong_axis)
    motions = hinged_about(case["motions"], case["centre"] + 0.02 * off / np.linalg.norm(off), wrong_axis)
    ctx = context(tmp_path)
    stage = ArticulatedLmJoint(ArticulatedParams(joint="left_elbow"))
    out = stage.run(ctx, motions, case["points"], case["segmentation"], case["sequence"])
    start_line, start_axis = errors(out["start"]["left_elbow"], case)
    line, axis = errors(out["joints"]["left_elbow"], case)
    # measured: the start 20.0 mm off its line, 8.0 deg; refined 6.1 mm, 1.27 deg. From the true
    # motions it ends at the same place (6.1 mm, 1.30 deg): the image error's own optimum at 160x120.
    assert start_axis > 7.5 and start_line > 19
    assert axis < 2.0 and line < 9
    # the centre: the start 20.9 mm off, refined 6.3 mm (the middle of the CSPs about the axis)
    assert np.linalg.norm(out["joints"]["left_elbow"].centre - case["centre"]) * 1000 < 9
    j = out["joints"]["left_elbow"]
    assert j.rank == 2 and j.anchor == "csp-surface" and j.singular_values[2] < 1e-9 * j.singular_values[0]
    # The constrained child motions are the parent's turned about the refined hinge.
    refined = out["motions"]
    P, C = refined.poses
    assert np.allclose(P, motions.poses[0]) and np.allclose(C[0], np.eye(4))
    moved = (C[:, :3, :3] @ j.centre + C[:, :3, 3]) - (P[:, :3, :3] @ j.centre + P[:, :3, 3])
    assert np.abs(moved).max() < 1e-9
    assert any("turned the hinge axis" in w for w in ctx.warnings)  # 8 deg off its start
    # Deterministic.
    again = stage.run(context(tmp_path), motions, case["points"], case["segmentation"], case["sequence"])
    assert np.array_equal(again["joints"]["left_elbow"].centre, j.centre)


def test_a_ball_joint_stays_a_ball_near_its_centre(tmp_path):
    case = studio_case("exercise:left_shoulder")
    ctx = context(tmp_path)
    out = ArticulatedLmJoint(ArticulatedParams(joint="left_shoulder")).run(
        ctx, case["motions"], case["points"], case["segmentation"], case["sequence"]
    )
    j = out["joints"]["left_shoulder"]
    assert j.rank == 3 and j.axis is None and j.anchor == "none"
    # measured: the start (the true motions) exact, refined 4.8 mm: the image error's optimum at 160x120
    assert np.linalg.norm(j.centre - case["centre"]) * 1000 < 8
    assert not [w for w in ctx.warnings if "refinement" in w]


def test_bad_inputs_are_errors_naming_the_joint_and_a_hidden_child_keeps_the_start(tmp_path):
    case = studio_case("exercise:left_elbow")
    stage = ArticulatedLmJoint(ArticulatedParams(joint="left_elbow"))
    seg = case["segmentation"]
    only_child_gone = Segmentation.for_points(
        case["points"],
        [np.where(lab == 1, 0, lab) if t == 0 else lab for t, lab in enumerate(seg.labels)],
        seg.part_names,
    )
    ctx = context(tmp_path)
    kept = stage.run(ctx, case["motions"], case["points"], only_child_gone, case["sequence"])
    assert ctx.warnings == [
        "joint 'left_elbow': the reference frame '000000' has 0 usable CSPs of the child part 'other', "
        "fewer than 6: the start's joint is kept, not refined"
    ]
    assert kept["joints"]["left_elbow"] is kept["start"]["left_elbow"] and kept["motions"] is case["motions"]
    with pytest.raises(StageError, match="joint 'left_elbow': 10 frames of points and 9 of images for 10"):
        stage.run(
            context(tmp_path),
            case["motions"],
            case["points"],
            seg,
            frames_subset(case["points"], case["sequence"], np.arange(9))[1],
        )
    with pytest.raises(StageError, match="joint 'left_elbow': parent 0 and child 2"):
        ArticulatedLmJoint(ArticulatedParams(joint="left_elbow", child=2)).run(
            context(tmp_path), case["motions"], case["points"], seg, case["sequence"]
        )


# --- in the body model builder ----------------------------------------------------------------------

TINY = ["--frames", "4", "--cameras", "4", "--width", "96", "--height", "72"]


def test_the_body_model_builder_runs_the_refinement_with_each_exercises_images(tmp_path):
    """The builder's joints slot set to articulated-lm (with the studio-truth segmentation): it gets
    each exercise's labels and images, so its joints move off the exact ones of the true motions,
    whose Eq. 8 mismatch at the refined joint (``residual_mm``) then is no longer 0. (At 96x72 with
    4 cameras the images fix a joint worse than the true motions do: plumbing only.)"""
    from kinehull.cli import main

    folder = tmp_path / "acq"
    assert main(["studio", "render", "--acquisition", str(folder), *TINY]) == 0
    out = tmp_path / "run"
    settings = ["model.segmentation.plugin=studio-truth", "model.joints.plugin=articulated-lm"]
    argv = ["run", "body_model", "--data", str(folder), "--out", str(out)]
    assert main([*argv, *(x for s in settings for x in ("--set", s))]) == 0
    joints = json.loads((out / "artifacts" / "joints.json").read_text())
    assert set(joints) == set(JOINT_NAMES)
    assert all((joints[j]["axis"] is None) == (j not in HINGE_NAMES) for j in JOINT_NAMES)
    # measured: 7 of the 8 refined (5.8-57 mm of mismatch); the left elbow's limb is hidden in its
    # reference frame (4 CSPs), so it keeps the start (1e-13 mm)
    refined = [j for j in JOINT_NAMES if joints[j]["residual_mm"] > 0.1]
    assert len(refined) >= 5, joints

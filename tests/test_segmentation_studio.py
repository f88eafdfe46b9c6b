"""The dominant-motion initializer end to end on small studio exercise captures, scored against the
studio's per-pixel part labels."""

from __future__ import annotations

import re

import numpy as np
import pytest

from kinehull.artifacts import RigidMotions, Segmentation, SurfacePoints
from kinehull.pipeline import build_pipeline
from kinehull.recording.mcap_store import read_run
from kinehull.runner import RunError, run_pipeline
from kinehull.stage import Context, StageError
from kinehull_plugins.segmentation import NEITHER, OTHER, csp_true_labels
from kinehull_plugins.segmentation.plugin import DominantMotion, DominantMotionParams
from kinehull_plugins.sources.studio import StudioParams
from kinehull_plugins.studio.body import PART_NAMES
from kinehull_plugins.studio.capture import LABEL_BACKGROUND, StudioCapture

SOURCE = {"frames": 6, "width": 160, "height": 120, "light": "lambert"}
#: The studio parts that move in each exercise (the "other" part); the rest is the dominant one.
MOVING = {
    "exercise:left_shoulder": ("left_upper_arm", "left_lower_arm"),
    "exercise:left_elbow": ("left_lower_arm",),
}


def pipeline(motion: str) -> dict:
    return {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": {**SOURCE, "motion": motion}},
            "csp": {"kind": "csp", "plugin": "bounding-edge", "inputs": {"sequence": "source.sequence"}},
            "init": {
                "kind": "initializer",
                "plugin": "dominant-motion",
                "inputs": {"points": "csp.points", "sequence": "source.sequence"},
            },
        }
    }


def scores(motion: str, points: SurfacePoints, seg: Segmentation) -> dict[str, float]:
    """right: share of the CSPs given a part that are on their true part (of those with a true
    label); neither: share of all CSPs labelled neither; recall: share of the moving part's CSPs
    labelled other."""
    cap = StudioCapture(StudioParams(**SOURCE, motion=motion).spec())
    moving = [PART_NAMES.index(p) for p in MOVING[motion]]
    right = given = n_neither = total = n_moving = found = 0
    for k, f in enumerate(points.frames):
        _, _, labels = cap.render_frame(k)
        true = csp_true_labels(f["positions"], f["camera"], cap.cameras, labels, LABEL_BACKGROUND)
        want = np.where(np.isin(true, moving), OTHER, 0)
        lab = seg.labels[k]
        known = true >= 0
        decided = known & (lab != NEITHER)
        right += int((lab[decided] == want[decided]).sum())
        given += int(decided.sum())
        n_neither += int((lab == NEITHER).sum())
        total += len(lab)
        n_moving += int((known & (want == OTHER)).sum())
        found += int((known & (want == OTHER) & (lab == OTHER)).sum())
    return {"right": right / given, "neither": n_neither / total, "recall": found / n_moving}


@pytest.mark.parametrize(
    ("motion", "min_right", "max_neither", "min_recall"),
    [
        # measured (6 frames, 160x120, 8 cameras, Lambertian light): right 0.988, neither 0.051,
        # recall 0.83
        ("exercise:left_shoulder", 0.97, 0.10, 0.65),
        # measured: right 0.979, neither 0.067, recall 0.62 (a smaller limb)
        ("exercise:left_elbow", 0.96, 0.10, 0.45),
    ],
)
def test_dominant_motion_segments_an_exercise(registry, tmp_path, motion, min_right, max_neither, min_recall):
    result = run_pipeline(build_pipeline(pipeline(motion), registry), tmp_path / "run", registry, log=lambda s: None)
    points = result.output("csp", "points")
    seg = result.output("init", "segmentation")
    assert isinstance(points, SurfacePoints) and isinstance(seg, Segmentation)
    seg.check_points(points)
    assert seg.part_names == ("dominant", "other")
    s = scores(motion, points, seg)
    assert s["right"] >= min_right and s["neither"] <= max_neither and s["recall"] >= min_recall, s
    recorded = read_run(tmp_path / "run" / "run.mcap").output("init", "segmentation")
    assert recorded.same_as(seg)


def test_a_given_dominant_motion_is_used_and_runs_are_deterministic(registry, tmp_path):
    motion = "exercise:left_shoulder"
    raw = pipeline(motion)
    raw["nodes"]["align"] = {
        "kind": "aligner",
        "plugin": "temporal-sfs-lm",
        "inputs": {"points": "csp.points", "sequence": "source.sequence"},
    }
    raw["nodes"]["init"]["inputs"]["motions"] = "align.motions"
    runs = [
        run_pipeline(build_pipeline(raw, registry), tmp_path / f"r{i}", registry, log=lambda s: None) for i in (0, 1)
    ]
    given = runs[0].output("align", "motions")
    used = runs[0].output("init", "motions")
    assert isinstance(given, RigidMotions) and isinstance(used, RigidMotions)
    np.testing.assert_array_equal(used.poses, given.poses)
    seg = runs[0].output("init", "segmentation")
    assert isinstance(seg, Segmentation) and seg.same_as(runs[1].output("init", "segmentation"))
    s = scores(motion, runs[0].output("csp", "points"), seg)  # type: ignore[arg-type]
    assert s["right"] >= 0.97 and s["neither"] <= 0.10 and s["recall"] >= 0.65, s
    assert runs[0].nodes["init"].warnings == []


def test_a_rigid_turntable_has_no_second_part(registry, tmp_path):
    raw = pipeline("turntable:5")
    with pytest.raises(RunError, match="nothing seems to move differently") as refused:
        run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    assert "does not fit" not in str(refused.value)  # the motion fits: nothing else to say


def test_a_refusal_says_when_the_dominant_motion_itself_does_not_fit(registry, tmp_path):
    # A real capture's masks can defeat the whole-body alignment; the refusal's threshold is then
    # in the units of a failed fit, and the message must say that the fit failed, in pixels.
    raw = pipeline("turntable:5")
    del raw["nodes"]["init"]
    r = run_pipeline(build_pipeline(raw, registry), tmp_path / "run", registry, log=lambda s: None)
    points, sequence = r.output("csp", "points"), r.output("source", "sequence")
    F = len(sequence)
    poses = np.tile(np.eye(4), (1, F, 1, 1))
    poses[0, :, 0, 3] = 0.3 * np.arange(F)  # each frame 30 cm further than the last
    wrong = RigidMotions(poses, ("dominant",), tuple(sequence.frame_names), 0, np.full((1, F), np.nan))
    stage = DominantMotion(DominantMotionParams(min_other_share=1.0))
    ctx = Context("init", tmp_path, *(lambda *a: None,) * 4)
    with pytest.raises(StageError, match=r"does not fit the capture: under it the median CSP lands (\d+) px") as e:
        stage.run(ctx, points=points, sequence=sequence, motions=wrong)
    px = float(re.search(r"lands (\d+) px", str(e.value)).group(1))
    # measured: 9 px (160x120), against 0.2 px for no motion at all
    assert 3 < px < 100 and "rest? But" in str(e.value), e.value


def measure() -> None:
    """Print the figures of docs/segmentation.md: ``.venv/bin/python tests/test_segmentation_studio.py``."""
    import tempfile
    from pathlib import Path

    from kinehull.registry import load_registry

    global SOURCE
    base, reg = dict(SOURCE), load_registry()
    for change in ({}, {"frames": 8}, {"width": 320, "height": 240}, {"light": "none"}):
        SOURCE = {**base, **change}
        for motion in MOVING:
            out = Path(tempfile.mkdtemp()) / "run"
            r = run_pipeline(build_pipeline(pipeline(motion), reg), out, reg, log=lambda s: None)
            s = scores(motion, r.output("csp", "points"), r.output("init", "segmentation"))  # type: ignore[arg-type]
            figures = ", ".join(f"{k} {v:.3f}" for k, v in s.items())
            print(f"{motion} {SOURCE}: {figures}, init {r.nodes['init'].wall_s:.1f} s", flush=True)


if __name__ == "__main__":
    measure()

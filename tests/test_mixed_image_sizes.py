"""A rig whose cameras' images differ in size (the Pose2Sim demo: 1080 and 1088 wide): the CSP
stage and the aligner take it, and give what the same rig gives at one size."""

from __future__ import annotations

import dataclasses

import numpy as np
from stage_context import stage_context

from kinehull.artifacts import CameraRig, FrameViews, InMemoryFrames, MultiViewSequence
from kinehull_plugins.aligner.frame_store import frame_images
from kinehull_plugins.aligner.plugin import TemporalSfsLm, TemporalSfsParams
from kinehull_plugins.csp.plugin import BoundingEdgeCsp, BoundingEdgeParams
from kinehull_plugins.sources.studio import StudioParams, StudioSource

CROP = 16  # columns cut off one camera's images, right of everything it sees


def cropped(seq: MultiViewSequence) -> tuple[MultiViewSequence, int]:
    """``seq`` with the first camera whose silhouettes leave its right CROP columns empty in every
    frame cut to that width (its intrinsics unchanged: the crop is at the right), and that camera."""
    frames = [seq.frame(k) for k in range(len(seq))]
    j = next(c for c in range(len(seq.rig.cameras)) if not any(f.masks[c][:, -CROP:].any() for f in frames))
    cams = list(seq.rig.cameras)
    cams[j] = dataclasses.replace(cams[j], width=cams[j].width - CROP)

    def cut(views: FrameViews) -> FrameViews:
        images, masks = list(views.images), list(views.masks)
        images[j], masks[j] = images[j][:, :-CROP], masks[j][:, :-CROP]
        return FrameViews(tuple(images), tuple(masks))

    return MultiViewSequence(CameraRig(tuple(cams)), seq.frame_names, InMemoryFrames(tuple(map(cut, frames)))), j


def test_a_rig_of_mixed_image_sizes_gives_the_csps_and_motions_of_one_size(tmp_path):
    ctx = stage_context(tmp_path)
    params = StudioParams(motion="turntable", frames=3, width=160, height=120)
    whole = StudioSource(params).run(ctx)["sequence"]
    mixed, j = cropped(whole)
    assert mixed.rig.cameras[j].width == 160 - CROP and mixed.frame(0).images[j].shape == (120, 160 - CROP, 3)
    csp = BoundingEdgeCsp(BoundingEdgeParams())
    a, b = (csp.run(ctx, sequence=s)["points"] for s in (whole, mixed))
    for fa, fb in zip(a.frames, b.frames):
        # The cut columns held no silhouette: every ray is cut and every point seen as before.
        for key in ("positions", "visible", "camera", "colors"):
            np.testing.assert_array_equal(fa[key], fb[key])
    # The aligner's frames are padded back to one size, the padding outside the silhouette.
    padded = frame_images(mixed, 0)
    assert padded.size == (160, 120) and not padded.masks[j, :, -CROP:].any()
    np.testing.assert_array_equal(padded.distance, frame_images(whole, 0).distance)
    aligner = TemporalSfsLm(TemporalSfsParams(max_points=300))
    ma, mb = (aligner.run(ctx, points=p, sequence=s)["motions"] for p, s in ((a, whole), (b, mixed)))
    np.testing.assert_allclose(ma.poses, mb.poses, atol=1e-9)
    assert ma.poses[0, -1, :3, 3].any()  # the turntable moved: the comparison is not of two identities

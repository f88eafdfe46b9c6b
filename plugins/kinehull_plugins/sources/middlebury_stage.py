"""Source stage: a Middlebury multi-view folder as a one-frame sequence (real photographs)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from kinehull.artifacts import CameraRig, FrameViews, GroundTruth, InMemoryFrames, MultiViewSequence
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.sources.middlebury import read_middlebury


class MiddleburyParams(Params):
    path: Path = Field(description="folder holding <name>_par.txt and the images")
    usable_only: bool = Field(True, description="keep only the views in *_good_silhouette_images.txt")


class MiddleburySource(Stage):
    """Calibrated photographs in the Middlebury format, silhouettes by the dataset's thresholding recipe."""

    kind = "source"
    name = "middlebury"
    Params = MiddleburyParams
    outputs = {
        "sequence": Port(MultiViewSequence, "one frame, one view per photograph"),
        "ground_truth": Port(GroundTruth, "always None: the dataset has no ground-truth shape here", optional=True),
    }

    def run(self, ctx: Context) -> dict:
        p: MiddleburyParams = self.params  # type: ignore[assignment]
        try:
            cameras, images, masks, usable = read_middlebury(p.path)
        except (OSError, ValueError) as exc:
            raise StageError(str(exc)) from None
        keep = [i for i, ok in enumerate(usable) if ok or not p.usable_only]
        rig = CameraRig(tuple(cameras[i] for i in keep))
        frame = FrameViews(tuple(images[i] for i in keep), tuple(masks[i] for i in keep))
        return {"sequence": MultiViewSequence(rig, ["000000"], InMemoryFrames((frame,))), "ground_truth": None}

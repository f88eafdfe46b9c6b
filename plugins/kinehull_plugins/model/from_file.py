"""Model loader stage: a body model from ``model.json`` + ``model.npz`` (``kinehull.artifacts.read_model``),
checked against the light of the capture it is for."""

from __future__ import annotations

from typing import get_args

from pydantic import Field

from kinehull.artifacts import BodyModel, GroundTruth, ModelFileError, read_model
from kinehull.artifacts.body_model import light_mismatch
from kinehull.stage import Context, Params, Port, Stage, StageError
from kinehull_plugins.sources.studio import StudioLight
from kinehull_plugins.studio.truth import recorded_light


class FromFileParams(Params):
    path: str = Field("", description="model.json written by the body-model pipeline (model.npz beside it)")


class ModelFromFile(Stage):
    """Reads a body model written by exporter/model-files, so tracking a capture does not rebuild it."""

    kind = "model"
    name = "from-file"
    Params = FromFileParams
    inputs = {
        "ground_truth": Port(
            GroundTruth,
            "of the capture the model is for: a studio capture's light is checked against the model's",
            optional=True,
        )
    }
    outputs = {"model": Port(BodyModel)}

    def run(self, ctx: Context, ground_truth: GroundTruth | None = None) -> dict:
        p: FromFileParams = self.params  # type: ignore[assignment]
        if not p.path:
            raise StageError("no model file: set model.path=RUN/artifacts/model.json")
        try:
            model = read_model(p.path)
        except ModelFileError as exc:
            raise StageError(str(exc)) from None
        # Warned here, before the tracking: a light mismatch biases every frame from the first on.
        mismatch = light_mismatch(model.light, recorded_light(ground_truth))
        if mismatch:
            ctx.warn(f"{p.path}: {mismatch}{_relight_hint(model.light, ctx.wiring.get('ground_truth', ''))}")
        return {"model": model}


def _relight_hint(light: str, truth_wire: str) -> str:
    """How to light a studio capture as ``light``: its source node's setting (the node the
    ground truth comes from), or the render command for a capture on disk."""
    if light not in get_args(StudioLight):
        return ""
    node = truth_wire.partition(".")[0] or "source"
    on_disk = f"kinehull studio render --light {light}"
    return f" (the studio source: --set {node}.light={light}; a capture on disk: {on_disk})"

"""Exporter stage: rigid motions as ``motions.json``."""

from __future__ import annotations

import json

from kinehull.artifacts import RigidMotions
from kinehull.stage import Context, Params, Port, Stage
from kinehull_plugins.exporters.filenames import artifact_filename


class MotionsJsonParams(Params):
    filename: str = artifact_filename("motions.json")


class MotionsJson(Stage):
    """Writes per part, per frame, the row-major 4x4 pose ``X_t = M_t X_ref`` (world, metres)."""

    kind = "exporter"
    name = "motions-json"
    Params = MotionsJsonParams
    inputs = {"motions": Port(RigidMotions)}
    outputs: dict = {}

    def run(self, ctx: Context, motions: RigidMotions) -> dict:
        path = ctx.artifact_dir / self.params.filename  # type: ignore[attr-defined]
        path.write_text(json.dumps(motions.to_json(), indent=1))
        return {}

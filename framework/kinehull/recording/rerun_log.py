"""The run's rerun recording (``run.rrd``): one entity subtree per node, ``frame`` and ``iteration`` timelines."""

from __future__ import annotations

from pathlib import Path

import rerun as rr

from kinehull.artifacts import Artifact


class RerunRecorder:
    """Saves to ``path`` as it goes; no viewer is started and nothing is sent over a network."""

    def __init__(self, path: Path, run_id: str) -> None:
        self.rec = rr.RecordingStream("kinehull", recording_id=run_id)
        self.rec.save(str(path))

    def write_artifact(self, node: str, port: str, artifact: Artifact, iteration: int | None = None) -> None:
        self.rec.reset_time()
        path = f"{node}/{port}"
        if iteration is not None:
            self.rec.set_time("iteration", sequence=iteration)
            path = f"{node}/iterations/{port}"
        artifact.log_rerun(self.rec, path)

    def write_node(self, node: str, text: str) -> None:
        self.rec.log(node, rr.TextDocument(text, media_type="text/markdown"), static=True)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

"""A studio capture and its CSPs, the two-node pipeline that tests of the articulated stages start from."""

from __future__ import annotations

from pathlib import Path

from kinehull.artifacts import GroundTruth, MultiViewSequence, SurfacePoints
from kinehull.pipeline import build_pipeline
from kinehull.registry import Registry
from kinehull.runner import run_pipeline


def studio_csps(
    registry: Registry, out: Path, source: dict, csp: dict | None = None
) -> tuple[SurfacePoints, MultiViewSequence, GroundTruth]:
    """The bounding-edge CSPs (``csp``: that stage's params) of the studio capture ``source`` (the
    studio source's params), its sequence and its ground truth, from a run written to ``out``."""
    raw = {
        "nodes": {
            "source": {"kind": "source", "plugin": "studio", "params": source},
            "csp": {
                "kind": "csp",
                "plugin": "bounding-edge",
                "inputs": {"sequence": "source.sequence"},
                "params": csp or {},
            },
        }
    }
    r = run_pipeline(build_pipeline(raw, registry), out, registry, log=lambda s: None)
    points, sequence, gt = r.output("csp", "points"), r.output("source", "sequence"), r.output("source", "ground_truth")
    assert isinstance(points, SurfacePoints) and isinstance(sequence, MultiViewSequence)
    assert isinstance(gt, GroundTruth)
    return points, sequence, gt

"""Artifacts whose content is a free set of named arrays: ground truth and metrics."""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record


def _plain(value: Any) -> Any:
    """JSON for numpy scalars in ``meta``; arrays belong in ``arrays``, not in JSON."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} in artifact metadata: put arrays in 'arrays', keep 'meta' to JSON values")


@dataclass(frozen=True, eq=False)
class ArrayBundle(Artifact):
    """meta: JSON-able description; arrays: named numpy arrays (no object dtype)."""

    meta: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def to_records(self) -> Iterator[Record]:
        yield json.loads(json.dumps(self.meta, default=_plain)), dict(self.arrays)

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> ArrayBundle:
        meta, arrays = records[0]
        return cls(meta, {k: v.copy() for k, v in arrays.items()})

    def summary(self) -> str:
        items = list(self.arrays.items())
        shapes = ", ".join(f"{k} {tuple(v.shape)}" for k, v in items[:3])
        more = f", +{len(items) - 3} more" if len(items) > 3 else ""
        return f"{len(items)} arrays ({shapes}{more})" if items else "no arrays"


class GroundTruth(ArrayBundle):
    """The studio's exact answer for a capture (poses, joint parameters, shape); see docs/studio.md."""

    type_name = "GroundTruth"


class Metrics(ArrayBundle):
    """Evaluation results: ``meta['scalars']`` maps metric name to value (physical units in the name,
    e.g. ``rotation_error_mean_deg``); ``arrays`` holds per-frame series."""

    type_name = "Metrics"

    @property
    def scalars(self) -> dict[str, float]:
        return dict(self.meta.get("scalars", {}))

    def summary(self) -> str:
        items = list(self.scalars.items())
        text = ", ".join(f"{k}={v:.4g}" for k, v in items[:4])
        return text + (f" (+{len(items) - 4} more)" if len(items) > 4 else "")

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        # Scalars at the time already set: over the iteration timeline they plot convergence.
        for name, value in self.scalars.items():
            if isinstance(value, int | float):
                rec.log(f"{path}/{name}", rr.Scalars(float(value)))
        for name, series in self.arrays.items():
            if series.ndim == 1:
                for k, value in enumerate(series):
                    rec.set_time("frame", sequence=k)
                    rec.log(f"{path}/{name}", rr.Scalars(float(value)))

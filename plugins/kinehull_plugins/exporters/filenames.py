"""The one rule for an exporter's output file name."""

from __future__ import annotations

from typing import Any

from pydantic import Field


def artifact_filename(default: str) -> Any:
    """A ``filename`` parameter: a plain name (no folders) under the run's artifacts/, with ``default``'s suffix."""
    suffix = default.rsplit(".", 1)[-1]
    return Field(default, pattern=rf"^[\w.-]+\.{suffix}$", description="file name under artifacts/")

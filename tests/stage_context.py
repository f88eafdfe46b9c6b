"""A stage context for tests that run one stage by hand: items mapped in this process, progress and
iteration records dropped, no sub-stages."""

from __future__ import annotations

from pathlib import Path

from kinehull.stage import Context, Slot


def stage_context(tmp_path: Path, node: str = "x") -> Context:
    def no_stage(kind: str, slot: Slot):  # type: ignore[no-untyped-def]
        raise AssertionError("no sub-stages here")

    return Context(node, tmp_path, lambda fn, xs: [fn(x) for x in xs], lambda *a: None, lambda *a: None, no_stage)

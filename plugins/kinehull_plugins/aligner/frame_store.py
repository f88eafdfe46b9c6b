"""A sequence's frames as ``FrameImages``, built once and shared by every stage run within a scope.

The EM loop runs the aligner for every part, the repair on sub-sequences of the same frames and the
refiner, every iteration; each took a sequence and built its frames' distance tables and pyramids
again. Within ``shared_frames()`` (the EM opens one) ``frame_images`` builds each frame once and
hands the same ``FrameImages`` to all of them; the scope's end releases them. Outside a scope every
call builds a new one, as before.

A frame is known by its rig and name (a sub-sequence of ``segmentation.inputs.frames_subset`` keeps
both) and checked against the views it was built from: the same ``FrameViews`` object, or equal
arrays (a sequence that evicted and reloaded the frame).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

import numpy as np

from kinehull.artifacts import MultiViewSequence
from kinehull.artifacts.sequence import FrameViews

from .frames import FrameImages


class FrameStore:
    """``FrameImages`` by (rig, frame name), each with the views it was built from."""

    def __init__(self) -> None:
        self._frames: dict[tuple[int, str], tuple[object, FrameViews, FrameImages]] = {}

    def get(self, sequence: MultiViewSequence, k: int) -> FrameImages:
        name, views = sequence.frame_names[k], sequence.frame(k)
        key = (id(sequence.rig), name)
        held = self._frames.get(key)
        if held is None or not _same_views(held[1], views):
            held = (sequence.rig, views, build(sequence, k, views))
        self._frames[key] = (held[0], views, held[2])  # the rig held, so its id is not reused
        return held[2]


_STORE: ContextVar[FrameStore | None] = ContextVar("kinehull_frame_store", default=None)


@contextmanager
def shared_frames() -> Iterator[None]:
    """Within: ``frame_images`` builds each frame once (see the module docstring). Nested scopes
    share the outer one's frames."""
    if _STORE.get() is not None:
        yield
        return
    token = _STORE.set(FrameStore())
    try:
        yield
    finally:
        _STORE.reset(token)


def frame_images(sequence: MultiViewSequence, k: int) -> FrameImages:
    """Frame index ``k`` of ``sequence`` as ``FrameImages`` named by its frame name, with uint8
    colours (``FrameImages.keep_uint8``); the scope's shared one within ``shared_frames()``."""
    store = _STORE.get()
    return build(sequence, k, sequence.frame(k)) if store is None else store.get(sequence, k)


def build(sequence: MultiViewSequence, k: int, views: FrameViews) -> FrameImages:
    """Frame ``k``'s ``FrameImages`` from its ``views`` (uint8 colours)."""
    return FrameImages.of_views(
        sequence.rig.cameras, views.images, views.masks, sequence.frame_names[k], keep_uint8=True
    )


def _same_views(a: FrameViews, b: FrameViews) -> bool:
    if a is b:
        return True
    pairs = list(zip(a.images + a.masks, b.images + b.masks))
    return len(a.images) == len(b.images) and all(np.array_equal(x, y) for x, y in pairs)

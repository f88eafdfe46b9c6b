"""Multi-view sequence artifact: a rig plus, per frame and camera, a colour image and a silhouette."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import rerun as rr

from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.artifacts.rig import CameraRig


@dataclass(frozen=True)
class FrameViews:
    """One frame of every camera.

    images: per camera (H, W, 3) uint8 RGB.
    masks: per camera (H, W) bool silhouette.
    """

    images: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray, ...]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.images + self.masks)


FrameLoader = Callable[[int], FrameViews]
_CACHE_BYTES = 2 << 30  # frames kept in memory; beyond this the loader is asked again


class MultiViewSequence(Artifact):
    """rig: the cameras; frame_names: one name per frame; frames come from ``loader(k)`` lazily.

    Loaded frames are cached (up to ~2 GB, least recently used first out). The loader must be
    picklable for a process executor (a dataclass with a ``__call__``).
    """

    type_name = "MultiViewSequence"

    def __init__(self, rig: CameraRig, frame_names: Sequence[str], loader: FrameLoader) -> None:
        if not frame_names:
            raise ValueError("a sequence needs at least one frame")
        self.rig = rig
        self.frame_names = list(frame_names)
        self._loader = loader
        self._cache: OrderedDict[int, FrameViews] = OrderedDict()
        self._cached_bytes = 0
        self._lock = threading.RLock()  # the recorder thread reads frames while stages run

    def __len__(self) -> int:
        return len(self.frame_names)

    def frame(self, k: int) -> FrameViews:
        """The views of frame index ``k`` (0-based), validated against the rig."""
        if not 0 <= k < len(self.frame_names):
            raise IndexError(f"frame index {k} outside 0..{len(self.frame_names) - 1}")
        with self._lock:
            if k in self._cache:
                self._cache.move_to_end(k)
                return self._cache[k]
            views = self._loader(k)
            self._check(k, views)
            self._store(k, views)
            return views

    def _store(self, k: int, views: FrameViews) -> None:
        self._cache[k] = views
        self._cached_bytes += views.nbytes
        while self._cached_bytes > _CACHE_BYTES and len(self._cache) > 1:
            _, old = self._cache.popitem(last=False)
            self._cached_bytes -= old.nbytes

    def _check(self, k: int, views: FrameViews) -> None:
        name = self.frame_names[k]
        if len(views.images) != len(self.rig) or len(views.masks) != len(self.rig):
            raise ValueError(f"frame {name!r}: {len(views.images)} images for {len(self.rig)} cameras")
        for cam, img, mask in zip(self.rig.cameras, views.images, views.masks):
            if img.shape != (cam.height, cam.width, 3) or img.dtype != np.uint8:
                raise ValueError(
                    f"frame {name!r}, camera {cam.name!r}: image {img.shape} {img.dtype}, "
                    f"expected ({cam.height}, {cam.width}, 3) uint8"
                )
            if mask.shape != (cam.height, cam.width) or mask.dtype != bool:
                raise ValueError(
                    f"frame {name!r}, camera {cam.name!r}: mask {mask.shape} {mask.dtype}, "
                    f"expected ({cam.height}, {cam.width}) bool"
                )

    def prepare(self, map_fn: Any) -> None:
        missing = [k for k in range(len(self)) if k not in self._cache]
        if not missing or len(missing) * self._frame_bytes() > _CACHE_BYTES:
            return  # too large to hold: stays lazy
        for k, views in zip(missing, map_fn(self._loader, missing)):
            self._check(k, views)
            with self._lock:
                self._store(k, views)

    def _frame_bytes(self) -> int:
        """Bytes one frame takes in the cache (RGB image plus mask per camera)."""
        return sum(c.width * c.height * 4 for c in self.rig.cameras)

    def to_records(self) -> Iterator[Record]:
        yield from (({"part": "rig", **m}, a) for m, a in self.rig.to_records())
        yield {"part": "frames", "names": self.frame_names}, {}
        for k in range(len(self)):
            v = self.frame(k)
            arrays: dict[str, np.ndarray] = {}
            for c, (img, mask) in enumerate(zip(v.images, v.masks)):
                arrays[f"image_{c}"] = img
                arrays[f"mask_{c}"] = np.packbits(mask, axis=None)
            yield {"part": "frame", "index": k}, arrays

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> MultiViewSequence:
        rig = CameraRig.from_records([r for r in records if r[0].get("part") == "rig"])
        names = next(m["names"] for m, _ in records if m.get("part") == "frames")
        frames: dict[int, FrameViews] = {}
        for meta, a in records:
            if meta.get("part") == "frame":
                masks = tuple(
                    np.unpackbits(a[f"mask_{c}"], count=cam.width * cam.height)
                    .reshape(cam.height, cam.width)
                    .astype(bool)
                    for c, cam in enumerate(rig.cameras)
                )
                frames[meta["index"]] = FrameViews(tuple(a[f"image_{c}"] for c in range(len(rig))), masks)
        if len(frames) != len(names):
            raise ValueError(f"recording holds {len(frames)} of the sequence's {len(names)} frames")
        return cls(rig, names, frames.__getitem__)

    def summary(self) -> str:
        return f"{len(self)} frames x {self.rig.summary()}"

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        self.rig.log_rerun(rec, f"{path}/cameras")
        for k in range(len(self)):
            rec.set_time("frame", sequence=k)
            v = self.frame(k)
            for cam, img, mask in zip(self.rig.cameras, v.images, v.masks):
                base = f"{path}/cameras/{cam.name}"
                # JPEG keeps the .rrd small (the MCAP holds the exact pixels); OpenCV's encoder runs
                # without the GIL, so this overlaps the next stage.
                ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
                if ok:
                    rec.log(f"{base}/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
                contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
                strips = [np.vstack([c[:, 0, :], c[:1, 0, :]]).astype(np.float32) for c in contours if len(c) > 1]
                rec.log(f"{base}/image/silhouette", rr.LineStrips2D(strips, colors=[255, 64, 64]))


@dataclass(frozen=True)
class InMemoryFrames:
    """A loader over frames already in memory (picklable)."""

    frames: tuple[FrameViews, ...]

    def __call__(self, k: int) -> FrameViews:
        return self.frames[k]

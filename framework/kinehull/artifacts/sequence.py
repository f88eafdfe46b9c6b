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
        # One record per view rather than per frame: the writer then holds the GIL for one image's
        # copy at a time, not a whole frame's, which keeps the stage it overlaps responsive.
        for k in range(len(self)):
            v = self.frame(k)
            for c, (img, mask) in enumerate(zip(v.images, v.masks)):
                yield {"part": "view", "frame": k, "camera": c}, {"image": img, "mask": np.packbits(mask, axis=None)}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> MultiViewSequence:
        rig = CameraRig.from_records([r for r in records if r[0].get("part") == "rig"])
        names = next(m["names"] for m, _ in records if m.get("part") == "frames")
        views: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

        def add(k: int, c: int, image: np.ndarray, bits: np.ndarray) -> None:
            cam = rig.cameras[c]
            mask = np.unpackbits(bits, count=cam.width * cam.height).reshape(cam.height, cam.width)
            views[k, c] = (image, mask.astype(bool))

        for meta, a in records:
            if meta.get("part") == "view":
                add(meta["frame"], meta["camera"], a["image"], a["mask"])
            elif meta.get("part") == "frame":  # older recordings: one record per frame, not per view
                for c in range(len(rig)):
                    add(meta["index"], c, a[f"image_{c}"], a[f"mask_{c}"])
        frames: dict[int, FrameViews] = {}
        for k in sorted({k for k, _ in views}):
            try:
                per_cam = [views[k, c] for c in range(len(rig))]
            except KeyError:
                raise ValueError(f"recording lacks some views of frame {k}") from None
            frames[k] = FrameViews(tuple(i for i, _ in per_cam), tuple(m for _, m in per_cam))
        if len(frames) != len(names):
            raise ValueError(f"recording holds {len(frames)} of the sequence's {len(names)} frames")
        return cls(rig, names, frames.__getitem__)

    def summary(self) -> str:
        return f"{len(self)} frames x {self.rig.summary()}"

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        self.rig.log_rerun(rec, f"{path}/cameras")
        bases = [f"{path}/cameras/{cam.name}" for cam in self.rig.cameras]
        for base in bases:
            rec.log(f"{base}/image/silhouette", rr.LineStrips2D.from_fields(colors=[255, 64, 64]), static=True)
        # Frames are read once each (they may be lazy) and sent as columns, a batch of frames per
        # camera at a time: far fewer log calls than one per image. (Columns carry only the frame
        # timeline: a sequence recorded per iteration of a composite stage would not get the
        # iteration one; no stage records a sequence per iteration.)
        for start in range(0, len(self), _LOG_BATCH):
            ks = range(start, min(len(self), start + _LOG_BATCH))
            views = [self.frame(k) for k in ks]
            times = [rr.TimeColumn("frame", sequence=ks)]
            for c, base in enumerate(bases):
                jpegs = [_jpeg(v.images[c]) for v in views]
                rec.send_columns(
                    f"{base}/image",
                    times,
                    rr.EncodedImage.columns(blob=jpegs, media_type=["image/jpeg"] * len(ks)),
                )
                outlines = [_outline(v.masks[c]) for v in views]
                strips = rr.LineStrips2D.columns(strips=[s for o in outlines for s in o])
                rec.send_columns(f"{base}/image/silhouette", times, strips.partition([len(o) for o in outlines]))


#: Frames per send_columns batch in MultiViewSequence.log_rerun.
_LOG_BATCH = 32


def _jpeg(image: np.ndarray) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes. JPEG keeps the .rrd small (the MCAP holds the exact
    pixels); OpenCV's encoder runs without the GIL, so this overlaps the next stage."""
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise ValueError("OpenCV could not encode an image as JPEG")
    return jpeg.tobytes()


def _outline(mask: np.ndarray) -> list[np.ndarray]:
    """(H, W) bool -> closed outline strips, each (K, 2) float32 pixel coordinates."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    return [np.vstack([c[:, 0, :], c[:1, 0, :]]).astype(np.float32) for c in contours if len(c) > 1]


@dataclass(frozen=True)
class InMemoryFrames:
    """A loader over frames already in memory (picklable)."""

    frames: tuple[FrameViews, ...]

    def __call__(self, k: int) -> FrameViews:
        return self.frames[k]

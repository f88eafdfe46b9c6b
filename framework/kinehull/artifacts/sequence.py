"""Multi-view sequence artifact: a rig plus, per frame and camera, a colour image and a silhouette."""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import rerun as rr

from kinehull.artifacts import codec
from kinehull.artifacts.base import Artifact
from kinehull.artifacts.codec import Record
from kinehull.artifacts.raw_files import raw_from_record, raw_record
from kinehull.artifacts.rig import CameraRig
from kinehull.artifacts.view_files import ViewFiles
from kinehull.geometry.camera import Camera
from kinehull.io.easymocap import decode_view
from kinehull.io.raw_capture import RawFrames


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
_CACHE_BYTES = 1 << 30  # frames kept in memory; beyond this the loader is asked again
#: The viewer's images: at most this many pixels on the long side (the MCAP keeps what replay needs).
PREVIEW_PX = 640


class MultiViewSequence(Artifact):
    """rig: the cameras; frame_names: one name per frame; frames come from ``loader(k)`` lazily.

    Loaded frames are cached (up to ~1 GB, least recently used first out). The loader must be
    picklable for a process executor (a dataclass with a ``__call__``).

    files: the files the loader reads, when it reads files: the sequence is then recorded by
    reference to them (paths, sizes, SHA-256), not with its pixels, unless ``files.embed``. A
    sequence built from files is best made with ``from_files``, whose loader is the one a replay
    uses.
    """

    type_name = "MultiViewSequence"

    def __init__(
        self, rig: CameraRig, frame_names: Sequence[str], loader: FrameLoader, files: ViewFiles | None = None
    ) -> None:
        if not frame_names:
            raise ValueError("a sequence needs at least one frame")
        if files is not None and len(files.images) != len(frame_names):
            raise ValueError(f"files for {len(files.images)} frames, the sequence has {len(frame_names)}")
        self.rig = rig
        self.frame_names = list(frame_names)
        self.files = files
        self._loader = loader
        self._cache: OrderedDict[int, FrameViews] = OrderedDict()
        self._cached_bytes = 0
        self._lock = threading.RLock()  # the recorder thread reads frames while stages run

    @classmethod
    def from_files(cls, rig: CameraRig, frame_names: Sequence[str], files: ViewFiles) -> MultiViewSequence:
        """A sequence read from ``files`` (see ``view_files``), recorded by reference to them."""
        return cls(rig, frame_names, FileFrames(files), files)

    def __len__(self) -> int:
        return len(self.frame_names)

    @property
    def loader(self) -> FrameLoader:
        """The (picklable) loader of frames: what a stage deriving a sequence from this one wraps."""
        return self._loader

    def frame(self, k: int) -> FrameViews:
        """The views of frame index ``k`` (0-based), validated against the rig."""
        if not 0 <= k < len(self.frame_names):
            raise IndexError(f"frame index {k} outside 0..{len(self.frame_names) - 1}")
        with self._lock:
            if k in self._cache:
                self._cache.move_to_end(k)
                return self._cache[k]
            views = self._peek(k)
            self._store(k, views)
            return views

    def _peek(self, k: int) -> FrameViews:
        """Frame k, from the cache if there, else loaded without keeping it: recording and
        drawing read every frame once, and must neither hold them all nor evict a stage's."""
        with self._lock:
            if k in self._cache:
                return self._cache[k]
        views = self._loader(k)
        self._check(k, views)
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
        if self.files is not None and not self.files.embed:
            yield from (self.files.record(k) for k in range(len(self)))
            return
        reference = image_reference(self._loader, len(self))
        if reference is not None:  # images by reference to files; computed masks, if any, packed
            records, masks_replaced = reference
            yield from records
            if masks_replaced:
                for k in range(len(self)):
                    for c, mask in enumerate(self._peek(k).masks):
                        yield {"part": "mask", "frame": k, "camera": c}, {"mask": np.packbits(mask, axis=None)}
            return
        # One record per view rather than per frame: the writer then holds the GIL for one image's
        # copy at a time, not a whole frame's, which keeps the stage it overlaps responsive.
        for k in range(len(self)):
            v = self._peek(k)
            for c, (img, mask) in enumerate(zip(v.images, v.masks)):
                yield {"part": "view", "frame": k, "camera": c}, {"image": img, "mask": np.packbits(mask, axis=None)}

    @classmethod
    def from_records(cls, records: Sequence[Record]) -> MultiViewSequence:
        """The sequence of ``records``; its frames are read from them (or from the files they
        refer to) when asked for, so lazy records stay mostly unread."""
        metas = codec.metas(records)
        rig = CameraRig.from_records([records[i] for i, m in enumerate(metas) if m.get("part") == "rig"])
        names = next(m["names"] for m in metas if m.get("part") == "frames")
        refs = sorted((m["frame"], i) for i, m in enumerate(metas) if m.get("part") == "files")
        raw = [records[i] for i, m in enumerate(metas) if m.get("part") == "raw"]
        masks: dict[int, dict[int, int]] = {}
        for i, m in enumerate(metas):
            if m.get("part") == "mask":
                masks.setdefault(m["frame"], {})[m["camera"]] = i
        if masks or raw:
            base: FrameLoader = raw_from_record(raw[0]) if raw else FileFrames(_files_of(records, refs, len(names)))
            if not masks:
                return cls(rig, names, base)
            if sorted(masks) != list(range(len(names))) or any(len(c) != len(rig) for c in masks.values()):
                raise ValueError("recording lacks some computed masks of the sequence")
            return cls(rig, names, MaskedFrames(base, rig, records, masks))
        if refs:
            return cls.from_files(rig, names, _files_of(records, refs, len(names)))
        where: dict[int, dict[int, int]] = {}
        for i, m in enumerate(metas):
            if m.get("part") == "view":
                where.setdefault(m["frame"], {})[m["camera"]] = i
            elif m.get("part") == "frame":  # older recordings: one record per frame, not per view
                where[m["index"]] = dict.fromkeys(range(len(rig)), i)
        for k, cams in where.items():
            if len(cams) != len(rig):
                raise ValueError(f"recording lacks some views of frame {k}")
        if sorted(where) != list(range(len(names))):
            raise ValueError(f"recording holds {len(where)} of the sequence's {len(names)} frames")
        return cls(rig, names, RecordedFrames(rig, records, where))

    def same_as(self, other: Artifact) -> bool:
        """The same cameras, frame names and pixels, frame by frame (however each was recorded)."""
        if not isinstance(other, MultiViewSequence) or self.frame_names != other.frame_names:
            return False
        if not self.rig.same_as(other.rig):
            return False
        for k in range(len(self)):
            a, b = self._peek(k), other._peek(k)
            if not all(np.array_equal(x, y) for x, y in zip(a.images + a.masks, b.images + b.masks)):
                return False
        return True

    def summary(self) -> str:
        return f"{len(self)} frames x {self.rig.summary()}"

    def previews(self, k: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Frame k for looking at: per camera (h, w, 3) uint8 RGB and (h, w) bool at ``preview_size``."""
        out = []
        if self.files is not None:  # decoded reduced from the files: far cheaper than in full
            for cam, pair in zip(self.rig.cameras, self.files.paths(k)):
                factor, size = preview_size(cam.width, cam.height)
                data = [p.read_bytes() for p in pair]
                out.append(_fit(*decode_view(data[0], data[1], pair, factor), size))
            return out
        views = self._peek(k)
        for cam, img, mask in zip(self.rig.cameras, views.images, views.masks):
            out.append(_fit(img, mask, preview_size(cam.width, cam.height)[1]))
        return out

    def log_rerun(self, rec: rr.RecordingStream, path: str) -> None:
        preview_rig(self.rig).log_rerun(rec, f"{path}/cameras")
        bases = [f"{path}/cameras/{cam.name}" for cam in self.rig.cameras]
        for base in bases:
            rec.log(f"{base}/image/silhouette", rr.LineStrips2D.from_fields(colors=[255, 64, 64]), static=True)
        # Frames are read once each and sent as columns, a batch of frames per camera at a time: far
        # fewer log calls than one per image, and only a batch of JPEGs held. Decoding dominates
        # (a 1624x1224 PNG mask: ~6 ms) and OpenCV does it without the GIL: a long sequence, whose
        # drawing outlasts the stages it overlaps, gets threads, a frame each; a short one keeps to
        # one thread, not to slow the stage running beside it.
        # (Columns carry only the frame timeline: a sequence recorded per iteration of a composite
        # stage would not get the iteration one; no stage records a sequence per iteration.)
        threads = min(8, os.cpu_count() or 1) if len(self) * len(self.rig) >= _THREADED_VIEWS else 1
        with ThreadPoolExecutor(threads) as pool:
            for start in range(0, len(self), _LOG_BATCH):
                ks = range(start, min(len(self), start + _LOG_BATCH))
                frames = list(pool.map(self._viewer_frame, ks))
                times = [rr.TimeColumn("frame", sequence=ks)]
                for c, base in enumerate(bases):
                    jpegs = [f[c][0] for f in frames]
                    outlines = [f[c][1] for f in frames]
                    rec.send_columns(
                        f"{base}/image",
                        times,
                        rr.EncodedImage.columns(blob=jpegs, media_type=["image/jpeg"] * len(ks)),
                    )
                    strips = rr.LineStrips2D.columns(strips=[s for o in outlines for s in o])
                    rec.send_columns(f"{base}/image/silhouette", times, strips.partition([len(o) for o in outlines]))

    def _viewer_frame(self, k: int) -> list[tuple[bytes, list[np.ndarray]]]:
        """Frame k for the viewer: per camera its JPEG and its silhouette's outline strips."""
        return [(_jpeg(img), _outline(mask)) for img, mask in self.previews(k)]


#: Frames per send_columns batch in MultiViewSequence.log_rerun.
_LOG_BATCH = 32
#: Views from which log_rerun decodes on several threads.
_THREADED_VIEWS = 100


def preview_size(width: int, height: int) -> tuple[int, tuple[int, int]]:
    """(JPEG reduction factor 1/2/4/8, (w, h) of the viewer's image) for a ``width`` x ``height``
    camera: the largest image of at most PREVIEW_PX on its long side that a reduced decode gives."""
    for factor in (1, 2, 4, 8):
        w, h = -(-width // factor), -(-height // factor)
        if max(w, h) <= PREVIEW_PX:
            return factor, (w, h)
    scale = PREVIEW_PX / max(width, height)
    return 8, (max(1, round(width * scale)), max(1, round(height * scale)))


def _fit(image: np.ndarray, mask: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) image and (H, W) bool mask resized to ``size`` (w, h) unless already that size."""
    if image.shape[1::-1] != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    if mask.shape[::-1] != size:
        mask = cv2.resize(mask.astype(np.uint8) * 255, size, interpolation=cv2.INTER_AREA) > 127
    return image, mask


def preview_rig(rig: CameraRig) -> CameraRig:
    """``rig`` as the viewer's images have it (each camera's intrinsics scaled to ``preview_size``):
    the pinholes ``log_rerun`` draws, and what anything drawn over those images projects with."""
    return CameraRig(tuple(_scaled(cam, *preview_size(cam.width, cam.height)[1]) for cam in rig.cameras))


def _scaled(cam: Camera, width: int, height: int) -> Camera:
    """``cam`` with intrinsics for its image resized to ``width`` x ``height``."""
    K = np.diag([width / cam.width, height / cam.height, 1.0]) @ cam.K
    return Camera(cam.name, width, height, K, cam.R, cam.T, cam.dist)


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
class FileFrames:
    """A loader over a sequence's files (picklable): frame k read, checked against the recorded
    sizes and hashes when there are any, and decoded (see ``view_files``)."""

    files: ViewFiles

    def __call__(self, k: int) -> FrameViews:
        views = [
            decode_view(self.files.read(k, c, 0), self.files.read(k, c, 1), pair)
            for c, pair in enumerate(self.files.paths(k))
        ]
        return FrameViews(tuple(v[0] for v in views), tuple(v[1] for v in views))


@dataclass(frozen=True)
class RecordedFrames:
    """A loader over a recording's view records (picklable when ``records`` is): frame k decoded
    from the records ``where[k]`` names per camera (older recordings: one record for all)."""

    rig: CameraRig
    records: Sequence[Record]
    where: dict[int, dict[int, int]]

    def __call__(self, k: int) -> FrameViews:
        images, masks = [], []
        for c, cam in enumerate(self.rig.cameras):
            meta, a = self.records[self.where[k][c]]
            image, bits = (a["image"], a["mask"]) if meta.get("part") == "view" else (a[f"image_{c}"], a[f"mask_{c}"])
            images.append(image)
            masks.append(np.unpackbits(bits, count=cam.width * cam.height).reshape(cam.height, cam.width).astype(bool))
        return FrameViews(tuple(images), tuple(masks))


@dataclass(frozen=True)
class MaskedFrames:
    """A loader (picklable when ``records`` is): frame k's images from ``base``, its masks from the
    recorded packed masks ``where[k]`` names per camera (a silhouette filter's output, replayed)."""

    base: FrameLoader
    rig: CameraRig
    records: Sequence[Record]
    where: dict[int, dict[int, int]]

    def __call__(self, k: int) -> FrameViews:
        masks = []
        for c, cam in enumerate(self.rig.cameras):
            bits = self.records[self.where[k][c]][1]["mask"]
            masks.append(np.unpackbits(bits, count=cam.width * cam.height).reshape(cam.height, cam.width).astype(bool))
        return FrameViews(self.base(k).images, tuple(masks))


def image_reference(loader: FrameLoader, n_frames: int) -> tuple[list[Record], bool] | None:
    """Records that give ``loader``'s images by reference to files, and whether its masks are
    computed (not those files'); None when its images are not all from files. A loader deriving
    masks from another's images names that one as ``image_loader``."""
    if isinstance(loader, FileFrames) and not loader.files.embed:
        return [loader.files.record(k) for k in range(n_frames)], False
    if isinstance(loader, RawFrames):
        return [raw_record(loader)], False
    base = getattr(loader, "image_loader", None)
    if base is not None and (reference := image_reference(base, n_frames)) is not None:
        return reference[0], True
    return None


def _files_of(records: Sequence[Record], refs: list[tuple[int, int]], n_frames: int) -> ViewFiles:
    if [k for k, _ in refs] != list(range(n_frames)):
        raise ValueError(f"recording holds file references of {len(refs)} of the sequence's {n_frames} frames")
    return ViewFiles.from_records([records[i] for _, i in refs])


@dataclass(frozen=True)
class InMemoryFrames:
    """A loader over frames already in memory (picklable)."""

    frames: tuple[FrameViews, ...]

    def __call__(self, k: int) -> FrameViews:
        return self.frames[k]

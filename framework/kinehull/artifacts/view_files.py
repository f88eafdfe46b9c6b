"""A sequence's views read from files, and recorded by reference to them: per frame and camera a
colour image and a silhouette mask, with each file's size and SHA-256 so that a replay can tell
the files it reads are the ones the run read.

Decoding is one rule for every reader (the run, its replay, the rerun writer): a colour image as
OpenCV decodes it, converted to RGB; a mask by the rule of ``kinehull.io.silhouettes``
(``kinehull.io.easymocap.decode_view``, which ``read_view`` uses too).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinehull.artifacts.codec import Record
from kinehull.errors import InputError
from kinehull.io import easymocap

DIGEST_BYTES = 32


class SourceFileError(InputError):
    """A file a sequence is read from is missing, unreadable, or not the one that was recorded."""


def digest(data: bytes) -> np.ndarray:
    """(32,) uint8 SHA-256 of ``data``."""
    return np.frombuffer(hashlib.sha256(data).digest(), dtype=np.uint8)


@dataclass(frozen=True, eq=False)
class ViewFiles:
    """images, masks: per frame, per camera, the file's path (absolute). sizes (F, C, 2) int64 and
    sha256 (F, C, 2, 32) uint8: per view the image's and the mask's, as recorded (None until the
    sequence is recorded: then they are computed from the files). embed: record the pixels
    themselves, not these references."""

    images: tuple[tuple[Path, ...], ...]
    masks: tuple[tuple[Path, ...], ...]
    embed: bool = False
    sizes: np.ndarray | None = None
    sha256: np.ndarray | None = None

    def paths(self, k: int) -> list[tuple[Path, Path]]:
        return list(zip(self.images[k], self.masks[k]))

    def record(self, k: int) -> Record:
        """Frame k's reference record: paths in meta; sizes (C, 2), sha256 (C, 2, 32) as arrays."""
        meta = {"part": "files", "frame": k, "images": [str(p) for p in self.images[k]]}
        meta["masks"] = [str(p) for p in self.masks[k]]
        if self.sizes is not None and self.sha256 is not None:
            return meta, {"size": self.sizes[k], "sha256": self.sha256[k]}
        sizes, sums = [], []
        for pair in self.paths(k):
            data = [_read(p) for p in pair]
            sizes.append([len(d) for d in data])
            sums.append([digest(d) for d in data])
        return meta, {"size": np.array(sizes, dtype=np.int64), "sha256": np.array(sums, dtype=np.uint8)}

    @classmethod
    def from_records(cls, records: list[Record]) -> ViewFiles:
        """From the frames' reference records, in frame order."""
        return cls(
            tuple(tuple(Path(p) for p in m["images"]) for m, _ in records),
            tuple(tuple(Path(p) for p in m["masks"]) for m, _ in records),
            sizes=np.stack([a["size"] for _, a in records]),
            sha256=np.stack([a["sha256"] for _, a in records]),
        )

    def read(self, k: int, c: int, which: int) -> bytes:
        """The bytes of frame k, camera c, image (which=0) or mask (1), checked against the record."""
        path = self.paths(k)[c][which]
        data = _read(path)
        if self.sizes is not None and self.sha256 is not None:
            if len(data) != self.sizes[k, c, which] or not np.array_equal(digest(data), self.sha256[k, c, which]):
                raise SourceFileError(
                    f"{path}: changed since it was recorded ({len(data)} bytes, recorded "
                    f"{self.sizes[k, c, which]} bytes with another SHA-256)"
                )
        return data

    def verify(self) -> None:
        """Check every file against the record (size first, then content); raises SourceFileError."""
        if self.sizes is None:
            return
        for k in range(len(self.images)):
            for c, pair in enumerate(self.paths(k)):
                for which, path in enumerate(pair):
                    if not path.is_file():
                        raise SourceFileError(f"{path}: missing (it was recorded by reference)")
                    if (size := path.stat().st_size) != self.sizes[k, c, which]:
                        raise SourceFileError(
                            f"{path}: changed since it was recorded ({size} bytes, recorded {self.sizes[k, c, which]})"
                        )
        for k in range(len(self.images)):
            for c in range(len(self.images[k])):
                for which in (0, 1):
                    self.read(k, c, which)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise SourceFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def easymocap_files(root: Path, cameras: list[str], frames: list[str], embed: bool = False) -> ViewFiles:
    """The files of ``frames`` x ``cameras`` of a capture in the EasyMocap layout."""
    root = Path(root).resolve()
    return ViewFiles(
        tuple(tuple(easymocap.frame_path(root, "images", c, f) for c in cameras) for f in frames),
        tuple(tuple(easymocap.frame_path(root, "masks", c, f) for c in cameras) for f in frames),
        embed,
    )

"""Reading a silhouette mask file, with one documented rule for what counts as foreground.

The rule: a colour mask counts as its brightest colour channel (alpha ignored), so a silhouette
drawn in one colour channel works. The mask must then be two-valued: its darkest value is
background and its brightest foreground, whatever they are (0/255, 0/1, 0/128 alike). Soft
edges (anti-aliasing, JPEG) are tolerated up to ``SOFT_FRACTION`` of the pixels and thresholded
halfway between the two; more grey levels than that is not a silhouette and is refused. A mask
that is foreground (almost) everywhere, or over half the image and on all four borders, is
refused too: it is most often an inverted one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

#: Pixels strictly between background and foreground tolerated (soft edges, compression).
SOFT_FRACTION = 0.05
#: A silhouette covering this much of its image is refused (inverted, or no background at all);
#: so is one covering more than ``INVERTED_FRACTION`` and touching all four borders.
FULL_FRACTION = 0.98
INVERTED_FRACTION = 0.5


class MaskError(ValueError):
    """The file is not a usable silhouette; the message says why (the caller adds the file)."""


@dataclass(frozen=True)
class MaskReading:
    """silhouette (H, W) bool; how it was read, in words (for a one-time note to the user)."""

    silhouette: np.ndarray
    rule: str

    @property
    def touches_every_border(self) -> bool:
        s = self.silhouette
        return bool(s[0].any() and s[-1].any() and s[:, 0].any() and s[:, -1].any())


def to_silhouette(raw: np.ndarray) -> MaskReading:
    """raw: a decoded mask image, (H, W) or (H, W, 3|4), any integer dtype -> its silhouette.

    Raises MaskError for a mask that is not two-valued, or foreground nearly everywhere.
    """
    grey = raw if raw.ndim == 2 else raw[..., :3].max(axis=2)
    rule = "grey" if raw.ndim == 2 else "brightest colour channel"
    grey = np.ascontiguousarray(grey)
    lo, hi, _, _ = cv2.minMaxLoc(grey)  # several times numpy's speed: every frame's masks pass here
    if lo == hi:
        if hi > 0:
            raise MaskError(f"one value ({hi:g}) everywhere: no background at all (an image given as mask?)")
        return MaskReading(np.zeros(grey.shape, bool), f"{rule}, empty")
    soft = (cv2.countNonZero(cv2.inRange(grey, lo + 1, hi - 1)) if hi - lo > 1 else 0) / grey.size
    if soft > SOFT_FRACTION:
        raise MaskError(
            f"not a two-valued mask: {soft:.0%} of the pixels lie between background {lo:g} and foreground {hi:g} "
            "(a photograph, or a soft matte?); write 0 for background and one other value for the subject"
        )
    reading = MaskReading(
        grey > (lo + hi) / 2, f"{rule}, background {lo:g}, foreground {hi:g}" + (", soft edges" if soft else "")
    )
    fill = np.count_nonzero(reading.silhouette) / grey.size
    if fill >= FULL_FRACTION or (fill > INVERTED_FRACTION and reading.touches_every_border):
        raise MaskError(
            f"the silhouette covers {fill:.0%} of the image and touches every border: an inverted mask "
            "(subject 0, background set)?"
        )
    return reading


def decode_mask(data: bytes, flag: int = cv2.IMREAD_UNCHANGED) -> MaskReading:
    """A mask file's bytes -> its silhouette (``flag``: e.g. a reduced-size decode for viewing).
    Raises MaskError (undecodable, or see ``to_silhouette``)."""
    raw = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if raw is None:
        raise MaskError("unreadable image")
    return to_silhouette(raw)


def read_mask(path: Path) -> MaskReading:
    """Read one mask file. Raises MaskError (unreadable, or see ``to_silhouette``)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MaskError(f"cannot be read ({exc.strerror or exc})") from None
    return decode_mask(data)

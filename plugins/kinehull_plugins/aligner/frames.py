"""One frame's images prepared for the alignment error: distance tables, colours, pyramid."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import cv2
import numpy as np

from kinehull.geometry.camera import Camera
from kinehull_plugins.hull.carving import silhouette_distance
from kinehull_plugins.hull.silhouette import inside_distance

from .projection import CameraArrays


@dataclass(frozen=True, eq=False)
class FrameImages:
    """Everything the error needs from one frame's images, precomputed once.

    cameras: C cameras, all of size (W, H) (``of_views`` pads a rig of mixed sizes). images:
    (C, H, W, 3) float32 colours 0..255, or uint8 with ``keep_uint8`` (a quarter of the memory:
    ``bilinear`` samples both to the same values; the tracker's compiled kernels read float32).
    masks: (C, H, W) bool silhouettes. label: names the frame in error messages.
    distance: (C, H, W) float32 ``D``, pixels to the silhouette (0 inside).
    inside_distance: (C, H, W) float32 ``D_in``, pixels to the background (0 outside).
    rig: the cameras stacked for projection. uv_max: (2,) ``(W - 1, H - 1)``, the last pixel centre.
    centres: (C, 3) the camera centres.

    ``D`` is cv2.distanceTransform (exact L2) of the mask's complement minus 0.5, clipped at 0:
    the distance to the nearest silhouette pixel's centre, less half a pixel, so that the zero level
    sits near the pixel edge (where the true contour is) rather than on the outermost centres,
    which would pull projections about half a pixel inwards. ``D_in`` is the same for the mask; it
    only weights the colour term.
    """

    cameras: tuple[Camera, ...]
    images: np.ndarray
    masks: np.ndarray
    label: str = ""
    keep_uint8: bool = False
    distance: np.ndarray = field(init=False, repr=False)
    inside_distance: np.ndarray = field(init=False, repr=False)
    rig: CameraArrays = field(init=False, repr=False)
    uv_max: np.ndarray = field(init=False, repr=False)
    centres: np.ndarray = field(init=False, repr=False)
    # The coarser levels only: a frame in its own list is a reference cycle, which only the cyclic
    # GC frees, and every aligner run's frames stayed in memory until it ran (2.7 GB on the 20-frame
    # elbow at 320x240, docs/aligner.md).
    _coarser: list[FrameImages] = field(init=False, repr=False, default_factory=list)

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        images = np.asarray(self.images)
        if not (self.keep_uint8 and images.dtype == np.uint8):
            images = images.astype(np.float32, copy=False)
        masks = np.asarray(self.masks, dtype=bool)
        C = len(cams)
        if images.ndim != 4 or images.shape[0] != C or images.shape[3] != 3 or masks.shape != images.shape[:3]:
            raise ValueError(
                f"frame {self.label!r}: {C} cameras, images {images.shape}, masks {masks.shape}; "
                "expected (C, H, W, 3) and (C, H, W)"
            )
        H, W = masks.shape[1:]
        for cam in cams:
            if (cam.width, cam.height) != (W, H):
                raise ValueError(
                    f"frame {self.label!r}: camera {cam.name!r} is {cam.width}x{cam.height}, images {W}x{H}"
                )
        # Both tables in one block, shifted in place: the tracker builds a frame per captured frame.
        tables = np.empty((2, C, H, W), np.float32)
        for j, m in enumerate(masks):
            tables[0, j] = silhouette_distance(m)
            tables[1, j] = inside_distance(m)  # on the silhouette's box: it is 0 beyond
        tables -= 0.5
        np.maximum(tables, 0.0, out=tables)
        dist, inside = tables[0], tables[1]
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "images", images)
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "distance", dist)
        object.__setattr__(self, "inside_distance", inside)
        object.__setattr__(self, "rig", CameraArrays.of(cams))
        object.__setattr__(self, "uv_max", np.array([W - 1.0, H - 1.0]))
        object.__setattr__(self, "centres", np.stack([c.center for c in cams]))

    @classmethod
    def of_views(
        cls,
        cameras: tuple[Camera, ...],
        images: tuple[np.ndarray, ...],
        masks: tuple[np.ndarray, ...],
        label: str = "",
        keep_uint8: bool = False,
    ) -> FrameImages:
        """From one (H_c, W_c, 3) image and (H_c, W_c) mask per camera, whose sizes may differ (a
        rig of mixed cameras): a smaller view is padded at its right and bottom to the largest
        width and height, black and outside its silhouette, and its camera given that size.

        Pixel coordinates are unchanged, and a projection beyond a smaller camera's image reads the
        padding: outside the silhouette, as beyond any image (where the error extends the distance
        past the border, an upper bound of the same distance), and of colour weight 0.
        """
        W = max(c.width for c in cameras)
        H = max(c.height for c in cameras)
        if all((c.width, c.height) == (W, H) for c in cameras):
            return cls(cameras, np.stack(images), np.stack(masks), label, keep_uint8)
        padded_images = np.zeros((len(cameras), H, W, 3), np.asarray(images[0]).dtype)
        padded_masks = np.zeros((len(cameras), H, W), bool)
        for j, (cam, im, m) in enumerate(zip(cameras, images, masks)):
            if np.shape(m) != (cam.height, cam.width) or np.shape(im) != (cam.height, cam.width, 3):
                shapes = f"image {np.shape(im)}, mask {np.shape(m)}"
                raise ValueError(f"frame {label!r}: camera {cam.name!r} is {cam.width}x{cam.height}, {shapes}")
            padded_images[j, : cam.height, : cam.width] = im
            padded_masks[j, : cam.height, : cam.width] = m
        cams = tuple(dataclasses.replace(c, width=W, height=H) for c in cameras)
        return cls(cams, padded_images, padded_masks, label, keep_uint8)

    @property
    def size(self) -> tuple[int, int]:
        """(W, H)."""
        return self.masks.shape[2], self.masks.shape[1]

    def with_label(self, label: str) -> FrameImages:
        """The same frame named ``label``: the arrays (and the pyramid built so far) are shared, not rebuilt."""
        out = copy.copy(self)  # no __post_init__: nothing is recomputed
        object.__setattr__(out, "label", label)
        object.__setattr__(out, "_coarser", [f.with_label(label) for f in self._coarser])
        return out

    def downsampled(self) -> FrameImages:
        """Half resolution (cv2.pyrDown), with intrinsics scaled to match, for coarse-to-fine.

        Its colours are float32 (pyrDown of the float32 colours), whatever this frame stores."""
        imgs = np.stack([cv2.pyrDown(im.astype(np.float32, copy=False)) for im in self.images])
        # The mask is averaged then thresholded so that the coarse silhouette keeps its area.
        masks = np.stack([cv2.pyrDown(m.astype(np.float32)) >= 0.5 for m in self.masks])
        h, w = masks.shape[1:]
        # pyrDown maps pixel centre x to (x + 0.5) / 2 - 0.5.
        S = np.array([[0.5, 0, -0.25], [0, 0.5, -0.25], [0, 0, 1.0]])
        cams = tuple(Camera(c.name, w, h, S @ c.K, c.R, c.T, c.dist) for c in self.cameras)
        return FrameImages(cams, imgs, masks, self.label)

    def pyramid(self, levels: int) -> list[FrameImages]:
        """``levels`` frames, finest first (level 0 is ``self``); built once and kept, since a
        reference frame is aligned against every other frame."""
        while len(self._coarser) < levels - 1:
            self._coarser.append((self._coarser[-1] if self._coarser else self).downsampled())
        return [self, *self._coarser[: levels - 1]]

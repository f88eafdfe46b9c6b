"""Exact ray casting of an analytic subject into calibrated cameras (vectorised numpy).

Per camera every pixel centre casts one ray (through ``Camera.pixel_rays``, so lens distortion is
exact). Each primitive is moved into camera coordinates once; rays are tested only inside the image
rectangle that bounds the primitive's bounding sphere, and a depth buffer keeps the nearest hit.
Pixel ``(x, y)`` is the ray through the pixel centre at integer coordinates (OpenCV convention).
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from kinehull.geometry.camera import Camera

from .body import Subject
from .texture import Light, make_background

DEFAULT_LIGHT = Light()


@dataclass(frozen=True)
class ViewRender:
    """One camera's render.

    image: (H, W, 3) uint8 RGB; mask: (H, W) bool silhouette; labels: (H, W) int8 part index,
    -1 on background; depth: (H, W) float32 distance from the camera centre to the surface along
    the pixel's ray (metres), inf on background.
    """

    image: np.ndarray
    mask: np.ndarray
    labels: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class FrameRender:
    """All cameras of one frame: images (C, H, W, 3) uint8, masks (C, H, W) bool,
    labels (C, H, W) int8, depths (C, H, W) float32 (see :class:`ViewRender`)."""

    images: np.ndarray
    masks: np.ndarray
    labels: np.ndarray
    depths: np.ndarray


class _RayGrid:
    """Unit pixel rays in camera coordinates and per-row / per-column bounds of their slopes."""

    def __init__(self, camera: Camera):
        W, H = camera.width, camera.height
        xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        pix = np.stack([xs.ravel(), ys.ravel()], axis=1)
        # pixel_rays returns world directions R^T d_cam; undo R to keep a pose-independent grid.
        d = camera.pixel_rays(pix) @ camera.R.T
        self.rays = np.ascontiguousarray(d.reshape(H, W, 3))
        slope = self.rays[..., :2] / self.rays[..., 2:3]
        self.col_lo, self.col_hi = slope[..., 0].min(axis=0), slope[..., 0].max(axis=0)
        self.row_lo, self.row_hi = slope[..., 1].min(axis=1), slope[..., 1].max(axis=1)

    def rect(self, centre: np.ndarray, radius: float) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (y0, y1, x0, x1) holding every ray that can meet the sphere; None if none."""
        H, W = len(self.row_lo), len(self.col_lo)
        cx, cy, cz = centre
        if cz - radius <= 1e-6:  # sphere reaches behind the camera: no finite slope bounds
            return 0, H, 0, W
        den = cz * cz - radius * radius
        bounds = []
        for c in (cx, cy):
            # Slopes k of the two planes through the camera centre tangent to the sphere.
            half = radius * np.sqrt(c * c + den)
            bounds.append(((c * cz - half) / den, (c * cz + half) / den))
        (kx0, kx1), (ky0, ky1) = bounds
        cols = np.flatnonzero((self.col_hi >= kx0) & (self.col_lo <= kx1))
        rows = np.flatnonzero((self.row_hi >= ky0) & (self.row_lo <= ky1))
        if len(cols) == 0 or len(rows) == 0:
            return None
        return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


@lru_cache(maxsize=64)
def _ray_grid_cached(width: int, height: int, K: bytes, dist: bytes) -> _RayGrid:
    cam = Camera("grid", width, height, np.frombuffer(K).reshape(3, 3), np.eye(3), np.zeros(3), np.frombuffer(dist))
    return _RayGrid(cam)


def ray_grid(camera: Camera) -> _RayGrid:
    """Cached ray grid; it depends only on image size, K and distortion, not on the camera pose."""
    return _ray_grid_cached(camera.width, camera.height, camera.K.tobytes(), camera.dist.tobytes())


@lru_cache(maxsize=64)
def default_background(width: int, height: int, seed: int) -> np.ndarray:
    """Read-only (H, W, 3) uint8 backdrop, cached."""
    img = make_background(width, height, seed)
    img.setflags(write=False)
    return img


def camera_seed(camera: Camera) -> int:
    """A stable integer per camera name, so each camera gets its own backdrop."""
    return int(camera.name) if camera.name.isdigit() else zlib.crc32(camera.name.encode())


def render_view(
    subject: Subject,
    pose: np.ndarray,
    camera: Camera,
    *,
    light: Light | None = DEFAULT_LIGHT,
    background: np.ndarray | None = None,
    part_poses: np.ndarray | None = None,
) -> ViewRender:
    """Render one camera.

    pose: (n_dof,) subject pose. light: None for pure albedo. background: (H, W, 3) uint8, or None for
    the default backdrop of this camera. part_poses: (P, 4, 4) ``subject.forward(pose)`` if already known.
    """
    if subject.surface_kind != "primitives":
        raise NotImplementedError(f"no renderer for surface kind {subject.surface_kind!r}")
    T_parts = subject.forward(pose) if part_poses is None else part_poses
    grid = ray_grid(camera)
    H, W = camera.height, camera.width
    depth = np.full((H, W), np.inf)
    prim_id = np.full((H, W), -1, np.int16)
    cam_from_world = np.eye(4)
    cam_from_world[:3, :3], cam_from_world[:3, 3] = camera.R, camera.T
    origin = np.zeros(3)
    prim_table = []  # (part, primitive in part-local coords, camera-from-part motion)
    for p in range(len(subject.part_names)):
        M = cam_from_world @ T_parts[p]
        for prim in subject.part_primitives(p):
            g = len(prim_table)
            prim_table.append((p, prim, M))
            prim_c = prim.transformed(M)
            rect = grid.rect(*prim_c.bounding_sphere())
            if rect is None:
                continue
            y0, y1, x0, x1 = rect
            t = prim_c.intersect(origin, grid.rays[y0:y1, x0:x1].reshape(-1, 3)).reshape(y1 - y0, x1 - x0)
            zs, ids = depth[y0:y1, x0:x1], prim_id[y0:y1, x0:x1]  # views: updates land in the buffers
            nearer = t < zs
            zs[nearer] = t[nearer]
            ids[nearer] = g

    labels = np.full((H, W), -1, np.int8)
    bg = default_background(W, H, camera_seed(camera)) if background is None else background
    image = np.array(bg, dtype=np.uint8, copy=True)
    hit = np.flatnonzero(prim_id.ravel() >= 0)
    if len(hit):
        ids = prim_id.ravel()[hit]
        x_cam = depth.ravel()[hit, None] * grid.rays.reshape(-1, 3)[hit]
        colour = np.empty((len(hit), 3))
        part_of = np.array([p for p, _, _ in prim_table], np.int8)
        labels.ravel()[hit] = part_of[ids]
        # Shade primitive by primitive: group the hit pixels once instead of scanning per primitive.
        order = np.argsort(ids, kind="stable")
        starts = np.searchsorted(ids[order], np.arange(len(prim_table) + 1))
        for g, (p, prim, M) in enumerate(prim_table):
            sel = order[starts[g] : starts[g + 1]]
            if len(sel) == 0:
                continue
            local = (x_cam[sel] - M[:3, 3]) @ M[:3, :3]  # camera -> part-local
            rgb = subject.albedo(p, local)
            if light is not None:
                n_world = prim.normals(local) @ T_parts[p][:3, :3].T
                rgb = rgb * light.intensity(n_world)[:, None]
            colour[sel] = rgb
        image.reshape(-1, 3)[hit] = np.clip(np.round(colour * 255), 0, 255).astype(np.uint8)
    return ViewRender(image, labels >= 0, labels, depth.astype(np.float32))


def render_frame(
    subject: Subject,
    pose: np.ndarray,
    cameras: Sequence[Camera],
    *,
    light: Light | None = DEFAULT_LIGHT,
    backgrounds: Sequence[np.ndarray] | None = None,
) -> FrameRender:
    """Render every camera of one frame; pose: (n_dof,). backgrounds: one (H, W, 3) uint8 per camera or None."""
    T_parts = subject.forward(pose)
    views = [
        render_view(
            subject,
            pose,
            cam,
            light=light,
            background=None if backgrounds is None else backgrounds[i],
            part_poses=T_parts,
        )
        for i, cam in enumerate(cameras)
    ]
    return FrameRender(
        np.stack([v.image for v in views]),
        np.stack([v.mask for v in views]),
        np.stack([v.labels for v in views]),
        np.stack([v.depth for v in views]),
    )

"""Analytic test scenes: a rigid, textured union of primitives with exact images, depth and geometry.

An :class:`AnalyticScene` is a union of studio primitives (:class:`~.primitives.Ellipsoid`,
:class:`~.primitives.Capsule`) in its own reference frame, coloured by a texture of reference
coordinates (so the colour is fixed to the surface). Every method takes an optional rigid pose
``M`` (4, 4): the reference point ``X`` is at ``M X`` in the world; ``None`` is the identity.
Images are ray cast exactly (one ray per pixel centre, with the studio's ray grids, so lens
distortion is exact); inside tests, distances, colours, surface samples and visibility are exact
too. For tests and benchmarks that need ground truth without the articulated human.

Scenes: :func:`sphere_scene`, :func:`ellipsoid_scene`, :func:`two_spheres_scene` (for
:func:`ring_cameras`' default ring) and :func:`person_scene` (for :func:`person_cameras`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.camera import Camera

from .primitives import Ellipsoid, Primitive
from .render import FrameRender, ray_grid
from .rig import ring_rig


@dataclass(frozen=True, eq=False)
class SineTexture:
    """Colour ``c`` at ``x``: ``clip(128 + sum_t amps[t] sin(freqs[c, t] . x + phases[c, t]), 0, 255)``.

    freqs: (3, T, 3) wave vectors (rad/m) per colour channel; phases: (3, T); amps: (T,) colour units.
    """

    freqs: np.ndarray
    phases: np.ndarray
    amps: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) -> (N, 3) float64 RGB in 0..255."""
        arg = np.einsum("ctk,nk->nct", self.freqs, np.asarray(points, np.float64)) + self.phases
        return np.clip(128.0 + np.sin(arg) @ self.amps, 0.0, 255.0)


def _pose(M: np.ndarray | None) -> np.ndarray:
    return np.eye(4) if M is None else np.asarray(M, np.float64)


def _to_reference(points: np.ndarray, M: np.ndarray | None) -> np.ndarray:
    """points: (N, 3) world -> (N, 3) reference coordinates ``M^-1 X``."""
    points = np.asarray(points, np.float64)
    if M is None:
        return points
    M = np.asarray(M, np.float64)
    return (points - M[:3, 3]) @ M[:3, :3]


def _signed_distance(prim: Primitive, points: np.ndarray) -> np.ndarray:
    """points: (N, 3) -> (N,) signed distance, negative inside: exact for spheres and capsules,
    first order ``F / |grad F|`` of ``F = |u|^2 - 1`` for ellipsoids (good near the surface)."""
    if not isinstance(prim, Ellipsoid):
        return prim.implicit(points)
    r = np.asarray(prim.radii, np.float64)
    y = ((points - prim.centre) @ prim.axes) / r  # the ellipsoid is the unit sphere in y
    r2 = np.einsum("ni,ni->n", y, y)
    if np.allclose(r, r[0]):
        return (np.sqrt(r2) - 1.0) * r[0]
    grad = 2.0 * (y / r) @ prim.axes.T
    return (r2 - 1.0) / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)


@dataclass(frozen=True, eq=False)
class AnalyticScene:
    """A rigid union of primitives (reference coordinates) with a surface texture.

    texture: points (N, 3) reference -> (N, 3) float64 RGB in 0..255. background: grey level of
    the image outside the silhouette.
    """

    primitives: tuple[Primitive, ...]
    texture: Callable[[np.ndarray], np.ndarray]
    background: float = 0.0

    # ------------------------------------------------------------------------------ geometry
    def signed_distance(self, points: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
        """points: (N, 3) world -> (N,) signed distance to the union (min over primitives; < 0 inside)."""
        x = _to_reference(points, M)
        return np.min(np.stack([_signed_distance(p, x) for p in self.primitives]), axis=0)

    def distance(self, points: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
        """points: (N, 3) world -> (N,) unsigned distance to the surface."""
        return np.abs(self.signed_distance(points, M))

    def inside(self, points: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
        """points: (N, 3) world -> (N,) bool, inside the union (surface included)."""
        return self.signed_distance(points, M) <= 0.0

    def color(self, points: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
        """points: (N, 3) world, on the surface -> (N, 3) float64 texture colour 0..255."""
        return self.texture(_to_reference(points, M))

    def raycast(self, origin: np.ndarray, dirs: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
        """origin: (3,) world, outside the object; dirs: (N, 3) unit -> (N,) first hit distance, inf: miss."""
        M = _pose(M)
        o = np.asarray(origin, np.float64)
        return np.min(np.stack([p.transformed(M).intersect(o, dirs) for p in self.primitives]), axis=0)

    # ------------------------------------------------------------------------------ images
    def render(self, cameras: Sequence[Camera], M: np.ndarray | None = None) -> FrameRender:
        """Exact render at pose M, one ray per pixel centre, no shading (the texture's colour).

        Returns a studio ``FrameRender``: images (C, H, W, 3) uint8, masks (C, H, W) bool, labels
        (C, H, W) int8 primitive index (-1 background), depths (C, H, W) float32 ray distance (inf
        background). All cameras must share one image size.
        """
        views = [self._render_view(cam, _pose(M)) for cam in cameras]
        return FrameRender(*(np.stack(v) for v in zip(*views)))

    def views(self, cameras: Sequence[Camera], M: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """images (C, H, W, 3) uint8 and masks (C, H, W) bool at pose M (``render`` without the rest)."""
        r = self.render(cameras, M)
        return r.images, r.masks

    def _render_view(self, cam: Camera, M: np.ndarray) -> tuple[np.ndarray, ...]:
        grid = ray_grid(cam)
        H, W = cam.height, cam.width
        A = np.eye(4)  # camera from reference coordinates
        A[:3, :3], A[:3, 3] = cam.R, cam.T
        A = A @ M
        depth = np.full((H, W), np.inf)
        labels = np.full((H, W), -1, np.int8)
        for g, prim in enumerate(self.primitives):
            pc = prim.transformed(A)
            rect = grid.rect(*pc.bounding_sphere())
            if rect is None:
                continue
            y0, y1, x0, x1 = rect
            t = pc.intersect(np.zeros(3), grid.rays[y0:y1, x0:x1].reshape(-1, 3)).reshape(y1 - y0, x1 - x0)
            zs, ids = depth[y0:y1, x0:x1], labels[y0:y1, x0:x1]  # views: updates land in the buffers
            nearer = t < zs
            zs[nearer] = t[nearer]
            ids[nearer] = g
        mask = labels >= 0
        image = np.full((H, W, 3), np.clip(np.rint(self.background), 0, 255), np.uint8)
        x_cam = depth[mask][:, None] * grid.rays[mask]
        image[mask] = np.clip(np.rint(self.texture((x_cam - A[:3, 3]) @ A[:3, :3])), 0, 255).astype(np.uint8)
        return image, mask, labels, depth.astype(np.float32)

    # ------------------------------------------------------------------------------ surface points
    def sample_surface(self, n: int, seed: int = 0, M: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Up to n points area-uniform on the union's surface at pose M -> (points (K, 3), normals (K, 3)).

        Samples of one primitive that lie inside another are not on the surface and are dropped.
        """
        rng = np.random.default_rng(seed)
        areas = np.array([p.area() for p in self.primitives])
        counts = rng.multinomial(n, areas / areas.sum())
        samples = [p.sample(int(k), rng) for p, k in zip(self.primitives, counts)]
        x = np.concatenate([s[0] for s in samples]).reshape(-1, 3)
        nx = np.concatenate([s[1] for s in samples]).reshape(-1, 3)
        src = np.repeat(np.arange(len(counts)), counts)
        sd = np.stack([_signed_distance(p, x) for p in self.primitives])  # (P, K)
        sd[src, np.arange(len(x))] = np.inf  # a sample is on its own primitive
        keep = sd.min(axis=0) > 0.0
        M = _pose(M)
        return x[keep] @ M[:3, :3].T + M[:3, 3], nx[keep] @ M[:3, :3].T

    def visibility(
        self, points: np.ndarray, cameras: Sequence[Camera], M: np.ndarray | None = None, tol: float = 1e-4
    ) -> np.ndarray:
        """points: (N, 3) world, on the surface at pose M -> (N, C) bool: camera j sees the point.

        Seen: the first hit along the ray from the camera centre is the point (within ``tol`` metres)
        and it projects at least 1 px inside the image.
        """
        points = np.asarray(points, np.float64)
        vis = np.zeros((len(points), len(cameras)), bool)
        for j, cam in enumerate(cameras):
            d = points - cam.center
            dist = np.linalg.norm(d, axis=1)
            t = self.raycast(cam.center, d / dist[:, None], M)
            vis[:, j] = (np.abs(t - dist) < tol) & cam.in_image(cam.project(points), margin=1.0)
        return vis

    def visible_points(
        self, cameras: Sequence[Camera], M: np.ndarray | None = None, n: int = 800, seed: int = 0, min_views: int = 2
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface samples seen by at least ``min_views`` cameras at pose M (exact colour surface points).

        Returns (positions (K, 3) world, colors (K, 3) float64 0..255, visible (K, C) bool), K <= n.
        """
        p, _ = self.sample_surface(n, seed, M)
        vis = self.visibility(p, cameras, M)
        keep = vis.sum(axis=1) >= min_views
        return p[keep], self.color(p[keep], M), vis[keep]


# ---------------------------------------------------------------------------------- scenes
_SMOOTH_TEXTURE = SineTexture(
    freqs=np.array([[[40.0, 0.0, 25.0]], [[0.0, 35.0, -30.0]], [[30.0, 45.0, 0.0]]]),  # 14-25 cm periods
    phases=np.array([[0.3], [1.1], [2.0]]),
    amps=np.array([100.0]),
)


def _ellipsoid(centre, radii, rotation=None) -> Ellipsoid:
    axes = np.eye(3) if rotation is None else rotation
    return Ellipsoid(np.asarray(centre, np.float64), axes, np.asarray(radii, np.float64))


def sphere_scene() -> AnalyticScene:
    """Sphere of radius 0.3 m at the origin; smooth texture, black background."""
    return AnalyticScene((_ellipsoid(np.zeros(3), np.full(3, 0.3)),), _SMOOTH_TEXTURE)


def ellipsoid_scene() -> AnalyticScene:
    """Ellipsoid of semi-axes 0.35, 0.22, 0.15 m, rotated (xyz Euler 20, -30, 40 deg), near the origin."""
    rot = Rotation.from_euler("xyz", [20, -30, 40], degrees=True).as_matrix()
    return AnalyticScene((_ellipsoid([0.02, -0.03, 0.05], [0.35, 0.22, 0.15], rot),), _SMOOTH_TEXTURE)


def two_spheres_scene() -> AnalyticScene:
    """Two separate spheres (r 0.2 and 0.22 m): rays grazing one can cross the other's silhouette too."""
    return AnalyticScene(
        (_ellipsoid([-0.3, 0.1, 0.0], np.full(3, 0.2)), _ellipsoid([0.3, -0.1, 0.05], np.full(3, 0.22))),
        _SMOOTH_TEXTURE,
    )


def person_scene(seed: int = 0) -> AnalyticScene:
    """A rough, non-symmetric 'person' of 4 ellipsoids (torso, head, raised arm, leg; z 0.15-1.62 m).

    Texture: 3 random sine terms per channel, periods 0.25-0.5 m (smooth at 1 cm/px, yet enough to
    fix all 6 DOF), drawn from ``seed``; grey background 30.
    """
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 1.0], [0.0, 0.03, 1.5], [0.27, 0.0, 1.12], [-0.08, 0.0, 0.45]])
    radii = np.array([[0.18, 0.12, 0.34], [0.09, 0.1, 0.12], [0.055, 0.06, 0.28], [0.08, 0.08, 0.3]])
    rotvecs = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.45, 0.0], [0.12, -0.1, 0.0]])
    rots = Rotation.from_rotvec(rotvecs).as_matrix()
    T = 3
    dirs = rng.normal(size=(3, T, 3))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    freqs = dirs * (2 * np.pi / rng.uniform(0.25, 0.5, size=(3, T, 1)))
    phases = rng.uniform(0, 2 * np.pi, size=(3, T))
    prims = tuple(_ellipsoid(c, r, R) for c, r, R in zip(centres, radii, rots))
    return AnalyticScene(prims, SineTexture(freqs, phases, np.array([55.0, 35.0, 20.0])), background=30.0)


# ---------------------------------------------------------------------------------- cameras, poses
def ring_cameras(
    n: int = 8,
    width: int = 320,
    height: int = 240,
    *,
    radius: float = 2.5,
    heights: Sequence[float] = (0.4, -0.4),
    target_z: float = 0.0,
    fov_deg: float = 40.0,
    start_deg: float = 0.0,
    distortion: float | Sequence[float] | None = None,
) -> list[Camera]:
    """n cameras on a circle of ``radius`` around the z axis, all looking at ``(0, 0, target_z)``.

    Camera k ("00", "01", ...) sits at azimuth ``start_deg + 360 k / n`` and height
    ``heights[k % len(heights)]``; horizontal field of view ``fov_deg``. distortion: as ``ring_rig``.
    The defaults suit the sphere, ellipsoid and two-sphere scenes (~5.7 mm per pixel at 320x240).
    """
    focal = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    cams = []
    for k in range(n):
        z, azimuth = heights[k % len(heights)], start_deg + 360.0 * k / n
        (cam,) = ring_rig(1, width, height, focal, radius, z, target_z, distortion, start_angle_deg=azimuth)
        cams.append(dataclasses.replace(cam, name=f"{k:02d}"))
    return cams


def person_cameras(n: int = 8, width: int = 320, height: int = 240) -> list[Camera]:
    """The ring for :func:`person_scene`: radius 3 m, heights 1.7 / 0.7 m, looking at z = 0.95 m,
    focal 300 px per 320 px of width, camera 00 at azimuth 0.1 rad (~1 cm per pixel at 320x240)."""
    fov = 2 * np.degrees(np.arctan(160.0 / 300.0))
    return ring_cameras(
        n, width, height, radius=3.0, heights=(1.7, 0.7), target_z=0.95, fov_deg=fov, start_deg=np.degrees(0.1)
    )


def turntable_poses(
    n_frames: int,
    step_deg: float = 8.0,
    drift: Sequence[float] = (0.01, 0.005, 0.0),
    axis_point: Sequence[float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """(F, 4, 4) poses: frame k rotates by ``k * step_deg`` about the vertical axis through
    ``axis_point`` and translates by ``k * drift`` (metres). Frame 0 is the identity."""
    k = np.arange(n_frames, dtype=np.float64)
    R = Rotation.from_rotvec(np.outer(np.radians(step_deg * k), [0.0, 0.0, 1.0])).as_matrix().reshape(-1, 3, 3)
    a = np.asarray(axis_point, np.float64)
    out = np.tile(np.eye(4), (n_frames, 1, 1))
    out[:, :3, :3] = R
    out[:, :3, 3] = a - R @ a + k[:, None] * np.asarray(drift, np.float64)
    return out

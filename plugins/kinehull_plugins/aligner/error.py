"""Temporal-SFS alignment error (paper §2.3, Eq. 1-4) of coloured surface points against one frame.

Conventions
-----------
- A motion ``M`` is a (4, 4) rigid transform ``X -> R X + t`` (metres) that carries the object from
  the pose of the CSPs' frame to the pose of the frame the images belong to.
- ``D_j(u)``: distance in pixels from ``u`` to silhouette ``S_j``, 0 inside (see ``FrameImages``).

Residual (one CSP ``W`` with colour ``c``, one camera ``j``, ``u = π_j(M W)``)
-----------------------------------------------------------------------------
- silhouette: ``sqrt(alpha) * D_j(u)`` for every camera. ``D`` is 0 inside, so always including it
  is Eq. 2 without a switch: the residual is continuous across the silhouette boundary.
- colour: ``w_j * f(D_j(u)) * (I_j(u) - c)`` (3 values), with
  ``w_j = visible_j * (1 - exp(-(D_in(u0) / tau)^2))`` where ``D_in`` is the distance to the
  background and ``u0`` the projection under the *starting* motion of the solve (held fixed while
  it runs), and the fade ``f(D) = exp(-(D / tau)^2)``, 1 inside.
  Why: (a) the first pixels inside a contour hold mixed object/background colours and grazing views
  of the surface; on the analytic test scene a third of the visible (CSP, camera) pairs project
  within 1.5 px of the contour, with median colour error 40 at the true motion, which biased the fit
  by ~0.2 deg; the silhouette term is exact there, so those pairs' colour terms are dropped.
  (b) That weight must not follow the motion: a weight evaluated at the current projection lets the
  fit lower E by sliding points into the contour band (tried, linear loss: 0.75 deg bias). (c) Eq. 1 switches
  colour off outside the silhouette; a hard switch makes r jump when a projection crosses the
  contour, which stalls LM, so it is the smooth fade ``f``.

So ``sum(r**2)`` is the paper's ``E`` with colour counted for the pairs that start well inside the
silhouette, faded out over ~tau pixels beyond the contour. Visibility still changes between frames
(self-occlusion, shading), leaving a few colour outliers of 100+ units; ``align_pair`` therefore
defaults to a Cauchy loss (see ``lm.robustify``), and re-solves to refresh the held weights.

Outside the image, ``D`` is extended by ``D(clamp(u)) + |u - clamp(u)|``: continuous, with a
gradient pointing back into the image, and an upper bound of the true distance. Points behind a
camera get ``D = width + height`` with zero gradient. Both keep every residual finite.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from kinehull.geometry.camera import Camera
from kinehull.geometry.rigid import apply
from kinehull_plugins.hull.carving import sample_masks, silhouette_distance

DEFAULT_ALPHA = 100.0  # 1 pixel of silhouette distance weighs as 10 colour units (of 0..255)
DEFAULT_TAU = 1.5  # pixels: width of the band inside the contour over which colour fades in
MIN_CSPS = 6  # a 6-DOF fit from fewer points is under-determined in practice


# ----------------------------------------------------------------------------------------- CSPs
@dataclass(frozen=True)
class CSPSet:
    """Coloured surface points of one frame.

    positions: (N, 3) float64 metres. colors: (N, 3) float64, 0..255.
    visible: (N, C) bool, camera ``j`` of that frame sees the point (its colour term counts).
    """

    positions: np.ndarray
    colors: np.ndarray
    visible: np.ndarray

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        col = np.asarray(self.colors, dtype=np.float64).reshape(-1, 3)
        vis = np.asarray(self.visible, dtype=bool)
        if vis.ndim != 2 or len(col) != len(pos) or len(vis) != len(pos):
            raise ValueError(
                f"CSPs: positions {pos.shape}, colors {col.shape}, visible {vis.shape}; expected (N, 3), (N, 3), (N, C)"
            )
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "colors", col)
        object.__setattr__(self, "visible", vis)

    def __len__(self) -> int:
        return len(self.positions)

    def usable(self) -> np.ndarray:
        """(N,) bool: finite position and colour, seen by at least one camera."""
        return np.isfinite(self.positions).all(1) & np.isfinite(self.colors).all(1) & self.visible.any(1)

    def subset(self, keep: np.ndarray) -> CSPSet:
        """The CSPs selected by a (N,) bool mask or an index array."""
        return CSPSet(self.positions[keep], self.colors[keep], self.visible[keep])


def as_csps(obj: object) -> CSPSet:
    """A ``CSPSet`` from any object (or mapping) with ``positions``, ``colors`` and ``visible``."""
    if isinstance(obj, CSPSet):
        return obj
    get = obj.get if isinstance(obj, Mapping) else lambda k: getattr(obj, k, None)
    missing = [k for k in ("positions", "colors", "visible") if get(k) is None]
    if missing:
        raise TypeError(f"CSPs of type {type(obj).__name__} lack {missing}")
    return CSPSet(get("positions"), get("colors"), get("visible"))


# ----------------------------------------------------------------------------------- one frame
@dataclass(frozen=True, eq=False)
class FrameImages:
    """Everything the error needs from one frame's images, precomputed once.

    cameras: C cameras, all of size (W, H). images: (C, H, W, 3) float32 colours 0..255.
    masks: (C, H, W) bool silhouettes. label: names the frame in error messages.
    table: (C, H, W, 5) float32 ``[D, D_in, R, G, B]`` sampled together by one gather.

    ``D`` is cv2.distanceTransform (exact L2) of the mask's complement minus 0.5, clipped at 0:
    the distance to the nearest silhouette pixel's centre, less half a pixel, so that the zero level
    sits near the pixel edge (where the true contour is) rather than on the outermost centres,
    which would pull projections about half a pixel inwards. ``D_in`` is the same for the mask
    (distance to the background, 0 outside); it only weights the colour term.
    """

    cameras: tuple[Camera, ...]
    images: np.ndarray
    masks: np.ndarray
    label: str = ""
    table: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        images = np.asarray(self.images, dtype=np.float32)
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
        table = np.empty((C, H, W, 5), dtype=np.float32)
        for j in range(C):
            # D: distance to the silhouette; D_in: distance to the background (silhouette of ~mask).
            for k, m in enumerate((masks[j], ~masks[j])):
                table[j, ..., k] = np.maximum(silhouette_distance(m) - 0.5, 0.0)
        table[..., 2:] = images
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "images", images)
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "table", table)

    @property
    def size(self) -> tuple[int, int]:
        """(W, H)."""
        return self.masks.shape[2], self.masks.shape[1]

    @property
    def distance(self) -> np.ndarray:
        """(C, H, W) float32 distance to the silhouette, pixels (0 inside)."""
        return self.table[..., 0]

    def downsampled(self) -> FrameImages:
        """Half resolution (cv2.pyrDown), with intrinsics scaled to match, for coarse-to-fine."""
        imgs = np.stack([cv2.pyrDown(im) for im in self.images])
        # The mask is averaged then thresholded so that the coarse silhouette keeps its area.
        masks = np.stack([cv2.pyrDown(m.astype(np.float32)) >= 0.5 for m in self.masks])
        h, w = masks.shape[1:]
        # pyrDown maps pixel centre x to (x + 0.5) / 2 - 0.5.
        S = np.array([[0.5, 0, -0.25], [0, 0.5, -0.25], [0, 0, 1.0]])
        cams = tuple(Camera(c.name, w, h, S @ c.K, c.R, c.T, c.dist) for c in self.cameras)
        return FrameImages(cams, imgs, masks, self.label)

    def pyramid(self, levels: int) -> list[FrameImages]:
        """``levels`` frames, finest first (level 0 is ``self``)."""
        out = [self]
        for _ in range(levels - 1):
            out.append(out[-1].downsampled())
        return out


# ----------------------------------------------------------------------------------- sampling
def sample_table(table: np.ndarray, cam_index: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of a (C, H, W, K) table and their exact derivatives.

    cam_index: (P,) int camera of each sample; uv: (P, 2) pixels (finite).
    Returns values (P, K) and d/du, d/dv (P, K, 2). ``uv`` is clamped to the image; the caller
    extends ``D`` beyond it. The derivative is that of the bilinear interpolant itself, so analytic
    and finite-difference Jacobians agree (and no gradient images need storing).
    """
    C, H, W, K = table.shape
    x = np.clip(uv[:, 0], 0.0, W - 1.0)
    y = np.clip(uv[:, 1], 0.0, H - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), W - 2)
    y0 = np.minimum(np.floor(y).astype(np.intp), H - 2)
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    flat = table.reshape(-1, K)
    base = (cam_index * H + y0) * W + x0
    v00, v01 = flat[base], flat[base + 1]
    v10, v11 = flat[base + W], flat[base + W + 1]
    top = v00 + fx * (v01 - v00)
    bottom = v10 + fx * (v11 - v10)
    value = top + fy * (bottom - top)
    dx = (1 - fy) * (v01 - v00) + fy * (v11 - v10)
    dy = bottom - top
    # A clamped coordinate does not move the sample: its derivative is 0.
    dx *= ((uv[:, 0] >= 0) & (uv[:, 0] <= W - 1))[:, None]
    dy *= ((uv[:, 1] >= 0) & (uv[:, 1] <= H - 1))[:, None]
    return value.astype(np.float64), np.stack([dx, dy], axis=-1).astype(np.float64)


def projection_jacobian(cam: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """points: (N, 3) world -> uv (N, 2), d uv / d X (N, 2, 3), in_front (N,) bool.

    Pinhole with OpenCV's 5-term distortion, differentiated analytically. Behind the camera uv is
    NaN and the Jacobian 0.
    """
    xc = points @ cam.R.T + cam.T
    z = xc[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    x, y = xc[:, 0] / zs, xc[:, 1] / zs
    # d(x/z, y/z)/d xc: (N, 2, 3)
    dn = np.zeros((len(points), 2, 3))
    dn[:, 0, 0] = 1 / zs
    dn[:, 1, 1] = 1 / zs
    dn[:, 0, 2] = -x / zs
    dn[:, 1, 2] = -y / zs
    if cam.has_distortion:
        k1, k2, p1, p2, k3 = cam.dist[:5]
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        Jd = np.empty((len(points), 2, 2))
        Jd[:, 0, 0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        Jd[:, 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        Jd[:, 1, 0] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        Jd[:, 1, 1] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        dn = Jd @ dn
        x, y = xd, yd
    K2 = cam.K[:2, :2]
    uv = np.stack([x, y], axis=1) @ K2.T + cam.K[:2, 2]
    J = K2 @ dn @ cam.R
    uv[~front] = np.nan
    J[~front] = 0.0
    return uv, J, front


# ----------------------------------------------------------------------------------- residual
@dataclass(frozen=True)
class ErrorOptions:
    """alpha: weight of the squared silhouette distance against squared colour units (Eq. 2).
    tau: pixels inside the contour over which the colour term fades in.
    use_color: False gives the silhouette-only variant (Eq. 2 alone).
    """

    alpha: float = DEFAULT_ALPHA
    tau: float = DEFAULT_TAU
    use_color: bool = True


def _sample(points: np.ndarray, frame: FrameImages, jac: bool):
    """Project (N, 3) points into every camera and sample D, D_in and colour, with derivatives.

    Returns, over the N*C (point, camera) pairs in point-major order: D (P,), dD/duv (P, 2),
    table values (P, 5), their d/duv (P, 5, 2), front (P,) bool, and d uv / d X (N, C, 2, 3) or None.
    """
    N, C = len(points), len(frame.cameras)
    W, H = frame.size
    uv = np.empty((N, C, 2))
    Juv = np.zeros((N, C, 2, 3))
    front = np.empty((N, C), dtype=bool)
    for j, cam in enumerate(frame.cameras):
        uv[:, j], Juv[:, j], front[:, j] = projection_jacobian(cam, points)
    uv = uv.reshape(-1, 2)
    front = front.ravel()
    safe = np.where(front[:, None], uv, 0.0)
    val, grad = sample_table(frame.table, np.tile(np.arange(C), N), safe)  # (P, 5), (P, 5, 2)
    # Extend D beyond the image by the distance to the image (see module docstring).
    over = safe - np.clip(safe, 0.0, np.array([W - 1.0, H - 1.0]))
    out_len = np.linalg.norm(over, axis=1)
    D = val[:, 0] + out_len
    gD = grad[:, 0] + np.divide(over, out_len[:, None], out=np.zeros_like(over), where=out_len[:, None] > 0)
    D[~front] = W + H
    gD[~front] = 0.0
    val[~front, 1] = 0.0  # behind the camera: not inside, no colour
    return D, gD, val, grad, front, (Juv if jac else None)


def color_weights(points: np.ndarray, visible: np.ndarray, frame: FrameImages, tau: float = DEFAULT_TAU) -> np.ndarray:
    """(N, C) float colour weights ``visible * (1 - exp(-(D_in / tau)^2))`` of points (N, 3) in ``frame``.

    Evaluated once per solve (at the starting motion) and then held fixed, see module docstring.
    """
    _, _, val, _, _, _ = _sample(points, frame, False)
    w = 1.0 - np.exp(-((val[:, 1] / tau) ** 2))
    return np.asarray(visible, dtype=np.float64) * w.reshape(len(points), -1)


def residuals(
    points: np.ndarray,
    colors: np.ndarray,
    weights: np.ndarray,
    frame: FrameImages,
    options: ErrorOptions = ErrorOptions(),
    dpoints: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Residual of points already moved into ``frame``'s pose, and optionally its Jacobian.

    points: (N, 3) moved CSP positions; colors: (N, 3); weights: (N, C) colour weights of the
    cameras of ``frame`` (bool visibility works; 0 drops the pair's colour term, see
    ``color_weights``). dpoints: (N, 3, P) d points / d params, or None.
    Returns r (N*C + 3*V,) — silhouette terms in (point, camera) order, then the colour terms of the
    V pairs of non-zero weight — and J (len(r), P) when ``dpoints`` is given.
    """
    N, C = len(points), len(frame.cameras)
    D, gD, val, grad, front, Juv = _sample(points, frame, dpoints is not None)
    sa = np.sqrt(options.alpha)
    parts = [sa * D]
    wt = np.asarray(weights, dtype=np.float64).ravel()
    sel = (wt > 0) if options.use_color else np.zeros(N * C, dtype=bool)
    if sel.any():
        # Fade the colour term out beyond the contour, as Eq. 1 switches it off there.
        fade = np.exp(-((D[sel] / options.tau) ** 2))
        w = wt[sel] * fade
        diff = val[sel, 2:] - np.repeat(colors, C, axis=0)[sel]
        parts.append((w[:, None] * diff).ravel())
    r = np.concatenate(parts)
    if dpoints is None:
        return r, None

    # Chain rule: d r / d params = d r / d uv · d uv / d X · d X / d params.
    duv = np.einsum("nkab,nbp->nkap", Juv, dpoints).reshape(N * C, 2, -1)  # (N*C, 2, P)
    blocks = [sa * np.einsum("ia,iap->ip", gD, duv)]
    if sel.any():
        # d(w (I - c)) = w dI + (I - c) dw/dD dD; off-image axes already have zero derivative.
        dw = ((-2 * D[sel] / options.tau**2) * w)[:, None] * gD[sel]
        g = w[:, None, None] * grad[sel, 2:] + diff[:, :, None] * dw[:, None, :]
        blocks.append(np.einsum("ica,iap->icp", g, duv[sel]).reshape(-1, duv.shape[-1]))
    return r, np.concatenate(blocks)


# ----------------------------------------------------------------------------------- visibility
def transfer_visibility(csps: CSPSet, source: Sequence[Camera], target: Sequence[Camera], M: np.ndarray) -> np.ndarray:
    """(N, C_target) bool: the cameras of the target frame to use for the colour term of CSPs moved by M.

    Source visibility is kept for the cameras (paired by index) that still face the moved point:
    a pseudo-normal (mean direction to the cameras that saw the point) is rotated by M and a camera
    is dropped once it views it at more than 80 degrees. Conservative: no camera is added, since
    occlusion in the target frame is unknown.
    """
    X = csps.positions
    src_c = np.stack([c.center for c in source])  # (C, 3)
    to_cam = src_c[None] - X[:, None]
    to_cam /= np.linalg.norm(to_cam, axis=2, keepdims=True)
    n = (to_cam * csps.visible[..., None]).sum(1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    Y = X @ M[:3, :3].T + M[:3, 3]
    n2 = n @ M[:3, :3].T
    tgt_c = np.stack([c.center for c in target])
    d2 = tgt_c[None] - Y[:, None]
    d2 /= np.linalg.norm(d2, axis=2, keepdims=True)
    facing = np.einsum("nck,nk->nc", d2, n2) > np.cos(np.radians(80.0))
    C = min(len(source), len(target))
    out = np.zeros((len(X), len(target)), dtype=bool)
    out[:, :C] = csps.visible[:, :C] & facing[:, :C]
    return out


# ----------------------------------------------------------------------------------- Eq. 3-4
def pair_weights(
    csps: CSPSet, source: FrameImages, target: FrameImages, M: np.ndarray, options: ErrorOptions, visibility: str
) -> np.ndarray:
    """(N, C_target) colour weights of CSPs of ``source`` moved by M into ``target``.

    visibility: ``"transfer"`` (see ``transfer_visibility``) or ``"source"`` (visible flags as given).
    """
    if visibility == "source":
        vis = csps.visible
    elif visibility == "transfer":
        vis = transfer_visibility(csps, source.cameras, target.cameras, M)
    else:
        raise ValueError(f"visibility must be 'transfer' or 'source', not {visibility!r}")
    return color_weights(apply(M, csps.positions), vis, target, options.tau)


def two_way_residuals(
    M: np.ndarray,
    csps1: CSPSet,
    frame1: FrameImages,
    csps2: CSPSet,
    frame2: FrameImages,
    options: ErrorOptions = ErrorOptions(),
    visibility: str = "transfer",
    weights_at: np.ndarray | None = None,
) -> np.ndarray:
    """Residual vector of Eq. 4: CSPs of t1 moved by M into frame 2, CSPs of t2 by M⁻¹ into frame 1.

    weights_at: (4, 4) motion at which the colour weights are evaluated (M itself if None).
    """
    W = M if weights_at is None else weights_at
    Minv = np.linalg.inv(M)
    w1 = pair_weights(csps1, frame1, frame2, W, options, visibility)
    w2 = pair_weights(csps2, frame2, frame1, np.linalg.inv(W), options, visibility)
    r1, _ = residuals(apply(M, csps1.positions), csps1.colors, w1, frame2, options)
    r2, _ = residuals(apply(Minv, csps2.positions), csps2.colors, w2, frame1, options)
    return np.concatenate([r1, r2])


def two_way_error(M: np.ndarray, csps1: CSPSet, frame1: FrameImages, csps2: CSPSet, frame2: FrameImages, **kw) -> float:
    """E(M) of Eq. 4: the sum of squared residuals of ``two_way_residuals``."""
    r = two_way_residuals(M, csps1, frame1, csps2, frame2, **kw)
    return float(r @ r)


def rotvec_jacobian(w: np.ndarray) -> np.ndarray:
    """(3, 3) right Jacobian J_r(w) of SO(3): d(R(w) v)/dw = -R(w) [v]x J_r(w)."""
    th = np.linalg.norm(w)
    Wx = skew(w)
    if th < 1e-6:
        return np.eye(3) - 0.5 * Wx + Wx @ Wx / 6.0
    return np.eye(3) - (1 - np.cos(th)) / th**2 * Wx + (th - np.sin(th)) / th**3 * (Wx @ Wx)


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def silhouette_agreement(csps: CSPSet, frame: FrameImages, M: np.ndarray, tolerance_px: float = 1.5) -> float:
    """Share of (CSP, camera) pairs whose point, moved by M (4, 4), projects within ``tolerance_px``
    of the frame's silhouette (off-image counts as outside). Near 1 for a right motion: every surface
    point lies inside every silhouette, seen or not."""
    if len(csps) == 0:
        return 0.0
    points = apply(M, csps.positions)
    inside = [
        sample_masks(cam, frame.masks[j], points, distance=frame.table[j, ..., 0], tolerance_px=tolerance_px)
        for j, cam in enumerate(frame.cameras)
    ]
    return float(np.mean(inside))

"""Exact image-based bounding edges (paper §2.1): each boundary ray cut by every other silhouette.

For a ray ``X(λ) = C + λ d`` of camera j and another camera i, the camera-i coordinates are the affine
``a + λ b`` (``a = R_i C + T_i``, ``b = R_i d``), so the projected point is the 1D homography
``u(λ) = (A_xy + λ B_xy) / (A_z + λ B_z)`` of a straight image line, with the closed-form inverse
``λ = (A_x − u_x A_z) / (u_x B_z − B_x)``. Every image-rectangle and depth constraint is therefore linear in
λ: the part of the ray that projects into image i (in front of camera i) is one exact λ interval.

Pinhole cameras (exact): the segment clipped to the silhouette's bounding box is traversed pixel by
pixel, all rays at once: the status (inside/outside, with the nearest-pixel convention of
``hull.carving.sample_masks``) can only change where the line crosses a grid line ``x = m − ½`` or
``y = m − ½``; the pixels on both sides of every crossing are looked up, and the crossings where the
status changes become λ interval ends, exactly on pixel borders. A coverage sweep then intersects the interval
sets of all cameras ``i ≠ j``. The result is the exact visual hull of the pixel-square silhouettes.

Lens distortion (choice): the line is sampled every ``line_step`` px in camera i's *undistorted
normalised* plane, where it is straight and the λ mapping stays exact; each sample is distorted to a
pixel for the mask lookup, and each run end is bisected 8 times between its outside and inside samples
(exact to ``line_step / 256`` px, unless a crossing shorter than ``line_step`` is skipped: use 0.2 px
for strong distortion). The clip box is the bounding box of the undistorted image border, padded;
samples whose distorted pixel falls outside the image are outside.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from kinehull.geometry.camera import Camera, distort
from kinehull_plugins.csp.contours import BoundarySamples, sample_boundaries
from kinehull_plugins.hull.carving import sample_masks

_CHUNK = 1 << 22  # line cells rasterised at once (bounds memory at ~200 MB)
_MIN_LENGTH = 1e-9  # metres: shorter segments are dropped
_BISECT = 8  # bisection steps for run ends with distortion: line_step / 2^8 px


@dataclass(frozen=True)
class BoundingEdges:
    """Bounding edges of all sampled boundary rays, as flat ragged arrays.

    samples: the boundary samples; ray r is ``samples`` row r (camera, contour, index, pixel).
    origins: (R, 3) float64 ray origins (source camera centres).
    directions: (R, 3) float64 unit ray directions.
    seg_ray: (S,) int32 ray of each segment; segments sorted by ray, then by λ.
    seg_start, seg_end: (S,) float64 λ (metres along the ray) of each segment's ends, start < end.
    """

    samples: BoundarySamples
    origins: np.ndarray
    directions: np.ndarray
    seg_ray: np.ndarray
    seg_start: np.ndarray
    seg_end: np.ndarray

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    def endpoints(self) -> np.ndarray:
        """(S, 2, 3) float64 world start and end point of every segment."""
        o, d = self.origins[self.seg_ray], self.directions[self.seg_ray]
        return np.stack([o + self.seg_start[:, None] * d, o + self.seg_end[:, None] * d], axis=1)

    def nonempty_rays(self) -> np.ndarray:
        """(M,) sorted indices of the rays with at least one segment."""
        return np.unique(self.seg_ray)


def check_inputs(
    cameras: Sequence[Camera], masks: Sequence[np.ndarray], images: Sequence[np.ndarray] | None = None
) -> None:
    """Raise ValueError naming the camera for a count mismatch, a wrong mask/image shape or an empty silhouette.

    An empty silhouette is an error, not a skipped view: every point of the object projects inside every
    silhouette, so an empty one means a failed segmentation (or the object out of view) and an empty hull.
    """
    if len(cameras) != len(masks):
        raise ValueError(f"{len(cameras)} cameras but {len(masks)} silhouettes")
    if len(cameras) < 2:
        raise ValueError(f"bounding edges need at least 2 cameras, got {len(cameras)}")
    if images is not None and len(images) != len(cameras):
        raise ValueError(f"{len(cameras)} cameras but {len(images)} images")
    for j, cam in enumerate(cameras):
        m = np.asarray(masks[j])
        if m.shape != (cam.height, cam.width):
            raise ValueError(f"camera {cam.name!r}: silhouette has shape {m.shape}, expected {(cam.height, cam.width)}")
        if not m.any():
            raise ValueError(f"camera {cam.name!r}: the silhouette is empty (the visual hull would be empty)")
        if images is not None:
            im = np.asarray(images[j])
            if im.shape != (cam.height, cam.width, 3):
                raise ValueError(
                    f"camera {cam.name!r}: image has shape {im.shape}, expected {(cam.height, cam.width, 3)}"
                )


def default_max_lambda(cameras: Sequence[Camera]) -> float:
    """Far end of every ray: 4 × the rig's largest centre-to-centre distance (the object is inside the rig)."""
    c = np.stack([cam.center for cam in cameras])
    span = float(np.max(np.linalg.norm(c[:, None] - c[None], axis=-1)))
    return 4.0 * (span if span > 0 else 1.0)


def _clip_box(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Plane in which lines are sampled: (M (3, 3) camera->plane homogeneous map, lo (2,), hi (2,), px_per_unit)."""
    if not cam.has_distortion:
        # Pixel plane: the rint() lookup keeps pixels [-0.5, size - 0.5).
        eps = 1e-6
        return cam.K, np.array([-0.5 + eps, -0.5 + eps]), np.array([cam.width - 0.5 - eps, cam.height - 0.5 - eps]), 1.0
    w, h = cam.width, cam.height
    n = 64
    border = np.concatenate(
        [
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, -0.5)], 1),
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, h - 0.5)], 1),
            np.stack([np.full(n, -0.5), np.linspace(-0.5, h - 0.5, n)], 1),
            np.stack([np.full(n, w - 0.5), np.linspace(-0.5, h - 0.5, n)], 1),
        ]
    )
    und = cv2.undistortPoints(border[:, None, :], cam.K, cam.dist).reshape(-1, 2)
    pad = 0.02 * (und.max(0) - und.min(0))
    return np.eye(3), und.min(0) - pad, und.max(0) + pad, float(max(cam.K[0, 0], cam.K[1, 1]))


def _lambda_range(A: np.ndarray, B: np.ndarray, lo_box: np.ndarray, hi_box: np.ndarray, lam_max: float):
    """λ interval where ``(A + λ B)`` is in front (z > 0) and inside the box. A: (3,), B: (R, 3) -> lo, hi (R,)."""
    R = len(B)
    lo = np.zeros(R)
    hi = np.full(R, lam_max)
    # Constraints p + λ q >= 0: depth, then x >= x0, x <= x1, y >= y0, y <= y1 (each times z > 0).
    ps = [
        np.full(R, A[2] - 1e-9),
        A[0] - lo_box[0] * A[2],
        hi_box[0] * A[2] - A[0],
        A[1] - lo_box[1] * A[2],
        hi_box[1] * A[2] - A[1],
    ]
    qs = [
        B[:, 2],
        B[:, 0] - lo_box[0] * B[:, 2],
        hi_box[0] * B[:, 2] - B[:, 0],
        B[:, 1] - lo_box[1] * B[:, 2],
        hi_box[1] * B[:, 2] - B[:, 1],
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in zip(ps, qs):
            root = -p / q
            lo = np.where(q > 0, np.maximum(lo, root), lo)
            hi = np.where(q < 0, np.minimum(hi, root), hi)
            hi = np.where((q == 0) & (p < 0), -np.inf, hi)
    return lo, hi


def _to_plane(A: np.ndarray, B: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Plane point (R, 2) of ``A + λ B`` (A (3,), B (R, 3), lam (R,)), finite for λ = inf when B_z > 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        h = A + lam[:, None] * B
        p = h[:, :2] / h[:, 2:3]
        far = np.isinf(lam)
        p[far] = B[far, :2] / B[far, 2:3]
    return p


def _plane_to_lambda(A: np.ndarray, B: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Closed-form inverse of the line homography. A (3,), B (R, 3), p (R, 2) plane points -> (R,) λ."""
    den_x = p[:, 0] * B[:, 2] - B[:, 0]
    den_y = p[:, 1] * B[:, 2] - B[:, 1]
    use_x = np.abs(den_x) >= np.abs(den_y)  # the better-conditioned image axis
    num = np.where(use_x, A[0] - p[:, 0] * A[2], A[1] - p[:, 1] * A[2])
    den = np.where(use_x, den_x, den_y)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = num / den
    return np.where(den == 0, np.inf, lam)


def _inside_plane(cam: Camera, mask: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """plane: (N, 2) points of the sampling plane (pixels, or normalised if distorted) -> (N,) bool in mask."""
    pix = distort(plane, cam.dist) @ cam.K[:2, :2].T + cam.K[:2, 2] if cam.has_distortion else plane
    with np.errstate(invalid="ignore"):
        iuv = np.nan_to_num(np.rint(pix), nan=-1.0, posinf=-1.0, neginf=-1.0).astype(np.intp)
    return _lookup(mask, iuv[:, 0], iuv[:, 1])


def _lookup(mask: np.ndarray, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """mask at integer pixels (ix, iy), False outside the image."""
    h, w = mask.shape
    ok = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
    out = np.zeros(len(ix), bool)
    out[ok] = mask[iy[ok], ix[ok]]
    return out


def _runs_from_events(ray, t, state, kind):
    """Inside runs from per-ray events (sorted here): state = inside after the event; kind 0 start, 2 end."""
    order = np.lexsort((kind, t, ray))
    ray, t, state, kind = ray[order], t[order], state[order], kind[order]
    first = np.r_[True, ray[1:] != ray[:-1]]
    prev = np.r_[False, state[:-1]] & ~first
    rs = np.flatnonzero(state & ~prev)
    re = np.flatnonzero(~state & prev)  # every ray ends with a kind-2 event whose state is False
    return ray[rs], t[rs], t[re], kind[rs] == 0, kind[re] == 2


def _pinhole_runs(mask, p0, v, g0, n_cross):
    """Exact runs of a pinhole line ``p0 + t v`` (t in [0, 1], pixel plane) through the pixel squares.

    Only grid-line crossings can change the status: at each one the pixels on both sides are looked up
    directly (no sort of all crossings); only the few crossings where the status changes are sorted.
    Returns ray, t_start, t_end, start_at_clip, end_at_clip (per run), inside at t = 0 and at t = 1 (per ray).
    """
    n_r = len(p0)
    r_all = np.arange(n_r)
    e0 = np.rint(p0).astype(np.int64)
    e1 = np.rint(p0 + v).astype(np.int64)
    in0 = _lookup(mask, e0[:, 0], e0[:, 1])
    in1 = _lookup(mask, e1[:, 0], e1[:, 1])
    ev_r, ev_t, ev_s, ev_k = (
        [r_all, r_all],
        [np.zeros(n_r), np.ones(n_r)],
        [in0, np.zeros(n_r, bool)],
        [np.zeros(n_r, np.int8), np.full(n_r, 2, np.int8)],
    )
    for ax in range(2):
        nc = n_cross[:, ax]
        r_ax = np.repeat(r_all, nc)
        k = np.arange(len(r_ax)) - np.repeat(np.cumsum(nc) - nc, nc)
        fwd = v[r_ax, ax] > 0
        # Grid line m - 1/2 between pixels m - 1 and m, enumerated in the direction of travel.
        m = np.where(fwd, g0[r_ax, ax] + 1 + k, g0[r_ax, ax] - k)
        t = (m - 0.5 - p0[r_ax, ax]) / v[r_ax, ax]
        other = np.rint(p0[r_ax, 1 - ax] + t * v[r_ax, 1 - ax]).astype(np.int64)
        before = np.where(fwd, m - 1, m)
        after = np.where(fwd, m, m - 1)
        xy_b = (before, other) if ax == 0 else (other, before)
        xy_a = (after, other) if ax == 0 else (other, after)
        s_b, s_a = _lookup(mask, *xy_b), _lookup(mask, *xy_a)
        ch = np.flatnonzero(s_b != s_a)
        ev_r.append(r_ax[ch])
        ev_t.append(np.clip(t[ch], 0.0, 1.0))
        ev_s.append(s_a[ch])
        ev_k.append(np.ones(len(ch), np.int8))
    rr, ts, te, at_lo, at_hi = _runs_from_events(*(np.concatenate(x) for x in (ev_r, ev_t, ev_s, ev_k)))
    return rr, ts, te, at_lo, at_hi, in0, in1


def _sampled_runs(cam, mask, p0, v, cnt):
    """Runs of a line sampled at ``cnt`` points per ray in camera cam's normalised plane (distortion).

    Each run end is bisected between its outside and inside samples. Same returns as ``_pinhole_runs``.
    """
    n_r = len(p0)
    ray = np.repeat(np.arange(n_r), cnt)
    offs = np.cumsum(cnt) - cnt
    t = (np.arange(len(ray)) - offs[ray]) / (cnt[ray] - 1)
    inside = _inside_plane(cam, mask, p0[ray] + t[:, None] * v[ray])
    first = np.zeros(len(ray), bool)
    first[offs] = True
    last = np.zeros(len(ray), bool)
    last[offs + cnt - 1] = True
    rs = np.flatnonzero(inside & ~(np.r_[False, inside[:-1]] & ~first))
    re = np.flatnonzero(inside & ~(np.r_[inside[1:], False] & ~last))
    rr = ray[rs]
    at_lo, at_hi = first[rs], last[re]
    ts, te = t[rs].copy(), t[re].copy()
    for ends, idx, step_in, clip in ((ts, rs, 1, at_lo), (te, re, -1, at_hi)):
        inner = np.flatnonzero(~clip)
        t_in, t_out = t[idx[inner]], t[idx[inner] - step_in]
        r_in = rr[inner]
        for _ in range(_BISECT):
            t_mid = 0.5 * (t_in + t_out)
            hit = _inside_plane(cam, mask, p0[r_in] + t_mid[:, None] * v[r_in])
            t_in = np.where(hit, t_mid, t_in)
            t_out = np.where(hit, t_out, t_mid)
        ends[inner] = 0.5 * (t_in + t_out)
    return rr, ts, te, at_lo, at_hi, inside[offs], inside[offs + cnt - 1]


def ray_intervals(
    cam: Camera,
    mask: np.ndarray,
    origin: np.ndarray,
    directions: np.ndarray,
    line_step: float = 0.5,
    outside_keeps: bool = False,
    lam_max: float = np.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ intervals where rays project inside one silhouette.

    cam, mask: camera i and its (H, W) bool silhouette. origin: (3,) common ray origin; directions:
    (R, 3) unit. Returns (ray (M,) int64, start (M,) float64, end (M,) float64), disjoint per ray, sorted.
    ``outside_keeps``: the parts of a ray outside image i (or behind camera i) count as inside.
    """
    M, box_lo, box_hi, px_unit = _clip_box(cam)
    mask = np.asarray(mask, dtype=bool)
    A = M @ (cam.R @ origin + cam.T)
    B = directions @ (M @ cam.R).T
    lo, hi = _lambda_range(A, B, box_lo, box_hi, lam_max)  # the part of each ray seen by camera i
    pinhole = not cam.has_distortion
    if pinhole and mask.any():
        # Traverse only the silhouette's bounding box, one outside pixel wider: the rest is outside.
        ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        t_lo = np.maximum(box_lo, [xs[0] - 1.5, ys[0] - 1.5])
        t_hi = np.minimum(box_hi, [xs[-1] + 1.5, ys[-1] + 1.5])
        lo_t, hi_t = _lambda_range(A, B, t_lo, t_hi, lam_max)
    else:
        lo_t, hi_t = lo, hi
    valid = np.flatnonzero(lo_t < hi_t)
    rays_out, s_out, e_out = [], [], []
    if outside_keeps:
        # What camera i cannot see does not cut: before / after its view, or all of a ray it misses.
        seen = lo < hi
        r_all = np.arange(len(B))
        rays_out += [r_all[~seen], r_all[seen], r_all[seen]]
        s_out += [np.zeros((~seen).sum()), np.zeros(seen.sum()), hi[seen]]
        e_out += [np.full((~seen).sum(), lam_max), lo[seen], np.full(seen.sum(), lam_max)]
    P0 = _to_plane(A, B[valid], lo_t[valid])
    P1 = _to_plane(A, B[valid], hi_t[valid])
    if pinhole:
        # Exact traversal: the line changes pixel only where it crosses x = m - 0.5 or y = m - 0.5.
        g0, g1 = np.floor(P0 + 0.5).astype(np.int64), np.floor(P1 + 0.5).astype(np.int64)
        n_cross = np.abs(g1 - g0)  # (R, 2) grid lines crossed along x and y
        counts = n_cross.sum(axis=1) + 2  # work per ray: crossings, plus t = 0 and t = 1
    else:
        length_px = np.linalg.norm(P1 - P0, axis=1) * px_unit
        counts = np.maximum(2, np.ceil(length_px / line_step).astype(np.int64) + 1)
    # Chunks of whole rays, each with at most ~_CHUNK crossings or samples (at least one ray).
    csum = np.cumsum(counts)
    start = 0
    while start < len(valid):
        stop = max(start + 1, int(np.searchsorted(csum, csum[start] - counts[start] + _CHUNK, side="right")))
        sl = slice(start, stop)
        start = stop
        p0, v = P0[sl], P1[sl] - P0[sl]
        if pinhole:
            rr, ts, te, at_lo, at_hi, _, _ = _pinhole_runs(mask, p0, v, g0[sl], n_cross[sl])
        else:
            rr, ts, te, at_lo, at_hi, _, _ = _sampled_runs(cam, mask, p0, v, counts[sl])
        gray = valid[sl][rr]
        Bs = B[gray]
        lam_s = _plane_to_lambda(A, Bs, p0[rr] + ts[:, None] * v[rr])
        lam_e = _plane_to_lambda(A, Bs, p0[rr] + te[:, None] * v[rr])
        # The clip ends are known exactly: use them rather than re-inverting t = 0 / t = 1.
        lo_r, hi_r = lo_t[gray], hi_t[gray]
        rays_out.append(gray)
        s_out.append(np.where(at_lo, lo_r, np.maximum(lam_s, lo_r)))
        e_out.append(np.where(at_hi, hi_r, np.minimum(lam_e, hi_r)))
    if not rays_out:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    ray = np.concatenate(rays_out).astype(np.int64)
    s = np.concatenate(s_out)
    e = np.concatenate(e_out)
    keep = e > s
    ray, s, e = ray[keep], s[keep], e[keep]
    order = np.lexsort((s, ray))
    ray, s, e = ray[order], s[order], e[order]
    if outside_keeps and len(ray):
        # Join intervals that touch (a run reaching the image border and the unseen stretch beyond).
        join = np.r_[False, (ray[1:] == ray[:-1]) & (s[1:] <= e[:-1])]
        heads = np.flatnonzero(~join)
        ray, s, e = ray[heads], s[heads], np.maximum.reduceat(e, heads)
    return ray, s, e


def intersect_intervals(
    sets: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-ray intersection of several interval sets (each disjoint per ray) by a coverage sweep.

    sets: one (ray (M,), start (M,), end (M,)) per camera. Returns (ray, start, end) of the λ ranges
    covered by every set, sorted by ray then start.
    """
    n = len(sets)
    ray = np.concatenate([s[0] for s in sets] * 2)
    lam = np.concatenate([s[1] for s in sets] + [s[2] for s in sets])
    m = sum(len(s[0]) for s in sets)
    kind = np.r_[np.ones(m, np.int64), -np.ones(m, np.int64)]
    # Ends sort before starts at equal λ, so intervals that only touch give no zero-length piece.
    order = np.lexsort((kind, lam, ray))
    ray, lam, kind = ray[order], lam[order], kind[order]
    cover = np.cumsum(kind)  # every ray's events sum to 0, so the count restarts at each ray
    at = np.flatnonzero((cover == n) & (kind == 1))
    s, e, r = lam[at], lam[at + 1], ray[at]
    keep = e > s
    return r[keep], s[keep], e[keep]


def bounding_edges(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    step: int = 2,
    samples: BoundarySamples | None = None,
    line_step: float = 0.5,
    outside_keeps: bool = False,
    max_lambda: float | None = None,
) -> BoundingEdges:
    """Exact image-based bounding edges of every sampled silhouette boundary point.

    masks: one (H, W) bool per camera. step: contour sampling (ignored when ``samples`` is given).
    line_step: pixels between samples of a projected ray. outside_keeps: a camera does not cut the parts of
    a ray it cannot see (outside its image or behind it). max_lambda: far end of the rays (metres),
    default ``default_max_lambda``. Raises ValueError (naming the camera) on bad shapes or an empty silhouette.
    """
    check_inputs(cameras, masks)
    lam_max = default_max_lambda(cameras) if max_lambda is None else float(max_lambda)
    samples = sample_boundaries(masks, step) if samples is None else samples
    n = len(samples)
    origins = np.zeros((n, 3))
    directions = np.zeros((n, 3))
    rays, starts, ends = [], [], []
    for j, cam in enumerate(cameras):  # loop over source cameras, then over the other cameras
        idx = samples.of_camera(j)
        if idx.size == 0:
            continue
        d = cam.pixel_rays(samples.pixels[idx])
        origins[idx] = cam.center
        directions[idx] = d
        sets = [
            ray_intervals(cameras[i], masks[i], cam.center, d, line_step, outside_keeps, lam_max)
            for i in range(len(cameras))
            if i != j
        ]
        r, s, e = intersect_intervals(sets)
        rays.append(idx[r])
        starts.append(s)
        ends.append(e)
    if rays:
        ray, s, e = np.concatenate(rays), np.concatenate(starts), np.concatenate(ends)
    else:
        ray, s, e = np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    keep = e - s > _MIN_LENGTH  # pieces where two cameras' borders meet to rounding error carry nothing
    ray, s, e = ray[keep], s[keep], e[keep]
    order = np.lexsort((s, ray))
    return BoundingEdges(samples, origins, directions, ray[order].astype(np.int32), s[order], e[order])


def bounding_edges_reference(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    samples: BoundarySamples,
    rays: np.ndarray | None = None,
    lam_step: float = 5e-4,
    lam_range: tuple[float, float] | None = None,
    outside_keeps: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-ray reference: plain loops, dense λ sampling, ``sample_masks`` lookups (for tests and benchmarks).

    rays: (M,) indices into ``samples`` (default all). lam_step: metres between λ samples over
    ``lam_range`` (default (0, default_max_lambda)). Returns (ray, start, end) like ``BoundingEdges``'s
    seg_ray / seg_start / seg_end, each end at the midpoint between an inside and an outside sample.
    """
    check_inputs(cameras, masks)
    lo, hi = lam_range if lam_range is not None else (0.0, default_max_lambda(cameras))
    lam = np.arange(lo + lam_step / 2, hi, lam_step)
    rays = np.arange(len(samples)) if rays is None else np.asarray(rays)
    out_r, out_s, out_e = [], [], []
    for r in rays:
        j = int(samples.camera[r])
        cam = cameras[j]
        d = cam.pixel_rays(samples.pixels[r][None])[0]
        pts = cam.center + lam[:, None] * d
        inside = np.ones(len(lam), bool)
        for i, (other, mask) in enumerate(zip(cameras, masks)):
            if i != j:
                inside &= sample_masks(other, np.asarray(mask, bool), pts, outside_keeps)
        edges = np.diff(np.r_[0, inside.astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            out_r.append(r)
            out_s.append(lam[a] - lam_step / 2 if a > 0 else lo)
            out_e.append(lam[b - 1] + lam_step / 2 if b < len(lam) else hi)
    return np.asarray(out_r, np.int64), np.asarray(out_s, float), np.asarray(out_e, float)

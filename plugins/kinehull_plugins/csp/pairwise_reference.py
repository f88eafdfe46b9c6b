"""The CSP extractor as it was before issue 14's speed work: numpy, one camera pair at a time.

A reference for tests and benchmarks only (``tests/test_csp_speed.py``, ``benchmarks/bench_csp.py``):
the compiled extractor must give the same bounding edges (to 1e-9 m) and the same CSPs (to 0.1 mm)
on pinhole rigs, and the benchmark reports its speed against this one measured in the same run.
Shared pieces that did not change (input checks, clip boxes, ``CSPArrays``, ``footprint``) are imported.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from kinehull.geometry.camera import Camera, distort
from kinehull_plugins.csp.bounding_edges import (
    BoundingEdges,
    _clip_box,
    boundary_rays,
    check_inputs,
    default_max_lambda,
)
from kinehull_plugins.csp.contours import BoundarySamples, sample_boundaries
from kinehull_plugins.csp.surface_points import CSPArrays, EdgeArcs, _hull_box, footprint, seen_by_source
from kinehull_plugins.hull.carving import inside_silhouettes

_CHUNK = 1 << 22  # line cells rasterised at once (bounds memory at ~200 MB)
_BISECT = 8  # bisection steps for run ends with distortion: line_step / 2^8 px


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


def bounding_edges_pairwise_reference(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    step: int = 2,
    samples: BoundarySamples | None = None,
    line_step: float = 0.5,
    outside_keeps: bool = False,
    max_lambda: float | None = None,
) -> BoundingEdges:
    """``bounding_edges`` as it was: a Python loop over source cameras and camera pairs (same arguments)."""
    check_inputs(cameras, masks)
    lam_max = default_max_lambda(cameras) if max_lambda is None else float(max_lambda)
    samples = sample_boundaries(masks, step) if samples is None else samples
    origins, directions = boundary_rays(cameras, samples)
    rays, starts, ends = [np.zeros(0, np.int64)], [np.zeros(0)], [np.zeros(0)]
    for j, cam in enumerate(cameras):  # loop over source cameras, then over the other cameras
        idx = samples.of_camera(j)
        if idx.size == 0:
            continue
        sets = [
            ray_intervals(cameras[i], masks[i], cam.center, directions[idx], line_step, outside_keeps, lam_max)
            for i in range(len(cameras))
            if i != j
        ]
        r, s, e = intersect_intervals(sets)
        rays.append(idx[r])
        starts.append(s)
        ends.append(e)
    ray, s, e = np.concatenate(rays), np.concatenate(starts), np.concatenate(ends)
    return BoundingEdges.of_segments(samples, origins, directions, ray, s, e)


def _sample_bilinear(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """image: (H, W, 3), pixels: (N, 2) (x, y) -> (N, 3) float32, bilinear with float32 weights, edge-clamped."""
    h, w = image.shape[:2]
    x = np.clip(pixels[:, 0], 0, w - 1)
    y = np.clip(pixels[:, 1], 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.intp), w - 2) if w > 1 else np.zeros(len(x), np.intp)
    y0 = np.minimum(np.floor(y).astype(np.intp), h - 2) if h > 1 else np.zeros(len(y), np.intp)
    fx = (x - x0)[:, None].astype(np.float32)
    fy = (y - y0)[:, None].astype(np.float32)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    im = image.astype(np.float32, copy=False)
    top = im[y0, x0] * (1 - fx) + im[y0, x1] * fx
    bot = im[y1, x0] * (1 - fx) + im[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def _visibility(
    cameras: Sequence[Camera],
    masks: Sequence[np.ndarray],
    points: np.ndarray,
    box: np.ndarray,
    source: np.ndarray | None = None,
    n_tests: int = 8,
    offset: np.ndarray | float | None = None,
    outside_keeps: bool = False,
    margin: float = 1.5,
) -> np.ndarray:
    """``surface_points.visibility`` as it was: numpy, loops over cameras (same arguments)."""
    points = np.asarray(points, np.float64)
    n, C = len(points), len(cameras)
    vis = np.zeros((n, C), bool)
    if n == 0:
        return vis
    masks = [np.asarray(m, bool) for m in masks]
    s0 = 2.0 * footprint(cameras, points) if offset is None else np.broadcast_to(np.asarray(offset, float), (n,))
    s0 = np.maximum(s0, 1e-6)
    frac = np.linspace(0.0, 1.0, n_tests)
    for c, cam in enumerate(cameras):  # loop over cameras; all points and tests at once
        uv = cam.project(points)
        seen = cam.in_image(uv)
        if margin > 0:
            dt = cv2.distanceTransform(masks[c].astype(np.uint8), cv2.DIST_L2, 5)
            iuv = np.rint(uv[seen]).astype(np.intp)
            seen[seen] = dt[iuv[:, 1], iuv[:, 0]] >= margin
        u = cam.center - points
        dist = np.linalg.norm(u, axis=1)
        u = u / np.maximum(dist, 1e-12)[:, None]
        # Distance at which the segment leaves the box (slab exit), and never beyond the camera.
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hi = np.where(u > 0, (box[1] - points) / u, np.where(u < 0, (box[0] - points) / u, np.inf))
        s_exit = np.minimum(t_hi.min(axis=1), dist)
        s_exit = np.maximum(s_exit, s0)
        s = s0[:, None] * (s_exit / s0)[:, None] ** frac[None, :]  # (N, T) geometric spacing
        idx = np.flatnonzero(seen)
        if idx.size:
            tests = points[idx, None, :] + s[idx, :, None] * u[idx, None, :]
            blocked = inside_silhouettes(cameras, masks, tests.reshape(-1, 3), outside_keeps).reshape(len(idx), n_tests)
            vis[idx, c] = ~blocked.any(axis=1)
    return seen_by_source(vis, source)


def _colour_stats(
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    points: np.ndarray,
    visible: np.ndarray,
    source: np.ndarray | None = None,
    source_pixels: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``surface_points.colour_stats`` as it was: numpy, loops over cameras (same arguments)."""
    n = len(points)
    total = np.zeros((n, 3), np.float64)
    total2 = np.zeros(n, np.float64)
    for c, (cam, img) in enumerate(zip(cameras, images)):
        vis_c = visible[:, c]
        own = np.zeros(n, bool) if source is None else vis_c & (source == c)
        idx = np.flatnonzero(vis_c & ~own)
        cols = [_sample_bilinear(img, cam.project(points[idx])).astype(np.float64)]
        rows = [idx]
        if own.any():
            o = np.flatnonzero(own)
            rows.append(o)
            cols.append(np.asarray(img)[source_pixels[o, 1], source_pixels[o, 0]].astype(np.float64))
        for r, col in zip(rows, cols):
            total[r] += col
            total2[r] += (col * col).sum(axis=1)
    count = visible.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / np.maximum(count, 1)[:, None]
        var = total2 / np.maximum(count, 1) - (mean * mean).sum(axis=1)
    var = np.where(count >= 2, np.maximum(var, 0.0), np.inf)
    return mean.astype(np.float32), var.astype(np.float32)


def csps_from_edges_reference(
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    masks: Sequence[np.ndarray],
    edges: BoundingEdges,
    samples_per_edge: int = 24,
    refine: int = 8,
    select: str = "variance",
    n_tests: int = 8,
    outside_keeps: bool = False,
    margin: float = 1.5,
) -> CSPArrays:
    """``csps_from_edges`` as it was: numpy, loops over cameras (same arguments)."""
    if select not in ("variance", "midpoint"):
        raise ValueError(f"select must be 'variance' or 'midpoint', got {select!r}")
    C = len(cameras)
    if len(edges.seg_ray) == 0:
        return CSPArrays.empty(C)
    masks = [np.asarray(m, bool) for m in masks]
    arcs = EdgeArcs.of(edges)
    rays, n_csp, edge_len, locate = arcs.rays, len(arcs.rays), arcs.edge_len, arcs.locate
    box = _hull_box(edges)
    o, d = edges.origins[rays], edges.directions[rays]
    src = edges.samples.camera[rays].astype(np.int64)
    src_px = edges.samples.inner[rays]

    # Visibility per segment, at its midpoint, reused by every sample on it.
    mids = (
        edges.origins[edges.seg_ray]
        + (0.5 * (edges.seg_start + edges.seg_end))[:, None] * edges.directions[edges.seg_ray]
    )
    seg_src = edges.samples.camera[edges.seg_ray].astype(np.int64)
    seg_vis = _visibility(cameras, masks, mids, box, seg_src, n_tests, outside_keeps=outside_keeps, margin=margin)

    def evaluate(csp: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seg, lam = locate(csp, s)
        pts = o[csp] + lam[:, None] * d[csp]
        _, var = _colour_stats(cameras, images, pts, seg_vis[seg], src[csp], src_px[csp])
        return var, lam

    if select == "midpoint":
        best_s = 0.5 * edge_len
    else:
        n = max(1, samples_per_edge)
        k = np.arange(n)
        csp = np.repeat(np.arange(n_csp), n)
        s = ((np.tile(k, n_csp) + 0.5) / n) * edge_len[csp]
        var, _ = evaluate(csp, s)
        pick = np.argmin(var.reshape(n_csp, n), axis=1)  # first minimum on ties (deterministic)
        best_s = (pick + 0.5) / n * edge_len
        if refine > 0:
            h = edge_len / n
            off = np.linspace(-1.0, 1.0, refine + 2)[1:-1]  # excludes the coarse neighbours themselves
            csp_r = np.repeat(np.arange(n_csp), refine + 1)
            s_r = (best_s[:, None] + np.c_[np.zeros(n_csp), h[:, None] * off[None, :]]).ravel()
            var_r, _ = evaluate(csp_r, s_r)
            pick_r = np.argmin(var_r.reshape(n_csp, refine + 1), axis=1)
            best_s = s_r.reshape(n_csp, refine + 1)[np.arange(n_csp), pick_r]
    _, lam = locate(np.arange(n_csp), best_s)
    pos = o + lam[:, None] * d
    vis = _visibility(cameras, masks, pos, box, src, n_tests, outside_keeps=outside_keeps, margin=margin)
    col, var = _colour_stats(cameras, images, pos, vis, src, src_px)
    sm = edges.samples
    return CSPArrays(
        positions=pos,
        colors=col,
        camera=sm.camera[rays].astype(np.int16),
        contour=sm.contour[rays].astype(np.int32),
        contour_index=sm.index[rays].astype(np.int32),
        visible=vis,
        variance=var,
        segments=edges.endpoints(),
        segment_ray=arcs.seg_edge.astype(np.int32),
    )

"""Compiled per-ray cutting (numba, cached): each boundary ray against every other silhouette.

The geometry is the one of ``bounding_edges`` (module docstring there): in camera c's plane the ray is
the line ``A + λ B``, every image-box constraint is linear in λ, and the exact status changes lie on
grid-line crossings. Per ray, the cameras are taken tightest first and each one is traversed only
inside the ray's envelope, the λ range of the intersection so far (exact: what lies outside it is cut
anyway); the first envelope is the intersection of every camera's silhouette box (epipolar culling:
a camera whose silhouette box misses the ray's projection empties it, with no traversal at all).
"""

from __future__ import annotations

import numba
import numpy as np

from kinehull_plugins.csp.kernels import _mask_at

_BISECT = 8  # bisection steps for run ends with distortion: line_step / 2^8 px


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lambda_range(a0, a1, a2, b0, b1, b2, box, lam_max):
    """λ interval where ``A + λ B`` is in front (z > 0) and inside box (x0, y0, x1, y1) of the plane."""
    lo = 0.0
    hi = lam_max
    x0, y0, x1, y1 = box[0], box[1], box[2], box[3]
    # Constraints p + λ q >= 0: depth, then x >= x0, x <= x1, y >= y0, y <= y1 (each times z > 0).
    for k in range(5):
        if k == 0:
            p, q = a2 - 1e-9, b2
        elif k == 1:
            p, q = a0 - x0 * a2, b0 - x0 * b2
        elif k == 2:
            p, q = x1 * a2 - a0, x1 * b2 - b0
        elif k == 3:
            p, q = a1 - y0 * a2, b1 - y0 * b2
        else:
            p, q = y1 * a2 - a1, y1 * b2 - b1
        root = -p / q
        if q > 0:
            lo = max(lo, root)
        elif q < 0:
            hi = min(hi, root)
        elif p < 0:
            hi = -np.inf
    return lo, hi


@numba.njit(cache=True, error_model="numpy", inline="always")
def _to_lambda(a0, a1, a2, b0, b1, b2, px, py):
    """Closed-form inverse of the line homography at plane point (px, py), on the better-conditioned axis."""
    den_x = px * b2 - b0
    den_y = py * b2 - b1
    if abs(den_x) >= abs(den_y):
        num, den = a0 - px * a2, den_x
    else:
        num, den = a1 - py * a2, den_y
    return np.inf if den == 0 else num / den


@numba.njit(cache=True, error_model="numpy", inline="always")
def _inside_plane(flat, offset, width, height, K, dist, c, x, y):
    """Normalised undistorted plane point of distorted camera c -> nearest pixel inside the mask."""
    k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    u = np.rint(K[c, 0, 0] * xd + K[c, 0, 1] * yd + K[c, 0, 2])
    v = np.rint(K[c, 1, 0] * xd + K[c, 1, 1] * yd + K[c, 1, 2])
    if not (np.isfinite(u) and np.isfinite(v)) or abs(u) > 1e9 or abs(v) > 1e9:
        return False
    return _mask_at(flat, offset, width, height, c, np.int64(u), np.int64(v))


@numba.njit(cache=True, error_model="numpy")
def _pixel_runs(flat, offset, width, height, c, x0, y0, x1, y1, ts, te, lo_end, hi_end):
    """Exact inside runs of the pixel-plane line from (x0, y0) (t = 0) to (x1, y1) (t = 1) of camera c.

    The status (nearest pixel inside the mask) can only change where the line crosses ``x = m - 1/2``
    or ``y = m - 1/2``: the pixels on both sides of each crossing are compared, the x and y crossings
    merged in t (x first at equal t). Writes t ranges into ts, te and whether each end is the clip end
    into lo_end, hi_end (capacity: crossings / 2 + 2); returns the number of runs.
    """
    vx, vy = x1 - x0, y1 - y0
    g0x, g0y = np.int64(np.floor(x0 + 0.5)), np.int64(np.floor(y0 + 0.5))
    nx = abs(np.int64(np.floor(x1 + 0.5)) - g0x)
    ny = abs(np.int64(np.floor(y1 + 0.5)) - g0y)
    n = 0
    state = _mask_at(flat, offset, width, height, c, np.int64(np.rint(x0)), np.int64(np.rint(y0)))
    if state:
        ts[0] = 0.0
        lo_end[0] = True
    sx = 1 if vx > 0 else -1
    sy = 1 if vy > 0 else -1
    # Grid line m - 1/2 between pixels m - 1 and m, enumerated in the direction of travel.
    mx = g0x + 1 if vx > 0 else g0x
    my = g0y + 1 if vy > 0 else g0y
    kx = 0
    ky = 0
    tx = (mx - 0.5 - x0) / vx if nx > 0 else np.inf
    ty = (my - 0.5 - y0) / vy if ny > 0 else np.inf
    while kx < nx or ky < ny:
        if tx <= ty:
            t = tx
            other = np.int64(np.rint(y0 + t * vy))
            s_b = _mask_at(flat, offset, width, height, c, mx - 1 if sx > 0 else mx, other)
            s_a = _mask_at(flat, offset, width, height, c, mx if sx > 0 else mx - 1, other)
            kx += 1
            mx += sx
            tx = (mx - 0.5 - x0) / vx if kx < nx else np.inf
        else:
            t = ty
            other = np.int64(np.rint(x0 + t * vx))
            s_b = _mask_at(flat, offset, width, height, c, other, my - 1 if sy > 0 else my)
            s_a = _mask_at(flat, offset, width, height, c, other, my if sy > 0 else my - 1)
            ky += 1
            my += sy
            ty = (my - 0.5 - y0) / vy if ky < ny else np.inf
        if s_b != s_a and s_a != state:
            tc = min(max(t, 0.0), 1.0)
            if s_a:
                ts[n] = tc
                lo_end[n] = False
            else:
                te[n] = tc
                hi_end[n] = False
                n += 1
            state = s_a
    if state:
        te[n] = 1.0
        hi_end[n] = True
        n += 1
    return n


@numba.njit(cache=True, error_model="numpy", inline="always")
def _bisect(flat, offset, width, height, K, dist, c, x0, y0, vx, vy, t_in, t_out):
    """The run end between an inside sample ``t_in`` and an outside one ``t_out``, bisected ``_BISECT`` times."""
    for _ in range(_BISECT):
        t_mid = 0.5 * (t_in + t_out)
        if _inside_plane(flat, offset, width, height, K, dist, c, x0 + t_mid * vx, y0 + t_mid * vy):
            t_in = t_mid
        else:
            t_out = t_mid
    return 0.5 * (t_in + t_out)


@numba.njit(cache=True, error_model="numpy")
def _sampled_runs(flat, offset, width, height, K, dist, c, x0, y0, vx, vy, cnt, ts, te, lo_end, hi_end):
    """Runs of the normalised-plane line of distorted camera c sampled at ``cnt`` points, each inner end
    bisected ``_BISECT`` times between its inside and outside samples. Same outputs as ``_pixel_runs``
    (capacity cnt / 2 + 2)."""
    n = 0
    prev = False
    for k in range(cnt):
        t = k / (cnt - 1)
        ins = _inside_plane(flat, offset, width, height, K, dist, c, x0 + t * vx, y0 + t * vy)
        if ins and not prev:
            if k == 0:
                ts[n] = 0.0
                lo_end[n] = True
            else:
                ts[n] = _bisect(flat, offset, width, height, K, dist, c, x0, y0, vx, vy, t, (k - 1) / (cnt - 1))
                lo_end[n] = False
        if prev and not ins:
            te[n] = _bisect(flat, offset, width, height, K, dist, c, x0, y0, vx, vy, (k - 1) / (cnt - 1), t)
            hi_end[n] = False
            n += 1
        prev = ins
    if prev:
        te[n] = 1.0
        hi_end[n] = True
        n += 1
    return n


@numba.njit(cache=True, error_model="numpy")
def _grow(a, need):
    if a.shape[0] >= need:
        return a
    out = np.empty(max(need, 2 * a.shape[0]), a.dtype)
    out[: a.shape[0]] = a
    return out


@numba.njit(cache=True, error_model="numpy")
def cut_rays(
    origins,
    directions,
    source,
    MR,
    MT,
    img_box,
    sil_box,
    px_unit,
    pinhole,
    K,
    dist,
    flat,
    offset,
    width,
    height,
    line_step,
    outside_keeps,
    lam_max,
):
    """λ segments of every ray inside the silhouettes of all cameras but its source.

    origins, directions: (R, 3); source: (R,) int64. Per camera c: MR (C, 3, 3), MT (C, 3) world ->
    sampling plane (pixels, or normalised undistorted with distortion); img_box, sil_box: (C, 4) x0, y0,
    x1, y1 of the image and of the silhouette's bounding box one pixel wider (the image box with
    distortion); px_unit: (C,) pixels per plane unit; pinhole: (C,) bool; K, dist: intrinsics;
    flat, offset, width, height: the masks (``PixelStack``). line_step: px between samples with
    distortion. outside_keeps: a camera does not cut what it does not see. Returns (ray (M,) int64,
    start (M,), end (M,)) sorted by ray then start.
    """
    n_rays, C = origins.shape[0], MR.shape[0]
    o_r = np.empty(4 * n_rays + 16, np.int64)
    o_s = np.empty(4 * n_rays + 16)
    o_e = np.empty(4 * n_rays + 16)
    n_out = 0
    A = np.empty((C, 3))
    B = np.empty((C, 3))
    lo_img, hi_img = np.empty(C), np.empty(C)
    lo_sil, hi_sil = np.empty(C), np.empty(C)
    order = np.empty(C, np.int64)
    cap = 64
    ts, te = np.empty(cap), np.empty(cap)
    lo_end, hi_end = np.empty(cap, np.bool_), np.empty(cap, np.bool_)
    rs, re = np.empty(cap), np.empty(cap)  # one camera's intervals in λ
    cs, ce = np.empty(cap), np.empty(cap)  # the intersection so far
    ns_, ne_ = np.empty(cap), np.empty(cap)
    for r in range(n_rays):
        j = source[r]
        for c in range(C):
            for i in range(3):
                A[c, i] = (
                    MR[c, i, 0] * origins[r, 0] + MR[c, i, 1] * origins[r, 1] + MR[c, i, 2] * origins[r, 2] + MT[c, i]
                )
                B[c, i] = (
                    MR[c, i, 0] * directions[r, 0] + MR[c, i, 1] * directions[r, 1] + MR[c, i, 2] * directions[r, 2]
                )
            lo_img[c], hi_img[c] = _lambda_range(
                A[c, 0], A[c, 1], A[c, 2], B[c, 0], B[c, 1], B[c, 2], img_box[c], lam_max
            )
            lo_sil[c], hi_sil[c] = _lambda_range(
                A[c, 0], A[c, 1], A[c, 2], B[c, 0], B[c, 1], B[c, 2], sil_box[c], lam_max
            )
        env_lo, env_hi = 0.0, lam_max
        if not outside_keeps:
            for c in range(C):
                if c != j:
                    env_lo = max(env_lo, lo_sil[c])
                    env_hi = min(env_hi, hi_sil[c])
        if not env_lo < env_hi:
            continue
        # The other cameras, tightest silhouette box first (insertion sort, stable).
        m = 0
        for c in range(C):
            if c == j:
                continue
            key = hi_sil[c] - lo_sil[c]
            k = m
            while k > 0 and hi_sil[order[k - 1]] - lo_sil[order[k - 1]] > key:
                order[k] = order[k - 1]
                k -= 1
            order[k] = c
            m += 1
        n_cur = 1
        cs[0], ce[0] = env_lo, env_hi
        for oi in range(m):
            c = order[oi]
            a0, a1, a2, b0, b1, b2 = A[c, 0], A[c, 1], A[c, 2], B[c, 0], B[c, 1], B[c, 2]
            lo = max(env_lo, lo_sil[c])
            hi = min(env_hi, hi_sil[c])
            n_run = 0
            if outside_keeps:
                # What camera c cannot see does not cut: before its view (or all of a ray it misses).
                pre_e = min(lo_img[c], env_hi) if lo_img[c] < hi_img[c] else env_hi
                if pre_e > env_lo:
                    rs[0], re[0] = env_lo, pre_e
                    n_run = 1
            if lo < hi:
                z0, z1 = a2 + lo * b2, a2 + hi * b2
                x0, y0 = (a0 + lo * b0) / z0, (a1 + lo * b1) / z0
                x1, y1 = (a0 + hi * b0) / z1, (a1 + hi * b1) / z1
                vx, vy = x1 - x0, y1 - y0
                if pinhole[c]:
                    need = (
                        abs(np.floor(x1 + 0.5) - np.floor(x0 + 0.5)) + abs(np.floor(y1 + 0.5) - np.floor(y0 + 0.5))
                    ) // 2 + 4
                    cnt = 0
                else:
                    length_px = np.sqrt(vx * vx + vy * vy) * px_unit[c]
                    cnt = max(2, np.int64(np.ceil(length_px / line_step)) + 1)
                    need = cnt // 2 + 4
                need = np.int64(need) + n_run + 2
                if need > ts.shape[0]:
                    ts, te = _grow(ts, need), _grow(te, need)
                    lo_end, hi_end = _grow(lo_end, need), _grow(hi_end, need)
                    rs, re = _grow(rs, need), _grow(re, need)
                if pinhole[c]:
                    n_t = _pixel_runs(flat, offset, width, height, c, x0, y0, x1, y1, ts, te, lo_end, hi_end)
                else:
                    n_t = _sampled_runs(
                        flat, offset, width, height, K, dist, c, x0, y0, vx, vy, cnt, ts, te, lo_end, hi_end
                    )
                for q in range(n_t):
                    s = (
                        lo
                        if lo_end[q]
                        else max(_to_lambda(a0, a1, a2, b0, b1, b2, x0 + ts[q] * vx, y0 + ts[q] * vy), lo)
                    )
                    e = (
                        hi
                        if hi_end[q]
                        else min(_to_lambda(a0, a1, a2, b0, b1, b2, x0 + te[q] * vx, y0 + te[q] * vy), hi)
                    )
                    if e > s:
                        rs[n_run], re[n_run] = s, e
                        n_run += 1
            if outside_keeps:
                post_s = max(hi_img[c], env_lo) if lo_img[c] < hi_img[c] else env_hi
                if env_hi > post_s:
                    if n_run + 1 > rs.shape[0]:
                        rs, re = _grow(rs, n_run + 1), _grow(re, n_run + 1)
                    rs[n_run], re[n_run] = post_s, env_hi
                    n_run += 1
                # Join intervals that touch (a run reaching the image border and the unseen stretch beyond).
                w = 0
                for q in range(n_run):
                    if w > 0 and rs[q] <= re[w - 1]:
                        re[w - 1] = max(re[w - 1], re[q])
                    else:
                        rs[w], re[w] = rs[q], re[q]
                        w += 1
                n_run = w
            # Intersect the two sorted, disjoint interval lists.
            if n_cur + n_run > ns_.shape[0]:
                ns_, ne_ = _grow(ns_, n_cur + n_run), _grow(ne_, n_cur + n_run)
            p = q = w = 0
            while p < n_cur and q < n_run:
                s, e = max(cs[p], rs[q]), min(ce[p], re[q])
                if e > s:
                    ns_[w], ne_[w] = s, e
                    w += 1
                if ce[p] < re[q]:
                    p += 1
                else:
                    q += 1
            cs, ns_ = ns_, cs
            ce, ne_ = ne_, ce
            n_cur = w
            if n_cur == 0:
                break
            env_lo, env_hi = cs[0], ce[n_cur - 1]
        if n_out + n_cur > o_r.shape[0]:
            o_r, o_s, o_e = _grow(o_r, n_out + n_cur), _grow(o_s, n_out + n_cur), _grow(o_e, n_out + n_cur)
        for q in range(n_cur):
            o_r[n_out], o_s[n_out], o_e[n_out] = r, cs[q], ce[q]
            n_out += 1
    return o_r[:n_out], o_s[:n_out], o_e[:n_out]

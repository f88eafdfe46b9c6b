"""Compiled inner loops (numba, cached): projection, silhouette and visibility tests, colour statistics.

Why numba: with the work cut to what is needed, the profile of the numpy extractor was still the
per-element passes over test points and colour samples (a dozen array passes per point and camera);
these loops do the same arithmetic once per element. Each function is the only implementation of its
job, and follows the numpy formulas it replaced (same operations in the same order, float32 bilinear
weights, ``rint`` rounding half to even), so that the results are the same as before, bit for bit on
the test scenes (``tests/test_csp_reference.py``).

Branches: a data-dependent branch or early return in these small inlined helpers (the lens model, an
image-bounds test before a read) made the loops 8-10x slower; they are written branch-free (the lens
model is applied with zero coefficients for a pinhole camera, which is exact; reads are clamped, then
masked). ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy, with no check.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy", inline="always")
def _mask_at(flat, offset, width, height, c, ix, iy):
    # Branch-free (clamped read, then masked): the branching form ran 8x slower on the traversal.
    w = width[c]
    inside = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < height[c])
    return inside & flat[min(max(offset[c] + iy * w + ix, 0), flat.shape[0] - 1)]


@numba.njit(cache=True, error_model="numpy", inline="always")
def _project(R, T, K, dist, c, x, y, z):
    """World point -> pixel (u, v) of camera c as ``Camera.project`` (NaN behind the camera).

    Branch-free (a branch here made the loops ~10x slower): the distortion is always applied, which is
    exact for a pinhole camera (zero coefficients give radial = 1 and zero tangential terms).
    """
    xc = x * R[c, 0, 0] + y * R[c, 0, 1] + z * R[c, 0, 2] + T[c, 0]
    yc = x * R[c, 1, 0] + y * R[c, 1, 1] + z * R[c, 1, 2] + T[c, 1]
    zc = x * R[c, 2, 0] + y * R[c, 2, 1] + z * R[c, 2, 2] + T[c, 2]
    xn = xc / zc
    yn = yc / zc
    k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
    r2 = xn * xn + yn * yn
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    front = zc > 1e-9
    u = xd * K[c, 0, 0] + yd * K[c, 0, 1] + K[c, 0, 2]
    v = xd * K[c, 1, 0] + yd * K[c, 1, 1] + K[c, 1, 2]
    return (u if front else np.nan), (v if front else np.nan)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _in_image(width, height, c, u, v):
    """``Camera.in_image`` (NaN is outside)."""
    return (u >= 0) & (v >= 0) & (u <= width[c] - 1) & (v <= height[c] - 1)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _inside(R, T, K, dist, mflat, moff, width, height, outside_keeps, c, x, y, z):
    """Nearest pixel of camera c inside its silhouette (``hull.carving.sample_masks``); a camera that does
    not see the point gives ``outside_keeps``."""
    u, v = _project(R, T, K, dist, c, x, y, z)
    u = np.rint(u)
    v = np.rint(v)
    seen = _in_image(width, height, c, u, v)
    # NaN and far-away pixels clamp to a valid index; ``seen`` then picks outside_keeps.
    ix = np.int64(min(max(u, 0.0), width[c] - 1.0)) if seen else np.int64(0)
    iy = np.int64(min(max(v, 0.0), height[c] - 1.0)) if seen else np.int64(0)
    return mflat[moff[c] + iy * width[c] + ix] if seen else outside_keeps


@numba.njit(cache=True, error_model="numpy", inline="always")
def _carving_camera(R, T, K, dist, mflat, moff, width, height, outside_keeps, first, x, y, z):
    """A camera whose silhouette carves the point, -1 if none does (the point is inside the visual hull:
    ``hull.carving.inside_silhouettes``). Camera ``first`` is tried first: consecutive test points along
    one segment are mostly carved by the same camera, and the answer does not depend on the order."""
    C = R.shape[0]
    for k in range(C):
        c = (first + k) % C
        if not _inside(R, T, K, dist, mflat, moff, width, height, outside_keeps, c, x, y, z):
            return c
    return -1


@numba.njit(cache=True, error_model="numpy", inline="always")
def _slab_exit(box, a, p, u):
    """Distance along direction component u from coordinate p to the box side it leaves through (inf if u = 0)."""
    if u > 0:
        return (box[1, a] - p) / u
    if u < 0:
        return (box[0, a] - p) / u
    return np.inf


@numba.njit(cache=True, error_model="numpy")
def visibility(points, s0, box, frac, margin, centre, R, T, K, dist, mflat, moff, dflat, width, height, outside_keeps):
    """(N, C) bool: camera c sees X (``surface_points.visibility`` without the source rule).

    points: (N, 3); s0: (N,) first test distance; box: (2, 3) holding the hull; frac: (n_tests,) exponents
    of the geometric spacing; margin: px inside the silhouette (``dflat`` the distance transforms, stacked
    like the masks ``mflat``); centre: (C, 3) camera centres; the rest as ``_inside``.
    """
    n, C = points.shape[0], R.shape[0]
    vis = np.zeros((n, C), np.bool_)
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        for c in range(C):
            u, v = _project(R, T, K, dist, c, x, y, z)
            if not _in_image(width, height, c, u, v):
                continue
            if margin > 0 and dflat[moff[c] + np.int64(np.rint(v)) * width[c] + np.int64(np.rint(u))] < margin:
                continue
            dx, dy, dz = centre[c, 0] - x, centre[c, 1] - y, centre[c, 2] - z
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            dd = max(d, 1e-12)
            dx, dy, dz = dx / dd, dy / dd, dz / dd
            # Distance at which the segment leaves the box (slab exit), and never beyond the camera.
            s_exit = min(d, _slab_exit(box, 0, x, dx), _slab_exit(box, 1, y, dy), _slab_exit(box, 2, z, dz))
            s_exit = max(s_exit, s0[i])
            seen = True
            carver = 0
            for f in frac:
                s = s0[i] * (s_exit / s0[i]) ** f
                carver = _carving_camera(
                    R, T, K, dist, mflat, moff, width, height, outside_keeps, carver, x + s * dx, y + s * dy, z + s * dz
                )
                if carver < 0:
                    seen = False
                    break
            vis[i, c] = seen
    return vis


@numba.njit(cache=True, error_model="numpy", inline="always")
def _bilinear(iflat, ioff, width, height, c, u, v):
    """``surface_points.sample_bilinear`` of RGB image c at (u, v): float32 weights, edge-clamped."""
    w, h = width[c], height[c]
    # Clamp to the image; written so that NaN (a point behind the camera) lands on 0 with no branch.
    x = u if u > 0.0 else 0.0
    x = x if x < w - 1.0 else w - 1.0
    y = v if v > 0.0 else 0.0
    y = y if y < h - 1.0 else h - 1.0
    x0 = min(np.int64(np.floor(x)), w - 2) if w > 1 else np.int64(0)
    y0 = min(np.int64(np.floor(y)), h - 2) if h > 1 else np.int64(0)
    fx = np.float32(x - x0)
    fy = np.float32(y - y0)
    one = np.float32(1.0)
    gx, gy = one - fx, one - fy
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    p00 = ioff[c] + (y0 * w + x0) * 3
    p01 = ioff[c] + (y0 * w + x1) * 3
    p10 = ioff[c] + (y1 * w + x0) * 3
    p11 = ioff[c] + (y1 * w + x1) * 3
    return (
        _lerp2(iflat, p00, p01, p10, p11, gx, fx, gy, fy),
        _lerp2(iflat, p00 + 1, p01 + 1, p10 + 1, p11 + 1, gx, fx, gy, fy),
        _lerp2(iflat, p00 + 2, p01 + 2, p10 + 2, p11 + 2, gx, fx, gy, fy),
    )


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lerp2(iflat, p00, p01, p10, p11, gx, fx, gy, fy):
    """One channel of the bilinear read, in float32 in the order of ``sample_bilinear``."""
    top = np.float32(iflat[p00]) * gx + np.float32(iflat[p01]) * fx
    bot = np.float32(iflat[p10]) * gx + np.float32(iflat[p11]) * fx
    return top * gy + bot * fy


@numba.njit(cache=True, error_model="numpy", inline="always")
def _point_colour(R, T, K, dist, iflat, ioff, width, height, visible, i, src, sx, sy, x, y, z):
    """Mean RGB and variance (float64) of world point (x, y, z) over the cameras ``visible[i]``; the
    source camera ``src`` is read at integer pixel (sx, sy), the others bilinearly (behind: pixel 0, 0)."""
    t0 = t1 = t2 = 0.0
    t_sq = 0.0
    count = 0
    for c in range(R.shape[0]):
        if not visible[i, c]:
            continue
        count += 1
        if src == c:
            base = ioff[c] + (sy * width[c] + sx) * 3
            c0, c1, c2 = np.float64(iflat[base]), np.float64(iflat[base + 1]), np.float64(iflat[base + 2])
        else:
            u, v = _project(R, T, K, dist, c, x, y, z)
            b0, b1, b2 = _bilinear(iflat, ioff, width, height, c, u, v)
            c0, c1, c2 = np.float64(b0), np.float64(b1), np.float64(b2)
        t0 += c0
        t1 += c1
        t2 += c2
        t_sq += c0 * c0 + c1 * c1 + c2 * c2
    k = max(count, 1)
    m0, m1, m2 = t0 / k, t1 / k, t2 / k
    vv = t_sq / k - (m0 * m0 + m1 * m1 + m2 * m2)
    return m0, m1, m2, (max(vv, 0.0) if count >= 2 else np.inf)


@numba.njit(cache=True, error_model="numpy")
def colour_stats(points, visible, source, source_px, R, T, K, dist, iflat, ioff, width, height):
    """Mean colour (N, 3) float32 and variance (N,) float32 over the visible cameras (``surface_points.colour_stats``).

    points: (N, 3); visible: (N, C) bool; source: (N,) camera read at the integer pixel ``source_px``
    (N, 2) (-1: none); iflat, ioff: the (H, W, 3) uint8 images stacked.
    """
    n = points.shape[0]
    mean = np.empty((n, 3), np.float32)
    var = np.empty(n, np.float32)
    for i in range(n):
        m0, m1, m2, vv = _point_colour(
            R,
            T,
            K,
            dist,
            iflat,
            ioff,
            width,
            height,
            visible,
            i,
            source[i],
            source_px[i, 0],
            source_px[i, 1],
            points[i, 0],
            points[i, 1],
            points[i, 2],
        )
        mean[i, 0], mean[i, 1], mean[i, 2] = m0, m1, m2
        var[i] = vv
    return mean, var


@numba.njit(cache=True, error_model="numpy")
def least_variance(
    arcs,
    edge_off,
    edge_len,
    cum,
    first_seg,
    last_seg,
    seg_start,
    seg_cum0,
    seg_len,
    seg_vis,
    origin,
    direction,
    source,
    source_px,
    R,
    T,
    K,
    dist,
    iflat,
    ioff,
    width,
    height,
):
    """(E,) int64 column of ``arcs`` (E, S) (arc positions along each edge) with the least colour variance.

    Edge e's arc position s is its point at ``λ = seg_start + clip(g - seg_cum0, 0, seg_len)`` of the
    segment holding ``g = edge_off + clip(s, 0, edge_len)`` in the global cumulative lengths ``cum``
    (searched within the edge's segments ``first_seg .. last_seg``), visible from ``seg_vis`` (S_all, C)
    of that segment; colours as ``colour_stats`` (float32 variance), the first minimum on ties.
    """
    n_e, n_s = arcs.shape
    pick = np.zeros(n_e, np.int64)
    for e in range(n_e):
        best = np.float32(np.inf)
        lo0, hi0 = first_seg[e], last_seg[e] + 1
        for k in range(n_s):
            g = edge_off[e] + min(max(arcs[e, k], 0.0), edge_len[e])
            lo, hi = lo0, hi0  # searchsorted(cum, g, side="right") within the edge, then clipped
            while lo < hi:
                mid = (lo + hi) // 2
                if cum[mid] <= g:
                    lo = mid + 1
                else:
                    hi = mid
            seg = min(lo, hi0 - 1)
            lam = seg_start[seg] + min(max(g - seg_cum0[seg], 0.0), seg_len[seg])
            x = origin[e, 0] + lam * direction[e, 0]
            y = origin[e, 1] + lam * direction[e, 1]
            z = origin[e, 2] + lam * direction[e, 2]
            var = np.float32(
                _point_colour(
                    R,
                    T,
                    K,
                    dist,
                    iflat,
                    ioff,
                    width,
                    height,
                    seg_vis,
                    seg,
                    source[e],
                    source_px[e, 0],
                    source_px[e, 1],
                    x,
                    y,
                    z,
                )[3]
            )
            if var < best or k == 0:
                best = var
                pick[e] = k
    return pick

"""Compiled inner loops of the tracker (numba, cached): the error model's rows with their pose
Jacobian (``pose_rows``) or the robust cost's normal equations (``pose_normal``, what the LM
takes), forward kinematics with the DOF screws (``motions_and_screws``), and the capsule
occlusion test.

Why numba: the profile of the numpy tracker (docs/tracking.md, "Speed") spent 60% of a frame in the
residual evaluations (``FrameError.residuals``, then ``KinematicTree.chain_gradients``: ~40 passes
over (pair)-sized arrays, each allocating) and 20% in ``hidden_by_parts`` (a (pairs x parts x 3)
temporary per solve). These loops do the same arithmetic once per element.

``pose_rows`` is the error model of ``aligner.error_model.FrameError`` (silhouette distance and
faded colour, Eq. 1-2, with its off-image extension and held colour weights) chained on the
kinematic screws as ``KinematicTree.chain_gradients`` does; ``tests/test_tracker.py`` checks it
against those two, row for row. Both stay the reference: ``FrameError`` is the aligner's own path.
``pose_normal`` shares the per-pair rows (one loop, ``_error_terms``) and is checked against
``pose_rows`` through ``lm.robustify``; ``motions_and_screws`` against ``KinematicTree.forward`` and
``chain_operands``. Round 4's profile and figures: docs/tracker_speed.md.
The lens model is always applied (zero coefficients for a pinhole camera are exact), as in
``csp.kernels``: branch-free projection.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, error_model="numpy", inline="always")
def _cell(u, v, H, W):
    """The bilinear cell of (u, v) in an (H, W) grid (``aligner.sampling.bilinear``: clamped):
    its corner (x0, y0), the fractions (fx, fy) and whether each axis is inside (a clamped axis
    has derivative 0)."""
    x = min(max(u, 0.0), W - 1.0)
    y = min(max(v, 0.0), H - 1.0)
    x0 = min(np.int64(x), W - 2)
    y0 = min(np.int64(y), H - 2)
    return x0, y0, x - x0, y - y0, (u >= 0) & (u <= W - 1), (v >= 0) & (v <= H - 1)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _interpolate(v00, v01, v10, v11, fx, fy, in_u, in_v):
    """The bilinear interpolant of a cell's corner values and its d/du, d/dv."""
    d_top, d_bottom = v01 - v00, v11 - v10
    top = v00 + fx * d_top
    bottom = v10 + fx * d_bottom
    gx = d_top + fy * (d_bottom - d_top) if in_u else 0.0
    gy = bottom - top if in_v else 0.0
    return top + fy * (bottom - top), gx, gy


@numba.njit(cache=True, error_model="numpy", inline="always")
def _bilinear(table, c, u, v, H, W):
    """Bilinear sample of a (C, H, W) table at (u, v) with its d/du, d/dv."""
    x0, y0, fx, fy, in_u, in_v = _cell(u, v, H, W)
    return _interpolate(
        table[c, y0, x0], table[c, y0, x0 + 1], table[c, y0 + 1, x0], table[c, y0 + 1, x0 + 1], fx, fy, in_u, in_v
    )


@numba.njit(cache=True, error_model="numpy", inline="always")
def _project(R, T, K2, pp, dist, c, X):
    """Pixel (u, v) of world point X (3,) in camera c and whether it is in front (z > 0; (0, 0)
    behind the camera, ``FrameError``'s convention), with what ``_project_derivative`` takes:
    the normalised (x, y), 1 / z, r² and the radial factor."""
    xc = R[c, 0, 0] * X[0] + R[c, 0, 1] * X[1] + R[c, 0, 2] * X[2] + T[c, 0]
    yc = R[c, 1, 0] * X[0] + R[c, 1, 1] * X[1] + R[c, 1, 2] * X[2] + T[c, 1]
    zc = R[c, 2, 0] * X[0] + R[c, 2, 1] * X[1] + R[c, 2, 2] * X[2] + T[c, 2]
    front = zc > 1e-9
    inv = 1.0 / zc if front else 1.0
    x, y = xc * inv, yc * inv
    k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    a00, a01, a10, a11 = K2[c, 0, 0], K2[c, 0, 1], K2[c, 1, 0], K2[c, 1, 1]
    u = a00 * xd + a01 * yd + pp[c, 0] if front else 0.0
    v = a10 * xd + a11 * yd + pp[c, 1] if front else 0.0
    return u, v, front, x, y, inv, r2, rad


@numba.njit(cache=True, error_model="numpy", inline="always")
def _project_derivative(R, K2, dist, c, x, y, inv, r2, rad, front, duv):
    """d u / d X, d v / d X (2, 3) into duv, from ``_project``'s by-products (0 behind the camera).
    Apart from the projection: a pair without rows (inside the silhouette, no colour) needs none."""
    k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
    a00, a01, a10, a11 = K2[c, 0, 0], K2[c, 0, 1], K2[c, 1, 0], K2[c, 1, 1]
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    j00 = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    j01 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    j11 = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    s = inv if front else 0.0
    for i in range(3):
        dx = (R[c, 0, i] - x * R[c, 2, i]) * s
        dy = (R[c, 1, i] - y * R[c, 2, i]) * s
        ex, ey = j00 * dx + j01 * dy, j01 * dx + j11 * dy
        duv[0, i] = a00 * ex + a01 * ey
        duv[1, i] = a10 * ex + a11 * ey


@numba.njit(cache=True, error_model="numpy", inline="always")
def _chain(X, rg, q, part, rot, lin, moves, J, row):
    """J[row] = g . dX/dθ for g = rg[q] (3,): ``(X x g) . rot_k + g . lin_k`` where the DOF moves
    the part."""
    g0, g1, g2 = rg[q, 0], rg[q, 1], rg[q, 2]
    ux = X[1] * g2 - X[2] * g1
    uy = X[2] * g0 - X[0] * g2
    uz = X[0] * g1 - X[1] * g0
    for k in range(J.shape[1]):
        J[row, k] = moves[part, k] * (
            ux * rot[0, k] + uy * rot[1, k] + uz * rot[2, k] + g0 * lin[0, k] + g1 * lin[1, k] + g2 * lin[2, k]
        )


@numba.njit(cache=True, error_model="numpy", inline="always")
def _place(M, p, X):
    """X (3,) = the motion M (4, 4) applied to the point p (3,)."""
    for a in range(3):
        X[a] = M[a, 0] * p[0] + M[a, 1] * p[1] + M[a, 2] * p[2] + M[a, 3]


@numba.njit(cache=True, error_model="numpy", inline="always")
def robust_terms(r, loss, f):
    """What a robustified residual (``lm.robustify``: r' = sign(r) f sqrt(ρ(z)), z = (r / f)², with
    slope d r' / d r) adds to the normal equations: (r'², r' slope, slope²) = (f² ρ, r ρ',
    ρ'² z / ρ), without the roots and signs of r' and the slope themselves. loss: the index of its
    name in ``lm.LOSSES`` (0 linear, 1 huber, 2 soft_l1, 3 cauchy, 4 arctan); f: its scale."""
    if loss == 0:
        return r * r, r, 1.0
    z = (r / f) ** 2
    if loss == 1:
        rho, drho = (z, 1.0) if z <= 1 else (2 * np.sqrt(z) - 1, 1 / np.sqrt(z))
    elif loss == 2:
        rho, drho = 2 * (np.sqrt(1 + z) - 1), 1 / np.sqrt(1 + z)
    elif loss == 3:
        rho, drho = np.log1p(z), 1 / (1 + z)
    else:
        rho, drho = np.arctan(z), 1 / (1 + z * z)
    return f * f * rho, r * drho, 1.0 if z < 1e-12 else drho * drho * z / rho


@numba.njit(cache=True, error_model="numpy", inline="always")
def _gather(rv, rg, q, loss, f, G, h):
    """Adds row q of a pair's rows (value rv[q], d/dX rg[q] (3,)) robustified to a point's
    G += g gᵀ (the upper triangle of the 3 x 3, row by row, (6,)) and h (3,) += g r'
    (``robust_terms``); returns r'²."""
    square, w1, w2 = robust_terms(rv[q], loss, f)
    g0, g1, g2 = rg[q, 0], rg[q, 1], rg[q, 2]
    h[0] += g0 * w1
    h[1] += g1 * w1
    h[2] += g2 * w1
    a0, a1, a2 = g0 * w2, g1 * w2, g2 * w2
    G[0] += a0 * g0
    G[1] += a0 * g1
    G[2] += a0 * g2
    G[3] += a1 * g1
    G[4] += a1 * g2
    G[5] += a2 * g2
    return square


@numba.njit(cache=True, error_model="numpy", inline="always")
def _add_point(X, p, G6, h, rot, lin, moves, M, GM, A, g):
    """A += Mᵀ G M (upper triangle), g += Mᵀ h for a point X (3,) of part p, G (3, 3) from its
    upper triangle G6 (6,), M (3, k) = d X / d θ (``rot_k x X + lin_k`` on the DOF that move p, the
    screws of ``_chain``). M, GM (3, k): scratch."""
    k = rot.shape[1]
    for j in range(k):
        m = moves[p, j]
        M[0, j] = m * (rot[1, j] * X[2] - rot[2, j] * X[1] + lin[0, j])
        M[1, j] = m * (rot[2, j] * X[0] - rot[0, j] * X[2] + lin[1, j])
        M[2, j] = m * (rot[0, j] * X[1] - rot[1, j] * X[0] + lin[2, j])
    for j in range(k):
        GM[0, j] = G6[0] * M[0, j] + G6[1] * M[1, j] + G6[2] * M[2, j]
        GM[1, j] = G6[1] * M[0, j] + G6[3] * M[1, j] + G6[4] * M[2, j]
        GM[2, j] = G6[2] * M[0, j] + G6[4] * M[1, j] + G6[5] * M[2, j]
    for j in range(k):
        g[j] += M[0, j] * h[0] + M[1, j] * h[1] + M[2, j] * h[2]
        for q in range(j, k):
            A[j, q] += M[0, j] * GM[0, q] + M[1, j] * GM[1, q] + M[2, j] * GM[2, q]


@numba.njit(cache=True, error_model="numpy")
def _error_terms(
    local, part, motions, R, T, K2, pp, dist, distance, images, sel_index, sel_weight, sel_color,
    sa, tau, compact, derivative, normal, loss, f_scale, rot, lin, moves, r, J, A, g,
):  # fmt: skip
    """The loop over (point, camera) pairs behind ``pose_rows`` and ``pose_normal`` (arguments as
    theirs). Per pair: rv[0] and its d/dX rg[0] (3,) the silhouette row, rv[1:4], rg[1:4] the
    R, G, B rows of its colour pair s (none when s < 0), rg only with ``derivative``. Then either
    (``normal``) the rows robustified are summed into A (k, k, upper triangle) and g (k,), and the
    robust cost is returned; or they are written to r (N*C + 3V,) (the live silhouette rows from 0,
    colour pair s's at N*C + 3s) and, with ``derivative``, J (same rows, k), and the count of live
    silhouette rows is returned.

    One loop written once, not a per-pair function that both inline: the same body as an inlined
    call with its 13 array arguments took 2.2x the time per pair (measured; likely the arguments'
    reference counting, which numba then leaves in the loop).
    A pair with no rows (inside the silhouette, no colour) costs its projection and one sample.
    """
    N, C = local.shape[0], R.shape[0]
    H, W = distance.shape[1], distance.shape[2]
    cap = N * C
    duv, rv, rg = np.zeros((2, 3)), np.empty(4), np.empty((4, 3))
    X, h, G6 = np.empty(3), np.empty(3), np.empty(6)
    M, GM = np.empty((3, rot.shape[1])), np.empty((3, rot.shape[1]))
    cost, L = 0.0, 0
    for i in range(N):
        _place(motions[part[i]], local[i], X)
        G6[:] = 0.0
        h[:] = 0.0
        for c in range(C):
            s = sel_index[i * C + c]
            u, v, front, x, y, inv, r2, rad = _project(R, T, K2, pp, dist, c, X)
            x0, y0, fx, fy, in_u, in_v = _cell(u, v, H, W)
            D, gu, gv = _interpolate(
                distance[c, y0, x0], distance[c, y0, x0 + 1], distance[c, y0 + 1, x0], distance[c, y0 + 1, x0 + 1],
                fx, fy, in_u, in_v,
            )  # fmt: skip
            # Beyond the image D grows with the distance to it, its gradient pointing back in.
            ou = u - min(max(u, 0.0), W - 1.0)
            ov = v - min(max(v, 0.0), H - 1.0)
            on = np.sqrt(ou * ou + ov * ov)
            D += on
            if not front:
                D, gu, gv = W + H, 0.0, 0.0
            elif on > 0:
                gu += ou / on
                gv += ov / on
            live = D > 0 or not compact
            if not live and s < 0:
                continue
            if derivative:
                _project_derivative(R, K2, dist, c, x, y, inv, r2, rad, front, duv)
            rv[0] = sa * D
            if derivative:
                for a in range(3):
                    rg[0, a] = sa * (gu * duv[0, a] + gv * duv[1, a])
            if s >= 0:
                w = sel_weight[s] * np.exp(-((D / tau) ** 2))
                fade = -2 * D / tau**2 * w if D > 0 else 0.0  # d w / d D: 0 inside, where D is flat
                for ch in range(3):
                    col, cu, cv = _interpolate(
                        images[c, y0, x0, ch], images[c, y0, x0 + 1, ch], images[c, y0 + 1, x0, ch],
                        images[c, y0 + 1, x0 + 1, ch], fx, fy, in_u, in_v,
                    )  # fmt: skip
                    diff = col - sel_color[s, ch]
                    rv[1 + ch] = w * diff
                    if derivative:
                        eu = w * cu + diff * fade * gu
                        ev = w * cv + diff * fade * gv
                        for a in range(3):
                            rg[1 + ch, a] = eu * duv[0, a] + ev * duv[1, a]
            if normal:
                if live:
                    cost += _gather(rv, rg, 0, loss, f_scale, G6, h)
                if s >= 0:
                    for q in range(1, 4):
                        cost += _gather(rv, rg, q, loss, f_scale, G6, h)
                continue
            if live:
                r[L] = rv[0]
                if derivative:
                    _chain(X, rg, 0, part[i], rot, lin, moves, J, L)
                L += 1
            if s >= 0:
                for q in range(3):
                    r[cap + 3 * s + q] = rv[1 + q]
                    if derivative:
                        _chain(X, rg, 1 + q, part[i], rot, lin, moves, J, cap + 3 * s + q)
        if normal:
            _add_point(X, part[i], G6, h, rot, lin, moves, M, GM, A, g)
    return cost if normal else float(L)


@numba.njit(cache=True, error_model="numpy")
def pose_rows(
    local, part, motions, R, T, K2, pp, dist, distance, images, sel_index, sel_weight, sel_color,
    sa, tau, compact, jacobian, rot, lin, moves,
):  # fmt: skip
    """The error model's rows of N points ``local`` (N, 3) in the frames of their parts ``part``
    (N,), placed by the part motions (P, 4, 4), and their Jacobian with respect to k pose DOF.

    Cameras: R (C, 3, 3), T (C, 3), K2 (C, 2, 2), pp (C, 2), dist (C, 5) (``CameraArrays``).
    distance (C, H, W), images (C, H, W, 3) float32: ``FrameImages``. sel_index (N*C,) intp: the
    colour pair's index s in sel_weight (V,) / sel_color (V, 3), -1 for a pair without colour term.
    sa: sqrt(alpha); tau: the fade width (px); compact: leave out silhouette rows with D = 0.
    rot, lin (3, k) and moves (P, k): the DOF's screws (``KinematicTree.chain_gradients``).

    Returns r (m,) and J (m, k) (0 columns unless ``jacobian``): the silhouette rows of the live
    pairs in (point, camera) order, then R, G, B rows of each colour pair in sel order, as
    ``FrameError.residuals``.
    """
    V, k = sel_weight.shape[0], rot.shape[1] if jacobian else 0
    cap = local.shape[0] * R.shape[0]
    r, J = np.empty(cap + 3 * V), np.empty((cap + 3 * V, k))
    no = np.empty(0)
    n_live = _error_terms(
        local, part, motions, R, T, K2, pp, dist, distance, images, sel_index, sel_weight, sel_color,
        sa, tau, compact, jacobian, False, 0, 1.0, rot, lin, moves, r, J, no.reshape(0, 0), no,
    )  # fmt: skip
    L = int(n_live)
    # The colour rows were written after the room for every silhouette row: close the gap.
    for row in range(3 * V):
        r[L + row] = r[cap + row]
        for a in range(k):
            J[L + row, a] = J[cap + row, a]
    return r[: L + 3 * V], J[: L + 3 * V]


@numba.njit(cache=True, error_model="numpy")
def pose_normal(
    local, part, motions, R, T, K2, pp, dist, distance, images, sel_index, sel_weight, sel_color,
    sa, tau, compact, loss, f_scale, rot, lin, moves,
):  # fmt: skip
    """The robust cost of ``pose_rows``' rows and its normal equations, without J:
    returns cost = sum r'^2, A = J'ᵀJ' (k, k) and g = J'ᵀr' (k,), r' the robust rows
    (``robust_terms``).

    Why: the LM needs only these, and J (m, k) is a pass over m x k values to write, rescale and
    multiply. Per point, its rows' robust d/dX outer products are summed into G (3, 3) and h (3,)
    first; the point's d X / d θ (3, k) then enters once: A += Mᵀ G M, g += Mᵀ h (``_add_point``).
    Arguments as ``pose_rows``; loss, f_scale as ``robust_terms``.
    """
    k = rot.shape[1]
    A, g = np.zeros((k, k)), np.zeros(k)
    no = np.empty(0)
    cost = _error_terms(
        local, part, motions, R, T, K2, pp, dist, distance, images, sel_index, sel_weight, sel_color,
        sa, tau, compact, True, True, loss, f_scale, rot, lin, moves, no, no.reshape(0, 0), A, g,
    )  # fmt: skip
    for j in range(k):
        for q in range(j):
            A[j, q] = A[q, j]
    return cost, A, g


@numba.njit(cache=True, error_model="numpy")
def _capsule_spheres(ends, radii):
    """Each capsule's bounding sphere: centres (P, 3), squared radii (P,) (half its axis plus its
    radius), widened by 1e-6 so that rounding never lets the sphere test reject what the exact test
    of ``_hidden`` would keep."""
    mids = 0.5 * (ends[:, 0] + ends[:, 1])
    reach = np.empty(ends.shape[0])
    for p in range(ends.shape[0]):
        half = 0.5 * np.sqrt(((ends[p, 1] - ends[p, 0]) ** 2).sum())
        reach[p] = (half + radii[p]) ** 2 * (1 + 1e-6) + 1e-12
    return mids, reach


@numba.njit(cache=True, error_model="numpy", inline="always")
def _hidden(X, Cc, part, ends, radii, mids, reach):
    """The segment from X (3,) on part ``part`` to the camera centre Cc (3,) passes through another
    part's capsule (world ends (P, 2, 3), radii (P,)): a closed-form segment-to-segment distance per
    capsule, stopping at the first that hides it (``visibility.hidden_by_parts_reference``, the
    same formulas). A capsule whose bounding sphere (``_capsule_spheres``: mids, reach) the segment
    misses is skipped first: most are far from a point's line of sight, and the sphere test is a
    quarter of the exact one (whose gap is a distance between points of the two segments, so it
    can only exceed the sphere's)."""
    ux, uy, uz = Cc[0] - X[0], Cc[1] - X[1], Cc[2] - X[2]
    a = ux * ux + uy * uy + uz * uz
    for p in range(ends.shape[0]):
        if p == part:
            continue  # a part does not hide itself (the facing rule covers that)
        wx, wy, wz = mids[p, 0] - X[0], mids[p, 1] - X[1], mids[p, 2] - X[2]
        t = min(max((wx * ux + wy * uy + wz * uz) / a, 0.0), 1.0) if a > 1e-12 else 0.0
        qx, qy, qz = wx - t * ux, wy - t * uy, wz - t * uz
        if qx * qx + qy * qy + qz * qz > reach[p]:
            continue
        b = c = d = e = 0.0
        for x in range(3):
            u = Cc[x] - X[x]
            v = ends[p, 1, x] - ends[p, 0, x]
            w = X[x] - ends[p, 0, x]
            b += u * v
            c += v * v
            d += u * w
            e += v * w
        den = a * c - b * b
        s = min(max((b * e - c * d) / den, 0.0), 1.0) if den > 1e-12 else 0.0
        t = (b * s + e) / c if c > 1e-12 else 0.0
        t_c = min(max(t, 0.0), 1.0)
        if t != t_c:  # the nearest point on the axis is an end: re-project onto the ray
            s = min(max((b * t_c - d) / a, 0.0), 1.0) if a > 1e-12 else 0.0
        gap = 0.0
        for x in range(3):
            q0 = ends[p, 0, x]
            q = X[x] - q0 + s * (Cc[x] - X[x]) - t_c * (ends[p, 1, x] - q0)
            gap += q * q
        if gap < radii[p] ** 2:
            return True
    return False


@numba.njit(cache=True, error_model="numpy")
def hidden_by_parts(points, part, cameras, ends, radii):
    """(K,) bool: ``_hidden`` for K (point (K, 3) of part ``part`` (K,), camera centre (K, 3)) pairs."""
    out = np.zeros(points.shape[0], np.bool_)
    mids, reach = _capsule_spheres(ends, radii)
    for i in range(points.shape[0]):
        out[i] = _hidden(points[i], cameras[i], part[i], ends, radii, mids, reach)
    return out


@numba.njit(cache=True, error_model="numpy")
def colour_weights(local, normals, part, motions, centres, R, T, K2, pp, dist, inside, cos_max, tau, ends, radii):
    """(N, C) colour weights of N points ``local`` (N, 3) with outward normals (N, 3) in their parts'
    frames, placed by the part motions (P, 4, 4): ``visibility.facing_cameras`` (``cos_max`` the
    cosine of the largest viewing angle), then, if ``radii`` is not empty, ``_hidden`` by the world
    capsules ``ends``, times ``aligner.error_model.color_weights``' contour band on ``inside``
    (C, H, W) (0 behind a camera). Cameras as ``pose_rows``; centres (C, 3)."""
    N, C = local.shape[0], R.shape[0]
    H, W = inside.shape[1], inside.shape[2]
    out = np.zeros((N, C))
    X = np.empty(3)
    n = np.empty(3)
    mids, reach = _capsule_spheres(ends, radii)
    for i in range(N):
        M = motions[part[i]]
        _place(M, local[i], X)
        for a in range(3):
            n[a] = M[a, 0] * normals[i, 0] + M[a, 1] * normals[i, 1] + M[a, 2] * normals[i, 2]
        for c in range(C):
            dx, dy, dz = centres[c, 0] - X[0], centres[c, 1] - X[1], centres[c, 2] - X[2]
            cos = (dx * n[0] + dy * n[1] + dz * n[2]) / max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
            if not cos > cos_max:
                continue
            if radii.shape[0] and _hidden(X, centres[c], part[i], ends, radii, mids, reach):
                continue
            u, v, front = _project(R, T, K2, pp, dist, c, X)[:3]
            d_in = _bilinear(inside, c, u, v, H, W)[0]
            out[i, c] = 1.0 - np.exp(-((d_in / tau) ** 2)) if front else 0.0
    return out


@numba.njit(cache=True, error_model="numpy", inline="always")
def _rotation_and_jacobian(w, R, Jr):
    """R (3, 3) = exp([w]x) (Rodrigues) and Jr (3, 3) its right Jacobian (``rigid.right_jacobian``)
    of a rotation vector w (3,); the series' first terms near 0."""
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-6:
        s, c2, a, b = 1.0, 0.5, 0.5, 1.0 / 6.0
    else:
        s, c2 = np.sin(th) / th, (1 - np.cos(th)) / th**2
        a, b = c2, (th - np.sin(th)) / th**3
    x, y, z = w[0], w[1], w[2]
    W = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    W2 = ((-y * y - z * z, x * y, x * z), (x * y, -x * x - z * z, y * z), (x * z, y * z, -x * x - y * y))
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            R[i, j] = e + s * W[i][j] + c2 * W2[i][j]
            Jr[i, j] = e - a * W[i][j] + b * W2[i][j]


@numba.njit(cache=True, error_model="numpy", inline="always")
def _times(A, B, out):
    """out (3, n) = A (3, 3) @ B (3, n), any strides."""
    for i in range(3):
        for j in range(B.shape[1]):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@numba.njit(cache=True, error_model="numpy")
def motions_and_screws(pose, dofs, parents, children, offsets, rotvec_index, rotvec_scale, is_hinge, hinge_axes, first):
    """Forward kinematics and the screws of some DOF at one pose, in one pass:
    ``KinematicTree.forward`` and ``KinematicTree.chain_operands`` (the same formulas; tested equal).

    pose (n_dof,); dofs (k,) sorted; the tree (``TrackModel.tree_arrays``): parents, children (J,),
    offsets (J, 3), rotvec_index, rotvec_scale (1 + J, 3), is_hinge (J,), hinge_axes (J, 3), first
    (J,) each joint's first DOF. Returns T (P, 4, 4), rot, lin (3, k)."""
    J = parents.shape[0]
    T = np.zeros((J + 1, 4, 4))
    axes, centres = np.zeros((pose.shape[0], 3)), np.zeros((pose.shape[0], 3))
    w, R, Jr, AJ = np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for j in range(J + 1):  # 0: the root's rotation, then each joint's
        for a in range(3):
            w[a] = pose[rotvec_index[j, a]] * rotvec_scale[j, a]
        _rotation_and_jacobian(w, R, Jr)
        if j == 0:
            part, d0 = 0, 0
            T[0, :3, :3] = R
            T[0, :3, 3] = pose[3:6]
        else:
            p, part, d0 = parents[j - 1], children[j - 1], first[j - 1]
            _times(T[p], R, T[part, :3, :3])
            o = offsets[j - 1]
            for a in range(3):
                T[part, a, 3] = T[p, a, 3] + T[p, a, 0] * o[0] + T[p, a, 1] * o[1] + T[p, a, 2] * o[2]
        T[part, 3, 3] = 1.0
        centre = T[part, :3, 3]
        if j > 0 and is_hinge[j - 1]:
            h, Tp = hinge_axes[j - 1], T[parents[j - 1]]
            for a in range(3):
                axes[d0, a] = Tp[a, 0] * h[0] + Tp[a, 1] * h[1] + Tp[a, 2] * h[2]
            centres[d0] = centre
            continue
        _times(T[part], Jr, AJ)
        for i in range(3):
            axes[d0 + i] = AJ[:, i]
            centres[d0 + i] = centre
    k = dofs.shape[0]
    rot, lin = np.zeros((3, k)), np.zeros((3, k))
    for q in range(k):
        d = dofs[q]
        if 3 <= d < 6:  # the root's translation: g . e
            lin[d - 3, q] = 1.0
            continue
        a, c = axes[d], centres[d]
        rot[:, q] = a
        lin[0, q] = -(a[1] * c[2] - a[2] * c[1])
        lin[1, q] = -(a[2] * c[0] - a[0] * c[2])
        lin[2, q] = -(a[0] * c[1] - a[1] * c[0])
    return T, rot, lin

"""Coloured surface points (paper §2.2): the minimum colour-variance point of every bounding edge.

Visibility (choice): camera c sees a point X if X projects into image c (in front of it) and the segment
from X towards the centre of c does not enter the visual hull: ``n_tests`` points at geometrically spaced
distances, from ``offset`` (2 pixel footprints, so X's own sampling error does not count) out to where
the segment leaves the hull's bounding box, are each tested against every silhouette (nearest pixel, as
``hull.carving.sample_masks``); a point inside all silhouettes is inside the hull and occludes. The first,
closest tests make this the hull-normal test (a camera behind the local tangent plane sees the hull right
in front of X); the far ones catch occlusion by other parts (an arm in front of the torso). It uses only
the silhouettes, the same data the hull comes from, and needs no mesh or normals. The source camera of
an edge always sees its own boundary point (its colour is read at the inside boundary pixel). A camera
whose projection of X lies less than ``margin`` (1.5) px inside its silhouette is not counted either: that
is a grazing view, whose pixel mixes background and far-apart surface points. During the search,
visibility is evaluated once per edge segment, at its midpoint (an edge is short and lies on the hull
surface, so its cameras rarely change along it), and then again at the chosen CSP for the output.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from kinehull.geometry.camera import Camera
from kinehull_plugins.csp.bounding_edges import BoundingEdges, bounding_edges, check_inputs
from kinehull_plugins.hull.carving import inside_silhouettes


@dataclass(frozen=True)
class CSPArrays:
    """Coloured surface points of one frame.

    positions: (N, 3) float64 world points (metres).
    colors: (N, 3) float32 mean RGB over the visible cameras, 0..255.
    camera: (N,) int16 source camera (-1 where there is none, e.g. voxel surface points).
    contour: (N,) int32 contour id of the boundary point within its camera (-1 if none).
    contour_index: (N,) int32 index of the boundary point along that contour (-1 if none).
    visible: (N, C) bool cameras that see each point.
    variance: (N,) float32 colour variance at the point (mean squared RGB distance to the mean; inf if
        fewer than 2 cameras see it).
    segments: (S, 2, 3) float64 bounding-edge segments (start, end) for display.
    segment_ray: (S,) int32 row of ``positions`` whose edge each segment belongs to.
    """

    positions: np.ndarray
    colors: np.ndarray
    camera: np.ndarray
    contour: np.ndarray
    contour_index: np.ndarray
    visible: np.ndarray
    variance: np.ndarray
    segments: np.ndarray
    segment_ray: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)

    @staticmethod
    def empty(n_cameras: int) -> CSPArrays:
        """No points (e.g. every bounding edge was empty)."""
        return CSPArrays(
            np.zeros((0, 3)),
            np.zeros((0, 3), np.float32),
            np.zeros(0, np.int16),
            np.zeros(0, np.int32),
            np.zeros(0, np.int32),
            np.zeros((0, n_cameras), bool),
            np.zeros(0, np.float32),
            np.zeros((0, 2, 3)),
            np.zeros(0, np.int32),
        )


def sample_bilinear(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """image: (H, W, 3) any dtype, pixels: (N, 2) float (x, y) -> (N, 3) float32, bilinear, edge-clamped."""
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


def footprint(cameras: Sequence[Camera], points: np.ndarray) -> np.ndarray:
    """points: (N, 3) -> (N,) largest pixel size in metres over the cameras in front of each point."""
    out = np.zeros(len(points))
    for cam in cameras:
        z = cam.depth(points)
        out = np.maximum(out, np.where(z > 0, z / min(cam.K[0, 0], cam.K[1, 1]), 0.0))
    return out


def visibility(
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
    """(N, C) bool: camera c sees point X (see the module docstring for the test).

    points: (N, 3) float64 on the hull surface. box: (2, 3) min/max corners holding the hull (nothing
    outside occludes). source: (N,) camera index that always sees its point (-1 or None: none).
    offset: first test distance in metres, (N,) or scalar; default 2 pixel footprints.
    margin: a camera other than the source must also see X at least ``margin`` px inside its silhouette
    (distance transform): closer to the rim the view is grazing and its colour mixes in the background.
    """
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
    if source is not None:
        src = np.asarray(source)
        has = src >= 0
        vis[np.flatnonzero(has), src[has]] = True
    return vis


def colour_stats(
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    points: np.ndarray,
    visible: np.ndarray,
    source: np.ndarray | None = None,
    source_pixels: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean colour (N, 3) float32 and variance (N,) float32 over the visible cameras (inf below 2 cameras).

    points: (N, 3); visible: (N, C) bool. source: (N,) camera index whose colour is read at the integer
    pixel ``source_pixels`` (N, 2) (the inside boundary pixel: bilinear reads there would mix in background).
    """
    n = len(points)
    total = np.zeros((n, 3), np.float64)
    total2 = np.zeros(n, np.float64)
    for c, (cam, img) in enumerate(zip(cameras, images)):
        vis_c = visible[:, c]
        own = np.zeros(n, bool) if source is None else vis_c & (source == c)
        idx = np.flatnonzero(vis_c & ~own)
        cols = [sample_bilinear(img, cam.project(points[idx])).astype(np.float64)]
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


def _hull_box(edges: BoundingEdges) -> np.ndarray:
    ends = edges.endpoints().reshape(-1, 3)
    pad = 0.01 * (ends.max(0) - ends.min(0)).max()
    return np.stack([ends.min(0) - pad, ends.max(0) + pad])


def csps_from_edges(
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
    """One CSP per non-empty bounding edge.

    images: (C, H, W, 3) uint8 RGB; masks: (C, H, W) bool. samples_per_edge: points spread evenly over
    the total length of an edge's segments; refine: extra points in ±1 coarse spacing around the best one
    (0: none). select: ``"variance"`` (minimum colour variance, the paper) or ``"midpoint"`` (the middle of
    the edge's length, a cheaper variant with no colour matching).
    """
    if select not in ("variance", "midpoint"):
        raise ValueError(f"select must be 'variance' or 'midpoint', got {select!r}")
    C = len(cameras)
    if len(edges.seg_ray) == 0:
        return CSPArrays.empty(C)
    masks = [np.asarray(m, bool) for m in masks]
    rays = edges.nonempty_rays()  # one CSP per entry, in ray order
    seg_csp = np.searchsorted(rays, edges.seg_ray).astype(np.int64)
    seg_len = edges.seg_end - edges.seg_start
    n_csp = len(rays)
    edge_len = np.bincount(seg_csp, weights=seg_len, minlength=n_csp)
    cum = np.cumsum(seg_len)  # global cumulative length over all segments (sorted by ray)
    edge_off = np.r_[0.0, np.cumsum(edge_len)[:-1]]
    seg_cum0 = cum - seg_len  # cumulative length at each segment start
    first_seg = np.searchsorted(seg_csp, np.arange(n_csp), side="left")
    last_seg = np.searchsorted(seg_csp, np.arange(n_csp), side="right") - 1
    box = _hull_box(edges)
    o, d = edges.origins[rays], edges.directions[rays]
    src = edges.samples.camera[rays].astype(np.int64)
    src_px = edges.samples.inner[rays]

    def locate(csp: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc position s along edge csp -> (segment index, λ)."""
        g = edge_off[csp] + np.clip(s, 0, edge_len[csp])
        # Rounding in the global sums must not hand a point to a neighbouring edge's segment.
        seg = np.clip(np.searchsorted(cum, g, side="right"), first_seg[csp], last_seg[csp])
        return seg, edges.seg_start[seg] + np.clip(g - seg_cum0[seg], 0.0, seg_len[seg])

    # Visibility per segment, at its midpoint, reused by every sample on it.
    mids = (
        edges.origins[edges.seg_ray]
        + (0.5 * (edges.seg_start + edges.seg_end))[:, None] * edges.directions[edges.seg_ray]
    )
    seg_src = edges.samples.camera[edges.seg_ray].astype(np.int64)
    seg_vis = visibility(cameras, masks, mids, box, seg_src, n_tests, outside_keeps=outside_keeps, margin=margin)

    def evaluate(csp: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seg, lam = locate(csp, s)
        pts = o[csp] + lam[:, None] * d[csp]
        _, var = colour_stats(cameras, images, pts, seg_vis[seg], src[csp], src_px[csp])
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
    vis = visibility(cameras, masks, pos, box, src, n_tests, outside_keeps=outside_keeps, margin=margin)
    col, var = colour_stats(cameras, images, pos, vis, src, src_px)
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
        segment_ray=seg_csp.astype(np.int32),
    )


def extract_csps(
    cameras: Sequence[Camera],
    images: np.ndarray | Sequence[np.ndarray],
    masks: np.ndarray | Sequence[np.ndarray],
    step: int = 2,
    samples_per_edge: int = 24,
    refine: int = 8,
    line_step: float = 0.5,
    select: str = "variance",
    n_tests: int = 8,
    outside_keeps: bool = False,
    max_lambda: float | None = None,
    margin: float = 1.5,
) -> CSPArrays:
    """CSPs of one frame: boundary samples every ``step`` px -> exact bounding edges -> one CSP per edge.

    images: (C, H, W, 3) uint8 RGB; masks: (C, H, W) bool. Raises ValueError naming the camera for a
    wrong shape or an empty silhouette; returns ``CSPArrays.empty`` when every bounding edge is empty.
    See ``bounding_edges`` and ``surface_points`` for the other parameters.
    """
    check_inputs(cameras, masks, images)
    edges = bounding_edges(
        cameras, masks, step=step, line_step=line_step, outside_keeps=outside_keeps, max_lambda=max_lambda
    )
    return csps_from_edges(
        cameras, images, masks, edges, samples_per_edge, refine, select, n_tests, outside_keeps, margin
    )

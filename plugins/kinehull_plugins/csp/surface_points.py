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

The loops over points, cameras and test points run compiled (``kernels``), on one frame's cameras,
silhouettes, distance transforms and images stacked once (``_Views``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from kinehull.geometry.camera import Camera
from kinehull_plugins.csp import kernels
from kinehull_plugins.csp.bounding_edges import BoundingEdges, bounding_edges, check_inputs
from kinehull_plugins.csp.stacks import CameraStack, PixelStack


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


def silhouette_depth(mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 distance from each pixel to the nearest pixel outside mask (H, W) bool, 0 outside:
    ``cv2.distanceTransform(mask, DIST_L2, 5)``, computed on the silhouette's bounding box only.

    The same distances: the box is padded by 2 outside pixels (clipped to the image), and no step of the
    5x5 chamfer mask (at most 2 pixels along an axis) can pass from the box to beyond that ring without
    landing on it. OpenCV's float sums then differ by rounding only (< 1e-5 px at 30 px depth; far from
    any 1.5 px margin, whose nearest chamfer sums are 1.4 and 2).
    """
    ys, xs = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    out = np.zeros(mask.shape, np.float32)
    if len(ys) == 0:
        return out
    y0, y1 = max(ys[0] - 2, 0), min(ys[-1] + 3, mask.shape[0])
    x0, x1 = max(xs[0] - 2, 0), min(xs[-1] + 3, mask.shape[1])
    out[y0:y1, x0:x1] = cv2.distanceTransform(mask[y0:y1, x0:x1].astype(np.uint8), cv2.DIST_L2, 5)
    return out


@dataclass(frozen=True)
class _Views:
    """One frame in the kernels' form: cameras, silhouettes, their distance transforms (float32, laid out
    like the masks; empty when no margin is asked for) and images (uint8 RGB, or empty)."""

    cams: CameraStack
    masks: PixelStack
    distances: np.ndarray
    images: PixelStack | None

    @staticmethod
    def of(
        cameras: Sequence[Camera],
        masks: Sequence[np.ndarray],
        images: Sequence[np.ndarray] | None = None,
        margin: float = 0.0,
    ) -> _Views:
        ms = [np.asarray(m, bool) for m in masks]
        dt = np.concatenate([silhouette_depth(m).ravel() for m in ms]) if margin > 0 else np.zeros(0, np.float32)
        return _Views(
            CameraStack.of(cameras),
            PixelStack.of(ms),
            dt,
            None if images is None else PixelStack.of(images, np.uint8),
        )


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
    views = _Views.of(cameras, masks, margin=margin)
    return _visibility(views, cameras, points, box, source, n_tests, offset, outside_keeps, margin)


def _visibility(
    views: _Views,
    cameras: Sequence[Camera],
    points: np.ndarray,
    box: np.ndarray,
    source: np.ndarray | None,
    n_tests: int,
    offset: np.ndarray | float | None,
    outside_keeps: bool,
    margin: float,
) -> np.ndarray:
    """``visibility`` on a prepared frame."""
    points = np.ascontiguousarray(points, np.float64)
    n = len(points)
    if n == 0:
        return np.zeros((0, len(cameras)), bool)
    s0 = 2.0 * footprint(cameras, points) if offset is None else np.broadcast_to(np.asarray(offset, float), (n,))
    s0 = np.ascontiguousarray(np.maximum(s0, 1e-6))
    frac = np.linspace(0.0, 1.0, n_tests)
    m = views.masks
    vis = kernels.visibility(
        points,
        s0,
        np.asarray(box, np.float64),
        frac,
        float(margin),
        views.cams.centre,
        *views.cams.args(),
        m.flat,
        m.offset,
        views.distances,
        m.width,
        m.height,
        outside_keeps,
    )
    return seen_by_source(vis, source)


def seen_by_source(vis: np.ndarray, source: np.ndarray | None) -> np.ndarray:
    """vis (N, C) bool with each point's own camera ``source`` (N,) (-1: none) set: a boundary
    point is seen by the camera whose silhouette made it, whatever the occlusion test says."""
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

    points: (N, 3); visible: (N, C) bool. Colours are read bilinearly (float32 weights, edge-clamped);
    source: (N,) camera index whose colour is read at the integer pixel ``source_pixels`` (N, 2) (the
    inside boundary pixel: bilinear reads there would mix in background).
    """
    masks = [np.ones(np.asarray(im).shape[:2], bool) for im in images]
    return _colour_stats(_Views.of(cameras, masks, images), points, visible, source, source_pixels)


def _colour_stats(
    views: _Views,
    points: np.ndarray,
    visible: np.ndarray,
    source: np.ndarray | None = None,
    source_pixels: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``colour_stats`` on a prepared frame (with images)."""
    assert views.images is not None
    n = len(points)
    src = np.full(n, -1, np.int64) if source is None else np.asarray(source, np.int64)
    px = np.zeros((n, 2), np.int64) if source_pixels is None else np.asarray(source_pixels, np.int64)
    im = views.images
    return kernels.colour_stats(
        np.ascontiguousarray(points, np.float64),
        np.ascontiguousarray(visible, bool),
        src,
        px,
        *views.cams.args(),
        im.flat,
        im.offset,
        im.width,
        im.height,
    )


def _hull_box(edges: BoundingEdges) -> np.ndarray:
    ends = edges.endpoints().reshape(-1, 3)
    pad = 0.01 * (ends.max(0) - ends.min(0)).max()
    return np.stack([ends.min(0) - pad, ends.max(0) + pad])


@dataclass(frozen=True)
class EdgeArcs:
    """Arc-length layout of the non-empty bounding edges (one CSP each), to place points along an edge.

    rays: (E,) ray of each edge, sorted; seg_edge: (S,) edge of each segment; seg_start, seg_len: (S,) λ
    start and length of each segment; cum: (S,) cumulative length over all segments, seg_cum0 = cum -
    seg_len; edge_len, edge_off: (E,) total length of each edge and its offset in ``cum``; first_seg,
    last_seg: (E,) its segments.
    """

    rays: np.ndarray
    seg_edge: np.ndarray
    seg_start: np.ndarray
    seg_len: np.ndarray
    cum: np.ndarray
    seg_cum0: np.ndarray
    edge_len: np.ndarray
    edge_off: np.ndarray
    first_seg: np.ndarray
    last_seg: np.ndarray

    @staticmethod
    def of(edges: BoundingEdges) -> EdgeArcs:
        rays = edges.nonempty_rays()
        seg_edge = np.searchsorted(rays, edges.seg_ray).astype(np.int64)
        seg_len = edges.seg_end - edges.seg_start
        n = len(rays)
        edge_len = np.bincount(seg_edge, weights=seg_len, minlength=n)
        cum = np.cumsum(seg_len)  # segments are sorted by ray
        return EdgeArcs(
            rays=rays,
            seg_edge=seg_edge,
            seg_start=edges.seg_start,
            seg_len=seg_len,
            cum=cum,
            seg_cum0=cum - seg_len,
            edge_len=edge_len,
            edge_off=np.r_[0.0, np.cumsum(edge_len)[:-1]],
            first_seg=np.searchsorted(seg_edge, np.arange(n), side="left"),
            last_seg=np.searchsorted(seg_edge, np.arange(n), side="right") - 1,
        )

    def locate(self, edge: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc positions s (N,) along edges ``edge`` (N,) -> (segment index (N,), λ (N,))."""
        g = self.edge_off[edge] + np.clip(s, 0, self.edge_len[edge])
        # Rounding in the global sums must not hand a point to a neighbouring edge's segment.
        seg = np.clip(np.searchsorted(self.cum, g, side="right"), self.first_seg[edge], self.last_seg[edge])
        return seg, self.seg_start[seg] + np.clip(g - self.seg_cum0[seg], 0.0, self.seg_len[seg])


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
    arcs = EdgeArcs.of(edges)
    rays, n_csp, edge_len = arcs.rays, len(arcs.rays), arcs.edge_len
    box = _hull_box(edges)
    views = _Views.of(cameras, masks, images, margin)
    o, d = edges.origins[rays], edges.directions[rays]
    src = edges.samples.camera[rays].astype(np.int64)
    src_px = edges.samples.inner[rays]

    # Visibility per segment, at its midpoint, reused by every sample on it.
    mids = (
        edges.origins[edges.seg_ray]
        + (0.5 * (edges.seg_start + edges.seg_end))[:, None] * edges.directions[edges.seg_ray]
    )
    seg_src = edges.samples.camera[edges.seg_ray].astype(np.int64)
    seg_vis = _visibility(views, cameras, mids, box, seg_src, n_tests, None, outside_keeps, margin)

    def least_variance(positions: np.ndarray) -> np.ndarray:
        """(n_csp, K) arc positions per edge -> (n_csp,) arc position of least colour variance in each row."""
        im = views.images
        assert im is not None
        pick = kernels.least_variance(
            np.ascontiguousarray(positions),
            arcs.edge_off,
            edge_len,
            arcs.cum,
            arcs.first_seg,
            arcs.last_seg,
            arcs.seg_start,
            arcs.seg_cum0,
            arcs.seg_len,
            seg_vis,
            o,
            d,
            src,
            src_px.astype(np.int64),
            *views.cams.args(),
            im.flat,
            im.offset,
            im.width,
            im.height,
        )
        return positions[np.arange(n_csp), pick]

    if select == "midpoint":
        best_s = 0.5 * edge_len
    else:
        n = max(1, samples_per_edge)
        best_s = least_variance(((np.arange(n) + 0.5) / n)[None, :] * edge_len[:, None])
        if refine > 0:
            h = edge_len / n
            off = np.linspace(-1.0, 1.0, refine + 2)[1:-1]  # excludes the coarse neighbours themselves
            best_s = least_variance(best_s[:, None] + np.c_[np.zeros(n_csp), h[:, None] * off[None, :]])
    _, lam = arcs.locate(np.arange(n_csp), best_s)
    pos = o + lam[:, None] * d
    vis = _visibility(views, cameras, pos, box, src, n_tests, None, outside_keeps, margin)
    col, var = _colour_stats(views, pos, vis, src, src_px)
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

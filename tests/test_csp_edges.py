"""Bounding edges on analytic scenes: on the ray, ends on other silhouettes' borders, touching the surface."""

import cv2
import numpy as np
import pytest

from kinehull_plugins.csp import (
    bounding_edges,
    bounding_edges_reference,
    contour_neighbours,
    sample_boundaries,
    sample_contours,
)
from kinehull_plugins.csp.pairwise_reference import intersect_intervals
from kinehull_plugins.studio import analytic as A


@pytest.fixture(scope="module", params=["sphere_scene", "ellipsoid_scene"])
def scene(request):
    sc = getattr(A, request.param)()
    cams = A.ring_cameras(8)
    imgs, masks = sc.views(cams)
    return sc, cams, imgs, masks, bounding_edges(cams, masks)


def _symdiff(a, b):
    """Measure of the symmetric difference of two interval lists [(s, e), ...]."""
    pts = np.unique([x for s in a + b for x in s])
    mids = 0.5 * (pts[:-1] + pts[1:])
    ina = np.array([any(s <= m <= e for s, e in a) for m in mids], bool)
    inb = np.array([any(s <= m <= e for s, e in b) for m in mids], bool)
    return float(np.sum(np.diff(pts)[ina != inb]))


def test_contours_with_hole_and_neighbours():
    m = np.zeros((60, 80), bool)
    m[10:50, 10:70] = True
    m[25:35, 30:50] = False  # a hole
    pix, inner, cid, idx, length, hole = sample_contours(m, step=3)
    assert set(np.unique(cid)) == {0, 1} and hole.any() and (~hole).any()
    assert np.all(m[inner[:, 1], inner[:, 0]])  # boundary pixels are inside
    assert np.all(idx < length)
    nb = contour_neighbours(np.zeros(len(cid)), cid, idx)
    assert np.all(cid[nb[:, 0]] == cid) and np.all(cid[nb[:, 1]] == cid)
    # Neighbours are at most step (3) chain links apart: within 3 px (Chebyshev).
    assert np.abs(pix[nb[:, 1]] - pix).max() <= 3
    # Dropping samples keeps neighbours on the same contour, skipping the gap.
    keep = np.arange(len(cid)) % 2 == 0
    nb2 = contour_neighbours(np.zeros(keep.sum()), cid[keep], idx[keep])
    assert np.all(cid[keep][nb2[:, 0]] == cid[keep])


def test_segments_on_ray_and_ends_on_other_borders(scene):
    sc, cams, imgs, masks, e = scene
    assert len(e.seg_ray) > 500
    ends = e.endpoints()
    o, d = e.origins[e.seg_ray], e.directions[e.seg_ray]
    for k in range(2):
        off = ends[:, k] - o
        assert np.abs(np.cross(off, d)).max() < 1e-9 * np.abs(off).max() + 1e-9  # on the ray
    assert np.all(e.seg_end > e.seg_start) and np.all(e.seg_start > 0)
    # Each end must lie on the silhouette border of some other camera (within 1.5 px of a pixel of the
    # other class): it is where the ray leaves that silhouette.
    dt_in = [cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, 5) for m in masks]
    dt_out = [cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, 5) for m in masks]
    src = e.samples.camera[e.seg_ray]
    for k in range(2):
        best = np.full(len(ends), np.inf)
        for i, cam in enumerate(cams):
            uv = np.rint(cam.project(ends[:, k])).astype(int)
            ok = cam.in_image(uv) & (src != i)
            dist = np.where(
                masks[i][uv[ok, 1], uv[ok, 0]], dt_in[i][uv[ok, 1], uv[ok, 0]], dt_out[i][uv[ok, 1], uv[ok, 0]]
            )
            best[ok] = np.minimum(best[ok], dist)
        assert np.all(best <= 1.5), np.sort(best)[-5:]


def test_every_edge_touches_the_surface(scene):
    sc, cams, imgs, masks, e = scene
    # Dense points along each ray's segments: min distance to the surface per ray.
    lam = e.seg_start[:, None] + np.linspace(0, 1, 400)[None] * (e.seg_end - e.seg_start)[:, None]
    pts = e.origins[e.seg_ray, None] + lam[..., None] * e.directions[e.seg_ray, None]
    dist = sc.distance(pts.reshape(-1, 3)).reshape(lam.shape).min(axis=1)
    per_ray = np.full(e.n_rays, np.inf)
    np.minimum.at(per_ray, e.seg_ray, dist)
    per_ray = per_ray[np.isfinite(per_ray)]
    footprint = 2.5 / cams[0].K[0, 0]  # ~5.7 mm per pixel at the object
    assert len(per_ray) > 0.95 * e.n_rays  # almost no ray is empty on a clean scene
    assert np.median(per_ray) < 0.2e-3 and np.percentile(per_ray, 99) < 0.5 * footprint


def test_exact_agrees_with_reference(scene):
    sc, cams, imgs, masks, e = scene
    sub = np.sort(np.random.default_rng(0).choice(e.n_rays, 40, replace=False))
    step = 2e-4
    rr, rs, re_ = bounding_edges_reference(cams, masks, e.samples, sub, lam_step=step, lam_range=(1.5, 3.5))
    diffs = []
    for r in sub:
        a = list(zip(e.seg_start[e.seg_ray == r], e.seg_end[e.seg_ray == r]))
        b = list(zip(rs[rr == r], re_[rr == r]))
        diffs.append(_symdiff(a, b))
    diffs = np.array(diffs)
    # The reference is quantised at 0.2 mm per end and misses fragments shorter than a step.
    assert np.median(diffs) < 2 * step and diffs.max() < 8 * step, diffs


def test_distorted_cameras_agree_with_reference():
    sc = A.sphere_scene()
    cams = A.ring_cameras(6, width=160, height=120, distortion=[-0.2, 0.05, 0.001, -0.001, 0.0])
    imgs, masks = sc.views(cams)
    e = bounding_edges(cams, masks, step=3, line_step=0.2)
    sub = np.sort(np.random.default_rng(1).choice(e.n_rays, 25, replace=False))
    rr, rs, re_ = bounding_edges_reference(cams, masks, e.samples, sub, lam_step=2e-4, lam_range=(1.5, 3.5))
    diffs = np.array(
        [
            _symdiff(
                list(zip(e.seg_start[e.seg_ray == r], e.seg_end[e.seg_ray == r])), list(zip(rs[rr == r], re_[rr == r]))
            )
            for r in sub
        ]
    )
    assert np.median(diffs) < 1e-3 and diffs.max() < 6e-3, diffs


def test_non_convex_scene_gives_multi_segment_edges():
    sc = A.two_spheres_scene()
    cams = A.ring_cameras(8)
    imgs, masks = sc.views(cams)
    e = bounding_edges(cams, masks)
    _, per_ray = np.unique(e.seg_ray, return_counts=True)
    # Segments of one edge that are far apart: the ray crosses both spheres' cones.
    gaps = e.seg_start[1:] - e.seg_end[:-1]
    same = e.seg_ray[1:] == e.seg_ray[:-1]
    assert np.sum(same & (gaps > 0.1)) > 20
    rr, rs, re_ = bounding_edges_reference(
        cams, masks, e.samples, np.flatnonzero(per_ray > 0)[:1], lam_step=2e-4, lam_range=(1.0, 4.0)
    )
    assert len(rr) > 0


def test_interval_sweep():
    sets = [
        (np.array([0, 0, 1]), np.array([0.0, 5.0, 0.0]), np.array([2.0, 8.0, 1.0])),
        (np.array([0, 1]), np.array([1.0, 2.0]), np.array([6.0, 3.0])),
    ]
    r, s, e = intersect_intervals(sets)
    assert r.tolist() == [0, 0] and s.tolist() == [1.0, 5.0] and e.tolist() == [2.0, 6.0]


def test_outside_keeps_lets_cameras_that_miss_the_ray_pass():
    sc = A.sphere_scene()
    cams = A.ring_cameras(6, width=120, height=90)
    imgs, masks = sc.views(cams)
    samples = sample_boundaries(masks, 4)
    strict = bounding_edges(cams, masks, samples=samples)
    loose = bounding_edges(cams, masks, samples=samples, outside_keeps=True)
    assert np.sum(loose.seg_end - loose.seg_start) >= np.sum(strict.seg_end - strict.seg_start) - 1e-9

"""Renderer vs. geometry: projected joint centres and visible surface points land on the right pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from kinehull_plugins.studio.body import JOINT_NAMES, ArticulatedHuman, BodyParams
from kinehull_plugins.studio.motions import exercise, turntable
from kinehull_plugins.studio.render import render_frame, render_view
from kinehull_plugins.studio.rig import ring_rig
from kinehull_plugins.studio.texture import Light

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MOCAP = SHARED / "data" / "mocap"


def first_hit(subject, T_parts, origin, dirs):
    """Exact nearest-surface distance along rays from one origin: (N, 3) unit dirs -> (N,)."""
    t = np.full(len(dirs), np.inf)
    for p in range(len(subject.part_names)):
        for prim in subject.part_primitives(p):
            t = np.minimum(t, prim.transformed(T_parts[p]).intersect(origin, dirs))
    return t


def check_pose(subject, pose, cameras, n_points=150, seed=0):
    fr = render_frame(subject, pose, cameras, light=None)
    T = subject.forward(pose)
    joints = subject.joint_centres(pose)
    checked = exact = near_all = near_facing = in_mask = n_all = n_facing = 0
    for c, cam in enumerate(cameras):
        mask = binary_dilation(fr.masks[c], np.ones((3, 3), bool))
        uv = np.round(cam.project(joints)).astype(int)
        inside = cam.in_image(uv.astype(float))
        assert inside.all(), f"camera {cam.name}: a joint centre projects outside the image"
        assert mask[uv[:, 1], uv[:, 0]].all(), f"camera {cam.name}: a joint centre falls outside the silhouette"
        lab = fr.labels[c]
        for p in range(len(subject.part_names)):
            local, normals = subject.sample_surface(p, n_points, seed=seed + p)
            X = local @ T[p, :3, :3].T + T[p, :3, 3]
            N = normals @ T[p, :3, :3].T
            d = X - cam.center
            dist = np.linalg.norm(d, axis=1)
            visible = first_hit(subject, T, cam.center, d / dist[:, None]) >= dist - 1e-6
            uv_f = cam.project(X[visible])
            uv = np.round(uv_f).astype(int)
            ok = cam.in_image(uv.astype(float))
            uv, uv_f = uv[ok], uv_f[ok]
            # Points projecting close to a pixel centre share (nearly) that pixel's ray; away from
            # grazing views (the rim) that ray must hit the same part.
            facing = -np.sum(N[visible][ok] * (d / dist[:, None])[visible][ok], axis=1) > 0.3
            centred = (np.abs(uv_f - uv).max(axis=1) < 0.15) & facing
            on_label = lab[uv[:, 1], uv[:, 0]] == p
            # Within half a pixel of an occluding or silhouette edge the pixel centre may see
            # something else: then the part must still be in the 3x3 neighbourhood (seen away
            # from its rim, where sub-pixel slivers between edges cannot occur).
            near = np.zeros(len(uv), bool)
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    yy = np.clip(uv[:, 1] + dy, 0, cam.height - 1)
                    xx = np.clip(uv[:, 0] + dx, 0, cam.width - 1)
                    near |= lab[yy, xx] == p
            near_all += int(near.sum())
            near_facing += int(near[facing].sum())
            in_mask += int(mask[uv[:, 1], uv[:, 0]].sum())
            n_all += len(near)
            n_facing += int(facing.sum())
            checked += int(centred.sum())
            exact += int(on_label[centred].sum())
    assert checked > 0
    # Thresholds, not "all": sub-pixel slivers exist, e.g. where a shin shows between thigh and hand.
    assert in_mask / n_all > 0.998, f"{in_mask / n_all:.4f} of visible points inside the silhouette"
    assert near_all / n_all > 0.99, f"{near_all / n_all:.4f} of visible points within a pixel of their label"
    assert near_facing / n_facing > 0.995, f"{near_facing / n_facing:.4f} of facing points near their label"
    assert exact / checked > 0.98, f"only {exact / checked:.3f} of pixel-centred visible points on their label"
    return checked


@pytest.fixture(scope="module")
def subject():
    return ArticulatedHuman()


@pytest.fixture(scope="module")
def cams():
    # 320x240: at 160x120 a limb is ~3 px wide and half the points sit on an edge pixel.
    return ring_rig(8, 320, 240)


def test_turntable_projections(subject, cams):
    poses = turntable(25, subject=subject)
    for k in (0, 7, 18):
        check_pose(subject, poses[k], cams)


def test_distorted_rig_projections(subject):
    cams = ring_rig(4, 320, 240, distortion=np.array([-0.25, 0.05, 0.001, -0.001, 0.0]))
    check_pose(subject, turntable(25, subject=subject)[3], cams)


@pytest.mark.parametrize("joint", JOINT_NAMES)
def test_exercise_projections(subject, cams, joint):
    poses = exercise(joint, 40, seed=1, subject=subject)
    for k in (13, 31):
        check_pose(subject, poses[k], cams, n_points=80)


@pytest.mark.skipif(not MOCAP.is_dir(), reason="../shared/data/mocap not present")
def test_bvh_projections(subject, cams):
    from kinehull_plugins.studio.bvh import retarget

    r = retarget(MOCAP / "cmu_01_01.bvh", subject, fps=10, start=1, frames=12)
    for k in (4, 11):
        check_pose(subject, r.poses[k], cams, n_points=80)


def test_other_body_projections(cams):
    tall = ArticulatedHuman(BodyParams(height=1.95, build=1.2, seed=5))
    check_pose(tall, exercise("right_hip", 20, seed=2, subject=tall)[9], cams, n_points=80)


def test_render_outputs(subject, cams):
    pose = subject.rest_pose()
    v = render_view(subject, pose, cams[0])
    assert v.image.shape == (240, 320, 3) and v.image.dtype == np.uint8
    assert v.mask.dtype == bool and v.labels.dtype == np.int8 and v.depth.dtype == np.float32
    assert np.array_equal(v.mask, v.labels >= 0)
    assert np.isfinite(v.depth[v.mask]).all() and np.isinf(v.depth[~v.mask]).all()
    assert set(np.unique(v.labels)) == set(range(-1, 9))  # front view sees every part
    # Depth agrees with the camera distance of the hit point.
    assert 2.5 < float(v.depth[v.mask].min()) < float(v.depth[v.mask].max()) < 4.5
    # Shading changes only the subject's pixels; the backdrop is outside the silhouette.
    flat = render_view(subject, pose, cams[0], light=None)
    assert np.array_equal(flat.image[~flat.mask], v.image[~v.mask])
    assert not np.array_equal(flat.image[flat.mask], v.image[v.mask])
    dark = render_view(subject, pose, cams[0], light=Light(ambient=0.2, diffuse=0.0))
    assert dark.image[dark.mask].mean() < 0.3 * flat.image[flat.mask].mean()
    # Texture varies around a limb's axis: not one colour per part.
    arm = flat.image[flat.labels == 1]
    assert arm.std(axis=0).max() > 10


def test_render_deterministic(subject, cams):
    pose = exercise("left_elbow", 10, subject=subject)[5]
    a = render_frame(subject, pose, cams)
    b = render_frame(subject, pose, cams)
    assert np.array_equal(a.images, b.images) and np.array_equal(a.labels, b.labels)

"""Middlebury dinoSparseRing: reader, voxel hull inside the published box and covering the silhouettes, CSPs."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from kinehull_plugins.csp import extract_csps
from kinehull_plugins.hull.carving import Grid, carve
from kinehull_plugins.sources.middlebury import read_middlebury, read_par

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
DINO = DATA / "multiview" / "middlebury_dinoSparseRing"
# The README's tight bounding box of the dino (metres).
BOX = np.array([[-0.061897, -0.018874, -0.057845], [0.010897, 0.068227, 0.015495]])

pytestmark = pytest.mark.skipif(not DINO.is_dir(), reason=f"{DINO} is absent")


@pytest.fixture(scope="module")
def dino():
    cams, imgs, masks, usable = read_middlebury(DINO)
    u = np.array(usable)
    return [c for c, k in zip(cams, usable) if k], imgs[u], masks[u], cams, usable


def test_reader(dino):
    cams_u, imgs, masks, cams, usable = dino
    assert len(cams) == 16 and sum(usable) == 15 and not usable[5]  # dinoSR0006 is not usable
    assert imgs.shape == (15, 480, 640, 3) and imgs.dtype == np.uint8 and masks.dtype == bool
    c = cams[0]
    assert c.name == "dinoSR0001" and c.K[0, 0] == pytest.approx(3310.4)
    # The box centre projects inside every image and onto (nearly) every usable silhouette.
    centre = BOX.mean(axis=0)[None]
    for cam, m in zip(cams_u, masks):
        uv = np.rint(cam.project(centre)).astype(int)[0]
        assert cam.in_image(uv[None])[0] and m[uv[1], uv[0]]


def test_hull_inside_box_and_covers_silhouettes(dino):
    cams, imgs, masks, _, _ = dino
    grid = Grid.from_bounds(np.stack([BOX[0] - 0.02, BOX[1] + 0.02]), 80)
    occ = carve(cams, masks, grid)
    pts = grid.origin + np.argwhere(occ) * grid.voxel_size
    tol = 0.008  # conservative silhouettes (+3 px dilate/erode) and sparse views from above add ~7 mm
    assert np.all(pts.min(0) >= BOX[0] - tol) and np.all(pts.max(0) <= BOX[1] + tol)
    assert np.all(pts.min(0) <= BOX[0] + tol) and np.all(pts.max(0) >= BOX[1] - tol)  # and fills it
    for cam, m in zip(cams, masks):
        # Splat each voxel with a square of its projected size (the cube's front face).
        z = cam.depth(pts).mean()
        k = int(np.ceil(grid.voxel_size * cam.K[0, 0] / z)) | 1
        uv = np.rint(cam.project(pts)).astype(int)
        ok = cam.in_image(uv)
        proj = np.zeros(m.shape, np.uint8)
        proj[uv[ok, 1], uv[ok, 0]] = 1
        proj = cv2.dilate(proj, np.ones((k, k), np.uint8)).astype(bool)
        cover = (proj & m).sum() / m.sum()
        spill = (proj & ~m).sum() / m.sum()
        # Spill is bounded by the splat itself (half a voxel, ~3 px, around the outline).
        assert cover >= 0.97 and spill < 0.10, (cam.name, cover, spill)


def test_csps_inside_box(dino):
    cams, imgs, masks, _, _ = dino
    csp = extract_csps(cams, imgs, masks, step=8, samples_per_edge=12, refine=4)
    assert len(csp) > 1000
    p = csp.positions
    inside = np.all((p >= BOX[0] - 0.005) & (p <= BOX[1] + 0.005), axis=1)
    assert inside.mean() > 0.995
    assert (csp.visible.sum(1) >= 2).mean() > 0.75


def test_malformed_par(tmp_path):
    bad = tmp_path / "x_par.txt"
    bad.write_text("2\nimg.png 1 2 3\n")
    with pytest.raises(ValueError, match="x_par.txt: header says 2 images but 1 lines follow"):
        read_par(bad)
    bad.write_text("1\nimg.png " + " ".join(["1"] * 20) + "\n")
    with pytest.raises(ValueError, match="x_par.txt: line 2 has 21 fields"):
        read_par(bad)
    bad.write_text("1\nimg.png " + " ".join(["a"] * 21) + "\n")
    with pytest.raises(ValueError, match="line 2 has a non-numeric"):
        read_par(bad)
    with pytest.raises(FileNotFoundError, match="nowhere: folder not found"):
        read_middlebury(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="expected one"):
        read_middlebury(tmp_path / "empty")
    ok = "1\nimg.png 1 0 0 0 1 0 0 0 1 1 0 0 0 1 0 0 0 1 0 0 1\n"
    bad.write_text(ok)
    with pytest.raises(FileNotFoundError, match="img.png: missing or unreadable"):
        read_middlebury(tmp_path)

"""BVH parsing and retargeting onto the 22-DOF human: hand-made clips with known angles, CMU clips."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinehull_plugins.studio.body import ArticulatedHuman
from kinehull_plugins.studio.bvh import BVH_TO_WORLD, BvhError, detect_convention, parse_bvh, retarget

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"

NAMES = {
    "motionbuilder": dict(root="Hips", ls="LeftArm", le="LeftForeArm", lw="LeftHand", rs="RightArm",
                          re="RightForeArm", rw="RightHand", lh="LeftUpLeg", lk="LeftLeg", la="LeftFoot",
                          rh="RightUpLeg", rk="RightLeg", ra="RightFoot"),
    "3dsmax": dict(root="Hips", ls="LeftShoulder", le="LeftElbow", lw="LeftWrist", rs="RightShoulder",
                   re="RightElbow", rw="RightWrist", lh="LeftHip", lk="LeftKnee", la="LeftAnkle",
                   rh="RightHip", rk="RightKnee", ra="RightAnkle"),
    "daz": dict(root="hip", ls="lShldr", le="lForeArm", lw="lHand", rs="rShldr", re="rForeArm", rw="rHand",
                lh="lThigh", lk="lShin", la="lFoot", rh="rThigh", rk="rShin", ra="rFoot"),
}  # fmt: skip

# role, parent role, offset (cm, BVH axes: Y up, facing +Z, left +X), end site
SKELETON = [
    ("root", None, (0, 0, 0), None),
    ("spine", "root", (0, 10, 0), None),
    ("chest", "spine", (0, 30, 0), None),
    ("ls", "chest", (18, 5, 0), None),
    ("le", "ls", (30, 0, 0), None),
    ("lw", "le", (25, 0, 0), (8, 0, 0)),
    ("rs", "chest", (-18, 5, 0), None),
    ("re", "rs", (-30, 0, 0), None),
    ("rw", "re", (-25, 0, 0), (-8, 0, 0)),
    ("head", "chest", (0, 15, 0), (0, 20, 0)),
    ("lh", "root", (9, -5, 0), None),
    ("lk", "lh", (0, -42, 0), None),
    ("la", "lk", (0, -42, 0), (0, -5, 12)),
    ("rh", "root", (-9, -5, 0), None),
    ("rk", "rh", (0, -42, 0), None),
    ("ra", "rk", (0, -42, 0), (0, -5, 12)),
]
ORDERS = {"ZXY": "Zrotation Xrotation Yrotation", "ZYX": "Zrotation Yrotation Xrotation"}
BENDS_DEG = np.array([0.0, 15.0, 45.0, 90.0, 120.0, 60.0])


def known_motion(seed: int = 0):
    """Per role: (F, 3, 3) local rotations; root positions (F, 3) cm."""
    rng = np.random.default_rng(seed)
    F = len(BENDS_DEG)
    R = {role: np.tile(np.eye(3), (F, 1, 1)) for role, *_ in SKELETON}
    R["root"] = Rotation.from_rotvec(rng.normal(0, 0.3, (F, 3)) * [0.3, 2.0, 0.3]).as_matrix()
    for role in ("ls", "rs", "lh", "rh"):
        R[role] = Rotation.from_rotvec(rng.uniform(-0.7, 0.7, (F, 3))).as_matrix()
    th = np.radians(BENDS_DEG)
    # Hinge flexion in the BVH bone frames: elbows swing forward (+Z), knees backward (-Z).
    R["le"] = Rotation.from_rotvec(np.outer(-th, [0, 1, 0])).as_matrix()
    R["re"] = Rotation.from_rotvec(np.outer(th[::-1], [0, 1, 0])).as_matrix()
    R["lk"] = Rotation.from_rotvec(np.outer(th, [1, 0, 0])).as_matrix()
    R["rk"] = Rotation.from_rotvec(np.outer(th[::-1], [1, 0, 0])).as_matrix()
    pos = np.column_stack([np.linspace(0, 50, F), 95 + rng.normal(0, 2, F), np.linspace(0, -30, F)])
    return R, pos


def write_bvh(path: Path, convention: str, order: str, R: dict, pos: np.ndarray, frame_time=1 / 30) -> None:
    names = NAMES[convention]
    children = {}
    for role, parent, *_ in SKELETON:
        children.setdefault(parent, []).append(role)
    info = {role: (off, end) for role, _, off, end in SKELETON}
    lines = ["HIERARCHY"]
    channel_roles = []

    def emit(role: str, depth: int) -> None:
        pad = "  " * depth
        name = names.get(role, role.capitalize())
        lines.append(f"{pad}{'ROOT' if role == 'root' else 'JOINT'} {name}")
        lines.append(pad + "{")
        off, end = info[role]
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        pre = "Xposition Yposition Zposition " if role == "root" else ""
        lines.append(f"{pad}  CHANNELS {6 if role == 'root' else 3} {pre}{ORDERS[order]}")
        channel_roles.append(role)
        for child in children.get(role, []):
            emit(child, depth + 1)
        if end is not None:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}", pad + "  }"])
        lines.append(pad + "}")

    emit("root", 0)
    F = len(pos)
    cols = []
    for role in channel_roles:
        if role == "root":
            cols.append(pos)
        with warnings.catch_warnings():  # identity rotations are a harmless gimbal lock
            warnings.simplefilter("ignore", UserWarning)
            cols.append(Rotation.from_matrix(R[role]).as_euler(order, degrees=True))
    motion = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {frame_time:.8f}"]
    lines += [" ".join(f"{v:.10f}" for v in row) for row in motion]
    path.write_text("\n".join(lines) + "\n")


def expected_directions(R: dict) -> np.ndarray:
    """(F, 8, 3) world segment directions in kinehull axes, by independent FK (spine is still)."""
    A = BVH_TO_WORLD
    base = {"l": np.array([1.0, 0, 0]), "r": np.array([-1.0, 0, 0])}
    out = []
    for s in "lr":  # arms
        up = R["root"] @ R[f"{s}s"]
        out += [up @ base[s], up @ R[f"{s}e"] @ base[s]]
    for s in "lr":  # legs
        up = R["root"] @ R[f"{s}h"]
        down = np.array([0, -1.0, 0])
        out += [up @ down, up @ R[f"{s}k"] @ down]
    return np.stack(out, axis=1) @ A.T


@pytest.fixture(scope="module")
def human():
    return ArticulatedHuman()


def model_directions(human, poses):
    T = human.forward(poses)
    return np.stack([T[:, p, :3, :3] @ human.bone_direction(p) for p in range(1, 9)], axis=1)


@pytest.mark.parametrize("order", list(ORDERS))
@pytest.mark.parametrize("convention", list(NAMES))
def test_handmade_retarget(tmp_path, human, convention, order):
    R, pos = known_motion()
    path = tmp_path / f"known_{convention}_{order}.bvh"
    write_bvh(path, convention, order, R, pos)
    clip = parse_bvh(path)
    assert detect_convention(clip.names) == convention
    assert clip.n_frames == len(pos) and np.isclose(clip.fps, 30)
    r = retarget(clip, human)
    assert r.convention == convention
    want = expected_directions(R)
    assert np.allclose(r.target_directions, want, atol=1e-9)
    got = model_directions(human, r.poses)
    cos = np.clip(np.sum(got * want, axis=-1), -1, 1)
    err = np.degrees(np.arccos(cos))
    upper, lower = [0, 2, 4, 6], [1, 3, 5, 7]
    assert err[:, upper].max() < 1e-5  # shoulders / hips: exact bone directions
    # Elbows / knees: known flexion angle recovered exactly once bent past the blend range,
    # and always within the hinge projection (never more than the true bend away).
    hinge = r.poses[:, [9, 13, 17, 21]]
    bends = np.radians(np.stack([BENDS_DEG, BENDS_DEG[::-1], BENDS_DEG, BENDS_DEG[::-1]], axis=1))
    bent = bends >= np.radians(30)
    assert np.allclose(hinge[bent], bends[bent], atol=1e-6)
    assert err[:, lower][bent].max() < 1e-5
    assert (err[:, lower][~bent] <= np.degrees(bends[~bent]) + 1e-4).all()
    assert np.allclose(hinge[bends == 0], 0, atol=1e-6)
    # Torso follows the root; root translation is the scaled hip-centre path, soles on the ground.
    A = BVH_TO_WORLD
    R0 = Rotation.from_rotvec(r.poses[:, 0:3]).as_matrix()
    assert np.allclose(R0, A @ R["root"] @ A.T, atol=1e-9)
    hips = pos + np.einsum("fij,j->fi", R["root"], [0, -5, 0])
    assert np.allclose(np.diff(r.poses[:, 3:6], axis=0), r.translation_scale * np.diff(hips @ A.T, axis=0), atol=1e-9)
    assert np.isclose(r.translation_scale, (human.segments.upper_leg + human.segments.lower_leg) / 84.0)
    assert abs(human.lowest_z(r.poses).min()) < 1e-9


def test_orders_agree(tmp_path, human):
    R, pos = known_motion(seed=3)
    results = []
    for order in ORDERS:
        write_bvh(tmp_path / f"{order}.bvh", "daz", order, R, pos)
        results.append(retarget(tmp_path / f"{order}.bvh", human).poses)
    assert np.allclose(results[0], results[1], atol=1e-7)


def test_subsampling(tmp_path, human):
    R, pos = known_motion()
    write_bvh(tmp_path / "a.bvh", "motionbuilder", "ZXY", R, pos)
    r = retarget(tmp_path / "a.bvh", human, fps=15, start=1, frames=2)
    assert list(r.source_frames) == [1, 3] and r.fps == 15
    full = retarget(tmp_path / "a.bvh", human, center="none")
    part = retarget(tmp_path / "a.bvh", human, fps=15, start=1, frames=2, center="none")
    assert np.allclose(full.poses[[1, 3], 6:], part.poses[:, 6:])


def test_bad_files(tmp_path):
    (tmp_path / "x.bvh").write_text("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0\n")
    with pytest.raises(BvhError):
        parse_bvh(tmp_path / "x.bvh")
    (tmp_path / "y.bvh").write_text("hello")
    with pytest.raises(BvhError):
        parse_bvh(tmp_path / "y.bvh")
    R, pos = known_motion()
    write_bvh(tmp_path / "z.bvh", "daz", "ZXY", R, pos)
    text = (tmp_path / "z.bvh").read_text().replace("lThigh", "lLegUpper")
    (tmp_path / "z.bvh").write_text(text)
    with pytest.raises(BvhError, match="naming"):
        retarget(tmp_path / "z.bvh")


CLIPS = {
    "cmu_01_01.bvh": ("motionbuilder", 2752),
    "cmu_131_01.bvh": ("3dsmax", 994),
    "cmu_martial_acrnn_04.bvh": ("daz", 1317),
    "cmu_salsa_acrnn_10.bvh": ("daz", 1198),
}


@pytest.mark.skipif(not MOCAP.is_dir(), reason="../shared/data/mocap not present")
@pytest.mark.parametrize("name", list(CLIPS))
def test_cmu_clips(human, name):
    clip = parse_bvh(MOCAP / name)
    convention, n_frames = CLIPS[name]
    assert clip.n_frames == n_frames and detect_convention(clip.names) == convention
    if name == "cmu_131_01.bvh":  # mixed rotation orders survive parsing
        orders = {" ".join(c[0] for c in j.channels if c.endswith("rotation")) for j in clip.joints if j.channels}
        assert orders == {"Z X Y", "Z Y X"}
    r = retarget(clip, human, start=1, frames=6, fps=30)
    assert r.poses.shape == (6, 22) and np.isfinite(r.poses).all()
    assert list(r.source_frames) == [1, 5, 9, 13, 17, 21]
    got = model_directions(human, r.poses)
    err = np.degrees(np.arccos(np.clip(np.sum(got * r.target_directions, -1), -1, 1)))
    assert err[:, [0, 2, 4, 6]].max() < 1e-5 and err[:, [1, 3, 5, 7]].max() < 15
    assert abs(human.lowest_z(r.poses).min()) < 1e-9
    assert 0.6 < r.poses[:, 5].mean() < 1.2  # pelvis height of a standing/moving person
    assert r.unit[0] == ("cm" if convention == "daz" else "cmu")

"""BVH motion files: parser, forward kinematics, and retargeting onto the 22-DOF analytic human.

Retargeting matches world bone *directions*, never local Euler angles, so skeletons with any rest
pose (CMU T-pose, arms-down rest offsets, our A-pose) map onto each other:

- BVH world (Y up, the CMU rest faces +Z with its left on +X) maps to ours (Z up, facing +Y, left on
  -X) by ``(x, y, z) -> (-x, z, y)``, a proper rotation.
- Torso: an orthonormal frame from the hip and shoulder centres (up = hips -> shoulders, lateral =
  right -> left), taken relative to the same frame in the BVH rest skeleton.
- Each arm / leg: the upper segment's direction is matched exactly. Its twist comes from the plane of
  the limb (upper and lower segment) when the elbow / knee is bent, so the lower segment lands in
  the hinge plane; near straight it blends to the twist of the BVH bone's own rotation. The hinge
  angle is the lower segment's direction projected onto the hinge plane.
- Root: the hip-centre midpoint, scaled by our leg length over the BVH leg length (unit-free), then
  shifted so the lowest point of the clip touches z = 0 and the mean horizontal position is 0.
- Spine, neck, head, collars, hands, feet and fingers are dropped (their effect on the limb roots
  is kept through forward kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .body import DOF_SLICES, HINGE_NAMES, JOINT_NAMES, ArticulatedHuman

# BVH (Y up, facing +Z, left +X) -> kinehull world (Z up, facing +Y, left -X).
BVH_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
CMU_UNIT_M = 2.54 / 0.45 / 100.0  # CMU's scaled unit, about 0.0564 m
UNIT_CANDIDATES_M = {"cmu": CMU_UNIT_M, "m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}

# Per convention, the BVH joint at the start of each of our limb segments and its end.
CONVENTIONS: dict[str, dict[str, str]] = {
    "motionbuilder": {
        "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand",
        "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_wrist": "RightHand",
        "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot",
        "r_hip": "RightUpLeg", "r_knee": "RightLeg", "r_ankle": "RightFoot",
    },
    "3dsmax": {
        "l_shoulder": "LeftShoulder", "l_elbow": "LeftElbow", "l_wrist": "LeftWrist",
        "r_shoulder": "RightShoulder", "r_elbow": "RightElbow", "r_wrist": "RightWrist",
        "l_hip": "LeftHip", "l_knee": "LeftKnee", "l_ankle": "LeftAnkle",
        "r_hip": "RightHip", "r_knee": "RightKnee", "r_ankle": "RightAnkle",
    },
    "daz": {
        "l_shoulder": "lShldr", "l_elbow": "lForeArm", "l_wrist": "lHand",
        "r_shoulder": "rShldr", "r_elbow": "rForeArm", "r_wrist": "rHand",
        "l_hip": "lThigh", "l_knee": "lShin", "l_ankle": "lFoot",
        "r_hip": "rThigh", "r_knee": "rShin", "r_ankle": "rFoot",
    },
}  # fmt: skip

# Our limb segments: (part index, BVH start key, BVH end key); parts 1..8 in PART_NAMES order.
SEGMENTS = (
    (1, "l_shoulder", "l_elbow"),
    (2, "l_elbow", "l_wrist"),
    (3, "r_shoulder", "r_elbow"),
    (4, "r_elbow", "r_wrist"),
    (5, "l_hip", "l_knee"),
    (6, "l_knee", "l_ankle"),
    (7, "r_hip", "r_knee"),
    (8, "r_knee", "r_ankle"),
)


class BvhError(ValueError):
    """A BVH file is malformed; the message names the file and what is wrong."""


@dataclass
class BvhJoint:
    """name; parent index (-1 for the root); offset (3,) in file units; channels in file order."""

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    end_site: np.ndarray | None = None


@dataclass
class BvhClip:
    """A parsed BVH file: joints in file order (parents first), motion (F, n_channels) as read."""

    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray
    path: str = ""
    channel_start: list[int] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def n_frames(self) -> int:
        return len(self.motion)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        return self.names.index(name)

    def local_transforms(self, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> rotations (F, J, 3, 3) and translations (F, J, 3) of each joint in its parent's frame.

        Rotation channels compose in file order (``Zrotation Xrotation Yrotation`` is Rz Rx Ry);
        position channels add to the OFFSET.
        """
        motion = self.motion if frames is None else self.motion[np.asarray(frames)]
        F, J = len(motion), len(self.joints)
        R = np.tile(np.eye(3), (F, J, 1, 1))
        t = np.tile(np.stack([j.offset for j in self.joints]), (F, 1, 1))
        for ji, joint in enumerate(self.joints):
            s = self.channel_start[ji]
            rot_axes, rot_cols = [], []
            for ci, ch in enumerate(joint.channels):
                axis, kind = ch[0].upper(), ch[1:].lower()
                if kind == "rotation":
                    rot_axes.append(axis)
                    rot_cols.append(s + ci)
                elif kind == "position":
                    t[:, ji, "XYZ".index(axis)] += motion[:, s + ci]
            if rot_axes:
                # Upper-case scipy axes are intrinsic: the first listed channel is the outermost.
                R[:, ji] = Rotation.from_euler("".join(rot_axes), motion[:, rot_cols], degrees=True).as_matrix()
        return R, t

    def global_transforms(self, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> joint world positions (F, J, 3) and world rotations (F, J, 3, 3), BVH axes and units."""
        R, t = self.local_transforms(frames)
        G = np.empty_like(R)
        P = np.empty_like(t)
        for ji, joint in enumerate(self.joints):
            if joint.parent < 0:
                G[:, ji], P[:, ji] = R[:, ji], t[:, ji]
            else:
                Gp = G[:, joint.parent]
                G[:, ji] = Gp @ R[:, ji]
                P[:, ji] = P[:, joint.parent] + np.einsum("fij,fj->fi", Gp, t[:, ji])
        return P, G

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every channel zero (the skeleton the OFFSETs describe)."""
        P = np.zeros((len(self.joints), 3))
        for ji, joint in enumerate(self.joints):
            P[ji] = joint.offset + (P[joint.parent] if joint.parent >= 0 else 0.0)
        return P


def parse_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file: hierarchy (names, offsets, channel orders, end sites) and motion."""
    path = Path(path)
    tokens = path.read_text().split()
    joints: list[BvhJoint] = []
    channel_start: list[int] = []
    stack: list[int] = []
    i, n_channels = 0, 0
    pending_end = False

    def need(k: int) -> list[str]:
        if i + k > len(tokens):
            raise BvhError(f"{path}: file ends inside the HIERARCHY")
        return tokens[i : i + k]

    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise BvhError(f"{path}: does not start with HIERARCHY")
    i = 1
    while i < len(tokens) and tokens[i].upper() != "MOTION":
        tok = tokens[i]
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            name = need(2)[1]
            joints.append(BvhJoint(name, stack[-1] if stack else -1, np.zeros(3), []))
            channel_start.append(n_channels)
            i += 2
        elif up == "END":
            pending_end = True
            i += 2  # "End Site"
        elif tok == "{":
            stack.append(-2 if pending_end else len(joints) - 1)
            i += 1
        elif tok == "}":
            if not stack:
                raise BvhError(f"{path}: unbalanced braces in the HIERARCHY")
            if stack.pop() == -2:
                pending_end = False
            i += 1
        elif up == "OFFSET":
            try:
                off = np.array([float(v) for v in need(4)[1:]])
            except ValueError as exc:
                raise BvhError(f"{path}: bad OFFSET near token {i}") from exc
            if pending_end:
                parent = next(s for s in reversed(stack) if s >= 0)
                joints[parent].end_site = off
            else:
                joints[-1].offset = off
            i += 4
        elif up == "CHANNELS":
            k = int(need(2)[1])
            joints[-1].channels = need(2 + k)[2:]
            n_channels += k
            i += 2 + k
        else:
            raise BvhError(f"{path}: unexpected token {tok!r} in the HIERARCHY")
    if not joints:
        raise BvhError(f"{path}: no joints")
    # The stack holds joint indices; a JOINT's parent is the innermost open joint block.
    try:
        j = i + 1
        if tokens[j].rstrip(":").lower() != "frames":
            raise BvhError(f"{path}: expected 'Frames:' after MOTION")
        n_frames = int(tokens[j + 1])
        if tokens[j + 2].lower() != "frame" or tokens[j + 3].rstrip(":").lower() != "time":
            raise BvhError(f"{path}: expected 'Frame Time:'")
        frame_time = float(tokens[j + 4])
        values = np.array(tokens[j + 5 :], dtype=np.float64)
    except (IndexError, ValueError) as exc:
        raise BvhError(f"{path}: malformed MOTION header: {exc}") from exc
    if values.size < n_frames * n_channels:
        raise BvhError(f"{path}: {values.size} motion values, expected {n_frames} x {n_channels}")
    motion = values[: n_frames * n_channels].reshape(n_frames, n_channels)
    return BvhClip(joints, frame_time, motion, str(path), channel_start)


def detect_convention(names: list[str]) -> str:
    """Which of ``CONVENTIONS`` the joint names follow (the first whose every joint is present)."""
    present = set(names)
    for conv, mapping in CONVENTIONS.items():
        if set(mapping.values()) <= present:
            return conv
    raise BvhError("unknown skeleton naming: expected Motionbuilder-, 3dsMax- or Daz-style joint names")


def detect_unit(clip: BvhClip) -> tuple[str, float]:
    """(name, metres per file unit) that makes the rest skeleton closest to 1.7 m tall."""
    P = clip.rest_positions()
    ends = [P[k] + j.end_site for k, j in enumerate(clip.joints) if j.end_site is not None]
    allp = np.vstack([P, *ends]) if ends else P
    tall = float(np.ptp(allp[:, 1]))
    best = min(UNIT_CANDIDATES_M.items(), key=lambda kv: abs(np.log(max(tall * kv[1], 1e-9) / 1.7)))
    return best


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _torso_frames(P: dict[str, np.ndarray]) -> np.ndarray:
    """Joint positions (F, 3) by key -> (F, 3, 3) frames with columns (right, forward, up)."""
    hips = 0.5 * (P["l_hip"] + P["r_hip"])
    shoulders = 0.5 * (P["l_shoulder"] + P["r_shoulder"])
    up = _unit(shoulders - hips)
    left = (P["l_shoulder"] - P["r_shoulder"]) + (P["l_hip"] - P["r_hip"])
    left = _unit(left - np.sum(left * up, axis=-1, keepdims=True) * up)
    fwd = np.cross(left, up)
    return np.stack([-left, fwd, up], axis=-1)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation taking unit a to unit b."""
    v, c = np.cross(a, b), float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = _unit(np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0]))
        return Rotation.from_rotvec(np.pi * perp).as_matrix()
    return Rotation.from_rotvec(v / s * np.arctan2(s, c)).as_matrix()


@dataclass
class RetargetResult:
    """poses: (F, 22); fps of the output; source_frames: (F,) BVH frame indices used;
    target_directions: (F, 8, 3) BVH world limb-segment directions (ours: parts 1..8, world axes);
    convention, unit (name, metres per file unit), translation_scale (metres per file unit applied)."""

    poses: np.ndarray
    fps: float
    source_frames: np.ndarray
    target_directions: np.ndarray
    convention: str
    unit: tuple[str, float]
    translation_scale: float


def select_frames(n_frames: int, source_fps: float, fps: float | None, start: int, frames: int | None) -> np.ndarray:
    """BVH frame indices: from ``start``, one every ``source_fps / fps`` frames (nearest), at most ``frames``."""
    if not 0 <= start < n_frames:
        raise BvhError(f"start frame {start} outside 0..{n_frames - 1}")
    step = 1.0 if fps is None else source_fps / fps
    count = int(np.floor((n_frames - 1 - start) / step)) + 1
    if frames is not None:
        count = min(count, frames)
    return np.minimum(start + np.round(np.arange(count) * step).astype(int), n_frames - 1)


def retarget(
    clip: BvhClip | str | Path,
    subject: ArticulatedHuman | None = None,
    *,
    fps: float | None = None,
    start: int = 0,
    frames: int | None = None,
    source_fps: float | None = None,
    convention: str | None = None,
    scale: str = "body",
    center: str = "mean",
    straight_deg: tuple[float, float] = (10.0, 30.0),
) -> RetargetResult:
    """Map a BVH clip onto the subject's 22 DOF.

    fps: output rate (default the source rate); source_fps overrides the file's Frame Time (the CMU
    salsa clip says 120 but is 60). start, frames: first source frame and output frame count.
    convention: skeleton naming, detected from the joint names when None. scale: "body" (root
    translation scaled by leg-length ratio) or "metric" (the detected file unit). center: "mean",
    "first" or "none" horizontal recentring of the root. straight_deg: bend angles between which
    the upper segment's twist moves from the BVH bone's twist (straight limb) to the limb plane.
    """
    subject = subject or ArticulatedHuman()
    if not isinstance(clip, BvhClip):
        clip = parse_bvh(clip)
    conv = convention or detect_convention(clip.names)
    names = CONVENTIONS[conv]
    idx = {key: clip.index(name) for key, name in names.items()}
    src_fps = float(source_fps or clip.fps)
    sel = select_frames(clip.n_frames, src_fps, fps, start, frames)
    P_bvh, G_bvh = clip.global_transforms(sel)
    A = BVH_TO_WORLD
    P = {k: P_bvh[:, i] @ A.T for k, i in idx.items()}  # our axes, file units
    rest = clip.rest_positions() @ A.T
    P_rest = {k: rest[i][None] for k, i in idx.items()}

    F_rest = _torso_frames(P_rest)[0]
    R0 = _torso_frames(P) @ F_rest.T  # (F, 3, 3) torso part-to-world rotation
    Fn = len(sel)
    poses = np.tile(subject.rest_pose(), (Fn, 1))
    poses[:, 0:3] = Rotation.from_matrix(R0).as_rotvec()

    targets = np.zeros((Fn, 8, 3))
    lo, hi = np.radians(straight_deg)
    for upper, lower in ((0, 1), (2, 3), (4, 5), (6, 7)):
        up_part, a0, a1 = SEGMENTS[upper]
        lo_part, _, a2 = SEGMENTS[lower]
        u = _unit(P[a1] - P[a0])
        f = _unit(P[a2] - P[a1])
        targets[:, upper], targets[:, lower] = u, f
        b = subject.bone_direction(up_part)
        joint = JOINT_NAMES[up_part - 1]
        hinge = JOINT_NAMES[lo_part - 1]
        h = subject.hinge_axes_local[HINGE_NAMES.index(hinge)]
        hb = np.cross(h, b)
        # Twist reference from the BVH bone's rotation: our part at the BVH rest is the smallest
        # rotation (in the torso frame) taking our rest bone direction to the BVH rest one.
        d_rest = _unit((P_rest[a1] - P_rest[a0])[0])
        W_rest = F_rest @ _min_rotation(b, F_rest.T @ d_rest)
        G = A @ G_bvh[:, idx[a0]] @ A.T
        n_ref = (G @ W_rest) @ h
        n_ref = _unit(n_ref - np.sum(n_ref * u, -1, keepdims=True) * u)
        cross = np.cross(u, f)
        bend = np.arctan2(np.linalg.norm(cross, axis=-1), np.sum(u * f, -1))
        n_plane = _unit(cross)
        w = np.clip((bend - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
        phi = np.arctan2(np.sum(u * np.cross(n_ref, n_plane), -1), np.sum(n_ref * n_plane, -1))
        n = Rotation.from_rotvec((w * phi)[:, None] * u).apply(n_ref)
        n = np.where((np.linalg.norm(cross, axis=-1) < 1e-9)[:, None] & (w[:, None] > 0), n_ref, n)
        # W maps our rest frame (b, h, h x b) onto (u, n, n x u).
        W = np.stack([u, n, np.cross(n, u)], axis=-1) @ np.stack([b, h, hb], axis=0)
        poses[:, DOF_SLICES[joint]] = Rotation.from_matrix(np.swapaxes(R0, 1, 2) @ W).as_rotvec()
        poses[:, DOF_SLICES[hinge].start] = np.arctan2(np.sum(f * np.cross(n, u), -1), np.sum(f * u, -1))

    unit = detect_unit(clip)
    if scale == "body":
        s = subject.segments
        ours = s.upper_leg + s.lower_leg
        theirs = np.mean(
            [np.linalg.norm(P_rest[k1] - P_rest[k0]) + np.linalg.norm(P_rest[k2] - P_rest[k1])
             for k0, k1, k2 in (("l_hip", "l_knee", "l_ankle"), ("r_hip", "r_knee", "r_ankle"))]
        )  # fmt: skip
        tscale = ours / theirs
    elif scale == "metric":
        tscale = unit[1]
    else:
        raise ValueError(f"scale must be 'body' or 'metric', not {scale!r}")
    root = 0.5 * (P["l_hip"] + P["r_hip"]) * tscale
    if center == "mean":
        root[:, :2] -= root[:, :2].mean(axis=0)
    elif center == "first":
        root[:, :2] -= root[0, :2]
    elif center != "none":
        raise ValueError(f"center must be 'mean', 'first' or 'none', not {center!r}")
    poses[:, 3:6] = root
    poses[:, 5] -= subject.lowest_z(poses).min()  # lowest point of the clip on the ground
    return RetargetResult(poses, src_fps if fps is None else float(fps), sel, targets, conv, unit, float(tscale))

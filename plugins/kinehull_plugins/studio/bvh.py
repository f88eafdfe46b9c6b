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

from kinehull.errors import InputError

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


class BvhError(InputError):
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


CHANNEL_NAMES = {f"{axis}{kind}".lower() for axis in "XYZ" for kind in ("position", "rotation")}


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError:
        try:
            return path.read_text(encoding="latin-1")
        except OSError as exc:
            raise BvhError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except OSError as exc:
        raise BvhError(f"{path}: cannot read ({exc.strerror or exc})") from None


class _Tokens:
    """The HIERARCHY's words with their line numbers, for errors that say where and what."""

    def __init__(self, path: Path, lines: list[str]) -> None:
        self.path = path
        self.words = [(w, n) for n, line in enumerate(lines, 1) for w in line.split()]
        self.i = 0
        self.last_line = len(lines)

    def error(self, text: str, line: int | None = None) -> BvhError:
        where = line if line is not None else self.line
        return BvhError(f"{self.path}: line {where}: {text}")

    @property
    def line(self) -> int:
        return self.words[self.i][1] if self.i < len(self.words) else self.last_line

    def peek(self) -> str | None:
        return self.words[self.i][0] if self.i < len(self.words) else None

    def take(self, what: str) -> str:
        if self.i >= len(self.words):
            raise self.error(f"file ends inside the HIERARCHY, expected {what}")
        self.i += 1
        return self.words[self.i - 1][0]

    def number(self, what: str) -> float:
        word = self.take(what)
        try:
            value = float(word)
        except ValueError:
            raise self.error(f"expected {what}, got {word!r}", self.words[self.i - 1][1]) from None
        if not np.isfinite(value):
            raise self.error(f"{what} is {word}", self.words[self.i - 1][1])
        return value


def _hierarchy(tok: _Tokens) -> list[BvhJoint]:
    """Joints (parents first), from the HIERARCHY words."""
    joints: list[BvhJoint] = []
    stack: list[int] = []  # open blocks: a joint's index, or -1 for an End Site
    while (word := tok.peek()) is not None and word.upper() != "MOTION":
        line = tok.line
        up = tok.take("a keyword").upper()
        if up in ("ROOT", "JOINT"):
            if (up == "ROOT") != (not stack):
                raise tok.error("ROOT must come first, outside every block" if up == "ROOT" else "JOINT outside ROOT")
            parent = next((s for s in reversed(stack) if s >= 0), -1)
            joints.append(BvhJoint(tok.take("a joint name"), parent, np.zeros(3), []))
            if tok.take("'{'") != "{":
                raise tok.error(f"expected '{{' after {up} {joints[-1].name}", line)
            stack.append(len(joints) - 1)
        elif up == "END":
            if tok.take("'Site'").upper() != "SITE" or tok.take("'{'") != "{":
                raise tok.error("expected 'End Site {'", line)
            stack.append(-1)
        elif up == "}":
            if not stack:
                raise tok.error("'}' closes no block")
            stack.pop()
        elif up == "OFFSET":
            if not stack:
                raise tok.error("OFFSET outside a joint")
            off = np.array([tok.number(f"OFFSET {axis}") for axis in "xyz"])
            if stack[-1] < 0:
                joints[next(s for s in reversed(stack) if s >= 0)].end_site = off
            else:
                joints[stack[-1]].offset = off
        elif up == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise tok.error("CHANNELS outside a joint")
            count = tok.number("the channel count")
            if count != int(count) or not 0 <= count <= 6:
                raise tok.error(f"a joint has 0 to 6 channels, got {count:g}", line)
            names = [tok.take("a channel name") for _ in range(int(count))]
            unknown = [n for n in names if n.lower() not in CHANNEL_NAMES]
            if unknown:
                raise tok.error(f"unknown channel {unknown[0]!r} (expected Xposition .. Zrotation)", line)
            joints[stack[-1]].channels = names
        else:
            raise tok.error(
                f"unexpected {word!r} in the HIERARCHY (expected JOINT, End Site, OFFSET, CHANNELS or '}}')"
            )
    if stack:
        raise tok.error(f"the HIERARCHY ends with {len(stack)} block(s) still open (a missing '}}')")
    if not joints:
        raise tok.error("no joints in the HIERARCHY")
    return joints


def _header_value(path: Path, lines: list[str], n: int, label: str) -> str:
    """The value after ``label`` (``Frames:``, ``Frame Time:``) on line ``n`` (0-based)."""
    text = lines[n].strip() if n < len(lines) else ""
    key, _, value = text.partition(":")
    if " ".join(key.lower().split()) != label.lower():
        raise BvhError(f"{path}: line {n + 1}: expected '{label}: ...', got {text[:40]!r}")
    return value.strip()


def parse_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file: hierarchy (names, offsets, channel orders, end sites) and motion.

    Raises BvhError naming the file, the line and what was expected there.
    """
    path = Path(path)
    lines = _read_text(path).splitlines()
    first = next((n for n, line in enumerate(lines) if line.strip()), None)
    if first is None or lines[first].strip().upper() != "HIERARCHY":
        raise BvhError(f"{path}: line {(first or 0) + 1}: a BVH file starts with HIERARCHY")
    motion_at = next((n for n, line in enumerate(lines) if line.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise BvhError(f"{path}: line {len(lines)}: no MOTION section")
    tokens = _Tokens(path, lines[:motion_at])
    tokens.take("HIERARCHY")
    joints = _hierarchy(tokens)
    counts = [len(j.channels) for j in joints]
    channel_start = [0, *np.cumsum(counts)[:-1].tolist()]
    n_channels = sum(counts)
    frames_text = _header_value(path, lines, motion_at + 1, "Frames")
    time_text = _header_value(path, lines, motion_at + 2, "Frame Time")
    if not frames_text.isdigit():
        raise BvhError(f"{path}: line {motion_at + 2}: Frames must be a whole number, got {frames_text!r}")
    n_frames = int(frames_text)
    frame_time = float(time_text) if _is_number(time_text) else float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(
            f"{path}: line {motion_at + 3}: Frame Time must be a positive number of seconds, got {time_text}"
        )
    if n_frames < 1:
        raise BvhError(f"{path}: line {motion_at + 2}: Frames must be at least 1, got {n_frames}")
    body = motion_at + 3
    rows = [line.split() for line in lines[body : body + n_frames]]
    for k, row in enumerate(rows):
        if len(row) != n_channels:
            raise BvhError(f"{path}: line {body + k + 1}: frame {k} has {len(row)} values, expected {n_channels}")
    if len(rows) < n_frames:
        raise BvhError(f"{path}: line {len(lines)}: 'Frames: {n_frames}', but the file holds {len(rows)} frames")
    try:
        motion = np.array(rows, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        k = next(k for k, row in enumerate(rows) if not all(_is_number(v) for v in row))
        raise BvhError(f"{path}: line {body + k + 1}: frame {k} holds a value that is not a number") from None
    bad = np.flatnonzero(~np.isfinite(motion).all(axis=1))
    if bad.size:
        raise BvhError(f"{path}: line {body + bad[0] + 1}: frame {bad[0]} holds NaN or infinity")
    return BvhClip(joints, frame_time, motion, str(path), channel_start)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
    convention, unit (name, metres per file unit), translation_scale (metres per file unit applied);
    fastest: the fastest joint step between consecutive source frames of the span used
    (``fastest_step``)."""

    poses: np.ndarray
    fps: float
    source_frames: np.ndarray
    target_directions: np.ndarray
    convention: str
    unit: tuple[str, float]
    translation_scale: float
    fastest: SourceStep | None = None


@dataclass(frozen=True)
class SourceStep:
    """frame: the source frame the step starts at (to frame + 1); joint: the BVH joint's name;
    speed_m_s: its distance over the step times the source rate (the file's metres, ``detect_unit``)."""

    frame: int
    joint: str
    speed_m_s: float


def fastest_step(clip: BvhClip, first: int, last: int, source_fps: float, metres_per_unit: float) -> SourceStep | None:
    """The fastest joint between consecutive source frames first..last (None for one frame).

    At the source rate a recorded body stays under ~10 m/s (the CMU kick's foot 9.8), while a
    file's leading reference (T-)pose jumps to the first recorded frame within one source frame
    (cmu_01_01's fingers: 81 m/s): subsampled to the output rate the two are not that apart."""
    if last <= first:
        return None
    P, _ = clip.global_transforms(np.arange(first, last + 1))
    step = np.linalg.norm(np.diff(P, axis=0), axis=-1)  # (F-1, J) file units
    k, j = np.unravel_index(int(np.argmax(step)), step.shape)
    return SourceStep(first + int(k), clip.names[j], float(step[k, j] * metres_per_unit * source_fps))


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
    fastest = fastest_step(clip, int(sel[0]), int(sel[-1]), src_fps, unit[1])
    return RetargetResult(
        poses, src_fps if fps is None else float(fps), sel, targets, conv, unit, float(tscale), fastest
    )

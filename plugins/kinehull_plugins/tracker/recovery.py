"""Lost limbs: detecting one (its fit error jumps, or its points leave the silhouettes) and
re-acquiring it (issue 10, item 5).

A limb fitted into a local minimum often lies on top of another part, inside the silhouettes,
where the colour and silhouette terms barely see it; what does see it is the silhouette it leaves
unexplained. So hypotheses are scored by how well the whole model's projected points cover the
observed silhouettes (``Coverage``, on a coarse pyramid level, pixel XOR), and the colour error
decides only between hypotheses that explain the silhouettes equally well (``choose``).

The hypotheses for a limb (``limb_hypotheses``): its segment pointed in each of a set of
directions, twisted about itself, with every hinge below it at each of a few angles; the best
few, refined by LM, compete with the tracked fit and with a fit started from the previous frame's
limb (zero velocity) and with the tracked limb twisted about its own axis (``twisted``: the
silhouettes cannot see an arm's twist, nor tell an elbow bent one way from the upper arm turned
180 degrees with the elbow bent the other way; only the colours can).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from kinehull.geometry.rigid import rotation_angle_deg
from kinehull_plugins.aligner.frames import FrameImages
from kinehull_plugins.aligner.projection import CameraArrays

from .groups import Group
from .model import TrackModel, evenly_spread
from .problem import FitOptions
from .solve import SolveOptions, fit_frame, group_errors


@dataclass(frozen=True)
class RecoveryOptions:
    """error_jump: a limb is suspect when its fit error exceeds this multiple of the median of its
    last ``history`` accepted errors (from its second frame on). outside_share, outside_px: a limb
    is also suspect when more than this share of its (point, camera) pairs lie more than
    ``outside_px`` pixels outside the silhouettes (no history needed: a limb lost for good, whose
    history is the bad one, or lost in the first frames). search_width: coverage is scored on the pyramid level whose
    width is nearest this (pixels; coarse, so that the model's points fill a part's footprint).
    directions, twists, hinge_deg: the search grid (``limb_hypotheses``). twists_deg: the tracked
    limb turned about its own axis by each of these (degrees), with its hinges as fitted and
    negated (``twisted``), each LM-refined. refine: the best search
    hypotheses refined by LM. points_per_part: points per part the search projects.
    coverage_tol: hypotheses whose silhouette mismatch is within this share of the silhouettes'
    pixels of the best one's count as equal, and the lowest fit error among them wins;
    error_slack: no hypothesis with a fit error above ``1 + error_slack`` times the tracked one's;
    keep_margin: the tracked fit stays unless another beats its error by this share (``choose``).
    min_move, min_turn_deg: a chosen hypothesis is a recovery (kept and reported) when some joint
    or tip of the limb moved this far (metres) from the tracked fit, or some joint of the limb
    turned this far (degrees: a twist moves no joint) back towards the previous frame's limb.
    bare_width, bare_share: a limb is also suspect when the silhouette no model point explains
    (``bare_silhouette``, on the level nearest ``bare_width`` px wide), within its reach, exceeds
    this share of its own footprint; that level also scores the search's kept poses and the
    choice (with up to ``fine_points`` points a part), the ``rescore`` best coarse ones.
    confirm_share: an error jump counts only with more than this share of bare silhouette (of
    the limb's footprint) or of points outside (above its usual share). torso_jump: the torso is
    lost when its error exceeds this multiple of its recent median (or its points lie outside
    as a limb's do). enabled: False turns detection and recovery off."""

    error_jump: float = 1.25
    history: int = 10
    outside_share: float = 0.05
    outside_px: float = 2.0
    search_width: int = 80
    directions: int = 48
    twists: int = 4
    twists_deg: tuple[float, ...] = (90.0, 180.0, 270.0)
    hinge_deg: tuple[float, ...] = (-135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0)
    refine: int = 3
    points_per_part: int = 80
    coverage_tol: float = 0.01
    error_slack: float = 0.25
    keep_margin: float = 0.1
    min_move: float = 0.05
    min_turn_deg: float = 30.0
    bare_width: int = 160
    bare_share: float = 0.03
    confirm_share: float = 0.02
    fine_points: int = 400
    rescore: int = 24
    torso_jump: float = 2.5
    enabled: bool = True


DEFAULT_RECOVERY = RecoveryOptions()


def coverage_levels(frame: FrameImages, width: int) -> int:
    """How many pyramid levels of ``frame`` reach the one whose width is nearest ``width``."""
    return 1 + max(0, int(round(np.log2(max(frame.size[0] / width, 1.0)))))


def coverage_level(frame: FrameImages, width: int) -> FrameImages:
    """The pyramid level of ``frame`` whose width is nearest ``width`` (never finer than needed)."""
    return frame.pyramid(coverage_levels(frame, width))[-1]


def binned_masks(masks: np.ndarray, factor: int) -> np.ndarray:
    """(C, H, W) bool -> (C, H // factor, W // factor): the blocks at least half inside (the
    silhouettes of a coarser level without building the level's ``FrameImages``, whose distance
    tables cost 16 ms a frame at 320x240 when the fit had not needed it)."""
    C, H, W = masks.shape
    h, w = H // factor, W // factor
    inside = np.zeros((C, h, w), np.uint16)
    for dy in range(factor):  # strided sums: a mean over a (C, h, f, w, f) view took 10 ms a frame
        for dx in range(factor):
            inside += masks[:, dy : h * factor : factor, dx : w * factor : factor]
    return 2 * inside >= factor * factor


class Coverage:
    """The silhouettes of one (coarse) frame against the model's projected points.

    ``mismatch(X)`` counts, per hypothesis and over all cameras, the silhouette pixels no model
    point projects next to (3x3: sparse points leave holes in a part's footprint, and the holes
    would otherwise outweigh the pose) and the pixels model points hit more than a pixel outside
    the silhouette; points of the parts outside the limb being searched are splatted once
    (``base``)."""

    def __init__(self, frame: FrameImages, base_points: np.ndarray):
        """frame: the coarse level; base_points (M, 3) world points of the parts held fixed."""
        self.frame = frame
        self.base = self.splat(base_points[None])[0]
        self.near = grow(frame.masks)
        self.total = int(frame.masks.sum())

    def splat(self, X: np.ndarray) -> np.ndarray:
        """X (H, N, 3) world points of H hypotheses -> (H, C, h, w) bool, the pixels they hit."""
        H, N = X.shape[:2]
        return splat(self.frame.rig, self.frame.size, X.reshape(-1, 3), np.repeat(np.arange(H), N), H)

    def mismatch(self, X: np.ndarray, chunk: int = 128) -> np.ndarray:
        """X (H, N, 3) -> (H,) pixels of disagreement with the silhouettes (the base included)."""
        out = np.empty(len(X), dtype=np.int64)
        for s in range(0, len(X), chunk):  # bounds the (chunk, C, h, w) splat's memory
            hit = self.splat(X[s : s + chunk]) | self.base
            uncovered = self.frame.masks & ~grow(hit)
            out[s : s + chunk] = (uncovered | (hit & ~self.near)).sum(axis=(1, 2, 3))
        return out


def splat(
    rig: CameraArrays, size: tuple[int, int], X: np.ndarray, label: np.ndarray, n_labels: int, factor: int = 1
) -> np.ndarray:
    """X (N, 3) world points, label (N,) in [0, n_labels) -> (n_labels, C, h, w) bool: the pixels
    of images (w, h) = ``size`` the points of each label project to, ``rig``'s C cameras binned by
    ``factor`` (their pixel centre x at (x + 0.5) / factor - 0.5)."""
    return Pixels.of(rig, size, X, factor).splat(label, n_labels)


@dataclass(frozen=True)
class Pixels:
    """Where points project (``Pixels.of``), so that one projection serves several labelings
    (``splat``): keep (N*C,) which (point, camera) pairs land inside an image, in (point, camera)
    order; cam, v, u (M,) their camera, row and column; shape (C, h, w) of the images."""

    keep: np.ndarray
    cam: np.ndarray
    v: np.ndarray
    u: np.ndarray
    shape: tuple[int, int, int]

    @classmethod
    def of(cls, rig: CameraArrays, size: tuple[int, int], X: np.ndarray, factor: int = 1) -> Pixels:
        """X (N, 3) world points projected by ``rig``'s C cameras into images (w, h) = ``size``,
        binned by ``factor`` (see ``splat``)."""
        C = len(rig.R)
        W, Hh = size
        uv = np.round((rig.project(X).uv + 0.5) / factor - 0.5)  # (N*C, 2), (point, camera) order
        ok = np.isfinite(uv).all(axis=1)
        u, v = np.where(ok, uv[:, 0], -1).astype(np.intp), np.where(ok, uv[:, 1], -1).astype(np.intp)
        ok &= (u >= 0) & (v >= 0) & (u < W) & (v < Hh)
        return cls(ok, np.tile(np.arange(C), len(X))[ok], v[ok], u[ok], (C, Hh, W))

    def splat(self, label: np.ndarray, n_labels: int) -> np.ndarray:
        """label (N,) in [0, n_labels) of each point -> (n_labels, C, h, w) bool, the pixels the
        points of each label hit."""
        out = np.zeros((n_labels, *self.shape), dtype=bool)
        out[np.repeat(label, self.shape[0])[self.keep], self.cam, self.v, self.u] = True
        return out


def grow(mask: np.ndarray) -> np.ndarray:
    """(..., h, w) bool -> the same grown by one pixel (3x3 dilation of the last two axes)."""
    rows = mask.copy()
    rows[..., 1:, :] |= mask[..., :-1, :]
    rows[..., :-1, :] |= mask[..., 1:, :]
    out = rows.copy()
    out[..., :, 1:] |= rows[..., :, :-1]
    out[..., :, :-1] |= rows[..., :, 1:]
    return out


@dataclass(frozen=True)
class Bare:
    """The silhouette no part of the model explains (``bare_silhouette``), per group (G,): reach,
    its pixels within the group's reach; nearest, those of them nearer to the group's projected
    points than to any other group's that reaches them; footprint, the silhouette pixels the
    group's own points cover (1 where nothing is bare: not computed)."""

    reach: np.ndarray
    nearest: np.ndarray
    footprint: np.ndarray


@dataclass(frozen=True)
class LimbReach:
    """What ``bare_silhouette`` needs of the model alone (``LimbReach.of``, once a track), for G
    groups covering every part once: group_of (P,) each part's group; joints (G,) each group's root
    joint (the joint whose child is the group's first part; -1 for the root's group); reach (G,)
    metres, at the reference pose the distance from that joint's centre to the group's farthest
    point (0 for the root's group); spacing, the model's ``point_spacing`` (metres)."""

    group_of: np.ndarray
    joints: np.ndarray
    reach: np.ndarray
    spacing: float

    @classmethod
    def of(cls, model: TrackModel, groups: Sequence[Group]) -> LimbReach:
        tree = model.tree
        ref = model.world(model.reference_pose)
        centres = tree.joint_centres(model.reference_pose)
        group_of = np.empty(len(tree.part_names), dtype=np.intp)
        joints, reach = np.full(len(groups), -1), np.zeros(len(groups))
        for g, group in enumerate(groups):
            group_of[group.parts] = g
            if 0 in group.parts:
                continue
            joints[g] = tree.children.index(int(group.parts[0]))
            on = np.isin(model.part, group.parts)
            reach[g] = np.linalg.norm(ref[on] - centres[joints[g]], axis=1).max()
        return cls(group_of, joints, reach, point_spacing(model))


def point_spacing(model: TrackModel) -> float:
    """The 90th percentile (metres) of the distance from each model point to the nearest other
    point of its part: how far apart the points a part's footprint is splatted from lie."""
    near = [cKDTree(x).query(x, k=2)[0][:, 1] for x in model.points if len(x) > 1]
    return float(np.percentile(np.concatenate(near), 90)) if near else 0.0


def bare_silhouette(model: TrackModel, frame: FrameImages, pose: np.ndarray, limbs: LimbReach, width: int) -> Bare:
    """The silhouette pixels no model point at ``pose`` (n_dof,) projects near, opened by 3x3 (the
    slivers an estimated model thinner than the subject leaves along the contours go), on the
    pyramid level nearest ``width`` px wide, counted per group of ``limbs`` within its reach (the
    disc its root joint's centre and reach project to, in each camera), where a limb lost onto
    the body would have to be, and nearest to it. Near: within r pixels (a (2r+1)^2 square), r the
    points' spacing (``LimbReach.spacing``, metres) at the subject's depth rounded up (at least 1),
    so that the holes between sparse points count as covered (a 200-point-a-part model at 160x120
    left 5% of an arm's footprint bare at r = 1). About 3 ms a frame (8 cameras, 160 px, 6000
    points); the silhouettes binned from the frame's own (``binned_masks``)."""
    factor = 2 ** (coverage_levels(frame, width) - 1)
    masks, rig = binned_masks(frame.masks, factor), frame.rig
    size = masks.shape[2], masks.shape[1]
    G = len(limbs.joints)
    X = model.world(pose)
    depth = np.median(np.linalg.norm(frame.centres - pose[3:6], axis=1))
    r = max(1, int(np.ceil(limbs.spacing * float(np.median(rig.K2[:, 0, 0])) / factor / max(float(depth), 1e-9))))
    pixels = Pixels.of(rig, size, X, factor)
    near = pixels.splat(np.zeros(len(X), np.intp), 1)[0]
    for _ in range(r):
        near = grow(near)
    bare = masks & ~near
    bare = grow(~grow(~bare))  # opening: erode, then dilate
    cam, v, u = np.nonzero(bare)
    counts = np.zeros((2, G), dtype=np.int64)
    if not len(cam):  # the usual case: no more work
        return Bare(counts[0], counts[1], np.ones(G, dtype=np.int64))
    hit = pixels.splat(limbs.group_of[model.part], G)  # (G, C, h, w)
    on = np.flatnonzero(limbs.joints >= 0)
    proj = rig.project(model.tree.joint_centres(pose)[limbs.joints[on]])
    uv = ((proj.uv + 0.5) / factor - 0.5).reshape(len(on), -1, 2)  # (L, C, 2)
    radius = rig.K2[:, 0, 0] / factor * limbs.reach[on, None] * proj.inv_z.reshape(len(on), -1)  # (L, C) px
    inside = np.hypot(uv[:, cam, 0] - u, uv[:, cam, 1] - v) <= radius[:, cam]  # (L, n bare)
    away = np.stack([[cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, 3) for m in hit[g]] for g in on])
    nearest = np.argmin(np.where(inside, away[:, cam, v, u], np.inf), axis=0)
    counts[0, on] = inside.sum(axis=1)
    counts[1, on] = np.bincount(nearest[inside.any(axis=0)], minlength=len(on))
    footprint = (grow(hit) & masks).sum(axis=(1, 2, 3))
    return Bare(counts[0], counts[1], footprint)


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) near-uniform unit directions (deterministic)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def pointing(axis: np.ndarray, directions: np.ndarray, twists: np.ndarray) -> np.ndarray:
    """Rotation vectors (D * T, 3) turning ``axis`` (3,) onto each direction (D, 3) by the least
    rotation, after a twist about the axis itself by each of ``twists`` (T,) radians."""
    cross = np.cross(axis, directions)
    s, c = np.linalg.norm(cross, axis=1), directions @ axis
    ang = np.arctan2(s, c)
    perp = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    rot_axis = np.where(s[:, None] > 1e-9, cross / np.maximum(s, 1e-12)[:, None], perp / np.linalg.norm(perp))
    swing = Rotation.from_rotvec(np.repeat(rot_axis * ang[:, None], len(twists), axis=0))
    twist = Rotation.from_rotvec(np.tile(axis[None] * twists[:, None], (len(directions), 1)))
    return (swing * twist).as_rotvec()


def limb_hypotheses(model: TrackModel, group: Group, pose: np.ndarray, options: RecoveryOptions) -> np.ndarray:
    """(H, n_dof) copies of ``pose`` with the limb's DOF set over the search grid: each ball joint
    of the group pointing its segment along ``directions`` sphere directions with ``twists``
    twists, each hinge at each of ``hinge_deg`` (all combinations)."""
    tree = model.tree
    slices = tree.joint_slices()
    axes = model.segment_axes
    dirs = fibonacci_sphere(options.directions)
    twists = 2 * np.pi * np.arange(options.twists) / options.twists
    hinges = np.radians(options.hinge_deg)
    out = pose[None].copy()
    for j in group_joints(model, group):
        sl = slices[j]
        values = hinges[:, None] if tree.is_hinge[j] else pointing(axes[j], dirs, twists)
        out = np.repeat(out, len(values), axis=0)
        out[:, sl] = np.tile(values, (len(out) // len(values), 1))
    return out


def twisted(model: TrackModel, group: Group, pose: np.ndarray, twists_deg: Sequence[float]) -> np.ndarray:
    """(2 T, n_dof) copies of ``pose`` with the group's first ball joint turned about its segment's
    own axis by each of ``twists_deg`` (T,), then the same with every hinge below it negated too
    (the mirror: an elbow bent one way, or the upper arm turned half a turn and the elbow bent the
    other way, casts the same silhouette). Empty when the group has no ball joint."""
    tree = model.tree
    slices = tree.joint_slices()
    joints = group_joints(model, group)
    balls = [j for j in joints if not tree.is_hinge[j]]
    if not balls:
        return np.empty((0, len(pose)))
    sl, axis = slices[balls[0]], model.segment_axes[balls[0]]
    turns = Rotation.from_rotvec(np.radians(np.asarray(twists_deg, dtype=np.float64))[:, None] * axis)
    out = np.repeat(pose[None], len(twists_deg), axis=0)
    out[:, sl] = (Rotation.from_rotvec(pose[sl]) * turns).as_rotvec()
    mirrored = out.copy()
    for j in joints:
        if tree.is_hinge[j]:
            mirrored[:, slices[j]] *= -1
    return np.concatenate([out, mirrored])


def group_joints(model: TrackModel, group: Group) -> np.ndarray:
    """Indices of the joints that move the group's parts (their child is one), in joint order."""
    return np.flatnonzero(np.isin(model.tree.children, group.parts))


def subsample(model: TrackModel, parts: np.ndarray, n: int) -> np.ndarray:
    """Indices of up to ``n`` evenly spread model points on each of ``parts``."""
    out = [np.zeros(0, np.intp)]
    for p in parts:
        idx = np.flatnonzero(model.part == p)
        out.append(idx[evenly_spread(len(idx), n)])
    return np.concatenate(out)


def place(model: TrackModel, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(H, N, 3) world positions of the model points ``points`` at each of poses (H, n_dof)."""
    T = model.tree.forward(np.atleast_2d(poses))[:, model.part[points]]
    return np.einsum("hnij,nj->hni", T[..., :3, :3], model.local[points]) + T[..., :3, 3]


def limb_landmarks(model: TrackModel, group: Group, poses: np.ndarray) -> np.ndarray:
    """(H, K, 3) the limb's joint centres and its parts' farthest points (tips), per pose."""
    T = model.tree.forward(np.atleast_2d(poses))[:, group.parts]
    far = np.stack([model.points[p][np.argmax(np.linalg.norm(model.points[p], axis=1))] for p in group.parts])
    tips = np.einsum("hpij,pj->hpi", T[..., :3, :3], far) + T[..., :3, 3]
    return np.concatenate([T[..., :3, 3], tips], axis=1)


def distinct_best(scores: np.ndarray, landmarks: np.ndarray, k: int, spacing: float) -> list[int]:
    """Up to k indices of the lowest scores whose landmarks (H, K, 3) all differ from those of the
    ones already taken by more than ``spacing`` (metres, the largest landmark distance)."""
    taken: list[int] = []
    for i in np.argsort(scores, kind="stable"):
        if all(np.linalg.norm(landmarks[i] - landmarks[t], axis=-1).max() > spacing for t in taken):
            taken.append(int(i))
            if len(taken) == k:
                break
    return taken


def choose(mismatch: np.ndarray, error: np.ndarray, tol: float, slack: float, margin: float) -> int:
    """The candidate to keep, candidate 0 being the tracked fit (or the plain start): of those whose
    fit error is at most ``1 + slack`` times candidate 0's, the ones within ``tol`` pixels of their
    least silhouette mismatch, and of these the one with the least fit error; candidate 0 stays
    if it is among them and the winner's error is not ``margin`` (a share) below its own.

    Why the slack: a limb can lower the mismatch by moving into the silhouette another lost limb
    left unexplained, at a much higher colour error; a re-acquired limb fits its colours too. Why
    the margin: where the images barely fix a DOF (an arm's twist about itself) a hypothesis can
    win by a hair and be far off."""
    ok = np.flatnonzero(error <= (1 + slack) * error[0])
    near = ok[mismatch[ok] <= mismatch[ok].min() + tol]
    best = int(near[np.argmin(error[near])])
    return 0 if 0 in near and error[best] > (1 - margin) * error[0] else best


def suspicion(error: float, history: list[float]) -> float:
    """A limb's error ``error`` over the median of its recent errors (0 without any)."""
    return error / float(np.median(history)) if history else 0.0


@dataclass(frozen=True)
class LimbFix:
    """The outcome of one recovery attempt: pose (n_dof,) with the limb's DOF chosen; error: the
    limb's fit error there; recovered: the limb moved, or turned back towards the previous frame,
    from the tracked fit (``RecoveryOptions.min_move``, ``min_turn_deg``); source: which hypothesis won (``tracked``,
    ``previous``, ``search``, ``twist`` or ``mirror``)."""

    pose: np.ndarray
    error: float
    recovered: bool
    source: str


class LimbScorer:
    """Scores poses of one limb in one frame, the rest of the body held at ``pose``: silhouette
    coverage (``Coverage``) and the limb's fit error; ``best`` applies ``choose``. The search grid
    is scored coarsely (``search_width``, ``points_per_part``: cheap for a thousand poses), the few
    it keeps and the candidates ``best`` compares finely (``bare_width``, ``fine_points``): at 80 px
    a forearm is a pixel wide, and the arm the T-pose clip lost explained 17 px fewer of 1766 than
    the true one, within the choice's tolerance; at 160 px, 158 fewer of 7002."""

    def __init__(self, model: TrackModel, frame: FrameImages, pose: np.ndarray, group: Group, options: RecoveryOptions):
        self.model, self.frame, self.group, self.options = model, frame, group, options
        others = np.setdiff1d(np.arange(len(model.tree.part_names)), group.parts)
        self.levels: list[tuple[np.ndarray, Coverage]] = []
        for width, n in ((options.search_width, options.points_per_part), (options.bare_width, options.fine_points)):
            base = place(model, pose, subsample(model, others, n))[0]
            self.levels.append((subsample(model, group.parts, n), Coverage(coverage_level(frame, width), base)))

    def mismatch(self, poses: np.ndarray, fine: bool = True) -> np.ndarray:
        """(H,) silhouette mismatch (pixels) of the limb at each of poses (H, n_dof), on the fine
        level or the coarse one."""
        points, coverage = self.levels[int(fine)]
        return coverage.mismatch(place(self.model, poses, points))

    def search(self, grid: np.ndarray) -> list[int]:
        """Indices of the ``refine`` best poses of ``grid`` (H, n_dof) that differ by more than
        twice ``min_move`` at some joint or tip: the ``rescore`` best such by the coarse mismatch,
        scored again finely."""
        o = self.options
        marks = limb_landmarks(self.model, self.group, grid)
        coarse = distinct_best(self.mismatch(grid, fine=False), marks, o.rescore, 2 * o.min_move)
        fine = distinct_best(self.mismatch(grid[coarse]), marks[coarse], o.refine, 2 * o.min_move)
        return [coarse[i] for i in fine]

    def score(self, poses: np.ndarray, fit: FitOptions) -> tuple[np.ndarray, np.ndarray]:
        """The (K,) fit errors and (K,) fine mismatches of poses (K, n_dof)."""
        return group_errors_at(self.model, self.frame, poses, self.group, fit), self.mismatch(poses)

    def pick(self, error: np.ndarray, mismatch: np.ndarray) -> int:
        """The index ``choose`` keeps of candidates with these (K,) fit errors and fine
        mismatches, candidate 0 the reference."""
        o = self.options
        return choose(mismatch, error, o.coverage_tol * self.levels[1][1].total, o.error_slack, o.keep_margin)

    def best(self, poses: np.ndarray, fit: FitOptions) -> int:
        """The index ``choose`` keeps of poses (K, n_dof), poses[0] the reference candidate."""
        return self.pick(*self.score(poses, fit))


class Candidates:
    """The candidates of one recovery attempt, scored as they come (``add``: each pose once):
    names (K), poses (K, n_dof), error and mismatch (K,) (``LimbScorer.score``), moved (K,) metres
    the farthest landmark (``limb_landmarks``) of each lies from candidate 0's, the tracked fit."""

    def __init__(self, scorer: LimbScorer, fit: FitOptions, tracked: np.ndarray):
        self.scorer, self.fit = scorer, fit
        self.names = ["tracked"]
        self.poses = tracked[None]
        self.error, self.mismatch = scorer.score(self.poses, fit)
        self.marks = limb_landmarks(scorer.model, scorer.group, self.poses)
        self.moved = np.zeros(1)

    def add(self, named: Sequence[tuple[str, np.ndarray]]) -> None:
        """Score the new candidates (name, pose (n_dof,)) and append them."""
        if not named:
            return
        poses = np.stack([p for _, p in named])
        error, mismatch = self.scorer.score(poses, self.fit)
        marks = limb_landmarks(self.scorer.model, self.scorer.group, poses)
        self.names += [s for s, _ in named]
        self.poses = np.concatenate([self.poses, poses])
        self.error, self.mismatch = np.concatenate([self.error, error]), np.concatenate([self.mismatch, mismatch])
        self.moved = np.concatenate([self.moved, np.linalg.norm(marks - self.marks[0], axis=-1).max(axis=1)])

    def pick(self) -> int:
        """The candidate ``choose`` keeps (``LimbScorer.pick``)."""
        return self.scorer.pick(self.error, self.mismatch)

    def fix(self, i: int, recovered: bool) -> LimbFix:
        """Candidate i as the attempt's outcome."""
        return LimbFix(self.poses[i], float(self.error[i]), recovered, self.names[i])


def recover_limb(
    model: TrackModel,
    frame: FrameImages,
    tracked: np.ndarray,
    previous: np.ndarray | None,
    group: Group,
    solve: SolveOptions,
    options: RecoveryOptions = DEFAULT_RECOVERY,
    usual: float = -np.inf,
) -> LimbFix:
    """Re-acquire ``group`` in ``frame``: the tracked pose (n_dof,) against LM fits from the
    previous frame's limb (``previous``, or None), from the tracked limb twisted and mirrored
    (``twisted``) and from the ``refine`` best search hypotheses (``LimbScorer.search``), kept by
    ``choose``. The cheap hypotheses come first, in stages (previous; twists and mirrors; the
    search): the attempt stops after a stage whose choice is a recovery that explains the
    silhouettes no worse than the tracked fit with a fit error at most ``usual`` (the limb's error
    in its recent frames times ``error_jump``: back to normal; -inf: never stop early)."""
    scorer = LimbScorer(model, frame, tracked, group, options)
    turned = twisted(model, group, tracked, options.twists_deg)
    half = len(turned) // 2

    def search() -> list[tuple[str, np.ndarray]]:
        grid = limb_hypotheses(model, group, tracked, options)
        return [("search", grid[i]) for i in scorer.search(grid)]

    stages: list[Callable[[], list[tuple[str, np.ndarray]]]] = [
        lambda: [("previous", _with_limb(tracked, previous, group))] if previous is not None else [],
        lambda: [("twist" if i < half else "mirror", p) for i, p in enumerate(turned)],
        search,
    ]
    # a turn the silhouettes cannot see (a twist, a mirror) is kept only back towards the last frame:
    # an estimated model's colours can drag a straight arm's twist away from its motion (the demo)
    tracked_from_previous = np.inf if previous is None else turn_deg(model, group, tracked, previous)

    def turned_back(pose: np.ndarray) -> bool:
        turn = turn_deg(model, group, tracked, pose)
        return turn > options.min_turn_deg and (
            previous is None or turn_deg(model, group, pose, previous) < tracked_from_previous
        )

    pool = Candidates(scorer, solve.fit, tracked)
    for stage in stages:
        pool.add([(s, fit_frame(model, frame, p, [group], solve).pose) for s, p in stage()])
        i = pool.pick()
        recovered = i > 0 and (pool.moved[i] > options.min_move or turned_back(pool.poses[i]))
        if recovered and pool.error[i] <= usual and pool.mismatch[i] <= pool.mismatch[0]:
            break
    return pool.fix(i, bool(recovered))


def group_errors_at(
    model: TrackModel, frame: FrameImages, poses: np.ndarray, group: Group, fit: FitOptions
) -> np.ndarray:
    """(H,) the group's fit error at each of poses (H, n_dof)."""
    return np.array([group_errors(model, frame, p, [group], fit)[0] for p in poses])


def turn_deg(model: TrackModel, group: Group, a: np.ndarray, b: np.ndarray) -> float:
    """The largest rotation (degrees) between poses a and b (n_dof,) of any joint of the group."""
    tree = model.tree
    joints = group_joints(model, group)
    R = tree.joint_rotations(np.stack([a, b]))[:, joints]
    return float(rotation_angle_deg(np.swapaxes(R[0], -1, -2) @ R[1]).max()) if len(joints) else 0.0


def _with_limb(pose: np.ndarray, source: np.ndarray, group: Group) -> np.ndarray:
    out = pose.copy()
    out[group.dofs] = source[group.dofs]
    return out

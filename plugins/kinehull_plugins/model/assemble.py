"""Assembling the articulated model from its exercises (paper §3.4), on plain arrays.

Every exercise moves one joint's child subtree while the rest of the body holds still; its EM gives
the CSPs that moved and those that did not, and its joint fit the centre (and hinge axis), all
brought into the reference capture's frame. The subtree is then turned about its joint to where the
reference capture has it (``pose_subtree``: the exercise's frame that fits best, refined by ICP
rotating about the joint centre): an exercise sweeps its joint's range, so no one frame of it need
hold the limb as the reference does. A reference CSP then belongs to a joint's child subtree when
it lies nearer that exercise's posed moving CSPs than its still ones; the deepest such subtree names
its part (a lower-arm CSP is in both the shoulder's and the elbow's subtree: the elbow's wins).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from kinehull.geometry.kinematics import KinematicTree
from kinehull.geometry.rigid import apply, rotation_angle_deg


@dataclass(frozen=True, eq=False)
class ExerciseResult:
    """One exercise in the reference frame: ``centre`` (3,) and ``axis`` (3,) unit or None of its
    joint, ``residual_mm`` of the joint fit, ``moving`` (M, 3) and ``still`` (S, 3) CSP positions
    (metres) of the subtree that moved and of the rest of the body."""

    centre: np.ndarray
    axis: np.ndarray | None
    residual_mm: float
    moving: np.ndarray
    still: np.ndarray


def informative_frames(moving_counts: np.ndarray, share: float) -> np.ndarray:
    """(F,) bool: the frames whose moving part has at least ``share`` of its median CSP count
    ``moving_counts`` (F,). Where an exercise's limb passes through its pose of the reference frame
    the motion split finds (almost) none of it; such a frame holds no information on the joint."""
    return moving_counts >= share * np.median(moving_counts)


def transform_exercise(result: ExerciseResult, G: np.ndarray) -> ExerciseResult:
    """``result`` moved by the rigid (4, 4) ``G`` (exercise frame to reference frame)."""
    R, t = G[:3, :3], G[:3, 3]
    return ExerciseResult(
        R @ result.centre + t,
        None if result.axis is None else R @ result.axis,
        result.residual_mm,
        apply(G, result.moving),
        apply(G, result.still),
    )


def _rotation_about(source: np.ndarray, target: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R minimising sum |R (s - c) - (t - c)|^2 over matched rows (Kabsch, no shift)."""
    H = (source - centre).T @ (target - centre)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def pose_subtree(
    moving: np.ndarray,
    candidates: np.ndarray,
    target: np.ndarray,
    centre: np.ndarray,
    max_distance: float,
    iterations: int = 30,
) -> np.ndarray:
    """(M, 3) the subtree's points ``moving`` (M, 3) turned about the joint ``centre`` (3,) to fit
    the reference CSPs ``target`` (N, 3).

    candidates (F, 4, 4): rigid maps of the subtree to try first (the exercise's frames, each in the
    reference frame); the one with the smallest median distance to ``target`` seeds an ICP that
    rotates about ``centre``, matching points within ``max_distance`` metres.
    """
    tree = cKDTree(target)
    if not len(moving):
        return moving
    tried = np.einsum("fij,mj->fmi", candidates[:, :3, :3], moving) + candidates[:, None, :3, 3]
    scores = [np.median(tree.query(x)[0]) for x in tried]  # one query per frame, vectorised inside
    x = tried[int(np.argmin(scores))]
    for _ in range(iterations):
        d, i = tree.query(x)
        near = d <= max_distance
        if near.sum() < 3:
            break
        R = _rotation_about(x[near], target[i[near]], centre)
        x = (x - centre) @ R.T + centre
        if rotation_angle_deg(R) < 0.01:
            break
    return x


def flexion_sign(
    candidates: np.ndarray, moving: np.ndarray, posed: np.ndarray, centre: np.ndarray, axis: np.ndarray
) -> float:
    """+1 or -1: the sign that makes a hinge's angle grow the way its exercise bent it from the
    reference pose. candidates (F, 4, 4) the subtree's map in each exercise frame, moving (M, 3) its
    points as mapped, posed (M, 3) the same points as ``pose_subtree`` placed them (the reference
    pose), centre (3,), unit axis (3,).

    The joint fit orients an axis by the frames' rotations from the exercise's own reference frame,
    which can lie anywhere in the range, so either sign came out (the demo model had all four hinges
    reversed against the body's flexion). A straight limb in the reference lies at one end of the
    range: every frame's angle from it has one sign, and that direction is the flexion."""
    R_ref = _rotation_about(moving, posed, centre)
    from_ref = candidates[:, :3, :3] @ R_ref.T  # (F, 3, 3): each frame's subtree turn from the reference pose
    angles = Rotation.from_matrix(from_ref).as_rotvec() @ axis
    return -1.0 if np.median(angles) < 0 else 1.0


def joint_depths(tree: KinematicTree) -> np.ndarray:
    """(J,) int: joints between the root and each joint's child part (1 for the root's joints)."""
    depth = np.zeros(len(tree.part_names), dtype=np.int64)
    for parent, child in zip(tree.parents, tree.children):  # parents come first in joint order
        depth[child] = depth[parent] + 1
    return depth[list(tree.children)]


def subtree_labels(
    points: np.ndarray, tree: KinematicTree, exercises: dict[str, ExerciseResult], max_distance: float
) -> np.ndarray:
    """(N,) int part index of each reference CSP ``points`` (N, 3): the child part of the deepest
    joint whose exercise's moving CSPs are nearer than its still ones (and within
    ``max_distance`` metres), else the root (0)."""
    labels = np.zeros(len(points), dtype=np.int64)
    depth = joint_depths(tree)
    for j in np.argsort(depth, kind="stable"):  # deeper joints later: they overwrite
        ex = exercises.get(tree.joint_names[j])
        if ex is None or not len(ex.moving):
            continue
        d_moving = cKDTree(ex.moving).query(points)[0]
        d_still = cKDTree(ex.still).query(points)[0] if len(ex.still) else np.full(len(points), np.inf)
        labels[(d_moving < d_still) & (d_moving <= max_distance)] = tree.children[j]
    return labels


@dataclass(frozen=True, eq=False)
class AssembledModel:
    """tree: offsets and hinge axes estimated; part_origins (P, 3) world origins of the parts in the
    reference frame; points (P,) of (N_p, 3) in the part frames; rows (P,) of (N_p,) the reference
    CSP rows of each part."""

    tree: KinematicTree
    part_origins: np.ndarray
    points: tuple[np.ndarray, ...]
    rows: tuple[np.ndarray, ...]


def assemble(
    shape: KinematicTree,
    points: np.ndarray,
    labels: np.ndarray,
    centres: np.ndarray,
    axes: np.ndarray,
    root_origin: np.ndarray,
) -> AssembledModel:
    """The model of reference CSPs ``points`` (N, 3) labelled ``labels`` (N,) by part, with joint
    ``centres`` (J, 3) and world hinge ``axes`` (J, 3) (NaN rows: ball joints) in the reference
    frame and the root part's origin ``root_origin`` (3,). ``shape`` gives names and the tree's
    topology. Part frames: origin at the proximal joint centre, axes the world's; so the offsets are
    joint centre minus the parent's origin and the hinge axes are the world ones."""
    origins = np.empty((len(shape.part_names), 3))
    origins[0] = root_origin
    origins[list(shape.children)] = centres
    offsets = centres - origins[list(shape.parents)]
    tree = KinematicTree(shape.part_names, shape.joint_names, shape.parents, shape.children, offsets, axes)
    rows = tuple(np.flatnonzero(labels == p) for p in range(len(shape.part_names)))
    local = tuple(points[r] - origins[p] for p, r in enumerate(rows))
    return AssembledModel(tree, origins, local, rows)

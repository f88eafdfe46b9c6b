"""The studio subject's own body model at a pose: the ground truth a built model is compared with."""

from __future__ import annotations

import numpy as np

from kinehull.artifacts import BodyModel
from kinehull.geometry.kinematics import KinematicTree
from kinehull_plugins.studio.body import ArticulatedHuman


def tree_at_pose(tree: KinematicTree, pose: np.ndarray) -> tuple[KinematicTree, np.ndarray]:
    """The tree re-expressed so that ``pose`` (n_dof,) is its zero pose (part axes = world axes
    there), and the pose that places it (root rotation 0, root translation the root's origin)."""
    T = tree.forward(pose)
    origins = T[:, :3, 3]
    offsets = origins[list(tree.children)] - origins[list(tree.parents)]
    axes = np.full_like(tree.hinge_axes, np.nan)
    hinge = np.flatnonzero(tree.is_hinge)
    axes[hinge] = tree.world_hinge_axes(pose)
    posed = KinematicTree(tree.part_names, tree.joint_names, tree.parents, tree.children, offsets, axes)
    reference = np.zeros(tree.n_dof)
    reference[3:6] = origins[0]
    return posed, reference


def true_body_model(
    subject: ArticulatedHuman, pose: np.ndarray, points_per_part: int = 400, seed: int = 0, frame_name: str = "000000"
) -> BodyModel:
    """The subject's model at ``pose`` (22,): surface samples of every part (albedo colours, 0..255:
    light ``none``) in part frames whose axes are the world axes at that pose."""
    T = subject.forward(pose)
    tree, reference = tree_at_pose(subject.tree, pose)
    points, colors = [], []
    for p in range(len(subject.part_names)):
        local, _ = subject.sample_surface(p, points_per_part, seed)
        points.append(local @ T[p, :3, :3].T)  # world orientation, origin kept at the joint
        colors.append((255.0 * np.clip(subject.albedo(p, local), 0, 1)).astype(np.float32))
    joints = len(tree.joint_names)
    return BodyModel(tree, tuple(points), tuple(colors), reference, frame_name, np.zeros(joints), light="none")

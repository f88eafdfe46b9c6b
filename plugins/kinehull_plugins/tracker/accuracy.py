"""Tracked poses against ground truth: joint positions and joint angles (issue 10's measures)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from kinehull.geometry.kinematics import KinematicTree
from kinehull.geometry.rigid import rotation_angle_deg


@dataclass(frozen=True)
class PoseAccuracy:
    """joint_names (J,); position_mm (F, J) world distance of each joint centre from the truth;
    angle_deg (F, J): a ball joint's geodesic angle between the estimated and true rotations (in the
    parent's frame), a hinge's angle difference; root_rotation_deg (F,), root_mm (F,): the root's;
    is_hinge (J,) bool, from the tree. Frames without a pose (NaN rows: the subject out of view)
    are NaN here and left out of the summaries."""

    joint_names: tuple[str, ...]
    position_mm: np.ndarray
    angle_deg: np.ndarray
    root_rotation_deg: np.ndarray
    root_mm: np.ndarray
    is_hinge: np.ndarray

    @property
    def position_mean_mm(self) -> np.ndarray:
        """(J,) mean over the frames with a pose."""
        return _over_frames(np.mean, self.position_mm)

    @property
    def angle_rmse_deg(self) -> np.ndarray:
        """(J,) RMS over the frames with a pose."""
        return np.sqrt(_over_frames(np.mean, self.angle_deg**2))

    def scalars(self) -> dict[str, float]:
        """Summary numbers (means over joints of the per-joint figures, and the worst joint)."""
        hinge = self.is_hinge
        rmse = self.angle_rmse_deg
        return {
            "joint_position_mean_mm": float(self.position_mean_mm.mean()),
            "joint_position_worst_joint_mm": float(self.position_mean_mm.max()),
            "joint_position_max_mm": float(_over_frames(np.max, self.position_mm).max()),
            "joint_angle_rmse_deg": float(np.sqrt((rmse**2).mean())),
            "ball_joint_angle_rmse_deg": float(np.sqrt((rmse[~hinge] ** 2).mean())) if (~hinge).any() else 0.0,
            "hinge_angle_rmse_deg": float(np.sqrt((rmse[hinge] ** 2).mean())) if hinge.any() else 0.0,
            "root_rotation_rmse_deg": float(np.sqrt(_over_frames(np.mean, self.root_rotation_deg**2))),
            "root_position_mean_mm": float(_over_frames(np.mean, self.root_mm)),
        }


def _over_frames(reduce, values: np.ndarray) -> np.ndarray:
    """``reduce`` over axis 0 of values (F, ...) on the frames whose values are all finite."""
    finite = np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    if not finite.any():
        return np.full(values.shape[1:], np.nan)
    return reduce(values[finite], axis=0)


def wrap_angle_rad(angle: np.ndarray) -> np.ndarray:
    """Angles (any shape, radians) wrapped to (-pi, pi]: a hinge angle 2 pi off is the same pose,
    so its error is the wrapped difference (unwrapped, one spun hinge gave a 3781 deg RMSE)."""
    wrapped = np.mod(angle + np.pi, 2 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def hinge_signs(tree: KinematicTree, true_tree: KinematicTree) -> np.ndarray:
    """(n_dof,) 1, and -1 at each hinge DOF of ``tree`` whose axis points against ``true_tree``'s
    (parent frames; both trees' reference poses the same). An estimated hinge axis is a line, its
    sign the builder's choice; with it reversed the same bend is the opposite angle, so comparing
    the angles without this counted a bend twice (and a straight limb not at all)."""
    signs = np.ones(tree.n_dof)
    for j, sl in enumerate(list(tree.dof_slices().values())[2:]):
        if tree.is_hinge[j] and float(tree.hinge_axes[j] @ true_tree.hinge_axes[j]) < 0:
            signs[sl.start] = -1.0
    return signs


def pose_accuracy(tree: KinematicTree, est: np.ndarray, true_tree: KinematicTree, true: np.ndarray) -> PoseAccuracy:
    """est (F, n_dof) poses of ``tree`` against true (F, n_dof) poses of ``true_tree`` (same joint
    names and DOF layout; the trees' sizes may differ, as an estimated model's do, and so may the
    signs of their hinge axes: ``hinge_signs``)."""
    if tree.joint_names != true_tree.joint_names or tree.n_dof != true_tree.n_dof:
        raise ValueError(
            f"estimated joints {tree.joint_names} ({tree.n_dof} DOF) differ from the truth's "
            f"{true_tree.joint_names} ({true_tree.n_dof} DOF)"
        )
    est, true = np.atleast_2d(est), np.atleast_2d(true)
    pos = 1000 * np.linalg.norm(tree.joint_centres(est) - true_tree.joint_centres(true), axis=-1)
    Ra, Rb = tree.joint_rotations(est), true_tree.joint_rotations(true)
    ang = rotation_angle_deg(np.swapaxes(Ra, -1, -2) @ Rb)
    slices = list(tree.dof_slices().values())[2:]
    est_hinges = est * hinge_signs(tree, true_tree)  # in the truth's sense of each hinge
    for j in np.flatnonzero(tree.is_hinge):
        ang[:, j] = np.degrees(np.abs(wrap_angle_rad(est_hinges[:, slices[j].start] - true[:, slices[j].start])))
    R0, T0 = Rotation.from_rotvec(est[:, :3]).as_matrix(), Rotation.from_rotvec(true[:, :3]).as_matrix()
    root = rotation_angle_deg(np.swapaxes(R0, -1, -2) @ T0)
    root_mm = 1000 * np.linalg.norm(est[:, 3:6] - true[:, 3:6], axis=-1)
    return PoseAccuracy(tree.joint_names, pos, ang, root, root_mm, tree.is_hinge)


def limb_offsets_m(
    tree: KinematicTree, est: np.ndarray, true_tree: KinematicTree, true: np.ndarray, ends: np.ndarray
) -> tuple[tuple[str, ...], np.ndarray]:
    """How far each limb is off: the joints on the root (the limbs, as ``groups.limbs`` names them)
    and (F, L) metres, the largest distance over the limb's joint centres and its leaf parts' tips
    (``ends`` (P, 3) in the part frames, ``Poses.ends``) between est and true (F, n_dof).

    The tips matter: a knee folded back leaves the knee's centre where it was but moves the foot."""
    est, true = np.atleast_2d(est), np.atleast_2d(true)
    Ta, Tb = tree.forward(est), true_tree.forward(true)
    leaves = [p for p in range(len(tree.part_names)) if np.isfinite(ends[p]).all()]
    La, Lb = Ta[:, leaves], Tb[:, leaves]
    tip_a = np.einsum("fpij,pj->fpi", La[..., :3, :3], ends[leaves]) + La[..., :3, 3]
    tip_b = np.einsum("fpij,pj->fpi", Lb[..., :3, :3], ends[leaves]) + Lb[..., :3, 3]
    gap = {p: np.linalg.norm(Ta[:, p, :3, 3] - Tb[:, p, :3, 3], axis=-1) for p in range(1, len(tree.part_names))}
    gap |= {p: np.maximum(gap[p], np.linalg.norm(tip_a[:, i] - tip_b[:, i], axis=-1)) for i, p in enumerate(leaves)}
    names, cols = [], []
    for j, name in enumerate(tree.joint_names):
        if tree.parents[j] == 0:
            names.append(name)
            cols.append(np.max([gap[p] for p in tree.subtree(name)], axis=0))
    return tuple(names), np.stack(cols, axis=1)
